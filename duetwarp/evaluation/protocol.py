"""The paper's evaluation protocol on DuetEnv: sampled targets, 4 s to reach, errors averaged over the
next 2 s, then a 10-20 N base push for 2 s for the survival rate; metrics from duetwarp.tables.metrics."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
import warp as wp

from duetwarp.ppo.arm_fk import included_angles
from duetwarp.tables import metrics as M
from duetwarp.tables.obs_layout import BASE_COL, BASE_VEL_COLS, EE_LPY, EE_ROT6D
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig, evaluation_env_config  # noqa: F401  (EnvConfig: old import path)
from duetwarp.learning.policy_io import CheckpointError, PolicyAdapter  # noqa: F401  (CheckpointError: old import path)
from duetwarp.checkpoint import env_config_from_checkpoint, env_config_source, load_checkpoint


@dataclass(frozen=True)
class EvalProtocol:
    """Timing and disturbance of one evaluation sample (the paper's Metrics section)."""

    reach_s: float = 4.0
    """Time allowed to reach the target [s]."""
    measure_s: float = 2.0
    """Window over which the errors are averaged [s]."""
    push_s: float = 2.0
    """Duration of the survival push [s] (after the measurement window)."""
    push_force: tuple[float, float] = (10.0, 20.0)
    """Push magnitude range [N], horizontal, random direction, on the base COM."""
    survival_height: float = M.SURVIVAL_HEIGHT
    """A sample survives if the trunk stays above this height [m] during the push."""


def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """(..., 6) first two rotation-matrix columns -> (..., 3, 3) rotation matrices (Gram-Schmidt, columns x y z)."""
    a, b = r6[..., 0:3], r6[..., 3:6]
    x = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / torch.linalg.vector_norm(b, dim=-1, keepdim=True)
    return torch.stack([x, y, torch.linalg.cross(x, y, dim=-1)], dim=-1)


def _wrap(a: torch.Tensor) -> torch.Tensor:
    """Angles (rad) to [-pi, pi), as metrics.wrap_to_pi."""
    return torch.remainder(a + torch.pi, 2 * torch.pi) - torch.pi


def lpy_to_xyz(lpy: torch.Tensor) -> torch.Tensor:
    """Spherical (l m, p rad, y rad) (..., 3) -> Cartesian (..., 3) m, as metrics.lpy_to_xyz."""
    l, p, y = lpy.unbind(-1)
    return torch.stack([l * torch.cos(p) * torch.cos(y), l * torch.cos(p) * torch.sin(y), l * torch.sin(p)], -1)


def rotation_angle(ra: torch.Tensor, rb: torch.Tensor) -> torch.Tensor:
    """Angle [rad] (...,) of the rotation from ra to rb (..., 3, 3), i.e. of ra^T rb: the quaternion geodesic
    distance (atan2 form, exact near 0 and pi)."""
    rel = ra.transpose(-1, -2) @ rb
    sin_axis = torch.stack([rel[..., 2, 1] - rel[..., 1, 2], rel[..., 0, 2] - rel[..., 2, 0],
                            rel[..., 1, 0] - rel[..., 0, 1]], dim=-1)
    two_cos = rel[..., 0, 0] + rel[..., 1, 1] + rel[..., 2, 2] - 1.0  # |sin_axis| = 2 sin(angle), this 2 cos(angle)
    return torch.atan2(torch.linalg.vector_norm(sin_axis, dim=-1), two_cos)


def window_errors(win_vel: torch.Tensor, win_ee: torch.Tensor, target_vel: torch.Tensor, target_lpy: torch.Tensor,
                  target_rot: torch.Tensor, u: Sequence[float] = M.THETA_AXIS) -> dict[str, torch.Tensor]:
    """Per-sample errors averaged over the measurement window, computed where the tensors live (float64).

    win_vel (T, n, 3): achieved [v_x, v_y (m/s), omega_z (rad/s)] in the base frame; win_ee (T, n, 12): EE
    state [l (m), p, y (rad), alpha, beta, gamma (rad, not read here), 6D orientation = first two rotation-matrix
    columns] in the yaw-only base frame; targets (n, 3) velocity, (n, 3) (l, p, y) and (n, 3, 3) rotation
    matrices in the same frames.  Returns the keys of metrics.sample_errors, each (n,), with the same
    definitions (metrics.py is the reference; tests/test_evaluate.py checks the two agree).
    """
    wv, we = win_vel.double(), win_ee.double()
    tv, tl, rt = target_vel.double(), target_lpy.double(), target_rot.double()
    out: dict[str, torch.Tensor] = {}
    dv = (wv - tv).abs()
    out["vx"], out["vy"], out["wz"] = dv[..., 0], dv[..., 1], dv[..., 2]
    al = we[..., EE_LPY]
    out["l"] = (al[..., 0] - tl[..., 0]).abs()
    out["p"] = _wrap(al[..., 1] - tl[..., 1]).abs()
    out["y"] = _wrap(al[..., 2] - tl[..., 2]).abs()
    out["D"] = torch.linalg.vector_norm(lpy_to_xyz(al) - lpy_to_xyz(tl), dim=-1)
    ra = rot6d_to_matrix(we[..., EE_ROT6D])
    dabg = _wrap(included_angles(ra) - included_angles(rt)).abs()
    out["alpha"], out["beta"], out["gamma"] = dabg[..., 0], dabg[..., 1], dabg[..., 2]
    out["zeta"] = rotation_angle(rt, ra)  # the relative rotation's angle: the quaternion geodesic distance
    uu = torch.as_tensor(u, dtype=torch.float64, device=wv.device)
    uu = uu / torch.linalg.vector_norm(uu)
    vt, va = rt @ uu, ra @ uu
    out["theta"] = torch.atan2(torch.linalg.vector_norm(torch.linalg.cross(vt.expand_as(va), va, dim=-1), dim=-1),
                               (vt * va).sum(-1))
    out["hit_share"] = ((out["D"] < M.SUCCESS_DISTANCE) & (out["zeta"] < M.SUCCESS_ANGLE)).double()  # per step
    return {k: v.mean(0) for k, v in out.items()}


def run_batch(env: DuetEnv, policy: Callable, cmds: dict[str, np.ndarray], proto: EvalProtocol,
              rng: np.random.Generator) -> dict[str, Any]:
    """Evaluate num_envs samples at once.

    Returns {"errors": {metric: (n,) window-averaged error, SI}, "self_collision": (n,) bool, "min_base_height":
    (n,) m during the push (0 if the env terminated), "final_lpy": (n, 3) and "final_rot": (n, 3, 3) the EE pose
    at the window's last step (yaw-only base frame), "final_base_z" (n,) [m] and "final_base_rp" (n, 2) [rad] the
    trunk's height above the ground and Z-Y-X roll, pitch (world) at that step, "flags": the policy's per-sample
    bool flags (e.g. a baseline's ik_failure), {} for learned policies}.  Only these (n,)-sized results leave the
    device.  A policy with a ``begin_batch(env, cmds)`` method gets it called once the batch's targets are set.
    """
    n = env.num_envs
    v = env.torch()
    dev = v.loco_obs.device
    env.reset_all()
    vel = np.stack([cmds["vx"], cmds["vy"], cmds["wz"]], axis=1)
    lpy = np.stack([cmds["l"], cmds["p"], cmds["y"]], axis=1)
    ee = np.concatenate([lpy, np.stack([cmds["roll"], cmds["pitch"], cmds["yaw"]], axis=1)], axis=1)
    env.set_commands(velocity=vel, ee_lpy_rpy=ee, freeze=True)
    begin = getattr(policy, "begin_batch", None)  # model-based baselines: first IK solve of the new targets
    if begin is not None:
        begin(env, cmds)
    base = wp.to_torch(env.base_state)
    ee_state = wp.to_torch(env.ee_state)
    coll = wp.to_torch(env.collision_flag)
    dones = v.dones
    reach, meas, push = (int(round(s / env.dt)) for s in (proto.reach_s, proto.measure_s, proto.push_s))
    collided = torch.zeros(n, dtype=torch.bool, device=dev)
    ended = torch.zeros(n, dtype=torch.bool, device=dev)
    win_vel = torch.zeros(meas, n, 3, device=dev)
    win_ee = torch.zeros(meas, n, 12, device=dev)
    min_h = torch.full((n,), float("inf"), device=dev)
    final_base = torch.zeros(n, len(BASE_FINAL_COLS), device=dev)
    for t in range(reach + meas + push):
        if t == reach + meas:
            ang = rng.uniform(0, 2 * np.pi, n)
            mag = rng.uniform(*proto.push_force, n)
            env.set_push(np.stack([mag * np.cos(ang), mag * np.sin(ang), np.zeros(n)], 1), proto.push_s)
        policy(v)
        env.step()
        ended |= dones > 0  # a terminated env was reset: it counts as fallen / failed from here on
        if t < reach + meas:
            collided |= coll > 0
        if reach <= t < reach + meas:
            k = t - reach
            win_vel[k] = base[:, BASE_VEL_COLS]
            win_ee[k] = ee_state
            if k == meas - 1:
                final_base = base[:, BASE_FINAL_COLS]  # advanced indexing: a copy
        if t >= reach + meas:
            min_h = torch.minimum(min_h, base[:, BASE_COL["z"]])
    min_h = torch.where(ended, torch.zeros_like(min_h), min_h)
    env.sim.report_linesearch_cap("evaluation batch")
    targets = (torch.as_tensor(a, dtype=torch.float64, device=dev) for a in (vel, lpy, M.quat_to_matrix(cmds["quat"])))
    errs = window_errors(win_vel, win_ee, *targets)
    flags = getattr(policy, "batch_flags", None)
    return {"errors": {k: e.cpu().numpy() for k, e in errs.items()}, "self_collision": (collided | ended).cpu().numpy(),
            "min_base_height": min_h.cpu().numpy(), "final_lpy": win_ee[-1, :, EE_LPY].double().cpu().numpy(),
            "final_rot": rot6d_to_matrix(win_ee[-1, :, EE_ROT6D].double()).cpu().numpy(),
            "final_base_z": final_base[:, 0].double().cpu().numpy(),
            "final_base_rp": final_base[:, 1:].double().cpu().numpy(),
            "flags": flags() if flags is not None else {}}


def build_policy(env: DuetEnv, ck: dict | None, baseline=None) -> Callable:
    """The checkpoint's policy (PolicyAdapter), or a model-based baseline (duetwarp.evaluation.baselines) on env
    whose loco actor comes from ck (loco 'checkpoint') or is zero actions (loco 'pd_stand')."""
    dev = torch.device(str(env.device))  # a Warp device name ('cpu', 'cuda:N') is a torch device name
    if baseline is None:
        return PolicyAdapter(ck, dev, env.spec.name)
    from duetwarp.evaluation.baselines import ModelBasedPolicy, loco_actor_from_checkpoint

    actor = loco_actor_from_checkpoint(ck, dev) if baseline.loco == "checkpoint" else None
    return ModelBasedPolicy(env, baseline, actor)


def load_policy_source(checkpoint: str | None, baseline, robot: str | None) -> tuple[dict | None, str]:
    """(checkpoint dict or None, robot to run) for an evaluation or scenario; validates the baseline and refuses a
    missing checkpoint unless the baseline's legs are the PD stance (ValueError, one line)."""
    if baseline is not None:
        baseline.validate()
    if checkpoint is None and (baseline is None or baseline.loco != "pd_stand"):
        raise ValueError("a checkpoint is needed (only a baseline with loco 'pd_stand' runs without one)")
    ck = load_checkpoint(checkpoint) if checkpoint is not None else None
    return ck, robot or (ck["robot"] if ck is not None else "go1_arx5")


def default_num_envs(samples: int, device: str) -> int:
    """Samples simulated at once when --num-envs is not given: equal batches of at most 16384 (CUDA) / 64 (CPU)
    envs, so no batch is padded."""
    cap = 16384 if device.startswith("cuda") else 64
    return -(-samples // -(-samples // cap))


CPU_SECONDS_PER_SAMPLE = 0.117
"""CPU time of one evaluation sample (8 s of simulated time, 400 policy steps): ~7.5 s per batch of 64 on a typical
CPU, so the default 2 x 200,000 samples take ~13 h there (a shared 2-core machine measured ~45 s per batch); the
CPU warning's estimate, the progress lines give the machine's own pace."""
ENV_BYTES_PER_ENV = 320_000
"""Memory of one evaluation env: DuetEnv stage 2 after a step, measured on the CPU as the resident-size growth of
a 520-env env over an 8-env one (~313 kB per env; the Warp arrays of Newton / MuJoCo-Warp, the same on CUDA)."""
HOST_BYTES_PER_SAMPLE = 1_000
"""Host memory of one sample of a mode: its targets (152 B), per-batch errors and their concatenation (~240 B),
the metric temporaries and, at worst, a workspace point as a Python list and JSON text (~600 B)."""
BASE_FINAL_COLS: list[int] = [BASE_COL["z"], BASE_COL["roll"], BASE_COL["pitch"]]
"""``base_state`` columns of the trunk's height [m] and Z-Y-X roll, pitch [rad] kept at the window's last step."""
FINAL_POSE_KEYS: tuple[str, ...] = ("final_lpy", "final_rot", "final_base_z", "final_base_rp")
"""run_batch's per-sample results at the measurement window's last step that --per-sample keeps."""
PER_SAMPLE_BYTES = 700
"""Extra host memory of one sample with --per-sample (its targets, errors and final EE and trunk pose, 120 B in
float64, kept for the .npz, with their per-batch copies)."""


def available_memory(device: str) -> int | None:
    """Free memory [bytes] for an evaluation on device: the CUDA device's free memory, or the host's MemAvailable
    (/proc/meminfo) on the CPU; None where it cannot be read."""
    if device.startswith("cuda"):
        try:
            return int(wp.get_device(device).free_memory) or None
        except Exception:  # noqa: BLE001  (an estimate only: no figure, no refusal)
            return None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _gb(n: float) -> str:
    """Bytes as GB for a message."""
    return f"{n / 1e9:,.1f} GB"


def check_memory(samples: int, num_envs: int, device: str, keep_samples: bool = False,
                 host_free: int | None = None, device_free: int | None = None) -> None:
    """ValueError (one line, with the figures, naming --samples / --num-envs) when an evaluation of `samples` per
    mode in batches of `num_envs` envs would need more memory than is free: the host holds every sample's targets
    and errors of a mode (HOST_BYTES_PER_SAMPLE), the device (the host on the CPU) the env (ENV_BYTES_PER_ENV).
    host_free / device_free override the measured free memory (tests)."""
    host = samples * (HOST_BYTES_PER_SAMPLE + (PER_SAMPLE_BYTES if keep_samples else 0))
    env = num_envs * ENV_BYTES_PER_ENV
    cpu = not device.startswith("cuda")
    host_free = available_memory("cpu") if host_free is None else host_free
    device_free = (host_free if cpu else available_memory(device)) if device_free is None else device_free
    if cpu:
        if host_free is not None and host + env > host_free:
            what = "--samples (the paper's protocol is 200,000)" if host >= env else "--num-envs (the default is 64)"
            raise ValueError(f"--samples {samples} with --num-envs {num_envs} needs about {_gb(host + env)} of memory "
                             f"({HOST_BYTES_PER_SAMPLE} B per sample, {ENV_BYTES_PER_ENV // 1000} kB per env), more "
                             f"than the {_gb(host_free)} available; use a smaller {what}")
        return
    if host_free is not None and host > host_free:
        raise ValueError(f"--samples {samples} needs about {_gb(host)} of host memory ({HOST_BYTES_PER_SAMPLE} B per "
                         f"sample), more than the {_gb(host_free)} available; use fewer (the paper's protocol is "
                         "200,000 samples)")
    if device_free is not None and env > device_free:
        raise ValueError(f"--num-envs {num_envs} needs about {_gb(env)} on {device} ({ENV_BYTES_PER_ENV // 1000} kB "
                         f"per env), more than its {_gb(device_free)} free; use fewer (the default is 16384)")


def format_duration(seconds: float) -> str:
    """A duration for a person: '45 s', '12 min', '3.4 h'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def evaluate(checkpoint: str | None, *, robot: str | None = None, samples: int = 200_000,
             modes: Sequence[str] = ("still", "move"), device: str | None = None, num_envs: int | None = None,
             seeds: Sequence[int] = (0,), ranges: dict | None = None, proto: EvalProtocol | None = None,
             progress: Callable[[str, bool], None] | None = None, baseline=None,
             keep_samples: bool = False, env_defaults: bool = False,
             on_mode_done: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run the protocol for every mode and seed; returns {'modes': {mode: metrics (mean, std)}, ...}.

    on_mode_done: called after each mode (all its seeds) with the result so far, the same dict as the return but
    holding only the finished modes (no 'per_sample'), so a caller can keep them if a later mode never finishes.

    env_defaults: build the env from today's EnvConfig defaults (and the run's recipe) instead of the env config the
    checkpoint trained with (``--env-defaults``); either way duetwarp.simulation.env_config.EVALUATION_PROTOCOL is set
    over it.

    keep_samples: also return 'per_sample': {mode: {name: (samples,) or (samples, k) numpy array}} of the first
    seed: every target component as sampled (``target_<name>``, metrics.sample_commands' names and units), every
    per-sample error (``err_<metric>``, SI, window-averaged), the EE pose at the window's last step in the yaw-only
    base frame (``final_lpy`` (samples, 3) [l m, p rad, y rad], ``final_rot`` (samples, 3, 3) rotation matrix) and
    the trunk's there (``final_base_z`` [m] above the ground, ``final_base_rp`` (samples, 2) Z-Y-X roll, pitch
    [rad]), ``self_collision``, ``min_base_height`` [m], ``success`` (D <= 3 cm and theta <= 5 deg) and
    ``solvable`` (success without self-collision). The tables'
    tracking errors average the samples without self-collision (as the released evaluation code does).

    baseline: a duetwarp.evaluation.baselines.BaselineConfig to evaluate FB+IK / AFB+ID instead of the checkpoint's
    policy (the checkpoint then only provides the loco actor; None is allowed with loco 'pd_stand').  Results gain
    'ik_failure' (%, baselines only) and, for every policy, 'self_collision' (%, collided or fell before the
    push)."""
    ck, robot = load_policy_source(checkpoint, baseline, robot)
    proto = proto or EvalProtocol()
    ranges = M.validate_ranges(ranges or M.EVAL_RANGES)
    if samples < 1:
        raise ValueError("--samples must be >= 1")
    from duetwarp.simulation.physics import resolve_device

    dev = resolve_device(device)
    if num_envs is None:
        num_envs = default_num_envs(samples, dev)
    if num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1, got {num_envs}")
    n = num_envs
    trained = env_config_from_checkpoint(ck, source=checkpoint, env_defaults=env_defaults) if ck is not None else None
    ecfg = evaluation_env_config(trained, seed=0)
    env = DuetEnv(robot, n, device=dev, cfg=ecfg, stage=2)
    policy = build_policy(env, ck, baseline)
    t0 = time.perf_counter()
    per_mode: dict[str, Any] = {}
    points: dict[str, list] = {}
    per_sample: dict[str, dict[str, np.ndarray]] = {}

    def result() -> dict[str, Any]:
        """The result dict for the modes finished so far (copies), elapsed [s] since the first batch."""
        elapsed = time.perf_counter() - t0
        return {"robot": robot, "trained_robot": ck["robot"] if ck else None,
                "variant": ck["variant"] if ck else None, "iteration": ck["iteration"] if ck else None,
                "baseline": policy.describe() if baseline is not None else None,
                "samples": samples, "seeds": list(seeds), "num_envs": n, "device": wp.get_device(dev).name,
                "protocol": dataclasses.asdict(proto), "ranges": ranges, "modes": dict(per_mode),
                "env_config_source": env_config_source(ck, env_defaults),
                "workspace_points": dict(points), "elapsed_s": elapsed,
                "samples_per_s": samples * len(seeds) * len(per_mode) / elapsed}

    total_batches = len(modes) * len(seeds) * int(np.ceil(samples / n))
    done_batches = 0
    for mode in modes:
        per_seed = []
        t_mode = time.perf_counter()
        mode_batches = len(seeds) * int(np.ceil(samples / n))
        mode_done = 0
        for seed in seeds:
            rng = np.random.default_rng(seed)
            cmds = M.sample_commands(samples, ranges, rng, mode=mode)
            acc: dict[str, list] = {}
            flag_acc: dict[str, list] = {}
            batches = int(np.ceil(samples / n))
            for b in range(batches):
                lo, hi = b * n, min((b + 1) * n, samples)
                idx = np.arange(lo, lo + n) % samples  # pad the last batch by wrapping, then drop the pad
                res = run_batch(env, policy, {k: v[idx] for k, v in cmds.items()}, proto, rng)
                m = hi - lo
                for k, val in (*res["errors"].items(), ("self_collision", res["self_collision"]),
                               ("min_base_height", res["min_base_height"]),
                               *((key, res[key]) for key in FINAL_POSE_KEYS)):
                    acc.setdefault(k, []).append(val[:m])
                for k, val in res["flags"].items():
                    flag_acc.setdefault(k, []).append(val[:m])
                done_batches += 1
                mode_done += 1
                if progress:
                    done = int(round(20 * (b + 1) / batches))
                    per_batch = (time.perf_counter() - t_mode) / mode_done  # this mode's own pace (baselines differ)
                    mode_left = per_batch * (mode_batches - mode_done)
                    all_left = per_batch * (total_batches - done_batches)
                    eta = (f", ETA {format_duration(mode_left)} for this mode"
                           + (f", {format_duration(all_left)} in all" if all_left > mode_left else "")
                           if mode_done < mode_batches else
                           (f", ETA {format_duration(all_left)} in all" if done_batches < total_batches else ""))
                    progress(f"[{robot} {mode} seed {seed}] |{'#' * done}{'.' * (20 - done)}| batch {b + 1}/{batches} "
                             f"({hi}/{samples} samples, {time.perf_counter() - t0:.0f} s{eta})", b + 1 == batches)
            cat = {k: np.concatenate(v) for k, v in acc.items()}
            coll, min_h = cat.pop("self_collision"), cat.pop("min_base_height")
            final = {k: cat.pop(k) for k in FINAL_POSE_KEYS}
            tl = np.stack([cmds["l"], cmds["p"], cmds["y"]], axis=1)
            thr = None if baseline is None else (baseline.ik_max_distance, baseline.ik_max_angle)
            summary = M.summarize_errors(cat, tl, coll, min_h, pose_thresholds=thr)
            summary["self_collision"] = float(100.0 * coll.mean())
            for k, val in flag_acc.items():
                summary[k] = float(100.0 * np.concatenate(val).mean())
            per_seed.append(summary)
            if seed == seeds[0]:
                success = M.success_mask(cat["D"], cat["theta"])
                ok = success & ~coll
                points[mode] = cmds["xyz"][ok].round(4).tolist()
                if keep_samples:
                    per_sample[mode] = {**{f"target_{k}": v for k, v in cmds.items()},
                                        **{f"err_{k}": v for k, v in cat.items()},
                                        **final, "self_collision": coll, "min_base_height": min_h,
                                        "success": success, "solvable": ok}
        per_mode[mode] = M.aggregate_seeds(per_seed)
        if on_mode_done is not None:
            on_mode_done(result())
    return {**result(), **({"per_sample": per_sample} if keep_samples else {})}
