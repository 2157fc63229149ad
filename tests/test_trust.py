"""Issue 18, resume, outputs and messages a user can trust: every command's behaviour as a new user sees it
(CPU, tiny sizes). Commands are called in process through their main(argv) except where the console output of
a fresh process is the point (Warp's start-up messages)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cli_harness import error_lines, script
from duetwarp.deployment import export as E
from duetwarp.playback import plots as PL
from duetwarp.deployment import sim2sim as S
from duetwarp.config import TrainConfig
from duetwarp.playback.play_cli import main as play_main
from duetwarp.evaluation.report import ablation_table_markdown
from duetwarp.learning.runner import Runner, load_checkpoint

REPO = Path(__file__).resolve().parents[1]
TRAJ = REPO / "examples" / "trajectories" / "reach_high.json"
TINY = ["--device", "cpu", "--num-envs", "4", "--steps-per-env", "4", "--mini-batches", "2", "--epochs", "1"]
"""train.py flags of a tiny CPU run (4 envs x 4 steps per iteration, one epoch)."""


TRAIN = script("train")
EVALUATE = script("evaluate")
_error_lines = error_lines


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A pristine 2-iteration run dir (checkpoints at 1 and 2, TensorBoard on) of a 1 + 3 iteration schedule
    stopped by --max-iterations 2; tests copy it before changing it."""
    run = tmp_path_factory.mktemp("tiny") / "runs" / "A"
    rc = TRAIN.main(TINY + ["--run-dir", str(run), "--stage1-iterations", "1", "--stage2-iterations", "3",
                            "--max-iterations", "2", "--save-interval", "1"])
    assert rc == 0
    return run


def _copy_run(tiny_run: Path, tmp_path: Path) -> Path:
    """Copy of the tiny run at tmp_path/runs/A."""
    dst = tmp_path / "runs" / "A"
    shutil.copytree(tiny_run, dst)
    return dst


def _metrics_iterations(run: Path) -> list[int]:
    """Iteration of every metrics.jsonl row, in file order."""
    return [json.loads(ln)["iteration"] for ln in (run / "metrics.jsonl").read_text().splitlines() if ln.strip()]


# ------------------------------------------------------------------------------------------ 1. run dir of a resume
def test_second_resume_continues_in_the_checkpoints_run_dir(tiny_run: Path, tmp_path: Path, monkeypatch) -> None:
    """Two resumes without --run-dir both write into the checkpoint's run dir; config.json keeps the run's config
    and gains one resume record each; checkpoints name their run dir."""
    run = _copy_run(tiny_run, tmp_path)
    monkeypatch.chdir(tmp_path)
    original = json.loads((run / "config.json").read_text())
    latest = "runs/A/checkpoints/latest.pt"
    same = TINY + ["--stage1-iterations", "1", "--stage2-iterations", "3", "--save-interval", "1", "--no-tensorboard"]
    assert TRAIN.main(["--resume", latest, "--max-iterations", "3"] + same) == 0
    assert TRAIN.main(["--resume", latest, "--max-iterations", "4"] + same) == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["A"], "a resume started a new run dir"
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ck["iteration"] == 4 and Path(ck["config"]["run_dir"]).resolve() == run.resolve()
    assert (run / "checkpoints" / "model_000004.pt").is_file()
    assert _metrics_iterations(run) == [1, 2, 3, 4]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["train"] == original["train"] and cfg["env"] == original["env"]
    assert [r["iteration"] for r in cfg["resumes"]] == [2, 3]
    assert [r["train"]["max_iterations"] for r in cfg["resumes"]] == [3, 4]


# ------------------------------------------------------------------------------------------ 2. exact Ctrl-C checkpoint
def _small_cfg(run_dir: Path, **kw) -> TrainConfig:
    """4 envs x 4 steps, 1 + 4 iterations, no periodic checkpoints."""
    return TrainConfig.from_settings(num_envs=4, steps_per_env=4, mini_batches=2, epochs=1, device="cpu",
                                     run_dir=str(run_dir), tensorboard=False, save_interval=10**6,
                                     stage1_iterations=2, stage2_iterations=3, randomize=False, **kw)


