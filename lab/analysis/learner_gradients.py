"""What the learners' gradients say on a fixed checkpoint policy: what holds each action std where it is (the PPO
surrogate's gradient on log-std against the entropy bonus's), and how noisy the actor's gradient is (its gradient
noise scale, against the training's batch).

The learned log-std of each action moves along the negative gradient of the PPO loss
``surrogate + value_coef * value - entropy_coef * entropy``. The value loss does not depend on it, and the entropy
term's gradient is exactly ``-entropy_coef`` per action (entropy = sum of log-std + const). So a std that has stopped
moving sits where the surrogate's mean gradient equals ``+entropy_coef``: the policy gradient asks for less noise
and the bonus for more, by the same amount. With the bonus set to 0 the same std would go on falling at the rate
that gradient sets.

The gradient noise scale (McCandlish et al. 2018, "An empirical model of large-batch training") of the actor's
weights, B_simple = tr(Sigma) / |G|^2 in samples (Sigma: the per-sample covariance of the surrogate's gradient, G:
its mean), is the batch size above which a larger batch stops buying a proportionally better gradient. It is
estimated from the per-rollout gradients and their mean (the paper's unbiased two-batch estimators, with a
jackknife over rollouts). A rollout's samples come from whole 24-step env segments, which are correlated in time, so
B_simple is in those samples; the training's minibatches draw random steps of many more envs.

This script continues the checkpoint like ``train.py --init-from`` (fresh env resets, the checkpoint's settings),
collects rollouts without updating, and on each full rollout (GAE and the advantage normalization of training)
takes the surrogate's gradient at ratio 1 -- the first minibatch step's gradient, averaged over the whole batch --
on every learner's log-std and actor weights. The first ``--warmup`` rollouts are dropped (the env starts from
fresh resets). ``--arm-std-scale`` multiplies the arm's std first (same mean actions): where the surrogate's
gradient falls to a smaller entropy coefficient, there that coefficient's std would settle, for the checkpoint's
mean policy:

    python lab/analysis/learner_gradients.py --checkpoint checkpoints/training/lean.pt --device cpu --num-envs 256 \\
        --rollouts 60 --out benchmarks/results/.../cpu_learner_gradients_it20200

Writes learner_gradients.md and learner_gradients.json (per learner and action: std, the surrogate's mean gradient
on log-std and its standard error, the entropy term's gradient; per learner: the actor's |G|^2, tr(Sigma) and
B_simple with its jackknife standard error, and the same per input block of the actor's first layer, which says on
which inputs the gradient has a direction that stands out of the noise; the critic's explained variance of the
return targets). ``--arm-orientation-error`` measures the checkpoint widened by that zero-weighted input, as a
``train.py --init-from ... --arm-fk-orientation --arm-orientation-error`` continuation starts.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install
from duetwarp.ppo.algorithm import clipped_surrogate  # noqa: E402


def surrogate_gradients(actor_critic, batch, *, clip: float,
                        entropy_coef: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d surrogate / d log_std [A], d(-entropy_coef * entropy) / d log_std [A], d surrogate / d actor weights [P]
    flattened, float32) on one batch of one stream.

    The surrogate is the update's own (ppo.algorithm.clipped_surrogate); at the rollout policy r = 1 it is the plain
    policy gradient, -mean(A (z^2 - 1)) per action on log-std."""
    out = actor_critic.evaluate_full(batch.actor_obs, batch.critic_obs, batch.actions)
    n = batch.actions.shape[0]
    ratio = torch.exp(out.log_prob.reshape(n, -1) - batch.log_probs)
    adv = batch.advantages
    surrogate = clipped_surrogate(adv, ratio, clip)
    weights = [w for w in actor_critic.actor.parameters() if w.requires_grad]
    g_surr, *g_weights = torch.autograd.grad(surrogate, [actor_critic.log_std, *weights])
    (g_ent,) = torch.autograd.grad(-entropy_coef * out.entropy.mean(), actor_critic.log_std)
    flat = torch.cat([g.reshape(-1) for g in g_weights]).detach().cpu().numpy().astype(np.float32)
    return (g_surr.detach().cpu().numpy().astype(np.float64), g_ent.detach().cpu().numpy().astype(np.float64),
            flat)


