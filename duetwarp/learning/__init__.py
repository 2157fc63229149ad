"""Training: the runner, its logger, resume bookkeeping, policy I/O and command diagnostics (the PPO itself is
duetwarp.ppo)."""
