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

import duetwarp.learning.runner as R
from cli_harness import run_main, script
from duetwarp.checkpoint import load_checkpoint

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


# -------------------------------------------------------------------------------------- 2. learner settings, divergence
@pytest.mark.parametrize("args,needle", [
    (["--lr", "inf"], "--lr"), (["--lr", "nan"], "--lr"), (["--lr", "0"], "--lr"), (["--lr", "-1e-3"], "--lr"),
    (["--gamma", "0"], "--gamma"), (["--gamma", "1.01"], "--gamma"), (["--gamma", "nan"], "--gamma"),
    (["--lam", "-0.1"], "--lam"), (["--lam", "1.5"], "--lam"), (["--lam", "nan"], "--lam"),
    (["--clip", "0"], "--clip"), (["--clip", "inf"], "--clip"), (["--clip", "nan"], "--clip"),
    (["--hidden", "0"], "--hidden"), (["--hidden", "64", "-1"], "--hidden"),
    (["--variant", "unified", "--unified-hidden", "0"], "--unified-hidden"),
    (["--desired-kl", "0"], "--desired-kl"), (["--desired-kl", "nan"], "--desired-kl"),
    (["--max-grad-norm", "0"], "--max-grad-norm"), (["--max-grad-norm", "inf"], "--max-grad-norm"),
    (["--entropy-coef", "inf"], "--entropy-coef"), (["--entropy-coef", "nan"], "--entropy-coef"),
    (["--arm-entropy-coef", "inf"], "--arm-entropy-coef"),
])
def test_bad_learner_settings_are_one_line_errors_before_the_env(args: list[str], needle: str, tmp_path: Path,
                                                                 monkeypatch, capsys) -> None:
    """Non-finite or out-of-range PPO / network settings: one error line naming the flag, exit code 2, no env."""
    monkeypatch.setattr(R, "DuetEnv", NoEnv)
    rc, lines, err = run_main(TRAIN.main, TINY + ["--run-dir", str(tmp_path / "run"), *args], capsys)
    assert rc == 2, err[-2000:]
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "run").exists()


def test_boundary_learner_settings_are_accepted() -> None:
    """gamma 1 and lambda 0 or 1 are valid settings (no discount; one-step or Monte-Carlo advantages)."""
    from duetwarp.config import TrainConfig

    for kw in ({"gamma": 1.0}, {"lam": 0.0}, {"lam": 1.0}, {"entropy_coef": 0.0}):
        TrainConfig.from_settings(**kw).validate()


def _poison_update(monkeypatch, at_call: int, what: str = "param") -> None:
    """Make the at_call-th PPO.update (counted over all learners) end with a NaN: in the learner's first
    parameter (what="param") or in its returned surrogate loss (what="loss")."""
    from duetwarp.ppo import algorithm as A

    orig, calls = A.PPO.update, {"n": 0}

    def update(self) -> dict[str, float]:
        """PPO.update, then the NaN at the chosen call."""
        stats = orig(self)
        calls["n"] += 1
        if calls["n"] == at_call:
            if what == "param":
                with torch.no_grad():
                    next(self.actor_critic.parameters()).view(-1)[0] = float("nan")
            else:
                stats["surrogate"] = float("nan")
        return stats

    monkeypatch.setattr(A.PPO, "update", update)


def _all_finite(ck: dict) -> bool:
    """Whether every floating tensor of a checkpoint's policies (weights, optimizer moments, ...) is finite."""
    def walk(x) -> bool:
        if isinstance(x, torch.Tensor):
            return not x.is_floating_point() or bool(torch.isfinite(x).all())
        if isinstance(x, dict):
            return all(walk(v) for v in x.values())
        if isinstance(x, (list, tuple)):
            return all(walk(v) for v in x)
        return True
    return walk(ck["policies"])


