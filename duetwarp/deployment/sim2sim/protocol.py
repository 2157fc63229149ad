"""Sim-to-sim protocol and measurement: the fixed targets, the timing, numpy geometry (independent of
kernels/math.py) and the per-target errors and survival of a recorded run."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from duetwarp.tables import metrics as M
from duetwarp.simulation.env_config import RewardConfig
from duetwarp.kernels.gait import GAIT_THETA, STAND_CMD_NORM

PolicyFn = Callable[[torch.Tensor, torch.Tensor], Sequence[torch.Tensor]]
"""(loco_obs [B,47], arm_obs [B,31]) -> (leg_q_target, arm_q_target, guidance, leg_actions, arm_actions)."""

TARGET_KEYS: tuple[str, ...] = ("vx", "vy", "wz", "l", "p", "y", "roll", "pitch", "yaw")
"""Columns of a target: velocity command vx, vy [m/s], wz [rad/s] (base yaw frame); EE position l [m], p, y
[rad] in the yaw frame; EE orientation as Z-Y-X Euler roll, pitch, yaw [rad] in the yaw frame."""

TARGETS: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("stand_front", (0.0, 0.0, 0.0, 0.50, 0.20, 0.00, 0.0, 0.0, 0.0)),
    ("stand_left_up", (0.0, 0.0, 0.0, 0.60, 0.40, 0.60, 0.3, -0.3, 0.4)),
    ("stand_right_low", (0.0, 0.0, 0.0, 0.45, -0.30, -0.60, -0.4, 0.3, -0.3)),
    ("walk_forward", (0.5, 0.0, 0.0, 0.50, 0.10, 0.00, 0.0, 0.2, 0.0)),
    ("turn_left", (0.0, 0.0, 0.4, 0.55, 0.30, 0.30, 0.2, 0.0, 0.3)),
    ("walk_back_side", (-0.3, 0.2, 0.0, 0.50, 0.00, -0.30, 0.0, -0.2, -0.3)),
    ("stand_high_far", (0.0, 0.0, 0.0, 0.65, 0.60, 1.00, 0.0, 0.4, 0.8)),
    ("walk_fast", (0.8, 0.0, 0.0, 0.40, -0.20, 0.20, 0.0, 0.0, 0.0)),
)
"""Fixed targets (name, TARGET_KEYS values), all inside the evaluation ranges; ``--targets N`` takes the first N."""

ERROR_KEYS: tuple[str, ...] = ("vx", "vy", "wz", "l", "p", "y", "D", "alpha", "beta", "gamma")
"""Reported tracking errors (m/s, m/s, rad/s, m, rad, rad, m, rad, rad, rad)."""

GAIT_FREQUENCY = RewardConfig.gait_frequency
"""Trot frequency [Hz] of the gait clock (the EnvConfig default)."""


@dataclass(frozen=True)
class Sim2SimProtocol:
    """Timing of one sim-to-sim target (the evaluation protocol without the push)."""

    hold_s: float = 6.0
    """Time each target is held [s] (4 s to reach + 2 s measured)."""
    measure_s: float = 2.0
    """Errors are averaged over the last measure_s [s]."""
    settle_s: float = 1.0
    """Survival ignores the first settle_s [s] (the drop from the 0.342 m spawn height)."""
    survival_height: float = M.SURVIVAL_HEIGHT
    """Survival: the trunk origin stays above this height [m] (after settle_s)."""

    def steps(self, dt: float) -> tuple[int, int, int]:
        """(total, measured, settle) policy steps for policy period dt [s]."""
        total, meas, settle = (int(round(s / dt)) for s in (self.hold_s, self.measure_s, self.settle_s))
        if not 0 < meas <= total or settle >= total:
            raise ValueError(f"need 0 < measure_s <= hold_s and settle_s < hold_s, got {self}")
        return total, meas, settle


# ----------------------------------------------------------------------------------------------
# numpy geometry (independent of kernels/math.py)
# ----------------------------------------------------------------------------------------------
def quat_wxyz_to_rpy(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler (roll, pitch, yaw) [rad] of a MuJoCo unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix about z by a [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zyx_to_mat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) from Z-Y-X Euler angles [rad]."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rot_z(yaw) @ ry @ rx


def rot_6d(R: np.ndarray) -> np.ndarray:
    """6D encoding of a rotation matrix: first two columns, column-major (r11, r21, r31, r12, r22, r32)."""
    return np.concatenate([R[:, 0], R[:, 1]])


def rot6d_to_mat(r6: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from 6D encodings (..., 6) by Gram-Schmidt."""
    a, b = r6[..., 0:3], r6[..., 3:6]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def lpy_of_point(p: np.ndarray) -> np.ndarray:
    """(l [m], p [rad], y [rad]) of a point [m] in the yaw frame: l = |p|, p = atan2(z, |xy|), y = atan2(y, x)."""
    return np.array([np.linalg.norm(p), math.atan2(p[2], math.hypot(p[0], p[1])), math.atan2(p[1], p[0])])


