"""Multi-GPU scaling and learning-curve parity (issue 7), one command:

  python benchmarks/scaling.py --gpus 2 --num-envs 4096 --iterations 60 --out runs/scaling

Three training runs of the same robot/variant/seed, each `--iterations` PPO iterations:

  single    1 process,           num_envs per process   -> env-steps/s of one GPU
  multi     torchrun, G ranks,   num_envs per rank      -> env-steps/s of G GPUs (same per-GPU load)
  big       1 process,           G x num_envs           -> the single-GPU run with multi's total batch

Scaling efficiency = steps/s(multi) / (G x steps/s(single)). Parity compares the learning curves of multi
and big (same total batch per update, different processes/seeds per env copy): per-iteration mean loco
reward and velocity-tracking term, their final-window means and the mean absolute curve gap. The first
`--skip` iterations (warm-up, CUDA-graph capture) are left out of the throughput means. Writes
`scaling.json` and, with matplotlib, `scaling.png` to --out. Runs on CPU too (`--device cpu`, gloo).
NCCL's NVLink multicast stays off (NCCL_NVLS_ENABLE=0) as the device notes require.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # source checkout without install
from duetwarp.ppo.distributed import free_port  # noqa: E402
CURVE_KEYS = ("loco_reward", "term/tracking_lin_vel", "arm_reward", "term/ee_tracking")


def read_metrics(run_dir: Path) -> list[dict]:
    """Rows of a run's metrics.jsonl (one per iteration, written by rank 0)."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.jsonl in {run_dir} (did the run fail?)")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def throughput(rows: list[dict], skip: int) -> dict:
    """Mean env-steps/s (all ranks together, as the runner logs it) and time split after `skip` iterations."""
    use = rows[skip:] or rows
    n = len(use)
    return {"iterations": n,
            "env_steps_per_s": sum(r["env_steps_per_s"] for r in use) / n,
            "collect_s": sum(r["collect_s"] for r in use) / n,
            "learn_s": sum(r["learn_s"] for r in use) / n}


def curve_gap(a: list[dict], b: list[dict], key: str, window: int) -> dict | None:
    """Final-window means of `key` in two runs and their mean absolute per-iteration gap (None if absent)."""
    xa = [r[key] for r in a if key in r]
    xb = [r[key] for r in b if key in r]
    m = min(len(xa), len(xb))
    if m == 0:
        return None
    xa, xb = xa[:m], xb[:m]
    w = max(1, min(window, m))
    return {"final_a": sum(xa[-w:]) / w, "final_b": sum(xb[-w:]) / w,
            "mean_abs_gap": sum(abs(p - q) for p, q in zip(xa, xb)) / m, "iterations": m}


def scaling_summary(single: list[dict], multi: list[dict], big: list[dict], gpus: int, skip: int,
                    window: int = 10) -> dict:
    """Throughput of the three runs, scaling efficiency and multi-vs-big curve parity."""
    t1, tg, tb = throughput(single, skip), throughput(multi, skip), throughput(big, skip)
    return {"single": t1, "multi": tg, "big": tb,
            "scaling_efficiency": tg["env_steps_per_s"] / (gpus * t1["env_steps_per_s"]),
            "parity_multi_vs_big": {k: curve_gap(multi, big, k, window) for k in CURVE_KEYS
                                    if curve_gap(multi, big, k, window) is not None}}


def _train_cmd(args: argparse.Namespace, run_dir: Path, num_envs: int, ranks: int) -> list[str]:
    """The train.py command line of one run (torchrun for ranks > 1)."""
    train = [str(REPO / "train.py"), "--robot", args.robot, "--variant", args.variant, "--device", args.device,
             "--num-envs", str(num_envs), "--seed", str(args.seed), "--run-dir", str(run_dir),
             "--max-iterations", str(args.iterations), "--save-interval", str(10**6), "--no-tensorboard",
             "--log-interval", "10",
             "--no-cuda-graphs", *args.extra]  # the update is eager under torchrun: all three runs alike
    if ranks == 1:
        return [sys.executable, *train]
    return [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", str(ranks),
            "--master_addr", "127.0.0.1", "--master_port", str(free_port()), *train]


