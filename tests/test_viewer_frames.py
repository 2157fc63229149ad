"""The browser viewer's command-frame math, key map and teleop state (duetwarp/playback/viewer.py), the showcase
trajectories (duetwarp/playback/showcase.py) and play.py's new flags' bad input; none of it needs viser or imageio."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from duetwarp.tables.metrics import EVAL_RANGES, euler_zyx_to_quat, lpy_to_xyz, quat_to_matrix
from duetwarp.playback.teleop import (KEY_MAP, Teleop, command_frame, command_range, command_to_local,
                                      key_map_markdown, local_to_command, tracking_errors)

ROOT = Path(__file__).resolve().parents[1]


def _wxyz_matrix(q) -> np.ndarray:
    """Rotation matrix of a wxyz quaternion (via metrics' xyzw one)."""
    return quat_to_matrix(np.array([q[1], q[2], q[3], q[0]]))


def test_command_frame_and_local_pose_hand_values() -> None:
    """Frame origin at the base xy, 0.38 m up, yawed; the target's local pose is (l cos p cos y, ..) and Rz Ry Rx."""
    pos, q = command_frame((1.0, -2.0), math.pi / 2)
    np.testing.assert_allclose(pos, [1.0, -2.0, 0.38])
    np.testing.assert_allclose(_wxyz_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # x axis -> world +y
    p, q = command_to_local([0.5, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(p, [0.0, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(q, [1, 0, 0, 0], atol=1e-12)
    p, q = command_to_local([0.4, -math.pi / 2, 0.0, 0.0, math.pi / 2, 0.0])  # straight down, gripper pointing down
    np.testing.assert_allclose(p, [0.0, 0.0, -0.4], atol=1e-12)
    np.testing.assert_allclose(_wxyz_matrix(q) @ [1, 0, 0], [0, 0, -1], atol=1e-12)  # positive pitch tilts x down


def test_local_pose_round_trip() -> None:
    """local_to_command inverts command_to_local over the evaluation ranges (position to 1e-12 m, angles 1e-9 rad)."""
    rng = np.random.default_rng(3)
    keys = ("l", "p", "y", "alpha", "beta", "gamma")
    lo = np.array([EVAL_RANGES[k][0] for k in keys]) * 0.98
    hi = np.array([EVAL_RANGES[k][1] for k in keys]) * 0.98
    lo[0], hi[0] = 0.2, 0.8
    for ee in rng.uniform(lo, hi, size=(200, 6)):
        p, q = command_to_local(ee)
        np.testing.assert_allclose(p, lpy_to_xyz(ee[None, :3])[0], atol=1e-12)
        back = local_to_command(p, q)
        np.testing.assert_allclose(back, ee, atol=1e-9)
        # the same rotation as metrics' Euler convention
        np.testing.assert_allclose(_wxyz_matrix(q), quat_to_matrix(euler_zyx_to_quat(*ee[3:])), atol=1e-12)


def test_tracking_errors_hand_values() -> None:
    """D, theta and zeta of an EE state row against a command: 5 cm off along x, rotated 0.3 rad about z."""
    cmd = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    row = np.zeros(12)
    row[:3] = [0.55, 0.0, 0.0]
    R = quat_to_matrix(euler_zyx_to_quat(0.0, 0.0, 0.3))
    row[6:9], row[9:12] = R[:, 0], R[:, 1]
    e = tracking_errors(row, cmd)
    assert e["D"] == pytest.approx(0.05, abs=1e-12)
    assert e["zeta"] == pytest.approx(0.3, abs=1e-9)
    assert e["theta"] == pytest.approx(0.0, abs=1e-9)  # a rotation about z keeps the z axis
    R = quat_to_matrix(euler_zyx_to_quat(0.2, 0.0, 0.0))
    row[6:9], row[9:12] = R[:, 0], R[:, 1]
    e = tracking_errors(row, cmd)
    assert e["theta"] == pytest.approx(0.2, abs=1e-9) and e["zeta"] == pytest.approx(0.2, abs=1e-9)


def test_key_map_and_teleop() -> None:
    """The original's key map steps the command by its deltas, within the ranges; 0 stops, H goes home."""
    keys = {b.key for b in KEY_MAP}
    assert {"8", "5", "4", "6", "7", "9", "U", "O", "I", "K", "J", "L", "W", "S", "A", "D", "Q", "E", "R"} <= keys
    assert len(keys) == len(KEY_MAP)
    home = [0.45, 0.9, 0.0, 0.0, 0.0, 0.0]
    t = Teleop(home)
    assert t.press("8") == "vx" and t.press("8") == "vx" and t.press("4") == "vy" and t.press("9") == "wz"
    ee, vel, version, source = t.snapshot()
    np.testing.assert_allclose(vel, [0.2, 0.1, -0.1], atol=1e-12)
    assert version == 4 and source == "key 9"
    for key in ("i", "i", "O", "j", "w", "a", "q"):
        t.press(key)
    ee, _, _, _ = t.snapshot()
    np.testing.assert_allclose(ee, [0.55, 0.8, 0.1, 0.1, 0.1, 0.1], atol=1e-12)
    for _ in range(20):
        t.press("I")
    assert t.snapshot()[0][0] == pytest.approx(command_range("l")[1])  # limited to 0.8 m
    assert t.press("0") == "stop" and np.all(t.snapshot()[1] == 0)
    assert t.press("H") == "home"
    np.testing.assert_allclose(t.snapshot()[0], home)
    assert t.press("R") == "reset" and t.press("Z") is None
    t.set(ee=[0.9, 1.45, 0, 0, -1.4, 0], clip=False)  # a trajectory may leave the ranges (extreme pose 4)
    assert t.snapshot()[0][0] == pytest.approx(0.9)
    with pytest.raises(ValueError, match="finite"):
        t.set(vel=[float("nan"), 0, 0])
    assert "| I | EE farther (l +0.05 m) |" in key_map_markdown()


def test_showcase_trajectories() -> None:
    """Extreme poses: each of the five held 6 s, default pose between; height transfer: the scenario's heights."""
    from duetwarp.tables.robot_spec import get_robot
    from duetwarp.evaluation.scenarios import EXTREME_POSES, SURFACE_HEIGHTS
    from duetwarp.playback.showcase import default_pose, showcase

    spec = get_robot("go1_arx5")
    home = default_pose(spec)
    assert 0.3 < home[0] < 0.6 and np.all(home[3:] == 0)
    tr = showcase("extreme_poses", spec)
    assert tr.duration == pytest.approx(1.0 + 5 * 8.0)
    for k, pose in enumerate(EXTREME_POSES):
        t_mid = 1.0 + 8.0 * k + 3.0
        np.testing.assert_allclose(tr.at(t_mid)[0], pose)
        np.testing.assert_allclose(tr.at(t_mid + 4.0)[0], home)
    assert np.all(tr.vel == 0)
    ht = showcase("height_transfer", spec)
    assert ht.duration == pytest.approx(1.0 + 4 * 14.0)
    heights = [0.38 + ht.at(1.0 + 14.0 * k + 2.5)[0][0] * math.sin(ht.at(1.0 + 14.0 * k + 2.5)[0][1]) for k in range(4)]
    np.testing.assert_allclose(heights, np.array(SURFACE_HEIGHTS) + 0.05, atol=1e-9)  # the pick targets
    assert ht.at(1.0 + 5.5)[1][0] == pytest.approx(0.5)  # walking with the object


def test_play_cli_new_flag_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """play.py's --video/--viewer/--html bad input: one error line each, exit code 2, before any work."""
    from duetwarp.playback.play_cli import main

    traj = str(ROOT / "examples" / "trajectories" / "reach_high.json")
    ck = str(ROOT / "checkpoints" / "training" / "lean.pt")
    cases = [
        (["--checkpoint", ck], "--trajectory is required"),
        (["--checkpoint", ck, "--trajectory", traj, "--video", str(tmp_path / "a.avi")], "must end in .mp4 or .gif"),
        (["--checkpoint", ck, "--trajectory", traj, "--video", str(tmp_path / "a.mp4"), "--video-size", "641x480"],
         "even number of pixels"),
        (["--checkpoint", ck, "--trajectory", traj, "--video", str(tmp_path / "a.mp4"), "--video-fps", "30"],
         "must divide the policy rate"),
        (["--checkpoint", ck, "--viewer", "viser", "--record", str(tmp_path / "a.usd")], "--viewer runs live"),
        (["--checkpoint", ck, "--viewer", "viser", "--port", "70000"], "--port must be in"),
        (["--checkpoint", ck, "--trajectory", "nowhere_pose"], "trajectory file not found"),
        (["--checkpoint", ck, "--trajectory", traj, "--html", str(tmp_path / "a.htm")], "must end in .html"),
    ]
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and msg in err[0], (argv, err)
