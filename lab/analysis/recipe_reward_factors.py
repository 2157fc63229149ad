"""How much each reward term scales a policy's reward under the paper and the original recipes (CPU measurement).

The reward of each policy is r_pos * exp(sum_neg w v dt / 0.02) = r_pos * prod_i exp(w_i v_i dt / 0.02) for the
negative terms (docs/CONVENTIONS.md), so exp(w_i v_i dt / 0.02) is the factor term i multiplies the positive
reward by. This runs a checkpoint's policies with their *stochastic* actions (as in training) in a stage-2 env with
resampled targets, records every raw term value per step and env, and prints, per term with a negative contribution,
the mean factor under each recipe's arm-policy weights and the loco ones (the same rollout weighed both ways):

    python lab/analysis/recipe_reward_factors.py --checkpoint checkpoints/training/lean.pt [--envs 128 --steps 300]

With ``--by-height`` it instead weighs the rollout with the checkpoint's own stage-2 weights (its recipe and any
``--recipe-without``), in the env of its own config, and splits the steps by the EE target's height above the ground:
per band, the mean factor of the named terms and of all negative terms together for each policy, the raw
EE-tracking term, and the arm's EE-tracking reward after the factor (what its gradient sees):

    python lab/analysis/recipe_reward_factors.py --by-height --checkpoint RUN/lean.pt [--terms orientation_heuristic]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


HEIGHT_BANDS: tuple[tuple[float, float], ...] = ((-1.0, 0.0), (0.0, 0.1), (0.1, 0.3), (0.3, 0.5), (0.5, 0.7),
                                                 (0.7, 2.0))
"""--by-height bands of the EE target's height above the ground [m], [low, high): up to above 0.7 m, where the
original's orientation heuristic asks for nose up (error_breakdown.HEIGHT_EDGES stops at 0.3 m, its low targets)."""


def rollout(checkpoint: str, *, envs: int, steps: int, warmup: int, seed: int,
            own_env: bool = False) -> tuple[dict, Any, np.ndarray, np.ndarray]:
    """Run a checkpoint's stochastic policies in a stage-2 CPU env (default EnvConfig, or with ``own_env`` the
    checkpoint's): (checkpoint, env, raw term values (steps, envs, T), height above the ground [m] of the EE target
    each step was rewarded for (steps, envs))."""
    import torch

    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.learning.policy_io import load_policies, loco_input, loco_sees_target, write_cooperative_actions
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.tables.metrics import lpy_to_xyz
    from duetwarp.tables.obs_layout import EE_TARGET_COLUMNS

    ck = load_checkpoint(checkpoint)
    alg = load_policies(ck, "cpu")
    cfg = env_config_from_checkpoint(ck, source=checkpoint) if own_env else EnvConfig()
    env = DuetEnv(str(ck["robot"]), envs, device="cpu", stage=2, cfg=cfg.replace(seed=seed))
    v = env.torch()
    torch.manual_seed(seed)
    lpy = [EE_TARGET_COLUMNS.index(k) for k in ("l", "p", "y")]
    vals, heights = [], []
    loco_t = loco_sees_target(alg.loco.actor_critic)
    with torch.no_grad():
        for t in range(warmup + steps):
            arm = alg.arm.actor_critic.act(v.arm_obs)[0]
            legs = alg.loco.actor_critic.act(loco_input(v.loco_obs, v.arm_obs, loco_t))[0]
            write_cooperative_actions(v, legs, arm)
            target = env.ee_target.numpy()[:, lpy].copy()  # the target this step is rewarded for
            env.step()
            if t >= warmup:
                vals.append(env.term_values.numpy().copy())
                heights.append(lpy_to_xyz(target)[:, 2] + env.cfg.commands.ee_frame_height)
    return ck, env, np.stack(vals), np.stack(heights)


def by_height(checkpoint: str, *, terms: tuple[str, ...] = ("orientation_heuristic", "orientation_control"),
              envs: int = 128, steps: int = 300, warmup: int = 50, seed: int = 0,
              bands: tuple[tuple[float, float], ...] = HEIGHT_BANDS) -> dict:
    """{"bands": [{"band", "n", "<term>_<policy>" factor, "all_negative_<policy>", "ee_tracking",
    "arm_ee_tracking_after_factor"}], ...}: the rollout weighed with the checkpoint's own stage-2 weights."""
    from duetwarp.tables.rewards import TERM_NAMES, parse_weight_overrides, stage_weights

    unknown = [t for t in terms if t not in TERM_NAMES]
    if unknown:
        raise ValueError(f"--terms {', '.join(unknown)}: not reward terms (duetwarp.tables.rewards.TERM_NAMES)")
    ck, env, values, heights = rollout(checkpoint, envs=envs, steps=steps, warmup=warmup, seed=seed, own_env=True)
    w = stage_weights(2, stage2_overrides=parse_weight_overrides(ck["config"].get("stage2_reward_weights", [])))
    dt, sigma = env.dt, env.cfg.rewards.reward_sigma_neg
    ee = TERM_NAMES.index("ee_tracking")
    rows = []
    for lo, hi in bands:
        m = (heights >= lo) & (heights < hi)
        if not m.any():
            continue
        row: dict[str, Any] = {"band": [lo, hi], "n": int(m.sum())}
        v = values[m]  # (n, T)
        for pol, k in (("loco", 0), ("arm", 1)):
            for name in terms:
                i = TERM_NAMES.index(name)
                row[f"{name}_{pol}"] = float(np.exp(np.minimum(w[k, i] * v[:, i] * dt / sigma, 0.0)).mean())
            row[f"all_negative_{pol}"] = float(np.exp(np.minimum(v * w[k] * dt / sigma, 0.0).sum(-1)).mean())
        factor_arm = np.exp(np.minimum(v * w[1] * dt / sigma, 0.0).sum(-1))
        row["ee_tracking"] = float(v[:, ee].mean())
        row["arm_ee_tracking_after_factor"] = float((w[1, ee] * v[:, ee] * factor_arm).mean())
        rows.append(row)
    return {"checkpoint": checkpoint, "iteration": int(ck["iteration"]), "envs": envs, "steps": steps,
            "weights": ck["config"].get("stage2_reward_weights", []), "terms": list(terms), "bands": rows}


