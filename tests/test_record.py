"""Scripted trajectories (interpolation, validation, shipped examples) and play/record to USD + PNG on the CPU."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from duetwarp.playback.play_cli import main
from duetwarp.playback.record import ee_target_world, look_at_quat, play, stick_strip
from duetwarp.playback.trajectories import Trajectory, TrajectoryError, load_trajectory, parse_trajectory

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "checkpoints" / "training" / "lean.pt"
EXAMPLES = ROOT / "examples" / "trajectories"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _wp(t: float, ee: list[float], vel: list[float]) -> dict:
    """One waypoint dict."""
    return {"t": t, "ee": ee, "vel": vel}


def _three() -> Trajectory:
    """Hand-made trajectory with three waypoints at t = 0, 2, 4 s."""
    return parse_trajectory({"waypoints": [
        _wp(0.0, [0.4, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        _wp(2.0, [0.6, 0.4, -0.2, 0.2, -0.4, 1.0], [1.0, -0.2, 0.4]),
        _wp(4.0, [0.5, -0.4, 0.2, 0.0, 0.0, -1.0], [0.0, 0.0, 0.0]),
    ]}, "three")


# ------------------------------------------------------------------------------------------ scripted
def test_interpolation_hand_values() -> None:
    """Linear interpolation between waypoints, held before the first and after the last."""
    tr = _three()
    assert tr.duration == 4.0
    ee, vel = tr.at(1.0)  # halfway between waypoints 0 and 1
    np.testing.assert_allclose(ee, [0.5, 0.2, -0.1, 0.1, -0.2, 0.5], atol=1e-12)
    np.testing.assert_allclose(vel, [0.5, -0.1, 0.2], atol=1e-12)
    ee, vel = tr.at(3.5)  # 3/4 of the way from waypoint 1 to 2
    np.testing.assert_allclose(ee, [0.525, -0.2, 0.1, 0.05, -0.1, -0.5], atol=1e-12)
    np.testing.assert_allclose(vel, [0.25, -0.05, 0.1], atol=1e-12)
    np.testing.assert_allclose(tr.at(2.0)[0], [0.6, 0.4, -0.2, 0.2, -0.4, 1.0])
    np.testing.assert_allclose(tr.at(-1.0)[0], tr.ee[0])
    np.testing.assert_allclose(tr.at(9.0)[1], [0.0, 0.0, 0.0])
    t, ee, vel = tr.sample(0.5)
    assert t.shape == (9,) and ee.shape == (9, 6) and vel.shape == (9, 3)
    np.testing.assert_allclose(ee[:, 0], [0.4, 0.45, 0.5, 0.55, 0.6, 0.575, 0.55, 0.525, 0.5], atol=1e-12)
    # height above ground = 0.38 + l sin p
    np.testing.assert_allclose(tr.ee_height(), [0.38, 0.38 + 0.6 * math.sin(0.4), 0.38 + 0.5 * math.sin(-0.4)])


@pytest.mark.parametrize("waypoints, match", [
    ([], "non-empty list"),
    ([{"t": 0.0, "ee": [0.5, 0, 0, 0, 0, 0]}], r"missing key\(s\) \['vel'\]"),
    ([{"ee": [0.5, 0, 0, 0, 0, 0], "vel": [0, 0, 0]}], r"missing key\(s\) \['t'\]"),
    ([_wp(0, [0.5, 0, 0, 0, 0, 0], [0, 0, 0]) | {"speed": 1}], "unknown key"),
    ([_wp(0, [0.5, 0, 0, 0, 0, 0], [0, 0, 0]), _wp(0, [0.5, 0, 0, 0, 0, 0], [0, 0, 0])], "increase strictly"),
    ([_wp(1, [0.5, 0, 0, 0, 0, 0], [0, 0, 0]), _wp(0.5, [0.5, 0, 0, 0, 0, 0], [0, 0, 0])], "increase strictly"),
    ([_wp(-1, [0.5, 0, 0, 0, 0, 0], [0, 0, 0])], ">= 0"),
    ([_wp(0, [0.5, 0, 0, 0, 0], [0, 0, 0])], "list of 6 numbers"),
    ([_wp(0, [0.5, 0, 0, 0, 0, 0], [0, 0])], "list of 3 numbers"),
    ([_wp(0, [0.5, float("nan"), 0, 0, 0, 0], [0, 0, 0])], "finite"),
    ([_wp(0, [0.5, 0, 0, 0, 0, 0], [0, "fast", 0])], "finite"),
    ([_wp(0, [1.5, 0, 0, 0, 0, 0], [0, 0, 0])], r"l=1.5 is out of range \[0.2, 0.8\]"),
    ([_wp(0, [0.5, 0, 0, 0, 2.0, 0], [0, 0, 0])], "pitch=2 is out of range"),
    ([_wp(0, [0.5, 0, 0, 0, 0, 0], [3.0, 0, 0])], "vx=3 is out of range"),
])
def test_validation_errors(waypoints: list, match: str) -> None:
    """Each kind of bad input gives a TrajectoryError with a single line naming the problem."""
    with pytest.raises(TrajectoryError, match=match) as info:
        parse_trajectory({"waypoints": waypoints}, "bad.json")
    assert "\n" not in str(info.value) and str(info.value).startswith("bad.json")


def test_load_errors_and_bare_list(tmp_path: Path) -> None:
    """Missing file, invalid JSON and missing 'waypoints' are one-line errors; a bare list loads."""
    with pytest.raises(TrajectoryError, match="trajectory file not found"):
        load_trajectory(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{\"waypoints\": [")
    with pytest.raises(TrajectoryError, match="not valid JSON"):
        load_trajectory(bad)
    bad.write_text(json.dumps({"points": []}))
    with pytest.raises(TrajectoryError, match="unknown top-level"):
        load_trajectory(bad)
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps([_wp(0, [0.5, 0.1, 0, 0, 0, 0], [0.2, 0, 0])]))
    tr = load_trajectory(ok)
    assert tr.duration == 0.0 and tr.at(5.0)[1][0] == pytest.approx(0.2)


def test_shipped_examples() -> None:
    """The three examples load, stay in the training ranges and do what their names say."""
    ground = load_trajectory(EXAMPLES / "reach_ground_front.json")
    high = load_trajectory(EXAMPLES / "reach_high.json")
    walk = load_trajectory(EXAMPLES / "walk_and_reach.json")
    for tr in (ground, high, walk):
        assert tr.outside_training() == [] and tr.description
    # ground in front: lowest target 0.38 + l sin p within 0.1 m of the ground, ahead of the base (x = l cos p cos y)
    k = int(np.argmin(ground.ee_height()))
    assert 0.0 <= ground.ee_height()[k] <= 0.1
    l, p, y = ground.ee[k, :3]
    assert l * math.cos(p) * math.cos(y) > 0.3
    assert np.all(ground.vel == 0)
    # high: ~1 m above the ground (hand value 0.38 + 0.7 sin 1.09 = 1.0009)
    assert high.ee_height().max() == pytest.approx(0.38 + 0.7 * math.sin(1.09)) == pytest.approx(1.0, abs=0.01)
    # walking: forward velocity while the EE target changes, reaching both high and low
    t, ee, vel = walk.sample(0.1)
    moving = vel[:, 0] > 0.2
    assert moving.sum() > 30
    assert np.ptp(ee[moving, 0]) > 0.1 and np.ptp(ee[moving, 1]) > 1.0
    heights = 0.38 + ee[moving, 0] * np.sin(ee[moving, 1])
    assert heights.max() == pytest.approx(1.0, abs=0.01) and heights.min() < 0.2


def test_geometry_helpers() -> None:
    """EE target world point and camera look-at against hand-computed cases."""
    pts = ee_target_world(np.array([[1.0, 2.0]]), np.array([math.pi / 2]), np.array([[0.5, 0.0, 0.0]]))
    np.testing.assert_allclose(pts, [[1.0, 2.5, 0.38]], atol=1e-12)
    pts = ee_target_world(np.array([[0.0, 0.0]]), np.array([0.0]), np.array([[0.5, -math.pi / 2, 0.0]]))
    np.testing.assert_allclose(pts, [[0.0, 0.0, -0.12]], atol=1e-12)
    from scipy.spatial.transform import Rotation

    q = look_at_quat(np.array([0.0, -2.0, 0.0]), np.array([0.0, 0.0, 0.0]))
    R = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(R @ [0, 0, -1], [0, 1, 0], atol=1e-12)  # camera -Z looks at the target
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # camera +Y is world up


def test_stick_strip_png(tmp_path: Path) -> None:
    """The matplotlib fallback writes a non-blank PNG."""
    from PIL import Image

    pos = np.array([[0, 0, 0.3], [0.2, 0, 0.3], [0.2, 0, 0.0], [0.1, 0, 0.6]], float)
    out = stick_strip([pos, pos + 0.1], np.array([[0, 1], [1, 2], [0, 3]]), ["a", "b"], tmp_path / "s.png",
                      [np.array([0.4, 0, 0.5])] * 2)
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    assert len(Image.open(out).convert("RGB").getcolors(1 << 20)) > 1


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Missing checkpoint / trajectory files and a bad --record suffix are one-line errors, exit code 2."""
    traj = str(EXAMPLES / "reach_high.json")
    assert main(["--checkpoint", str(tmp_path / "none.pt"), "--trajectory", traj]) == 2
    assert "error: checkpoint not found" in capsys.readouterr().err
    assert main(["--checkpoint", str(CHECKPOINT), "--trajectory", str(tmp_path / "none.json")]) == 2
    assert "error: trajectory file not found" in capsys.readouterr().err
    assert main(["--checkpoint", str(CHECKPOINT), "--trajectory", traj, "--record", str(tmp_path / "x.mp4")]) == 2
    assert "must end in .usd" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ play + USD