def _signal_at_step(runner: Runner, step: int, count: int = 1) -> None:
    """Make the runner's env send itself SIGINT count times right before its step-th env step (1-based)."""
    orig, seen = runner.env.step, {"n": 0}

    def step_fn() -> None:
        """env.step that raises the signal(s) at the chosen call."""
        seen["n"] += 1
        if seen["n"] == step:
            for _ in range(count):
                os.kill(os.getpid(), signal.SIGINT)
        orig()

    runner.env.step = step_fn


def test_interrupt_checkpoint_resumes_exactly(tmp_path: Path) -> None:
    """SIGINT in the middle of iteration 2's rollout: the checkpoint is iteration 2's end, and the resumed
    iterations 3 (stage 2 starts) and 4 equal an uninterrupted run's; a second signal stops without saving."""
    a = Runner(_small_cfg(tmp_path / "a"), quiet=True)
    _signal_at_step(a, 4 + 2)  # iteration 1 = env steps 1-4; signal at the 2nd step of iteration 2
    with pytest.raises(KeyboardInterrupt):
        a.learn()
    latest = tmp_path / "a" / "checkpoints" / "latest.pt"
    assert load_checkpoint(latest)["iteration"] == 2
    ref = Runner(_small_cfg(tmp_path / "ref"), quiet=True)
    want = [ref.iterate() for _ in range(4)][2:]
    b = Runner(_small_cfg(tmp_path / "a", resume=str(latest)), quiet=True)
    got = [b.iterate() for _ in range(2)]
    for g, w in zip(got, want):
        assert g["iteration"] == w["iteration"] and g["stage"] == w["stage"] == 2
        for k in ("loco/surrogate", "loco/value", "arm/surrogate", "arm/value", "loco_reward", "arm_reward",
                  "term/tracking_lin_vel", "term/ee_tracking"):
            assert g[k] == pytest.approx(w[k], rel=1e-6, abs=1e-9), (g["iteration"], k)
    from duetwarp.learning.runner import StopAtBoundary

    _signal_at_step(b, 2, count=2)  # Ctrl-C twice: stop at once, nothing saved
    with pytest.raises(KeyboardInterrupt) as info:
        b.learn()
    assert not isinstance(info.value, StopAtBoundary)
    assert load_checkpoint(latest)["iteration"] == 2


def test_sigterm_during_the_final_save_lets_it_finish(tmp_path: Path) -> None:
    """A SIGTERM that lands while learn() writes its final checkpoint (train_chunk.sh's timeout right after the
    --max-minutes break) is handled by learn's stop handler: the save completes and learn returns it, instead of
    the process's own SIGTERM handler (here one that raises) cutting the write."""

    class Killed(Exception):
        """What the outer SIGTERM handler raises: a process killed by the signal."""

    def outer(signum: int, frame: object) -> None:
        """The handler learn() restores when it returns (default SIGTERM would end the process)."""
        raise Killed()

    runner = Runner(_small_cfg(tmp_path / "run"), quiet=True)
    orig_save, calls = runner.save, []

    def save() -> Path:
        """Send SIGTERM to this process as the final save begins, then save."""
        calls.append(runner.iteration)
        os.kill(os.getpid(), signal.SIGTERM)
        return orig_save()

    runner.save = save
    previous = signal.signal(signal.SIGTERM, outer)
    try:
        path = runner.learn()
        assert signal.getsignal(signal.SIGTERM) is outer  # learn() hands the signal back when it returns
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert calls == [5]  # 2 + 3 iterations, no periodic save: only the final one
    assert path is not None and load_checkpoint(path)["iteration"] == 5
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")["iteration"] == 5


