"""Scripted commands for interactive play: a JSON list of timed waypoints, linearly interpolated in time.

File format (``examples/trajectories/*.json``)::

    {"description": "optional text",
     "waypoints": [
        {"t": 0.0, "ee": [0.5, 0.3, 0.0, 0.0, 0.0, 0.0], "vel": [0.0, 0.0, 0.0]},
        {"t": 2.0, "ee": [0.6, -0.55, 0.0, 0.0, 0.9, 0.0], "vel": [0.3, 0.0, 0.0]}]}

(a bare list of waypoints is accepted too). Per waypoint, all three keys are required:

* ``t``: time [s] from the start of play, >= 0 and strictly increasing.
* ``ee``: EE target ``[l, p, y, roll, pitch, yaw]``: spherical position (radius l [m], latitude p [rad],
  longitude y [rad]) in the yaw-only base frame whose origin is at the base xy and 0.38 m above the
  ground (x = l cos p cos y, y = l cos p sin y, z = l sin p, so the height above the ground is
  0.38 + l sin p), then the Z-Y-X Euler angles [rad] of the EE orientation in that frame,
  R = Rz(yaw) Ry(pitch) Rx(roll) (positive pitch tilts the gripper's x axis down).
* ``vel``: base velocity command ``[vx, vy, wz]`` (m/s, m/s in the base yaw frame; rad/s yaw rate).

Interpolation: every component, angles included, is interpolated linearly on its value between the
two surrounding waypoints (no angle wrapping). Values are limited to the evaluation ranges
(``duetwarp.tables.metrics.EVAL_RANGES``, every angle within +-pi/2), so no interpolated angle can cross the
+-pi seam and linear interpolation of the Euler values equals the shortest arc of each angle taken
separately (it is not the geodesic between the two orientations). Before the first waypoint its
values hold; after the last one its values hold (``duration`` is the last waypoint's time).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from duetwarp.tables.metrics import EULER_FROM_RANGE, EVAL_RANGES, TRAIN_RANGES

EE_KEYS: tuple[str, ...] = ("l", "p", "y", "roll", "pitch", "yaw")
"""Components of a waypoint's ``ee`` list: l [m], p, y, roll, pitch, yaw [rad]."""
VEL_KEYS: tuple[str, ...] = ("vx", "vy", "wz")
"""Components of a waypoint's ``vel`` list: vx, vy [m/s], wz [rad/s]."""
WAYPOINT_KEYS: tuple[str, ...] = ("t", "ee", "vel")
"""Required (and the only allowed) keys of a waypoint."""
FRAME_HEIGHT: float = 0.38
"""Height of the EE target frame origin above the ground [m]."""


class TrajectoryError(ValueError):
    """A trajectory file is missing, not JSON, or has an invalid waypoint (one-line message)."""


def _range_key(name: str) -> str:
    """Ranges-dict key limiting an ee/vel component (Euler angles map to the alpha/beta/gamma rows)."""
    return EULER_FROM_RANGE.get(name, name)


def _check_range(value: float, name: str, ranges: Mapping[str, Sequence[float]], where: str) -> None:
    """Raise TrajectoryError if value is outside ranges[name] (inclusive, small float tolerance)."""
    lo, hi = (float(v) for v in ranges[_range_key(name)])
    if not (lo - 1e-9 <= value <= hi + 1e-9):
        raise TrajectoryError(f"{where}: {name}={value:g} is out of range [{lo:.4g}, {hi:.4g}]")


@dataclass(frozen=True)
class Trajectory:
    """Validated waypoints: times (K,) [s], EE targets (K, 6) [m, rad] and velocity commands (K, 3)."""

    times: np.ndarray
    """Waypoint times [s], strictly increasing, (K,)."""
    ee: np.ndarray
    """EE targets [l m, p, y, roll, pitch, yaw rad] in the yaw-only frame 0.38 m above the ground, (K, 6)."""
    vel: np.ndarray
    """Velocity commands [vx, vy m/s in the base yaw frame, wz rad/s], (K, 3)."""
    description: str = ""
    """Free text from the file."""
    source: str = "<dict>"
    """Where the trajectory came from (file path), for messages."""

    @property
    def duration(self) -> float:
        """Time of the last waypoint [s]."""
        return float(self.times[-1])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Commands at time t [s]: (ee (6,) [m, rad], vel (3,) [m/s, rad/s]), linear between waypoints, held outside."""
        ee = np.array([np.interp(t, self.times, self.ee[:, k]) for k in range(6)])
        vel = np.array([np.interp(t, self.times, self.vel[:, k]) for k in range(3)])
        return ee, vel

    def sample(self, dt: float, duration: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commands every dt [s] from 0 to duration (default: self.duration): (t (T,), ee (T, 6), vel (T, 3))."""
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        end = self.duration if duration is None else float(duration)
        t = np.arange(int(math.floor(end / dt + 1e-9)) + 1) * dt
        ee = np.stack([np.interp(t, self.times, self.ee[:, k]) for k in range(6)], axis=1)
        vel = np.stack([np.interp(t, self.times, self.vel[:, k]) for k in range(3)], axis=1)
        return t, ee, vel

    def ee_height(self) -> np.ndarray:
        """Height above the ground of each waypoint's EE target [m] = 0.38 + l sin p, (K,)."""
        return FRAME_HEIGHT + self.ee[:, 0] * np.sin(self.ee[:, 1])

    def outside_training(self) -> list[str]:
        """One line per waypoint component outside the training ranges (allowed, but the policy never saw it)."""
        out = []
        for i in range(len(self.times)):
            for name, val in zip(EE_KEYS + VEL_KEYS, np.concatenate([self.ee[i], self.vel[i]])):
                lo, hi = TRAIN_RANGES[_range_key(name)]
                if not lo - 1e-9 <= val <= hi + 1e-9:
                    out.append(f"waypoint {i} (t={self.times[i]:g} s): {name}={val:g} is outside the training "
                               f"range [{lo:.4g}, {hi:.4g}]")
        return out


