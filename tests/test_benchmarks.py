"""benchmarks/ on the CPU: suite.py measures every requested part with ratios to raw physics; graph_parity_check.py's
TF32 emulation and its CUDA-only path. The lab's scripts are tested in test_lab_device.py and test_lab_analysis.py."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import run_main, script

REPO = Path(__file__).resolve().parents[1]


def test_suite_cpu_parts_and_ratios(tmp_path: Path) -> None:
    """A tiny CPU sweep writes one row per env count with physics, env and the A/B rows, ratios = rate / physics."""
    out = tmp_path / "suite.json"
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "suite.py"), "--num-envs", "4", "--parts",
                        "physics", "env", "--steps", "3", "--env-ab", "--device", "cpu", "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    data = json.loads(out.read_text())
    assert data["meta"]["device"] and data["meta"]["warp"]
    (row,) = data["rows"]
    assert row["num_envs"] == 4
    for key in ("physics", "env", "env_zero_actions", "physics_random_targets", "env_unconditional_reset",
                "env_block256", "physics_random_targets_it10"):
        assert "error" not in row[key], (key, row[key])
        assert row[key]["steps_per_s"] > 0
        assert abs(row[key]["ratio_to_physics"] - row[key]["steps_per_s"] / row["physics"]["steps_per_s"]) < 1e-9
    assert row["physics"]["overflow_worlds"] == 0 and row["env"]["nan_resets"] == 0
    assert set(row["env"]["eager_phase_ms"]) == {"actions", "physics", "contacts", "state_rewards", "masked_reset",
                                                 "commands_obs"}


def _graph_check_module():
    """benchmarks/graph_parity_check.py imported as a module."""
    spec = importlib.util.spec_from_file_location("graph_parity_check", REPO / "benchmarks" / "graph_parity_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tf32_round_matches_the_numpy_reference() -> None:
    """TF32 rounding keeps 10 mantissa bits, rounding to nearest with ties away from zero (hand cases + numpy)."""
    r = _graph_check_module().tf32_round
    cases = torch.tensor([1.0, 1 + 2**-11, 1 + 2**-12, -(1 + 2**-11), 1 + 3 * 2**-11, 0.0, 2.0 - 2**-12])
    want = torch.tensor([1.0, 1 + 2**-10, 1.0, -(1 + 2**-10), 1 + 2 * 2**-10, 0.0, 2.0])
    assert torch.equal(r(cases), want)
    x = np.random.default_rng(0).normal(0.0, 10.0, 10_000).astype(np.float32)
    q = np.exp2(np.floor(np.log2(np.abs(x))) - 10)  # spacing of 11-bit significands at |x|
    ref = np.sign(x) * np.floor(np.abs(x) / q + 0.5) * q
    np.testing.assert_array_equal(r(torch.from_numpy(x)).numpy(), ref.astype(np.float32))


def test_graph_parity_check_cpu_emulation(tmp_path: Path) -> None:
    """--device cpu: the eager FP32 learner is its own reference (drift 0); emulated TF32 changes the updates."""
    out = tmp_path / "check.json"
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "graph_parity_check.py"), "--device", "cpu",
                        "--updates", "2", "--num-envs", "32", "--steps", "8", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(out.read_text())
    for model in ("loco", "arm"):
        runs = res["models"][model]
        assert set(runs) == {"eager", "eager_tf32"}
        assert all(row["max_param_diff"] == 0.0 for row in runs["eager"])
        assert all(row["max_param_diff"] > 0.0 for row in runs["eager_tf32"])
        groups = {"loco": {"std"}, "arm": {"std", "std_tanh"}}[model]
        for rows in runs.values():
            assert all(set(row["std_stats"]) == groups and row["std_stats_err"] < 1e-6 for row in rows)
        # the std moved in the update, so a stale (pre-update) value would show as an error
        assert runs["eager"][0]["std_stats"]["std"] != pytest.approx(1.0 if model == "loco" else 0.1, abs=1e-6)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA message")
def test_graph_parity_check_without_cuda_says_so(capsys) -> None:
    """The torch-only graphed-vs-eager check needs CUDA: one clear line and exit code 2 on a CPU machine."""
    rc, _, err = run_main(script("graph_parity_check", REPO / "benchmarks").main, [], capsys)
    assert rc == 2
    assert err.strip().splitlines() == [
        "error: graph_parity_check needs a CUDA device (or --device cpu for the TF32 emulation)"]