# -------------------------------------------------------------------------------------- 3. settings from the checkpoint
def test_resume_takes_the_checkpoints_settings_and_checks_before_the_env(tiny_run: Path, tmp_path: Path,
                                                                         monkeypatch, capsys) -> None:
    """--resume alone takes robot/variant/env count/schedule from the checkpoint; a conflicting --num-envs,
    --robot or a finished schedule is one error line before any env is built."""
    import duetwarp.learning.runner as R

    run = _copy_run(tiny_run, tmp_path)
    latest = str(run / "checkpoints" / "latest.pt")

    class NoEnv:
        """Stands in for DuetEnv: building one is a test failure."""

        def __init__(self, *a, **k) -> None:
            """Fail: the env must not be built for a checkpoint that cannot resume."""
            raise AssertionError("the env was built before the checkpoint was checked")

    with monkeypatch.context() as m:
        m.setattr(R, "DuetEnv", NoEnv)
        for args, needle in ((["--num-envs", "8"], "trained with 4 envs"), (["--robot", "a1_arx5"], "robot 'go1_arx5'"),
                             (["--variant", "unified"], "variant 'roboduet'"),
                             (["--max-iterations", "2"], "nothing to train"),
                             (["--max-iterations", "5", "--stage2-iterations", "1"], "nothing to train")):
            capsys.readouterr()
            assert TRAIN.main(["--resume", latest, *args]) == 2, args
            lines = _error_lines(capsys.readouterr().err)
            assert len(lines) == 1 and needle in lines[0], (args, lines)
    r = Runner(TrainConfig(device="cpu", resume=latest), quiet=True)  # library: a missing env count is taken too
    assert r.cfg.num_envs == 4 and r.iteration == 2
    # what the CLI takes: every training setting not given, never the invocation's own (device, run dir, ...)
    from duetwarp.learning.resume import inherit_settings

    ck = load_checkpoint(latest)
    cfg = TrainConfig(stage2_iterations=7, device="cpu", tensorboard=False)
    taken = inherit_settings(cfg, ck, given={"stage2_iterations", "device", "tensorboard"})
    assert (cfg.num_envs, cfg.stage1_iterations, cfg.stage2_iterations, cfg.max_iterations, cfg.steps_per_env,
            cfg.ppo.epochs, cfg.ppo.mini_batches) == (4, 1, 7, None, 4, 1, 2)
    assert cfg.device == "cpu" and cfg.run_dir is None and not cfg.tensorboard
    # --max-iterations caps one invocation (issue 49): the checkpoint's --max-iterations 2 is not taken
    assert set(taken) == {"num_envs", "stage1_iterations", "steps_per_env", "epochs", "mini_batches",
                          "save_interval"}