@pytest.mark.parametrize("variant,at_call,what,iteration,learner", [
    ("roboduet", 3, "param", 2, "arm"),  # iteration 1: loco (call 1); iteration 2: loco (2), arm (3)
    ("roboduet", 2, "loss", 2, "loco"),
    ("unified", 2, "param", 2, "unified"),
])
def test_a_diverged_update_stops_with_one_line_and_keeps_the_last_finite_checkpoint(
        variant: str, at_call: int, what: str, iteration: int, learner: str, tmp_path: Path, monkeypatch,
        capsys) -> None:
    """A NaN in a learner's parameters or losses after an update: training stops at once with one error line
    naming the iteration and the learner, a non-zero exit code, the previous checkpoint stays latest.pt and no
    checkpoint of the diverged state is written."""
    _poison_update(monkeypatch, at_call, what)
    run = tmp_path / "run"
    rc, lines, err = run_main(TRAIN.main, TINY + ["--run-dir", str(run), "--variant", variant, "--stage1-iterations",
                                                  "1", "--stage2-iterations", "3", "--save-interval", "1"], capsys)
    assert rc == 1, err[-2000:]
    assert len(lines) == 1 and f"iteration {iteration}" in lines[0] and f"the {learner} learner" in lines[0], lines
    assert _models(run) == [f"model_{i:06d}.pt" for i in range(1, iteration)]
    for name in ("latest.pt", "lean.pt"):
        ck = load_checkpoint(run / "checkpoints" / name)
        assert ck["iteration"] == iteration - 1 and _all_finite(ck)
    assert _metrics_iterations(run) == list(range(1, iteration))


def test_save_refuses_non_finite_parameters(tmp_path: Path) -> None:
    """Runner.save (periodic, final, Ctrl-C) never writes a checkpoint with a NaN in it."""
    from duetwarp.config import TrainConfig

    r = R.Runner(TrainConfig.from_settings(num_envs=4, steps_per_env=4, mini_batches=2, epochs=1, device="cpu",
                                           tensorboard=False, run_dir=str(tmp_path / "run"), stage1_iterations=1,
                                           stage2_iterations=0), quiet=True)
    r.iterate()
    with torch.no_grad():
        next(r.alg.loco.actor_critic.parameters()).view(-1)[0] = float("inf")
    with pytest.raises(R.DivergenceError, match="loco"):
        r.save()
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_a_real_divergence_exits_non_zero_without_a_checkpoint(tmp_path: Path, capsys) -> None:
    """--lr 1e30 (finite, so accepted) blows the first update up: one error line, exit code 1, no NaN checkpoint."""
    run = tmp_path / "run"
    rc, lines, err = run_main(TRAIN.main, TINY + ["--run-dir", str(run), "--lr", "1e30", "--stage1-iterations", "3",
                                                  "--stage2-iterations", "0", "--save-interval", "1"], capsys)
    assert rc == 1, err[-2000:]
    assert len(lines) == 1 and "diverged at iteration 1" in lines[0] and "loco learner" in lines[0], lines
    assert not (run / "checkpoints").exists()


# ------------------------------------------------------------------------------------------ 3. one trainer per run dir
_HOLD_LOCK = r"""
import sys, time
from duetwarp.learning.resume import RunLock
lock = RunLock.acquire(sys.argv[1])
print("locked", flush=True)
time.sleep(600)
"""


def test_a_second_trainer_on_a_run_dir_is_refused_and_a_killed_ones_lock_does_not_block(tmp_path: Path,
                                                                                        monkeypatch, capsys) -> None:
    """While another process holds the run dir's lock, a resume and a new run into it are one error line naming
    that process's pid, before any env is built; after that process is killed with SIGKILL (its run.lock file
    left behind) a resume runs, and the lock file is gone when it ends. In process: the lock of a running learn()
    refuses a second runner of the same folder."""
    run = tmp_path / "run"
    args = TINY + ["--stage1-iterations", "1", "--stage2-iterations", "1", "--save-interval", "1"]
    assert run_main(TRAIN.main, args + ["--run-dir", str(run), "--max-iterations", "1"], capsys)[0] == 0
    assert not (run / "run.lock").exists(), "the lock was not released at the end"
    latest = str(run / "checkpoints" / "latest.pt")
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(run)], stdout=subprocess.PIPE, text=True,
                              cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    try:
        assert holder.stdout.readline().strip() == "locked"
        with monkeypatch.context() as m:
            m.setattr(R, "DuetEnv", NoEnv)
            for argv in (["--resume", latest, "--max-iterations", "2", "--no-tensorboard"],
                         args + ["--run-dir", str(run), "--overwrite"]):
                rc, lines, err = run_main(TRAIN.main, argv, capsys)
                assert rc == 2, err[-2000:]
                assert len(lines) == 1 and f"pid {holder.pid}" in lines[0] and str(run) in lines[0], lines
        holder.send_signal(9)  # kill -9: no clean-up, the lock file stays
        holder.wait(timeout=60)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
    assert (run / "run.lock").read_text().split()[0] == str(holder.pid)
    rc, _, err = run_main(TRAIN.main, ["--resume", latest, "--max-iterations", "2", "--no-tensorboard"], capsys)
    assert rc == 0, err[-2000:]
    assert load_checkpoint(latest)["iteration"] == 2 and not (run / "run.lock").exists()
    # in process: a runner's learn() holds the lock; another runner of the folder is refused meanwhile
    from duetwarp.config import TrainConfig
    from duetwarp.learning.resume import RunDirBusyError

    cfg = dict(num_envs=4, steps_per_env=4, mini_batches=2, epochs=1, device="cpu", tensorboard=False,
               run_dir=str(tmp_path / "b"), stage1_iterations=2, stage2_iterations=0)
    a = R.Runner(TrainConfig.from_settings(**cfg), quiet=True)
    seen = []
    orig = a.iterate

    def iterate() -> dict:
        """Runner.iterate that first tries to start a second runner of the same run dir."""
        if not seen:
            with pytest.raises(RunDirBusyError, match=f"pid {os.getpid()}"):
                R.Runner(TrainConfig.from_settings(**cfg, overwrite=True), quiet=True)
            seen.append(1)
        return orig()

    a.iterate = iterate
    a.learn()
    assert seen and not (tmp_path / "b" / "run.lock").exists()