def _run(cmd: list[str], log: Path, timeout: float) -> float:
    """Run one training command, teeing its output to log; returns the wall time [s]; raises on failure."""
    env = dict(os.environ, NCCL_NVLS_ENABLE=os.environ.get("NCCL_NVLS_ENABLE", "0"))
    t0 = time.perf_counter()
    with open(log, "w") as f:
        p = subprocess.run(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT, timeout=timeout)
    if p.returncode != 0:
        tail = log.read_text()[-2000:]
        raise RuntimeError(f"run failed (exit {p.returncode}): {' '.join(cmd[:6])} ...\n{tail}")
    return time.perf_counter() - t0


def plot(summary_rows: dict[str, list[dict]], out: Path) -> Path | None:
    """Learning curves of the three runs (loco reward, velocity tracking) to a PNG; None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for name, rows in summary_rows.items():
        it = [r["iteration"] for r in rows]
        axes[0].plot(it, [r.get("loco_reward", float("nan")) for r in rows], label=name)
        axes[1].plot(it, [r.get("term/tracking_lin_vel", float("nan")) for r in rows], label=name)
    axes[0].set(xlabel="iteration", ylabel="mean loco reward per step")
    axes[1].set(xlabel="iteration", ylabel="v_xy tracking term (max 1)")
    axes[0].legend()
    fig.tight_layout()
    path = out / "scaling.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gpus", type=int, default=2, help="ranks of the multi run (GPUs on CUDA)")
    ap.add_argument("--num-envs", type=int, default=4096, help="envs per process/rank")
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--skip", type=int, default=3, help="warm-up iterations left out of the throughput means")
    ap.add_argument("--robot", default="go1_arx5")
    ap.add_argument("--variant", default="roboduet")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", nargs="+", default=["single", "multi", "big"], choices=["single", "multi", "big"])
    ap.add_argument("--timeout", type=float, default=3600.0, help="per run [s]")
    ap.add_argument("--out", default="runs/scaling")
    ap.add_argument("extra", nargs="*",
                    help="extra train.py flags after --, e.g. -- --tf32 (all runs start from --no-cuda-graphs)")
    args = ap.parse_args(argv)
    if args.gpus < 2:
        ap.error("--gpus must be >= 2")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plan = {"single": (args.num_envs, 1), "multi": (args.num_envs, args.gpus), "big": (args.num_envs * args.gpus, 1)}
    rows: dict[str, list[dict]] = {}
    wall: dict[str, float] = {}
    for name in args.runs:
        run_dir = out / name
        shutil.rmtree(run_dir, ignore_errors=True)
        n, ranks = plan[name]
        try:
            wall[name] = _run(_train_cmd(args, run_dir, n, ranks), out / f"{name}.log", args.timeout)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        rows[name] = read_metrics(run_dir)
        print(f"{name}: {throughput(rows[name], args.skip)['env_steps_per_s']:.0f} env-steps/s "
              f"({n} envs x {ranks} process(es), {wall[name]:.0f} s)", flush=True)
    result = {"config": {k: v for k, v in vars(args).items()}, "wall_s": wall}
    if all(k in rows for k in ("single", "multi", "big")):
        result.update(scaling_summary(rows["single"], rows["multi"], rows["big"], args.gpus, args.skip))
        print(f"scaling efficiency ({args.gpus} ranks): {result['scaling_efficiency']:.3f}")
        for k, v in result["parity_multi_vs_big"].items():
            print(f"{k}: final multi {v['final_a']:.4f} vs big {v['final_b']:.4f}, "
                  f"mean |gap| {v['mean_abs_gap']:.4f}")
    else:
        result.update({k: throughput(v, args.skip) for k, v in rows.items()})
    (out / "scaling.json").write_text(json.dumps(result, indent=1))
    png = plot(rows, out)
    print(f"wrote {out / 'scaling.json'}" + (f" and {png}" if png else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