# ------------------------------------------------------------------------------------------ 4. temp files, metrics, TB
def test_resume_cleans_temp_files_and_truncates_metrics_and_tensorboard(tiny_run: Path, tmp_path: Path) -> None:
    """Resume from iteration 1 of a 2-iteration run: a dead writer's temp file is deleted (a live one kept),
    metrics.jsonl and TensorBoard hold iterations 1 and 2 once each, iteration 2 from the resumed run."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = _copy_run(tiny_run, tmp_path)
    ckdir = run / "checkpoints"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer runs
    stale = ckdir / f".model_000009.pt.tmp{dead.pid}"
    live = ckdir / f".model_000009.pt.tmp{os.getppid()}"
    stale.write_bytes(b"partial")
    live.write_bytes(b"in progress")
    old_rows = {json.loads(ln)["iteration"]: ln for ln in (run / "metrics.jsonl").read_text().splitlines()}
    assert TRAIN.main(["--resume", str(ckdir / "model_000001.pt"), *TINY, "--stage1-iterations", "1",
                       "--stage2-iterations", "3", "--max-iterations", "2", "--save-interval", "1"]) == 0
    assert not stale.exists() and live.exists()
    assert _metrics_iterations(run) == [1, 2]
    rows = (run / "metrics.jsonl").read_text().splitlines()
    assert rows[0] == old_rows[1]
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("train/loco_reward")]
    assert steps == [1, 2], steps
    assert acc.Scalars("train/loco_reward")[1].value == pytest.approx(json.loads(rows[1])["loco_reward"], rel=1e-6)
    # a partial line of a killed writer is dropped too
    from duetwarp.learning.resume import clean_stale_tmp, truncate_metrics

    m = tmp_path / "m.jsonl"
    m.write_text('{"iteration": 1}\n{"iteration": 2}\n{"iteration": 3}\n{"itera')
    assert truncate_metrics(m, 2) == 2 and m.read_text() == '{"iteration": 1}\n{"iteration": 2}\n'
    assert clean_stale_tmp(tmp_path / "missing") == []


# ------------------------------------------------------------------------------------------ 5. output paths first
def _fail(*a, **k):
    """Stands in for the long work of a command: reaching it is a test failure."""
    raise AssertionError("the work started before the output path was checked")


def test_output_paths_are_checked_before_the_work(tiny_run: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """An existing file where a folder goes, a path below a file, a folder where a file goes: one error line,
    exit code 2, before the command's work starts (train, evaluate, export, play, plots, sim2sim)."""
    import duetwarp.evaluation.protocol
    import duetwarp.playback.record
    import duetwarp.learning.runner

    ck = str(tiny_run / "checkpoints" / "latest.pt")
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    below = afile / "sub" / "out"
    monkeypatch.setattr(duetwarp.learning.runner, "Runner", _fail)
    monkeypatch.setattr(duetwarp.evaluation.protocol, "evaluate", _fail)
    monkeypatch.setattr(E, "export", _fail)
    monkeypatch.setattr(duetwarp.playback.record, "play", _fail)
    monkeypatch.setattr(S, "compare", _fail)
    cases = [
        (TRAIN.main, TINY + ["--run-dir", str(afile)], "--run-dir"),
        (TRAIN.main, TINY + ["--run-dir", str(below)], "is a file"),
        (EVALUATE.main, ["--checkpoint", ck, "--output", str(afile), "--samples", "4", "--device", "cpu"],
         "existing file"),
        (EVALUATE.main, ["--checkpoint", ck, "--out", str(below), "--samples", "4", "--device", "cpu"], "is a file"),
        (E.main, [ck, "--out", str(afile)], "existing file"),
        (play_main, ["--checkpoint", ck, "--trajectory", str(TRAJ), "--record", str(below) + ".usd"], "is a file"),
        (play_main, ["--checkpoint", ck, "--trajectory", str(TRAJ), "--png", str(tmp_path)], "is a folder"),
        (PL.main, ["training", str(tiny_run), "--out", str(below) + ".png"], "is a file"),
        (S.main, [ck, "--out", str(below) + ".json"], "is a file"),
    ]
    if os.geteuid() == 0:  # root writes through permissions; /proc refuses new files even for root
        cases.append((EVALUATE.main, ["--checkpoint", ck, "--out", "/proc/duetwarp_eval", "--device", "cpu"],
                      "cannot write"))
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((EVALUATE.main, ["--checkpoint", ck, "--out", str(locked / "ev"), "--device", "cpu"],
                      "cannot write"))
    for fn, argv, needle in cases:
        capsys.readouterr()
        assert fn(argv) == 2, argv
        lines = _error_lines(capsys.readouterr().err)
        assert len(lines) == 1 and needle in lines[0], (argv, lines)


# ------------------------------------------------------------------------------------------ 6, 8, 12: evaluate's output
@pytest.fixture(scope="module")
def evaluated(tiny_run: Path, tmp_path_factory) -> tuple[Path, str]:
    """(output folder, stderr) of `evaluate.py --samples 4 --mode still` on the tiny run's checkpoint."""
    out = tmp_path_factory.mktemp("eval") / "ev"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = EVALUATE.main(["--checkpoint", str(tiny_run / "checkpoints" / "latest.pt"), "--samples", "4",
                            "--num-envs", "4", "--mode", "still", "--device", "cpu", "--output", str(out)])
    assert rc == 0, err.getvalue()[-2000:]
    return out, err.getvalue()


def test_plots_workspace_reads_evaluates_eval_json(evaluated, tmp_path: Path, capsys) -> None:
    """The README's `python -m duetwarp.playback.plots workspace eval_out/eval.json` works on what evaluate.py
    writes."""
    out, _ = evaluated
    png = tmp_path / "ws.png"
    assert PL.main(["workspace", str(out / "eval.json"), "--out", str(png)]) == 0, capsys.readouterr().err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((out / "eval.json").read_text())
    pts = PL.workspace_points(data)
    assert list(pts) == ["still"]
    assert len(pts["still"]) == len(data["results"]["default"]["workspace_points"]["still"])
    res = data["results"]["default"]
    two = {"results": {"go1_arx5": res, "a1_arx5": {**res, "robot": "a1_arx5"}}}
    assert list(PL.workspace_points(two)) == ["go1_arx5 still", "a1_arx5 still"]


