"""Training videos (``TrainConfig.video_every``, off by default): a short MP4 of the current policies at checkpoint
saves, written to ``<run dir>/videos/iter_<iteration:06d>.mp4``.

A video is due at the first checkpoint save at or after every ``video_every`` iterations (a save of iteration i
after one of iteration j writes one when i // video_every > j // video_every; the first save of an invocation counts
from the iteration it started at); saves on Ctrl-C / SIGTERM write none. Rank 0 rolls the policies of the lean
checkpoint payload out deterministically (``PolicyAdapter``: the actors' mean actions) on its own 1-env evaluation
env on the training device: the run's env config under ``EVALUATION_PROTOCOL``, seed ``VIDEO_SEED``, the run's
stage. That env is built at the first video and every video starts from its same initial state, so the videos of a
run show successive policies on the same commands while the episode lasts. Frames come from
:mod:`duetwarp.playback.video` (``FrameRenderer``, ``CapturingPolicy``, ``VideoWriter``) at ``DEFAULT_FPS``, each
labelled with its iteration; the file is written under a temp name in the same folder and renamed when complete.

Training does not change: the training env is not touched and the host RNG states (torch CPU and CUDA, numpy,
Python), which building the video's policy draws from, are restored afterwards (tests/test_train_videos.py).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

VIDEO_SEED: int = 0
"""Env seed of the training videos' evaluation env (its initial state and command draws)."""
VIDEO_FOLDER: str = "videos"
"""Folder of the training videos inside the run dir."""


def video_path(run_dir: str | os.PathLike, iteration: int) -> Path:
    """Where the training video of an iteration goes: <run dir>/videos/iter_<iteration:06d>.mp4."""
    return Path(run_dir) / VIDEO_FOLDER / f"iter_{int(iteration):06d}.mp4"


def video_due(iteration: int, previous: int, every: int) -> bool:
    """Whether a checkpoint save at iteration, after the last one at (or the start of the invocation at) previous,
    writes a training video every `every` iterations (0: never)."""
    return every > 0 and iteration // every > previous // every


class TrainingVideos:
    """The training videos of one run (rank 0): the due rule, the evaluation env and renderer, the writes."""

    def __init__(self, *, every: int, seconds: float, size: str, start_iteration: int = 0,
                 quiet: bool = False) -> None:
        """Videos every `every` iterations of `seconds` [s] at size 'WxH' [px] (into the runner's run dir);
        VideoError (one line, with the install command) when the viewer extra (imageio, imageio-ffmpeg) is missing."""
        from duetwarp.playback import video as V

        V.require_imageio()  # fail before the env is built
        self.every, self.quiet = int(every), quiet
        self.size = V.parse_size(size)
        self.fps = V.DEFAULT_FPS
        self.frames = max(1, int(round(float(seconds) * self.fps)))
        self.previous = int(start_iteration)
        """Iteration of the last checkpoint save (or the invocation's start) the due rule counts from."""
        self._env: Any = None
        self._renderer: Any = None
        self._start: dict[str, Any] | None = None

    def at_save(self, runner: Any) -> Path | None:
        """After the runner's checkpoint save of runner.iteration: write the video if one is due (a failure is one
        warning line on stderr; training goes on); returns its path or None."""
        iteration = int(runner.iteration)
        due = video_due(iteration, self.previous, self.every)
        self.previous = iteration
        if not due:
            return None
        try:
            path = self.write(runner)
        except Exception as exc:  # noqa: BLE001  (a video never stops a training run; its checkpoint is written)
            print(f"warning: training video of iteration {iteration} failed ({type(exc).__name__}: "
                  f"{' '.join(str(exc).split())}); training goes on", file=sys.stderr)
            return None
        if not self.quiet:
            print(f"video: {path} ({self.frames} frames)", flush=True)
        return path

    def write(self, runner: Any) -> Path:
        """Roll the runner's current policies out on the evaluation env and write video_path(run dir, iteration);
        host RNG states restored, the training env untouched."""
        from duetwarp.learning.host_rng import host_rng_states, restore_host_rng

        rng = host_rng_states()
        try:
            return self._write(runner)
        finally:
            restore_host_rng(rng)

    def _evaluation_env(self, runner: Any) -> Any:
        """The 1-env evaluation env (built once, on the training device), reset to its initial state and put at
        the runner's stage."""
        from duetwarp.playback.video import FrameRenderer
        from duetwarp.simulation.env import DuetEnv
        from duetwarp.simulation.env_config import evaluation_env_config

        if self._env is None:
            length = max(20.0, self.frames / self.fps + 1.0)
            cfg = evaluation_env_config(runner.env_cfg, seed=VIDEO_SEED, episode_length_s=length)
            self._env = DuetEnv(runner.cfg.robot, 1, device=runner.device, cfg=cfg, stage=2)
            self._start = self._env.get_state()
            self._renderer = FrameRenderer(self._env, self.size)
        env = self._env
        env.set_state(self._start)
        if runner.stage != env.stage:
            env.set_stage(runner.stage)
        self._renderer.reset_follow()
        return env

    def _write(self, runner: Any) -> Path:
        """The rollout and the atomic write (temp file in the videos folder, fsync, rename)."""
        import torch
        import warp as wp

        from duetwarp.learning.policy_io import PolicyAdapter
        from duetwarp.playback.video import CapturingPolicy, VideoWriter, frame_stride

        path = video_path(runner.run_dir, runner.iteration)
        path.parent.mkdir(parents=True, exist_ok=True)
        for stale in path.parent.glob(".iter_*.tmp*.mp4"):  # of a killed run (one trainer per run dir: RunLock)
            stale.unlink(missing_ok=True)
        env = self._evaluation_env(runner)
        stride = frame_stride(self.fps, env.dt)
        tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.mp4")
        try:
            writer = VideoWriter(tmp, self.fps, self.size)
            try:
                policy = CapturingPolicy(PolicyAdapter(runner.lean_payload(), torch.device(str(env.device)),
                                                       env.spec.name), self._renderer, writer, stride, env.dt,
                                         label=f"iteration {runner.iteration}")
                views = env.torch()
                with wp.ScopedDevice(env.device):
                    for _ in range(self.frames * stride):
                        policy(views)
                        env.step()
            finally:
                writer.close()
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path


__all__ = ["VIDEO_SEED", "VIDEO_FOLDER", "TrainingVideos", "video_due", "video_path"]
