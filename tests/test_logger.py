"""duetwarp.learning.logger: the console line's fields and one metrics.jsonl row per logged iteration (numbers only)."""

from __future__ import annotations

import json
from pathlib import Path

from duetwarp.learning.logger import TrainLogger, console_line, hms

STATS = {"env_steps_per_s": 12345.6, "collect_s": 0.5, "learn_s": 0.25, "loco_reward": 0.0123, "arm_reward": -0.5,
         "episode_length_s": 9.87, "term/tracking_lin_vel": 0.4567, "term/ee_tracking": 0.1, "nan_resets": 2,
         "iteration": 3, "stage": 2, "note": "not a number"}


def test_console_line() -> None:
    assert hms(3725.4) == "1:02:05"
    assert console_line(STATS, 3, 10, 2, 60.0, 140.0) == (
        "it      3/10 | stage 2 |     12346 steps/s | collect 0.50s learn 0.25s | loco r +0.0123 arm r -0.5000 | "
        "ep 9.9s | v_xy 0.457 ee 0.100 | nan 2 | 0:01:00 elapsed, ETA 0:02:20")
    stage1 = {k: v for k, v in STATS.items() if k not in ("arm_reward", "episode_length_s")}
    assert console_line(stage1, 1, 10, 1) == (
        "it      1/10 | stage 1 |     12346 steps/s | collect 0.50s learn 0.25s | loco r +0.0123 | v_xy 0.457 | nan 2")


def test_metrics_rows_and_log_interval(tmp_path: Path, capsys) -> None:
    log = TrainLogger(tmp_path, total_iterations=10, log_interval=2)
    log.start(0)
    for it in (1, 2, 3):
        log.log(STATS, it, 2)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 3 and rows[0] == {k: v for k, v in STATS.items() if k != "note"}
    printed = capsys.readouterr().out.splitlines()
    assert [line.split("|")[0].split()[1] for line in printed] == ["1/10", "2/10"]  # iteration 1, then every 2nd
    TrainLogger(tmp_path, total_iterations=10, quiet=True).log(STATS, 1, 2)
    assert capsys.readouterr().out == ""