# ------------------------------------------------------------------------------------------ 4. --max-iterations
def test_max_iterations_caps_one_invocation_and_every_advice_works(tmp_path: Path, capsys) -> None:
    """--max-iterations stops one invocation (a plain resume trains on to the schedule's end; it is not the run's
    schedule); past the schedule's end it warns that it does not extend it; each 'nothing to train' error gives
    advice that, followed, trains: a --max-iterations above the checkpoint (or none), a larger
    --stage2-iterations at the schedule's end, which then is the run's schedule."""
    run = tmp_path / "run"
    latest = str(run / "checkpoints" / "latest.pt")
    args = TINY + ["--stage1-iterations", "1", "--stage2-iterations", "2", "--save-interval", "1"]
    assert run_main(TRAIN.main, args + ["--run-dir", str(run), "--max-iterations", "2"], capsys)[0] == 0
    assert load_checkpoint(latest)["iteration"] == 2
    # a cap at or below the checkpoint: the advice names a larger cap or none
    rc, lines, _ = run_main(TRAIN.main, ["--resume", latest, "--max-iterations", "2"], capsys)
    assert rc == 2 and len(lines) == 1 and "nothing to train" in lines[0], lines
    assert "--max-iterations above 2" in lines[0] and "leave it out" in lines[0], lines
    rc, _, err = run_main(TRAIN.main, ["--resume", latest], capsys)  # left out: on to the schedule's end
    assert rc == 0, err[-2000:]
    assert load_checkpoint(latest)["iteration"] == 3 and _metrics_iterations(run) == [1, 2, 3]
    # at the schedule's end: the advice is a larger --stage2-iterations (a larger --max-iterations only warns)
    rc, lines, err = run_main(TRAIN.main, ["--resume", latest, "--max-iterations", "9"], capsys)
    assert rc == 2 and len(lines) == 1 and "nothing to train" in lines[0], lines
    assert "--stage2-iterations above 2" in lines[0] and "--max-iterations" not in lines[0], lines
    assert "warning: --max-iterations 9 is past the end of the schedule (iteration 3)" in err
    rc, _, err = run_main(TRAIN.main, ["--resume", latest, "--stage2-iterations", "3"], capsys)
    assert rc == 0, err[-2000:]
    ck = load_checkpoint(latest)
    assert ck["iteration"] == 4 and ck["config"]["stage2_iterations"] == 3 and ck["config"]["max_iterations"] is None
    assert _metrics_iterations(run) == [1, 2, 3, 4]
    rc, lines, _ = run_main(TRAIN.main, ["--resume", latest], capsys)  # the extended schedule is the run's now
    assert rc == 2 and "at iteration 4, the end of its schedule" in lines[0] and "above 3" in lines[0], lines
    # a new run: a cap past the schedule's end warns and trains the schedule
    rc, _, err = run_main(TRAIN.main, args + ["--run-dir", str(tmp_path / "b"), "--max-iterations", "5"], capsys)
    assert rc == 0 and "warning: --max-iterations 5 is past the end of the schedule (iteration 3)" in err
    assert load_checkpoint(tmp_path / "b" / "checkpoints" / "latest.pt")["iteration"] == 3


