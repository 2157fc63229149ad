"""Preallocated on-device rollout buffer with GAE, time-out bootstrapping and minibatch sampling."""

from __future__ import annotations

from typing import Iterator, NamedTuple

import torch


class MiniBatch(NamedTuple):
    """One minibatch of flattened transitions (B = minibatch size, H heads, K reward streams)."""

    actor_obs: torch.Tensor     # [B, Da] raw actor observations
    critic_obs: torch.Tensor    # [B, Dc] raw critic observations
    actions: torch.Tensor       # [B, A]
    values: torch.Tensor        # [B, K] values at rollout time
    advantages: torch.Tensor    # [B, K] (normalized by PPO before the update)
    returns: torch.Tensor       # [B, K] value targets (advantage + value, un-normalized)
    log_probs: torch.Tensor     # [B, H] log-probs at rollout time
    mean: torch.Tensor          # [B, A] action mean at rollout time
    std: torch.Tensor           # [B, A] action std at rollout time


class RolloutStorage:
    """Fixed-size [num_steps, num_envs, ...] buffer filled one step at a time.

    Fill either with `add` (whole transition) or with `record_policy` at act time followed by
    `record_env` after the env step (what PPO does).

    Conventions: `dones[t]` is True when the episode ended after step t for any reason (termination
    or time-out), `timeouts[t]` marks the subset that were truncations. On time-outs the reward is
    bootstrapped as r_t += gamma * V(s_t) (the value of the current state, as rsl_rl and the
    original), and GAE then treats the step as terminal. Rewards, values, returns and advantages
    carry a trailing stream dim K (num_values); log-probs a trailing head dim H (num_heads).
    """

    def __init__(self, num_envs: int, num_steps: int, num_actor_obs: int, num_critic_obs: int,
                 action_dim: int, device: torch.device | str = "cpu", *, num_values: int = 1,
                 num_heads: int = 1, gamma: float = 0.99, lam: float = 0.95,
                 dtype: torch.dtype = torch.float32) -> None:
        """Allocate every buffer once on device."""
        self.num_envs = int(num_envs)
        self.num_steps = int(num_steps)
        self.device = torch.device(device)
        self.gamma = float(gamma)
        self.lam = float(lam)
        self.num_values = int(num_values)
        self.num_heads = int(num_heads)
        T, N, K, H = self.num_steps, self.num_envs, self.num_values, self.num_heads
        z = lambda *s: torch.zeros(*s, dtype=dtype, device=self.device)  # noqa: E731
        self.actor_obs = z(T, N, num_actor_obs)
        self.critic_obs = z(T, N, num_critic_obs)
        self.actions = z(T, N, action_dim)
        self.mean = z(T, N, action_dim)
        self.std = z(T, N, action_dim)
        self.log_probs = z(T, N, H)
        self.rewards = z(T, N, K)
        self.values = z(T, N, K)
        self.returns = z(T, N, K)
        self.advantages = z(T, N, K)
        self.dones = z(T, N, 1)
        self.step = 0

    @property
    def batch_size(self) -> int:
        """Number of transitions in a full buffer (num_steps * num_envs)."""
        return self.num_steps * self.num_envs

    @property
    def full(self) -> bool:
        """True once num_steps transitions were added since the last clear."""
        return self.step >= self.num_steps

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0

    @torch.no_grad()
    def record_policy(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor, actions: torch.Tensor,
                      values: torch.Tensor, log_probs: torch.Tensor, mean: torch.Tensor,
                      std: torch.Tensor) -> None:
        """First half of a step: copy the policy inputs/outputs into slot `step` (values [N] or [N, K]; log_probs [N]
        or [N, H]).

        Copying at act time makes the buffer safe against envs that overwrite their obs tensors in place.
        """
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage overflow: call clear() (PPO.update does) before adding")
        t, N = self.step, self.num_envs
        self.actor_obs[t].copy_(actor_obs)
        self.critic_obs[t].copy_(critic_obs)
        self.actions[t].copy_(actions)
        self.mean[t].copy_(mean)
        self.std[t].copy_(std)
        self.log_probs[t].copy_(log_probs.reshape(N, self.num_heads))
        self.values[t].copy_(values.reshape(N, self.num_values))

    @torch.no_grad()
    def record_env(self, rewards: torch.Tensor, dones: torch.Tensor,
                   timeouts: torch.Tensor | None = None) -> None:
        """Second half of a step: rewards [N] or [N, K] (+ gamma*V(s_t) on time-outs), dones [N]; advances `step`."""
        if self.step >= self.num_steps:
            raise RuntimeError("rollout storage overflow: call clear() (PPO.update does) before adding")
        t, N = self.step, self.num_envs
        r = self.rewards[t]
        r.copy_(rewards.reshape(N, self.num_values))
        if timeouts is not None:
            r.add_(self.gamma * self.values[t] * timeouts.reshape(N, 1).to(r.dtype))
        self.dones[t].copy_(dones.reshape(N, 1))
        self.step += 1

    def add(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor, actions: torch.Tensor,
            rewards: torch.Tensor, dones: torch.Tensor, values: torch.Tensor,
            log_probs: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
            timeouts: torch.Tensor | None = None) -> None:
        """Write one whole transition for all envs into slot `step` (record_policy then record_env)."""
        self.record_policy(actor_obs, critic_obs, actions, values, log_probs, mean, std)
        self.record_env(rewards, dones, timeouts)

    @torch.no_grad()
    def compute_returns(self, last_values: torch.Tensor) -> None:
        """GAE(gamma, lam) advantages and returns from the bootstrap values V(s_T) [N] or [N, K]."""
        next_values = last_values.reshape(self.num_envs, self.num_values).to(self.values.dtype)
        gae = torch.zeros_like(next_values)
        gl = self.gamma * self.lam
        for t in reversed(range(self.num_steps)):
            not_done = 1.0 - self.dones[t]
            delta = self.rewards[t] + self.gamma * not_done * next_values - self.values[t]
            gae = delta + gl * not_done * gae
            self.advantages[t].copy_(gae)
            next_values = self.values[t]
        torch.add(self.advantages, self.values, out=self.returns)

    def mini_batch_generator(self, num_mini_batches: int, num_epochs: int,
                             generator: torch.Generator | None = None) -> Iterator[MiniBatch]:
        """Yield num_epochs x num_mini_batches minibatches; a fresh random permutation per epoch.

        `generator` must live on the storage device; pass one (PPO does) for reproducible order.
        The batch is split into equal minibatches of batch_size // num_mini_batches (a remainder is dropped).
        """
        B = self.batch_size
        mb = B // num_mini_batches
        if mb == 0:
            raise ValueError(f"batch {B} smaller than num_mini_batches {num_mini_batches}")
        flat = lambda x: x.reshape(B, *x.shape[2:])  # noqa: E731
        a_obs, c_obs, act = flat(self.actor_obs), flat(self.critic_obs), flat(self.actions)
        vals, adv, ret = flat(self.values), flat(self.advantages), flat(self.returns)
        lps, mu, sig = flat(self.log_probs), flat(self.mean), flat(self.std)
        for _ in range(num_epochs):
            perm = torch.randperm(B, generator=generator, device=self.device)
            for i in range(num_mini_batches):
                idx = perm[i * mb:(i + 1) * mb]
                yield MiniBatch(a_obs[idx], c_obs[idx], act[idx], vals[idx], adv[idx], ret[idx],
                                lps[idx], mu[idx], sig[idx])
