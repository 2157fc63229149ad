"""lab/analysis/reach_floor.py: the kinematic IK floor on D and zeta, checked against numpy forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as Rot

from cli_harness import REPO, run_main, script
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.evaluation.ik import arm_mjcf_path, ik_joint_limits, numpy_arm_fk
from duetwarp.tables.robot_spec import get_robot

RF = script("reach_floor", REPO / "lab" / "analysis")
SPEC = get_robot("go1_arx5")


def _fk_targets(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Yaw-frame targets the arm reaches exactly from the level standing trunk: numpy FK of random in-limit joint
    angles, moved from the arm frame (mount above the trunk at stand height) to the yaw frame (origin 0.38 m up)."""
    lo, hi = ik_joint_limits(SPEC, 10.0, 0.25)
    q = rng.uniform(lo, hi, size=(n, 6))
    fk = [numpy_arm_fk(arm_mjcf_path(SPEC), qi, SPEC.ee_offset) for qi in q]
    lift = SPEC.stand_height + SPEC.arm_mount_pos_in_trunk[2] - EnvConfig().commands.ee_frame_height
    xyz = np.array([p + np.array(SPEC.arm_mount_pos_in_trunk[:2] + (0.0,)) + [0.0, 0.0, lift] for p, _ in fk])
    quat = np.array([Rot.from_matrix(R).as_quat() for _, R in fk])
    return {"xyz": xyz, "quat": quat, "height": xyz[:, 2] + EnvConfig().commands.ee_frame_height}


def test_trunk_pose_sign_and_grid() -> None:
    """Positive pitch puts the trunk's nose down (x axis gains -z), positive roll lifts its left side (y axis
    gains +z); the grid's first pose is the level standing trunk and every pose is within the guidance clips."""
    q = RF.trunk_body_q(1, 0.3, 0.0, 0.3)[0, 3:]
    assert Rot.from_quat(q).apply([1.0, 0.0, 0.0])[2] == pytest.approx(-math.sin(0.3), abs=1e-6)
    q = RF.trunk_body_q(1, 0.0, 0.2, 0.3)[0, 3:]
    assert Rot.from_quat(q).apply([0.0, 1.0, 0.0])[2] == pytest.approx(math.sin(0.2), abs=1e-6)
    q = RF.trunk_body_q(1, 0.3, 0.2, 0.3)[0, 3:]  # R = Ry(pitch) Rx(roll)
    ref = Rot.from_euler("ZYX", [0.0, 0.3, 0.2]).as_matrix()
    assert np.allclose(Rot.from_quat(q).as_matrix(), ref, atol=1e-6)
    ec = EnvConfig()
    g = RF.trunk_grid(0.32, ec.actions.guidance_pitch_clip, ec.actions.guidance_roll_clip)
    assert np.allclose(g[0], [0.0, 0.0, 0.32]) and len(np.unique(g, axis=0)) == len(g)
    assert (g[:, 0].min() >= ec.actions.guidance_pitch_clip[0] - 1e-9
            and g[:, 0].max() <= ec.actions.guidance_pitch_clip[1] + 1e-9)


def test_floor_is_zero_on_reachable_targets_and_large_on_far_ones() -> None:
    """FK-made targets from the level trunk: the fixed-trunk floor is < 5 mm and < 0.02 rad on (almost) all of
    them; a target 2 m out has a floor D above 1 m; the body floor is never above the fixed one (same cost)."""
    rng = np.random.default_rng(3)
    t = _fk_targets(16, rng)
    t["xyz"][-1] = [2.0, 0.0, 0.0]
    w = 0.3
    f = RF.solve_floor(t, [w], seeds=16, iterations=64, log=lambda *_: None)
    D, Z = f["fixed_D_w0.3"], f["fixed_zeta_w0.3"]
    assert D[-1] > 1.0
    ok = (D[:-1] < 0.005) & (Z[:-1] < 0.02)
    assert ok.mean() >= 0.85, (D, Z)
    cost_fixed = D ** 2 + (w * Z) ** 2
    cost_body = f["body_D_w0.3"] ** 2 + (w * f["body_zeta_w0.3"]) ** 2
    assert np.all(cost_body <= cost_fixed + 1e-7)
    assert f["trunk_grid"].shape[1] == 3 and f["body_pose_w0.3"].max() < len(f["trunk_grid"])


