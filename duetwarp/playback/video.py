"""Videos of a policy: ray-traced frames of one env with the EE target drawn, written as MP4 or GIF.

Frames come from Newton's ``SensorCamera`` (a Warp ray tracer, no OpenGL: it runs on the CPU device and on CUDA),
the same renderer as play.py's PNG strip (:mod:`duetwarp.playback.record`). The camera follows env ``world`` from
its left side (``record.CAMERA_OFFSET`` / ``CAMERA_AIM`` in the base yaw frame), with its base position and heading
low-pass filtered (time constant ``FOLLOW_TAU`` s) so the picture does not shake with the trot. On every frame:

* the **EE target** (the command the env holds: ``ee_target`` l, p, y and ``ee_target_rpy``, in the yaw-only frame
  whose origin is at the base xy and 0.38 m above the ground) is drawn as a red disc with a white rim, radius
  ``TARGET_RADIUS`` m at its depth, and its gripper axis (the EE frame's x axis, ``AXIS_LENGTH`` m) as a red line;
* the **achieved EE point** (``ee_state`` l, p, y) as a green ring, joined to the target by a thin yellow line;
* a caption: time [s], D = |EE point - target| [m] and theta (angle between the target's and the EE's z axes) [deg].

Markers are drawn over the image (no depth test: a target behind the robot stays visible). Projection: pinhole,
vertical field of view ``CAMERA_FOV`` rad, camera -Z forward and +Y up (``record.look_at_quat``), pixel (column
u, row v) centres at (j + 0.5, i + 0.5), checked against Newton's own ray bundle in tests/test_video.py.

Writing needs the viewer extra (``pip install -e '.[viewer]'``: imageio and imageio-ffmpeg, which ships its own
ffmpeg binary): ``.mp4`` is H.264 (yuv420p, so width and height must be even), ``.gif`` loops forever with a
frame duration of round(1000 / fps) ms (GIF frames are kept in memory until ``close``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from duetwarp.playback.record import CAMERA_AIM, CAMERA_OFFSET, _yaw_matrix, ee_target_world, look_at_quat

VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".gif")
"""File types VideoWriter writes."""
DEFAULT_SIZE: tuple[int, int] = (640, 480)
"""Width, height [px] of a video frame unless --video-size says otherwise."""
DEFAULT_FPS: int = 25
"""Frames per second of a video unless --video-fps says otherwise (every 2nd policy step of 50 Hz)."""
CAMERA_FOV: float = 0.75
"""Vertical field of view of the video camera [rad] (as the PNG strip's)."""
FOLLOW_TAU: float = 0.5
"""Time constant [s] of the low-pass filter on the followed base position and heading."""
TARGET_RADIUS: float = 0.025
"""Radius [m] of the drawn target disc and achieved-EE ring at their depth."""
AXIS_LENGTH: float = 0.12
"""Length [m] of the drawn gripper (EE x) axis of the target."""
VIEWER_EXTRA = "pip install -e '.[viewer]'"
"""How to install the optional dependencies of videos and the browser viewer."""


class VideoError(ValueError):
    """Bad video settings (suffix, size, frame rate) or a missing dependency, as one line."""


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' (e.g. '640x480') -> (width, height) [px]; both even and in [16, 4096], else VideoError."""
    parts = str(text).lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise VideoError(f"--video-size must be WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}")
    w, h = (int(p) for p in parts)
    for name, v in (("width", w), ("height", h)):
        if not 16 <= v <= 4096 or v % 2:
            raise VideoError(f"--video-size {name} must be an even number of pixels in [16, 4096], got {v}")
    return w, h


def frame_stride(fps: float, policy_dt: float) -> int:
    """Policy steps between two video frames for fps [1/s] at a policy step of policy_dt [s]; VideoError unless
    fps divides the policy rate exactly (50 Hz: 50, 25, 10, 5, 2 or 1 fps)."""
    rate = 1.0 / policy_dt
    if not (math.isfinite(float(fps)) and fps > 0):
        raise VideoError(f"--video-fps must be > 0, got {fps}")
    stride = rate / float(fps)
    if stride < 1 - 1e-9 or abs(stride - round(stride)) > 1e-6:
        choices = ", ".join(f"{rate / k:g}" for k in range(1, int(rate) + 1) if abs(rate / k - round(rate / k)) < 1e-9)
        raise VideoError(f"--video-fps must divide the policy rate of {rate:g} Hz ({choices}), got {fps:g}")
    return int(round(stride))


def check_video_path(path: str | Path, flag: str = "--video") -> Path:
    """The output path if its suffix is .mp4 or .gif (case-insensitive), else VideoError naming the flag."""
    p = Path(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise VideoError(f"{flag} must end in .mp4 or .gif, got {path}")
    return p


def require_imageio() -> Any:
    """imageio (v2 API), or VideoError with the install command when the viewer extra is missing."""
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (ships the ffmpeg binary the MP4 writer needs)
    except ImportError:
        raise VideoError(f"videos need the viewer extra: {VIEWER_EXTRA}") from None
    return iio


class VideoWriter:
    """Frames (H, W, 3) uint8 of one size into an MP4 (H.264, streamed) or a looping GIF (written at close)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]) -> None:
        """Open path (.mp4 / .gif) for frames of size (width, height) [px] shown at fps frames per second."""
        self.path = check_video_path(path)
        self.fps = float(fps)
        self.size = (int(size[0]), int(size[1]))
        if self.size[0] % 2 or self.size[1] % 2:
            raise VideoError(f"video width and height must be even, got {self.size[0]}x{self.size[1]}")
        iio = require_imageio()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frames = 0
        self._gif: list[np.ndarray] | None = None
        self._writer = None
        if self.path.suffix.lower() == ".gif":
            self._gif = []
        else:
            self._writer = iio.get_writer(str(self.path), format="FFMPEG", fps=self.fps, codec="libx264",
                                          pixelformat="yuv420p", macro_block_size=1, quality=7,
                                          ffmpeg_log_level="error")

    def append(self, frame: np.ndarray) -> None:
        """Add one frame (H, W, 3) uint8 of the writer's size."""
        f = np.ascontiguousarray(frame, dtype=np.uint8)
        if f.shape != (self.size[1], self.size[0], 3):
            raise ValueError(f"frame shape {f.shape} != ({self.size[1]}, {self.size[0]}, 3)")
        if self._gif is not None:
            self._gif.append(f)
        else:
            self._writer.append_data(f)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file (a GIF is written here) and return its path."""
        if self._gif is not None:
            from PIL import Image

            if not self._gif:
                raise VideoError(f"no frames to write to {self.path}")
            imgs = [Image.fromarray(f) for f in self._gif]
            imgs[0].save(self.path, format="GIF", save_all=True, append_images=imgs[1:], loop=0,
                         duration=int(round(1000.0 / self.fps)), optimize=False)
            self._gif = None
        elif self._writer is not None:
            self._writer.close()
            self._writer = None
        return self.path

    def __enter__(self) -> "VideoWriter":
        """Context manager: close on exit."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Close the file."""
        self.close()


def count_frames(path: str | Path) -> int:
    """Decode a written .mp4 / .gif and return its number of frames (reads every frame)."""
    iio = require_imageio()
    p = Path(path)
    if p.suffix.lower() == ".gif":
        from PIL import Image, ImageSequence

        with Image.open(p) as im:
            return sum(1 for _ in ImageSequence.Iterator(im))
    reader = iio.get_reader(str(p), format="FFMPEG")
    try:
        return sum(1 for _ in reader)
    finally:
        reader.close()


def project_points(points: np.ndarray, eye: np.ndarray, quat_xyzw: np.ndarray, size: tuple[int, int],
                   fov: float = CAMERA_FOV) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) [u column, v row, px, continuous: pixel (i, j) spans [j, j+1) x [i, i+1)] and depths
    (N,) [m along the view axis] of world points (N, 3) [m] seen by a pinhole camera at eye [m] with orientation
    quat_xyzw (camera -Z forward, +Y up) and vertical field of view fov [rad]; depth <= 0 means behind the camera."""
    from scipy.spatial.transform import Rotation

    w, h = size
    R = Rotation.from_quat(np.asarray(quat_xyzw, np.float64)).as_matrix()
    pc = (np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(eye, np.float64)) @ R  # camera frame
    depth = -pc[:, 2]
    f = 0.5 * h / math.tan(0.5 * fov)
    safe = np.where(depth > 1e-9, depth, np.nan)
    u = 0.5 * w + f * pc[:, 0] / safe
    v = 0.5 * h - f * pc[:, 1] / safe
    return np.stack([u, v], axis=1), depth


class FrameRenderer:
    """Ray-traced frames of one env of a DuetEnv with the EE target and achieved EE drawn (see the module doc)."""

    def __init__(self, env: Any, size: tuple[int, int] = DEFAULT_SIZE, world: int = 0, fov: float = CAMERA_FOV,
                 caption: bool = True) -> None:
        """Camera sensor for env.sim.model (light, checkered ground, sky background) following env `world`."""
        import warp as wp
        from newton.sensors import SensorCamera

        self.env, self.world, self.size, self.fov, self.caption = (env, int(world), (int(size[0]), int(size[1])),
                                                                   fov, caption)
        model = env.sim.model
        self.model = model
        clear = SensorCamera.ClearData(clear_color=200 | (215 << 8) | (235 << 16) | (255 << 24))
        config = SensorCamera.RenderConfig(enable_textures=True, enable_shadows=True)
        with wp.ScopedDevice(model.device):
            self.cam = SensorCamera(model, default_clear_data=clear, default_render_config=config)
            self.cam.create_default_light()
            ground = np.nonzero(model.shape_world.numpy() < 0)[0]
            if len(ground):
                self.cam.assign_checkerboard_material(shape_indices=ground)
            w, h = self.size
            self.rays = SensorCamera.compute_camera_rays_pinhole(w, h, camera_fov=fov, device=model.device)
            self.image = self.cam.allocate_image_color(1, w, h)
            self.world_idx = wp.array([self.world], dtype=wp.int32, device=model.device)
        self._follow: np.ndarray | None = None  # filtered (x, y, z, yaw) of the base
        self.last_eye: np.ndarray | None = None
        self.last_quat: np.ndarray | None = None

    def reset_follow(self) -> None:
        """Forget the filtered base pose (the next frame jumps to the base, e.g. after an env reset)."""
        self._follow = None

    def _camera(self, base: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Eye [m] and xyzw orientation from the low-pass filtered base position [m] and yaw [rad]; dt [s] since the
        last frame."""
        from duetwarp.tables.obs_layout import BASE_COL

        now = np.array([base[BASE_COL["x"]], base[BASE_COL["y"]], base[BASE_COL["z"]], base[BASE_COL["yaw"]]],
                       np.float64)
        if self._follow is None or dt <= 0:
            self._follow = now
        else:
            a = 1.0 - math.exp(-dt / FOLLOW_TAU)
            f = self._follow
            dyaw = math.atan2(math.sin(now[3] - f[3]), math.cos(now[3] - f[3]))
            self._follow = np.array([f[0] + a * (now[0] - f[0]), f[1] + a * (now[1] - f[1]),
                                     f[2] + a * (now[2] - f[2]), f[3] + a * dyaw])
        pos, yaw = self._follow[:3], float(self._follow[3])
        R = _yaw_matrix(np.array([yaw]))[0]
        eye = pos + R @ np.asarray(CAMERA_OFFSET)
        aim = pos + R @ np.asarray(CAMERA_AIM)
        return eye, look_at_quat(eye, aim)

    def markers(self) -> dict[str, np.ndarray]:
        """World points [m] of env `world`: 'target' and 'target_axis_tip' (target + AXIS_LENGTH along the target's
        EE x axis), 'ee' (achieved EE point); and the errors 'D' [m] and 'theta' [rad] of the current state."""
        from duetwarp.tables.metrics import axis_angle_error, euler_zyx_to_quat, quat_to_matrix
        from duetwarp.tables.obs_layout import BASE_COL, EE_COL

        env, w = self.env, self.world
        base = env.base_state.numpy()[w]
        ee_state = env.ee_state.numpy()[w]
        lpy_t = env.ee_target.numpy()[w, :3].astype(np.float64)
        rpy_t = env.ee_target_rpy.numpy()[w].astype(np.float64)
        xy, yaw = (base[[BASE_COL["x"], BASE_COL["y"]]][None].astype(np.float64),
                   np.array([base[BASE_COL["yaw"]]], np.float64))
        target = ee_target_world(xy, yaw, lpy_t[None])[0]
        lpy_a = ee_state[[EE_COL["l"], EE_COL["p"], EE_COL["y"]]].astype(np.float64)
        ee = ee_target_world(xy, yaw, lpy_a[None])[0]
        q_t = euler_zyx_to_quat(*rpy_t)
        R_world = _yaw_matrix(yaw)[0] @ quat_to_matrix(q_t)
        tip = target + AXIS_LENGTH * R_world[:, 0]
        R_a = rot6d_matrix(ee_state[EE_COL["r11"]:EE_COL["r32"] + 1])
        q_a = matrix_to_quat(R_a)
        theta = float(axis_angle_error(q_t, q_a))
        return {"target": target, "target_axis_tip": tip, "ee": ee, "D": np.array(np.linalg.norm(ee - target)),
                "theta": np.array(theta)}

    def render(self, t: float | None = None, dt: float = 0.0, label: str = "") -> np.ndarray:
        """One frame (H, W, 3) uint8 of the env's current state: camera image, markers and caption (time t [s] if
        given, label); dt [s] is the time since the previous frame (camera follow filter)."""
        import warp as wp
        from newton.sensors import SensorCamera
        from PIL import Image, ImageDraw

        env = self.env
        base = env.base_state.numpy()[self.world]
        eye, q = self._camera(base, dt)
        self.last_eye, self.last_quat = eye, q
        state = env.sim.state_0
        with wp.ScopedDevice(self.model.device):
            tf = wp.array([wp.transformf(wp.vec3f(*eye.tolist()), wp.quatf(*q.tolist()))], dtype=wp.transformf,
                          device=self.model.device)
            self.model.bvh_refit_shapes(state)
            self.cam.update(state, tf, self.rays, color_image=self.image, world_indices=self.world_idx)
            rgba = SensorCamera.Utils.to_rgba_from_color(self.image).numpy()[0]
        img = Image.fromarray(np.ascontiguousarray(rgba[..., :3]))
        mk = self.markers()
        draw = ImageDraw.Draw(img)
        pts = np.stack([mk["target"], mk["target_axis_tip"], mk["ee"]])
        uv, depth = project_points(pts, eye, q, self.size, self.fov)
        f = 0.5 * self.size[1] / math.tan(0.5 * self.fov)
        visible = depth > 0.05
        if visible[0] and visible[2]:
            draw.line([tuple(uv[0]), tuple(uv[2])], fill=(240, 210, 40), width=2)
        if visible[0] and visible[1]:
            draw.line([tuple(uv[0]), tuple(uv[1])], fill=(220, 30, 30), width=3)
        if visible[0]:
            r = max(3.0, f * TARGET_RADIUS / depth[0])
            u, v = uv[0]
            draw.ellipse([u - r, v - r, u + r, v + r], fill=(220, 30, 30), outline=(255, 255, 255), width=2)
        if visible[2]:
            r = max(3.0, f * TARGET_RADIUS / depth[2])
            u, v = uv[2]
            draw.ellipse([u - r, v - r, u + r, v + r], outline=(40, 200, 60), width=3)
        if self.caption:
            parts = ([f"t = {t:.2f} s"] if t is not None else []) + [
                f"D = {float(mk['D']):.3f} m", f"theta = {math.degrees(float(mk['theta'])):.1f} deg"]
            if label:
                parts.append(label)
            text = "   ".join(parts)
            draw.rectangle([0, 0, self.size[0], 16], fill=(255, 255, 255))
            draw.text((6, 3), text, fill=(0, 0, 0))
        return np.asarray(img, dtype=np.uint8)


def rot6d_matrix(r6: Sequence[float]) -> np.ndarray:
    """Rotation matrix (3, 3) from the env's 6D encoding (r11, r21, r31, r12, r22, r32: first two columns,
    Gram-Schmidt re-orthonormalised, third column their cross product)."""
    a = np.asarray(r6, np.float64)
    c1 = a[0:3] / np.linalg.norm(a[0:3])
    c2 = a[3:6] - np.dot(c1, a[3:6]) * c1
    c2 /= np.linalg.norm(c2)
    return np.stack([c1, c2, np.cross(c1, c2)], axis=1)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """xyzw unit quaternion of a rotation matrix (3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, np.float64)).as_quat()


class CapturingPolicy:
    """A policy callable that also renders a frame every `stride` calls (before the step it acts on) into a
    VideoWriter; every other attribute is the wrapped policy's (baselines' set_targets, reset_arm, ...)."""

    def __init__(self, policy: Any, renderer: FrameRenderer, writer: VideoWriter | None, stride: int, dt: float,
                 label: str = "") -> None:
        """Wrap policy; frames at every stride-th call, time stamps in steps x dt [s]."""
        self._policy, self.renderer, self.writer, self.stride, self.dt, self.label = (policy, renderer, writer, stride,
                                                                                      dt, label)
        self.calls = 0

    def start(self, writer: VideoWriter, label: str = "") -> None:
        """Begin a new video (after an env reset): new writer, time back to 0, camera jumps to the base."""
        self.writer, self.label, self.calls = writer, label, 0
        self.renderer.reset_follow()

    def __call__(self, views: Any) -> None:
        """Render (every stride-th call) then act."""
        if self.writer is not None and self.calls % self.stride == 0:
            self.writer.append(self.renderer.render(self.calls * self.dt, self.stride * self.dt, self.label))
        self.calls += 1
        self._policy(views)

    def __getattr__(self, name: str) -> Any:
        """Everything else from the wrapped policy."""
        return getattr(self._policy, name)


def record_scenario_videos(scenario: str, checkpoint: str | None, out_dir: str | Path, *, baseline: Any = None,
                           robot: str | None = None, device: str | None = None, seed: int = 0,
                           size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS,
                           progress: Any = None) -> list[Path]:
    """One video per extreme pose (pose_<k>.mp4, one repetition) or per height-transfer transition
    (transfer_<a>_to_<b>cm.mp4, one trial), running the scenario's own code on a 1-env env (no randomization,
    stage 2) with the checkpoint's policy or the baseline; returns the written files."""
    import warp as wp

    from duetwarp.evaluation import scenarios as S
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.checkpoint import env_config_from_checkpoint
    from duetwarp.simulation.env_config import evaluation_env_config
    from duetwarp.evaluation.protocol import build_policy, load_policy_source
    from duetwarp.simulation.physics import resolve_device

    if scenario not in S.SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of: {', '.join(S.SCENARIOS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ck, robot = load_policy_source(checkpoint, baseline, robot)
    dev = resolve_device(device)
    trained = env_config_from_checkpoint(ck, source=checkpoint) if ck is not None else None
    env = DuetEnv(robot, 1, device=dev, cfg=evaluation_env_config(trained, seed=seed), stage=2)
    stride = frame_stride(fps, env.dt)
    renderer = FrameRenderer(env, size)
    policy = CapturingPolicy(build_policy(env, ck, baseline), renderer, None, stride, env.dt)
    written: list[Path] = []
    with wp.ScopedDevice(env.device):
        if scenario == "extreme_poses":
            for k, pose in enumerate(S.EXTREME_POSES, start=1):
                path = out / f"pose_{k}.mp4"
                writer = VideoWriter(path, fps, size)
                policy.start(writer, f"pose {k}")
                S.run_extreme_poses(env, policy, reps=1, poses=(pose,))
                written.append(writer.close())
                if progress:
                    progress(f"[video] {path} ({writer.frames} frames)", k == len(S.EXTREME_POSES))
        else:
            names = [f"transfer_{int(round(100 * S.SURFACE_HEIGHTS[a]))}_to_{int(round(100 * S.SURFACE_HEIGHTS[b]))}cm"
                     for a, b in S.TRANSITIONS]
            state = {"k": 0, "writer": VideoWriter(out / f"{names[0]}.mp4", fps, size)}
            policy.start(state["writer"], names[0].replace("_", " "))

            def next_transition(msg: str, last: bool) -> None:
                """run_height_transfer reports each finished transition: close its video, open the next one."""
                written.append(state["writer"].close())
                if progress:
                    progress(f"[video] {written[-1]} ({state['writer'].frames} frames)", last)
                state["k"] += 1
                if state["k"] < len(names):
                    state["writer"] = VideoWriter(out / f"{names[state['k']]}.mp4", fps, size)
                    policy.start(state["writer"], names[state["k"]].replace("_", " "))

            S.run_height_transfer(env, policy, trials=1, seed=seed, progress=next_transition)
    return written


__all__ = ["VIDEO_SUFFIXES", "DEFAULT_SIZE", "DEFAULT_FPS", "CAMERA_FOV", "VideoError", "VideoWriter", "FrameRenderer",
           "CapturingPolicy", "parse_size", "frame_stride", "check_video_path", "count_frames", "project_points",
           "record_scenario_videos", "require_imageio", "rot6d_matrix", "matrix_to_quat"]
