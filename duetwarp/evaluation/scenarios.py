"""The paper's two real-world tests as simulated, reproducible scenarios (run through evaluate.py --scenario).

Frames and units: every target is [l (m), p, y, roll, pitch, yaw (rad)] in the env's yaw-only EE target frame
(base heading, origin at the base xy and 0.38 m above the ground); roll/pitch/yaw are Z-Y-X Euler angles of
the EE (link6) frame, whose x axis is the gripper's pointing direction (pitch +pi/2 points it down).

* ``extreme_poses``: five targets chosen as the paper describes them (its figure gives no numbers, so the
  values are ours): pose 1 an ordinary reachable pose; poses 2 and 3 close to the ground, in front of /
  between the front legs; poses 4 and 5 high above the robot beyond the training range (p > 0.45 pi or
  l > 0.7 m), pose 5 on the right side at the arm's reach, pointing back toward the head.  Each pose is
  repeated 8 times (``reps``) with the protocol's timing (4 s to reach, 2 s window); reported: self-collision
  rate (arm contact or a fall during reach + window) and, for IK baselines, the IK failure rate.
* ``height_transfer``: pick at one surface height and place at the next (0 -> 20, 20 -> 60, 60 -> 100,
  100 -> 0 cm), 15 trials per transition.  The surfaces are virtual (no geometry besides the ground): the
  target EE point is 5 cm above the surface top (the object's centre), 0.55 m ahead (+- 5 cm) and +- 8 cm to
  the side (drawn per trial), pointing down at 0 and 20 cm, tilted 45 deg down at 60 cm and horizontal at
  100 cm.  A trial: reach the pick target (4 s) and hold (1 s), walk 1 m forward at 0.5 m/s carrying the
  object at the default EE pose, stop (1 s), reach the place target (4 s) and hold (1 s).  Success = both
  holds within the evaluation thresholds (D <= 3 cm and theta <= 5 deg, averaged over the hold), no arm
  self-collision and no fall (trunk below 0.2 m / termination) at any time.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
import torch
import warp as wp

from duetwarp.tables import metrics as M
from duetwarp.evaluation.protocol import EvalProtocol, window_errors
from duetwarp.tables.obs_layout import BASE_VEL_COLS

SCENARIOS: tuple[str, ...] = ("extreme_poses", "height_transfer")
"""Names accepted by --scenario."""

EXTREME_POSES: tuple[tuple[float, ...], ...] = (
    (0.55, 0.20, 0.00, 0.0, 0.0, 0.0),  # 1: ordinary, in front at shoulder height, gripper forward
    (0.45, -0.95, -0.30, 0.0, 1.40, 0.0),  # 2: near the ground in front of the right front leg, pointing down
    (0.40, -1.05, 0.25, 0.0, 1.20, 0.3),  # 3: near the ground between the front legs, slightly left, pointing down
    (0.90, 1.45, 0.00, 0.0, -1.40, 0.0),  # 4: high above the base (p, l beyond the training range), pointing up
    (0.80, 0.80, -1.57, 0.0, -0.30, 2.60),  # 5: high on the right at full reach, pointing back at the head
)
"""The five extreme-pose targets [l m, p, y, roll, pitch, yaw rad] (yaw frame)."""

SURFACE_HEIGHTS: tuple[float, ...] = (0.0, 0.20, 0.60, 1.00)
"""Surface heights above the ground [m] (ground, camping chair, cabinet, standing desk)."""
TRANSITIONS: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 3), (3, 0))
"""Transitions as (from, to) indices into SURFACE_HEIGHTS."""
OBJECT_HEIGHT = 0.05
"""EE point target above the surface top [m] (object centre)."""
RELAXED_DISTANCE = 0.05
"""Relaxed success threshold of a height-transfer hold on D [m] (the relaxed column; strict: 0.03)."""
RELAXED_ANGLE = math.radians(30.0)
"""Relaxed success threshold of a height-transfer hold on theta [rad] (strict: 5 deg). The paper's 39/60 is a
teleoperated real-robot grasp success, which no fixed pose threshold reproduces; 5 cm / 30 deg is our stated looser
bar (an object's half width, a grasp approached off-axis), reported beside the strict one, not a paper figure."""
SURFACE_PITCH: tuple[float, ...] = (math.pi / 2, math.pi / 2, math.pi / 4, 0.0)
"""EE pitch per surface [rad] (pi/2 = pointing down, 0 = horizontal)."""


def _commands(poses: np.ndarray) -> dict[str, np.ndarray]:
    """metrics.sample_commands-style dict of (n, 6) [l, p, y, roll, pitch, yaw] targets with zero velocity."""
    n = poses.shape[0]
    cmds = M.sample_commands(n, M.EVAL_RANGES, rng=0, mode="still")
    l, p, y, r, pi, ya = (poses[:, k].astype(np.float64) for k in range(6))
    cmds.update(l=l, p=p, y=y, roll=r, pitch=pi, yaw=ya)
    cmds["quat"] = M.euler_zyx_to_quat(r, pi, ya)
    abg = M.included_angles(cmds["quat"])
    cmds["alpha"], cmds["beta"], cmds["gamma"] = abg[:, 0], abg[:, 1], abg[:, 2]
    cmds["xyz"] = M.lpy_to_xyz(poses[:, :3])
    return cmds


def xyz_to_lpy(xyz: np.ndarray) -> np.ndarray:
    """Yaw-frame points (n, 3) m -> (l m, p rad, y rad)."""
    l = np.linalg.norm(xyz, axis=1)
    return np.stack([l, np.arctan2(xyz[:, 2], np.linalg.norm(xyz[:, :2], axis=1)), np.arctan2(xyz[:, 1], xyz[:, 0])], 1)


def transfer_targets(height: float, pitch: float, n: int, rng: np.random.Generator,
                     frame_height: float = 0.38) -> np.ndarray:
    """(n, 6) targets on a surface of the given height [m]: 0.55 +- 0.05 m ahead, +- 0.08 m sideways, EE point
    OBJECT_HEIGHT above the surface, EE pitch `pitch` [rad]."""
    xyz = np.stack([rng.uniform(0.50, 0.60, n), rng.uniform(-0.08, 0.08, n),
                    np.full(n, height + OBJECT_HEIGHT - frame_height)], 1)
    return np.concatenate([xyz_to_lpy(xyz), np.zeros((n, 1)), np.full((n, 1), pitch), np.zeros((n, 1))], 1)


class _Phases:
    """Runs an env + policy through target/velocity phases, recording windowed errors, collisions and falls."""

    def __init__(self, env, policy: Callable) -> None:
        """Views of the env state used by every phase."""
        self.env, self.policy = env, policy
        self.v = env.torch()
        self.base = wp.to_torch(env.base_state)
        self.ee = wp.to_torch(env.ee_state)
        self.coll = wp.to_torch(env.collision_flag)
        dev = self.v.loco_obs.device
        self.dev = dev
        self.collided = torch.zeros(env.num_envs, dtype=torch.bool, device=dev)
        self.ended = torch.zeros(env.num_envs, dtype=torch.bool, device=dev)
        if hasattr(policy, "reset_arm"):  # a baseline starts from the reset arm pose
            policy.reset_arm()

    def set(self, cmds: dict[str, np.ndarray], vx: float = 0.0, new_target: bool = True) -> None:
        """Set EE targets (and a forward velocity command [m/s]); a baseline re-solves its IK for new targets."""
        n = self.env.num_envs
        vel = np.zeros((n, 3))
        vel[:, 0] = vx
        ee = np.stack([cmds[k] for k in ("l", "p", "y", "roll", "pitch", "yaw")], 1)
        self.env.set_commands(velocity=vel, ee_lpy_rpy=ee, freeze=True)
        self.cmds = cmds
        if new_target and hasattr(self.policy, "set_targets"):
            self.policy.set_targets(cmds["xyz"], cmds["quat"])
            self.policy.solve_first()

    def run(self, seconds: float, window_s: float = 0.0) -> dict[str, np.ndarray] | None:
        """Step for `seconds`; with window_s > 0 return the errors averaged over the last window_s seconds."""
        env = self.env
        steps = int(round(seconds / env.dt))
        w = int(round(window_s / env.dt))
        win_vel = torch.zeros(max(w, 1), env.num_envs, 3, device=self.dev)
        win_ee = torch.zeros(max(w, 1), env.num_envs, 12, device=self.dev)
        for t in range(steps):
            self.policy(self.v)
            env.step()
            self.ended |= self.v.dones > 0
            self.collided |= self.coll > 0
            k = t - (steps - w)
            if w and k >= 0:
                win_vel[k] = self.base[:, BASE_VEL_COLS]
                win_ee[k] = self.ee
        if not w:
            return None
        c = self.cmds
        tv = torch.zeros(env.num_envs, 3, dtype=torch.float64, device=self.dev)
        tl = torch.as_tensor(np.stack([c["l"], c["p"], c["y"]], 1), device=self.dev)
        rt = torch.as_tensor(M.quat_to_matrix(c["quat"]), device=self.dev)
        return {k: e.cpu().numpy() for k, e in window_errors(win_vel, win_ee, tv, tl, rt).items()}


def _ik_failed(policy) -> np.ndarray | None:
    """The baseline's per-env IK failure flags of its last first-solve (None for learned policies)."""
    f = getattr(policy, "batch_flags", None)
    return None if f is None else f()["ik_failure"]


def run_extreme_poses(env, policy: Callable, *, reps: int = 8, proto: EvalProtocol | None = None,
                      poses: tuple[tuple[float, ...], ...] = EXTREME_POSES,
                      progress: Callable[[str, bool], None] | None = None) -> dict[str, Any]:
    """Each pose `reps` times (envs = poses x reps, batched to env.num_envs); per pose and overall: self-collision
    rate (%), IK failure rate (%, baselines), success (%, D <= 3 cm and theta <= 5 deg) and mean D (m)."""
    proto = proto or EvalProtocol()
    allp = np.repeat(np.asarray(poses, np.float64), reps, axis=0)
    total, n = allp.shape[0], env.num_envs
    coll, fail, ok, dist = [], [], [], []
    t0 = time.perf_counter()
    batches = -(-total // n)
    for b in range(batches):
        idx = np.arange(b * n, b * n + n) % total
        m = min(n, total - b * n)
        env.reset_all()
        ph = _Phases(env, policy)
        ph.set(_commands(allp[idx]))
        errs = ph.run(proto.reach_s + proto.measure_s, proto.measure_s)
        c = (ph.collided | ph.ended).cpu().numpy()
        coll.append(c[:m])
        f = _ik_failed(policy)
        if f is not None:
            fail.append(f[:m])
        ok.append((M.success_mask(errs["D"], errs["theta"]) & ~c)[:m])
        dist.append(errs["D"][:m])
        if progress:
            progress(f"[extreme poses] batch {b + 1}/{batches} ({time.perf_counter() - t0:.0f} s)", b + 1 == batches)
    coll, ok, dist = np.concatenate(coll), np.concatenate(ok), np.concatenate(dist)
    fail = np.concatenate(fail) if fail else None
    per_pose = []
    for i, pose in enumerate(poses):
        sl = slice(i * reps, (i + 1) * reps)
        per_pose.append({"pose": list(pose), "self_collision": 100.0 * coll[sl].mean(),
                         "ik_failure": None if fail is None else 100.0 * fail[sl].mean(),
                         "success": 100.0 * ok[sl].mean(), "D": float(dist[sl].mean())})
    return {"scenario": "extreme_poses", "reps": reps, "poses": per_pose, "self_collision": 100.0 * coll.mean(),
            "ik_failure": None if fail is None else 100.0 * fail.mean(), "success": 100.0 * ok.mean(),
            "elapsed_s": time.perf_counter() - t0}


def run_height_transfer(env, policy: Callable, *, trials: int = 15, seed: int = 0, reach_s: float = 4.0,
                        hold_s: float = 1.0, walk_s: float = 2.0, walk_speed: float = 0.5, settle_s: float = 1.0,
                        progress: Callable[[str, bool], None] | None = None) -> dict[str, Any]:
    """Every transition `trials` times (batched to env.num_envs); returns per transition the success count, the
    pick/place success, self-collision and fall counts."""
    rng = np.random.default_rng(seed)
    n = env.num_envs
    rows = []
    t0 = time.perf_counter()
    carry = np.tile(np.array([[*xyz_to_lpy(
        np.array([env.spec.default_ee_pos_in_trunk])
        + np.array([[0.0, 0.0, env.spec.init_base_height - 0.02 - env.cfg.commands.ee_frame_height]]))[0],
        0.0, 0.0, 0.0]]), (n, 1))
    for a, b in TRANSITIONS:
        pick_t = transfer_targets(SURFACE_HEIGHTS[a], SURFACE_PITCH[a], trials, rng, env.cfg.commands.ee_frame_height)
        place_t = transfer_targets(SURFACE_HEIGHTS[b], SURFACE_PITCH[b], trials, rng, env.cfg.commands.ee_frame_height)
        acc = {"success": [], "pick": [], "place": [], "collided": [], "fell": [], "relaxed": []}
        holds = {"pick_D": [], "pick_theta": [], "place_D": [], "place_theta": []}
        for lo in range(0, trials, n):
            idx = np.arange(lo, lo + n) % trials
            m = min(n, trials - lo)
            env.reset_all()
            ph = _Phases(env, policy)
            ph.set(_commands(pick_t[idx]))
            e1 = ph.run(reach_s + hold_s, hold_s)
            pick_ok = M.success_mask(e1["D"], e1["theta"])
            ph.set(_commands(carry), vx=walk_speed)
            ph.run(walk_s)
            ph.set(_commands(carry), vx=0.0, new_target=False)
            ph.run(settle_s)
            ph.set(_commands(place_t[idx]))
            e2 = ph.run(reach_s + hold_s, hold_s)
            place_ok = M.success_mask(e2["D"], e2["theta"])
            coll = ph.collided.cpu().numpy()
            fell = ph.ended.cpu().numpy()
            succ = pick_ok & place_ok & ~coll & ~fell
            relaxed = (M.success_mask(e1["D"], e1["theta"], RELAXED_DISTANCE, RELAXED_ANGLE)
                       & M.success_mask(e2["D"], e2["theta"], RELAXED_DISTANCE, RELAXED_ANGLE) & ~coll & ~fell)
            for k, val in (("success", succ), ("pick", pick_ok), ("place", place_ok), ("collided", coll),
                           ("fell", fell), ("relaxed", relaxed)):
                acc[k].append(val[:m])
            for k, val in (("pick_D", e1["D"]), ("pick_theta", e1["theta"]), ("place_D", e2["D"]),
                           ("place_theta", e2["theta"])):
                holds[k].append(np.asarray(val, np.float64)[:m])
        cnt = {k: int(np.concatenate(v).sum()) for k, v in acc.items()}
        hold = {k: float(np.concatenate(v).mean()) for k, v in holds.items()}
        h0, h1 = (int(round(100 * SURFACE_HEIGHTS[i])) for i in (a, b))
        rows.append({"transition": f"{h0}->{h1}", "trials": trials, **cnt, **hold,
                     "pick_height_cm": h0, "place_height_cm": h1})
        if progress:
            progress(f"[height transfer] {h0}->{h1} cm: {cnt['success']}/{trials} "
                     f"({time.perf_counter() - t0:.0f} s)", (a, b) == TRANSITIONS[-1])
    return {"scenario": "height_transfer", "trials": trials, "seed": seed, "transitions": rows,
            "success": sum(r["success"] for r in rows), "total": trials * len(TRANSITIONS),
            "relaxed_success": sum(r["relaxed"] for r in rows),
            "relaxed_threshold": {"D_m": RELAXED_DISTANCE, "theta_rad": RELAXED_ANGLE},
            "elapsed_s": time.perf_counter() - t0}


def run_scenario(name: str, checkpoint: str | None, *, baseline=None, robot: str | None = None,
                 device: str | None = None, num_envs: int | None = None, reps: int = 8, trials: int = 15, seed: int = 0,
                 progress: Callable[[str, bool], None] | None = None, env_defaults: bool = False) -> dict[str, Any]:
    """Build the evaluation env (the checkpoint's trained env config, or today's defaults with env_defaults, under
    env_config.EVALUATION_PROTOCOL; stage 2) and the policy (checkpoint or baseline) and run one scenario; returns its
    result dict with the method, robot and device recorded."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.checkpoint import env_config_from_checkpoint
    from duetwarp.simulation.env_config import evaluation_env_config
    from duetwarp.checkpoint import env_config_source
    from duetwarp.evaluation.protocol import build_policy, load_policy_source
    from duetwarp.simulation.physics import resolve_device

    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of: {', '.join(SCENARIOS)}")
    ck, robot = load_policy_source(checkpoint, baseline, robot)
    dev = resolve_device(device)
    total = len(EXTREME_POSES) * reps if name == "extreme_poses" else trials
    n = num_envs or min(total, 16384 if dev.startswith("cuda") else 64)
    trained = env_config_from_checkpoint(ck, source=checkpoint, env_defaults=env_defaults) if ck is not None else None
    env = DuetEnv(robot, n, device=dev, cfg=evaluation_env_config(trained, seed=seed), stage=2)
    policy = build_policy(env, ck, baseline)
    if name == "extreme_poses":
        res = run_extreme_poses(env, policy, reps=reps, progress=progress)
    else:
        res = run_height_transfer(env, policy, trials=trials, seed=seed, progress=progress)
    res.update(robot=robot, device=wp.get_device(dev).name, num_envs=n,
               variant=ck["variant"] if ck else None, iteration=ck["iteration"] if ck else None,
               baseline=policy.describe() if baseline is not None else None,
               env_config_source=env_config_source(ck, env_defaults))
    return res


def baseline_from_args(args) -> Any:
    """evaluate.py arguments -> a validated BaselineConfig (None for --baseline none); ValueError with one line."""
    from duetwarp.evaluation.baselines import BaselineConfig, thresholds_from_results

    for flag, value in (("--reps", getattr(args, "reps", 1)), ("--trials", getattr(args, "trials", 1))):
        if value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if args.baseline == "none":
        if args.loco != "checkpoint":
            raise ValueError("--loco pd_stand only applies to --baseline fb_ik / afb_id")
        unused = [flag for flag, given in (("--ik-thresholds", args.ik_thresholds is not None),
                                           ("--ik-max-distance", args.ik_max_distance is not None),
                                           ("--ik-max-angle", args.ik_max_angle is not None),
                                           ("--no-fb-gravity-comp", not args.fb_gravity_comp)) if given]
        if unused:
            raise ValueError(f"{unused[0]} only applies to --baseline fb_ik / afb_id (the checkpoint's policy needs "
                             "no IK)")
        return None
    cfg = BaselineConfig(kind=args.baseline, loco=args.loco, gravity_comp=args.fb_gravity_comp)
    d, z, src = cfg.ik_max_distance, cfg.ik_max_angle, cfg.threshold_source
    if args.ik_thresholds:
        d, z = thresholds_from_results(args.ik_thresholds)
        src = f"RoboDuet mean D and zeta of {args.ik_thresholds}"
    if args.ik_max_distance is not None:
        d, src = args.ik_max_distance, "command line"
    if args.ik_max_angle is not None:
        z, src = args.ik_max_angle, "command line"
    cfg = BaselineConfig(kind=cfg.kind, loco=cfg.loco, gravity_comp=cfg.gravity_comp, ik_max_distance=float(d),
                         ik_max_angle=float(z), threshold_source=src)
    cfg.validate()
    return cfg


SCENARIO_UNUSED = {"extreme_poses": ("samples", "mode", "transfer", "per_sample", "ranges", "trials"),
                   "height_transfer": ("samples", "mode", "transfer", "per_sample", "ranges", "reps")}
"""evaluate.py settings a scenario does not use, left out of its eval.json's config (they would read as run)."""


def scenario_main(args, ck_path, baseline, progress) -> int:
    """evaluate.py --scenario: run it, write eval.json + table.md in --output; bad input exits 2 with one line."""
    import sys
    from pathlib import Path

    from duetwarp.config import VARIANT_LABELS
    from duetwarp.evaluation.report import (extreme_pose_table_markdown, height_transfer_table_markdown, write_json,
                                            write_text_atomic)
    from duetwarp.tables.robot_spec import UnknownRobotError
    from duetwarp.checkpoint import CheckpointError, file_sha256
    from duetwarp.simulation.physics import DeviceUnavailableError

    if ck_path is not None and not Path(ck_path).is_file():
        print(f"error: checkpoint not found: {ck_path}", file=sys.stderr)
        return 2
    try:
        res = run_scenario(args.scenario, None if ck_path is None else str(ck_path), baseline=baseline,
                           robot=args.robot, device=None if args.device == "auto" else args.device,
                           num_envs=args.num_envs, reps=args.reps, trials=args.trials, seed=args.seed[0],
                           progress=progress, env_defaults=getattr(args, "env_defaults", False))
    except (CheckpointError, UnknownRobotError, DeviceUnavailableError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    method = res["baseline"]["name"] if baseline is not None else VARIANT_LABELS[res["variant"]]
    table = extreme_pose_table_markdown if args.scenario == "extreme_poses" else height_transfer_table_markdown
    text = (f"# {args.scenario} of {method} on {res['robot']} (device {res['device']})\n\n"
            + table({method: res}))
    out = Path(args.out)
    unused = SCENARIO_UNUSED.get(args.scenario, ())
    config = {k: v for k, v in vars(args).items() if k not in unused}  # only what the scenario ran with
    payload = {"config": config, "checkpoint_sha256": None if ck_path is None else file_sha256(ck_path),
               "results": {method: res}}
    write_json(out / "eval.json", payload)
    write_text_atomic(out / "table.md", text)
    print(text)
    print(f"wrote {out / 'eval.json'} and {out / 'table.md'}", file=sys.stderr)
    return 0


__all__ = ["EXTREME_POSES", "SCENARIO_UNUSED", "baseline_from_args", "run_scenario", "scenario_main", "SCENARIOS",
           "SURFACE_HEIGHTS", "TRANSITIONS", "run_extreme_poses", "run_height_transfer", "transfer_targets",
           "xyz_to_lpy"]
