"""benchmarks/ on the CPU: suite.py measures every requested part with ratios to raw physics; CUDA-only scripts say so."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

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


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA message")
def test_graph_parity_check_without_cuda_says_so() -> None:
    """The torch-only graphed-vs-eager check needs CUDA: one clear line and exit code 2 on a CPU machine."""
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "graph_parity_check.py")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["error: graph_parity_check needs a CUDA device"]
