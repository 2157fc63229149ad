"""Robot files and registry: compile in MuJoCo and Newton, match the robot facts, FK, masses.

References are independent of robots/generate.py: numbers are read again from robots/facts/*.json (the
repository's copy of the shared robot facts) and kinematics is recomputed here with a small numpy chain of transforms.
All on CPU.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from duetwarp.tables.robot_spec import DEFAULT_ROBOT, ROBOT_NAMES, RobotSpec, UnknownRobotError, get_robot

REPO = Path(__file__).resolve().parents[1]
ROBOTS_DIR = REPO / "robots"
FACTS_DIR = REPO / "robots" / "facts"
QUAD_STEM = {"go1_arx5": "go1", "go2_arx5": "go2", "a1_arx5": "a1"}
MOUNT_KEY = {"go1_arx5": "go1_roboduet", "go2_arx5": "go2_roboduet", "a1_arx5": "a1_roboduet"}
LEGS = ("FR", "FL", "RR", "RL")
ARM_LINKS = {  # RoboDuet URDF link -> our body
    "base_link": "arm_base",
    **{f"zarx_body{i}": f"arm_link{i}" for i in range(1, 7)},
    "zarx_body7": "arm_finger_left",
    "zarx_body8": "arm_finger_right",
}
ARM_JOINTS = {
    **{f"zarx_j{i}": f"arm_joint{i}" for i in range(1, 7)},
    "zarx_j7": "arm_finger_left_joint",
    "zarx_j8": "arm_finger_right_joint",
}

SHARED_FACTS_DIR = REPO.parent / "shared" / "robot_facts"
"""The project's shared robot facts, where a checkout has them beside it (robots/facts/ is their committed copy)."""


# ------------------------------------------------------------------------------------------------
# independent references
# ------------------------------------------------------------------------------------------------


def load_facts(stem: str) -> dict[str, Any]:
    """One facts file as a dict."""
    return json.loads((FACTS_DIR / f"{stem}.json").read_text())


