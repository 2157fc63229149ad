"""Teleoperation of a policy: the command frame (the yaw-only frame every EE command is given in), the key map of the
original RoboDuet keyboard play, and Teleop, the command state that keys, sliders and the gizmo edit (no viser
here)."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Sequence
import numpy as np
from duetwarp.tables.metrics import EULER_FROM_RANGE, EVAL_RANGES, TRAIN_RANGES
from duetwarp.playback.trajectories import EE_KEYS, FRAME_HEIGHT, VEL_KEYS


@dataclass(frozen=True)
class KeyBinding:
    """One key of the teleoperation key map: a press adds `delta` to command component `name`."""

    key: str
    """viser hotkey name (a letter or digit; digits match the top row and the numpad)."""
    name: str
    """Command component (EE_KEYS, VEL_KEYS) or an action: 'stop', 'reset', 'home'."""
    delta: float
    """Step per press [m, rad, m/s or rad/s]; 0 for actions."""
    label: str
    """What it does, for the key list."""


KEY_MAP: tuple[KeyBinding, ...] = (
    KeyBinding("8", "vx", 0.1, "forward (vx +0.1 m/s)"),
    KeyBinding("5", "vx", -0.1, "backward (vx -0.1 m/s)"),
    KeyBinding("4", "vy", 0.1, "left (vy +0.1 m/s)"),
    KeyBinding("6", "vy", -0.1, "right (vy -0.1 m/s)"),
    KeyBinding("7", "wz", 0.1, "turn left (wz +0.1 rad/s)"),
    KeyBinding("9", "wz", -0.1, "turn right (wz -0.1 rad/s)"),
    KeyBinding("0", "stop", 0.0, "stop (vx = vy = wz = 0)"),
    KeyBinding("U", "p", 0.1, "EE up (p +0.1 rad)"),
    KeyBinding("O", "p", -0.1, "EE down (p -0.1 rad)"),
    KeyBinding("I", "l", 0.05, "EE farther (l +0.05 m)"),
    KeyBinding("K", "l", -0.05, "EE nearer (l -0.05 m)"),
    KeyBinding("J", "y", 0.1, "EE left (y +0.1 rad)"),
    KeyBinding("L", "y", -0.1, "EE right (y -0.1 rad)"),
    KeyBinding("W", "pitch", 0.1, "gripper pitch down (+0.1 rad)"),
    KeyBinding("S", "pitch", -0.1, "gripper pitch up (-0.1 rad)"),
    KeyBinding("A", "roll", 0.1, "gripper roll left (+0.1 rad)"),
    KeyBinding("D", "roll", -0.1, "gripper roll right (-0.1 rad)"),
    KeyBinding("Q", "yaw", 0.1, "gripper yaw left (+0.1 rad)"),
    KeyBinding("E", "yaw", -0.1, "gripper yaw right (-0.1 rad)"),
    KeyBinding("H", "home", 0.0, "EE back to the default pose"),
    KeyBinding("R", "reset", 0.0, "reset the robot (velocity 0, default pose)"),
)
"""The original RoboDuet's keyboard play (numpad 8/5/4/6/7/9 velocity, U/O I/K J/L EE position, W/S A/D Q/E EE
orientation, R reset, same steps), plus 0 = stop and H = home pose."""


def command_range(name: str) -> tuple[float, float]:
    """(low, high) the viewer allows for command component name: the evaluation ranges (m, rad, m/s, rad/s)."""
    return tuple(float(v) for v in EVAL_RANGES[EULER_FROM_RANGE.get(name, name)])  # type: ignore[return-value]


def in_training_range(name: str, value: float) -> bool:
    """Whether value lies in the training range of command component name (the policy saw such commands)."""
    lo, hi = TRAIN_RANGES[EULER_FROM_RANGE.get(name, name)]
    return lo - 1e-9 <= value <= hi + 1e-9


def _xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder a quaternion (x, y, z, w) -> (w, x, y, z) (viser's order)."""
    q = np.asarray(q, np.float64)
    return np.array([q[3], q[0], q[1], q[2]])


def _wxyz_to_xyzw(q: Sequence[float]) -> np.ndarray:
    """Reorder a quaternion (w, x, y, z) -> (x, y, z, w) (Warp's and scipy's order)."""
    q = np.asarray(q, np.float64)
    return np.array([q[1], q[2], q[3], q[0]])