def noise_scale(per_rollout: np.ndarray, samples_per_rollout: int) -> dict[str, float]:
    """Gradient noise scale from R per-rollout mean gradients [R, P] of b samples each (McCandlish et al. 2018,
    appendix A): with |g_b|^2 the mean over rollouts of |g_r|^2 and |g_Rb|^2 that of their mean,
    |G|^2 = (Rb |g_Rb|^2 - b |g_b|^2) / (Rb - b) and tr(Sigma) = (|g_b|^2 - |g_Rb|^2) / (1/b - 1/(Rb));
    B_simple = tr(Sigma) / |G|^2 [samples]; its standard error is the jackknife's over leave-one-out subsets of the
    rollouts (infinite where a subset gives |G|^2 <= 0)."""
    g = np.asarray(per_rollout, dtype=np.float64)
    r, b = g.shape[0], float(samples_per_rollout)
    if r < 3:
        raise ValueError("the noise scale needs at least three rollouts")
    gram = g @ g.T  # [R, R] dot products: every subset's norms come from it

    def estimate(keep: np.ndarray) -> tuple[float, float]:
        """(|G|^2, tr Sigma) of the rollouts where keep is 1."""
        k = float(keep.sum())
        small = float(np.diag(gram) @ keep) / k
        big = float(keep @ gram @ keep) / k ** 2
        return (k * big - small) / (k - 1.0), (small - big) / ((1.0 - 1.0 / k) / b)

    def jackknife(values: np.ndarray) -> float:
        """Jackknife standard error from the leave-one-out values (infinite if any is)."""
        if not np.isfinite(values).all():
            return float("inf")
        return float(np.sqrt((r - 1) / r * np.sum((values - values.mean()) ** 2)))

    g2, tr = estimate(np.ones(r))
    loo_g2, loo_b = [], []
    for i in range(r):
        keep = np.ones(r)
        keep[i] = 0.0
        lg2, ltr = estimate(keep)
        loo_g2.append(lg2)
        loo_b.append(ltr / lg2 if lg2 > 0 else np.inf)
    return {"grad_sq": g2, "grad_sq_sem": jackknife(np.asarray(loo_g2)), "trace_sigma": tr,
            "b_simple": tr / g2 if g2 > 0 else float("inf"), "b_simple_sem": jackknife(np.asarray(loo_b)),
            "samples_per_rollout": int(b), "rollouts": r}


def explained_variance(returns: np.ndarray, values: np.ndarray) -> float:
    """1 - Var(returns - values) / Var(returns): how much of the return targets' variance the critic explains."""
    returns, values = np.asarray(returns, np.float64).ravel(), np.asarray(values, np.float64).ravel()
    return float(1.0 - np.var(returns - values) / np.var(returns))


def input_blocks(name: str, *, fk: bool, error: bool, position: bool = False,
                 loco_target: bool = False) -> list[tuple[str, int]]:
    """(block name, width) of a learner's actor input, in column order: its observation layout, then the arm's
    parameter-free features (FK orientation 6D, orientation error, FK EE position: ArmOrientationFK's order), or the
    loco's EE-target blocks of the arm observation (ModelConfig.loco_ee_target)."""
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, LOCO_OBS_LAYOUT, LOCO_TARGET_BLOCKS
    from duetwarp.ppo.arm_fk import ERROR_DIM, FEATURE_DIM, POSITION_DIM

    blocks = [(b.name, b.size) for b in (ARM_OBS_LAYOUT if name == "arm" else LOCO_OBS_LAYOUT)]
    if name == "arm" and fk:
        blocks.append(("fk_orientation_6d (feature)", FEATURE_DIM))
    if name == "arm" and error:
        blocks.append(("orientation_error (feature)", ERROR_DIM))
    if name == "arm" and position:
        blocks.append(("fk_ee_position (feature)", POSITION_DIM))
    if name == "loco" and loco_target:
        size = {b.name: b.size for b in ARM_OBS_LAYOUT}
        blocks += [(f"{b} (target)", size[b]) for b in LOCO_TARGET_BLOCKS]
    return blocks