def rot_rpy(rpy: Any) -> np.ndarray:
    """URDF fixed-axis roll, pitch, yaw (rad) -> rotation matrix Rz Ry Rx."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def rot_axis(axis: Any, angle: float) -> np.ndarray:
    """Rotation of ``angle`` rad about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def facts_frames(name: str, q: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose (R, p) in the trunk frame of every facts link (real + auxiliary, legs + arm) at joints ``q``.

    Link names are the facts' own, arm links prefixed 'arm:'; ``q`` is keyed by facts joint names.
    """
    qf = load_facts(QUAD_STEM[name])
    arx = load_facts("arx5")
    frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def chain(links: list[dict[str, Any]], prefix: str, root_pose: tuple[np.ndarray, np.ndarray]) -> None:
        """Accumulate link frames through joints (revolute about axis, prismatic along axis)."""
        for lk in links:
            j = lk["joint"]
            if j is None:
                frames[prefix + lk["link"]] = root_pose
                continue
            rp, pp = frames[prefix + lk["parent"]]
            r = rp @ rot_rpy(j.get("origin_rpy", (0, 0, 0)))
            p = rp @ np.array(j["origin_xyz"]) + pp
            v = q.get(j["name"], 0.0)
            if j["type"] == "revolute":
                r = r @ rot_axis(j["axis"], v)
            else:
                p = p + r @ (np.array(j["axis"], float) * v)
            frames[prefix + lk["link"]] = (r, p)

    chain(qf["kinematic_tree"]["links"], "", (np.eye(3), np.zeros(3)))
    pending = list(qf["auxiliary_fixed_links"]["items"])
    while pending:  # auxiliary links may hang from other auxiliary links (Go2 head)
        it = pending.pop(0)
        if it["parent"] not in frames:
            pending.append(it)
            continue
        rp, pp = frames[it["parent"]]
        frames[it["link"]] = (rp @ rot_rpy(it.get("origin_rpy", (0, 0, 0))), rp @ np.array(it["origin_xyz"]) + pp)
    mount = arx["mount_on_quadruped"][MOUNT_KEY[name]]
    rm, pm = frames[qf["kinematic_tree"]["links"][0]["link"]]
    mount_pose = (rm @ rot_rpy(mount.get("origin_rpy", (0, 0, 0))), rm @ np.array(mount["origin_xyz"]) + pm)
    chain(arx["arm_roboduet"]["links"], "arm:", mount_pose)
    return frames


def facts_mass_items(name: str) -> list[tuple[str, str, float, np.ndarray, np.ndarray]]:
    """(our body, facts link, mass kg, COM in facts link frame m, inertia kg*m^2) for every massive link."""
    qf = load_facts(QUAD_STEM[name])
    arx = load_facts("arx5")
    links = qf["kinematic_tree"]["links"]
    real = {lk["link"] for lk in links}
    root = links[0]["link"]
    aux = {it["link"]: it for it in qf["auxiliary_fixed_links"]["items"]}

    def inertia(d: dict[str, float]) -> np.ndarray:
        """Facts inertia dict -> symmetric tensor."""
        return np.array(
            [[d["ixx"], d["ixy"], d["ixz"]], [d["ixy"], d["iyy"], d["iyz"]], [d["ixz"], d["iyz"], d["izz"]]]
        )

    out = []
    for lk in links:
        body = "trunk" if lk["link"] == root else lk["link"]
        out.append((body, lk["link"], lk["mass"], np.array(lk["com_xyz"]), inertia(lk["inertia"])))
    for it in aux.values():
        if it.get("mass", 0.0) <= 0.0:
            continue
        owner = it["parent"]
        while owner not in real:
            owner = aux[owner]["parent"]
        body = "trunk" if owner == root else owner
        out.append((body, it["link"], it["mass"], np.array(it["com_xyz"], float), inertia(it["inertia"])))
    cam = arx["end_effector"]["roboduet"]["camera_mass_added_to_link6_in_sim"]
    for lk in arx["arm_roboduet"]["links"]:
        com = np.array(lk["com_xyz"])
        out.append((ARM_LINKS[lk["link"]], "arm:" + lk["link"], lk["mass"], com, inertia(lk["inertia"])))
        if lk["link"] == "zarx_body6":  # camera: point mass at the link6 COM (RoboDuet adds mass only)
            out.append(("arm_link6", "arm:" + lk["link"], cam, np.array(lk["com_xyz"]), np.zeros((3, 3))))
    return out


def facts_joint_q(name: str, spec: RobotSpec, arm_q: Any = None, leg_q: Any = None) -> dict[str, float]:
    """Facts-named joint values: spec default legs (or ``leg_q``) and arm (or ``arm_q``, 6 or 8 values)."""
    legs = spec.default_leg_q if leg_q is None else leg_q
    q = dict(zip(spec.leg_joint_names, legs))
    arm = list(spec.default_arm_q + spec.default_gripper_q) if arm_q is None else list(arm_q)
    for i, v in enumerate(arm):
        q[f"zarx_j{i + 1}"] = v
    return q


def mj_set(m: mujoco.MjModel, d: mujoco.MjData, values: dict[str, float]) -> None:
    """Write joint values by our joint name into qpos; trunk at the origin, identity orientation."""
    if m.njnt and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE:
        d.qpos[:7] = (0, 0, 0, 1, 0, 0, 0)
    for jn, v in values.items():
        d.qpos[m.joint(jn).qposadr[0]] = v
    mujoco.mj_kinematics(m, d)


def our_joint_values(facts_q: dict[str, float]) -> dict[str, float]:
    """Facts joint names -> our joint names (legs identical, zarx_jN -> arm names)."""
    return {ARM_JOINTS.get(k, k): v for k, v in facts_q.items()}


def all_collidable_pairs(m: mujoco.MjModel) -> set[frozenset[str]]:
    """Geom-name pairs MuJoCo would test for contact (its own filters), found with a 10 m margin."""
    margin = m.geom_margin.copy()
    m.geom_margin[:] = 10.0
    try:
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        pairs = {frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name)) for c in d.contact[: d.ncon]}
    finally:
        m.geom_margin[:] = margin
    return pairs


# ------------------------------------------------------------------------------------------------
# registry
# ------------------------------------------------------------------------------------------------


def test_registry_names_and_default() -> None:
    """Three robots are registered, the default is Go1 + ARX5, and every spec loads its own files."""
    assert ROBOT_NAMES == ("go1_arx5", "go2_arx5", "a1_arx5")
    assert DEFAULT_ROBOT == "go1_arx5"
    for name in ROBOT_NAMES:
        spec = get_robot(name)
        assert spec.name == name and spec.mjcf_path.name == f"{name}.xml" and spec.mjcf_path.is_file()
        assert spec.scene_path.is_file()
        assert len(spec.joint_names) == 20 and len(set(spec.joint_names)) == 20
    assert get_robot() is get_robot(DEFAULT_ROBOT)


def test_unknown_robot_error() -> None:
    """An unknown name raises UnknownRobotError (a ValueError) with one line listing the choices."""
    with pytest.raises(UnknownRobotError) as info:
        get_robot("x")
    assert isinstance(info.value, ValueError)
    msg = str(info.value)
    assert msg == "unknown robot 'x'; choose one of: go1_arx5, go2_arx5, a1_arx5"
    assert "\n" not in msg


def test_default_pose_values() -> None:
    """Default pose is the RoboDuet one (hips right -0.1 / left +0.1, thighs 0.8 / 1.0, calves -1.5)."""
    spec = get_robot("go1_arx5")
    assert spec.default_leg_q == (-0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5)
    assert spec.default_arm_q == (0.0, 0.8, 0.8, 0.0, 0.0, 0.0)
    assert spec.default_gripper_q == (0.0, 0.0)
    assert spec.ee_body == "arm_link6" and spec.ee_offset == (0.1, 0.0, 0.0) and spec.base_body == "trunk"
    assert spec.leg_kp == 35.0 and spec.leg_kd == 1.0


# ------------------------------------------------------------------------------------------------
# MuJoCo
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_mujoco_compiles_and_matches_spec(name: str) -> None:
    """The MJCF compiles natively; names, order, gains, limits, armature and keyframe equal the spec."""
    spec = get_robot(name)
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    assert (m.nq, m.nv, m.nu) == (27, 26, 20)
    assert m.joint(0).name == "root" and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert m.body(m.jnt_bodyid[0]).name == spec.base_body
    assert [m.joint(i).name for i in range(1, m.njnt)] == list(spec.joint_names)
    kp, kd, eff = spec.joint_kp, spec.joint_kd, spec.joint_effort_limit
    lo, hi, arm = spec.joint_q_lower, spec.joint_q_upper, spec.joint_armature
    for a, jn in enumerate(spec.joint_names):
        j = m.joint(jn)
        assert m.actuator(a).name == jn and m.actuator_trnid[a, 0] == j.id
        assert m.actuator_gainprm[a, 0] == pytest.approx(kp[a], abs=1e-12)
        assert -m.actuator_biasprm[a, 1] == pytest.approx(kp[a], abs=1e-12)
        assert -m.actuator_biasprm[a, 2] == pytest.approx(kd[a], abs=1e-12)
        assert tuple(m.actuator_forcerange[a]) == pytest.approx((-eff[a], eff[a]), abs=1e-12)
        assert tuple(m.jnt_actfrcrange[j.id]) == pytest.approx((-eff[a], eff[a]), abs=1e-12)
        assert tuple(m.jnt_range[j.id]) == pytest.approx((lo[a], hi[a]), abs=1e-12)
        assert m.dof_armature[m.jnt_dofadr[j.id]] == pytest.approx(arm[a], abs=1e-15)
        assert m.dof_damping[m.jnt_dofadr[j.id]] == 0.0
    key = m.key("home")
    assert key.qpos[2] == pytest.approx(spec.stand_height, abs=1e-12)
    assert tuple(key.qpos[3:7]) == (1.0, 0.0, 0.0, 0.0)
    assert tuple(key.qpos[7:]) == pytest.approx(spec.default_joint_q, abs=1e-12)
    assert tuple(key.ctrl) == pytest.approx(spec.default_joint_q, abs=1e-12)
    for leg, g, s, b in zip(LEGS, spec.foot_geom_names, spec.foot_site_names, spec.foot_body_names):
        assert g == f"{leg}_foot" and m.geom(g).type == mujoco.mjtGeom.mjGEOM_SPHERE
        assert m.body(m.geom_bodyid[m.geom(g).id]).name == b == f"{leg}_calf"
        assert m.geom_size[m.geom(g).id, 0] == pytest.approx(spec.foot_radius, abs=1e-12)
        np.testing.assert_allclose(m.site_pos[m.site(s).id], m.geom_pos[m.geom(g).id], atol=1e-12)
    ee = m.site(spec.ee_site)
    assert m.body(m.site_bodyid[ee.id]).name == spec.ee_body
    np.testing.assert_allclose(m.site_pos[ee.id], spec.ee_offset, atol=1e-12)
    np.testing.assert_allclose(m.body("arm_base").pos, spec.arm_mount_pos_in_trunk, atol=1e-12)
    for leg, hp in zip(LEGS, spec.hip_positions_in_trunk):
        np.testing.assert_allclose(m.body(f"{leg}_hip").pos, hp, atol=1e-12)
    assert float(m.body_mass.sum()) == pytest.approx(spec.total_mass, abs=1e-9)
    for body, mass in spec.body_masses:
        assert m.body(body).mass[0] == pytest.approx(mass, abs=1e-9)
    assert m.ngeom > 0 and all(m.geom_type[i] != mujoco.mjtGeom.mjGEOM_MESH for i in range(m.ngeom))


def test_arm_only_file_compiles() -> None:
    """robots/arx5.xml: the arm alone on a fixed base, 8 actuated joints, same EE site."""
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / "arx5.xml"))
    spec = get_robot(DEFAULT_ROBOT)
    assert (m.nq, m.nv, m.nu) == (8, 8, 8)
    assert [m.joint(i).name for i in range(m.njnt)] == list(spec.arm_joint_names + spec.gripper_joint_names)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_kinematics(m, d)
    full = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    fd = mujoco.MjData(full)
    mujoco.mj_resetDataKeyframe(full, fd, full.key("home").id)
    fd.qpos[:7] = (0, 0, 0, 1, 0, 0, 0)
    mujoco.mj_kinematics(full, fd)
    mount = np.array(spec.arm_mount_pos_in_trunk)
    np.testing.assert_allclose(d.site("ee").xpos + mount, fd.site("ee").xpos, atol=1e-12)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_masses_match_facts(name: str) -> None:
    """Per-body masses equal the facts (rotors/feet/imu/head lumped into parents, camera into link6).

    Tolerances: per body 1e-9 kg (MJCF text has 12 significant digits); totals vs the facts' own
    rounded totals 1e-4 kg (Go1: the facts total includes 8 sensor frames of 1e-5 kg that we omit).
    """
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / f"{name}.xml"))
    expected: dict[str, float] = {}
    for body, _, mass, _, _ in facts_mass_items(name):
        expected[body] = expected.get(body, 0.0) + mass
    assert set(expected) == {m.body(i).name for i in range(1, m.nbody)}
    for body, mass in expected.items():
        assert m.body(body).mass[0] == pytest.approx(mass, abs=1e-9), body
    qf, arx = load_facts(QUAD_STEM[name]), load_facts("arx5")
    arm_names = set(ARM_LINKS.values())
    quad = sum(m.body(b).mass[0] for b in expected if b not in arm_names)
    arm = sum(m.body(b).mass[0] for b in expected if b in arm_names)
    totals = qf["totals"]["total_mass"]
    quad_ref = totals.get("unitree_ros_urdf_all_links", totals.get("unitree_ros_urdf"))
    assert quad == pytest.approx(quad_ref, abs=1e-4)
    assert arm == pytest.approx(arx["totals"]["arm_mass"]["roboduet_model_plus_sim_camera"], abs=1e-5)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_composite_com_and_inertia_match_facts(name: str) -> None:
    """Whole-robot COM and inertia about it (trunk frame, zero pose) equal a numpy sum over facts links.

    This checks COM placement, full inertias and the lumping of auxiliary links. Tolerance 1e-9 m,
    1e-9 kg*m^2 (text precision).
    """
    frames = facts_frames(name, {})
    items = facts_mass_items(name)
    mtot = sum(it[2] for it in items)
    com = sum(it[2] * (frames[it[1]][0] @ it[3] + frames[it[1]][1]) for it in items) / mtot
    inertia = np.zeros((3, 3))
    for _, link, mass, c, i_link in items:
        r, p = frames[link]
        dvec = r @ c + p - com
        inertia += r @ i_link @ r.T + mass * (dvec @ dvec * np.eye(3) - np.outer(dvec, dvec))

    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / f"{name}.xml"))
    d = mujoco.MjData(m)
    d.qpos[:] = 0
    d.qpos[3] = 1.0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    np.testing.assert_allclose(d.subtree_com[1], com, atol=1e-9)
    mj_inertia = np.zeros((3, 3))
    for b in range(1, m.nbody):
        r = d.ximat[b].reshape(3, 3)
        dvec = d.xipos[b] - com
        mj_inertia += r @ np.diag(m.body_inertia[b]) @ r.T
        mj_inertia += m.body_mass[b] * (dvec @ dvec * np.eye(3) - np.outer(dvec, dvec))
    np.testing.assert_allclose(mj_inertia, inertia, atol=1e-9)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_joint_limits_match_facts(name: str) -> None:
    """Leg limits/efforts = unitree_ros URDF (facts kinematic_tree); arm = RoboDuet URDF (limits.roboduet_urdf)."""
    m = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / f"{name}.xml"))
    qf, arx = load_facts(QUAD_STEM[name]), load_facts("arx5")
    for lk in qf["kinematic_tree"]["links"]:
        j = lk["joint"]
        if j is None:
            continue
        jid = m.joint(j["name"]).id
        assert tuple(m.jnt_range[jid]) == pytest.approx((j["lower"], j["upper"]), abs=1e-11)
        assert m.jnt_actfrcrange[jid, 1] == pytest.approx(j["effort_limit"], abs=1e-11)
        np.testing.assert_allclose(m.jnt_axis[jid], j["axis"], atol=0)
    lim = arx["limits"]["roboduet_urdf"]
    for i in range(6):
        jid = m.joint(f"arm_joint{i + 1}").id
        assert tuple(m.jnt_range[jid]) == pytest.approx((lim["lower"][i], lim["upper"][i]), abs=1e-11)
        assert m.jnt_actfrcrange[jid, 1] == pytest.approx(lim["effort"][i], abs=1e-11)
    for jn in ("arm_finger_left_joint", "arm_finger_right_joint"):
        jid = m.joint(jn).id
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_SLIDE
        assert tuple(m.jnt_range[jid]) == pytest.approx(tuple(lim["finger"]["range"]), abs=1e-12)
        assert m.jnt_actfrcrange[jid, 1] == pytest.approx(lim["finger"]["effort"], abs=1e-12)
    np.testing.assert_allclose(m.jnt_axis[m.joint("arm_finger_left_joint").id], (0, 1, 0))
    np.testing.assert_allclose(m.jnt_axis[m.joint("arm_finger_right_joint").id], (0, -1, 0))
    gains = arx["pd_gains"]["roboduet_sim"]
    spec = get_robot(name)
    assert spec.arm_kp == tuple(float(gains["Kp"][f"j{i}"]) for i in range(1, 7))
    assert spec.arm_kd == tuple(float(gains["Kd"][f"j{i}"]) for i in range(1, 7))
    assert (spec.gripper_kp, spec.gripper_kd) == (float(gains["Kp"]["j7"]), float(gains["Kd"]["j7"]))


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_fk_matches_numpy_chain(name: str) -> None:
    """EE site and foot sites from MuJoCo equal a numpy chain of the facts' joint origins/axes (trunk at identity).

    Default pose plus 5 random joint configurations inside the limits; tolerance 1e-8 m.
    """
    spec = get_robot(name)
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    d = mujoco.MjData(m)
    foot_offsets = {}
    geoms = load_facts(QUAD_STEM[name])["collision_simple"]["unitree_ros_urdf"]["geoms_by_link"]
    for leg in LEGS:
        foot_offsets[leg] = np.array(geoms[f"{leg}_foot"][0]["origin_xyz"], float)
    rng = np.random.default_rng(0)
    lo, hi = np.array(spec.joint_q_lower), np.array(spec.joint_q_upper)
    configs = [np.array(spec.default_joint_q)] + [rng.uniform(lo, hi) for _ in range(5)]
    for qv in configs:
        fq = facts_joint_q(name, spec, arm_q=qv[12:], leg_q=qv[:12])
        frames = facts_frames(name, fq)
        mj_set(m, d, our_joint_values(fq))
        r6, p6 = frames["arm:zarx_body6"]
        np.testing.assert_allclose(d.site("ee").xpos, r6 @ np.array([0.1, 0.0, 0.0]) + p6, atol=1e-8)
        np.testing.assert_allclose(d.xmat[m.body("arm_link6").id].reshape(3, 3), r6, atol=1e-8)
        for leg in LEGS:
            rf, pf = frames[f"{leg}_foot"]
            np.testing.assert_allclose(d.site(f"{leg}_foot_site").xpos, rf @ foot_offsets[leg] + pf, atol=1e-8)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_fk_matches_facts_checks(name: str) -> None:
    """EE and feet agree with the facts' own FK tables (rounded to 4 decimals -> tolerance 6e-5 m).

    arx5.json fk_checks are in the Go1 trunk frame (mount (0, 0, 0.057)); Go2 uses the same mount and
    A1 is shifted by its mount offset (0.03, 0, 0).
    """
    spec = get_robot(name)
    arx, qf = load_facts("arx5"), load_facts(QUAD_STEM[name])
    checks = arx["end_effector"]["fk_checks_computed_by_this_sheet(roboduet model, Go1 trunk frame)"]
    go1_mount = np.array(arx["mount_on_quadruped"]["go1_roboduet"]["origin_xyz"])
    shift = np.array(spec.arm_mount_pos_in_trunk) - go1_mount
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    d = mujoco.MjData(m)
    for key, arm_q in (("roboduet_default(j2=0.8, j3=0.8)", spec.default_arm_q), ("zero", (0.0,) * 6)):
        mj_set(m, d, dict(zip(spec.joint_names, spec.default_leg_q + tuple(arm_q) + spec.default_gripper_q)))
        ref = np.array(checks[key]["roboduet_grasp_point(link6 + 0.1 x)"]) + shift
        np.testing.assert_allclose(d.site("ee").xpos, ref, atol=6e-5)
    if name == "go1_arx5":
        np.testing.assert_allclose(spec.default_ee_pos_in_trunk, (0.2783, 0.0, 0.4029), atol=6e-5)
    table = qf["totals"]["nominal_standing_trunk_height"][
        "legged_gym_default(hip -0.1 right/+0.1 left, thigh 0.8 front/1.0 rear, calf -1.5)"
    ]["per_leg"]
    mj_set(m, d, dict(zip(spec.joint_names, spec.default_joint_q)))
    for i, leg in enumerate(LEGS):
        np.testing.assert_allclose(d.site(f"{leg}_foot_site").xpos, table[leg]["foot_center_in_trunk_xyz"], atol=6e-5)
        assert spec.stand_height_per_leg[i] == pytest.approx(table[leg]["trunk_height_above_ground"], abs=6e-5)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_home_keyframe_stands_on_floor(name: str) -> None:
    """At the 'home' keyframe in the scene the lowest feet touch the floor, none penetrates, and the
    robot settles on its four feet with only foot-floor contacts (1 s of native MuJoCo)."""
    spec = get_robot(name)
    m = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_kinematics(m, d)
    gaps = [d.geom(g).xpos[2] - spec.foot_radius for g in spec.foot_geom_names]
    assert min(gaps) == pytest.approx(0.0, abs=1e-9)
    assert max(gaps) < 0.015  # rear feet hover < 1.5 cm (front/rear thigh angles differ)
    assert spec.init_base_height == pytest.approx(spec.stand_height + 0.02, abs=1e-12)
    for _ in range(200):
        mujoco.mj_step(m, d)
    pairs = {frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name)) for c in d.contact[: d.ncon]}
    assert pairs == {frozenset(("floor", g)) for g in spec.foot_geom_names}
    assert 0.2 < d.qpos[2] < spec.stand_height
    assert np.all(np.isfinite(d.qpos))


def test_collision_filtering() -> None:
    """Feet/legs/trunk and arm collide with the floor; arm collides with trunk/legs; no leg-leg,
    leg-trunk or arm-arm pairs; parent-child pairs excluded (MuJoCo's own filter with a 10 m margin)."""
    spec = get_robot(DEFAULT_ROBOT)
    m = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    pairs = all_collidable_pairs(m)
    geoms = [m.geom(i).name for i in range(m.ngeom)]
    body_of = {m.geom(i).name: m.body(m.geom_bodyid[i]).name for i in range(m.ngeom)}
    arm = {g for g in geoms if body_of[g].startswith("arm_")}
    quad = {g for g in geoms if g != "floor" and g not in arm}
    for g in arm | quad:
        assert frozenset(("floor", g)) in pairs, g
    for p in pairs:
        a, b = tuple(p)
        assert not ({a, b} <= arm), p  # no arm self-collision
        assert not ({a, b} <= quad), p  # no leg-leg / leg-trunk pairs
        if "floor" not in p:  # parent-child pairs are filtered (world/floor excepted)
            assert m.body(body_of[a]).parentid[0] != m.body(body_of[b]).id, p
            assert m.body(body_of[b]).parentid[0] != m.body(body_of[a]).id, p
    assert frozenset(("arm_link2_collision", "trunk_collision")) in pairs
    assert frozenset(("arm_link6_collision", "FR_thigh_collision")) in pairs
    assert frozenset(("arm_link1_collision", "trunk_collision")) not in pairs  # excluded (welded base)
    # a folded-down arm really touches the trunk
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    d.qpos[m.joint("arm_joint2").qposadr[0]] = 2.0
    d.qpos[m.joint("arm_joint3").qposadr[0]] = 0.0
    mujoco.mj_forward(m, d)
    hits = {frozenset((m.geom(c.geom1).name, m.geom(c.geom2).name)) for c in d.contact[: d.ncon]}
    assert frozenset(("arm_link6_collision", "trunk_collision")) in hits


def test_go2_platform_heavier_than_go1() -> None:
    """Go2+ARX5 minus Go1+ARX5 mass is the paper's 2.7 kg within 0.35 kg.

    Paper: 18.35 vs 21.05 kg (real platforms with battery/camera/mount). Consistent source pairs give
    2.46 kg (menagerie Go2 15.206 - Go1 12.743) to 2.99 kg (unitree_ros 16.087 - 13.1005), i.e. 2.7
    -/+ 0.3 kg; we use unitree_ros for both, so also check we reproduce that pair's difference (1e-4).
    """
    m1 = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / "go1_arx5.xml"))
    m2 = mujoco.MjModel.from_xml_path(str(ROBOTS_DIR / "go2_arx5.xml"))
    diff = float(m2.body_mass.sum() - m1.body_mass.sum())
    assert abs(diff - 2.7) <= 0.35
    t1 = load_facts("go1")["totals"]["total_mass"]["unitree_ros_urdf_all_links"]
    t2 = load_facts("go2")["totals"]["total_mass"]["unitree_ros_urdf_all_links"]
    assert diff == pytest.approx(t2 - t1, abs=1e-4)
    assert get_robot("go2_arx5").total_mass - get_robot("go1_arx5").total_mass == pytest.approx(diff, abs=1e-9)


