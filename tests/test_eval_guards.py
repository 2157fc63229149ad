"""Issue 49, a run a user can trust, for evaluate.py and the other commands: a CPU evaluation says how long it will
take, shows an ETA and stops on Ctrl-C with one line; no command replaces a non-empty output folder without
--overwrite; a small-sample workspace says it is not comparable with the paper's; bad sizes and values are one
line before any env. Commands run in process through their main(argv) on the CPU; where the simulation itself is
not the point, run_batch is replaced by a stand-in that returns fixed errors at once."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import duetwarp.simulation.env
import duetwarp.evaluation.protocol as EV
import duetwarp.evaluation.scenarios as SC
from cli_harness import run_main, script
from duetwarp.deployment import export as E
from duetwarp.deployment import sim2sim as S
from duetwarp.evaluation.report import ablation_table_markdown, extreme_pose_table_markdown, transfer_table_markdown

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "checkpoints" / "go1_arx5_roboduet.pt"
LEAN = REPO / "checkpoints" / "training" / "lean.pt"
EVALUATE = script("evaluate")
ERROR_KEYS = ("vx", "vy", "wz", "l", "p", "y", "D", "alpha", "beta", "gamma", "zeta", "theta")


class NoEnv:
    """Stands in for DuetEnv: building one is a test failure (checks must come before the env)."""

    def __init__(self, *a, **k) -> None:
        """Fail: the env was built although the command should have stopped before."""
        raise AssertionError("the env was built before the input was checked")


def _fail(*a, **k):
    """Stands in for the command's work: reaching it is a test failure."""
    raise AssertionError("the work started before the input was checked")


def fake_batch(cut_at: int | None = None):
    """run_batch stand-in: every sample succeeds at once (D 1 mm, theta 1 mrad, no collision, survives); it raises
    KeyboardInterrupt on call number cut_at (1-based), as a Ctrl-C there would."""
    calls = []

    def run(env, policy, cmds, proto, rng):
        """Fixed per-sample results of one batch (num_envs samples)."""
        calls.append(1)
        if cut_at is not None and len(calls) == cut_at:
            raise KeyboardInterrupt
        n = env.num_envs
        return {"errors": {k: np.full(n, 1e-3) for k in ERROR_KEYS}, "self_collision": np.zeros(n, bool),
                "min_base_height": np.full(n, 0.3), "final_lpy": np.zeros((n, 3)),
                "final_rot": np.tile(np.eye(3), (n, 1, 1)), "final_base_z": np.full(n, 0.3),
                "final_base_rp": np.zeros((n, 2)), "flags": {}}

    run.calls = calls
    return run


