"""Throughput suite, one process, same robot and env count, side by side:

  physics   raw SolverMuJoCo, PD standing, decimation substeps, graph-captured (the baseline)
  env       DuetEnv step with random actions (physics + all kernels + resets), graph-captured
  rollout   env step + both policies' inference (stage 2)
  train     full PPO iteration (collection + update of both policies), stage 2, with the time split
  eval      the evaluation protocol (4 s reach + 2 s window + 2 s push per sample, still + move), samples/s

Usage: python benchmarks/suite.py --num-envs 1024 4096 16384 --out bench.json [--parts physics env rollout train]
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import time

import numpy as np
import torch
import warp as wp


def _sync(device: str) -> None:
    """Wait for Warp and torch work on device."""
    wp.synchronize_device(device)
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def bench_physics(robot: str, n: int, device: str | None, steps: int, random_targets: bool = False,
                  **sim_overrides) -> dict:
    """Raw physics policy-steps/s (PD standing; with random_targets the leg/arm PD targets get fresh Gaussian
    offsets every policy step, std 0.075 rad = the env's 0.25 action scale x 0.3 random-action std)."""
    from duetwarp.tables.robot_spec import get_robot
    from duetwarp.simulation.env_config import SimConfig
    from duetwarp.simulation.physics import DuetSim

    sim = DuetSim(get_robot(robot), n, device=device, cfg=SimConfig(**sim_overrides))
    g = sim.capture()
    tgt = sim.torch_views()["joint_target_q"]
    lay = sim.layout
    cols = torch.as_tensor(np.concatenate([lay.leg_coord, lay.arm_coord]), device=tgt.device)
    base = tgt[:, cols].clone()
    gen = torch.Generator(device=tgt.device).manual_seed(0)
    noise = [0.075 * torch.randn(base.shape, device=tgt.device, generator=gen) for _ in range(8)]

    def launch(i: int) -> None:
        if random_targets:
            tgt[:, cols] = base + noise[i % 8]
        wp.capture_launch(g)

    for i in range(10):
        launch(i)
    _sync(sim.device)
    t0 = time.perf_counter()
    for i in range(steps):
        launch(i)
    _sync(sim.device)
    dt = time.perf_counter() - t0
    res = {"steps_per_s": n * steps / dt, "step_ms": 1e3 * dt / steps, "overflow_worlds": sim.overflow_count()}
    del sim, g
    return res


def check_standing(robot: str, n: int, device: str | None) -> dict:
    """PD standing for 2 s of sim time on the device: finite state and trunk-height statistics."""
    from duetwarp.tables.robot_spec import get_robot
    from duetwarp.simulation.physics import DuetSim

    sim = DuetSim(get_robot(robot), n, device=device)
    g = sim.capture()
    for _ in range(int(round(2.0 / (sim.cfg.dt * sim.cfg.decimation))) - 2):
        wp.capture_launch(g)
    z = sim.state_0.joint_q.numpy().reshape(n, -1)[:, 2]
    return {"robot": robot, "num_envs": n, "finite": bool(np.all(np.isfinite(sim.state_0.joint_q.numpy()))),
            "height_mean_m": float(np.mean(z)), "height_min_m": float(np.min(z)), "height_max_m": float(np.max(z)),
            "overflow_worlds": sim.overflow_count()}


def bench_env(robot: str, n: int, device: str | None, steps: int, *, profile: bool = True, action_std: float = 0.3,
              **env_overrides) -> dict:
    """DuetEnv step with random actions of std action_std (stage 2, so every kernel and the arm are active);
    action_std=0 holds the default pose, the same physics workload as the PD-standing baseline."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig

    on_cuda = wp.get_device(device).is_cuda
    mem0 = wp.get_mempool_used_mem_current(device) if on_cuda else 0
    env = DuetEnv(robot, n, device=device, stage=2, cfg=EnvConfig(**env_overrides))
    warp_bytes = (wp.get_mempool_used_mem_current(device) - mem0) if on_cuda else None
    v = env.torch()
    gen = torch.Generator(device=v.leg_actions.device).manual_seed(0)
    la = torch.randn(steps, n, 12, device=v.leg_actions.device, generator=gen) * action_std
    aa = torch.randn(steps, n, 8, device=v.leg_actions.device, generator=gen) * action_std
    for i in range(10):
        v.leg_actions.copy_(la[i % steps])
        v.arm_actions.copy_(aa[i % steps])
        env.step()
    _sync(env.device)
    t0 = time.perf_counter()
    for i in range(steps):
        v.leg_actions.copy_(la[i])
        v.arm_actions.copy_(aa[i])
        env.step()
    _sync(env.device)
    dt = time.perf_counter() - t0
    st = env.pop_episode_stats()
    return {"steps_per_s": n * steps / dt, "step_ms": 1e3 * dt / steps, "nan_resets": st["nan_resets"],
            "warp_bytes_per_env": None if warp_bytes is None else warp_bytes / n,
            "overflow_worlds": int(np.count_nonzero(env.observables.overflow.numpy())),
            **({"eager_phase_ms": env.profile_step(10), **kernel_profile(env)} if profile else {})}


def kernel_profile(env, steps: int = 10, top: int = 20) -> dict:
    """GPU kernel time per step [ms] of each env phase (uncaptured launches timed by Warp's CUDA activity timer,
    so launch overhead is excluded) and the top kernels by time; empty on the CPU."""
    if not str(env.device).startswith("cuda"):
        return {}
    phases = env.step_phases()
    per_phase, per_kernel = {}, {}
    with wp.ScopedDevice(env.device):
        for name, fn in phases.items():
            wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
            for _ in range(steps):
                fn()
            res = wp.timing_end()
            per_phase[name] = sum(r.elapsed for r in res) / steps
            for r in res:
                key = f"{name}:{r.name}"
                per_kernel[key] = per_kernel.get(key, 0.0) + r.elapsed / steps
    top_k = dict(sorted(per_kernel.items(), key=lambda kv: -kv[1])[:top])
    return {"gpu_phase_ms": per_phase, "top_kernels_ms": top_k}


def bench_train(robot: str, n: int, device: str | None, iterations: int, parts: list[str],
                cuda_graphs: bool = False, tf32: bool = False) -> dict:
    """Rollout with inference and full training iterations (stage 2, cooperative RoboDuet)."""
    from duetwarp.config import TrainConfig
    from duetwarp.learning.runner import Runner

    cfg = TrainConfig.from_settings(robot=robot, variant="cooperated", num_envs=n, device=device or "auto",
                      run_dir="/tmp/duetwarp_bench", tensorboard=False, save_interval=10**9,
                      cuda_graphs=cuda_graphs, tf32=tf32)
    r = Runner(cfg, quiet=True)
    out = {}
    r.iterate()  # warm-up (torch kernels, allocator)
    if "rollout" in parts:
        _sync(r.device)
        t0 = time.perf_counter()
        for _ in range(iterations):
            r.collect()
            r.alg.loco.storage.clear()
            r.alg.arm.storage.clear()
        _sync(r.device)
        dt = time.perf_counter() - t0
        out["rollout"] = {"steps_per_s": n * cfg.steps_per_env * iterations / dt}
    if "train" in parts:
        col, learn = [], []
        t0 = time.perf_counter()
        for _ in range(iterations):
            s = r.iterate()
            col.append(s["collect_s"])
            learn.append(s["learn_s"])
        dt = time.perf_counter() - t0
        out["train"] = {"steps_per_s": n * cfg.steps_per_env * iterations / dt,
                        "collect_s": float(np.mean(col)), "learn_s": float(np.mean(learn)),
                        "iteration_s": dt / iterations}
    return out


def bench_eval(checkpoint: str, n: int, device: str | None, batches: int = 1) -> dict:
    """Evaluation protocol throughput: `batches` batches of n samples per mode (still + move), samples/s."""
    from duetwarp.evaluation.protocol import evaluate

    res = evaluate(checkpoint, samples=n * batches, modes=("still", "move"), device=device, num_envs=n,
                   progress=None)
    return {"samples_per_s": res["samples_per_s"], "elapsed_s": res["elapsed_s"], "samples": 2 * n * batches,
            "seconds_per_200k_both_modes": 2 * 200_000 / res["samples_per_s"]}


def main() -> None:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robot", default="go1_arx5")
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384])
    ap.add_argument("--device", default=None)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--parts", nargs="+", default=["physics", "env", "rollout", "train"],
                    help="any of physics env rollout train eval")
    ap.add_argument("--eval-checkpoint", default="checkpoints/training/lean.pt",
                    help="policy for the eval part (the protocol's cost does not depend on its quality)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--cuda-graphs", action="store_true",
                    help="also measure rollout and training with --cuda-graphs (graphed sampling + whole PPO update)")
    ap.add_argument("--env-ab", action="store_true",
                    help="A/B rows: env with zero actions, reset always run, 256-thread blocks; physics with random "
                         "PD targets (20 and 10 solver iterations)")
    ap.add_argument("--tf32", action="store_true", help="with --cuda-graphs: also measure it with TF32 matmuls")
    ap.add_argument("--stand-robots", nargs="*", default=[], help="also check PD standing of these robots (2 s)")
    ap.add_argument("--verbose", action="store_true", help="show Warp's banner and per-module load lines")
    a = ap.parse_args()
    from duetwarp.cli import configure_output

    configure_output(a.verbose)  # Warp's per-module "load on device" lines only with --verbose (as train.py)
    import newton

    dev = a.device or ("cuda:0" if wp.get_cuda_device_count() else "cpu")
    dev_name = wp.get_device(dev).name
    meta = {"host": platform.node(), "device": dev_name, "warp": wp.__version__, "newton": newton.__version__,
            "torch": torch.__version__, "date": time.strftime("%Y-%m-%d"), "robot": a.robot}
    rows: list[dict] = []
    stand: list[dict] = []

    def save() -> None:
        """Write everything measured so far (after every part, so a cut-off run keeps its results)."""
        if a.out:
            with open(a.out, "w") as f:
                json.dump({"meta": meta, "standing": stand, "rows": rows}, f, indent=1)

    for r in a.stand_robots:
        stand.append(check_standing(r, 1024, a.device))
        print(json.dumps(stand[-1]), flush=True)
        save()
    for n in a.num_envs:
        row: dict = {"num_envs": n}
        rows.append(row)
        if torch.cuda.is_available():
            torch.cuda.reset_peak_memory_stats()
        tasks: list[tuple[str, object]] = []
        if "physics" in a.parts:
            tasks.append(("physics", lambda: bench_physics(a.robot, n, a.device, a.steps)))
        if "env" in a.parts:
            tasks.append(("env", lambda: bench_env(a.robot, n, a.device, a.steps)))
        train_parts = [p for p in ("rollout", "train") if p in a.parts]
        if train_parts:  # eager first: a failed graph capture would leave torch's CUDA RNG unusable after it
            tasks.append(("*", lambda: bench_train(a.robot, n, a.device, a.iterations, train_parts)))
        if train_parts and a.cuda_graphs:
            tasks.append(("*_cuda_graphs", lambda: bench_train(a.robot, n, a.device, a.iterations, train_parts,
                                                               cuda_graphs=True)))
            if a.tf32 and "train" in a.parts:
                tasks.append(("train_cuda_graphs_tf32", lambda: bench_train(
                    a.robot, n, a.device, a.iterations, ["train"], cuda_graphs=True, tf32=True)["train"]))
        if "eval" in a.parts:
            tasks.append(("eval", lambda: bench_eval(a.eval_checkpoint, n, a.device)))
        if a.env_ab:
            if "physics" in a.parts:
                tasks.append(("physics_random_targets", lambda: bench_physics(
                    a.robot, n, a.device, a.steps, random_targets=True)))
            if "env" in a.parts:
                tasks.append(("env_zero_actions", lambda: bench_env(
                    a.robot, n, a.device, a.steps, profile=False, action_std=0.0)))
                tasks.append(("env_unconditional_reset", lambda: bench_env(
                    a.robot, n, a.device, a.steps, profile=False, conditional_reset=False)))
                tasks.append(("env_block256", lambda: bench_env(
                    a.robot, n, a.device, a.steps, profile=False, kernel_block_dim=256)))
            if "physics" in a.parts:
                tasks.append(("physics_random_targets_it10", lambda: bench_physics(
                    a.robot, n, a.device, a.steps, random_targets=True, iterations=10, ls_iterations=10)))
        for name, fn in tasks:
            t0 = time.perf_counter()
            try:
                res = fn()
            except Exception as exc:  # keep measuring the other parts; the error is recorded
                res = {"error": f"{type(exc).__name__}: {exc}"[:500]}
                if name.startswith("*"):
                    res = {"train": res}
            if name.startswith("*"):
                row.update({name.replace("*", k): v for k, v in res.items()})
            else:
                row[name] = res
            row.setdefault("wall_s", {})[name] = round(time.perf_counter() - t0, 1)
            base = row.get("physics", {}).get("steps_per_s")
            for v in row.values():
                if base and isinstance(v, dict) and "steps_per_s" in v:
                    v["ratio_to_physics"] = v["steps_per_s"] / base
            if a.device is None and wp.get_cuda_device_count():
                row["max_mem_allocated_torch_bytes"] = torch.cuda.max_memory_allocated()
                row["torch_peak_bytes_per_env"] = row["max_mem_allocated_torch_bytes"] / n
            save()
            print(n, name, json.dumps(res)[:300], flush=True)
            gc.collect()  # free this part's env/runner before the next part measures its memory and captures
            _sync(dev)


if __name__ == "__main__":
    main()
