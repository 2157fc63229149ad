"""Evaluation metrics of the RoboDuet paper (section "Metrics"), pure numpy, vectorised over samples.

Frames and units used throughout (see docs/CONVENTIONS.md):

* Velocities: ``v_x``, ``v_y`` in m/s and ``omega_z`` in rad/s, expressed in the robot base frame
  (the same frame the velocity command is given in; for a level base this equals the yaw-only frame).
* EE position: spherical ``(l, p, y)`` = (radius m, latitude rad, longitude rad) in the yaw-only base
  frame whose origin is at the base xy position and 0.38 m above the ground;
  Cartesian ``x = l cos p cos y``, ``y = l cos p sin y``, ``z = l sin p`` (m, same frame).
* EE orientation: unit quaternions ``(x, y, z, w)`` of the EE frame expressed in the yaw-only base frame.
  Included angles ``[alpha, beta, gamma] = [atan2(r21, r11), atan2(r32, r22), atan2(r13, r33)]`` (rad)
  of the rotation matrix ``R`` (1-based ``r_ij``).
* Orientation targets are sampled as Z-Y-X Euler angles ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

Every per-sample function works on arrays whose last axis holds the components (or on plain
per-sample arrays) with any leading shape; pass ``window_axis`` to average the per-step errors over
the 2 s measurement window (e.g. arrays shaped ``(T, N, 3)`` with ``window_axis=0``), which is what the
released RoboDuet evaluation does (per-step errors, then the mean).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np

__all__ = [
    "RANGE_KEYS",
    "EULER_FROM_RANGE",
    "TRAIN_RANGES",
    "EVAL_RANGES",
    "SURVIVAL_HEIGHT",
    "SUCCESS_DISTANCE",
    "SUCCESS_ANGLE",
    "THETA_AXIS",
    "validate_ranges",
    "sample_commands",
    "wrap_to_pi",
    "lpy_to_xyz",
    "euler_zyx_to_quat",
    "quat_to_matrix",
    "matrix_geodesic_distance",
    "axis_angle_matrix",
    "included_angles",
    "included_angles_of_matrix",
    "velocity_errors",
    "position_errors",
    "orientation_errors",
    "quat_geodesic_distance",
    "axis_angle_error",
    "survival_mask",
    "survival_rate",
    "success_mask",
    "solvability",
    "convex_hull_volume",
    "workspace_volume",
    "mean_std",
    "aggregate_seeds",
    "sample_errors",
    "summarize_errors",
    "summarize_metrics",
]

# --------------------------------------------------------------------------------------------------
# Sample space (paper Table "Ranges of Commands Used in Training and Evaluation")
# --------------------------------------------------------------------------------------------------

#: Keys of a ranges dict and their units: vx m/s, vy m/s, wz rad/s, l m, p/y/alpha/beta/gamma rad.
RANGE_KEYS: tuple[str, ...] = ("vx", "vy", "wz", "l", "p", "y", "alpha", "beta", "gamma")

#: Which table row gives the sampling range of which Z-Y-X Euler angle.  The paper samples
#: "[roll, pitch, yaw]" and lists the ranges as alpha, beta, gamma in that order; the released code
#: samples roll in +-0.45pi, pitch in +-pi/3, yaw in +-75 deg (= +-0.42pi), i.e. the table rows
#: alpha/beta/gamma are the roll/pitch/yaw sampling ranges.  (At evaluation all three are +-pi/2, so the
#: choice does not affect the evaluation sample space.)
EULER_FROM_RANGE: dict[str, str] = {"roll": "alpha", "pitch": "beta", "yaw": "gamma"}

_PI = math.pi

#: Training command ranges (low, high).  v_y is not in the paper's table: +-0.6 m/s is the original
#: code's ``limit_vel_y``.
TRAIN_RANGES: dict[str, tuple[float, float]] = {
    "vx": (-1.00, 1.00),
    "vy": (-0.60, 0.60),
    "wz": (-0.60, 0.60),
    "l": (0.30, 0.70),
    "p": (-0.45 * _PI, 0.45 * _PI),
    "y": (-0.50 * _PI, 0.50 * _PI),
    "alpha": (-0.45 * _PI, 0.45 * _PI),
    "beta": (-0.33 * _PI, 0.33 * _PI),
    "gamma": (-0.42 * _PI, 0.42 * _PI),
}

#: Evaluation command ranges (low, high), slightly larger than training.  v_y is not in the paper's
#: table: +-1.0 m/s is what the released evaluation script (evaluation/test_tracking_error.py) uses.
EVAL_RANGES: dict[str, tuple[float, float]] = {
    "vx": (-1.50, 1.50),
    "vy": (-1.00, 1.00),
    "wz": (-1.00, 1.00),
    "l": (0.20, 0.80),
    "p": (-0.50 * _PI, 0.50 * _PI),
    "y": (-0.50 * _PI, 0.50 * _PI),
    "alpha": (-0.50 * _PI, 0.50 * _PI),
    "beta": (-0.50 * _PI, 0.50 * _PI),
    "gamma": (-0.50 * _PI, 0.50 * _PI),
}

#: A robot survives the push test if its base height stays strictly above this (m, world z).
SURVIVAL_HEIGHT: float = 0.26
#: Success threshold on the Euclidean EE position error D (m).
SUCCESS_DISTANCE: float = 0.03
#: Success threshold on the axis angle error theta (rad) = pi/36 = 5 deg.
SUCCESS_ANGLE: float = math.pi / 36.0
#: Unit vector u (EE frame) used for theta; (0, 0, 1) as in the released evaluation code.
THETA_AXIS: tuple[float, float, float] = (0.0, 0.0, 1.0)


def validate_ranges(ranges: Mapping[str, Sequence[float]]) -> dict[str, tuple[float, float]]:
    """Check a ranges dict (keys RANGE_KEYS, SI units) and return it as {key: (low, high)} floats."""
    out: dict[str, tuple[float, float]] = {}
    missing = [k for k in RANGE_KEYS if k not in ranges]
    if missing:
        raise ValueError(f"ranges is missing key(s) {missing}; expected {list(RANGE_KEYS)}")
    for key in RANGE_KEYS:
        value = ranges[key]
        try:
            low, high = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"range {key!r} must be a (low, high) pair of numbers, got {value!r}") from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"range {key!r} must be finite, got ({low}, {high})")
        if low > high:
            raise ValueError(f"range {key!r} has low > high: ({low}, {high})")
        out[key] = (low, high)
    return out


def sample_commands(
    n: int,
    ranges: Mapping[str, Sequence[float]],
    rng: np.random.Generator | int | None = None,
    mode: Literal["still", "move"] = "still",
) -> dict[str, np.ndarray]:
    """Sample n commands uniformly from ranges (SI units); mode "still" zeroes all velocity commands.

    Returns float64 arrays: ``vx``, ``vy`` (m/s, base frame), ``wz`` (rad/s), ``l`` (m), ``p``, ``y``
    (rad, yaw-only frame), the Z-Y-X Euler angles ``roll``, ``pitch``, ``yaw`` (rad, drawn from the
    alpha/beta/gamma ranges as in EULER_FROM_RANGE), the resulting included angles ``alpha``, ``beta``,
    ``gamma`` (rad), the target quaternion ``quat`` (n, 4) xyzw and Cartesian target ``xyz`` (n, 3) m,
    both in the yaw-only base frame.  Velocity ranges are validated but unused in "still" mode.
    """
    r = validate_ranges(ranges)
    if mode not in ("still", "move"):
        raise ValueError(f"mode must be 'still' or 'move', got {mode!r}")
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def draw(key: str) -> np.ndarray:
        low, high = r[key]
        return gen.uniform(low, high, size=n)

    out: dict[str, np.ndarray] = {}
    for key in ("vx", "vy", "wz"):
        v = draw(key)  # always drawn so that the pose samples do not depend on the mode
        out[key] = v if mode == "move" else np.zeros(n)
    for key in ("l", "p", "y"):
        out[key] = draw(key)
    for euler in ("roll", "pitch", "yaw"):
        out[euler] = draw(EULER_FROM_RANGE[euler])
    quat = euler_zyx_to_quat(out["roll"], out["pitch"], out["yaw"])
    abg = included_angles(quat)
    out["alpha"], out["beta"], out["gamma"] = abg[..., 0], abg[..., 1], abg[..., 2]
    out["quat"] = quat
    out["xyz"] = lpy_to_xyz(np.stack([out["l"], out["p"], out["y"]], axis=-1))
    return out


# --------------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------------


def wrap_to_pi(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def lpy_to_xyz(lpy: np.ndarray) -> np.ndarray:
    """Spherical (l m, p rad, y rad) in the yaw-only frame, shape (..., 3) -> Cartesian (..., 3) m."""
    a = np.asarray(lpy, dtype=np.float64)
    l, p, y = a[..., 0], a[..., 1], a[..., 2]
    return np.stack([l * np.cos(p) * np.cos(y), l * np.cos(p) * np.sin(y), l * np.sin(p)], axis=-1)


def _normalize_quat(q: np.ndarray) -> np.ndarray:
    """Normalise xyzw quaternions (..., 4) to unit length (zero quaternions become NaN)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternions must have last axis 4 (x, y, z, w), got shape {q.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of xyzw quaternions (..., 4)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def euler_zyx_to_quat(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles (rad), R = Rz(yaw) Ry(pitch) Rx(roll) -> unit quaternions (..., 4) xyzw."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (roll, pitch, yaw)))
    z = np.zeros_like(roll)
    qx = np.stack([np.sin(roll / 2), z, z, np.cos(roll / 2)], axis=-1)
    qy = np.stack([z, np.sin(pitch / 2), z, np.cos(pitch / 2)], axis=-1)
    qz = np.stack([z, z, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)
    return _quat_mul(qz, _quat_mul(qy, qx))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """xyzw quaternions (..., 4), normalised first -> rotation matrices (..., 3, 3) (rows r_i1..r_i3)."""
    x, y, z, w = np.moveaxis(_normalize_quat(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def included_angles(q: np.ndarray) -> np.ndarray:
    """Paper's included angles [alpha, beta, gamma] (rad) of xyzw quaternions (..., 4) -> (..., 3)."""
    return included_angles_of_matrix(quat_to_matrix(q))


def included_angles_of_matrix(m: np.ndarray) -> np.ndarray:
    """Paper's included angles [alpha, beta, gamma] (rad) of rotation matrices (..., 3, 3) -> (..., 3)."""
    alpha = np.arctan2(m[..., 1, 0], m[..., 0, 0])  # atan2(r21, r11)
    beta = np.arctan2(m[..., 2, 1], m[..., 1, 1])  # atan2(r32, r22)
    gamma = np.arctan2(m[..., 0, 2], m[..., 2, 2])  # atan2(r13, r33)
    return np.stack([alpha, beta, gamma], axis=-1)


def _window_axis(window_axis: int | None, ndim: int) -> int | None:
    """Normalise a window axis of a (..., k) component array to a non-negative sample-axis index."""
    if window_axis is None:
        return None
    ax = int(window_axis) + (ndim if window_axis < 0 else 0)
    if not 0 <= ax < ndim - 1:
        raise ValueError(
            f"window_axis {window_axis} must be a leading (non-component) axis of a {ndim}-d array"
        )
    return ax


def _window_mean(err: np.ndarray, axis: int | None) -> np.ndarray:
    """Average per-step errors over the (normalised) measurement-window axis; no-op for None."""
    return err if axis is None else np.mean(err, axis=axis)


def _last3(a: np.ndarray, name: str) -> np.ndarray:
    """Return a as float64 and check that its last axis has 3 components."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have last axis 3, got shape {a.shape}")
    return a


# --------------------------------------------------------------------------------------------------
# Per-sample errors
# --------------------------------------------------------------------------------------------------


def velocity_errors(
    target_vel: np.ndarray, achieved_vel: np.ndarray, window_axis: int | None = None
) -> dict[str, np.ndarray]:
    """Absolute velocity errors |dv_x|, |dv_y| (m/s), |d omega_z| (rad/s) of (..., 3) [vx, vy, wz] arrays.

    Both arrays are in the base frame (the frame the velocity command is given in).
    Returns {"vx", "vy", "wz"} per-sample arrays (averaged over window_axis if given).
    """
    t, a = _last3(target_vel, "target_vel"), _last3(achieved_vel, "achieved_vel")
    err = _window_mean(np.abs(a - t), _window_axis(window_axis, max(a.ndim, t.ndim)))
    return {"vx": err[..., 0], "vy": err[..., 1], "wz": err[..., 2]}


def position_errors(
    target_lpy: np.ndarray, achieved_lpy: np.ndarray, window_axis: int | None = None
) -> dict[str, np.ndarray]:
    """EE position errors |dl| (m), |dp|, |dy| (rad, wrapped to [-pi, pi]) and Euclidean D (m).

    Inputs are (..., 3) spherical (l, p, y) in the yaw-only base frame; D is the distance between
    the corresponding Cartesian points.  Returns {"l", "p", "y", "D"} (averaged over window_axis).
    """
    t, a = _last3(target_lpy, "target_lpy"), _last3(achieved_lpy, "achieved_lpy")
    dl = np.abs(a[..., 0] - t[..., 0])
    dp = np.abs(wrap_to_pi(a[..., 1] - t[..., 1]))
    dy = np.abs(wrap_to_pi(a[..., 2] - t[..., 2]))
    d = np.linalg.norm(lpy_to_xyz(a) - lpy_to_xyz(t), axis=-1)
    ax = _window_axis(window_axis, max(a.ndim, t.ndim))
    return {k: _window_mean(v, ax) for k, v in (("l", dl), ("p", dp), ("y", dy), ("D", d))}


def quat_geodesic_distance(q_target: np.ndarray, q_achieved: np.ndarray) -> np.ndarray:
    """Quaternion geodesic distance zeta (rad, in [0, pi]) between xyzw quaternions (..., 4).

    zeta = 2 arccos(|<q_t, q_a>|) after normalising both quaternions, i.e. the angle of the relative
    rotation (sign-invariant: q and -q give the same value).  Computed as 2 atan2(|v|, |w|) of the
    relative quaternion conj(q_t) * q_a for accuracy near zero.
    """
    qt, qa = _normalize_quat(q_target), _normalize_quat(q_achieved)
    qt_conj = qt * np.array([-1.0, -1.0, -1.0, 1.0])
    rel = _quat_mul(qt_conj, qa)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))


def matrix_geodesic_distance(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) of the rotation between rotation matrices r_a and r_b (..., 3, 3):
    arccos((trace(r_a^T r_b) - 1) / 2), the matrix form of quat_geodesic_distance."""
    c = 0.5 * (np.einsum("...ij,...ij->...", np.asarray(r_a, np.float64), np.asarray(r_b, np.float64)) - 1.0)
    return np.arccos(np.clip(c, -1.0, 1.0))


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of angles (...,) [rad] about axes (..., 3) (normalised first; Rodrigues:
    R = I + sin(a) K + (1 - cos(a)) K^2, K the axis' cross-product matrix)."""
    k = np.asarray(axis, np.float64)
    k = k / np.linalg.norm(k, axis=-1, keepdims=True)
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    a = np.asarray(angle, np.float64)[..., None, None]
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def axis_angle_error(
    q_target: np.ndarray, q_achieved: np.ndarray, u: Sequence[float] = THETA_AXIS
) -> np.ndarray:
    """theta (rad, [0, pi]): angle between R_target u and R_achieved u for a unit vector u (EE frame).

    u is normalised; default (0, 0, 1) as in the released RoboDuet evaluation.
    """
    u_arr = np.asarray(u, dtype=np.float64)
    if u_arr.shape != (3,) or not np.all(np.isfinite(u_arr)) or np.linalg.norm(u_arr) == 0:
        raise ValueError(f"u must be a finite non-zero 3-vector, got {u!r}")
    u_arr = u_arr / np.linalg.norm(u_arr)
    vt = quat_to_matrix(q_target) @ u_arr
    va = quat_to_matrix(q_achieved) @ u_arr
    return np.arctan2(np.linalg.norm(np.cross(vt, va), axis=-1), np.sum(vt * va, axis=-1))


def orientation_errors(
    target_quat: np.ndarray,
    achieved_quat: np.ndarray,
    u: Sequence[float] = THETA_AXIS,
    window_axis: int | None = None,
) -> dict[str, np.ndarray]:
    """EE orientation errors |d alpha|, |d beta|, |d gamma| (rad, wrapped), zeta (rad) and theta (rad).

    Inputs are (..., 4) xyzw quaternions of the EE in the yaw-only base frame (normalised here).
    Returns {"alpha", "beta", "gamma", "zeta", "theta"} (averaged over window_axis if given).
    """
    abg_t, abg_a = included_angles(target_quat), included_angles(achieved_quat)
    d = np.abs(wrap_to_pi(abg_a - abg_t))
    out = {
        "alpha": d[..., 0],
        "beta": d[..., 1],
        "gamma": d[..., 2],
        "zeta": quat_geodesic_distance(target_quat, achieved_quat),
        "theta": axis_angle_error(target_quat, achieved_quat, u),
    }
    ax = _window_axis(window_axis, max(np.ndim(achieved_quat), np.ndim(target_quat)))
    return {k: _window_mean(v, ax) for k, v in out.items()}


# --------------------------------------------------------------------------------------------------
# Rates and workspace
# --------------------------------------------------------------------------------------------------


def survival_mask(
    base_height: np.ndarray, threshold: float = SURVIVAL_HEIGHT, window_axis: int | None = None
) -> np.ndarray:
    """Boolean survivors: min base height (m above ground) over the push window > threshold (0.26 m).

    base_height is the per-sample minimum (N,), or per-step heights with window_axis set (the minimum
    is then taken over that axis).  NaN heights count as not surviving.
    """
    h = np.asarray(base_height, dtype=np.float64)
    if window_axis is not None:
        h = np.min(h, axis=window_axis)
    return h > threshold


def survival_rate(
    base_height: np.ndarray, threshold: float = SURVIVAL_HEIGHT, window_axis: int | None = None
) -> float:
    """Survival rate in % of samples whose min base height (m) stays > threshold; NaN if no samples."""
    mask = survival_mask(base_height, threshold, window_axis)
    return float(100.0 * mask.mean()) if mask.size else float("nan")


def success_mask(
    distance: np.ndarray,
    theta: np.ndarray,
    max_distance: float = SUCCESS_DISTANCE,
    max_theta: float = SUCCESS_ANGLE,
) -> np.ndarray:
    """Boolean reached: D <= 0.03 m and theta <= pi/36 rad (window-averaged per-sample errors)."""
    return (np.asarray(distance, dtype=np.float64) <= max_distance) & (
        np.asarray(theta, dtype=np.float64) <= max_theta
    )


def solvability(
    distance: np.ndarray,
    theta: np.ndarray,
    self_collision: np.ndarray | None = None,
    max_distance: float = SUCCESS_DISTANCE,
    max_theta: float = SUCCESS_ANGLE,
) -> float:
    """Solvability in %: share of samples reached (success_mask) with no self-collision at any time.

    self_collision is a per-sample bool "collided at any point of the episode" (None = never).
    NaN if there are no samples.
    """
    ok = success_mask(distance, theta, max_distance, max_theta)
    if self_collision is not None:
        ok = ok & ~np.asarray(self_collision, dtype=bool)
    return float(100.0 * ok.mean()) if ok.size else float("nan")


def convex_hull_volume(points: np.ndarray, rel_tol: float = 1e-9) -> float:
    """Volume (m^3) of the convex hull of (N, 3) points (m); 0.0 for < 4 points or a degenerate set.

    A set is degenerate when its centred points have 3D extent below rel_tol times their size
    (collinear/coplanar), or when qhull fails.  Non-finite rows are dropped.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] < 4:
        return 0.0
    centred = p - p.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[0] == 0.0 or s[2] <= rel_tol * s[0]:
        return 0.0
    import trimesh  # local import: only needed here

    try:
        vol = float(trimesh.convex.convex_hull(p).volume)
    except Exception:  # qhull failure on a (near-)degenerate set
        return 0.0
    return vol if math.isfinite(vol) and vol > 0.0 else 0.0


def workspace_volume(
    target_lpy: np.ndarray,
    distance: np.ndarray,
    theta: np.ndarray,
    self_collision: np.ndarray | None = None,
    max_distance: float = SUCCESS_DISTANCE,
    max_theta: float = SUCCESS_ANGLE,
) -> float:
    """Workspace (m^3): convex-hull volume of the Cartesian target positions of successful samples.

    target_lpy (N, 3) are the commanded (l, p, y) in the yaw-only base frame; a sample counts when it
    passes success_mask(distance, theta) and never self-collided (self_collision per-sample bool).
    """
    ok = success_mask(distance, theta, max_distance, max_theta)
    if self_collision is not None:
        ok = ok & ~np.asarray(self_collision, dtype=bool)
    xyz = lpy_to_xyz(_last3(target_lpy, "target_lpy").reshape(-1, 3))
    return convex_hull_volume(xyz[np.asarray(ok).reshape(-1)])


# --------------------------------------------------------------------------------------------------
# Aggregation
# --------------------------------------------------------------------------------------------------


def mean_std(values: Sequence[float] | np.ndarray, ddof: int = 0) -> tuple[float, float]:
    """Mean and standard deviation (population, ddof=0 by default) of per-seed scalars."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        raise ValueError("mean_std needs at least one value")
    std = float(np.std(v, ddof=ddof)) if v.size > ddof else float("nan")
    return float(np.mean(v)), std


def aggregate_seeds(
    per_seed: Sequence[Mapping[str, float]], ddof: int = 0
) -> dict[str, tuple[float, float]]:
    """Aggregate per-seed metric dicts {name: scalar} into {name: (mean, std)} (same keys required)."""
    if len(per_seed) == 0:
        raise ValueError("aggregate_seeds needs at least one seed")
    keys = list(per_seed[0].keys())
    for i, d in enumerate(per_seed):
        if set(d.keys()) != set(keys):
            raise ValueError(f"seed {i} has keys {sorted(d.keys())}, expected {sorted(keys)}")
    return {k: mean_std([float(d[k]) for d in per_seed], ddof=ddof) for k in keys}


def sample_errors(
    target_vel: np.ndarray,
    achieved_vel: np.ndarray,
    target_lpy: np.ndarray,
    achieved_lpy: np.ndarray,
    target_quat: np.ndarray,
    achieved_quat: np.ndarray,
    window_axis: int | None = None,
    u: Sequence[float] = THETA_AXIS,
) -> dict[str, np.ndarray]:
    """Per-sample errors {vx, vy, wz, l, p, y, D, alpha, beta, gamma, zeta, theta} in SI units (m/s, rad/s, m,
    rad), flattened to (N,) and averaged over window_axis if given, and ``hit_share`` [0-1]: the share of the
    window's steps at which D < SUCCESS_DISTANCE and zeta < SUCCESS_ANGLE (strict), the test of the released
    evaluation script's workspace points (a sample with hit_share > 0 was within both at some step; see
    summarize_errors' ``*_any_step``).

    Inputs as in velocity_errors / position_errors / orientation_errors (target arrays may be (N, k) even when
    achieved ones carry a window axis: they are broadcast).
    """
    av, al, aq = (np.asarray(x, dtype=np.float64) for x in (achieved_vel, achieved_lpy, achieved_quat))
    tv = np.broadcast_to(np.asarray(target_vel, dtype=np.float64), av.shape)
    tl = np.broadcast_to(np.asarray(target_lpy, dtype=np.float64), al.shape)
    tq = np.broadcast_to(np.asarray(target_quat, dtype=np.float64), aq.shape)
    steps: dict[str, np.ndarray] = {}  # per step, then averaged over the window
    steps.update(velocity_errors(tv, av))
    steps.update(position_errors(tl, al))
    steps.update(orientation_errors(tq, aq, u))
    steps["hit_share"] = ((steps["D"] < SUCCESS_DISTANCE) & (steps["zeta"] < SUCCESS_ANGLE)).astype(np.float64)
    ax = _window_axis(window_axis, av.ndim)
    return {k: _window_mean(v, ax).reshape(-1) for k, v in steps.items()}


def summarize_errors(
    errs: Mapping[str, np.ndarray],
    target_lpy: np.ndarray,
    self_collision: np.ndarray | None = None,
    min_base_height: np.ndarray | None = None,
    exclude_collided: bool = True,
    pose_thresholds: tuple[float, float] | None = None,
) -> dict[str, float]:
    """All paper metrics as SI scalars from per-sample errors (the keys of sample_errors, each (N,)).

    target_lpy (N, 3) are the commanded (l m, p rad, y rad) for the workspace; self_collision (N,) bool,
    min_base_height (N,) m during the push.  Keys: vx, vy (m/s), wz (rad/s), l (m), p, y (rad), D (m), alpha,
    beta, gamma, zeta, theta (rad), success (%), solvability (%), workspace (m^3), survival (%, only if
    min_base_height is given), n (sample count).  Tracking errors average samples with finite errors and, if
    exclude_collided, no self-collision (as in the released evaluation code); success/solvability/workspace
    count over all samples.

    With ``hit_share`` among the errors (sample_errors' share of window steps within 3 cm and 5 deg of zeta):
    solvability_any_step (%) and workspace_any_step (m^3) count a sample that was within D < 3 cm and zeta < 5 deg
    at any step of the window and never self-collided, the released evaluation script's rule for its workspace
    points (docs/CONVENTIONS.md), beside ours (window-mean D <= 3 cm and theta <= 5 deg).

    The paper's FB+IK comparison judges both methods "under the same error threshold", RoboDuet's mean D and
    zeta (docs/CONVENTIONS.md): solvability_at_thr (%) and workspace_at_thr (m^3) are solvability and workspace
    with D <= thr_D [m] and zeta <= thr_zeta [rad] in place of 3 cm / 5 deg. pose_thresholds = (thr_D, thr_zeta)
    (a baseline: the RoboDuet means its IK was given); None = this run's own mean D and zeta (a RoboDuet run).
    """
    flat = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in errs.items()}
    n = flat["D"].shape[0]
    coll = np.zeros(n, dtype=bool) if self_collision is None else np.asarray(self_collision, bool).reshape(-1)
    if coll.shape[0] != n:
        raise ValueError(f"self_collision has {coll.shape[0]} samples, expected {n}")
    valid = np.all(np.stack([np.isfinite(v) for v in flat.values()]), axis=0)
    if exclude_collided:
        valid &= ~coll
    out: dict[str, float] = {
        k: (float(np.mean(v[valid])) if valid.any() else float("nan")) for k, v in flat.items()
    }
    ok = success_mask(flat["D"], flat["theta"])
    out["success"] = float(100.0 * ok.mean()) if n else float("nan")
    out["solvability"] = solvability(flat["D"], flat["theta"], coll)
    out["workspace"] = workspace_volume(np.asarray(target_lpy).reshape(-1, 3), flat["D"], flat["theta"], coll)
    thr_d, thr_z = (out["D"], out["zeta"]) if pose_thresholds is None else map(float, pose_thresholds)
    out["thr_D"], out["thr_zeta"] = thr_d, thr_z
    out["solvability_at_thr"] = solvability(flat["D"], flat["zeta"], coll, thr_d, thr_z)
    out["workspace_at_thr"] = workspace_volume(np.asarray(target_lpy).reshape(-1, 3), flat["D"], flat["zeta"], coll,
                                               thr_d, thr_z)
    if "hit_share" in flat:
        hit = (flat["hit_share"] > 0.0) & ~coll
        out["solvability_any_step"] = float(100.0 * hit.mean()) if n else float("nan")
        out["workspace_any_step"] = convex_hull_volume(lpy_to_xyz(np.asarray(target_lpy).reshape(-1, 3))[hit])
    if min_base_height is not None:
        out["survival"] = survival_rate(np.asarray(min_base_height).reshape(-1))
    out["n"] = float(n)
    return out


def summarize_metrics(
    target_vel: np.ndarray,
    achieved_vel: np.ndarray,
    target_lpy: np.ndarray,
    achieved_lpy: np.ndarray,
    target_quat: np.ndarray,
    achieved_quat: np.ndarray,
    self_collision: np.ndarray | None = None,
    min_base_height: np.ndarray | None = None,
    window_axis: int | None = None,
    exclude_collided: bool = True,
    u: Sequence[float] = THETA_AXIS,
) -> dict[str, float]:
    """All paper metrics of one evaluation run as SI scalars: summarize_errors of sample_errors (see both)."""
    errs = sample_errors(target_vel, achieved_vel, target_lpy, achieved_lpy, target_quat, achieved_quat,
                         window_axis, u)
    al = np.asarray(achieved_lpy)
    tl = np.broadcast_to(np.asarray(target_lpy, dtype=np.float64), al.shape)
    ax = _window_axis(window_axis, al.ndim)
    tl_samples = tl if ax is None else np.take(tl, 0, axis=ax)
    return summarize_errors(errs, tl_samples.reshape(-1, 3), self_collision, min_base_height, exclude_collided)
