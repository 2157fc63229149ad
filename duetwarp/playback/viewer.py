"""Watch and drive a policy in a web browser (``play.py --viewer viser``) and share a rollout as one HTML file
(``play.py --html``), on viser through Newton's ``ViewerViser`` (WebGL in any browser; nothing to install there).

Live viewer (:class:`LiveViewer`): one env (stage 2, no randomization, no pushes, no timeouts) and the checkpoint's
deterministic policies run in real time (one policy step per 0.02 s of wall time, or slower if the machine cannot
keep up: the read-outs show the achieved rate and the busy time per step). The browser page shows the robot
(Newton's shapes), and

* the **EE target** as a transform gizmo inside the *command frame* (yaw-only base frame, origin at the base xy and
  ``FRAME_HEIGHT`` = 0.38 m above the ground, the frame every EE command of this repository is given in): drag its
  arrows / rings, and the command becomes the gizmo's pose in that frame, l = |p| [m], p = atan2(z, |xy|),
  y = atan2(y, x) [rad] and the Z-Y-X Euler angles roll, pitch, yaw [rad] of its rotation (R = Rz Ry Rx). The frame
  follows the base, so a target held fixed moves with the robot, as every command does in training;
* sliders for l, p, y, roll, pitch, yaw (ranges: the evaluation ranges, ``metrics.EVAL_RANGES``) and for the base
  velocity vx, vy [m/s, base yaw frame], wz [rad/s]; the keyboard (``KEY_MAP``, the original RoboDuet's keyboard
  play, ``play_by_key.py``: one press = one step; keys act while the page has focus and no text field does);
* buttons: reset, home pose, stop; scripted trajectories (``examples/trajectories/*.json``, the ``--trajectory``
  file, and the showcases of :mod:`duetwarp.playback.showcase`) and the five extreme poses of
  ``scenarios.EXTREME_POSES``;
* read-outs (5 Hz): D = |EE point - target| [m], theta (angle between the target's and the EE's z axes, the
  paper's success angle) and zeta (quaternion geodesic distance) [deg], base pitch and height, the arm's guidance
  commands (body pitch, roll [rad] the loco policy receives), the command in effect, falls, the rate.

The server listens on 127.0.0.1 unless ``--host`` says otherwise: anyone who reaches the port drives the robot, so
exposing it to a network is a choice to make on purpose (``--host 0.0.0.0`` for every interface). viser serves on
the next free port when the one asked for is taken; the URL printed is the one bound.

HTML export (:func:`export_html`): a scripted rollout recorded with viser's scene serializer and written by its
``as_html`` as one self-contained file (viser's client, compressed, with the recording inlined): it opens from disk
in a browser, without a server, with a timeline to play, pause and scrub. The target is drawn as a red frame, the
achieved EE point as a green sphere.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from duetwarp.tables.metrics import EULER_FROM_RANGE, EVAL_RANGES, TRAIN_RANGES
from duetwarp.playback.trajectories import EE_KEYS, FRAME_HEIGHT, VEL_KEYS, Trajectory
from duetwarp.playback.teleop import (KEY_MAP, KeyBinding, Teleop, _wxyz_to_xyzw, _xyzw_to_wxyz, command_frame,
                                      command_range, command_to_local, in_training_range, key_map_markdown,
                                      local_to_command, tracking_errors)

DEFAULT_HOST = "127.0.0.1"
"""Interface the viewer binds to unless --host says otherwise (this machine only)."""
DEFAULT_PORT = 8080
"""Port the viewer asks for (viser takes the next free one if it is in use)."""
VIEWER_AUTO_DEVICE = "cpu"
"""Device of the live viewer when none is named (``play.py --viewer viser --device auto``): the CPU, even where CUDA
is available. One env is latency-bound: on the 2-core CPU machine the loop runs at 50.0 steps/s (real time) with
2.7-3.1 ms of work per step; on an H100 shared with two 4096-env training runs (the usual case: watching a
checkpoint while training) it ran at 35.1 steps/s, 0.70x real time, 28.5 ms per step (lab/device/README.md, "The
viewer's run", 2026-12-24). ``--device cuda`` still runs it on the GPU."""
VIEWER_EXTRA = "pip install -e '.[viewer]'"
"""How to install the viewer's optional dependencies (viser, imageio, imageio-ffmpeg)."""
READOUT_HZ = 5.0
"""Read-out refresh rate [1/s]."""
GIZMO_SCALE = 0.2
"""Size of the EE-target gizmo [m]."""
ROBOT_EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "trajectories"
"""Waypoint files offered in the viewer's trajectory list (present in a source checkout)."""


# ------------------------------------------------------------------------------------------ command frame math


# ------------------------------------------------------------------------------------------ teleop state


def require_viser() -> Any:
    """The viser module, or a RuntimeError with the install command when the viewer extra is missing."""
    try:
        import viser
    except ImportError:
        raise RuntimeError(f"play.py --viewer needs the viewer extra: {VIEWER_EXTRA}") from None
    return viser


# ------------------------------------------------------------------------------------------ live viewer
@dataclass
class RunStats:
    """What LiveViewer.run did."""

    steps: int
    """Policy steps simulated."""
    sim_time: float
    """Simulated time [s]."""
    wall_time: float
    """Wall-clock time of the loop [s]."""
    busy_time: float
    """Wall time spent working (stepping, rendering, read-outs), i.e. without the real-time waits [s]."""
    falls: int
    """Terminations (falls) during the run (the env resets itself)."""

    @property
    def rate(self) -> float:
        """Achieved policy steps per wall-clock second [1/s]."""
        return self.steps / self.wall_time if self.wall_time > 0 else float("nan")

    @property
    def capacity(self) -> float:
        """Steps per second the loop could run without the real-time waits [1/s] (1 / busy time per step)."""
        return self.steps / self.busy_time if self.busy_time > 0 else float("nan")

    def summary(self, dt: float) -> str:
        """One line: steps, rate against real time, capacity, falls."""
        return (f"viewer ran {self.steps} steps ({self.sim_time:.1f} s simulated) in {self.wall_time:.1f} s: "
                f"{self.rate:.1f} steps/s ({self.rate * dt:.2f}x real time), "
                f"busy {1e3 * self.busy_time / max(self.steps, 1):.2f} ms "
                f"per step (capacity {self.capacity:.0f} steps/s), {self.falls} falls")


class LiveViewer:
    """The browser viewer: env + policy + viser server + teleoperation GUI (module doc). run() drives it. On the CPU
    device, run it as the process's only Warp user while it runs: Warp's CPU backend runs kernels from one thread at
    a time (NVIDIA/warp#224), so stepping another CPU env in another thread meanwhile (e.g. export_html) can crash the
    process. The browser's callbacks never touch the env: they queue requests that run() carries out."""

    def __init__(self, checkpoint: str | Path, *, robot: str | None = None, device: str | None = None,
                 host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 trajectories: Sequence[tuple[str, Trajectory]] = (),
                 seed: int = 0, realtime: bool = True, verbose: bool = False) -> None:
        """Build the 1-env env on device (None or 'auto': ``VIEWER_AUTO_DEVICE``), load the checkpoint's policies,
        start the server on host:port."""
        require_viser()
        import torch
        import warp as wp
        from newton.viewer import ViewerViser

        from duetwarp.simulation.env import DuetEnv
        from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
        from duetwarp.simulation.env_config import evaluation_env_config
        from duetwarp.learning.policy_io import PolicyAdapter
        from duetwarp.tables.robot_spec import get_robot
        from duetwarp.playback.showcase import SHOWCASES, default_pose, showcase
        from duetwarp.simulation.physics import resolve_device

        ck = load_checkpoint(checkpoint)
        self.robot = robot or ck["robot"]
        spec = get_robot(self.robot)
        dev = resolve_device(VIEWER_AUTO_DEVICE if device in (None, "auto") else device)
        cfg = evaluation_env_config(env_config_from_checkpoint(ck, source=checkpoint), seed=seed,
                                    episode_length_s=1.0e6)
        self.env = DuetEnv(self.robot, 1, device=dev, cfg=cfg, stage=2)
        self.policy = PolicyAdapter(ck, torch.device(dev), self.env.spec.name)
        self.views = self.env.torch()
        self.dt = self.env.dt
        self.realtime = realtime
        self.checkpoint = str(checkpoint)
        self.teleop = Teleop(default_pose(spec))
        self.trajectories: dict[str, Trajectory] = {}
        for name, tr in trajectories:
            self.trajectories[name] = tr
        if ROBOT_EXAMPLES.is_dir():
            from duetwarp.playback.trajectories import load_trajectory

            for f in sorted(ROBOT_EXAMPLES.glob("*.json")):
                self.trajectories.setdefault(f.stem, load_trajectory(f))
        for name in SHOWCASES:
            self.trajectories.setdefault(name, showcase(name, spec, seed))
        self._lock = threading.Lock()
        self._reset_requested = False
        self._play_requested: str | None = None
        self._stop_trajectory = False
        self._traj: tuple[str, Trajectory, float] | None = None
        self._dragging = False
        self._synced_version = -1
        self._applied_version = -1
        self.sim_time = 0.0
        self.steps = 0
        self.falls = 0
        self._rate_window: list[tuple[float, int]] = []
        self._busy_ms = float("nan")
        self.last_readout: dict[str, float] = {}
        self.viewer = ViewerViser(host=host, port=port, verbose=verbose, label=f"duetwarp: {self.robot}")
        self.server = self.viewer.server
        self.host = host
        with wp.ScopedDevice(self.env.device):
            self.viewer.set_model(self.env.sim.model)
        self.viewer.set_reset_callback(self.request_reset)
        self._build_scene()
        self._build_gui()
        self._bind_keys()
        self._center_camera()
        self._apply_commands(force=True)
        self._render()

    # ---------------------------------------------------------------- address
    @property
    def port(self) -> int:
        """The port the server is bound to."""
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        """Browser URL of the viewer (the bound host and port; localhost-style for a wildcard bind)."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{self.port}"

    # ---------------------------------------------------------------- scene + GUI
    def _build_scene(self) -> None:
        """Command frame with the target gizmo (and its red marker), the achieved-EE sphere."""
        scene = self.server.scene
        self.frame_node = scene.add_frame("/duet/command_frame", show_axes=False)
        self.gizmo = scene.add_transform_controls("/duet/command_frame/target", scale=GIZMO_SCALE, depth_test=False,
                                                  line_width=3.0)
        scene.add_icosphere("/duet/command_frame/target/marker", radius=0.025, color=(220, 30, 30))
        self.ee_node = scene.add_icosphere("/duet/ee", radius=0.02, color=(40, 200, 60))

        @self.gizmo.on_update
        def _on_gizmo(event) -> None:
            if event.client_id is None:
                return
            if event.phase == "start":
                self._dragging = True
            self.teleop.set(ee=local_to_command(event.target.position, event.target.wxyz), source="gizmo")
            if event.phase == "end":
                self._dragging = False
                self._synced_version = -1  # snap the gizmo to the (range-limited) command

    def _build_gui(self) -> None:
        """Read-outs, EE and velocity sliders, buttons, trajectory list, key list."""
        gui = self.server.gui
        with gui.add_folder("Read-outs", order=-3.0):
            self.readout = gui.add_markdown("starting ...")
        self.sliders: dict[str, Any] = {}
        ee, vel, _, _ = self.teleop.snapshot()
        with gui.add_folder("EE target (command frame)", order=-2.0):
            for name, value in zip(EE_KEYS, ee):
                lo, hi = command_range(name)
                unit = "m" if name == "l" else "rad"
                self.sliders[name] = gui.add_slider(f"{name} [{unit}]", min=lo, max=hi,
                                                    step=0.01 if name == "l" else 0.02,
                                                    initial_value=float(np.clip(value, lo, hi)))
            home = gui.add_button("Home pose (H)")
        with gui.add_folder("Base velocity", order=-1.9):
            for name, value in zip(VEL_KEYS, vel):
                lo, hi = command_range(name)
                unit = "rad/s" if name == "wz" else "m/s"
                self.sliders[name] = gui.add_slider(f"{name} [{unit}]", min=lo, max=hi, step=0.05,
                                                    initial_value=float(value))
            stop = gui.add_button("Stop (0)")
            reset = gui.add_button("Reset robot (R)")
        with gui.add_folder("Scripted", order=-1.8):
            names = list(self.trajectories)
            self.traj_dropdown = gui.add_dropdown("trajectory", options=names, initial_value=names[0])
            play = gui.add_button("Play trajectory")
            stop_traj = gui.add_button("Stop trajectory")
            poses = gui.add_button_group("extreme pose", options=[str(k) for k in range(1, 6)])
            center = gui.add_button("Center camera on robot")
        with gui.add_folder("Keys", order=-1.7, expand_by_default=False):
            gui.add_markdown(key_map_markdown())

        for name, handle in self.sliders.items():
            def _make(n: str):
                def _on_slider(event) -> None:
                    if event.client_id is not None:
                        self.teleop.set_component(n, float(event.target.value), source="slider")
                return _on_slider
            handle.on_update(_make(name))
        home.on_click(lambda _e: self.teleop.press("H"))
        stop.on_click(lambda _e: self.teleop.press("0"))
        reset.on_click(lambda _e: self.request_reset())
        play.on_click(lambda _e: self.request_trajectory(self.traj_dropdown.value))
        stop_traj.on_click(lambda _e: self.stop_trajectory())
        center.on_click(lambda _e: self._center_camera())

        @poses.on_click
        def _on_pose(event) -> None:
            from duetwarp.evaluation.scenarios import EXTREME_POSES

            self.stop_trajectory()
            self.teleop.set(ee=EXTREME_POSES[int(event.target.value) - 1], source=f"extreme pose {event.target.value}",
                            clip=False)

    def _bind_keys(self) -> None:
        """One viser hotkey command per KEY_MAP entry (also listed in the command palette, Ctrl/Cmd+K)."""
        self.key_commands = []
        for b in KEY_MAP:
            cmd = self.server.gui.add_command(f"{b.key}: {b.label}", hotkey=b.key)

            def _make(key: str):
                def _on_key(_event) -> None:
                    if key == "R":
                        self.request_reset()
                    else:
                        self.stop_trajectory()
                        self.teleop.press(key)
                return _on_key
            cmd.on_trigger(_make(b.key))
            self.key_commands.append(cmd)

    def _center_camera(self) -> None:
        """Camera 1.9 m to the robot's left and slightly ahead, looking at the base (Newton's camera request, so
        clients that connect later get it too)."""
        from duetwarp.tables.obs_layout import BASE_COL
        from duetwarp.playback.record import CAMERA_AIM, CAMERA_OFFSET, _yaw_matrix

        base = self.env.base_state.numpy()[0]
        pos = base[[BASE_COL["x"], BASE_COL["y"], BASE_COL["z"]]].astype(np.float64)
        R = _yaw_matrix(np.array([float(base[BASE_COL["yaw"]])]))[0]
        eye = pos + R @ (np.asarray(CAMERA_OFFSET) + np.array([0.4, 0.0, 0.35]))
        aim = pos + R @ np.asarray(CAMERA_AIM)
        # newton 1.8 ViewerViser: the cached request is what set_camera() also ends in, with a look-at point here
        self.viewer._set_camera_request(eye, aim, np.array([0.0, 0.0, 1.0]))

    # ---------------------------------------------------------------- requests (any thread)
    def request_reset(self) -> None:
        """Reset the robot at the next step: new initial state, zero velocity, home pose, trajectory stopped."""
        with self._lock:
            self._reset_requested = True

    def request_trajectory(self, name: str) -> None:
        """Start trajectory `name` (self.trajectories) at the next step, from its t = 0."""
        if name not in self.trajectories:
            raise KeyError(f"unknown trajectory {name!r}; have: {', '.join(self.trajectories)}")
        with self._lock:
            self._play_requested = name

    def stop_trajectory(self) -> None:
        """Stop a playing trajectory (its last command stays)."""
        with self._lock:
            self._stop_trajectory = True

    # ---------------------------------------------------------------- the loop
    def _apply_commands(self, force: bool = False) -> None:
        """Write the teleop command into the env when it changed (freezes the env's own resampling)."""
        ee, vel, version, _ = self.teleop.snapshot()
        if force or version != self._applied_version:
            self.env.set_commands(velocity=vel[None], ee_lpy_rpy=ee[None], freeze=True)
            self._applied_version = version

    def _handle_requests(self) -> None:
        """Reset / trajectory start and stop requested by the GUI, then the trajectory's command of this step."""
        with self._lock:
            reset, self._reset_requested = self._reset_requested, False
            play, self._play_requested = self._play_requested, None
            stop, self._stop_trajectory = self._stop_trajectory, False
        if reset:
            self.env.reset_all()
            self._traj = None
            self.teleop.set(ee=self.teleop.home, vel=np.zeros(3), source="reset")
            self._apply_commands(force=True)
        if stop:
            self._traj = None
        if play is not None:
            self._traj = (play, self.trajectories[play], self.sim_time)
        if self._traj is not None:
            name, tr, t0 = self._traj
            t = self.sim_time - t0
            ee, vel = tr.at(t)
            self.teleop.set(ee=ee, vel=vel, source=f"trajectory {name} t={t:.1f} s", clip=False)
            if t > tr.duration:
                self._traj = None

    def step_once(self) -> None:
        """One policy step: requests, commands, policy, env step, scene update (read-outs at READOUT_HZ)."""
        import warp as wp

        with wp.ScopedDevice(self.env.device):
            self._handle_requests()
            self._apply_commands()
            if self.viewer.should_step():
                self.policy(self.views)
                self.env.step()
                self.sim_time += self.dt
                self.steps += 1
                if float(self.env.dones.numpy()[0]) > 0:
                    self.falls += 1
            self._render()

    def _render(self) -> None:
        """Robot shapes, command frame, gizmo (unless being dragged), achieved EE; read-outs and sliders at
        READOUT_HZ."""
        from duetwarp.tables.obs_layout import BASE_COL, EE_COL
        from duetwarp.playback.record import ee_target_world

        env = self.env
        base = env.base_state.numpy()[0].astype(np.float64)
        ee_row = env.ee_state.numpy()[0].astype(np.float64)
        xy, yaw = base[[BASE_COL["x"], BASE_COL["y"]]], float(base[BASE_COL["yaw"]])
        ee_cmd, vel_cmd, version, source = self.teleop.snapshot()
        v = self.viewer
        v.begin_frame(self.sim_time)
        v.log_state(env.sim.state_0)
        pos, wxyz = command_frame(xy, yaw)
        self.frame_node.position, self.frame_node.wxyz = pos, wxyz
        if not self._dragging and version != self._synced_version:
            lp, lq = command_to_local(ee_cmd)
            self.gizmo.position, self.gizmo.wxyz = lp, lq
        self.ee_node.position = ee_target_world(xy[None], np.array([yaw]),
                                                ee_row[None, [EE_COL["l"], EE_COL["p"], EE_COL["y"]]])[0]
        v.end_frame()
        now = time.perf_counter()
        if now - getattr(self, "_last_readout", 0.0) >= 1.0 / READOUT_HZ:
            self._last_readout = now
            self._update_readout(base, ee_row, ee_cmd, vel_cmd, source)
            if not self._dragging and version != self._synced_version:
                for name, value in zip(EE_KEYS + VEL_KEYS, np.concatenate([ee_cmd, vel_cmd])):
                    s = self.sliders[name]
                    val = float(np.clip(value, s.min, s.max))
                    if abs(s.value - val) > 1e-9:
                        s.value = val
                self._synced_version = version

    def _update_readout(self, base: np.ndarray, ee_row: np.ndarray, ee_cmd: np.ndarray, vel_cmd: np.ndarray,
                        source: str) -> None:
        """Refresh the read-out panel (and self.last_readout)."""
        from duetwarp.tables.obs_layout import BASE_COL

        err = tracking_errors(ee_row, ee_cmd)
        guid = self.env.commands.numpy()[0, 3:5].astype(np.float64)
        now = time.perf_counter()
        self._rate_window = [(t, s) for t, s in self._rate_window if now - t <= 2.0] + [(now, self.steps)]
        (t0, s0), (t1, s1) = self._rate_window[0], self._rate_window[-1]
        rate = (s1 - s0) / (t1 - t0) if t1 > t0 else float("nan")
        r = {"t": self.sim_time, "D": err["D"], "theta": err["theta"], "zeta": err["zeta"],
             "base_pitch": float(base[BASE_COL["pitch"]]), "base_height": float(base[BASE_COL["z"]]),
             "guidance_pitch": float(guid[0]), "guidance_roll": float(guid[1]), "rate": rate,
             "busy_ms": self._busy_ms, "falls": float(self.falls)}
        self.last_readout = r
        outside = [n for n, val in zip(EE_KEYS + VEL_KEYS, np.concatenate([ee_cmd, vel_cmd]))
                   if not in_training_range(n, val)]
        lines = [
            f"t = {r['t']:.2f} s, rate = {rate:.1f} steps/s ({rate * self.dt:.2f}x real time), "
            f"busy = {r['busy_ms']:.2f} ms/step",
            f"D = {r['D']:.4f} m",
            f"theta = {math.degrees(r['theta']):.1f} deg, zeta = {math.degrees(r['zeta']):.1f} deg",
            f"base pitch = {r['base_pitch']:+.3f} rad, height = {r['base_height']:.3f} m",
            f"guidance: pitch = {r['guidance_pitch']:+.3f} rad, roll = {r['guidance_roll']:+.3f} rad",
            ("command: l = {:.3f} m, p = {:+.2f}, y = {:+.2f}, roll = {:+.2f}, pitch = {:+.2f}, "
             "yaw = {:+.2f} rad").format(*ee_cmd),
            "velocity: vx = {:+.2f} m/s, vy = {:+.2f} m/s, wz = {:+.2f} rad/s".format(*vel_cmd),
            f"source: {source}; falls: {self.falls}",
        ]
        if outside:
            lines.append(f"outside the training ranges: {', '.join(outside)}")
        self.readout.content = "  \n".join(lines)

    def run(self, duration: float | None = None, stop: threading.Event | None = None) -> RunStats:
        """Step until `duration` seconds are simulated, `stop` is set or Ctrl-C (KeyboardInterrupt ends the loop);
        paced to real time when self.realtime."""
        start = time.perf_counter()
        busy = 0.0
        steps0, falls0, sim0 = self.steps, self.falls, self.sim_time
        next_t = start
        try:
            while duration is None or self.sim_time - sim0 < duration - 1e-9:
                if stop is not None and stop.is_set():
                    break
                t0 = time.perf_counter()
                self.step_once()
                t1 = time.perf_counter()
                busy += t1 - t0
                n = self.steps - steps0
                if n:
                    self._busy_ms = 1e3 * busy / n
                if self.realtime:
                    next_t += self.dt
                    if next_t < t1 - 0.25:  # too far behind (slow machine, a pause): do not catch up in a burst
                        next_t = t1
                    if next_t > t1:
                        time.sleep(next_t - t1)
        except KeyboardInterrupt:
            pass
        return RunStats(self.steps - steps0, self.sim_time - sim0, time.perf_counter() - start, busy,
                        self.falls - falls0)

    def close(self) -> None:
        """Stop the server."""
        self.viewer.close()


# ------------------------------------------------------------------------------------------ HTML export
@dataclass
class HtmlResult:
    """What export_html wrote."""

    path: Path
    """The HTML file."""
    frames: int
    """Recorded frames."""
    duration: float
    """Simulated time [s]."""
    size: int
    """File size [bytes]."""
    D_mean: float
    """Mean EE position error D over the recorded frames [m]."""
    warnings: list[str] = field(default_factory=list)
    """Notes (commands outside the training ranges)."""


def export_html(checkpoint: str | Path, trajectory: Trajectory, out: str | Path, *, robot: str | None = None,
                device: str | None = None, fps: float = 25.0, seed: int = 0, duration: float | None = None,
                progress: Callable[[str], None] | None = None) -> HtmlResult:
    """Play the trajectory with the checkpoint's policy on one env and write the rollout as a self-contained HTML
    file (viser's serializer, fps frames per second of simulated time; module doc)."""
    require_viser()
    import torch
    import warp as wp
    from newton.viewer import ViewerViser

    from duetwarp.simulation.env import DuetEnv
    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.simulation.env_config import evaluation_env_config
    from duetwarp.tables.obs_layout import BASE_COL, EE_COL
    from duetwarp.learning.policy_io import PolicyAdapter
    from duetwarp.playback.record import ee_target_world
    from duetwarp.simulation.physics import resolve_device
    from duetwarp.playback.video import frame_stride

    ck = load_checkpoint(checkpoint)
    robot = robot or ck["robot"]
    dev = resolve_device(device)
    end = trajectory.duration if duration is None else float(duration)
    if not end > 0:
        raise ValueError(f"nothing to record: the trajectory lasts {trajectory.duration:g} s; pass a duration > 0")
    cfg = evaluation_env_config(env_config_from_checkpoint(ck, source=checkpoint), seed=seed,
                                episode_length_s=end + 10.0)
    env = DuetEnv(robot, 1, device=dev, cfg=cfg, stage=2)
    policy = PolicyAdapter(ck, torch.device(dev), env.spec.name)
    views = env.torch()
    dt = env.dt
    stride = frame_stride(fps, dt)
    steps = max(1, int(round(end / dt)))
    viewer = ViewerViser(host="127.0.0.1", port=0, verbose=False, label=f"duetwarp: {robot}")
    out = Path(out)
    try:
        with wp.ScopedDevice(env.device):
            viewer.set_model(env.sim.model)
            scene = viewer.server.scene
            target = scene.add_frame("/duet/target", axes_length=0.12, axes_radius=0.006)
            scene.add_icosphere("/duet/target/marker", radius=0.025, color=(220, 30, 30))
            ee_node = scene.add_icosphere("/duet/ee", radius=0.02, color=(40, 200, 60))
            base = env.base_state.numpy()[0]
            viewer._set_camera_request(np.array([base[0] + 1.2, base[1] + 2.2, 1.2]),
                                       np.array([base[0] + 0.25, base[1], 0.35]), np.array([0.0, 0.0, 1.0]))
            serializer = viewer.server.get_scene_serializer()
            d_sum, frames = 0.0, 0
            for k in range(steps + 1):
                ee, vel = trajectory.at(k * dt)
                env.set_commands(velocity=vel[None], ee_lpy_rpy=ee[None], freeze=True)
                if k % stride == 0:
                    b = env.base_state.numpy()[0].astype(np.float64)
                    row = env.ee_state.numpy()[0].astype(np.float64)
                    xy, yaw = b[[BASE_COL["x"], BASE_COL["y"]]], float(b[BASE_COL["yaw"]])
                    fpos, fq = command_frame(xy, yaw)
                    lp, lq = command_to_local(ee)
                    from scipy.spatial.transform import Rotation

                    rf = Rotation.from_quat(_wxyz_to_xyzw(fq))
                    viewer.begin_frame(k * dt)
                    viewer.log_state(env.sim.state_0)
                    target.position = fpos + rf.apply(lp)
                    target.wxyz = _xyzw_to_wxyz((rf * Rotation.from_quat(_wxyz_to_xyzw(lq))).as_quat())
                    ee_node.position = ee_target_world(xy[None], np.array([yaw]),
                                                       row[None, [EE_COL["l"], EE_COL["p"], EE_COL["y"]]])[0]
                    viewer.end_frame()
                    serializer.insert_sleep(stride * dt)
                    d_sum += tracking_errors(row, ee)["D"]
                    frames += 1
                if k == steps:
                    break
                policy(views)
                env.step()
                if progress and (k + 1) % 500 == 0:
                    progress(f"step {k + 1}/{steps}")
            html = serializer.as_html()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html)
    finally:
        viewer.close()
    return HtmlResult(out, frames, steps * dt, out.stat().st_size, d_sum / max(frames, 1),
                      trajectory.outside_training())


