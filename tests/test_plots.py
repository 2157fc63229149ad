"""duetwarp.playback.plots: each plot writes a non-blank PNG from small synthetic inputs (and the real benchmark
JSON)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from duetwarp.playback.plots import PlotError, main, plot_throughput, plot_training, plot_workspace, workspace_points

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "results" / "suite_h100_2026-12-12.json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png(path: Path) -> None:
    """The file is a PNG with more than one colour (not blank)."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    img = Image.open(path).convert("RGB")
    colors = img.getcolors(img.size[0] * img.size[1])
    assert colors is not None and len(colors) > 1, f"{path} is blank"


def _run_dir(tmp_path: Path) -> Path:
    """Synthetic run dir: 40 iterations, stage 2 from iteration 21 (arm reward and ee_tracking from then)."""
    run = tmp_path / "run"
    run.mkdir()
    lines = []
    for i in range(1, 41):
        row = {"iteration": i, "stage": 1 if i <= 20 else 2, "loco_reward": 0.01 * i, "episode_length_s": min(20.0, i),
               "term/tracking_lin_vel": 1 - np.exp(-i / 10), "term/collision": float(np.exp(-i / 5)),
               "env_steps_per_s": 1e5}
        if i > 20:
            row.update({"arm_reward": 0.002 * (i - 20), "term/ee_tracking": 0.03 * (i - 20)})
        lines.append(json.dumps(row))
    (run / "metrics.jsonl").write_text("\n".join(lines[::-1]) + "\n\n")  # unsorted, with a blank line
    return run


def test_training_plot(tmp_path: Path) -> None:
    """Curves from metrics.jsonl: the logged series are drawn, the stage switch is found."""
    out = tmp_path / "training.png"
    res = plot_training(_run_dir(tmp_path), out)
    _check_png(out)
    assert res["stage2_at"] == 21 and res["iterations"] == 40
    assert set(res["series"]) == {"loco_reward", "arm_reward", "episode_length_s", "term/tracking_lin_vel",
                                  "term/ee_tracking", "term/collision"}


def test_training_errors(tmp_path: Path) -> None:
    """A folder without metrics.jsonl, or one without the plotted keys, is a one-line PlotError."""
    with pytest.raises(PlotError, match="no metrics.jsonl"):
        plot_training(tmp_path, tmp_path / "x.png")
    (tmp_path / "metrics.jsonl").write_text(json.dumps({"iteration": 1, "lr": 1e-3}) + "\n")
    with pytest.raises(PlotError, match="none of the plotted keys"):
        plot_training(tmp_path, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def _box_points(rng: np.random.Generator) -> np.ndarray:
    """The 8 corners of a 0.4 x 0.6 x 0.5 m box (volume 0.12 m^3) plus 200 points inside."""
    lo, hi = np.array([0.1, -0.3, -0.2]), np.array([0.5, 0.3, 0.3])
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
    return np.concatenate([corners, rng.uniform(lo, hi, (200, 3))])


def test_workspace_plot_both_layouts(tmp_path: Path) -> None:
    """Point cloud + hull per mode; the hull volume equals the box's; per-mode and top-level layouts."""
    rng = np.random.default_rng(0)
    box = _box_points(rng)
    flat = np.column_stack([rng.uniform(0, 1, 10), rng.uniform(0, 1, 10), np.zeros(10)])  # coplanar: no hull
    top = {"modes": {"still": {}, "move": {}}, "workspace_points": {"still": box.tolist(), "move": flat.tolist()}}
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(top))
    out = tmp_path / "ws.png"
    info = plot_workspace(path, out)
    _check_png(out)
    assert info["still"]["points"] == 208 and info["still"]["volume"] == pytest.approx(0.4 * 0.6 * 0.5, rel=1e-9)
    assert info["move"]["points"] == 10 and info["move"]["volume"] == 0.0
    per_mode = {"modes": {"still": {"workspace_points": box[:8].tolist(), "success": [1.0, 0.0]}}}
    out2 = tmp_path / "ws2.png"
    info = plot_workspace(per_mode, out2)
    _check_png(out2)
    assert info == {"still": {"points": 8, "volume": pytest.approx(0.12, rel=1e-9)}}


def test_workspace_missing_points(tmp_path: Path) -> None:
    """An evaluation JSON without workspace_points says so clearly."""
    with pytest.raises(PlotError, match="no 'workspace_points'"):
        workspace_points({"modes": {"still": {"success": [10.0, 0.0]}}})
    with pytest.raises(PlotError, match=r"must be a list of \[x, y, z\]"):
        workspace_points({"workspace_points": {"still": [[0.0, 1.0]]}})


def test_throughput_plot_real_and_synthetic(tmp_path: Path) -> None:
    """The real benchmark JSON and a synthetic one with a missing part: one line per part present."""
    out = tmp_path / "bench.png"
    series = plot_throughput(BENCH, out)
    _check_png(out)
    bench = json.loads(BENCH.read_text())
    assert list(series) == ["physics", "env", "rollout", "train"]
    want = sorted((r["num_envs"], r["train"]["steps_per_s"]) for r in bench["rows"])
    np.testing.assert_allclose(series["train"][0], [a for a, _ in want])
    np.testing.assert_allclose(series["train"][1], [b for _, b in want])
    synthetic = {"meta": {"device": "cpu"}, "rows": [
        {"num_envs": 64, "physics": {"steps_per_s": 2000.0}, "env": {"steps_per_s": 1500.0}},
        {"num_envs": 16, "physics": {"steps_per_s": 800.0}, "env": {"steps_per_s": 600.0}}]}
    out2 = tmp_path / "bench2.png"
    series = plot_throughput(synthetic, out2)
    _check_png(out2)
    assert list(series) == ["physics", "env"]
    np.testing.assert_allclose(series["physics"][0], [16, 64])
    np.testing.assert_allclose(series["physics"][1], [800.0, 2000.0])
    with pytest.raises(PlotError, match="no 'rows'"):
        plot_throughput({"meta": {}}, tmp_path / "x.png")


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """python -m duetwarp.playback.plots {training|workspace|throughput} ... --out X.png; errors exit 2."""
    run = _run_dir(tmp_path)
    assert main(["training", str(run), "--out", str(tmp_path / "t.png")]) == 0
    _check_png(tmp_path / "t.png")
    assert main(["throughput", str(BENCH), "--out", str(tmp_path / "b.png")]) == 0
    _check_png(tmp_path / "b.png")
    assert main(["workspace", str(BENCH), "--out", str(tmp_path / "w.png")]) == 2
    assert "no 'workspace_points'" in capsys.readouterr().err
    assert main(["workspace", str(tmp_path / "none.json"), "--out", str(tmp_path / "w.png")]) == 2
    assert "evaluation JSON not found" in capsys.readouterr().err