def test_robot_facts_are_committed_and_match_the_shared_copy() -> None:
    """robots/facts/ holds the four facts files and their README (so a plain clone generates and checks its robot
    files), and where the shared facts sit beside the checkout they are byte-identical to them."""
    names = sorted(p.name for p in FACTS_DIR.iterdir())
    assert names == ["README.md", "a1.json", "arx5.json", "go1.json", "go2.json"]
    if not SHARED_FACTS_DIR.is_dir():
        pytest.skip(f"no shared robot facts at {SHARED_FACTS_DIR} to compare the committed copy with")
    differ = [n for n in names if (FACTS_DIR / n).read_bytes() != (SHARED_FACTS_DIR / n).read_bytes()]
    assert not differ, f"robots/facts differs from {SHARED_FACTS_DIR}: {differ} (copy them again, then regenerate)"


def test_generated_files_up_to_date() -> None:
    """The checked-in robots/* files equal a fresh run of robots/generate.py on the facts."""
    from duetwarp.robots import generate

    files = generate.generate(FACTS_DIR)
    stale = [f for f, text in files.items() if (ROBOTS_DIR / f).read_text() != text]
    assert not stale, f"regenerate with robots/generate.py: {stale}"


# ------------------------------------------------------------------------------------------------
# Newton
# ------------------------------------------------------------------------------------------------


