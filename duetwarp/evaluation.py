"""The paper's evaluation protocol on DuetEnv: sampled targets, 4 s to reach, errors averaged over the
next 2 s, then a 10-20 N base push for 2 s for the survival rate; metrics from duetwarp.metrics."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
import warp as wp
from scipy.spatial.transform import Rotation

from duetwarp import metrics as M
from duetwarp.env import DuetEnv
from duetwarp.config import TrainConfig
from duetwarp.env_config import EnvConfig
from duetwarp.runner import CheckpointError, build_policies, load_checkpoint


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


WINDOWED = ("achieved_vel", "achieved_lpy", "achieved_quat")
"""run_batch outputs that carry the measurement-window axis first: (T, n, k)."""


class PolicyAdapter:
    """Deterministic policy from a checkpoint, mapping env observations to env action buffers."""

    def __init__(self, ck: dict[str, Any], device: torch.device) -> None:
        """Rebuild the learner of the checkpoint's variant and load its weights."""
        self.variant = ck["variant"]
        meta = ck.get("meta", {})
        for key, want in (("loco_obs_dim", DuetEnv.LOCO_OBS_DIM), ("arm_obs_dim", DuetEnv.ARM_OBS_DIM),
                          ("leg_action_dim", DuetEnv.LEG_ACTION_DIM), ("arm_action_dim", DuetEnv.ARM_ACTION_DIM)):
            if meta.get(key, want) != want:
                raise CheckpointError(f"checkpoint has {key}={meta.get(key)} but this robot's env uses {want}")
        train_cfg = TrainConfig(variant=self.variant,
                                normalize_obs=bool(ck.get("config", {}).get("normalize_obs", False)))
        self.alg = build_policies(self.variant, device, train_cfg)
        pol = ck["policies"]
        try:  # models only (optimizer/generator states may come from another device)
            if self.variant in ("roboduet", "cooperated"):
                self.alg.loco.actor_critic.load_state_dict(pol["loco"]["model"])
                self.alg.arm.actor_critic.load_state_dict(pol["arm"]["model"])
            else:
                self.alg.actor_critic.load_state_dict(pol["model"])
        except (RuntimeError, KeyError) as exc:
            raise CheckpointError(f"checkpoint weights do not fit the {self.variant} policy ({exc.__class__.__name__})") \
                from None
        self.alg.eval_mode()
        self.cooperative = self.variant in ("roboduet", "cooperated")

    @torch.no_grad()
    def __call__(self, v) -> None:
        """Write leg/arm actions for the current observations into the env's action views."""
        if self.cooperative:
            v.arm_actions.copy_(self.alg.arm.act_inference(v.arm_obs))
            v.leg_actions.copy_(self.alg.loco.act_inference(v.loco_obs))
        else:
            a = self.alg.act_inference(torch.cat([v.loco_obs, v.arm_obs], dim=1))
            v.leg_actions.copy_(a[:, :12])
            v.arm_actions[:, :6].copy_(a[:, 12:])
            v.arm_actions[:, 6:].zero_()


def _rot6d_to_quat(r6: np.ndarray) -> np.ndarray:
    """(.., 6) first two rotation columns -> (.., 4) xyzw quaternions (Gram-Schmidt)."""
    a, b = r6[..., 0:3], r6[..., 3:6]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    z = np.cross(x, y)
    R = np.stack([x, y, z], axis=-1)
    flat = R.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat()  # xyzw
    return q.reshape(*r6.shape[:-1], 4)


