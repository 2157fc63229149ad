"""How often MuJoCo-Warp's line search stops at its iteration cap (``SimConfig.ls_iterations``), and whether a
higher cap changes what the policy does: the shipped policy on the evaluation's env (still mode, sampled targets)
with two caps from the same start, reading the solver's per-world overflow bits after every policy step.

    python lab/analysis/linesearch_cap.py [--checkpoint CK] [--num-envs 32] [--steps 400] [--caps 20 50]
        [--training] --out DIR

Writes DIR/linesearch_cap.json and .md: per cap the share of world-steps whose last substep hit the line-search
cap (and the solver-iteration cap), the wall time per step, and the final EE position / orientation error; and the
largest differences between the caps' trajectories (base height [m], EE error D [m]).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def run(checkpoint: str, cap: int, num_envs: int, steps: int, seed: int, training: bool = False) -> dict:
    """One rollout of the checkpoint on the evaluation env with ls_iterations=cap; per step the overflow bits."""
    import mujoco_warp as mjw
    import torch

    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.learning.policy_io import PolicyAdapter
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import evaluation_env_config
    from duetwarp.tables import metrics as M
    from duetwarp.tables.obs_layout import BASE_COL, EE_LPY

    ck = load_checkpoint(checkpoint)
    trained = env_config_from_checkpoint(ck, source=checkpoint, quiet=True)
    cfg = trained.replace(seed=seed, randomize=True) if training else evaluation_env_config(trained, seed=seed)
    cfg = cfg.replace(sim=cfg.sim.__class__(**{**cfg.sim.__dict__, "ls_iterations": cap}))
    env = DuetEnv(str(ck["robot"]), num_envs, device="cpu", cfg=cfg, stage=2)
    policy = PolicyAdapter(ck, torch.device("cpu"), env.spec.name)
    rng = np.random.default_rng(seed)
    cmds = M.sample_commands(num_envs, M.EVAL_RANGES, rng, mode="move" if training else "still")
    env.reset_all()
    env.set_commands(velocity=np.stack([cmds["vx"], cmds["vy"], cmds["wz"]], 1),
                     ee_lpy_rpy=np.stack([cmds["l"], cmds["p"], cmds["y"],
                                          cmds["roll"], cmds["pitch"], cmds["yaw"]], 1),
                     freeze=True)
    views = env.torch()
    ls_bit, it_bit = int(mjw.OverflowType.LS_ITERATIONS), int(mjw.OverflowType.ITERATIONS)
    ls_hits = it_hits = 0
    base_z, ee_lpy = [], []
    t0 = time.perf_counter()
    for _ in range(steps):
        with torch.no_grad():
            policy(views)
        env.step()
        ov = env.sim.overflow_obs.overflow.numpy()
        ls_hits += int(np.count_nonzero(ov & ls_bit))
        it_hits += int(np.count_nonzero(ov & it_bit))
        base_z.append(env.base_state.numpy()[:, BASE_COL["z"]].copy())
        ee_lpy.append(env.ee_state.numpy()[:, EE_LPY].copy())
    wall = time.perf_counter() - t0
    lpy = np.stack(ee_lpy)
    target = np.stack([cmds["l"], cmds["p"], cmds["y"]], 1)
    xyz = lambda a: np.stack([a[..., 0] * np.cos(a[..., 1]) * np.cos(a[..., 2]),  # noqa: E731
                              a[..., 0] * np.cos(a[..., 1]) * np.sin(a[..., 2]), a[..., 0] * np.sin(a[..., 1])], -1)
    d = np.linalg.norm(xyz(lpy) - xyz(target)[None], axis=-1)
    return {"cap": cap, "ls_cap_share": ls_hits / (steps * num_envs), "solver_cap_share": it_hits / (steps * num_envs),
            "step_ms": 1e3 * wall / steps, "final_D_mean_m": float(d[-1].mean()), "D": d, "base_z": np.stack(base_z)}


def main(argv: list[str] | None = None) -> int:
    """CLI entry."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint",
                    default=str(Path(__file__).resolve().parents[2] / "checkpoints" / "go1_arx5_roboduet.pt"))
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--caps", type=int, nargs="+", default=[20, 50])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--training", action="store_true",
                    help="the training env instead: domain randomization and pushes of the checkpoint's config, "
                         "move mode")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    runs = [run(args.checkpoint, c, args.num_envs, args.steps, args.seed, args.training) for c in args.caps]
    ref = runs[0]
    rows = []
    for r in runs:
        rows.append({k: r[k] for k in ("cap", "ls_cap_share", "solver_cap_share", "step_ms", "final_D_mean_m")}
                    | {"max_abs_base_z_diff_m": float(np.abs(r["base_z"] - ref["base_z"]).max()),
                       "max_abs_D_diff_m": float(np.abs(r["D"] - ref["D"]).max()),
                       "final_D_diff_mean_m": float(np.abs(r["D"][-1] - ref["D"][-1]).mean())})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"checkpoint": args.checkpoint, "num_envs": args.num_envs, "steps": args.steps, "seed": args.seed,
            "env": "training (randomized, pushes, move mode)" if args.training else "evaluation (still mode)",
            "note": "overflow bits are read after each policy step: they flag its last physics substep (of 4)"}
    (out / "linesearch_cap.json").write_text(json.dumps({**meta, "runs": rows}, indent=1))
    lines = ["| ls_iterations | line-search cap hit [% of world-steps] | solver cap hit [%] | step [ms] | "
             "final D [m] | max |Δ base z| vs first [m] | max |Δ D| vs first [m] | mean |Δ final D| [m] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['cap']} | {100 * r['ls_cap_share']:.2f} | {100 * r['solver_cap_share']:.2f} | "
                     f"{r['step_ms']:.1f} | "
                     f"{r['final_D_mean_m']:.4f} | {r['max_abs_base_z_diff_m']:.4f} | {r['max_abs_D_diff_m']:.4f} | "
                     f"{r['final_D_diff_mean_m']:.4f} |")
    (out / "linesearch_cap.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