def command_frame(base_xy: Sequence[float], base_yaw: float,
                  frame_height: float = FRAME_HEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """World pose of the command frame: origin (3,) [m] = (base x, base y, frame_height) and orientation wxyz (4,)
    = rotation about world z by the base yaw [rad]."""
    h = 0.5 * float(base_yaw)
    return (np.array([float(base_xy[0]), float(base_xy[1]), float(frame_height)]),
            np.array([math.cos(h), 0.0, 0.0, math.sin(h)]))


def command_to_local(ee: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """EE command [l m, p, y, roll, pitch, yaw rad] -> its pose in the command frame: position (3,) [m]
    (x = l cos p cos y, y = l cos p sin y, z = l sin p) and orientation wxyz (4,) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    from duetwarp.tables.metrics import euler_zyx_to_quat, lpy_to_xyz

    e = np.asarray(ee, np.float64)
    return lpy_to_xyz(e[None, :3])[0], _xyzw_to_wxyz(euler_zyx_to_quat(e[3], e[4], e[5]))


def local_to_command(position: Sequence[float], wxyz: Sequence[float]) -> np.ndarray:
    """Pose in the command frame (position [m], orientation wxyz) -> EE command [l m, p, y, roll, pitch, yaw rad]
    (inverse of command_to_local; at l = 0, p = y = 0)."""
    from scipy.spatial.transform import Rotation

    x, y, z = (float(v) for v in position)
    l = math.sqrt(x * x + y * y + z * z)
    p = math.atan2(z, math.hypot(x, y)) if l > 0 else 0.0
    yy = math.atan2(y, x) if math.hypot(x, y) > 0 else 0.0
    yaw, pitch, roll = Rotation.from_quat(_wxyz_to_xyzw(wxyz)).as_euler("ZYX")
    return np.array([l, p, yy, roll, pitch, yaw])


def tracking_errors(ee_state_row: Sequence[float], ee_command: Sequence[float]) -> dict[str, float]:
    """D [m], theta and zeta [rad] of the EE state (one row of DuetEnv.ee_state: l, p, y, alpha, beta, gamma, 6D, in
    the yaw frame) against an EE command [l m, p, y, roll, pitch, yaw rad] (metrics.position_errors /
    orientation_errors)."""
    from duetwarp.tables.metrics import euler_zyx_to_quat, orientation_errors, position_errors
    from duetwarp.tables.obs_layout import EE_COL
    from duetwarp.playback.video import matrix_to_quat, rot6d_matrix

    row = np.asarray(ee_state_row, np.float64)
    cmd = np.asarray(ee_command, np.float64)
    d = position_errors(cmd[None, :3], row[None, [EE_COL["l"], EE_COL["p"], EE_COL["y"]]])["D"][0]
    q_a = matrix_to_quat(rot6d_matrix(row[EE_COL["r11"]:EE_COL["r32"] + 1]))
    o = orientation_errors(euler_zyx_to_quat(cmd[3], cmd[4], cmd[5])[None], q_a[None])
    return {"D": float(d), "theta": float(o["theta"][0]), "zeta": float(o["zeta"][0])}


class Teleop:
    """The command in effect, shared between the browser's callbacks and the simulation loop (a lock guards it):
    EE target [l m, p, y, roll, pitch, yaw rad] in the command frame and base velocity [vx, vy m/s, wz rad/s]."""

    def __init__(self, home: Sequence[float]) -> None:
        """Start at the home EE pose with zero velocity."""
        self.home = np.asarray(home, np.float64).copy()
        self._lock = threading.Lock()
        self.ee = self.home.copy()
        self.vel = np.zeros(3)
        self.version = 0
        self.source = "start"

    @staticmethod
    def clip(ee: np.ndarray | None = None,
             vel: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Commands limited to command_range per component (copies; None passes through)."""
        out_ee = None if ee is None else np.array([np.clip(v, *command_range(n)) for n, v in zip(EE_KEYS, ee)])
        out_vel = None if vel is None else np.array([np.clip(v, *command_range(n)) for n, v in zip(VEL_KEYS, vel)])
        return out_ee, out_vel

    def set(self, ee: Sequence[float] | None = None, vel: Sequence[float] | None = None, source: str = "manual",
            clip: bool = True) -> None:
        """Replace the EE command and/or the velocity command (limited to the ranges unless clip is False)."""
        e = None if ee is None else np.asarray(ee, np.float64).reshape(6)
        v = None if vel is None else np.asarray(vel, np.float64).reshape(3)
        if not all(np.all(np.isfinite(a)) for a in (e, v) if a is not None):
            raise ValueError("commands must be finite")
        if clip:
            e, v = self.clip(e, v)
        with self._lock:
            if e is not None:
                self.ee = e
            if v is not None:
                self.vel = v
            self.version += 1
            self.source = source

    def set_component(self, name: str, value: float, source: str = "slider") -> None:
        """Set one component (EE_KEYS or VEL_KEYS) to value [m, rad, m/s, rad/s], limited to its range."""
        with self._lock:
            ee, vel = self.ee.copy(), self.vel.copy()
        if name in EE_KEYS:
            ee[EE_KEYS.index(name)] = value
            self.set(ee=ee, source=source)
        elif name in VEL_KEYS:
            vel[VEL_KEYS.index(name)] = value
            self.set(vel=vel, source=source)
        else:
            raise KeyError(f"unknown command component {name!r}")

    def press(self, key: str) -> str | None:
        """Apply a KEY_MAP key (case-insensitive): returns the component or action name it acted on ('reset' is
        left to the caller), None for a key not in the map."""
        k = key.upper()
        for b in KEY_MAP:
            if b.key == k:
                break
        else:
            return None
        if b.name == "stop":
            self.set(vel=np.zeros(3), source=f"key {b.key}")
        elif b.name == "home":
            self.set(ee=self.home, source=f"key {b.key}")
        elif b.name != "reset":
            with self._lock:
                cur = (self.ee[EE_KEYS.index(b.name)] if b.name in EE_KEYS else self.vel[VEL_KEYS.index(b.name)])
            self.set_component(b.name, cur + b.delta, source=f"key {b.key}")
        return b.name

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, int, str]:
        """(ee (6,), vel (3,), version, source) at one instant."""
        with self._lock:
            return self.ee.copy(), self.vel.copy(), self.version, self.source


def key_map_markdown() -> str:
    """The key map as a markdown table (viewer panel, README)."""
    rows = ["| key | does |", "| --- | --- |"] + [f"| {b.key} | {b.label} |" for b in KEY_MAP]
    return "\n".join(rows)
