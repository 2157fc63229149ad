"""Issue 49, a run a user can trust: a new run never destroys an old one in its run dir, learner settings are checked
before the work and a diverged run stops without writing NaN checkpoints, one trainer per run dir, --max-iterations
caps one invocation only, and old model_*.pt files are pruned. Commands run in process through train.py's
main(argv) on the CPU with tiny sizes."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import duetwarp.runner as R
from cli_harness import run_main, script
from duetwarp.runner import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
TINY = ["--device", "cpu", "--num-envs", "4", "--steps-per-env", "4", "--mini-batches", "2", "--epochs", "1",
        "--no-tensorboard"]
"""train.py flags of a tiny CPU run (4 envs x 4 steps per iteration, one epoch, no TensorBoard)."""

TRAIN = script("train")


class NoEnv:
    """Stands in for DuetEnv: building one is a test failure (checks must come before the env)."""

    def __init__(self, *a, **k) -> None:
        """Fail: the env was built although the command should have stopped before."""
        raise AssertionError("the env was built before the input was checked")


def _snapshot(folder: Path) -> dict[str, str]:
    """{relative path: SHA-256} of every file below folder."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _metrics_iterations(run: Path) -> list[int]:
    """Iteration of every metrics.jsonl row, in file order."""
    return [json.loads(ln)["iteration"] for ln in (run / "metrics.jsonl").read_text().splitlines() if ln.strip()]


def _models(run: Path) -> list[str]:
    """Names of the model_*.pt checkpoints of a run dir, sorted."""
    return sorted(p.name for p in (run / "checkpoints").glob("model_*.pt"))


# ------------------------------------------------------------------------------------------ 1. existing run dir
def test_a_new_run_refuses_a_non_empty_run_dir_and_overwrite_starts_clean(tmp_path: Path, monkeypatch,
                                                                         capsys) -> None:
    """A second new run into the run dir of an earlier one is one error line naming the folder, --resume and
    --overwrite, before any env is built, and leaves every file of the old run as it was; --overwrite deletes the
    old run's files first (no old checkpoint, metrics row or config left; other files kept); --resume continues."""
    run = tmp_path / "runs" / "x"
    args = TINY + ["--run-dir", str(run), "--stage1-iterations", "1", "--stage2-iterations", "1",
                   "--save-interval", "1"]
    rc, lines, err = run_main(TRAIN.main, args, capsys)
    assert rc == 0, err[-2000:]
    assert _models(run) == ["model_000001.pt", "model_000002.pt"]
    (run / "notes.txt").write_text("the user's own file")
    before = _snapshot(run)
    with monkeypatch.context() as m:
        m.setattr(R, "DuetEnv", NoEnv)
        for extra in ([], ["--init-from", str(run / "checkpoints" / "lean.pt"), "--stage2-iterations", "3"]):
            rc, lines, err = run_main(TRAIN.main, args + extra, capsys)
            assert rc == 2, err[-2000:]
            assert len(lines) == 1 and str(run) in lines[0] and "--resume" in lines[0] and "--overwrite" in lines[0], \
                lines
        rc, lines, _ = run_main(TRAIN.main, args + ["--overwrite", "--resume", str(run / "checkpoints" / "latest.pt")],
                                capsys)
        assert rc == 2 and len(lines) == 1 and "--overwrite" in lines[0] and "--resume" in lines[0], lines
    assert _snapshot(run) == before, "a refused run changed the old run's files"
    # --overwrite: a new 1-iteration run; nothing of the old 2-iteration run is left beside it
    rc, lines, err = run_main(TRAIN.main, args + ["--overwrite", "--stage2-iterations", "0", "--seed", "3"], capsys)
    assert rc == 0, err[-2000:]
    assert _models(run) == ["model_000001.pt"]
    assert _metrics_iterations(run) == [1]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["train"]["seed"] == 3 and cfg["train"]["stage2_iterations"] == 0 and "resumes" not in cfg
    assert load_checkpoint(run / "checkpoints" / "latest.pt")["config"]["seed"] == 3
    assert (run / "notes.txt").read_text() == "the user's own file"
    # an empty existing folder is a new run's folder; --resume continues a run in its own folder
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run_main(TRAIN.main, TINY + ["--run-dir", str(empty), "--stage1-iterations", "1", "--stage2-iterations",
                                        "0"], capsys)[0] == 0
    rc, _, err = run_main(TRAIN.main, ["--resume", str(run / "checkpoints" / "latest.pt"), "--stage2-iterations", "1",
                                       "--no-tensorboard"], capsys)
    assert rc == 0, err[-2000:]
    assert _metrics_iterations(run) == [1, 2]