def test_one_seed_tables_print_no_spread_and_say_why_a_workspace_is_zero(evaluated) -> None:
    """One seed: our table cells carry no '±'; a zero workspace says no sample succeeded; 2 seeds show the spread."""
    out, _ = evaluated
    table = (out / "table.md").read_text()
    lines = table.splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("| "))
    block = lines[first:next((i for i in range(first, len(lines)) if not lines[i].startswith("|")), len(lines))]
    rows = [ln for ln in block if "---" not in ln]  # the ablation table (further tables follow it)
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    ours = header.index("Still: RoboDuet (ours)")
    cells = {r.strip("|").split("|")[1].strip(): r.strip("|").split("|")[ours].strip() for r in rows[1:]}
    assert cells and not any("±" in c for c in cells.values()), cells
    assert "±" not in table.split("Solvability and workspace")[-1]  # the baseline table follows the same rule
    res = json.loads((out / "eval.json").read_text())["results"]["default"]["modes"]["still"]
    if res["success"][0] == 0.0:
        assert res["workspace"][0] == 0.0 and "no successful sample" in cells["Workspace (m³)"]
    from duetwarp.evaluation.report import table_values

    metrics = {"vx": (0.01, 0.002), "workspace": (0.0, 0.0), "success": (0.0, 0.0)}
    one = ablation_table_markdown(table_values(metrics, 1), mode="still")
    two = ablation_table_markdown(table_values(metrics, 2), mode="still")
    last = lambda md, key: (  # noqa: E731
        [ln for ln in md.splitlines() if key in ln][0].rstrip("|").split("|")[-1].strip())
    assert last(one, "v_x") == "1.00" and last(two, "v_x") == "1.00±0.20"
    assert last(one, "Workspace (m³)") == "0.00 (no successful sample)"
    assert "too few successes" in ablation_table_markdown({"workspace": 0.0, "success": 50.0}, mode="still")


def test_progress_names_the_robot_and_help_names_no_missing_default(evaluated, tmp_path: Path, monkeypatch,
                                                                    capsys) -> None:
    """Evaluation progress lines name the robot; --help marks --checkpoint required while no default ships, and
    names the default (used when --checkpoint is left out) once the file exists."""
    _, err = evaluated
    assert "[go1_arx5 still seed 0]" in err
    missing = tmp_path / "none" / "go1_arx5_roboduet.pt"
    monkeypatch.setattr(EVALUATE, "DEFAULT_CHECKPOINT", missing)  # as if no policy shipped
    with pytest.raises(SystemExit) as exc:
        EVALUATE.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    text, joined = " ".join(out.split()), "".join(out.split())
    assert "--checkpoint CHECKPOINT" in text and "(required)" in text and f"(default:{missing})" not in joined
    assert "ismissing,soitisrequired" in joined
    with pytest.raises(SystemExit) as exc:
        EVALUATE.main(["--samples", "4"])
    assert exc.value.code == 2
    assert _error_lines(capsys.readouterr().err) == [
        "error: the following arguments are required: --checkpoint (see evaluate.py --help)"]
    shipped = tmp_path / "go1_arx5_roboduet.pt"
    shipped.write_bytes(b"not yet")
    monkeypatch.setattr(EVALUATE, "DEFAULT_CHECKPOINT", shipped)
    with pytest.raises(SystemExit):
        EVALUATE.main(["--help"])
    assert f"(default:{shipped})" in "".join(capsys.readouterr().out.split())  # argparse wraps at hyphens too
    assert EVALUATE.main(["--samples", "4", "--device", "cpu", "--out", str(tmp_path / "ev")]) == 2
    assert "is corrupt or not a duetwarp checkpoint" in capsys.readouterr().err  # the default was used