BODIES = ("trunk", "FR_hip", "RL_calf", "arm_base", "arm_link6", "arm_finger_left")


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="shipped checkpoint missing")
def test_play_records_usd_and_png(tmp_path: Path) -> None:
    """2 envs x 1 s with the real checkpoint: USD with named body prims and one time sample per frame,
    side-by-side offsets, EE-target spheres where the command puts them, commands applied, PNG strip."""
    from PIL import Image
    from pxr import Usd, UsdGeom

    traj_path = tmp_path / "short.json"
    traj_path.write_text(json.dumps({"waypoints": [
        _wp(0.0, [0.46, 0.9, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        _wp(1.0, [0.6, 0.3, 0.3, 0.0, 0.4, 0.2], [0.4, 0.0, 0.2]),
    ]}))
    usd = tmp_path / "out" / "play.usd"
    png = tmp_path / "out" / "strip.png"
    spacing = 1.5
    res = play(CHECKPOINT, traj_path, usd, num_envs=2, device="cpu", png=png, png_frames=3, spacing=spacing)
    assert res.steps == 50 and res.frames == 51 and res.dt == pytest.approx(0.02)
    assert np.all(np.isfinite(res.ee_lpy)) and np.all(np.isfinite(res.base_pos))

    stage = Usd.Stage.Open(str(usd))
    assert stage is not None and UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetTimeCodesPerSecond() == pytest.approx(50.0)
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == res.steps
    frames = list(range(res.frames))
    trunk_local = res.env.sim.layout.base_body
    body_q = res.env.sim.state_0.body_q.numpy()
    per_world = res.env.sim.layout.body_count
    offsets = []
    for w in range(2):
        for name in BODIES:
            prim = stage.GetPrimAtPath(f"/root/bodies/env_{w}/{name}")
            assert prim.IsValid(), f"missing body prim env_{w}/{name}"
            tr = prim.GetAttribute("xformOp:translate")
            assert tr.GetTimeSamples() == frames
            assert prim.GetAttribute("xformOp:orient").GetNumTimeSamples() == res.frames
        tr = stage.GetPrimAtPath(f"/root/bodies/env_{w}/trunk").GetAttribute("xformOp:translate")
        usd_trunk = np.array([list(tr.Get(k)) for k in frames])
        off = usd_trunk - res.base_pos[:, w]
        np.testing.assert_allclose(off, np.broadcast_to(off[0], off.shape), atol=1e-5)  # a constant display offset
        offsets.append(off[0])
        # last frame: the USD trunk equals the simulator's trunk body origin + offset
        np.testing.assert_allclose(usd_trunk[-1] - off[0], body_q[w * per_world + trunk_local, :3], atol=1e-5)
    np.testing.assert_allclose(offsets[1] - offsets[0], [0.0, spacing, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.array(offsets), res.world_offsets, atol=1e-6)

    # Newton's own shape prims are animated too: one sample per frame
    shapes = [p for p in stage.Traverse() if str(p.GetPath()).startswith("/root/model/shapes/")
              and p.GetAttribute("xformOp:translate").GetNumTimeSamples() > 0]
    assert shapes and all(p.GetAttribute("xformOp:translate").GetNumTimeSamples() == res.frames for p in shapes)

    # EE target spheres: yaw-independent hand check, horizontal distance l cos p from the base and height 0.38 + l sin p
    pos_attr = stage.GetPrimAtPath("/root/ee_target").GetAttribute("positions")
    assert pos_attr.GetNumTimeSamples() == res.frames
    for k in (0, res.steps):
        l, p = res.ee_command[k, :2]
        pts = np.array([list(v) for v in pos_attr.Get(k)]) - np.array(offsets)
        horiz = np.linalg.norm(pts[:, :2] - res.base_pos[k, :, :2], axis=1)
        np.testing.assert_allclose(horiz, l * math.cos(p), atol=1e-4)
        np.testing.assert_allclose(pts[:, 2], 0.38 + l * math.sin(p), atol=1e-4)

    # the commands the env holds at the end are the trajectory's at t = 1 s
    np.testing.assert_allclose(res.ee_command[-1], [0.6, 0.3, 0.3, 0.0, 0.4, 0.2], atol=1e-9)
    np.testing.assert_allclose(res.ee_command[25], [0.53, 0.6, 0.15, 0.0, 0.2, 0.1], atol=1e-9)
    np.testing.assert_allclose(res.env.ee_target.numpy()[:, :3], [[0.6, 0.3, 0.3]] * 2, atol=1e-6)
    np.testing.assert_allclose(res.env.ee_target_rpy.numpy(), [[0.0, 0.4, 0.2]] * 2, atol=1e-6)
    np.testing.assert_allclose(res.env.commands.numpy()[:, :3], [[0.4, 0.0, 0.2]] * 2, atol=1e-6)

    # PNG strip: 3 frames of 320 px with 2 px gaps, not blank
    data = png.read_bytes()
    assert data[:8] == PNG_SIGNATURE and res.png_path == png
    img = Image.open(io.BytesIO(data)).convert("RGB")
    assert img.size == (3 * 320 + 2 * 2, 240)
    assert len(img.getcolors(1 << 20)) > 10
    assert res.png_renderer == "camera" and "USD:" in res.summary()
