"""benchmarks/scaling.py: the scaling/parity arithmetic on hand-made rows, and the CLI end to end (CPU, gloo)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("scaling", REPO / "benchmarks" / "scaling.py")
scaling = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scaling)


def _rows(rates: list[float], rewards: list[float]) -> list[dict]:
    """Metrics rows as the runner logs them (only the fields the analysis reads)."""
    return [{"iteration": i + 1, "env_steps_per_s": r, "collect_s": 0.1, "learn_s": 0.2, "loco_reward": w}
            for i, (r, w) in enumerate(zip(rates, rewards))]


def test_scaling_summary_hand_computed() -> None:
    """Efficiency = multi / (G x single) after the warm-up rows; final-window means and mean |gap| of the curves."""
    single = _rows([1.0, 100.0, 100.0], [0.0, 0.1, 0.2])
    multi = _rows([5.0, 180.0, 180.0], [0.0, 0.2, 0.4])
    big = _rows([2.0, 150.0, 150.0], [0.0, 0.1, 0.3])
    s = scaling.scaling_summary(single, multi, big, gpus=2, skip=1, window=2)
    assert s["single"]["env_steps_per_s"] == pytest.approx(100.0)
    assert s["multi"]["env_steps_per_s"] == pytest.approx(180.0)
    assert s["scaling_efficiency"] == pytest.approx(0.9)
    par = s["parity_multi_vs_big"]["loco_reward"]
    assert par["final_a"] == pytest.approx(0.3) and par["final_b"] == pytest.approx(0.2)
    assert par["mean_abs_gap"] == pytest.approx((0.0 + 0.1 + 0.1) / 3)
    assert "arm_reward" not in s["parity_multi_vs_big"]  # absent from the rows -> not reported


def test_scaling_cli_on_cpu_with_gloo(tmp_path: Path) -> None:
    """Three real runs (1 process, 2 gloo ranks, 1 process with the total batch) and a consistent report."""
    out = tmp_path / "scal"
    rc = scaling.main(["--gpus", "2", "--num-envs", "8", "--iterations", "2", "--skip", "1", "--device", "cpu",
                       "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "scaling.json").read_text())
    multi_cfg = json.loads((out / "multi" / "config.json").read_text())
    big_cfg = json.loads((out / "big" / "config.json").read_text())
    assert multi_cfg["world_size"] == 2 and multi_cfg["train"]["num_envs"] == 8
    assert big_cfg["world_size"] == 1 and big_cfg["train"]["num_envs"] == 16
    rows = {k: scaling.read_metrics(out / k) for k in ("single", "multi", "big")}
    assert all(len(v) == 2 for v in rows.values())
    expect = rows["multi"][1]["env_steps_per_s"] / (2 * rows["single"][1]["env_steps_per_s"])
    assert res["scaling_efficiency"] == pytest.approx(expect)
    assert (out / "scaling.png").is_file()


def test_scaling_cli_rejects_one_gpu(capsys: pytest.CaptureFixture) -> None:
    """--gpus 1 is not a scaling run: argparse error, exit code 2."""
    with pytest.raises(SystemExit) as e:
        scaling.main(["--gpus", "1"])
    assert e.value.code == 2
    assert "--gpus must be >= 2" in capsys.readouterr().err
