"""What holds a policy's action std where it is: the PPO surrogate's gradient on log-std against the entropy bonus's.

The learned log-std of each action moves along the negative gradient of the PPO loss
``surrogate + value_coef * value - entropy_coef * entropy``. The value loss does not depend on it, and the entropy
term's gradient is exactly ``-entropy_coef`` per action (entropy = sum of log-std + const). So a std that has stopped
moving sits where the surrogate's mean gradient equals ``+entropy_coef``: the policy gradient asks for less noise
and the bonus for more, by the same amount. With the bonus set to 0 the same std would go on falling at the rate
that gradient sets.

This script measures that gradient on a checkpoint's fixed policy: it continues the checkpoint like ``train.py
--init-from`` (fresh env resets, the checkpoint's settings), collects rollouts without updating, and on each full
rollout (GAE and the advantage normalization of training) takes the surrogate's gradient on every learner's
log-std at ratio 1 -- the first minibatch step's gradient, averaged over the whole batch. The first
``--warmup`` rollouts are dropped (the env starts from fresh resets). Rollout-level means and standard errors.
``--arm-std-scale`` multiplies the arm's σ first (same mean actions): where the surrogate's gradient falls to a
smaller entropy coefficient, there that coefficient's σ would settle, for the checkpoint's mean policy:

    python benchmarks/std_gradient.py --checkpoint checkpoints/training/lean.pt --device cpu --num-envs 64 \\
        --rollouts 40 --out benchmarks/results/.../std_gradient_it20200

Writes std_gradient.md and std_gradient.json (per learner and action: std, the surrogate's mean gradient on
log-std and its standard error, the entropy term's gradient).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install


def log_std_gradients(actor_critic, batch, *, clip: float, entropy_coef: float) -> tuple[np.ndarray, np.ndarray]:
    """(d surrogate / d log_std, d(-entropy_coef * entropy) / d log_std), each [A], on one batch of one stream.

    The surrogate is PPO's clipped one as the update computes it (mean over the batch of max(-A r, -A clip(r)));
    at the rollout policy r = 1 and it is the plain policy gradient -mean(A (z^2 - 1)) per action."""
    out = actor_critic.evaluate_full(batch.actor_obs, batch.critic_obs, batch.actions)
    n = batch.actions.shape[0]
    ratio = torch.exp(out.log_prob.reshape(n, -1) - batch.log_probs)
    adv = batch.advantages
    surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - clip, 1.0 + clip)).mean(0).sum()
    (g_surr,) = torch.autograd.grad(surrogate, actor_critic.log_std)
    (g_ent,) = torch.autograd.grad(-entropy_coef * out.entropy.mean(), actor_critic.log_std)
    return g_surr.detach().cpu().numpy().astype(np.float64), g_ent.detach().cpu().numpy().astype(np.float64)


def summarize(per_rollout: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over rollouts (axis 0) of a [R, A] array of per-rollout gradients."""
    r = per_rollout.shape[0]
    mean = per_rollout.mean(0)
    sem = per_rollout.std(0, ddof=1) / np.sqrt(r) if r > 1 else np.full_like(mean, np.nan)
    return mean, sem


def _action_names(name: str, robot: str, count: int) -> list[str]:
    """Column names of one learner's actions from the robot file's joint tables (the arm's last two: its pitch and
    roll guidance)."""
    from duetwarp.robot_spec import get_robot

    spec = get_robot(robot)
    names = list(spec.arm_joint_names) + ["guidance pitch", "guidance roll"] if name == "arm" else \
        list(spec.leg_joint_names)
    if len(names) != count:
        raise ValueError(f"{name} learner has {count} actions, the {robot} tables name {len(names)}")
    return names