def by_height_markdown(res: dict) -> str:
    """The --by-height table."""
    cols = [f"{t}: {p}" for t in res["terms"] for p in ("arm", "loco")] + ["all negative: arm", "all negative: loco"]
    keys = [f"{t}_{p}" for t in res["terms"] for p in ("arm", "loco")] + ["all_negative_arm", "all_negative_loco"]
    lines = ["| target height [m] | steps | " + " | ".join(cols) + " | ee_tracking (raw) | arm's ee_tracking "
             "after the factor |", "|---|---|" + "---|" * (len(cols) + 2)]
    for r in res["bands"]:
        lo, hi = r["band"]
        lines.append(f"| [{lo:+.1f}, {hi:+.1f}) | {r['n']} | " + " | ".join(f"{r[k]:.3f}" for k in keys)
                     + f" | {r['ee_tracking']:.3f} | {r['arm_ee_tracking_after_factor']:.3f} |")
    return "\n".join(lines) + "\n"


def measure(checkpoint: str, *, envs: int = 128, steps: int = 300, warmup: int = 50, seed: int = 0) -> dict:
    """{"terms": {name: {"paper_arm", "original_arm", "paper_loco", "original_loco": mean factor}}, ...}."""
    from duetwarp.config import TrainConfig
    from duetwarp.recipes import apply_recipe
    from duetwarp.tables.rewards import TERM_NAMES, stage_weights

    ck, env, values, _ = rollout(checkpoint, envs=envs, steps=steps, warmup=warmup, seed=seed)
    weights = {}
    for recipe in ("paper", "original"):
        cfg = TrainConfig(recipe=recipe)
        apply_recipe(cfg)
        weights[recipe] = stage_weights(2, stage2_overrides=cfg.stage2_weight_overrides())
    dt, sigma = env.dt, env.cfg.rewards.reward_sigma_neg
    out: dict = {"checkpoint": checkpoint, "iteration": int(ck["iteration"]), "envs": envs, "steps": steps,
                 "terms": {}}
    for i, name in enumerate(TERM_NAMES):
        row = {}
        for recipe, w in weights.items():
            for pol, k in (("loco", 0), ("arm", 1)):
                c = w[k, i] * values[..., i] * dt / sigma  # the term's share of log r (negative part only)
                row[f"{recipe}_{pol}"] = float(np.exp(np.minimum(c, 0.0)).mean()) if (c < 0).any() else None
        out["terms"][name] = row
    for recipe, w in weights.items():  # all negative contributions together (the product of their factors)
        for pol, k in (("loco", 0), ("arm", 1)):
            c = values * w[k] * dt / sigma
            out[f"all_negative_{recipe}_{pol}"] = float(np.exp(np.minimum(c, 0.0).sum(-1)).mean())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=str(REPO / "checkpoints" / "training" / "lean.pt"))
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--out", default=None, help="write the JSON here")
    ap.add_argument("--by-height", action="store_true",
                    help="the checkpoint's own weights and env, split by the EE target's height above the ground")
    ap.add_argument("--terms", nargs="+", default=["orientation_heuristic", "orientation_control"],
                    help="with --by-height: the terms whose factors to give")
    args = ap.parse_args(argv)
    if args.envs < 1 or args.steps < 1:
        print("error: --envs and --steps must be >= 1", file=sys.stderr)
        return 2
    if args.by_height:
        try:
            res = by_height(args.checkpoint, terms=tuple(args.terms), envs=args.envs, steps=args.steps)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(by_height_markdown(res), end="")
        if args.out:
            Path(args.out).write_text(json.dumps(res, indent=1))
        return 0
    res = measure(args.checkpoint, envs=args.envs, steps=args.steps)
    print("| term | paper: arm | original: arm | paper: loco | original: loco |\n|---|---|---|---|---|")
    f = lambda x: "–" if x is None else f"{x:.3f}"  # noqa: E731
    for name, row in res["terms"].items():
        if all(row[k] is None for k in row):
            continue
        print(f"| {name} | {f(row['paper_arm'])} | {f(row['original_arm'])} | {f(row['paper_loco'])} | "
              f"{f(row['original_loco'])} |")
    print(f"| all negative terms | {res['all_negative_paper_arm']:.3f} | {res['all_negative_original_arm']:.3f} | "
          f"{res['all_negative_paper_loco']:.3f} | {res['all_negative_original_loco']:.3f} |")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