def run_batch(env: DuetEnv, policy: Callable, cmds: dict[str, np.ndarray], proto: EvalProtocol,
              rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Evaluate num_envs samples at once; returns per-sample achieved values (window means) and flags."""
    n = env.num_envs
    v = env.torch()
    dev = v.loco_obs.device
    env.reset_all()
    vel = np.stack([cmds["vx"], cmds["vy"], cmds["wz"]], axis=1)
    ee = np.stack([cmds["l"], cmds["p"], cmds["y"], cmds["roll"], cmds["pitch"], cmds["yaw"]], axis=1)
    env.set_commands(velocity=vel, ee_lpy_rpy=ee, freeze=True)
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
            win_vel[k, :, 0:2] = base[:, 6:8]
            win_vel[k, :, 2] = base[:, 11]
            win_ee[k] = ee_state
        if t >= reach + meas:
            min_h = torch.minimum(min_h, base[:, 2])
    min_h = torch.where(ended, torch.zeros_like(min_h), min_h)
    wv, we = win_vel.cpu().numpy(), win_ee.cpu().numpy()
    return {
        "achieved_vel": wv, "achieved_lpy": we[..., 0:3], "achieved_quat": _rot6d_to_quat(we[..., 6:12]),
        "self_collision": (collided | ended).cpu().numpy(), "min_base_height": min_h.cpu().numpy(),
    }


def evaluate(checkpoint: str, *, robot: str | None = None, samples: int = 200_000, modes: Sequence[str] = ("still",
             "move"), device: str | None = None, num_envs: int | None = None, seeds: Sequence[int] = (0,),
             ranges: dict | None = None, proto: EvalProtocol | None = None,
             progress: Callable[[str, bool], None] | None = None) -> dict[str, Any]:
    """Run the protocol for every mode and seed; returns {'modes': {mode: metrics (mean, std)}, ...}."""
    ck = load_checkpoint(checkpoint)
    robot = robot or ck["robot"]
    proto = proto or EvalProtocol()
    ranges = M.validate_ranges(ranges or M.EVAL_RANGES)
    if samples < 1:
        raise ValueError("--samples must be >= 1")
    from duetwarp.sim import resolve_device

    dev = resolve_device(device)
    if num_envs is None:  # equal batches of at most 16384 (CUDA) / 64 (CPU) envs: no padded partial batch
        cap = 16384 if dev.startswith("cuda") else 64
        num_envs = -(-samples // -(-samples // cap))
    n = num_envs
    ecfg = EnvConfig(randomize=False, seed=0, push_interval_s=0.0)
    env = DuetEnv(robot, n, device=dev, cfg=ecfg, stage=2)
    policy = PolicyAdapter(ck, torch.device(dev))
    t0 = time.perf_counter()
    per_mode: dict[str, Any] = {}
    points: dict[str, list] = {}
    for mode in modes:
        per_seed = []
        for seed in seeds:
            rng = np.random.default_rng(seed)
            cmds = M.sample_commands(samples, ranges, rng, mode=mode)
            acc: dict[str, list] = {}
            batches = int(np.ceil(samples / n))
            for b in range(batches):
                lo, hi = b * n, min((b + 1) * n, samples)
                idx = np.arange(lo, lo + n) % samples  # pad the last batch by wrapping, then drop the pad
                res = run_batch(env, policy, {k: v[idx] for k, v in cmds.items()}, proto, rng)
                m = hi - lo
                for k, val in res.items():
                    acc.setdefault(k, []).append(val[:, :m] if k in WINDOWED else val[:m])
                if progress:
                    done = int(round(20 * (b + 1) / batches))
                    progress(f"[{mode} seed {seed}] |{'#' * done}{'.' * (20 - done)}| batch {b + 1}/{batches} "
                             f"({hi}/{samples} samples, {time.perf_counter() - t0:.0f} s)", b + 1 == batches)
            cat = {k: np.concatenate(v, axis=1 if k in WINDOWED else 0) for k, v in acc.items()}
            tv = np.stack([cmds["vx"], cmds["vy"], cmds["wz"]], axis=1)
            tl = np.stack([cmds["l"], cmds["p"], cmds["y"]], axis=1)
            per_seed.append(M.summarize_metrics(tv, cat["achieved_vel"], tl, cat["achieved_lpy"], cmds["quat"],
                                                cat["achieved_quat"], cat["self_collision"],
                                                cat["min_base_height"], window_axis=0))
            if seed == seeds[0]:
                pos = M.position_errors(tl, cat["achieved_lpy"], window_axis=0)
                ori = M.orientation_errors(cmds["quat"], cat["achieved_quat"], window_axis=0)
                ok = M.success_mask(pos["D"], ori["theta"]) & ~cat["self_collision"]
                points[mode] = cmds["xyz"][ok].round(4).tolist()
        per_mode[mode] = M.aggregate_seeds(per_seed)
    elapsed = time.perf_counter() - t0
    return {"robot": robot, "trained_robot": ck["robot"], "variant": ck["variant"], "iteration": ck["iteration"],
            "samples": samples, "seeds": list(seeds), "num_envs": n, "device": wp.get_device(dev).name,
            "protocol": dataclasses.asdict(proto), "ranges": ranges, "modes": per_mode,
            "workspace_points": points, "elapsed_s": elapsed,
            "samples_per_s": samples * len(seeds) * len(modes) / elapsed}