def test_body_grid_reaches_a_target_only_a_pitched_trunk_reaches() -> None:
    """A target made by FK from a trunk pitched 0.3 rad nose down (row of the grid) and dropped 8 cm: the fixed trunk
    cannot match it in full 6D, the body floor can, and it picks a pitched pose."""
    ec = EnvConfig()
    g = RF.trunk_grid(SPEC.stand_height, ec.actions.guidance_pitch_clip, ec.actions.guidance_roll_clip)
    k = int(np.argmin(np.abs(g[:, 0] - ec.actions.guidance_pitch_clip[1]) + np.abs(g[:, 1])
                      + np.abs(g[:, 2] - (SPEC.stand_height - 0.08))))
    pitch, roll, height = g[k]
    q = np.array([0.0, 3.2, 2.6, 0.0, 1.0, 0.0])  # arm stretched forward, wrist bent down
    p_arm, R_arm = numpy_arm_fk(arm_mjcf_path(SPEC), q, SPEC.ee_offset)
    R_t = Rot.from_euler("ZYX", [0.0, pitch, roll])
    mount = np.asarray(SPEC.arm_mount_pos_in_trunk)
    p_w = np.array([0.0, 0.0, height]) + R_t.apply(mount + p_arm)
    t = {"xyz": (p_w - [0.0, 0.0, ec.commands.ee_frame_height])[None],
         "quat": (R_t * Rot.from_matrix(R_arm)).as_quat()[None]}
    t["height"] = t["xyz"][:, 2] + ec.commands.ee_frame_height
    f = RF.solve_floor(t, [0.3], seeds=16, iterations=64, log=lambda *_: None)
    assert f["body_D_w0.3"][0] < 0.005 and f["body_zeta_w0.3"][0] < 0.02
    assert f["fixed_D_w0.3"][0] > 0.05  # out of the level trunk's reach (0.14 m when written)
    assert g[f["body_pose_w0.3"][0], 0] > 0.1


def test_cli_refuses_bad_input(tmp_path, capsys) -> None:
    """One error line and exit 2: non-numeric or non-positive weights, a missing samples file, an existing output."""
    rc, err, _ = run_main(RF.main, ["--weights", "a,b", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and len(err) == 1 and "--weights" in err[0]
    rc, err, _ = run_main(RF.main, ["--weights", "0", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and len(err) == 1
    rc, err, _ = run_main(RF.main, ["--samples", str(tmp_path / "none.npz"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and len(err) == 1 and "no such file" in err[0]
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "reach_floor.md").write_text("x")
    rc, err, _ = run_main(RF.main, ["--count", "4", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and len(err) == 1 and "exists" in err[0]


def test_cli_writes_tables_with_the_policy_beside_the_floor(tmp_path, capsys) -> None:
    """From a per-sample file (targets + the policy's errors): the tables list the floor and the policy's means over
    its collision-free samples, and the npz holds per-sample floors for every target."""
    rng = np.random.default_rng(5)
    t = _fk_targets(6, rng)
    err_D = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 9.0])
    err_zeta = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 9.0])
    coll = np.array([0, 0, 0, 0, 0, 1], bool)
    np.savez(tmp_path / "s.npz", target_xyz=t["xyz"], target_quat=t["quat"], err_D=err_D, err_zeta=err_zeta,
             self_collision=coll)
    rc, err, _ = run_main(RF.main, ["--samples", str(tmp_path / "s.npz"), "--weights", "0.3", "--seeds", "8",
                                    "--iterations", "48", "--no-body", "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err
    md = (tmp_path / "o" / "reach_floor.md").read_text()
    assert "| policy | – | – | – | – | 0.300 | 0.500 |" in md  # mean of the five collision-free samples
    z = np.load(tmp_path / "o" / "reach_floor.npz")
    assert z["fixed_D_w0.3"].shape == (6,) and "body_D_w0.3" not in z.files
    # the saved floor set beside the same targets again (no solve) gives the same tables; other targets refuse
    rc, err, _ = run_main(RF.main, ["--samples", str(tmp_path / "s.npz"), "--floor",
                                    str(tmp_path / "o" / "reach_floor.npz"), "--out", str(tmp_path / "o2")], capsys)
    assert rc == 0, err
    assert (tmp_path / "o2" / "reach_floor.md").read_text() == md
    np.savez(tmp_path / "s2.npz", target_xyz=t["xyz"] + [0.0, 0.0, 0.1], target_quat=t["quat"])
    rc, err, _ = run_main(RF.main, ["--samples", str(tmp_path / "s2.npz"), "--floor",
                                    str(tmp_path / "o" / "reach_floor.npz"), "--out", str(tmp_path / "o3")], capsys)
    assert rc == 2 and len(err) == 1 and "other targets" in err[0] and not (tmp_path / "o3").exists()
