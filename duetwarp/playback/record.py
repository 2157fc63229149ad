"""Play a checkpoint on a scripted command trajectory and record it: a time-sampled USD file (Newton's
``ViewerUSD``) and optionally a PNG strip of a few frames (Newton's ray-traced ``SensorCamera``).

Usage (``play.py`` in the repository root wraps :func:`main`)::

    python play.py --checkpoint checkpoints/training/lean.pt \\
        --trajectory examples/trajectories/walk_and_reach.json --record out/walk.usd \\
        [--num-envs 4] [--device cpu|cuda:0] [--robot go1_arx5] [--png out/walk.png] [--png-frames 5]

What it does: DuetEnv in stage 2 without domain randomization or pushes, the checkpoint's deterministic
policies (``PolicyAdapter``), the same commands for every env, set before every policy step from
:mod:`duetwarp.playback.trajectories` (linear interpolation of the waypoints). Every policy step (50 Hz) becomes one
USD frame (``fps = 1 / dt``); frame 0 is the state after the reset, so a run of S steps has S + 1 frames.
The envs stand side by side along +y (``--spacing``, ``set_world_offsets``); the ground plane is shared.

USD content, besides Newton's own shape prims (``/root/model/shapes/shape_<k>/instance_<i>``, grouped
by geometry, not named by body):

* ``/root/bodies/env_<w>/<body>``: one Xform per robot body (``trunk``, ``FR_hip``, ..., ``arm_link6``)
  with time-sampled ``xformOp:translate`` [m] and ``xformOp:orient`` (body origin in the world frame plus
  the env's display offset), for scripts and DCC tools that want the bodies by name;
* ``/root/ee_target``: a red sphere per env at the commanded EE target (world frame + offset; assumes a
  flat ground at z = 0, so the target frame origin is at the base xy, z = 0.38 m, heading = base yaw).

Rendering headless (here, CPU): the PNG strip uses ``newton.sensors.SensorCamera`` (a Warp ray tracer,
no OpenGL), works on the CPU device and renders env 0 from its left side following the base; with
``--png-renderer stick`` (or automatically if the camera fails) a matplotlib 3-D stick figure of the
body origins is drawn instead. On the GPU machine, run the same command with ``--device cuda:0``
(physics, policy and camera on the GPU; the USD writes stay on the host and dominate for many frames,
so keep ``--num-envs`` small, <= 16). To look at the USD: open it in usdview, Omniverse or Blender
(File > Import > Universal Scene Description); the stage is Z-up, meters, 50 time codes per second.
Newton's interactive GL viewer (``ViewerGL``) needs pyglet and imgui_bundle, which are not installed.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from duetwarp.tables.obs_layout import BASE_COL, EE_COL

from duetwarp.playback.trajectories import FRAME_HEIGHT, Trajectory, TrajectoryError, load_trajectory

STRIP_SIZE: tuple[int, int] = (320, 240)
"""Width, height [px] of one PNG strip frame."""
CAMERA_OFFSET: tuple[float, float, float] = (0.35, 1.9, 0.45)
"""Camera position relative to the base in the base yaw frame [m] (left side, slightly ahead and above)."""
CAMERA_AIM: tuple[float, float, float] = (0.25, 0.0, 0.05)
"""Point the camera looks at, relative to the base in the base yaw frame [m]."""


def _yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) about world z by yaw (N,) [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def ee_target_world(base_xy: np.ndarray, base_yaw: np.ndarray, ee: np.ndarray) -> np.ndarray:
    """World EE target points (N, 3) [m]: base xy (N, 2) [m], base yaw (N,) [rad], ee (N, >=3) [l m, p, y rad].

    The target frame has its origin at the base xy and 0.38 m above the (flat, z = 0) ground and is
    rotated by the base yaw; x = l cos p cos y, y = l cos p sin y, z = l sin p in that frame.
    """
    from duetwarp.tables.metrics import lpy_to_xyz

    local = lpy_to_xyz(np.asarray(ee, np.float64)[:, :3])
    origin = np.concatenate([base_xy, np.full((len(base_xy), 1), FRAME_HEIGHT)], axis=1)
    return origin + np.einsum("nij,nj->ni", _yaw_matrix(np.asarray(base_yaw, np.float64)), local)


def look_at_quat(eye: np.ndarray, target: np.ndarray, up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """xyzw quaternion of a camera at eye looking at target (world, m), camera -Z forward, +Y up."""
    from scipy.spatial.transform import Rotation

    f = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return Rotation.from_matrix(np.stack([r, u, -f], axis=1)).as_quat()


class UsdRecorder:
    """ViewerUSD + named per-body Xforms + EE-target spheres; one frame per ``log`` call."""

    def __init__(self, path: str | Path, model: Any, fps: float, spacing: float, body_names: list[str],
                 meta: dict[str, Any] | None = None) -> None:
        """Open the stage at path, set the model and side-by-side world offsets (spacing m along +y)."""
        from newton.viewer import ViewerUSD
        from pxr import UsdGeom

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = int(round(fps))
        self.viewer = ViewerUSD(str(self.path), fps=self.fps, up_axis="Z", num_frames=None)
        self.viewer.set_model(model)
        self.viewer.set_world_offsets((0.0, float(spacing), 0.0))
        self.offsets = self.viewer.world_offsets.numpy().astype(np.float64)
        self.device = model.device
        stage = self.viewer.stage
        body_world = model.body_world.numpy()
        self.body_world = body_world
        root = UsdGeom.Xform.Define(stage, "/root/bodies")
        if meta:
            root.GetPrim().SetCustomDataByKey("duetwarp", {k: str(v) for k, v in meta.items()})
        self._ops: list[tuple[Any, Any]] = []
        for b, w in enumerate(body_world):
            if w < 0:
                self._ops.append((None, None))
                continue
            xf = UsdGeom.Xform.Define(stage, f"/root/bodies/env_{int(w)}/{body_names[b]}")
            self._ops.append((xf.AddTranslateOp(), xf.AddOrientOp()))
        self.frames = 0

    def log(self, frame: int, state: Any, ee_points: np.ndarray | None = None) -> None:
        """Write frame number `frame` (time frame / fps s): Newton shapes, named bodies, EE targets (N, 3) [m]."""
        import warp as wp
        from pxr import Gf

        v = self.viewer
        v.begin_frame(frame / self.fps)
        v.log_state(state)
        if ee_points is not None:
            pts = np.asarray(ee_points, np.float64) + self.offsets[: len(ee_points)]
            v.log_points("ee_target", wp.array(pts.astype(np.float32), dtype=wp.vec3, device=self.device),
                         radii=0.03, colors=(1.0, 0.15, 0.1))
        v.end_frame()
        body_q = state.body_q.numpy()
        for b, (top, oop) in enumerate(self._ops):
            if top is None:
                continue
            p = body_q[b, :3].astype(np.float64) + self.offsets[self.body_world[b]]
            q = body_q[b, 3:7]
            top.Set(Gf.Vec3d(*p.tolist()), frame)
            oop.Set(Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])), frame)
        self.frames += 1

    def close(self) -> None:
        """Save the stage (end time = last frame)."""
        self.viewer.close()


class CameraStrip:
    """Ray-traced views of one env (SensorCamera) collected into a horizontal PNG strip."""

    def __init__(self, model: Any, size: tuple[int, int] = STRIP_SIZE, world: int = 0) -> None:
        """Build the camera sensor for model (shadowing light, checkered ground, sky-coloured background)."""
        import warp as wp
        from newton.sensors import SensorCamera

        self.model, self.world, self.size = model, world, size
        clear = SensorCamera.ClearData(clear_color=200 | (215 << 8) | (235 << 16) | (255 << 24))
        config = SensorCamera.RenderConfig(enable_textures=True, enable_shadows=True)
        self.cam = SensorCamera(model, default_clear_data=clear, default_render_config=config)
        self.cam.create_default_light()
        ground = np.nonzero(model.shape_world.numpy() < 0)[0]
        if len(ground):
            self.cam.assign_checkerboard_material(shape_indices=ground)
        w, h = size
        self.rays = SensorCamera.compute_camera_rays_pinhole(w, h, camera_fov=0.75, device=model.device)
        self.image = self.cam.allocate_image_color(1, w, h)
        self.world_idx = wp.array([world], dtype=wp.int32, device=model.device)
        self.frames: list[np.ndarray] = []
        self.labels: list[str] = []

    def capture(self, state: Any, base_pos: np.ndarray, base_yaw: float, label: str) -> None:
        """Render env `world` from CAMERA_OFFSET (base yaw frame) looking at CAMERA_AIM; base_pos [m], yaw [rad]."""
        import warp as wp
        from newton.sensors import SensorCamera

        R = _yaw_matrix(np.array([base_yaw]))[0]
        eye = np.asarray(base_pos, np.float64) + R @ np.asarray(CAMERA_OFFSET)
        aim = np.asarray(base_pos, np.float64) + R @ np.asarray(CAMERA_AIM)
        q = look_at_quat(eye, aim)
        tf = wp.array([wp.transformf(wp.vec3f(*eye.tolist()), wp.quatf(*q.tolist()))], dtype=wp.transformf,
                      device=self.model.device)
        self.model.bvh_refit_shapes(state)
        self.cam.update(state, tf, self.rays, color_image=self.image, world_indices=self.world_idx)
        rgba = SensorCamera.Utils.to_rgba_from_color(self.image).numpy()[0]
        self.frames.append(rgba[..., :3].copy())
        self.labels.append(label)

    def save(self, path: str | Path) -> Path:
        """Write the captured frames side by side with their labels as one PNG."""
        return save_strip(self.frames, self.labels, path)


def save_strip(frames: list[np.ndarray], labels: list[str], path: str | Path) -> Path:
    """Concatenate HxWx3 uint8 frames horizontally (2 px gaps), draw the labels, write a PNG."""
    from PIL import Image, ImageDraw

    if not frames:
        raise ValueError("no frames to write")
    h = max(f.shape[0] for f in frames)
    gap = 2
    total_w = sum(f.shape[1] for f in frames) + gap * (len(frames) - 1)
    strip = Image.new("RGB", (total_w, h), (255, 255, 255))
    draw = ImageDraw.Draw(strip)
    x = 0
    for f, lab in zip(frames, labels):
        strip.paste(Image.fromarray(np.ascontiguousarray(f, dtype=np.uint8)), (x, 0))
        draw.text((x + 6, 5), lab, fill=(0, 0, 0))
        x += f.shape[1] + gap
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    strip.save(path, format="PNG")
    return path


def stick_strip(body_pos: list[np.ndarray], edges: np.ndarray, labels: list[str], path: str | Path,
                ee_points: list[np.ndarray] | None = None) -> Path:
    """Matplotlib 3-D stick figures (one panel per frame) of body origins (B, 3) [m] joined by edges (E, 2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(body_pos)
    if n == 0:
        raise ValueError("no frames to draw")
    fig = plt.figure(figsize=(3.2 * n, 3.2))
    for k, (pos, lab) in enumerate(zip(body_pos, labels)):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        for a, b in edges:
            ax.plot(*pos[[a, b]].T, color="tab:blue", lw=2)
        ax.scatter(*pos.T, s=8, color="k")
        if ee_points is not None:
            ax.scatter(*ee_points[k], s=40, color="tab:red")
        c = pos.mean(axis=0)
        r = 0.6
        ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(0.0, 2 * r), title=lab,
               xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        ax.view_init(elev=15, azim=-100)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def body_edges(model: Any, world: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Global body indices (B,) of one world and (E, 2) parent-child index pairs into that list."""
    bw = model.body_world.numpy()
    bodies = np.nonzero(bw == world)[0]
    local = {int(b): i for i, b in enumerate(bodies)}
    parent, child = model.joint_parent.numpy(), model.joint_child.numpy()
    edges = [(local[int(p)], local[int(c)]) for p, c in zip(parent, child) if int(p) in local and int(c) in local]
    return bodies, np.asarray(edges, dtype=np.int64).reshape(-1, 2)


@dataclass
class PlayResult:
    """What play() did: outputs and per-frame traces (frame k at time k * dt; frame 0 = after reset)."""

    usd_path: Path | None
    """Written USD file (None when not recording)."""
    png_path: Path | None
    """Written PNG strip (None when not asked)."""
    png_renderer: str | None
    """'camera' (SensorCamera) or 'stick' (matplotlib fallback) for the strip."""
    dt: float
    """Policy step = time between frames [s]."""
    steps: int
    """Policy steps run."""
    frames: int
    """Frames logged (steps + 1)."""
    times: np.ndarray
    """Frame times [s], (frames,)."""
    ee_command: np.ndarray
    """EE command in effect at each frame [l m, p, y, roll, pitch, yaw rad], (frames, 6)."""
    vel_command: np.ndarray
    """Velocity command at each frame [vx, vy m/s, wz rad/s], (frames, 3)."""
    ee_lpy: np.ndarray
    """Achieved EE (l m, p, y rad) in the yaw-only frame per env, (frames, N, 3)."""
    base_pos: np.ndarray
    """Trunk origin in the world [m] (no display offset), (frames, N, 3)."""
    resets: np.ndarray
    """Terminations (falls / timeouts) per env during play, (N,)."""
    world_offsets: np.ndarray
    """Display offset of each env in the USD [m], (N, 3)."""
    warnings: list[str] = field(default_factory=list)
    """Notes (commands outside the training ranges, renderer fallback)."""
    env: Any = field(default=None, repr=False)
    """The DuetEnv that ran (for inspection)."""
    video_path: Path | None = None
    """Written video of env 0 (None when not asked; duetwarp/playback/video.py)."""
    video_frames: int = 0
    """Frames in the video (every video stride-th frame of the play, frame 0 included)."""

    def summary(self) -> str:
        """A few lines: frames, resets, mean EE position error D [m] against the commands."""
        from duetwarp.tables.metrics import position_errors

        cmd = np.broadcast_to(self.ee_command[:, None, :3], self.ee_lpy.shape)
        err = position_errors(cmd, self.ee_lpy)
        lines = [f"played {self.steps} steps ({self.steps * self.dt:.2f} s) x {self.ee_lpy.shape[1]} envs, "
                 f"{int(self.resets.sum())} resets",
                 f"EE position error D vs command: mean {float(err['D'].mean()):.3f} m, "
                 f"last frame {float(err['D'][-1].mean()):.3f} m"]
        if self.usd_path:
            lines.append(f"USD: {self.usd_path} ({self.frames} frames at {1.0 / self.dt:g} fps)")
        if self.png_path:
            lines.append(f"PNG: {self.png_path} ({self.png_renderer})")
        if self.video_path:
            lines.append(f"video: {self.video_path} ({self.video_frames} frames)")
        return "\n".join(lines)


def play(checkpoint: str | Path, trajectory: str | Path | Trajectory, record: str | Path | None = None, *,
         num_envs: int = 4, device: str | None = None, robot: str | None = None, png: str | Path | None = None,
         png_frames: int = 4, png_renderer: str = "camera", duration: float | None = None, spacing: float = 1.5,
         seed: int = 0, progress: Callable[[str], None] | None = None, video: str | Path | None = None,
         video_size: tuple[int, int] | None = None, video_fps: float | None = None,
         env_defaults: bool = False) -> PlayResult:
    """Run the checkpoint's policies on the trajectory's commands (same for all envs) and record frames; with video
    (.mp4 / .gif) also a ray-traced video of env 0 with the EE target drawn (duetwarp/playback/video.py; video_size
    (width, height) [px] and video_fps [1/s] default to 640x480 at 25 fps). The env is the checkpoint's trained env
    config (env_defaults: today's defaults) under env_config.EVALUATION_PROTOCOL."""
    import torch
    import warp as wp

    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import evaluation_env_config
    from duetwarp.learning.policy_io import PolicyAdapter
    from duetwarp.tables.robot_spec import get_robot
    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.simulation.physics import resolve_device

    traj = trajectory if isinstance(trajectory, Trajectory) else load_trajectory(trajectory)
    if png_renderer not in ("camera", "stick"):
        raise ValueError(f"png_renderer must be 'camera' or 'stick', got {png_renderer!r}")
    if num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1, got {num_envs}")
    if record is not None and Path(record).suffix not in (".usd", ".usda", ".usdc"):
        raise ValueError(f"--record must end in .usd, .usda or .usdc, got {record}")
    if duration is not None and not (math.isfinite(float(duration)) and float(duration) > 0):
        raise ValueError(f"--duration must be a finite number of seconds > 0, got {duration}")
    if not math.isfinite(float(spacing)):
        raise ValueError(f"--spacing must be a finite distance in m, got {spacing}")
    if png_frames < 1:
        raise ValueError(f"--png-frames must be >= 1, got {png_frames}")
    if video is not None:
        from duetwarp.playback import video as V

        V.check_video_path(video)
        V.require_imageio()
        video_size = video_size or V.DEFAULT_SIZE
        video_fps = video_fps or V.DEFAULT_FPS
    ck = load_checkpoint(checkpoint)
    robot = robot or ck["robot"]
    get_robot(robot)  # unknown name: one-line KeyError before anything heavy
    dev = resolve_device(device)
    end = traj.duration if duration is None else float(duration)
    if end <= 0:
        raise ValueError(f"nothing to play: the trajectory lasts {traj.duration:g} s; pass a duration > 0")
    warnings = traj.outside_training()
    trained = env_config_from_checkpoint(ck, source=checkpoint, env_defaults=env_defaults)
    cfg = evaluation_env_config(trained, seed=seed, episode_length_s=max(20.0, end + 1.0))
    if progress:
        progress(f"building {num_envs} {robot} envs on {dev} ...")
    env = DuetEnv(robot, num_envs, device=dev, cfg=cfg, stage=2)
    policy = PolicyAdapter(ck, torch.device(dev), env.spec.name)
    views = env.torch()
    dt = env.dt
    steps = max(1, int(round(end / dt)))
    frames = steps + 1
    model = env.sim.model
    names = env.sim.layout.body_names
    bw = model.body_world.numpy()
    first = {int(w): int(np.argmax(bw == w)) for w in np.unique(bw)}
    body_names = [names[b - first[int(w)]] if w >= 0 else f"global_{b}" for b, w in enumerate(bw)]
    rec = None
    if record is not None:
        rec = UsdRecorder(record, model, 1.0 / dt, spacing, body_names,
                          meta={"checkpoint": str(checkpoint), "trajectory": traj.source, "robot": robot,
                                "iteration": ck.get("iteration"), "dt": dt})
    offsets = rec.offsets[:num_envs] if rec else np.zeros((num_envs, 3))
    strip_at = (set(np.unique(np.round(np.linspace(0, steps, max(1, png_frames))).astype(int)).tolist())
                if png else set())
    camera = None
    renderer = png_renderer if png else None
    if png and png_renderer == "camera":
        try:
            camera = CameraStrip(model)
        except Exception as exc:  # no ray tracer on this device/build: fall back to stick figures
            warnings.append(f"SensorCamera unavailable ({type(exc).__name__}: {exc}); drawing stick figures")
            renderer = "stick"
    world0, edges = body_edges(model, 0)
    stick_pos, stick_ee, labels = [], [], []
    frames_out, writer, stride = None, None, 1
    if video is not None:
        stride = V.frame_stride(video_fps, dt)
        frames_out = V.FrameRenderer(env, video_size)
        writer = V.VideoWriter(video, video_fps, video_size)

    ee_cmd = np.zeros((frames, 6))
    vel_cmd = np.zeros((frames, 3))
    ee_lpy = np.zeros((frames, num_envs, 3))
    base_pos = np.zeros((frames, num_envs, 3))
    resets = np.zeros(num_envs, dtype=np.int64)
    times = np.arange(frames) * dt

    def observe(k: int) -> None:
        """Log frame k (state after k steps) to every output."""
        nonlocal renderer
        base = env.base_state.numpy()
        ee_lpy[k] = env.ee_state.numpy()[:, [EE_COL["l"], EE_COL["p"], EE_COL["y"]]]
        base_pos[k] = base[:, [BASE_COL["x"], BASE_COL["y"], BASE_COL["z"]]]
        targets = ee_target_world(base[:, [BASE_COL["x"], BASE_COL["y"]]], base[:, BASE_COL["yaw"]],
                                  np.tile(ee_cmd[k], (num_envs, 1)))
        if rec:
            rec.log(k, env.sim.state_0, targets)
        if writer is not None and k % stride == 0:
            writer.append(frames_out.render(k * dt, stride * dt))
        if k in strip_at:
            label = f"t = {k * dt:.2f} s"
            labels.append(label)
            stick_pos.append(env.sim.state_0.body_q.numpy()[world0, :3].copy())
            stick_ee.append(targets[0])
            if camera is not None and renderer == "camera":
                try:
                    camera.capture(env.sim.state_0, base[0, :3], float(base[0, 5]), label)
                except Exception as exc:
                    warnings.append(f"SensorCamera failed ({type(exc).__name__}: {exc}); drawing stick figures")
                    renderer = "stick"

    with wp.ScopedDevice(env.device):
        for k in range(frames):
            ee_cmd[k], vel_cmd[k] = traj.at(k * dt)
            env.set_commands(velocity=np.tile(vel_cmd[k], (num_envs, 1)),
                             ee_lpy_rpy=np.tile(ee_cmd[k], (num_envs, 1)), freeze=True)
            observe(k)
            if k == steps:
                break
            policy(views)
            env.step()
            resets += (env.dones.numpy() > 0).astype(np.int64)
            if progress and (k + 1) % 250 == 0:
                progress(f"step {k + 1}/{steps}")
    if rec:
        rec.close()
    video_path = writer.close() if writer is not None else None
    png_path = None
    if png:
        if renderer == "camera" and camera is not None:
            png_path = camera.save(png)
        else:
            png_path = stick_strip(stick_pos, edges, labels, png, stick_ee)
    return PlayResult(usd_path=Path(record) if rec else None, png_path=png_path, png_renderer=renderer, dt=dt,
                      steps=steps, frames=frames, times=times, ee_command=ee_cmd, vel_command=vel_cmd,
                      ee_lpy=ee_lpy, base_pos=base_pos, resets=resets, world_offsets=offsets, warnings=warnings,
                      env=env, video_path=video_path, video_frames=writer.frames if writer is not None else 0)


SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "go1_arx5_roboduet.pt"
"""The shipped policy: play.py's --checkpoint when none is given (in a source checkout)."""


__all__ = ["UsdRecorder", "CameraStrip", "PlayResult", "play", "ee_target_world", "look_at_quat", "save_strip",
           "stick_strip", "body_edges"]