# ------------------------------------------------------------------------------------------ 5. --keep-checkpoints
def test_keep_checkpoints_prunes_old_model_files_and_never_latest_or_lean(tmp_path: Path, capsys) -> None:
    """--keep-checkpoints 2 leaves the 2 newest model_*.pt (plus latest.pt and lean.pt, of the last iteration);
    the default keeps 5; 0 keeps every one; a negative count is one error line."""
    args = TINY + ["--stage1-iterations", "3", "--stage2-iterations", "4", "--save-interval", "1"]
    for keep, want in (("2", [6, 7]), (None, [3, 4, 5, 6, 7]), ("0", [1, 2, 3, 4, 5, 6, 7])):
        run = tmp_path / f"keep{keep}"
        rc, _, err = run_main(TRAIN.main, args + ["--run-dir", str(run)] + (["--keep-checkpoints", keep] if keep
                                                                              else []), capsys)
        assert rc == 0, err[-2000:]
        assert _models(run) == [f"model_{i:06d}.pt" for i in want], keep
        for name in ("latest.pt", "lean.pt"):
            assert load_checkpoint(run / "checkpoints" / name)["iteration"] == 7
    rc, lines, _ = run_main(TRAIN.main, args + ["--run-dir", str(tmp_path / "bad"), "--keep-checkpoints", "-1"],
                            capsys)
    assert rc == 2 and len(lines) == 1 and "--keep-checkpoints" in lines[0], lines


def test_huge_env_count_is_refused_with_the_figure(capsys) -> None:
    """train.py --num-envs beyond the free memory: one error line with the estimate, before the env is built; the
    estimate itself scales with the env count and the rollout length."""
    import train
    from duetwarp.learning.checks import check_train_memory

    with pytest.raises(ValueError, match=r"--num-envs 1000 needs about 0\.\d GB on cpu"):
        check_train_memory(1000, 24, "cpu", free=10_000_000)
    check_train_memory(10, 24, "cpu", free=10_000_000)  # 10 envs fit in 10 MB
    t0 = time.perf_counter()
    assert train.main(["--device", "cpu", "--num-envs", "100000000", "--max-iterations", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --num-envs 100000000 needs about") and "GB" in err[0]
    assert time.perf_counter() - t0 < 20


def test_a_damaged_checkpoint_is_refused(tmp_path: Path) -> None:
    """A training checkpoint with 4 KB zeroed inside its tensor data loads as damaged (its content hash), both the
    full and the lean one; an intact one loads, and so does an older file without a hash."""
    from duetwarp.checkpoint import CONTENT_HASH_KEY, CheckpointError, load_checkpoint, save_checkpoint

    import train

    run = tmp_path / "run"
    assert train.main(["--device", "cpu", "--num-envs", "4", "--stage1-iterations", "1", "--stage2-iterations", "0",
                       "--steps-per-env", "4", "--run-dir", str(run), "--no-tensorboard"]) == 0
    for name in ("latest.pt", "lean.pt"):
        path = run / "checkpoints" / name
        ck = load_checkpoint(path)
        assert CONTENT_HASH_KEY in ck
        # the on-disk format: readable without any allowlist (no code can run), its kind and env config stored
        raw = torch.load(path, map_location="cpu", weights_only=True)
        assert raw["kind"] == ck["kind"] == ("full" if name == "latest.pt" else "lean")
        assert (raw["env_config"]["actions"]["leg_action_scale"] == 0.25
                and ("env_state" in raw) == (name == "latest.pt"))
        data = bytearray(path.read_bytes())
        # zero 4 KB inside the largest stored tensor record (zip member data, not the archive's metadata)
        import zipfile

        with zipfile.ZipFile(path) as z:
            info = max(z.infolist(), key=lambda i: i.file_size)
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.file_size // 2 - 2048
        data[start:start + 4096] = bytes(4096)
        bad = tmp_path / f"bad_{name}"
        bad.write_bytes(bytes(data))
        with pytest.raises(CheckpointError, match="damaged"):
            load_checkpoint(bad)
        old = {k: v for k, v in ck.items() if k != CONTENT_HASH_KEY}  # a file of older code: no hash, loads
        save_checkpoint(tmp_path / f"old_{name}", old, old["kind"], with_hash=False)
        assert CONTENT_HASH_KEY not in load_checkpoint(tmp_path / f"old_{name}")