# -------------------------------------------------------------------------------------- 7. export of another checkpoint
def test_sim2sim_refuses_an_export_of_another_checkpoint(tiny_run: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """--policy-file from another checkpoint (or changed after export) is one error line before any simulation;
    the export of the same checkpoint passes the check."""
    ck = tiny_run / "checkpoints" / "latest.pt"
    E.export(ck, tmp_path / "exp", verify=False)
    other = tmp_path / "other.pt"
    payload = torch.load(ck, weights_only=False)
    w = payload["policies"]["loco"]["model"]
    first = next(k for k, v in w.items() if v.is_floating_point())
    w[first] = w[first] + 0.01
    payload.pop("content_sha256", None)  # another checkpoint (edited weights would be refused as damaged)
    torch.save(payload, other)
    monkeypatch.setattr(S, "make_newton_env", _fail)
    monkeypatch.setattr(S, "MujocoReplay", _fail)
    assert S.main([str(other), "--policy-file", str(tmp_path / "exp" / "policy.onnx")]) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "exported from another checkpoint" in lines[0], lines
    assert S.check_policy_file(tmp_path / "exp" / "policy.onnx", ck)["checkpoint_sha256"]
    shutil.copytree(tmp_path / "exp", tmp_path / "exp2")
    with open(tmp_path / "exp2" / "policy.ts", "ab") as f:
        f.write(b"\0")
    assert S.main([str(ck), "--policy-file", str(tmp_path / "exp2" / "policy.ts")]) == 2
    assert "not one of the files its sidecar" in capsys.readouterr().err
    (tmp_path / "exp2" / "policy.json").unlink()
    assert S.main([str(ck), "--policy-file", str(tmp_path / "exp2" / "policy.onnx")]) == 2
    assert "no policy.json sidecar" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ 9. bad values
def test_bad_values_are_one_line_errors(tmp_path: Path, monkeypatch, capsys) -> None:
    """--max-iterations -1 / 0, a schedule of 0 iterations, --device tpu (train and evaluate), --seed without a
    value: one error line that names the flag, exit code 2, nothing trained or evaluated."""
    import duetwarp.evaluation.protocol
    import duetwarp.learning.runner

    monkeypatch.setattr(duetwarp.learning.runner.DuetEnv, "__init__", _fail)
    monkeypatch.setattr(duetwarp.evaluation.protocol, "DuetEnv", _fail)
    for argv, needle in ((["--max-iterations", "-1"], "--max-iterations must be >= 1"),
                         (["--max-iterations", "0"], "--max-iterations must be >= 1"),
                         (["--variant", "unified", "--stage2-iterations", "0"], "nothing to train"),
                         (["--device", "tpu"], "unknown device 'tpu'")):
        capsys.readouterr()
        assert TRAIN.main(TINY[2:] + argv) == 2, argv
        lines = _error_lines(capsys.readouterr().err)
        assert len(lines) == 1 and needle in lines[0], (argv, lines)
    ck = str(REPO / "checkpoints" / "training" / "lean.pt")
    monkeypatch.chdir(tmp_path)  # the default --out eval_out/ here: a user's own (non-empty) one is refused first
    assert EVALUATE.main(["--checkpoint", ck, "--device", "tpu", "--samples", "4"]) == 2
    assert "unknown device 'tpu'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        EVALUATE.main(["--checkpoint", ck, "--samples", "4", "--device", "cpu", "--seed"])
    assert exc.value.code == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "--seed" in lines[0] and "expected at least one" in lines[0], lines


# ------------------------------------------------------------------------------------------ 10. one CLI style
COMMANDS = {
    "train.py": lambda argv: TRAIN.main(argv),
    "evaluate.py": lambda argv: EVALUATE.main(argv),
    "play.py": play_main,
    "python -m duetwarp.deployment.export": E.main,
    "python -m duetwarp.deployment.sim2sim": S.main,
    "python -m duetwarp.playback.plots": PL.main,
}


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_every_command_parses_the_same_way(prog: str, capsys) -> None:
    """Each command: an unknown flag and a bad number are one 'error: ... (see PROG --help)' line with exit code
    2; --help lists --verbose."""
    fn = COMMANDS[prog]
    head = {"python -m duetwarp.deployment.export": ["ck.pt"], "python -m duetwarp.deployment.sim2sim": ["ck.pt"],
            "python -m duetwarp.playback.plots": ["training", "run", "--out", "x.png"]}.get(prog, [])
    number = {"train.py": "--num-envs", "evaluate.py": "--num-envs", "play.py": "--num-envs",
              "python -m duetwarp.deployment.sim2sim": "--targets", "python -m duetwarp.deployment.export": None,
              "python -m duetwarp.playback.plots": None}[prog]
    bad = [head + ["--bogus"]] + ([head + [number, "abc"]] if number else [])
    for argv in bad:
        with pytest.raises(SystemExit) as exc:
            fn(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and err[0].endswith(f"(see {prog} --help)"), err
    with pytest.raises(SystemExit) as exc:
        fn((head[:1] if prog.endswith("plots") else []) + ["--help"])
    assert exc.value.code == 0
    assert "--verbose" in capsys.readouterr().out


def test_output_flag_is_out_everywhere(tmp_path: Path, capsys) -> None:
    """evaluate.py takes --out (and --output as an alias, same setting); export, plots and sim2sim take --out."""
    for flag in ("--out", "--output"):
        assert EVALUATE.main(["--checkpoint", str(tmp_path / "none.pt"), flag, str(tmp_path / "ev")]) == 2
        assert "checkpoint not found" in capsys.readouterr().err
        args, _ = EVALUATE.parse_args(["--checkpoint", "c.pt", flag, str(tmp_path)])
        assert args.out == str(tmp_path)
    for fn, argv in ((E.main, ["--help"]), (S.main, ["--help"]), (PL.main, ["training", "--help"]),
                     (EVALUATE.main, ["--help"])):
        with pytest.raises(SystemExit) as exc:
            fn(argv)
        assert exc.value.code == 0 and "--out " in capsys.readouterr().out, argv


# ------------------------------------------------------------------------------------------ 11, 12: console of train.py
def test_train_console_is_quiet_names_the_run_dir_and_shows_eta(tmp_path: Path) -> None:
    """A fresh train.py process: no Warp banner or 'Module ... load on device' lines unless --verbose; it names its
    run dir first and its iteration lines show elapsed time and an ETA."""
    outs = {}
    for verbose in (False, True):
        run = tmp_path / f"run{int(verbose)}"
        p = subprocess.run([sys.executable, str(REPO / "train.py"), *TINY, "--run-dir", str(run), "--no-tensorboard",
                            "--stage1-iterations", "2", "--stage2-iterations", "0"]
                           + (["--verbose"] if verbose else []),
                           capture_output=True, text=True, cwd=REPO, timeout=600)
        assert p.returncode == 0, p.stderr[-3000:]
        outs[verbose] = p.stdout + p.stderr
        if not verbose:
            quiet = outs[False]
            assert "load on device" not in quiet and "Warp 1." not in quiet, quiet[-3000:]
            lines = [ln for ln in quiet.splitlines() if ln.startswith(("run dir:", "it "))]
            assert lines[0].startswith(f"run dir: {tmp_path / 'run0'}"), lines
            its = [ln for ln in lines if ln.startswith("it ")]
            assert len(its) == 2 and all(" elapsed, ETA " in ln for ln in its), its
            assert its[-1].endswith("ETA 0:00:00")
    loud = outs[True]
    assert "Module " in loud and "load on device" in loud and "initialized" in loud  # what --verbose shows


# ------------------------------------------------------------------------------------------ 13. missing [export] extra
def test_export_without_onnx_names_the_extra(tiny_run: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """Without the onnx package, export answers one line naming the [export] extra, before writing anything."""
    monkeypatch.setitem(sys.modules, "onnx", None)  # `import onnx` now raises ImportError
    out = tmp_path / "exp"
    assert E.main([str(tiny_run / "checkpoints" / "latest.pt"), "--out", str(out)]) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "[export]" in lines[0] and "onnx" in lines[0], lines
    assert not out.exists()
