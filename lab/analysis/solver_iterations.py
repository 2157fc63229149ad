"""MuJoCo-Warp's Newton-solver iterations per world and substep during evaluation batches.

On CUDA, MJWarp runs its solver iterations in ``wp.capture_while`` until every world of the batch has converged
(at most ``SimConfig.iterations``), so a substep costs what its slowest world needs: one world that never converges
makes the whole batch run the cap. This diagnostic runs evaluation batches (``duetwarp.evaluation.protocol.run_batch``,
the protocol of ``evaluate.py``) of the checkpoint's policy or a model-based baseline and records ``solver_niter``
of every world after every policy step, i.e. of the last of its ``decimation`` substeps (the step is one captured
graph; a host copy per step, so the wall times here are not the evaluation's). Per batch it reports the mean
iterations per world and recorded substep, the mean over substeps of the slowest world's iterations, how often
the slowest world sat at the cap and how many worlds ever reached it:

    python lab/analysis/solver_iterations.py --baseline fb_ik --mode move --num-envs 256 --batches 4 --device cpu
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

DEFAULT_CHECKPOINT = REPO / "checkpoints" / "go1_arx5_roboduet.pt"
"""The shipped policy (its loco actor drives the baselines' legs)."""


def iteration_stats(niter: np.ndarray, cap: int) -> dict[str, float]:
    """Statistics of solver iterations niter (substeps, worlds) [-] against the iteration cap [-]."""
    slowest = niter.max(axis=1)
    return {"mean_niter": float(niter.mean()), "mean_slowest_world": float(slowest.mean()),
            "max_niter": int(niter.max()), "p99_niter": float(np.percentile(niter, 99)),
            "substeps_slowest_at_cap": float((slowest >= cap).mean()),
            "world_substeps_at_cap": float((niter >= cap).mean()),
            "worlds_ever_at_cap": int((niter >= cap).any(axis=0).sum())}


def run(checkpoint: str, *, baseline: str = "none", mode: str = "move", num_envs: int = 256, batches: int = 1,
        device: str = "cpu", seed: int = 0, ik_thresholds: str | None = None) -> dict[str, Any]:
    """Evaluation batches of num_envs targets (metrics.sample_commands, seed) with the solver's iterations recorded;
    returns {'cap', 'recorded_substeps_per_batch' (one per policy step), 'batches': [iteration_stats, wall_s,
    self_collision % per batch], ...}."""
    from duetwarp.evaluation import protocol as E
    from duetwarp.tables import metrics as M
    from duetwarp.evaluation.baselines import BaselineConfig, thresholds_from_results
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.simulation.env_config import evaluation_env_config

    if num_envs < 1 or batches < 1:
        raise ValueError("--num-envs and --batches must be >= 1")
    ck = load_checkpoint(checkpoint)
    cfg = None
    if baseline != "none":
        kw: dict[str, float] = {}
        if ik_thresholds:
            kw["ik_max_distance"], kw["ik_max_angle"] = thresholds_from_results(ik_thresholds)
        cfg = BaselineConfig(kind=baseline, **kw)
    env = DuetEnv(str(ck["robot"]), num_envs, device=device, stage=2,
                  cfg=evaluation_env_config(env_config_from_checkpoint(ck, source=checkpoint), seed=0))
    policy = E.build_policy(env, ck, cfg)
    solver, cap = env.sim.solver, int(env.sim.cfg.iterations)
    record: list[np.ndarray] = []
    env_step = env.step  # the captured step graph: the hook reads the last of its substeps

    def recording_step() -> None:
        """The env's step, then a host copy of every world's iteration count in its last substep."""
        env_step()
        record.append(solver.mjw_data.solver_niter.numpy().copy())

    env.step = recording_step
    rng = np.random.default_rng(seed)
    cmds = M.sample_commands(num_envs * batches, M.EVAL_RANGES, rng, mode=mode)
    rows = []
    for b in range(batches):
        record.clear()
        t0 = time.perf_counter()
        idx = np.arange(b * num_envs, (b + 1) * num_envs)
        res = E.run_batch(env, policy, {k: v[idx] for k, v in cmds.items()}, E.EvalProtocol(), rng)
        rows.append({"batch": b, "wall_s": time.perf_counter() - t0,
                     "self_collision": float(100.0 * res["self_collision"].mean()),
                     **iteration_stats(np.stack(record), cap)})
    return {"checkpoint": str(checkpoint), "baseline": baseline, "mode": mode, "num_envs": num_envs,
            "device": device, "seed": seed, "cap": cap, "recorded_substeps_per_batch": len(record), "batches": rows}


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run, print one JSON line per batch and write --out; bad input: one line, exit code 2."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="policy (or the baselines' loco actor)")
    ap.add_argument("--baseline", choices=("none", "fb_ik", "afb_id"), default="none")
    ap.add_argument("--mode", choices=("still", "move"), default="move")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--batches", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ik-thresholds", default=None, help="RoboDuet eval.json for the baselines' IK thresholds")
    ap.add_argument("--out", default=None, help="JSON file to write")
    a = ap.parse_args(argv)
    from duetwarp.evaluation.baselines import BaselineError
    from duetwarp.cli import CliError, check_output_file
    from duetwarp.checkpoint import CheckpointError

    try:
        if not Path(a.checkpoint).is_file():
            raise CliError(f"checkpoint not found: {a.checkpoint}")
        if a.out:
            check_output_file(a.out, "--out", (".json",))
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        res = run(a.checkpoint, baseline=a.baseline, mode=a.mode, num_envs=a.num_envs, batches=a.batches,
                  device=a.device, seed=a.seed, ik_thresholds=a.ik_thresholds)
    except (ValueError, BaselineError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for row in res["batches"]:
        print(json.dumps(row))
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
