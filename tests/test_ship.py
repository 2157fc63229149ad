"""Shipping a trained policy (duetwarp/deployment/ship.py): weights-only file + metadata JSON, used by evaluate.py by
default."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
import torch

from cli_harness import REPO, run_main, script
from duetwarp.deployment import export as E
from duetwarp.deployment import ship as SH
from duetwarp.config import TrainConfig
from duetwarp.simulation.env import DuetEnv
from duetwarp.learning.policy_io import load_policies
from duetwarp.learning.runner import CheckpointError, Runner

LEAN = REPO / "checkpoints" / "training" / "lean.pt"
RESULTS = REPO / "benchmarks" / "results" / "training_go1_arx5_2026-12-16"
LAST_EVAL = sorted(RESULTS.glob("chunk[0-9][0-9]/eval/eval.json"))[-1]  # the newest chunk: the lean checkpoint's
SHIPPED = REPO / "checkpoints" / "go1_arx5_roboduet.pt"


def _sha(path: Path) -> str:
    """SHA-256 of a file, computed here independently of duetwarp."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def shipped(tmp_path_factory) -> tuple[Path, dict]:
    """The committed lean checkpoint shipped to a temp folder with the last chunk's evaluation and minutes."""
    out = tmp_path_factory.mktemp("ship") / "policy.pt"
    meta = SH.ship(LEAN, out, eval_json=LAST_EVAL, chunks=RESULTS, note="test")
    return out, meta


def test_shipped_policy_holds_the_same_weights_and_nothing_to_train_on(shipped) -> None:
    """Every model tensor equals the source checkpoint's, the deterministic actions are identical, optimizer / RNG
    state is gone (the file is under half the lean checkpoint's size)."""
    out, _ = shipped
    src = torch.load(LEAN, map_location="cpu", weights_only=False)
    dst = torch.load(out, map_location="cpu", weights_only=False)
    assert dst["policy_only"] and "rng" not in dst
    for name in ("loco", "arm"):
        assert set(dst["policies"][name]) == {"model"}
        a, b = src["policies"][name]["model"], dst["policies"][name]["model"]
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert out.stat().st_size < 0.5 * LEAN.stat().st_size
    g = torch.Generator().manual_seed(0)
    loco_obs = torch.randn(64, DuetEnv.LOCO_OBS_DIM, generator=g)
    arm_obs = torch.randn(64, DuetEnv.ARM_OBS_DIM, generator=g)
    p_src, p_dst = load_policies(src), load_policies(dst)
    with torch.no_grad():
        assert torch.equal(p_src.loco.act_inference(loco_obs), p_dst.loco.act_inference(loco_obs))
        assert torch.equal(p_src.arm.act_inference(arm_obs), p_dst.arm.act_inference(arm_obs))
        deploy, _ = E.load_deploy_policy(out)  # export / deployment read the shipped file too
        acts = deploy(loco_obs, arm_obs)
        torch.testing.assert_close(acts[3], p_src.loco.act_inference(loco_obs), atol=1e-5, rtol=0)
        torch.testing.assert_close(acts[4], p_src.arm.act_inference(arm_obs), atol=1e-5, rtol=0)


def test_metadata_describes_the_file_and_the_run(shipped) -> None:
    """The JSON names the file by its SHA-256 and carries the checkpoint's iteration, env-steps and training time,
    its schedule, the git commit and the evaluation's numbers as eval.json has them."""
    out, meta = shipped
    assert json.loads(SH.metadata_path(out).read_text()) == meta
    src = torch.load(LEAN, map_location="cpu", weights_only=False)
    assert meta["policy_sha256"] == _sha(out) and meta["source_checkpoint_sha256"] == _sha(LEAN)
    assert (meta["robot"], meta["variant"], meta["iteration"], meta["env_steps"]) == (
        src["robot"], src["variant"], src["iteration"], src["env_steps"])
    assert meta["training_minutes"] == pytest.approx(src["train_seconds"] / 60.0, abs=0.01)
    cfg = src["config"]
    assert meta["schedule"]["total_iterations"] == cfg["stage1_iterations"] + cfg["stage2_iterations"]
    ev = json.loads(LAST_EVAL.read_text())["results"]["default"]
    for mode in ("still", "move"):
        for k in ("D", "zeta", "survival", "workspace", "vx"):
            assert meta["evaluation"]["modes"][mode][k] == ev["modes"][mode][k][0]
    assert meta["evaluation"]["samples"] == ev["samples"] == 20000
    assert len(meta["git_commit"].split("-")[0]) == 40
    assert SH.read_metadata(out) == meta
    line = SH.describe(meta)
    assert f"iteration {src['iteration']} of {meta['schedule']['total_iterations']}" in line
    assert f"still D {ev['modes']['still']['D'][0]:.3f} m" in line


