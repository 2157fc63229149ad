"""Robot registry: one frozen :class:`RobotSpec` per quadruped + ARX5 combination.

Every number comes from ``robots/<name>.json``, which ``robots/generate.py`` writes from the same
source numbers as the MJCF file next to it (one source of truth; see ``robots/README.md``). Units are
SI: m, rad, kg, kg*m^2 (kg for the prismatic fingers), N*m (N for the fingers), N*m/rad, N*m*s/rad,
rad/s (m/s). Frames: "trunk frame" = the floating-base body frame (x forward, y left, z up, origin at
the trunk geometric centre used by the source URDF, not the COM).

Usage::

    from duetwarp.tables.robot_spec import get_robot, ROBOT_NAMES, DEFAULT_ROBOT
    spec = get_robot("go1_arx5")
    builder.add_mjcf(str(spec.mjcf_path))
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROBOT_NAMES: tuple[str, ...] = ("go1_arx5", "go2_arx5", "a1_arx5")
"""Registered robot names, in the order the paper introduces them (Go1 trained, Go2/A1 transfer)."""

DEFAULT_ROBOT: str = "go1_arx5"
"""Robot used when none is named (the paper's training platform)."""

ROBOTS_PACKAGE: str = "duetwarp.robots"
"""Package holding the generated MJCF and JSON files (the repository's ``robots/`` folder)."""

Vec3 = tuple[float, float, float]


class UnknownRobotError(ValueError):
    """Raised by :func:`get_robot` for a name outside :data:`ROBOT_NAMES` (one-line message)."""


@dataclass(frozen=True)
class RobotSpec:
    """Names, default pose, gains, limits and geometry of one quadruped + ARX5 robot (SI units)."""

    name: str
    """Registry name, e.g. ``"go1_arx5"``; also the MJCF ``model`` attribute (Newton label prefix)."""
    quadruped: str
    """Quadruped facts file stem: ``"go1"``, ``"go2"`` or ``"a1"``."""
    mjcf_path: Path
    """Absolute path of the robot MJCF file (floating base, no floor), found via importlib.resources."""
    scene_path: Path
    """Absolute path of the native-MuJoCo replay scene (robot file included next to a floor)."""
    base_body: str
    """Floating-base body name (``"trunk"``); its free joint is named ``"root"``."""
    leg_joint_names: tuple[str, ...]
    """The 12 leg joint names, order FR, FL, RR, RL x (hip, thigh, calf)."""
    arm_joint_names: tuple[str, ...]
    """The 6 arm joint names ``arm_joint1`` .. ``arm_joint6``."""
    gripper_joint_names: tuple[str, ...]
    """The 2 prismatic finger joint names (left = +y of arm_link6, right = -y)."""
    foot_geom_names: tuple[str, ...]
    """Foot contact sphere geom names (FR, FL, RR, RL), each in its calf body."""
    foot_site_names: tuple[str, ...]
    """Sites at the foot sphere centres (FR, FL, RR, RL)."""
    foot_body_names: tuple[str, ...]
    """Bodies carrying the feet: the calf bodies (FR, FL, RR, RL)."""
    ee_body: str
    """End-effector body name (``"arm_link6"``, the wrist-roll link)."""
    ee_site: str
    """Site at the EE point (``"ee"``)."""
    ee_offset: Vec3
    """EE point in the ee_body frame, m: RoboDuet grasp point (0.1, 0, 0)."""
    default_leg_q: tuple[float, ...]
    """Default leg angles, rad (hips FR -0.1, FL +0.1, RR -0.1, RL +0.1; thighs 0.8 front / 1.0 rear; calves -1.5)."""
    default_arm_q: tuple[float, ...]
    """Default arm angles j1..j6, rad: (0, 0.8, 0.8, 0, 0, 0)."""
    default_gripper_q: tuple[float, ...]
    """Default finger positions, m: (0, 0) = closed."""
    leg_kp: float
    """Leg PD stiffness, N*m/rad (RoboDuet 35)."""
    leg_kd: float
    """Leg PD damping, N*m*s/rad (RoboDuet 1)."""
    arm_kp: tuple[float, ...]
    """Arm joint-drive stiffness j1..j6, N*m/rad (RoboDuet sim: 40, 70, 70, 25, 25, 25)."""
    arm_kd: tuple[float, ...]
    """Arm joint-drive damping j1..j6, N*m*s/rad (RoboDuet sim: 3, 15, 15, 2, 2, 2)."""
    gripper_kp: float
    """Finger drive stiffness, N/m (RoboDuet sim 50)."""
    gripper_kd: float
    """Finger drive damping, N*s/m (RoboDuet sim 20)."""
    leg_effort_limit: tuple[float, ...]
    """Leg torque limits (12), N*m; MJCF joint actuatorfrcrange and actuator forcerange."""
    arm_effort_limit: tuple[float, ...]
    """Arm torque limits j1..j6, N*m (RoboDuet URDF: 15, 15, 15, 3, 3, 3)."""
    gripper_effort_limit: float
    """Finger force limit, N (RoboDuet URDF 3)."""
    leg_velocity_limit: tuple[float, ...]
    """Leg joint speed limits (12), rad/s; informational (MuJoCo does not enforce them)."""
    arm_velocity_limit: tuple[float, ...]
    """Arm joint speed limits j1..j6, rad/s; informational."""
    gripper_velocity_limit: float
    """Finger speed limit, m/s; informational."""
    leg_q_lower: tuple[float, ...]
    """Leg joint lower limits (12), rad."""
    leg_q_upper: tuple[float, ...]
    """Leg joint upper limits (12), rad."""
    arm_q_lower: tuple[float, ...]
    """Arm joint lower limits j1..j6, rad."""
    arm_q_upper: tuple[float, ...]
    """Arm joint upper limits j1..j6, rad."""
    gripper_q_lower: float
    """Finger lower limit, m (0 = closed)."""
    gripper_q_upper: float
    """Finger upper limit, m (fully open per finger)."""
    leg_armature: tuple[float, ...]
    """Reflected rotor inertia per leg joint (12), kg*m^2."""
    arm_armature: tuple[float, ...]
    """Armature per arm joint j1..j6, kg*m^2."""
    gripper_armature: float
    """Armature of each finger joint, kg."""
    body_masses: tuple[tuple[str, float], ...]
    """(body name, mass kg) for every body, MJCF order; auxiliary links (rotors, feet, camera) lumped in."""
    total_mass: float
    """Whole robot mass, kg (quadruped + arm + camera)."""
    quadruped_mass: float
    """Quadruped mass (trunk + legs, incl. rotors and feet), kg."""
    arm_mass: float
    """Arm mass (arm_base .. fingers, incl. the camera), kg."""
    camera_mass: float
    """Camera mass lumped into arm_link6, kg (RoboDuet sim: 0.1)."""
    stand_height: float
    """Trunk height, m, at the default pose with the trunk level and the lowest foot touching z = 0 (keyframe)."""
    stand_height_per_leg: tuple[float, ...]
    """Trunk height, m, at which each foot (FR, FL, RR, RL) touches z = 0 at the default pose, trunk level."""
    nominal_standing_height: float
    """Mean of stand_height_per_leg, m (unloaded kinematic standing height)."""
    init_base_height: float
    """Reset trunk height, m: stand_height + 0.02 m clearance."""
    hip_positions_in_trunk: tuple[Vec3, ...]
    """Hip (abduction) joint positions in the trunk frame, m (FR, FL, RR, RL)."""
    thigh_offsets_in_hip: tuple[Vec3, ...]
    """Thigh joint positions in the hip frame, m (FR, FL, RR, RL); y = +/- lateral offset."""
    thigh_length: float
    """Thigh joint to knee joint, m."""
    calf_length: float
    """Knee joint to foot sphere centre along the calf, m (|z| of the foot centre)."""
    foot_radius: float
    """Foot contact sphere radius, m."""
    foot_centers_in_calf: tuple[Vec3, ...]
    """Foot sphere centres in the calf frames, m (FR, FL, RR, RL)."""
    default_foot_positions_in_trunk: tuple[Vec3, ...]
    """Foot sphere centres in the trunk frame at the default pose, m (FR, FL, RR, RL)."""
    arm_mount_pos_in_trunk: Vec3
    """arm_base origin in the trunk frame, m (RoboDuet mount; axes parallel to the trunk)."""
    default_ee_pos_in_trunk: Vec3
    """EE point in the trunk frame at the default arm/leg pose, m."""
    trunk_collision_half_size: Vec3
    """Trunk collision box half extents, m."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """All 20 actuated joint names: legs (12), arm (6), fingers (2)."""
        return self.leg_joint_names + self.arm_joint_names + self.gripper_joint_names

    @property
    def default_joint_q(self) -> tuple[float, ...]:
        """Default positions of :attr:`joint_names` (rad, then m for the fingers)."""
        return self.default_leg_q + self.default_arm_q + self.default_gripper_q

    @property
    def joint_kp(self) -> tuple[float, ...]:
        """Drive stiffness of :attr:`joint_names` (N*m/rad; N/m for the fingers)."""
        return (self.leg_kp,) * len(self.leg_joint_names) + self.arm_kp + (self.gripper_kp,) * 2

    @property
    def joint_kd(self) -> tuple[float, ...]:
        """Drive damping of :attr:`joint_names` (N*m*s/rad; N*s/m for the fingers)."""
        return (self.leg_kd,) * len(self.leg_joint_names) + self.arm_kd + (self.gripper_kd,) * 2

    @property
    def joint_effort_limit(self) -> tuple[float, ...]:
        """Effort limits of :attr:`joint_names` (N*m; N for the fingers)."""
        return self.leg_effort_limit + self.arm_effort_limit + (self.gripper_effort_limit,) * 2

    @property
    def joint_armature(self) -> tuple[float, ...]:
        """Armature of :attr:`joint_names` (kg*m^2; kg for the fingers)."""
        return self.leg_armature + self.arm_armature + (self.gripper_armature,) * 2

    @property
    def joint_q_lower(self) -> tuple[float, ...]:
        """Lower position limits of :attr:`joint_names` (rad; m for the fingers)."""
        return self.leg_q_lower + self.arm_q_lower + (self.gripper_q_lower,) * 2

    @property
    def joint_q_upper(self) -> tuple[float, ...]:
        """Upper position limits of :attr:`joint_names` (rad; m for the fingers)."""
        return self.leg_q_upper + self.arm_q_upper + (self.gripper_q_upper,) * 2

    def body_mass(self, body: str) -> float:
        """Mass of one body, kg (KeyError for an unknown body name)."""
        return dict(self.body_masses)[body]


def _resource(fname: str) -> Path:
    """Absolute path of a file shipped in the ``duetwarp.robots`` package."""
    path = Path(str(importlib.resources.files(ROBOTS_PACKAGE).joinpath(fname)))
    if not path.is_file():
        raise FileNotFoundError(f"robot file missing from {ROBOTS_PACKAGE}: {fname} (run robots/generate.py)")
    return path


def _tuple(v: Any) -> Any:
    """Nested lists -> nested tuples of floats (strings kept)."""
    if isinstance(v, list):
        return tuple(_tuple(x) for x in v)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return v


def _check_lengths(s: RobotSpec) -> None:
    """Raise ValueError if a per-joint / per-leg field has the wrong length."""
    expect = {
        "leg_joint_names": 12, "arm_joint_names": 6, "gripper_joint_names": 2, "foot_geom_names": 4,
        "foot_site_names": 4, "foot_body_names": 4, "default_leg_q": 12, "default_arm_q": 6,
        "default_gripper_q": 2, "arm_kp": 6, "arm_kd": 6, "leg_effort_limit": 12, "arm_effort_limit": 6,
        "leg_velocity_limit": 12, "arm_velocity_limit": 6, "leg_q_lower": 12, "leg_q_upper": 12,
        "arm_q_lower": 6, "arm_q_upper": 6, "leg_armature": 12, "arm_armature": 6,
        "stand_height_per_leg": 4, "hip_positions_in_trunk": 4, "thigh_offsets_in_hip": 4,
        "foot_centers_in_calf": 4, "default_foot_positions_in_trunk": 4, "ee_offset": 3,
        "arm_mount_pos_in_trunk": 3, "default_ee_pos_in_trunk": 3, "trunk_collision_half_size": 3,
    }  # fmt: skip
    for field_name, n in expect.items():
        got = len(getattr(s, field_name))
        if got != n:
            raise ValueError(f"robot spec {s.name}: {field_name} has {got} entries, expected {n}")


def get_robot(name: str = DEFAULT_ROBOT) -> RobotSpec:
    """Spec of a registered robot (cached, one object per name); :class:`UnknownRobotError` otherwise."""
    if name not in ROBOT_NAMES:
        raise UnknownRobotError(f"unknown robot {name!r}; choose one of: {', '.join(ROBOT_NAMES)}")
    return _load_spec(name)


@functools.lru_cache(maxsize=None)
def _load_spec(name: str) -> RobotSpec:
    """Read ``robots/<name>.json`` into a validated :class:`RobotSpec`."""
    raw = json.loads(_resource(f"{name}.json").read_text())
    fields = {f for f in RobotSpec.__dataclass_fields__}
    kwargs = {k: _tuple(v) for k, v in raw.items() if k in fields}
    kwargs["body_masses"] = tuple((str(k), float(v)) for k, v in raw["body_masses"].items())
    kwargs["mjcf_path"] = _resource(raw["mjcf"])
    kwargs["scene_path"] = _resource(f"{name}_scene.xml")
    missing = fields - kwargs.keys()
    if missing:
        raise ValueError(f"robot spec {name}: missing fields {sorted(missing)} (rerun robots/generate.py)")
    spec = RobotSpec(**kwargs)
    _check_lengths(spec)
    return spec


__all__ = ["DEFAULT_ROBOT", "ROBOT_NAMES", "RobotSpec", "UnknownRobotError", "get_robot"]
