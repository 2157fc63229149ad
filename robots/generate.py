"""Generate the duetwarp robot MJCF files and spec JSON files from the robot facts in ``robots/facts/``.

Usage (from the repository root)::

    python robots/generate.py [--facts robots/facts] [--out robots] [--check]

Reads ``go1.json``, ``go2.json``, ``a1.json`` and ``arx5.json`` (numbers pulled out of public robot
descriptions, see ``robots/facts/README.md``; a copy of the project's shared robot facts, so a plain clone
regenerates and checks its robot files) and writes, into ``robots/``:

- ``go1_arx5.xml``, ``go2_arx5.xml``, ``a1_arx5.xml``: floating-base quadruped + ARX5 arm (what the
  simulator loads), no floor, no ``<option>``;
- ``arx5.xml``: the arm alone on a fixed base;
- ``<name>_scene.xml``: the robot file included next to a floor, for native MuJoCo replay;
- ``<name>.json``: the chosen numbers that ``duetwarp/tables/robot_spec.py`` loads (one source of truth).

Every choice (rotor lumping, armature, camera mass, collision bits, ...) is documented in
``robots/README.md``. All quantities are SI (m, rad, kg, kg*m^2, N*m, N*m/rad, N*m*s/rad); frames
follow URDF (child frame pose in the parent frame at zero joint angle; x forward, y left, z up).
``--check`` regenerates into memory and fails if a checked-in file differs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FACTS = Path(__file__).resolve().parent / "facts"
"""The robot facts the files are written from (robots/facts/, committed with the repository)."""
DEFAULT_OUT = REPO_ROOT / "robots"

LEGS = ("FR", "FL", "RR", "RL")
LEG_PARTS = ("hip", "thigh", "calf")
ROBOTS = {
    # robot name -> (facts file stem, mount block in arx5.json)
    "go1_arx5": ("go1", "go1_roboduet"),
    "go2_arx5": ("go2", "go2_roboduet"),
    "a1_arx5": ("a1", "a1_roboduet"),
}

# Default pose (RoboDuet / legged_gym family; hips: right -0.1, left +0.1; rad).
DEFAULT_LEG_Q = {
    "FR": (-0.1, 0.8, -1.5),
    "FL": (0.1, 0.8, -1.5),
    "RR": (-0.1, 1.0, -1.5),
    "RL": (0.1, 1.0, -1.5),
}
LEG_KP = 35.0  # N*m/rad, RoboDuet legs (go1.json rl_defaults.roboduet_legs)
LEG_KD = 1.0  # N*m*s/rad
INIT_CLEARANCE = 0.02  # m added to the standing height for the reset pose

# Collision bits (MuJoCo: two geoms collide if (ct1 & ca2) || (ct2 & ca1)).
# floor / terrain / objects: contype 1, conaffinity 1 (MuJoCo defaults)
QUAD_CONTYPE, QUAD_CONAFFINITY = 2, 1 | 4  # quadruped: floor + arm, not itself
ARM_CONTYPE, ARM_CONAFFINITY = 4, 1  # arm: floor + quadruped (via the quadruped's affinity), not itself

# Arm names: RoboDuet combined URDF -> duetwarp conventions.
ARM_BODY_NAMES = {
    "base_link": "arm_base",
    **{f"zarx_body{i}": f"arm_link{i}" for i in range(1, 7)},
    "zarx_body7": "arm_finger_left",
    "zarx_body8": "arm_finger_right",
}
ARM_JOINT_NAMES = {
    **{f"zarx_j{i}": f"arm_joint{i}" for i in range(1, 7)},
    "zarx_j7": "arm_finger_left_joint",
    "zarx_j8": "arm_finger_right_joint",
}
# Mesh bounding-box names in arx5.json collision_simple -> arm body names.
ARM_MESH_NAMES = {
    "base_link": "arm_base",
    **{f"link{i}": f"arm_link{i}" for i in range(1, 7)},
    "link7": "arm_finger_left",
    "link8": "arm_finger_right",
}
EE_OFFSET = (0.1, 0.0, 0.0)  # m, RoboDuet grasp point in arm_link6
ARM_ARMATURE = 0.005  # kg*m^2 (kg for the fingers): menagerie arx_l5 class default (declared)
RGBA = {
    "trunk": "0.25 0.25 0.3 1",
    "leg": "0.35 0.35 0.4 1",
    "foot": "0.1 0.1 0.1 1",
    "arm": "0.75 0.75 0.8 1",
    "finger": "0.2 0.2 0.2 1",
}


# ----------------------------------------------------------------------------------------------
# small math helpers (numpy, frames as documented per function)
# ----------------------------------------------------------------------------------------------


def rpy_to_matrix(rpy: Any) -> np.ndarray:
    """Rotation matrix of URDF fixed-axis roll-pitch-yaw (rad): R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_to_quat_wxyz(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(m, dtype=float)
    tr = np.trace(m)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def axis_angle_matrix(axis: Any, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def inertia_matrix(d: dict[str, float]) -> np.ndarray:
    """Symmetric 3x3 inertia tensor (kg*m^2) from a facts ``{ixx, iyy, izz, ixy, ixz, iyz}`` dict."""
    return np.array(
        [
            [d["ixx"], d["ixy"], d["ixz"]],
            [d["ixy"], d["iyy"], d["iyz"]],
            [d["ixz"], d["iyz"], d["izz"]],
        ],
        dtype=float,
    )


@dataclass
class Inertial:
    """Rigid-body mass properties in a body frame: mass (kg), COM (m), inertia about the COM (kg*m^2)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def combined(self, other: Inertial) -> Inertial:
        """Sum of two inertials expressed in the same frame (parallel-axis theorem about the new COM)."""
        m = self.mass + other.mass
        if m <= 0.0:
            return Inertial(0.0, np.zeros(3), np.zeros((3, 3)))
        com = (self.mass * self.com + other.mass * other.com) / m

        def shifted(part: Inertial) -> np.ndarray:
            d = part.com - com
            return part.inertia + part.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))

        return Inertial(m, com, shifted(self) + shifted(other))

    def transformed(self, rot: np.ndarray, pos: np.ndarray) -> Inertial:
        """This inertial re-expressed in a parent frame where the body frame is at ``pos`` with ``rot``."""
        return Inertial(self.mass, rot @ self.com + pos, rot @ self.inertia @ rot.T)


def fmt(x: float) -> str:
    """Compact decimal text for a float (12 significant digits, no negative zero)."""
    x = float(x)
    if abs(x) < 1e-15:
        return "0"
    return format(x, ".12g")


def vec(v: Any) -> str:
    """Space-separated MJCF vector text."""
    return " ".join(fmt(x) for x in v)


# ----------------------------------------------------------------------------------------------
# model description
# ----------------------------------------------------------------------------------------------


@dataclass
class Joint:
    """One hinge/slide joint: name, type ('hinge'|'slide'), axis (body frame), range (rad|m), effort (N*m|N)."""

    name: str
    type: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float
    velocity: float
    armature: float
    kp: float
    kd: float


@dataclass
class Body:
    """One MJCF body: pose in the parent body frame, inertial, optional joint, geoms, sites, children."""

    name: str
    pos: np.ndarray
    rot: np.ndarray
    inertial: Inertial
    joint: Joint | None = None
    geoms: list[dict[str, str]] = field(default_factory=list)
    sites: list[dict[str, str]] = field(default_factory=list)
    children: list[Body] = field(default_factory=list)

    def walk(self) -> list[Body]:
        """This body and all descendants, depth first."""
        out = [self]
        for c in self.children:
            out.extend(c.walk())
        return out


def quad_geom(**attrs: str) -> dict[str, str]:
    """A quadruped collision geom with the quadruped collision bits."""
    return {"contype": str(QUAD_CONTYPE), "conaffinity": str(QUAD_CONAFFINITY), **attrs}


def arm_geom(**attrs: str) -> dict[str, str]:
    """An arm collision geom with the arm collision bits."""
    return {"contype": str(ARM_CONTYPE), "conaffinity": str(ARM_CONAFFINITY), **attrs}


def cylinder_endpoints(center: np.ndarray, rot: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """End points (m, body frame) of a cylinder of full ``length`` along the local z of ``rot`` at ``center``."""
    ax = rot[:, 2]
    return center - 0.5 * length * ax, center + 0.5 * length * ax


def capsule_inset(p0: np.ndarray, p1: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment shortened by ``radius`` at both ends, so a capsule stays within the original length."""
    d = p1 - p0
    n = float(np.linalg.norm(d))
    inset = min(radius, 0.5 * n)
    u = d / n
    return p0 + inset * u, p1 - inset * u


def cylinder_geom(name: str, center: np.ndarray, rot: np.ndarray, radius: float, length: float, rgba: str) -> dict:
    """Quadruped MJCF cylinder geom (size = radius, half length) at ``center`` with local z = cylinder axis."""
    attrs = {"name": name, "type": "cylinder", "size": vec((radius, 0.5 * length)), "pos": vec(center)}
    if not np.allclose(rot, np.eye(3), rtol=0.0, atol=1e-12):
        attrs["quat"] = vec(matrix_to_quat_wxyz(rot))
    return quad_geom(**attrs, rgba=rgba)


MIN_CAPSULE_LENGTH = 2e-3  # m; shorter segments are written as spheres


def capsule_geom(name: str, p0: np.ndarray, p1: np.ndarray, radius: float, rgba: str, arm: bool = False) -> dict:
    """MJCF capsule geom between two body-frame points (m); a sphere at the midpoint if they (nearly) meet."""
    maker = arm_geom if arm else quad_geom
    if float(np.linalg.norm(p1 - p0)) < MIN_CAPSULE_LENGTH:
        return maker(name=name, type="sphere", size=fmt(radius), pos=vec(0.5 * (p0 + p1)), rgba=rgba)
    return maker(name=name, type="capsule", size=fmt(radius), fromto=vec(np.concatenate([p0, p1])), rgba=rgba)


# ----------------------------------------------------------------------------------------------
# quadruped
# ----------------------------------------------------------------------------------------------


def _link_inertial(link: dict[str, Any]) -> Inertial:
    """Inertial of a facts link entry (link frame)."""
    return Inertial(float(link["mass"]), np.array(link["com_xyz"], float), inertia_matrix(link["inertia"]))


def leg_armature(facts: dict[str, Any]) -> dict[str, float]:
    """Reflected rotor inertia (kg*m^2) per leg part; see README for the source of each number."""
    ajd = facts["actuators_and_joint_dynamics"]
    if "rotor_and_gearing_mjlab" in ajd:  # Go1, Go2: rotor Ixx * gear^2 from mjlab
        blk = ajd["rotor_and_gearing_mjlab"]
        ht = float(blk["reflected_inertia_hip_thigh_armature"])
        kn = float(blk["reflected_inertia_knee_armature"])
        return {"hip": ht, "thigh": ht, "calf": kn}
    # A1: no rotor inertia in the sources; menagerie's uniform armature.
    a = float(ajd["menagerie_mjcf"]["armature"])
    return {"hip": a, "thigh": a, "calf": a}


def _aux_pose_in_real_link(
    item: dict[str, Any], aux_by_name: dict[str, dict[str, Any]], real_links: set[str]
) -> tuple[str, np.ndarray, np.ndarray]:
    """Nearest real (jointed) ancestor link of a fixed auxiliary link, and the aux frame pose in it."""
    rot = rpy_to_matrix(item.get("origin_rpy", (0, 0, 0)))
    pos = np.array(item["origin_xyz"], float)
    parent = item["parent"]
    while parent not in real_links:
        up = aux_by_name[parent]
        prot = rpy_to_matrix(up.get("origin_rpy", (0, 0, 0)))
        pos = prot @ pos + np.array(up["origin_xyz"], float)
        rot = prot @ rot
        parent = up["parent"]
    return parent, rot, pos


def build_quadruped(facts: dict[str, Any]) -> tuple[Body, dict[str, Any]]:
    """Trunk body tree (legs only) from the unitree_ros numbers, rotor/foot masses lumped; plus leg info."""
    links = facts["kinematic_tree"]["links"]
    root_name = links[0]["link"]  # 'trunk' (Go1, A1) or 'base' (Go2)
    rename = {root_name: "trunk"}
    real = {lk["link"] for lk in links}
    aux_items = facts["auxiliary_fixed_links"]["items"]
    aux_by_name = {it["link"]: it for it in aux_items}
    geoms_by_link = facts["collision_simple"]["unitree_ros_urdf"]["geoms_by_link"]
    armature = leg_armature(facts)

    # lump every auxiliary link with mass (rotors, feet, imu, head) into its nearest real link
    inertials = {lk["link"]: _link_inertial(lk) for lk in links}
    lumped: dict[str, list[str]] = {lk["link"]: [] for lk in links}
    for it in aux_items:
        if float(it.get("mass", 0.0)) <= 0.0:
            continue
        parent, rot, pos = _aux_pose_in_real_link(it, aux_by_name, real)
        part = Inertial(float(it["mass"]), np.array(it.get("com_xyz", (0, 0, 0)), float), inertia_matrix(it["inertia"]))
        inertials[parent] = inertials[parent].combined(part.transformed(rot, pos))
        lumped[parent].append(it["link"])

    bodies: dict[str, Body] = {}
    for lk in links:
        name = rename.get(lk["link"], lk["link"])
        j = lk["joint"]
        if j is None:
            body = Body(name, np.zeros(3), np.eye(3), inertials[lk["link"]])
        else:
            part = j["name"].split("_")[1]  # hip | thigh | calf
            body = Body(
                name,
                np.array(j["origin_xyz"], float),
                rpy_to_matrix(j.get("origin_rpy", (0, 0, 0))),
                inertials[lk["link"]],
                Joint(
                    name=j["name"],
                    type="hinge",
                    axis=tuple(float(a) for a in j["axis"]),
                    lower=float(j["lower"]),
                    upper=float(j["upper"]),
                    effort=float(j["effort_limit"]),
                    velocity=float(j["velocity_limit"]),
                    armature=armature[part],
                    kp=LEG_KP,
                    kd=LEG_KD,
                ),
            )
            bodies[rename.get(lk["parent"], lk["parent"])].children.append(body)
        bodies[name] = body

    trunk = bodies["trunk"]

    # --- collision geometry (primitives from the unitree_ros collision blocks) -----------------
    def geom_pose(link: str, g: dict[str, Any]) -> tuple[str, np.ndarray, np.ndarray]:
        """Real link holding geom ``g`` of (possibly auxiliary) ``link`` and the geom pose in it."""
        grot = rpy_to_matrix(g.get("origin_rpy", (0, 0, 0)))
        gpos = np.array(g["origin_xyz"], float)
        if link in real:
            return rename.get(link, link), grot, gpos
        parent, rot, pos = _aux_pose_in_real_link(aux_by_name[link], aux_by_name, real)
        return rename.get(parent, parent), rot @ grot, rot @ gpos + pos

    tb = geoms_by_link[root_name][0]
    trunk.geoms.append(
        quad_geom(
            name="trunk_collision",
            type="box",
            size=vec(0.5 * np.array(tb["extent_in_link_axes_xyz"], float)),
            pos=vec(tb["origin_xyz"]),
            rgba=RGBA["trunk"],
        )
    )
    for head in ("Head_upper", "Head_lower"):  # Go2 head
        for g in geoms_by_link.get(head, []):
            owner, rot, pos = geom_pose(head, g)
            assert owner == "trunk"
            gname = f"{head.lower()}_collision"
            if g["type"] == "cylinder":
                trunk.geoms.append(cylinder_geom(gname, pos, rot, g["radius"], g["length"], RGBA["trunk"]))
            elif g["type"] == "sphere":
                trunk.geoms.append(
                    quad_geom(name=gname, type="sphere", size=fmt(g["radius"]), pos=vec(pos), rgba=RGBA["trunk"])
                )

    feet: dict[str, dict[str, Any]] = {}
    for leg in LEGS:
        hip, thigh, calf = (bodies[f"{leg}_{p}"] for p in LEG_PARTS)
        # hip motor cylinder(s): hip link, and the A1 'thigh_shoulder' link
        for src in (f"{leg}_hip", f"{leg}_thigh_shoulder"):
            for g in geoms_by_link.get(src, []):
                owner, rot, pos = geom_pose(src, g)
                hip_body = bodies[owner]
                suffix = "collision" if src.endswith("_hip") else "shoulder_collision"
                hip_body.geoms.append(
                    cylinder_geom(f"{leg}_hip_{suffix}", pos, rot, g["radius"], g["length"], RGBA["leg"])
                )
        # thigh: the URDF box, written along the link axes (it is an axis-aligned box there)
        g = geoms_by_link[f"{leg}_thigh"][0]
        assert g["type"] == "box"
        thigh.geoms.append(
            quad_geom(
                name=f"{leg}_thigh_collision",
                type="box",
                size=vec(0.5 * np.array(g["extent_in_link_axes_xyz"], float)),
                pos=vec(g["origin_xyz"]),
                rgba=RGBA["leg"],
            )
        )
        # calf: capsules. Box (Go1, A1) -> capsule along the long axis; cylinders (Go2) -> capsules
        calf_srcs = [f"{leg}_calf", f"{leg}_calflower", f"{leg}_calflower1"]
        k = 0
        for src in calf_srcs:
            for g in geoms_by_link.get(src, []):
                owner, rot, pos = geom_pose(src, g)
                assert owner == f"{leg}_calf"
                if g["type"] == "box":
                    ext = np.array(g["extent_in_link_axes_xyz"], float)
                    ax = int(np.argmax(ext))
                    radius = 0.5 * float(np.max(np.delete(ext, ax)))
                    u = np.zeros(3)
                    u[ax] = 0.5 * ext[ax]
                    p0, p1 = capsule_inset(pos - u, pos + u, radius)
                elif g["type"] == "cylinder":
                    radius = float(g["radius"])
                    p0, p1 = capsule_inset(*cylinder_endpoints(pos, rot, float(g["length"])), radius)
                else:
                    raise ValueError(f"unexpected calf geom {g}")
                name = f"{leg}_calf_collision" if k == 0 else f"{leg}_calf_collision{k}"
                calf.geoms.append(capsule_geom(name, p0, p1, radius, RGBA["leg"]))
                k += 1
        # foot sphere (in the calf body, at the foot link origin + the URDF sphere offset)
        foot_link = f"{leg}_foot"
        g = geoms_by_link[foot_link][0]
        owner, rot, pos = geom_pose(foot_link, g)
        assert owner == f"{leg}_calf" and g["type"] == "sphere"
        radius = float(g["radius"])
        calf.geoms.append(
            quad_geom(name=f"{leg}_foot", type="sphere", size=fmt(radius), pos=vec(pos), rgba=RGBA["foot"])
        )
        calf.sites.append({"name": f"{leg}_foot_site", "pos": vec(pos), "size": "0.005", "rgba": "1 0 0 1"})
        feet[leg] = {"center_in_calf": pos.tolist(), "radius": radius}

    imu = aux_by_name.get("imu_link") or aux_by_name.get("imu")
    if imu is not None:
        trunk.sites.append({"name": "imu", "pos": vec(imu["origin_xyz"]), "size": "0.005"})

    info = {
        "feet": feet,
        "lumped": {rename.get(k, k): v for k, v in lumped.items() if v},
        "root_link_in_source": root_name,
        "trunk_half_size": (0.5 * np.array(tb["extent_in_link_axes_xyz"], float)).tolist(),
        "armature": armature,
    }
    return trunk, info


# ----------------------------------------------------------------------------------------------
# arm
# ----------------------------------------------------------------------------------------------


def build_arm(arx: dict[str, Any], include_camera: bool = True) -> tuple[Body, dict[str, Any]]:
    """ARX5 body tree (RoboDuet arx5p2 numbers) with capsule colliders, EE site and camera mass."""
    links = arx["arm_roboduet"]["links"]
    lim = arx["limits"]["roboduet_urdf"]
    gains = arx["pd_gains"]["roboduet_sim"]
    cam_mass = float(arx["end_effector"]["roboduet"]["camera_mass_added_to_link6_in_sim"])
    caps = {
        ARM_MESH_NAMES[c["link"]]: c["capsule_approx"]
        for c in arx["collision_simple"]["mesh_bounding_boxes_computed_by_this_sheet"]["links"]
        if c["link"] in ARM_MESH_NAMES
    }

    bodies: dict[str, Body] = {}
    for lk in links:
        name = ARM_BODY_NAMES[lk["link"]]
        inertial = _link_inertial(lk)
        if name == "arm_link6" and include_camera:
            # RoboDuet adds 0.1 kg to link6 in simulation (mass only: COM and inertia kept).
            inertial = Inertial(inertial.mass + cam_mass, inertial.com, inertial.inertia)
        j = lk["joint"]
        if j is None:
            body = Body(name, np.zeros(3), np.eye(3), inertial)
        else:
            jname = ARM_JOINT_NAMES[j["name"]]
            idx = int(j["name"].removeprefix("zarx_j"))
            if idx <= 6:
                lower, upper = float(lim["lower"][idx - 1]), float(lim["upper"][idx - 1])
                effort, vel = float(lim["effort"][idx - 1]), float(lim["velocity"][idx - 1])
            else:
                lower, upper = (float(v) for v in lim["finger"]["range"])
                effort, vel = float(lim["finger"]["effort"]), float(lim["finger"]["velocity"])
            body = Body(
                name,
                np.array(j["origin_xyz"], float),
                rpy_to_matrix(j.get("origin_rpy", (0, 0, 0))),
                inertial,
                Joint(
                    name=jname,
                    type="hinge" if j["type"] == "revolute" else "slide",
                    axis=tuple(float(a) for a in j["axis"]),
                    lower=lower,
                    upper=upper,
                    effort=effort,
                    velocity=vel,
                    armature=ARM_ARMATURE,
                    kp=float(gains["Kp"][f"j{idx}"]),
                    kd=float(gains["Kd"][f"j{idx}"]),
                ),
            )
            bodies[ARM_BODY_NAMES[lk["parent"]]].children.append(body)
        bodies[name] = body
        cap = caps[name]
        p0, p1 = np.array(cap["p0"], float), np.array(cap["p1"], float)
        rgba = RGBA["finger"] if "finger" in name else RGBA["arm"]
        body.geoms.append(capsule_geom(f"{name}_collision", p0, p1, float(cap["radius"]), rgba, arm=True))
    bodies["arm_link6"].sites.append({"name": "ee", "pos": vec(EE_OFFSET), "size": "0.01", "rgba": "0 1 0 1"})
    info = {"camera_mass": cam_mass if include_camera else 0.0}
    return bodies["arm_base"], info


# ----------------------------------------------------------------------------------------------
# kinematics (numpy) for standing height and reference points
# ----------------------------------------------------------------------------------------------


def body_world_poses(root: Body, q: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (root-frame) rotation and position of every body for joint values ``q`` (rad | m)."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def rec(b: Body, prot: np.ndarray, ppos: np.ndarray) -> None:
        """Accumulate the pose of ``b`` from its parent pose."""
        rot = prot @ b.rot
        pos = prot @ b.pos + ppos
        if b.joint is not None:
            v = q.get(b.joint.name, 0.0)
            if b.joint.type == "hinge":
                rot = rot @ axis_angle_matrix(b.joint.axis, v)
            else:
                pos = pos + rot @ (np.asarray(b.joint.axis, float) * v)
        out[b.name] = (rot, pos)
        for c in b.children:
            rec(c, rot, pos)

    rec(root, np.eye(3), np.zeros(3))
    return out


def default_leg_q() -> dict[str, float]:
    """Default leg joint angles (rad) by joint name (RoboDuet / legged_gym standing pose)."""
    return {f"{leg}_{part}_joint": v for leg in LEGS for part, v in zip(LEG_PARTS, DEFAULT_LEG_Q[leg])}


# ----------------------------------------------------------------------------------------------
# XML writer
# ----------------------------------------------------------------------------------------------


def _attrs(d: dict[str, str]) -> str:
    """XML attribute text in insertion order."""
    return " ".join(f'{k}="{v}"' for k, v in d.items())


def body_xml(b: Body, indent: int, freejoint: bool = False) -> list[str]:
    """MJCF lines of one body subtree."""
    pad = "  " * indent
    attrs = {"name": b.name, "pos": vec(b.pos)}
    if not np.allclose(b.rot, np.eye(3), atol=0.0, rtol=0.0):
        attrs["quat"] = vec(matrix_to_quat_wxyz(b.rot))
    lines = [f"{pad}<body {_attrs(attrs)}>"]
    inner = "  " * (indent + 1)
    if freejoint:
        lines.append(f'{inner}<freejoint name="root"/>')
    i = b.inertial
    full = (i.inertia[0, 0], i.inertia[1, 1], i.inertia[2, 2], i.inertia[0, 1], i.inertia[0, 2], i.inertia[1, 2])
    lines.append(f'{inner}<inertial pos="{vec(i.com)}" mass="{fmt(i.mass)}" fullinertia="{vec(full)}"/>')
    if b.joint is not None:
        j = b.joint
        ja = {
            "name": j.name,
            "type": j.type,
            "axis": vec(j.axis),
            "range": vec((j.lower, j.upper)),
            "actuatorfrcrange": vec((-j.effort, j.effort)),
            "armature": fmt(j.armature),
            "damping": "0",
            "frictionloss": "0",
        }
        lines.append(f"{inner}<joint {_attrs(ja)}/>")
    for g in b.geoms:
        lines.append(f"{inner}<geom {_attrs(g)}/>")
    for s in b.sites:
        lines.append(f"{inner}<site {_attrs(s)}/>")
    for c in b.children:
        lines.extend(body_xml(c, indent + 1))
    lines.append(f"{pad}</body>")
    return lines


def actuator_xml(joints: list[Joint]) -> list[str]:
    """One <position> actuator per joint (kp, kv, forcerange = effort limit), named as the joint."""
    lines = ["  <actuator>"]
    for j in joints:
        a = {
            "name": j.name,
            "joint": j.name,
            "kp": fmt(j.kp),
            "kv": fmt(j.kd),
            "forcerange": vec((-j.effort, j.effort)),
        }
        lines.append(f"    <position {_attrs(a)}/>")
    lines.append("  </actuator>")
    return lines


HEADER = (
    "<!-- Generated by robots/generate.py from robots/facts ({facts}). Do not edit by hand:\n"
    "     change the generator and rerun it. Numbers and choices are documented in robots/README.md. -->"
)


def model_xml(
    name: str,
    root: Body,
    joints: list[Joint],
    key_qpos: list[float],
    facts_desc: str,
    floating: bool,
) -> str:
    """Complete MJCF text of one robot (no floor, no <option>)."""
    lines = [HEADER.format(facts=facts_desc), f'<mujoco model="{name}">']
    lines.append('  <compiler angle="radian" autolimits="true"/>')
    lines.append("  <worldbody>")
    lines.extend(body_xml(root, 2, freejoint=floating))
    lines.append("  </worldbody>")
    if floating:
        lines.append("  <contact>")
        # MuJoCo already skips arm_link1-trunk (arm_base is welded to the trunk); Newton filters only
        # direct parent-child pairs, so state it for identical behaviour.
        lines.append('    <exclude body1="trunk" body2="arm_link1"/>')
        lines.append("  </contact>")
    lines.extend(actuator_xml(joints))
    ctrl = list(key_qpos[7:]) if floating else list(key_qpos)
    lines.append("  <keyframe>")
    lines.append(f'    <key name="home" qpos="{vec(key_qpos)}" ctrl="{vec(ctrl)}"/>')
    lines.append("  </keyframe>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def scene_xml(name: str) -> str:
    """Native-MuJoCo replay scene: the robot file next to a floor (contype/conaffinity 1)."""
    return (
        "<!-- Generated by robots/generate.py: native MuJoCo replay scene (floor + robot). -->\n"
        f'<mujoco model="{name}_scene">\n'
        f'  <include file="{name}.xml"/>\n'
        '  <option timestep="0.005" integrator="implicitfast"/>\n'
        "  <worldbody>\n"
        '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>\n'
        '    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>\n'
        "  </worldbody>\n"
        "</mujoco>\n"
    )


# ----------------------------------------------------------------------------------------------
# assembly
# ----------------------------------------------------------------------------------------------


def joints_in_order(root: Body) -> list[Joint]:
    """Joints of a tree in the duetwarp order: legs FR, FL, RR, RL x hip/thigh/calf, arm j1..j6, fingers."""
    by_name = {b.joint.name: b.joint for b in root.walk() if b.joint is not None}
    order = [f"{leg}_{p}_joint" for leg in LEGS for p in LEG_PARTS]
    order += [f"arm_joint{i}" for i in range(1, 7)] + ["arm_finger_left_joint", "arm_finger_right_joint"]
    return [by_name[n] for n in order if n in by_name]


def build_robot(name: str, facts: dict[str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    """MJCF text and spec dict of one quadruped + arm combination."""
    stem, mount_key = ROBOTS[name]
    qf = facts[stem]
    arx = facts["arx5"]
    trunk, qinfo = build_quadruped(qf)
    arm, ainfo = build_arm(arx)
    mount = arx["mount_on_quadruped"][mount_key]
    arm.pos = np.array(mount["origin_xyz"], float)
    arm.rot = rpy_to_matrix(mount.get("origin_rpy", (0, 0, 0)))
    trunk.children.append(arm)
    joints = joints_in_order(trunk)

    arm_default = [float(v) for v in arx["default_joint_angles"]["roboduet"]["j1_to_j6"]]
    grip_default = [float(v) for v in arx["default_joint_angles"]["roboduet"]["fingers"]]
    q = default_leg_q()
    for i, v in enumerate(arm_default):
        q[f"arm_joint{i + 1}"] = v
    q["arm_finger_left_joint"], q["arm_finger_right_joint"] = grip_default

    # standing height: trunk level, lowest foot sphere touching z = 0
    poses = body_world_poses(trunk, q)
    per_leg = {}
    foot_pos = {}
    for leg in LEGS:
        rot, pos = poses[f"{leg}_calf"]
        c = rot @ np.array(qinfo["feet"][leg]["center_in_calf"]) + pos
        foot_pos[leg] = c
        per_leg[leg] = float(-c[2] + qinfo["feet"][leg]["radius"])
    stand = max(per_leg.values())
    nominal = float(np.mean(list(per_leg.values())))
    rot6, pos6 = poses["arm_link6"]
    ee_default = rot6 @ np.array(EE_OFFSET) + pos6

    key_qpos = [0.0, 0.0, stand, 1.0, 0.0, 0.0, 0.0] + [q[j.name] for j in joints]
    facts_desc = f"{stem}.json + arx5.json"
    xml = model_xml(name, trunk, joints, key_qpos, facts_desc, floating=True)

    body_masses = {b.name: b.inertial.mass for b in trunk.walk()}
    arm_names = {b.name for b in arm.walk()}
    legs_j = joints[:12]
    arm_j = joints[12:18]
    grip_j = joints[18:]
    by_name = {b.name: b for b in trunk.walk()}
    hip_pos = [by_name[f"{leg}_hip"].pos.tolist() for leg in LEGS]
    thigh_in_hip = [by_name[f"{leg}_thigh"].pos.tolist() for leg in LEGS]
    calf_in_thigh = [by_name[f"{leg}_calf"].pos.tolist() for leg in LEGS]
    spec = {
        "name": name,
        "quadruped": stem,
        "mjcf": f"{name}.xml",
        "generated_from": {"quadruped": f"{stem}.json", "arm": "arx5.json"},
        "sources": {
            "legs": qf["kinematic_tree"]["source"],
            "arm": arx["arm_roboduet"]["source"],
            "arm_limits": arx["limits"]["roboduet_urdf"]["source"],
            "arm_gains": arx["pd_gains"]["roboduet_sim"]["source"],
            "mount": arx["mount_on_quadruped"][mount_key]["source"],
        },
        "base_body": "trunk",
        "leg_joint_names": [j.name for j in legs_j],
        "arm_joint_names": [j.name for j in arm_j],
        "gripper_joint_names": [j.name for j in grip_j],
        "foot_geom_names": [f"{leg}_foot" for leg in LEGS],
        "foot_site_names": [f"{leg}_foot_site" for leg in LEGS],
        "foot_body_names": [f"{leg}_calf" for leg in LEGS],
        "ee_body": "arm_link6",
        "ee_site": "ee",
        "ee_offset": list(EE_OFFSET),
        "default_leg_q": [q[j.name] for j in legs_j],
        "default_arm_q": arm_default,
        "default_gripper_q": grip_default,
        "leg_kp": LEG_KP,
        "leg_kd": LEG_KD,
        "arm_kp": [j.kp for j in arm_j],
        "arm_kd": [j.kd for j in arm_j],
        "gripper_kp": grip_j[0].kp,
        "gripper_kd": grip_j[0].kd,
        "leg_effort_limit": [j.effort for j in legs_j],
        "arm_effort_limit": [j.effort for j in arm_j],
        "gripper_effort_limit": grip_j[0].effort,
        "leg_velocity_limit": [j.velocity for j in legs_j],
        "arm_velocity_limit": [j.velocity for j in arm_j],
        "gripper_velocity_limit": grip_j[0].velocity,
        "leg_q_lower": [j.lower for j in legs_j],
        "leg_q_upper": [j.upper for j in legs_j],
        "arm_q_lower": [j.lower for j in arm_j],
        "arm_q_upper": [j.upper for j in arm_j],
        "gripper_q_lower": grip_j[0].lower,
        "gripper_q_upper": grip_j[0].upper,
        "leg_armature": [j.armature for j in legs_j],
        "arm_armature": [j.armature for j in arm_j],
        "gripper_armature": grip_j[0].armature,
        "body_masses": body_masses,
        "total_mass": float(sum(body_masses.values())),
        "quadruped_mass": float(sum(m for n, m in body_masses.items() if n not in arm_names)),
        "arm_mass": float(sum(m for n, m in body_masses.items() if n in arm_names)),
        "camera_mass": ainfo["camera_mass"],
        "stand_height": stand,
        "stand_height_per_leg": [per_leg[leg] for leg in LEGS],
        "nominal_standing_height": nominal,
        "init_base_height": stand + INIT_CLEARANCE,
        "hip_positions_in_trunk": hip_pos,
        "thigh_offsets_in_hip": thigh_in_hip,
        "calf_offsets_in_thigh": calf_in_thigh,
        "thigh_length": float(-calf_in_thigh[0][2]),
        "calf_length": float(-qinfo["feet"]["FR"]["center_in_calf"][2]),
        "foot_radius": qinfo["feet"]["FR"]["radius"],
        "foot_centers_in_calf": [qinfo["feet"][leg]["center_in_calf"] for leg in LEGS],
        "default_foot_positions_in_trunk": [foot_pos[leg].tolist() for leg in LEGS],
        "arm_mount_pos_in_trunk": arm.pos.tolist(),
        "default_ee_pos_in_trunk": ee_default.tolist(),
        "trunk_collision_half_size": qinfo["trunk_half_size"],
        "lumped_auxiliary_links": qinfo["lumped"],
        "collision_bits": {
            "quadruped": [QUAD_CONTYPE, QUAD_CONAFFINITY],
            "arm": [ARM_CONTYPE, ARM_CONAFFINITY],
            "floor": [1, 1],
        },
    }
    return xml, spec


def build_arm_only(facts: dict[str, dict[str, Any]]) -> str:
    """MJCF text of the ARX5 alone, arm_base fixed at the world origin."""
    arm, _ = build_arm(facts["arx5"])
    joints = joints_in_order(arm)
    arx = facts["arx5"]
    q = [float(v) for v in arx["default_joint_angles"]["roboduet"]["j1_to_j6"]]
    q += [float(v) for v in arx["default_joint_angles"]["roboduet"]["fingers"]]
    return model_xml("arx5", arm, joints, q, "arx5.json", floating=False)


def _round_floats(obj: Any) -> Any:
    """Floats rounded to 12 significant digits for stable, readable JSON."""
    if isinstance(obj, float):
        return float(fmt(obj))
    if isinstance(obj, dict):
        return {k: _round_floats(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round_floats(v) for v in obj]
    return obj


def generate(facts_dir: Path) -> dict[str, str]:
    """All output files as {file name: text}."""
    facts = {stem: json.loads((facts_dir / f"{stem}.json").read_text()) for stem in ("go1", "go2", "a1", "arx5")}
    out: dict[str, str] = {}
    for name in ROBOTS:
        xml, spec = build_robot(name, facts)
        out[f"{name}.xml"] = xml
        out[f"{name}.json"] = json.dumps(_round_floats(spec), indent=1) + "\n"
        out[f"{name}_scene.xml"] = scene_xml(name)
    out["arx5.xml"] = build_arm_only(facts)
    out["arx5_scene.xml"] = scene_xml("arx5")
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: write (or --check) the generated files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--facts", type=Path, default=DEFAULT_FACTS, help="robot facts folder (default: robots/facts)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (robots/)")
    ap.add_argument("--check", action="store_true", help="fail if a checked-in file is out of date")
    args = ap.parse_args(argv)
    files = generate(args.facts)
    stale = []
    for fname, text in files.items():
        path = args.out / fname
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(fname)
        else:
            path.write_text(text)
    if args.check and stale:
        print("out of date: " + ", ".join(stale), file=sys.stderr)
        return 1
    print(("checked " if args.check else "wrote ") + ", ".join(sorted(files)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