def test_metadata_names_the_training_recipe(tmp_path: Path) -> None:
    """The main line's committed checkpoint ships with its recipe (an original-based one, since 2026-12-25's chunk19
    ``original_rotation``) and no switch left out, as its config has them; the iteration-20200 checkpoint, from
    before recipes, ships without the keys."""
    from duetwarp.recipes import RECIPE_NAMES

    ck = REPO / "checkpoints" / "training" / "original_recipe_lean.pt"
    cfg = torch.load(ck, map_location="cpu", weights_only=False)["config"]
    meta = SH.ship(ck, tmp_path / "orig" / "p.pt")
    assert (meta["recipe"], meta["recipe_without"]) == (cfg["recipe"], cfg["recipe_without"])
    assert cfg["recipe"] in RECIPE_NAMES and cfg["recipe"].startswith("original") and cfg["recipe_without"] == []
    assert json.loads((tmp_path / "orig" / "p.json").read_text())["recipe"] == cfg["recipe"]
    assert "recipe" not in torch.load(LEAN, map_location="cpu", weights_only=False)["config"]
    assert "recipe" not in SH.ship(LEAN, tmp_path / "old" / "p.pt")


def test_training_minutes_per_device_from_hand_made_chunks(tmp_path: Path) -> None:
    """Minutes per device are the increases of the cumulative train_seconds, summed by GPU name."""
    for i, (sec, dev) in enumerate([(300.0, "A"), (900.0, "A"), (1500.0, "B")], start=1):
        (tmp_path / f"chunk{i:02d}").mkdir()
        (tmp_path / f"chunk{i:02d}" / "progress.json").write_text(json.dumps({"train_seconds": sec, "device": dev}))
    assert SH.training_minutes_by_device(tmp_path) == {"A": 15.0, "B": 10.0}
    (tmp_path / "chunk04").mkdir()
    (tmp_path / "chunk04" / "progress.json").write_text(json.dumps({"train_seconds": 100.0, "device": "B"}))
    with pytest.raises(SH.ShipError, match="below the previous"):
        SH.training_minutes_by_device(tmp_path)
    with pytest.raises(SH.ShipError, match="no chunk"):
        SH.training_minutes_by_device(tmp_path / "chunk01")


def test_training_minutes_follow_the_runs_lineage_and_stop_at_the_checkpoints_iteration(tmp_path: Path) -> None:
    """A run that continues another (its landing.json's "earlier": folder and chunk names, in order) counts those
    chunks first; up_to_iteration leaves out the run's chunks past a checkpoint's iteration; a named earlier chunk
    without progress.json is refused."""
    def chunk(folder: Path, name: str, it: int, sec: float, dev: str) -> None:
        (folder / name).mkdir(parents=True)
        (folder / name / "progress.json").write_text(json.dumps({"iteration": it, "train_seconds": sec, "device": dev}))

    first, run = tmp_path / "first", tmp_path / "run"
    chunk(first, "chunk01", 100, 600.0, "A")
    chunk(first, "chunk02", 200, 1200.0, "A")
    chunk(first, "chunk03", 300, 9999.0, "A")  # not in the lineage: the run continued from chunk02
    chunk(first / "side_runs", "x_chunk03", 300, 1800.0, "B")
    chunk(run, "chunk04", 400, 2400.0, "B")
    chunk(run, "chunk05", 500, 3000.0, "A")
    (run / "landing.json").write_text(json.dumps({"earlier": [
        {"label": "first", "folder": "../first", "chunks": ["chunk01", "chunk02"]},
        {"label": "x", "folder": "../first/side_runs", "chunks": ["x_chunk03"]}]}))
    assert SH.training_minutes_by_device(run) == {"A": 30.0, "B": 20.0}
    assert SH.training_minutes_by_device(run, up_to_iteration=400) == {"A": 20.0, "B": 20.0}
    assert SH.training_minutes_by_device(run, up_to_iteration=200) == {"A": 20.0}
    assert SH.gpu_minutes(run) is None  # no chunk records its GPU share
    for f, share in ((first / "chunk01", 0.5), (first / "chunk02", 0.5), (first / "side_runs" / "x_chunk03", 1 / 3),
                     (run / "chunk04", 1.0), (run / "chunk05", 0.25)):
        d = json.loads((f / "progress.json").read_text())
        (f / "progress.json").write_text(json.dumps({**d, "gpu_share": share}))
    # minutes 10, 10, 10, 10, 10 at shares 1/2, 1/2, 1/3, 1, 1/4
    assert SH.gpu_minutes(run) == pytest.approx(5 + 5 + 10 / 3 + 10 + 2.5, abs=0.01)
    assert SH.gpu_minutes(run, up_to_iteration=400) == pytest.approx(5 + 5 + 10 / 3 + 10, abs=0.01)
    (run / "landing.json").write_text(json.dumps({"earlier": [{"label": "f", "folder": "../first",
                                                               "chunks": ["chunk09"]}]}))
    with pytest.raises(SH.ShipError, match="without progress.json"):
        SH.training_minutes_by_device(run)


