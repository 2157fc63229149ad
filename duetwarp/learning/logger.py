"""Training log of a run dir: one console line per log interval, one metrics.jsonl row per iteration and the
TensorBoard scalars (rank 0 only; the Runner calls :meth:`TrainLogger.log` after every iteration)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any


def hms(seconds: float) -> str:
    """Duration [s] as H:MM:SS."""
    s = int(max(seconds, 0.0) + 0.5)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def console_line(stats: dict[str, Any], iteration: int, total: int, stage: int,
                 elapsed_s: float | None = None, eta_s: float | None = None) -> str:
    """The console line of one iteration: progress, stage, throughput, rewards, episode length, tracking terms,
    NaN resets, and (given elapsed_s) the elapsed time and the ETA."""
    line = (f"it {iteration:6d}/{total} | stage {stage} | "
            f"{stats['env_steps_per_s']:9.0f} steps/s | collect {stats['collect_s']:.2f}s "
            f"learn {stats['learn_s']:.2f}s | loco r {stats.get('loco_reward', 0):+.4f}")
    if "arm_reward" in stats:
        line += f" arm r {stats['arm_reward']:+.4f}"
    if "episode_length_s" in stats:
        line += f" | ep {stats['episode_length_s']:.1f}s"
    line += f" | v_xy {stats['term/tracking_lin_vel']:.3f}"
    if stage == 2:
        line += f" ee {stats['term/ee_tracking']:.3f}"
    line += f" | nan {int(stats.get('nan_resets', 0))}"
    if elapsed_s is not None:
        line += f" | {hms(elapsed_s)} elapsed, ETA {hms(eta_s or 0.0)}"
    return line


class TrainLogger:
    """Console, metrics.jsonl and TensorBoard output of one training invocation in run_dir."""

    def __init__(self, run_dir: str | Path, *, total_iterations: int, log_interval: int = 1,
                 quiet: bool = False) -> None:
        """Log into run_dir (created by the caller); the console line every log_interval iterations unless quiet."""
        self.run_dir = Path(run_dir)
        self.total_iterations = total_iterations
        self.log_interval = log_interval
        self.quiet = quiet
        self.writer: Any = None
        self._t0: float | None = None
        self._it0 = 0

    def open_tensorboard(self, start_iteration: int) -> None:
        """Open the TensorBoard writer in run_dir/tb (console only if tensorboard is not installed).

        purge_step hides events of iterations re-run after a resume (or of an older run in the same folder)."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            self.writer = None
            return
        self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=start_iteration + 1)

    def start(self, iteration: int) -> None:
        """Start the elapsed-time / ETA clock at this iteration."""
        self._t0, self._it0 = time.perf_counter(), iteration

    def log(self, stats: dict[str, Any], iteration: int, stage: int) -> None:
        """metrics.jsonl row and TensorBoard scalars (numbers of stats), and the console line when it is due."""
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps({k: v for k, v in stats.items() if isinstance(v, (int, float))}) + "\n")
        if self.writer is not None:
            for k, val in stats.items():
                if isinstance(val, (int, float)):
                    self.writer.add_scalar(k if "/" in k else f"train/{k}", val, iteration)
        if self.quiet or not (iteration % self.log_interval == 0 or iteration == 1):
            return
        total = self.total_iterations
        elapsed = eta = None
        if self._t0 is not None and iteration > self._it0:
            elapsed = time.perf_counter() - self._t0
            eta = elapsed / (iteration - self._it0) * max(total - iteration, 0)
        print(console_line(stats, iteration, total, stage, elapsed, eta), flush=True)

    def flush(self) -> None:
        """Flush the TensorBoard writer."""
        if self.writer is not None:
            self.writer.flush()


__all__ = ["TrainLogger", "console_line", "hms"]