def _newton_builder(name: str):
    """A Newton ModelBuilder with one robot imported from its MJCF (CPU)."""
    import newton

    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.add_mjcf(str(get_robot(name).mjcf_path))
    return b


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_newton_import(name: str) -> None:
    """add_mjcf + finalize(cpu): labels, masses, per-DOF drive mode/gains/limits and the EE site."""
    import newton

    spec = get_robot(name)
    b = _newton_builder(name)
    prefix = f"{name}/worldbody/"
    assert b.body_label[0] == prefix + "trunk"
    leaf = [lbl.rsplit("/", 1)[-1] for lbl in b.body_label]
    assert leaf[0] == "trunk" and set(leaf) == {n for n, _ in spec.body_masses}
    jleaf = [lbl.rsplit("/", 1)[-1] for lbl in b.joint_label]
    assert jleaf[0] == "root" and b.joint_type[0] == newton.JointType.FREE
    assert [j for j in jleaf if j in spec.joint_names] == list(spec.joint_names)
    assert b.joint_dof_count == 26 and b.joint_coord_count == 27
    dofs = range(6, 26)
    assert [b.joint_target_mode[i] for i in dofs] == [int(newton.JointTargetMode.POSITION)] * 20
    np.testing.assert_allclose([b.joint_target_ke[i] for i in dofs], spec.joint_kp, rtol=1e-6)
    np.testing.assert_allclose([b.joint_target_kd[i] for i in dofs], spec.joint_kd, rtol=1e-6)
    np.testing.assert_allclose([b.joint_effort_limit[i] for i in dofs], spec.joint_effort_limit, rtol=1e-6)
    np.testing.assert_allclose([b.joint_armature[i] for i in dofs], spec.joint_armature, rtol=1e-6)
    np.testing.assert_allclose([b.joint_limit_lower[i] for i in dofs], spec.joint_q_lower, atol=1e-6)
    np.testing.assert_allclose([b.joint_limit_upper[i] for i in dofs], spec.joint_q_upper, atol=1e-6)
    ee = [i for i, lbl in enumerate(b.shape_label) if lbl.endswith("/" + spec.ee_site)]
    assert len(ee) == 1
    assert b.body_label[b.shape_body[ee[0]]].endswith("/" + spec.ee_body)
    np.testing.assert_allclose(list(b.shape_transform[ee[0]])[:3], spec.ee_offset, atol=1e-7)
    model = b.finalize(device="cpu")
    masses = model.body_mass.numpy()
    assert float(masses.sum()) == pytest.approx(spec.total_mass, rel=1e-6)
    for i, lbl in enumerate(model.body_label):
        assert masses[i] == pytest.approx(spec.body_mass(lbl.rsplit("/", 1)[-1]), rel=1e-6)


