"""How much each reward term scales a policy's reward under the paper and the original recipes (CPU measurement).

The reward of each policy is r_pos * exp(sum_neg w v dt / 0.02) = r_pos * prod_i exp(w_i v_i dt / 0.02) for the
negative terms (docs/CONVENTIONS.md), so exp(w_i v_i dt / 0.02) is the factor term i multiplies the positive
reward by. This runs a checkpoint's policies with their *stochastic* actions (as in training) in a stage-2 env with
resampled targets, records every raw term value per step and env, and prints, per term with a negative contribution,
the mean factor under each recipe's arm-policy weights and the loco ones (the same rollout weighed both ways):

    python lab/analysis/recipe_reward_factors.py --checkpoint checkpoints/training/lean.pt [--envs 128 --steps 300]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def measure(checkpoint: str, *, envs: int = 128, steps: int = 300, warmup: int = 50, seed: int = 0) -> dict:
    """{"terms": {name: {"paper_arm", "original_arm", "paper_loco", "original_loco": mean factor}}, ...}."""
    import torch

    from duetwarp.config import TrainConfig
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.learning.policy_io import load_policies, loco_input, loco_sees_target, write_cooperative_actions
    from duetwarp.recipes import apply_recipe
    from duetwarp.tables.rewards import TERM_NAMES, stage_weights
    from duetwarp.checkpoint import load_checkpoint

    ck = load_checkpoint(checkpoint)
    alg = load_policies(ck, "cpu")
    env = DuetEnv(str(ck["robot"]), envs, device="cpu", stage=2, cfg=EnvConfig().replace(seed=seed))
    v = env.torch()
    torch.manual_seed(seed)
    vals = []
    loco_t = loco_sees_target(alg.loco.actor_critic)
    with torch.no_grad():
        for t in range(warmup + steps):
            arm = alg.arm.actor_critic.act(v.arm_obs)[0]
            legs = alg.loco.actor_critic.act(loco_input(v.loco_obs, v.arm_obs, loco_t))[0]
            write_cooperative_actions(v, legs, arm)
            env.step()
            if t >= warmup:
                vals.append(env.term_values.numpy().copy())
    values = np.stack(vals)  # (steps, envs, T)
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
    args = ap.parse_args(argv)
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