def _vector(wp_: Mapping[str, Any], key: str, names: tuple[str, ...], where: str) -> np.ndarray:
    """Parse a waypoint's list value of len(names) finite numbers."""
    val = wp_[key]
    if not isinstance(val, (list, tuple)) or len(val) != len(names):
        raise TrajectoryError(f"{where}: '{key}' must be a list of {len(names)} numbers {list(names)}, got {val!r}")
    out = []
    for name, x in zip(names, val):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            raise TrajectoryError(f"{where}: {key} component {name} must be a finite number, got {x!r}")
        out.append(float(x))
    return np.asarray(out, dtype=np.float64)


def parse_trajectory(data: Any, source: str = "<dict>",
                     ranges: Mapping[str, Sequence[float]] | None = None) -> Trajectory:
    """Validate parsed JSON (dict with 'waypoints' or a bare list) into a Trajectory; ranges default to EVAL_RANGES."""
    ranges = EVAL_RANGES if ranges is None else ranges
    description = ""
    if isinstance(data, Mapping):
        unknown = sorted(set(data) - {"waypoints", "description"})
        if unknown:
            raise TrajectoryError(f"{source}: unknown top-level key(s) {unknown}; expected 'waypoints' "
                                  f"(and optionally 'description')")
        if "waypoints" not in data:
            raise TrajectoryError(f"{source}: missing top-level key 'waypoints'")
        description = str(data.get("description", ""))
        data = data["waypoints"]
    if not isinstance(data, list) or len(data) == 0:
        raise TrajectoryError(f"{source}: 'waypoints' must be a non-empty list of "
                              f"{{\"t\", \"ee\", \"vel\"}} objects")
    times, ees, vels = [], [], []
    for i, w in enumerate(data):
        where = f"{source}: waypoint {i}"
        if not isinstance(w, Mapping):
            raise TrajectoryError(f"{where}: must be an object with keys {list(WAYPOINT_KEYS)}, got {w!r}")
        missing = [k for k in WAYPOINT_KEYS if k not in w]
        if missing:
            raise TrajectoryError(f"{where}: missing key(s) {missing} (need {list(WAYPOINT_KEYS)})")
        unknown = sorted(set(w) - set(WAYPOINT_KEYS))
        if unknown:
            raise TrajectoryError(f"{where}: unknown key(s) {unknown} (allowed: {list(WAYPOINT_KEYS)})")
        t = w["t"]
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(float(t)):
            raise TrajectoryError(f"{where}: 't' must be a finite number of seconds, got {t!r}")
        t = float(t)
        if t < 0:
            raise TrajectoryError(f"{where}: 't' must be >= 0 s, got {t:g}")
        if times and t <= times[-1]:
            raise TrajectoryError(f"{where}: 't' must increase strictly ({t:g} s after {times[-1]:g} s)")
        ee = _vector(w, "ee", EE_KEYS, where)
        vel = _vector(w, "vel", VEL_KEYS, where)
        for name, x in zip(EE_KEYS, ee):
            _check_range(x, name, ranges, where)
        for name, x in zip(VEL_KEYS, vel):
            _check_range(x, name, ranges, where)
        times.append(t)
        ees.append(ee)
        vels.append(vel)
    return Trajectory(np.asarray(times), np.stack(ees), np.stack(vels), description, source)


def load_trajectory(path: str | os.PathLike, ranges: Mapping[str, Sequence[float]] | None = None) -> Trajectory:
    """Read and validate a trajectory JSON file; any problem raises TrajectoryError with one line."""
    path = Path(path)
    if not path.is_file():
        raise TrajectoryError(f"trajectory file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TrajectoryError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot be read ({type(exc).__name__})") from None
    return parse_trajectory(data, str(path), ranges)


__all__ = ["EE_KEYS", "VEL_KEYS", "WAYPOINT_KEYS", "FRAME_HEIGHT", "Trajectory", "TrajectoryError",
           "parse_trajectory", "load_trajectory"]