# ------------------------------------------------------------------------------------------ play.py entry
def viewer_main(args: Any, trajectory: Trajectory | None) -> int:
    """play.py --viewer viser: start the viewer, print its URL, run until Ctrl-C (or --duration), print the rate."""
    from duetwarp.cli import print_error

    try:
        require_viser()
    except RuntimeError as exc:
        return print_error(exc)
    trajs = [] if trajectory is None else [(Path(trajectory.source).stem or "trajectory", trajectory)]
    print(f"building the viewer ({args.robot or 'checkpoint robot'}, 1 env) ...", file=sys.stderr)
    lv = LiveViewer(args.checkpoint, robot=args.robot, device=args.device,
                    host=args.host, port=args.port, trajectories=trajs, seed=args.seed, verbose=args.verbose)
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"warning: the viewer listens on {args.host}: anyone who reaches port {lv.port} there can drive the "
              "robot", file=sys.stderr)
    if lv.port != args.port:
        print(f"note: port {args.port} was taken; the viewer is on port {lv.port}", file=sys.stderr)
    print(f"viewer: open {lv.url} in a browser (Ctrl-C to stop)", flush=True)
    if trajectory is not None:
        lv.request_trajectory(trajs[0][0])
    try:
        stats = lv.run(duration=args.duration)
    finally:
        lv.close()
    print(stats.summary(lv.dt))
    return 0


__all__ = ["KEY_MAP", "KeyBinding", "Teleop", "LiveViewer", "RunStats", "HtmlResult", "export_html", "viewer_main",
           "command_frame", "command_to_local", "local_to_command", "tracking_errors", "command_range",
           "key_map_markdown", "require_viser", "DEFAULT_HOST", "DEFAULT_PORT", "VIEWER_AUTO_DEVICE"]