def test_metadata_names_the_loco_prior(tmp_path: Path) -> None:
    """--loco-prior records the checkpoint the run's loco started from (its training is outside the run's
    counters): its file hash, iteration, env-steps and minutes, read here from the file itself."""
    out = tmp_path / "p.pt"
    prior = REPO / "checkpoints" / "training" / "best_lean.pt"  # another run's checkpoint than the one shipped
    meta = SH.ship(LEAN, out, loco_prior=prior)
    raw = torch.load(prior, map_location="cpu", weights_only=False)
    assert raw["env_steps"] != torch.load(LEAN, map_location="cpu", weights_only=False)["env_steps"]
    assert meta["loco_prior"] == {"file": str(prior), "sha256": _sha(prior), "iteration": raw["iteration"],
                                  "env_steps": raw["env_steps"],
                                  "training_minutes": round(raw["train_seconds"] / 60.0, 2)}
    assert json.loads(SH.metadata_path(out).read_text())["loco_prior"] == meta["loco_prior"]
    assert f"a policy of {raw['env_steps'] / 1e6:.0f} M env-steps" in SH.describe(meta)
    assert "loco_prior" not in SH.ship(LEAN, tmp_path / "q.pt")


def test_ship_refuses_mismatched_inputs_with_one_line(tmp_path: Path, capsys) -> None:
    """An evaluation of another iteration, chunk minutes of another run, or a non-.pt output: exit 2, one error
    line, nothing written."""
    out = tmp_path / "p.pt"
    other_eval = RESULTS / "chunk04" / "eval" / "eval.json"
    rc, errs, _ = run_main(SH.main, ["--checkpoint", str(LEAN), "--out", str(out), "--eval", str(other_eval)], capsys)
    assert rc == 2 and len(errs) == 1 and "evaluated iteration 5121" in errs[0]
    fake = tmp_path / "chunks" / "chunk01"
    fake.mkdir(parents=True)
    (fake / "progress.json").write_text(json.dumps({"train_seconds": 60.0, "device": "X"}))
    rc, errs, _ = run_main(SH.main, ["--checkpoint", str(LEAN), "--out", str(out), "--chunks", str(fake.parent)],
                           capsys)
    assert rc == 2 and len(errs) == 1 and "chunk minutes sum to 1.00" in errs[0]
    rc, errs, _ = run_main(SH.main, ["--checkpoint", str(LEAN), "--out", str(tmp_path / "p.json")], capsys)
    assert rc == 2 and errs == [f"error: --out must end in .pt, got {tmp_path / 'p.json'}"]
    assert not out.exists() and not SH.metadata_path(out).exists()


def test_a_shipped_policy_cannot_be_trained_on(shipped, tmp_path: Path) -> None:
    """--init-from a weights-only file is a one-line CheckpointError before the env is built; --resume too."""
    out, _ = shipped
    base = dict(num_envs=16, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False, seed=0)
    with pytest.raises(CheckpointError, match="shipped policy .*lean.pt"):
        Runner(TrainConfig.from_settings(init_from=str(out), **base), quiet=True)
    with pytest.raises(CheckpointError, match="lean"):
        Runner(TrainConfig.from_settings(resume=str(out), **base), quiet=True)


def test_evaluate_names_the_shipped_policy_and_refuses_a_stale_json(shipped, tmp_path: Path, monkeypatch,
                                                                    capsys) -> None:
    """With no --checkpoint evaluate.py uses the shipped file and prints its one-line description (from the JSON)
    before evaluating; a JSON that describes another file is one error line before any simulation."""
    out, meta = shipped
    evaluate = script("evaluate")
    monkeypatch.setattr(evaluate, "DEFAULT_CHECKPOINT", out)
    import duetwarp.evaluation.protocol as EV

    def stop(*a, **k):
        raise ValueError("stopped before the simulation")

    monkeypatch.setattr(EV, "evaluate", stop)
    rc, errs, err = run_main(evaluate.main, ["--samples", "4", "--device", "cpu", "--out", str(tmp_path / "e")],
                             capsys)
    assert rc == 2 and errs == ["error: stopped before the simulation"]
    assert SH.describe(meta) in err
    stale = tmp_path / "stale"
    stale.mkdir()
    shutil.copy(out, stale / "p.pt")
    m = dict(meta, policy_sha256="0" * 64)
    (stale / "p.json").write_text(json.dumps(m))
    rc, errs, _ = run_main(evaluate.main, ["--checkpoint", str(stale / "p.pt"), "--samples", "4", "--device", "cpu",
                                           "--out", str(tmp_path / "e2")], capsys)
    assert rc == 2 and len(errs) == 1 and "describes another file" in errs[0]


def test_the_repositorys_shipped_policy_and_its_json_agree() -> None:
    """checkpoints/go1_arx5_roboduet.pt is described by the .json beside it (SHA-256, iteration, env-steps) and
    the evaluation it quotes is of that iteration."""
    meta = SH.read_metadata(SHIPPED)
    assert meta is not None and meta["policy_sha256"] == _sha(SHIPPED)
    ck = torch.load(SHIPPED, map_location="cpu", weights_only=False)
    assert ck["policy_only"] and (ck["robot"], ck["variant"]) == ("go1_arx5", "roboduet")
    assert (meta["iteration"], meta["env_steps"]) == (ck["iteration"], ck["env_steps"])
    assert meta["evaluation"]["iteration"] == ck["iteration"]
