"""Videos (duetwarp/playback/video.py): projection against Newton's camera rays, MP4 / GIF frame counts after decoding,
the EE target drawn where the command puts it, play.py --video end to end (shipped checkpoint, CPU, 1 env)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from duetwarp.playback.video import VideoError, frame_stride, parse_size, project_points

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "checkpoints" / "go1_arx5_roboduet.pt"
NEEDS_EXTRA = "needs the viewer extra (pip install -e '.[viewer]'): imageio / imageio-ffmpeg not installed"


def _imageio():
    """imageio.v2, or skip the test with the one reason."""
    pytest.importorskip("imageio", reason=NEEDS_EXTRA)
    pytest.importorskip("imageio_ffmpeg", reason=NEEDS_EXTRA)
    import imageio.v2 as iio

    return iio


def test_size_and_stride_parsing() -> None:
    """WxH sizes must be even; the frame rate must divide the 50 Hz policy rate."""
    assert parse_size("640x480") == (640, 480) and parse_size("320X240") == (320, 240)
    for bad in ("640", "641x480", "640x-2", "axb", "8x8"):
        with pytest.raises(VideoError):
            parse_size(bad)
    assert frame_stride(50, 0.02) == 1 and frame_stride(25, 0.02) == 2 and frame_stride(10, 0.02) == 5
    for bad in (30, 60, 0, -5, float("nan")):
        with pytest.raises(VideoError):
            frame_stride(bad, 0.02)


def test_projection_matches_newton_rays() -> None:
    """A point on the ray Newton's pinhole camera shoots through pixel (i, j) projects to that pixel's centre."""
    import warp as wp
    from newton.sensors import SensorCamera
    from scipy.spatial.transform import Rotation

    from duetwarp.playback.record import look_at_quat

    w, h, fov = 64, 48, 0.75
    rays = SensorCamera.compute_camera_rays_pinhole(w, h, camera_fov=fov, device="cpu").numpy()
    eye = np.array([0.3, -1.7, 0.6])
    q = look_at_quat(eye, np.array([0.1, 0.2, 0.3]))
    R = Rotation.from_quat(q).as_matrix()
    for i, j in ((0, 0), (0, 63), (47, 0), (20, 41), (47, 63)):
        d = rays[i, j, 0, 1].astype(np.float64)
        point = eye + R @ (2.5 * d / np.linalg.norm(d))
        uv, depth = project_points(point[None], eye, q, (w, h), fov)
        np.testing.assert_allclose(uv[0], [j + 0.5, i + 0.5], atol=2e-3)
        assert depth[0] > 0
    _, depth = project_points((eye + R[:, 2])[None], eye, q, (w, h), fov)
    assert depth[0] < 0  # behind the camera (camera +Z points backwards)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_writer_frame_count_and_content(tmp_path: Path, suffix: str) -> None:
    """37 synthetic frames decode back as 37 frames of the same size; frame k's colour survives the codec."""
    _imageio()
    from duetwarp.playback.video import VideoWriter, count_frames

    size = (96, 64)
    path = tmp_path / f"v{suffix}"
    colours = [(20 + 6 * k, 200 - 5 * k, 100) for k in range(37)]
    with VideoWriter(path, 25, size) as vw:
        for c in colours:
            vw.append(np.broadcast_to(np.array(c, np.uint8), (64, 96, 3)))
    assert count_frames(path) == 37
    import imageio.v2 as iio

    frames = [f for f in iio.get_reader(str(path), format="FFMPEG")] if suffix == ".mp4" else iio.mimread(str(path))
    assert len(frames) == 37 and frames[0].shape[:2] == (64, 96)
    for k in (0, 18, 36):
        np.testing.assert_allclose(frames[k][..., :3].reshape(-1, 3).mean(0), colours[k], atol=6)
    with pytest.raises(ValueError, match="frame shape"):
        VideoWriter(tmp_path / f"w{suffix}", 25, size).append(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(VideoError, match="must end in .mp4 or .gif"):
        VideoWriter(tmp_path / "x.avi", 25, size)


def test_target_marker_drawn_where_the_command_is() -> None:
    """The red target disc is drawn at the projected target; moving the command moves the disc."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.playback.video import TARGET_RADIUS, FrameRenderer

    env = DuetEnv("go1_arx5", 1, device="cpu", cfg=EnvConfig().replace(randomize=False, push_interval_s=0.0), stage=2,
                  capture=False)
    size = (640, 480)
    r = FrameRenderer(env, size, caption=False)

    def red_at(ee) -> tuple[np.ndarray, np.ndarray, float]:
        """Render with EE command ee; the image, the target's projected pixel and its disc radius [px]."""
        env.set_commands(velocity=np.zeros((1, 3)), ee_lpy_rpy=np.array([ee], np.float64))
        img = r.render()
        uv, depth = project_points(r.markers()["target"][None], r.last_eye, r.last_quat, size)
        assert depth[0] > 0
        f = 0.5 * size[1] / math.tan(0.5 * r.fov)
        return img, uv[0], max(3.0, f * TARGET_RADIUS / depth[0])

    def red_share(img: np.ndarray, uv: np.ndarray, radius: float) -> float:
        """Share of the pixels within radius [px] of uv that are target red."""
        v, u = np.mgrid[0:size[1], 0:size[0]]
        inside = (u + 0.5 - uv[0]) ** 2 + (v + 0.5 - uv[1]) ** 2 <= radius ** 2
        px = img[inside].astype(int)
        return float(np.mean((px[:, 0] > 180) & (px[:, 1] < 80) & (px[:, 2] < 80)))

    high, uv_high, r_high = red_at([0.6, 0.9, 0.0, 0.0, 0.0, 0.0])
    low, uv_low, r_low = red_at([0.6, -0.5, 0.0, 0.0, 0.0, 0.0])
    assert uv_low[1] - uv_high[1] > 40  # lower target, lower in the picture
    assert r_high > 5 and r_low > 5
    assert red_share(high, uv_high, 0.6 * r_high) > 0.9 and red_share(low, uv_low, 0.6 * r_low) > 0.9
    assert red_share(high, uv_low, 0.6 * r_low) < 0.2 and red_share(low, uv_high, 0.6 * r_high) < 0.2


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="shipped checkpoint missing")
def test_play_video_end_to_end(tmp_path: Path) -> None:
    """play.py --video: 1 env, 1.2 s at 25 fps = 60 steps -> frames 0, 2, ..., 60 = 31 frames after decoding."""
    _imageio()
    from duetwarp.playback.play_cli import main
    from duetwarp.playback.video import count_frames

    out = tmp_path / "play.mp4"
    rc = main(["--checkpoint", str(CHECKPOINT),
               "--trajectory", str(ROOT / "examples" / "trajectories" / "reach_high.json"),
               "--num-envs", "1", "--device", "cpu", "--duration", "1.2", "--video", str(out),
               "--video-size", "320x240"])
    assert rc == 0
    assert count_frames(out) == 31
    import imageio.v2 as iio

    first = iio.get_reader(str(out), format="FFMPEG").get_data(0)
    assert first.shape == (240, 320, 3) and len(np.unique(first.reshape(-1, 3) // 16, axis=0)) > 20
    gif = tmp_path / "play.gif"
    assert main(["--checkpoint", str(CHECKPOINT),
                 "--trajectory", str(ROOT / "examples" / "trajectories" / "reach_high.json"),
                 "--num-envs", "1", "--device", "cpu", "--duration", "0.4", "--video", str(gif), "--video-size",
                 "160x120", "--video-fps", "10"]) == 0
    assert count_frames(gif) == 5  # 20 steps, every 5th frame: 0, 5, 10, 15, 20


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason="shipped checkpoint missing")
def test_scenario_videos_one_per_pose_and_transition(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """evaluate.py --scenario ... --video: one file per extreme pose (6 s) and per height-transfer transition
    (13 s: pick 5, walk 2, stop 1, place 5), at 2 fps here; --video without --scenario is one error line."""
    _imageio()
    from cli_harness import run_main, script
    from duetwarp.playback.video import count_frames, record_scenario_videos

    rc, errors, _ = run_main(script("evaluate").main, ["--video", str(tmp_path / "v"), "--samples", "10", "--out",
                                                       str(tmp_path / "o")], capsys)
    assert rc == 2 and len(errors) == 1 and "--video applies to --scenario" in errors[0]
    poses = record_scenario_videos("extreme_poses", str(CHECKPOINT), tmp_path / "ep", device="cpu", size=(64, 48),
                                   fps=2)
    assert [p.name for p in poses] == [f"pose_{k}.mp4" for k in range(1, 6)]
    assert all(count_frames(p) == 12 for p in poses)
    moves = record_scenario_videos("height_transfer", str(CHECKPOINT), tmp_path / "ht", device="cpu", size=(64, 48),
                                   fps=2)
    assert [p.name for p in moves] == ["transfer_0_to_20cm.mp4", "transfer_20_to_60cm.mp4", "transfer_60_to_100cm.mp4",
                                       "transfer_100_to_0cm.mp4"]
    assert all(count_frames(p) == 26 for p in moves)