def included_angles_of(R: np.ndarray) -> np.ndarray:
    """Paper's [alpha, beta, gamma] = [atan2(r21, r11), atan2(r32, r22), atan2(r13, r33)] [rad] of R."""
    return np.array([math.atan2(R[1, 0], R[0, 0]), math.atan2(R[2, 1], R[1, 1]), math.atan2(R[0, 2], R[2, 2])])


def gait_clock(t: float, command_vel: np.ndarray) -> np.ndarray:
    """Clock [FR, FL, RR, RL] = sin(2 pi phase), phases [t, t+0.5, t+0.5, t] (theta [0.5, 0, 0]); ones when standing."""
    if float(np.linalg.norm(command_vel[:3])) < STAND_CMD_NORM:
        return np.ones(4)
    th1, th2, th3 = GAIT_THETA
    phases = np.array([t + th2 + th3, t + th1 + th3, t + th1, t + th2]) % 1.0
    return np.sin(2.0 * np.pi * phases)

# ----------------------------------------------------------------------------------------------
# targets and per-target results
# ----------------------------------------------------------------------------------------------
def fixed_targets(n: int | None) -> list[tuple[str, np.ndarray]]:
    """First n of TARGETS as (name, values) with values an array over TARGET_KEYS (all if None)."""
    n = len(TARGETS) if n is None else n
    if not 1 <= n <= len(TARGETS):
        raise ValueError(f"--targets must be in [1, {len(TARGETS)}], got {n}")
    return [(name, np.asarray(v, float)) for name, v in TARGETS[:n]]


def target_errors(target: np.ndarray, vel: np.ndarray, lpy: np.ndarray, R: np.ndarray) -> dict[str, float]:
    """Window-mean errors of one target from per-step base velocities (T,3), EE lpy (T,3) and rotations (T,3,3)."""
    tq = M.euler_zyx_to_quat(target[6], target[7], target[8])
    aq = Rotation.from_matrix(R).as_quat()  # xyzw
    out = {}
    out.update(M.velocity_errors(target[0:3], vel, window_axis=0))
    out.update(M.position_errors(target[3:6], lpy, window_axis=0))
    out.update({k: v for k, v in M.orientation_errors(tq, aq, window_axis=0).items() if k in ERROR_KEYS})
    return {k: float(out[k]) for k in ERROR_KEYS}


def record_steps(total: int, meas: int, settle: int, step: Callable[[], tuple[np.ndarray, ...]]) -> dict[str, Any]:
    """Run `total` steps of `step` (returns height, vel, lpy, R, ended); keep the last `meas` measurements."""
    vel, lpy, rot, heights = [], [], [], []
    ended = False
    for t in range(total):
        h, v, l, R, done = step()
        ended |= bool(done)
        heights.append(h)
        if t >= total - meas:
            vel.append(v)
            lpy.append(l)
            rot.append(R)
    heights = np.asarray(heights)
    return {"vel": np.asarray(vel), "lpy": np.asarray(lpy), "rot": np.asarray(rot), "heights": heights,
            "min_height": float(heights[settle:].min()), "ended": ended}


def summarize_run(target: np.ndarray, rec: dict[str, Any], proto: Sim2SimProtocol) -> dict[str, Any]:
    """Errors, survival and window-mean achieved values of one recorded run."""
    errs = target_errors(target, rec["vel"], rec["lpy"], rec["rot"])
    ok = bool(rec["min_height"] > proto.survival_height and not rec["ended"] and np.isfinite(rec["heights"]).all())
    return {"errors": errs, "survived": ok, "min_height": rec["min_height"], "terminated": rec["ended"],
            "mean_ee_xyz": M.lpy_to_xyz(rec["lpy"]).mean(0).tolist(), "mean_vel": rec["vel"].mean(0).tolist(),
            "final_height": float(rec["heights"][-1]), "heights": rec["heights"].tolist()}

def aggregate(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Mean errors over targets (survivors only, NaN if none) and survival rate [%]."""
    alive = [r for r in rows if r["survived"]]
    out = {k: float(np.mean([r["errors"][k] for r in alive])) if alive else float("nan") for k in ERROR_KEYS}
    out["survival"] = 100.0 * len(alive) / max(len(rows), 1)
    return out