def measure(args: argparse.Namespace) -> dict:
    """Collect the rollouts and return the per-learner gradient statistics."""
    from duetwarp.config import TrainConfig
    from duetwarp.resume import inherit_settings
    from duetwarp.runner import Runner, load_checkpoint

    ck = load_checkpoint(args.checkpoint)
    cfg = TrainConfig(device=args.device, num_envs=args.num_envs, seed=args.seed, init_from=str(args.checkpoint),
                      run_dir=str(Path(args.out) / "run"), tensorboard=False)
    inherit_settings(cfg, ck, given={"device", "num_envs", "seed", "init_from", "run_dir", "tensorboard"})
    cfg.validate()
    runner = Runner(cfg, quiet=True)
    if not runner.cooperative:
        raise SystemExit("error: std_gradient.py measures the cooperative learners (loco, arm); this checkpoint is "
                         f"{cfg.variant}")
    with torch.no_grad():
        runner.alg.arm.actor_critic.log_std.add_(float(np.log(args.arm_std_scale)))
    grads: dict[str, list[np.ndarray]] = {}
    ent: dict[str, np.ndarray] = {}
    t0 = time.perf_counter()
    for r in range(args.warmup + args.rollouts):
        runner._update_schedule()
        runner.collect()
        for name, ppo in runner.alg._policies():
            st = ppo.storage
            if r >= args.warmup:
                (batch,) = st.mini_batch_generator(1, 1, ppo.generator)
                g_surr, g_ent = log_std_gradients(ppo.actor_critic, batch, clip=ppo.clip,
                                                  entropy_coef=ppo.entropy_coef)
                grads.setdefault(name, []).append(g_surr)
                ent[name] = g_ent
            st.clear()
        if not args.quiet:
            print(f"rollout {r + 1}/{args.warmup + args.rollouts} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    result = {"checkpoint": str(args.checkpoint), "iteration": int(ck["iteration"]), "device": args.device,
              "num_envs": cfg.num_envs, "steps_per_env": cfg.steps_per_env, "rollouts": args.rollouts,
              "warmup": args.warmup, "seed": args.seed, "arm_std_scale": args.arm_std_scale, "learners": {}}
    for name, ppo in runner.alg._policies():
        per = np.stack(grads[name])
        mean, sem = summarize(per)
        ac = ppo.actor_critic
        std = ac.std.detach().cpu().numpy().astype(np.float64)
        result["learners"][name] = {
            "entropy_coef": ppo.entropy_coef,
            "actions": _action_names(name, cfg.robot, std.size),
            "std": std.tolist(), "surrogate_grad": mean.tolist(), "surrogate_grad_sem": sem.tolist(),
            "entropy_grad": ent[name].tolist(), "per_rollout": per.tolist()}
    return result


def markdown(result: dict) -> str:
    """The tables of std_gradient.md."""
    lines = [f"# Surrogate vs entropy gradient on log-std, iteration {result['iteration']}", "",
             f"`{result['checkpoint']}`, {result['device']}, {result['num_envs']} envs x {result['steps_per_env']} "
             f"steps, {result['rollouts']} rollouts after {result['warmup']} warm-up ones (policy fixed; the arm's "
             f"σ scaled by {result.get('arm_std_scale', 1.0):g}).", "",
             "Descent moves log-std along -(surrogate + entropy); a positive surrogate gradient asks for less noise.",
             ""]
    for name, d in result["learners"].items():
        lines += [f"## {name} (entropy_coef {d['entropy_coef']:g})", "",
                  "| action | std | surrogate grad | ± s.e. | entropy grad | net |", "|---|---|---|---|---|---|"]
        for a, s, g, e, h in zip(d["actions"], d["std"], d["surrogate_grad"], d["surrogate_grad_sem"],
                                 d["entropy_grad"]):
            lines.append(f"| {a} | {s:.4f} | {g:+.4f} | {e:.4f} | {h:+.4f} | {g + h:+.4f} |")
        lines.append("")
    return "\n".join(lines)


def parse(argv: list[str] | None) -> argparse.Namespace:
    """Command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, type=Path, help="lean.pt or a full checkpoint (cooperative)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    p.add_argument("--num-envs", type=int, default=64, help="parallel envs (default 64)")
    p.add_argument("--rollouts", type=int, default=40, help="measured rollouts (default 40)")
    p.add_argument("--warmup", type=int, default=10, help="rollouts dropped first (default 10)")
    p.add_argument("--seed", type=int, default=0, help="env / torch seed (default 0)")
    p.add_argument("--arm-std-scale", type=float, default=1.0,
                   help="multiply the arm's action std by this before measuring (default 1: the checkpoint's)")
    p.add_argument("--out", required=True, type=Path, help="output folder (created; must be empty or new)")
    p.add_argument("--quiet", action="store_true", help="no per-rollout progress lines")
    args = p.parse_args(argv)
    if not args.checkpoint.is_file():
        p.error(f"--checkpoint {args.checkpoint}: no such file")
    if args.rollouts < 2 or args.warmup < 0 or args.num_envs < 1 or not args.arm_std_scale > 0:
        p.error("--rollouts must be >= 2, --warmup >= 0, --num-envs >= 1 and --arm-std-scale > 0")
    if args.out.exists() and any(args.out.iterdir()):
        p.error(f"--out {args.out} exists and is not empty")
    return args


def main(argv: list[str] | None = None) -> int:
    """Measure and write std_gradient.{md,json}."""
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    result = measure(args)
    (args.out / "std_gradient.json").write_text(json.dumps(result, indent=1))
    (args.out / "std_gradient.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