def test_newton_solver_single_actuator_per_dof() -> None:
    """SolverMuJoCo builds exactly one MuJoCo actuator per drive DOF from joint_target_ke/kd (the MJCF
    <position> actuators are not added a second time) and keeps the MJCF collision filtering."""
    import newton

    spec = get_robot(DEFAULT_ROBOT)
    b = _newton_builder(DEFAULT_ROBOT)
    for k, i in enumerate(range(6, 26)):  # what the env does: explicit mode and gains after import
        b.joint_target_mode[i] = int(newton.JointTargetMode.POSITION)
        b.joint_target_ke[i] = 2.0 * spec.joint_kp[k]
        b.joint_target_kd[i] = 3.0 * spec.joint_kd[k]
    b.add_ground_plane()
    model = b.finalize(device="cpu")
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True)
    mm = solver.mj_model
    assert mm.nu == 20
    np.testing.assert_allclose(mm.actuator_gainprm[:, 0], 2.0 * np.array(spec.joint_kp), rtol=1e-6)
    np.testing.assert_allclose(-mm.actuator_biasprm[:, 2], 3.0 * np.array(spec.joint_kd), rtol=1e-6)
    np.testing.assert_allclose(mm.actuator_forcerange[:, 1], spec.joint_effort_limit, rtol=1e-6)
    assert sorted(int(mm.actuator_trnid[a, 0]) for a in range(mm.nu)) == list(range(1, 21))

    def base(n: str) -> str:
        """Newton-converted geom name 'robot/.../FR_foot_5' -> 'FR_foot'; ground -> 'floor'."""
        leaf = n.rsplit("/", 1)[-1].rsplit("_", 1)[0]
        return "floor" if leaf.startswith("ground_plane") else leaf

    converted = {frozenset(base(g) for g in p) for p in all_collidable_pairs(mm)}
    native = all_collidable_pairs(mujoco.MjModel.from_xml_path(str(spec.scene_path)))
    assert converted == native
