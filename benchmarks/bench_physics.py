"""Raw physics throughput: N worlds of a robot, PD standing, `decimation` substeps per policy step, graph-captured.

Usage: python benchmarks/bench_physics.py --robot go1_arx5 --num-envs 1024 4096 16384 --out out.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import warp as wp


def bench(robot: str, num_envs: int, device: str, steps: int) -> dict:
    """Build, capture and time `steps` policy steps; return a result row."""
    import newton

    from duetwarp.robot_spec import get_robot
    from duetwarp.sim import DuetSim

    t0 = time.perf_counter()
    sim = DuetSim(get_robot(robot), num_envs, device=device)
    build_s = time.perf_counter() - t0
    graph = sim.capture()
    for _ in range(10):
        wp.capture_launch(graph)
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    for _ in range(steps):
        wp.capture_launch(graph)
    wp.synchronize_device(sim.device)
    dt = time.perf_counter() - t0
    z = sim.state_0.joint_q.numpy().reshape(num_envs, -1)[:, 2]
    mem = None
    if sim.device.startswith("cuda"):
        free, total = wp.get_device(sim.device).free_memory, wp.get_device(sim.device).total_memory
        mem = total - free
    return {
        "robot": robot,
        "num_envs": num_envs,
        "device": wp.get_device(sim.device).name,
        "policy_steps_per_s": num_envs * steps / dt,
        "physics_steps_per_s": num_envs * steps * sim.cfg.decimation / dt,
        "step_ms": 1000 * dt / steps,
        "build_s": build_s,
        "overflow_worlds": sim.overflow_count(),
        "finite": bool(np.all(np.isfinite(z))),
        "mean_height_m": float(np.mean(z)),
        "device_mem_used_bytes": mem,
        "njmax": sim.cfg.njmax,
        "nconmax": sim.cfg.nconmax,
        "newton": newton.__version__,
        "warp": wp.__version__,
    }


def main() -> None:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robot", default="go1_arx5")
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384])
    ap.add_argument("--device", default=None)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rows = []
    for n in a.num_envs:
        r = bench(a.robot, n, a.device, a.steps)
        rows.append(r)
        print(json.dumps(r), flush=True)
        if a.out:
            with open(a.out, "w") as f:
                json.dump({"host": platform.node(), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