def first_layer_columns(per_rollout: np.ndarray, hidden: int, inputs: int, start: int, width: int) -> np.ndarray:
    """The per-rollout gradients [R, hidden * width] of the first layer's weights on input columns
    [start, start + width) from the flattened actor gradients [R, P] (the first layer's weight [hidden, inputs]
    comes first, row-major, as torch.cat of the parameters gives it)."""
    w = per_rollout[:, :hidden * inputs].reshape(-1, hidden, inputs)
    return w[:, :, start:start + width].reshape(per_rollout.shape[0], -1)


def summarize(per_rollout: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over rollouts (axis 0) of a [R, A] array of per-rollout gradients."""
    r = per_rollout.shape[0]
    mean = per_rollout.mean(0)
    sem = per_rollout.std(0, ddof=1) / np.sqrt(r) if r > 1 else np.full_like(mean, np.nan)
    return mean, sem


def _action_names(name: str, robot: str, count: int) -> list[str]:
    """Column names of one learner's actions from the robot file's joint tables (the arm's last two: its pitch and
    roll guidance)."""
    from duetwarp.tables.robot_spec import get_robot

    spec = get_robot(robot)
    names = list(spec.arm_joint_names) + ["guidance pitch", "guidance roll"] if name == "arm" else \
        list(spec.leg_joint_names)
    if len(names) != count:
        raise ValueError(f"{name} learner has {count} actions, the {robot} tables name {len(names)}")
    return names


def measure(args: argparse.Namespace) -> dict:
    """Collect the rollouts and return the per-learner gradient statistics."""
    from duetwarp.config import TrainConfig
    from duetwarp.learning.resume import inherit_settings
    from duetwarp.learning.runner import Runner, load_checkpoint

    ck = load_checkpoint(args.checkpoint)
    cfg = TrainConfig(device=args.device, num_envs=args.num_envs, seed=args.seed, init_from=str(args.checkpoint),
                      run_dir=str(Path(args.out) / "run"), tensorboard=False)
    given = {"device", "num_envs", "seed", "init_from", "run_dir", "tensorboard"}
    if args.arm_orientation_error:
        cfg.model.arm_fk_orientation = cfg.model.arm_orientation_error = True
        given |= {"arm_fk_orientation", "arm_orientation_error"}
    inherit_settings(cfg, ck, given=given)
    if not cfg.cooperative:  # before the env is built
        raise ValueError(f"learner_gradients.py measures the cooperative learners (loco, arm); {args.checkpoint} "
                         f"is a {cfg.variant} checkpoint")
    cfg.validate()
    runner = Runner(cfg, quiet=True)  # its collect() and _policies() are the training's own rollout and learners
    with torch.no_grad():
        runner.alg.arm.actor_critic.log_std.add_(float(np.log(args.arm_std_scale)))
    grads: dict[str, list[np.ndarray]] = {}
    weight_grads: dict[str, list[np.ndarray]] = {}
    value_ev: dict[str, list[float]] = {}
    ent: dict[str, np.ndarray] = {}
    t0 = time.perf_counter()
    for r in range(args.warmup + args.rollouts):
        runner._update_schedule()
        runner.collect()
        for name, ppo in runner.alg._policies():
            st = ppo.storage
            if r >= args.warmup:
                (batch,) = st.mini_batch_generator(1, 1, ppo.generator)
                g_surr, g_ent, g_w = surrogate_gradients(ppo.actor_critic, batch, clip=ppo.clip,
                                                         entropy_coef=ppo.entropy_coef)
                grads.setdefault(name, []).append(g_surr)
                weight_grads.setdefault(name, []).append(g_w)
                value_ev.setdefault(name, []).append(explained_variance(st.returns.cpu().numpy(),
                                                                        st.values.cpu().numpy()))
                ent[name] = g_ent
            st.clear()
        if not args.quiet:
            print(f"rollout {r + 1}/{args.warmup + args.rollouts} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr)
    result = {"checkpoint": str(args.checkpoint), "iteration": int(ck["iteration"]), "device": args.device,
              "num_envs": cfg.num_envs, "steps_per_env": cfg.steps_per_env, "rollouts": args.rollouts,
              "warmup": args.warmup, "seed": args.seed, "arm_std_scale": args.arm_std_scale,
              "arm_fk_orientation": cfg.model.arm_fk_orientation,
              "arm_orientation_error": cfg.model.arm_orientation_error, "learners": {}}
    for name, ppo in runner.alg._policies():
        per = np.stack(grads[name])
        mean, sem = summarize(per)
        ac = ppo.actor_critic
        std = ac.std.detach().cpu().numpy().astype(np.float64)
        result["learners"][name] = {
            "entropy_coef": ppo.entropy_coef,
            "actions": _action_names(name, cfg.robot, std.size),
            "std": std.tolist(), "surrogate_grad": mean.tolist(), "surrogate_grad_sem": sem.tolist(),
            "entropy_grad": ent[name].tolist(), "per_rollout": per.tolist(),
            "value_explained_variance": float(np.mean(value_ev[name])),
            "value_explained_variance_sem": float(np.std(value_ev[name], ddof=1) / np.sqrt(len(value_ev[name]))),
            "actor_weights": int(weight_grads[name][0].size),
            "noise_scale": noise_scale(np.stack(weight_grads[name]), cfg.num_envs * cfg.steps_per_env),
            "input_blocks": block_noise(np.stack(weight_grads[name]), ac, name, cfg)}
    return result


def block_noise(per_rollout: np.ndarray, ac, name: str, cfg) -> list[dict]:
    """The noise-scale estimators on the first actor layer's weights of each input block."""
    first = next(m for m in ac.actor.modules() if isinstance(m, torch.nn.Linear))
    hidden, inputs = first.weight.shape
    blocks = input_blocks(name, fk=cfg.model.arm_fk_orientation, error=cfg.model.arm_orientation_error,
                          position=cfg.model.arm_fk_position, loco_target=cfg.model.loco_ee_target)
    if sum(w for _, w in blocks) != inputs:
        raise ValueError(f"{name} actor has {inputs} inputs, its blocks {sum(w for _, w in blocks)}")
    out, start = [], 0
    for block, width in blocks:
        ns = noise_scale(first_layer_columns(per_rollout, hidden, inputs, start, width),
                         cfg.num_envs * cfg.steps_per_env)
        out.append({"block": block, "columns": [start, start + width], "weights": hidden * width, **ns})
        start += width
    return out


def markdown(result: dict) -> str:
    """The tables of learner_gradients.md."""
    lines = [f"# Learner gradients, iteration {result['iteration']}", "",
             f"`{result['checkpoint']}`, {result['device']}, {result['num_envs']} envs x {result['steps_per_env']} "
             f"steps, {result['rollouts']} rollouts after {result['warmup']} warm-up ones (policy fixed; the arm's "
             f"σ scaled by {result.get('arm_std_scale', 1.0):g}).", "",
             "## Surrogate vs entropy gradient on log-std", "",
             "Descent moves log-std along -(surrogate + entropy); a positive surrogate gradient asks for less noise.",
             ""]
    for name, d in result["learners"].items():
        lines += [f"### {name} (entropy_coef {d['entropy_coef']:g})", "",
                  "| action | std | surrogate grad | ± s.e. | entropy grad | net |", "|---|---|---|---|---|---|"]
        for a, s, g, e, h in zip(d["actions"], d["std"], d["surrogate_grad"], d["surrogate_grad_sem"],
                                 d["entropy_grad"]):
            lines.append(f"| {a} | {s:.4f} | {g:+.4f} | {e:.4f} | {h:+.4f} | {g + h:+.4f} |")
        lines.append("")
    lines += ["## Gradient noise scale of the actors' weights", "",
              "B_simple = tr(Σ) / |G|² in samples of these rollouts (± the jackknife's standard error over "
              "rollouts).", "",
              "| learner | weights | \\|G\\|² | tr(Σ) | B_simple [samples] | ± s.e. |",
              "|---|---|---|---|---|---|"]
    for name, d in result["learners"].items():
        ns = d["noise_scale"]
        lines.append(f"| {name} | {d['actor_weights']} | {ns['grad_sq']:.3e} | {ns['trace_sigma']:.3e} | "
                     f"{ns['b_simple']:,.0f} | {ns['b_simple_sem']:,.0f} |")
    lines += ["", "### By input block (the first layer's weights on each block's columns)", "",
              "Signal share: |G|² / (|G|² + tr(Σ) / 24,576), the policy-gradient share of a 4096-env minibatch "
              "step's gradient power on those weights (given where |G|² is above twice its jackknife s.e.).", ""]
    for name, d in result["learners"].items():
        lines += [f"#### {name}", "", "| input block | weights | \\|G\\|² per weight ± s.e. | tr(Σ) per weight | "
                  "signal share |", "|---|---|---|---|---|"]
        for b in d["input_blocks"]:
            n = b["weights"]
            resolved = b["grad_sq"] > 2.0 * b["grad_sq_sem"]
            share = (f"{b['grad_sq'] / (b['grad_sq'] + b['trace_sigma'] / 24576):.3f}" if resolved
                     else "not resolved")
            lines.append(f"| {b['block']} | {n} | {b['grad_sq'] / n:.2e} ± {b['grad_sq_sem'] / n:.1e} | "
                         f"{b['trace_sigma'] / n:.2e} | {share} |")
        lines.append("")
    lines += ["## Critics", "",
              "Explained variance of the return targets, 1 - Var(R - V) / Var(R), mean over rollouts ± s.e.", "",
              "| learner | explained variance |", "|---|---|"]
    for name, d in result["learners"].items():
        lines.append(f"| {name} | {d['value_explained_variance']:.3f} ± {d['value_explained_variance_sem']:.3f} |")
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
    p.add_argument("--arm-orientation-error", action="store_true",
                   help="measure the checkpoint's policy widened by the orientation-error input (zero-weighted, as "
                        "train.py --init-from ... --arm-fk-orientation --arm-orientation-error makes it)")
    p.add_argument("--arm-std-scale", type=float, default=1.0,
                   help="multiply the arm's action std by this before measuring (default 1: the checkpoint's)")
    p.add_argument("--out", required=True, type=Path, help="output folder (created; must be empty or new)")
    p.add_argument("--quiet", action="store_true", help="no per-rollout progress lines")
    args = p.parse_args(argv)
    if not args.checkpoint.is_file():
        p.error(f"--checkpoint {args.checkpoint}: no such file")
    if args.rollouts < 3 or args.warmup < 0 or args.num_envs < 1 or not args.arm_std_scale > 0:
        p.error("--rollouts must be >= 3, --warmup >= 0, --num-envs >= 1 and --arm-std-scale > 0")
    if args.out.exists() and any(args.out.iterdir()):
        p.error(f"--out {args.out} exists and is not empty")
    return args


def main(argv: list[str] | None = None) -> int:
    """Measure and write learner_gradients.{md,json}."""
    args = parse(argv)
    from duetwarp.checkpoint import CheckpointError

    try:
        result = measure(args)
    except (ValueError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "learner_gradients.json").write_text(json.dumps(result, indent=1))
    (args.out / "learner_gradients.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