def _snapshot(folder: Path) -> dict[str, str]:
    """{relative path: SHA-256} of every file below folder."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------------------------- 1. CPU: estimate, ETA, Ctrl-C
def test_cpu_evaluation_warns_with_an_estimate_shows_an_eta_and_stops_on_ctrl_c(tmp_path: Path, monkeypatch,
                                                                                capsys) -> None:
    """On the CPU evaluate.py first prints one warning with the batch count and the estimated time (the default
    200,000 x 2 modes: hours), then progress lines with an ETA; Ctrl-C in the move mode is one 'interrupted:' line
    (no traceback), exit code 130, and eval.partial.json keeps the finished still mode."""
    monkeypatch.setattr(EV, "run_batch", fake_batch(cut_at=3))  # 2 batches of 3 per mode: the move mode's first
    out = tmp_path / "ev"
    rc, lines, err = run_main(EVALUATE.main, ["--samples", "6", "--num-envs", "3", "--device", "cpu",
                                              "--checkpoint", str(LEAN), "--out", str(out)], capsys)
    assert rc == 130, err[-3000:]
    assert lines == [] and "Traceback" not in err
    warn = [ln for ln in err.splitlines() if ln.startswith("warning: evaluating on the CPU")]
    assert len(warn) == 1 and "4 batches of 3 envs" in warn[0] and "2 modes x 1 seed x 6 samples" in warn[0], err
    assert err.index(warn[0]) < err.index("[go1_arx5 still seed 0]")  # before the work
    first = next(ln for ln in err.splitlines() if "batch 1/2" in ln)
    assert "ETA" in first and "for this mode" in first and "in all" in first, first
    stop = [ln for ln in err.splitlines() if ln.startswith("interrupted")]
    assert len(stop) == 1 and "still" in stop[0] and str(out / "eval.partial.json") in stop[0], err
    part = json.loads((out / "eval.partial.json").read_text())
    assert list(part["results"]["default"]["modes"]) == ["still"] and not (out / "eval.json").exists()
    # the estimate of the default 200,000 samples x 2 modes in 64-env batches: hours, checked before any env
    monkeypatch.setattr(EV, "DuetEnv", NoEnv)
    monkeypatch.setattr(EV, "run_batch", fake_batch(cut_at=1))
    capsys.readouterr()
    with pytest.raises(AssertionError, match="the env was built"):  # the warning came before the env
        EVALUATE.main(["--device", "cpu", "--checkpoint", str(LEAN), "--out", str(tmp_path / "long")])
    err = capsys.readouterr().err
    warn = next(ln for ln in err.splitlines() if ln.startswith("warning: evaluating on the CPU"))
    assert "6250 batches of 64 envs" in warn and "13.0 h at ~7.5 s per batch" in warn and "CUDA" in warn, warn


def test_ctrl_c_before_a_mode_finished_writes_nothing(tmp_path: Path, monkeypatch, capsys) -> None:
    """Ctrl-C in the first mode: one line saying nothing was written, exit code 130, no partial file."""
    monkeypatch.setattr(EV, "run_batch", fake_batch(cut_at=1))
    out = tmp_path / "ev"
    rc, _, err = run_main(EVALUATE.main, ["--samples", "3", "--num-envs", "3", "--device", "cpu", "--checkpoint",
                                          str(LEAN), "--out", str(out)], capsys)
    assert rc == 130 and "Traceback" not in err
    assert [ln for ln in err.splitlines() if ln.startswith("interrupted")] == [
        f"interrupted before a mode finished: nothing written to {out}"]
    assert not (out / "eval.partial.json").exists()


# ------------------------------------------------------------------------------------------ 2. non-empty output folders
@pytest.mark.parametrize("extra", [[], ["--scenario", "extreme_poses"], ["--scenario", "height_transfer"],
                                   ["--baseline", "fb_ik"], ["--transfer"], ["--per-sample"]])
def test_evaluate_refuses_a_non_empty_out_before_the_env(extra: list[str], tmp_path: Path, monkeypatch,
                                                         capsys) -> None:
    """Every evaluate.py mode: a non-empty --out is one error line naming the folder and --overwrite, exit code 2,
    no env built, every file left as it was (the default eval_out/ of an earlier evaluation included)."""
    monkeypatch.setattr(EV, "DuetEnv", NoEnv)
    monkeypatch.setattr(duetwarp.simulation.env, "DuetEnv", NoEnv)  # run_scenario imports it from there
    out = tmp_path / "eval_out"
    out.mkdir()
    (out / "eval.json").write_text('{"an": "earlier evaluation"}')
    (out / "table.md").write_text("# six minutes of work")
    before = _snapshot(out)
    monkeypatch.chdir(tmp_path)
    for argv in (["--checkpoint", str(LEAN), "--device", "cpu", *extra],  # default --out eval_out
                 ["--checkpoint", str(LEAN), "--device", "cpu", "--output", str(out), *extra]):
        rc, lines, err = run_main(EVALUATE.main, argv, capsys)
        assert rc == 2, err[-2000:]
        assert len(lines) == 1 and "eval_out" in lines[0] and "not empty" in lines[0] and "--overwrite" in lines[0], \
            lines
    assert _snapshot(out) == before


def test_evaluate_overwrite_replaces_its_own_outputs_only(tmp_path: Path, monkeypatch, capsys) -> None:
    """--overwrite: the earlier eval.json / table.md / samples_*.npz go (no stale per-sample file beside the new
    eval.json), other files stay; an empty existing folder needs no flag."""
    monkeypatch.setattr(EV, "run_batch", fake_batch())
    out = tmp_path / "ev"
    out.mkdir()
    argv = ["--samples", "3", "--num-envs", "3", "--device", "cpu", "--mode", "still", "--checkpoint", str(LEAN),
            "--out", str(out)]
    assert run_main(EVALUATE.main, argv, capsys)[0] == 0  # empty folder: fine
    (out / "samples_go1_arx5_move.npz").write_bytes(b"stale")
    (out / "notes.txt").write_text("mine")
    old = (out / "eval.json").read_text()
    assert run_main(EVALUATE.main, argv, capsys)[0] == 2
    rc, _, err = run_main(EVALUATE.main, argv + ["--overwrite"], capsys)
    assert rc == 0, err[-2000:]
    assert "--overwrite: deleted the earlier eval.json, samples_go1_arx5_move.npz, table.md" in err
    assert sorted(p.name for p in out.iterdir()) == ["eval.json", "notes.txt", "table.md"]
    assert (out / "eval.json").read_text() != old  # a new run (its timing differs)
    assert json.loads((out / "eval.json").read_text())["config"]["overwrite"] is True


def test_export_refuses_a_non_empty_out_unless_overwrite(tmp_path: Path, monkeypatch, capsys) -> None:
    """python -m duetwarp.deployment.export into a non-empty folder (its default <checkpoint>_export too): one error
    line naming the folder and --overwrite, before the export; --overwrite exports into it."""
    out = tmp_path / "exp"
    out.mkdir()
    (out / "policy.json").write_text("{}")
    with monkeypatch.context() as m:
        m.setattr(E, "export", _fail)
        rc, lines, _ = run_main(E.main, [str(LEAN), "--out", str(out), "--no-verify"], capsys)
        assert rc == 2 and len(lines) == 1 and str(out) in lines[0] and "--overwrite" in lines[0], lines
        ck = tmp_path / "lean.pt"
        ck.write_bytes(LEAN.read_bytes())
        (tmp_path / "lean_export").mkdir()
        (tmp_path / "lean_export" / "policy.ts").write_bytes(b"earlier")
        rc, lines, _ = run_main(E.main, [str(ck), "--no-verify"], capsys)
        assert rc == 2 and len(lines) == 1 and "lean_export" in lines[0] and "--overwrite" in lines[0], lines
    rc, _, err = run_main(E.main, [str(LEAN), "--out", str(out), "--no-verify", "--overwrite"], capsys)
    assert rc == 0, err[-2000:]
    assert json.loads((out / "policy.json").read_text())["files"]["onnx"]["name"] == "policy.onnx"


# ------------------------------------------------------------------------------------------ 3. small-sample workspace
def test_small_sample_workspace_says_so_and_gives_the_ratio_to_our_200k_figure(tmp_path: Path, monkeypatch,
                                                                               capsys) -> None:
    """Below 200,000 samples the workspace row says the hull grows with N; for the shipped policy (its metadata
    quotes its 200,000-sample evaluation, matched by SHA-256) the row also gives that figure and the ratio; a copy
    of the checkpoint elsewhere is still recognized; other rows carry no remark."""
    monkeypatch.setattr(EV, "run_batch", fake_batch())
    ref = json.loads(SHIPPED.with_suffix(".json").read_text())["evaluation"]["modes"]
    copy = tmp_path / "copy.pt"
    copy.write_bytes(SHIPPED.read_bytes())  # no .json beside it: found through the shipped metadata's hash
    for ck in (SHIPPED, copy):
        out = tmp_path / f"ev_{ck.stem}"
        rc, _, err = run_main(EVALUATE.main, ["--samples", "64", "--num-envs", "64", "--device", "cpu",
                                              "--checkpoint", str(ck), "--out", str(out)], capsys)
        assert rc == 0, err[-2000:]
        table = (out / "table.md").read_text()
        res = json.loads((out / "eval.json").read_text())["results"]["default"]["modes"]
        row = next(ln for ln in table.splitlines() if "Workspace (m³)" in ln and ln.startswith("| Workspace"))
        for mode in ("still", "move"):
            ours = res[mode]["workspace"][0]
            want = (f"{ours / 1e-2:.2f} (64 samples; the hull grows with N: compare at 200,000; this checkpoint at "
                    f"200,000: {ref[mode]['workspace'] / 1e-2:.2f}, ratio {ours / ref[mode]['workspace']:.2f})")
            assert want in row, (want, row)
        assert "go1_arx5_roboduet.json" in table
        assert sum("the hull grows with N" in ln for ln in table.splitlines()) == 1  # the workspace row only
    # a checkpoint no metadata quotes: the remark without a ratio
    md = ablation_table_markdown({"workspace": 0.0112, "success": 3.0}, mode="still", samples=256)
    row = next(ln for ln in md.splitlines() if "Workspace" in ln and ln.startswith("| Workspace"))
    assert row.rstrip(" |").endswith("1.12 (256 samples; the hull grows with N: compare at 200,000)"), row
    full = ablation_table_markdown({"workspace": 0.5, "success": 3.0}, mode="still", samples=200_000)
    assert "hull grows" not in full and "hull grows" not in ablation_table_markdown({"workspace": 0.5}, mode="still")
    assert "20,000 samples; the hull grows with N" in transfer_table_markdown({}, samples=20_000)
    assert "hull grows" not in transfer_table_markdown({})


# ------------------------------------------------------------------------------------------ 4. sizes and values
@pytest.mark.parametrize("args,needles", [
    (["--samples", "1000000000000"], ["--samples 1000000000000", "GB", "available", "use a smaller --samples"]),
    (["--num-envs", "1000000000"], ["--num-envs 1000000000", "GB", "use a smaller --num-envs"]),
    (["--num-envs", "0"], ["--num-envs must be >= 1"]),
    (["--num-envs", "-4", "--scenario", "extreme_poses"], ["--num-envs must be >= 1"]),
    (["--samples", "0"], ["--samples must be >= 1"]),
    (["--seed", "0", "0"], ["--seed 0 0 repeats seed 0"]),
    (["--seed", "1", "2", "--scenario", "height_transfer"], ["--seed", "one seed"]),
    (["--ranges", "no_such_ranges.json"], ["invalid --ranges", "no such file no_such_ranges.json"]),
    (["--baseline", "fb_ik", "--ik-max-distance", "nan"], ["--ik-max-distance must be a positive finite number"]),
    (["--ik-max-distance", "0.05"], ["--ik-max-distance only applies to --baseline"]),
    (["--no-fb-gravity-comp"], ["--no-fb-gravity-comp only applies to --baseline"]),
    (["--reps", "0", "--scenario", "extreme_poses"], ["--reps must be >= 1, got 0"]),
])
def test_evaluate_bad_sizes_and_values_are_one_line_before_the_env(args: list[str], needles: list[str],
                                                                   tmp_path: Path, monkeypatch, capsys) -> None:
    """Huge --samples / --num-envs (the memory estimate with its figure), non-positive sizes, a repeated seed, a
    --ranges file that does not exist, a bad or unused baseline setting: one error line naming the flag (not the
    Python field: ik_max_distance, num_envs), exit 2, no env."""
    monkeypatch.setattr(EV, "DuetEnv", NoEnv)
    monkeypatch.setattr(duetwarp.simulation.env, "DuetEnv", NoEnv)
    rc, lines, err = run_main(EVALUATE.main, ["--checkpoint", str(LEAN), "--device", "cpu", "--out",
                                              str(tmp_path / "ev"), *args], capsys)
    assert rc == 2, err[-2000:]
    assert len(lines) == 1 and all(n in lines[0] for n in needles), lines
    assert "num_envs" not in lines[0] and "ik_max" not in lines[0]
    assert not (tmp_path / "ev").exists()


def test_ranges_file_that_is_not_json_names_the_file(tmp_path: Path, monkeypatch, capsys) -> None:
    """A --ranges file with broken JSON: the error names the file, not just 'Expecting value'."""
    monkeypatch.setattr(EV, "DuetEnv", NoEnv)
    bad = tmp_path / "ranges.json"
    bad.write_text("")
    rc, lines, _ = run_main(EVALUATE.main, ["--checkpoint", str(LEAN), "--device", "cpu", "--out",
                                            str(tmp_path / "ev"), "--ranges", str(bad)], capsys)
    assert rc == 2 and len(lines) == 1 and f"file {bad} is not valid JSON" in lines[0], lines


def test_memory_estimate_refuses_with_the_figures() -> None:
    """check_memory: the figures of the refusal (per-sample host bytes, per-env bytes), CUDA device memory apart;
    the default sizes fit a small machine."""
    EV.check_memory(200_000, 64, "cpu", host_free=2 * 10**9)
    EV.check_memory(200_000, 16384, "cuda:0", host_free=2 * 10**9, device_free=8 * 10**9)
    with pytest.raises(ValueError, match=r"--num-envs 100000 needs about 32\.0 GB on cuda:0 .* 8\.0 GB free"):
        EV.check_memory(200_000, 100_000, "cuda:0", host_free=64 * 10**9, device_free=8 * 10**9)
    with pytest.raises(ValueError, match=r"--samples 100000000 needs about 100\.0 GB of host memory"):
        EV.check_memory(10**8, 16384, "cuda:0", host_free=64 * 10**9, device_free=80 * 10**9)


@pytest.mark.parametrize("args,needle", [
    (["--hold-s", "nan"], "--hold-s must be a finite number"),
    (["--hold-s", "inf"], "--hold-s must be a finite number"),
    (["--measure-s", "nan"], "--measure-s must be a finite number"),
    (["--hold-s", "-1"], "--hold-s -1"),
    (["--hold-s", "3", "--measure-s", "4"], "0 < --measure-s <= --hold-s"),
    (["--targets", "0"], "--targets must be in [1, 8]"),
])
def test_sim2sim_timing_is_checked_before_anything_is_built(args: list[str], needle: str, monkeypatch,
                                                           capsys) -> None:
    """sim2sim's --hold-s nan ('cannot convert float NaN to integer' before), --hold-s -1 (found only after the
    Newton env was built), a window longer than the hold: one error line naming the flags, before the run."""
    monkeypatch.setattr(S, "compare", _fail)
    rc, lines, err = run_main(S.main, [str(LEAN), *args], capsys)
    assert rc == 2, err[-2000:]
    assert len(lines) == 1 and needle in lines[0], lines


# ------------------------------------------------------------------------------------------ 5. scenario records, reps
def test_scenario_records_only_its_settings_and_the_reps_it_ran(tmp_path: Path, monkeypatch, capsys) -> None:
    """--scenario extreme_poses --reps 2: eval.json's config has no unused samples / mode / trials, and the table
    says '2 repetitions each' (it said 8 whatever --reps)."""

    def fake_poses(env, policy, *, reps, progress=None, **k):
        """run_extreme_poses stand-in: every pose reached once per repetition, no collision."""
        poses = [{"pose": list(p), "self_collision": 0.0, "ik_failure": None, "success": 100.0, "D": 0.01}
                 for p in SC.EXTREME_POSES]
        return {"scenario": "extreme_poses", "reps": reps, "poses": poses, "self_collision": 0.0, "success": 100.0}

    monkeypatch.setattr(SC, "run_extreme_poses", fake_poses)
    out = tmp_path / "sc"
    rc, _, err = run_main(EVALUATE.main, ["--scenario", "extreme_poses", "--reps", "2", "--device", "cpu",
                                          "--checkpoint", str(LEAN), "--out", str(out)], capsys)
    assert rc == 0, err[-2000:]
    cfg = json.loads((out / "eval.json").read_text())["config"]
    assert "samples" not in cfg and "mode" not in cfg and "trials" not in cfg and cfg["reps"] == 2
    assert "2 repetitions each" in (out / "table.md").read_text()
    md = extreme_pose_table_markdown({"A": {"reps": 3, "poses": [], "self_collision": 0.0, "success": 0.0}})
    assert "3 repetitions each" in md and "8 repetitions" not in md


@pytest.mark.parametrize("args,needle", [
    (["--duration", "nan"], "--duration must be a finite number of seconds > 0, got nan"),
    (["--duration", "-1"], "--duration must be a finite number of seconds > 0"),
    (["--spacing", "inf"], "--spacing must be a finite distance"),
    (["--png-frames", "0"], "--png-frames must be >= 1"),
])
def test_play_bad_values_are_one_line_before_the_env(args: list[str], needle: str, monkeypatch, capsys) -> None:
    """play.py --duration nan ('cannot convert float NaN to integer' after the env was built before), a negative
    duration, an infinite spacing, no PNG frame: one error line naming the flag, before any env."""
    from duetwarp.playback.play_cli import main as play_main

    monkeypatch.setattr(duetwarp.simulation.env, "DuetEnv", NoEnv)
    traj = REPO / "examples" / "trajectories" / "reach_high.json"
    rc, lines, err = run_main(play_main, ["--checkpoint", str(LEAN), "--trajectory", str(traj), "--device", "cpu",
                                          *args], capsys)
    assert rc == 2, err[-2000:]
    assert len(lines) == 1 and needle in lines[0], lines
