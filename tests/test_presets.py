"""Named settings presets (duetwarp/presets/<name>.json) and train.py --preset / --config: every shipped preset
parses and validates, the command line wins over a preset, a preset's model flags win over its recipe's switches,
bad input is one error line before anything is built, a run records its preset, and shipped_roboduet is the shipped
policy's settings."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

from cli_harness import run_main, script
from duetwarp.config import TrainConfig, flat_settings, leaf_fields

REPO = Path(__file__).resolve().parents[1]
TINY = ["--device", "cpu", "--num-envs", "4", "--steps-per-env", "4", "--max-iterations", "1", "--no-tensorboard",
        "--no-randomize", "--no-cuda-graphs"]
"""Flags of a one-iteration CPU run (4 envs)."""


def _train():
    return script("train")


def _resolved(argv: list[str], monkeypatch) -> TrainConfig:
    """The TrainConfig train.main(argv) would build a Runner from (the Runner is replaced by a stub that stops)."""
    import duetwarp.learning.runner as runner_mod

    seen: dict[str, TrainConfig] = {}

    class Stop(Exception):
        pass

    class FakeRunner:
        def __init__(self, cfg, *a, **k):
            seen["cfg"] = cfg
            raise Stop

    monkeypatch.setattr(runner_mod, "Runner", FakeRunner)
    with pytest.raises(Stop):
        _train().main(argv)
    return seen["cfg"]


# ---------------------------------------------------------------------------------------------- the files
def test_every_shipped_preset_parses_validates_and_is_packaged() -> None:
    """Each duetwarp/presets/*.json has a preset_version, a one-line doc and only known settings of the right type;
    applied to the defaults (recipe resolved) it validates; pyproject ships the files with the package."""
    from duetwarp.presets import PRESET_DIR, load_preset, preset_names, resolve_preset

    names = preset_names()
    assert {"shipped_roboduet", "paper", "original", "ablation_unified", "ablation_two_stage", "ablation_cooperated",
            "ablation_roboduet"} <= set(names)
    assert sorted(p.stem for p in PRESET_DIR.glob("*.json")) == sorted(names)
    leaves = {f.name for _, f in leaf_fields(TrainConfig())}
    for name in names:
        raw = json.loads((PRESET_DIR / f"{name}.json").read_text())
        assert isinstance(raw["preset_version"], int) and raw["preset_version"] >= 1, name
        assert isinstance(raw["doc"], str) and raw["doc"] and "\n" not in raw["doc"], name
        assert set(raw) - {"preset_version", "doc"} <= leaves, name
        p = load_preset(name)
        assert p.name == name and p.version == raw["preset_version"]
        cfg = resolve_preset(name)
        cfg.validate()
        assert cfg.preset == name and cfg.preset_version == p.version
    if sys.version_info >= (3, 11):
        import tomllib

        tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
        assert "duetwarp.presets" in tool["packages"]
        assert "*.json" in tool["package-data"]["duetwarp.presets"]


def test_preset_schedules_and_recipes() -> None:
    """paper = the defaults with the paper recipe; original = the original recipe on the paper's 10k + 40k
    schedule; the ablation presets = the original recipe, one variant each, 4096 envs, the two-stage ones with the
    main run's 600 stage-1 iterations (its loco prior's) and no blend, the others stage 2 from iteration 0."""
    from duetwarp.presets import resolve_preset

    default = TrainConfig()
    paper = resolve_preset("paper")
    assert paper.recipe == "paper" and paper.stage1_iterations == 10_000 and paper.stage2_iterations == 40_000
    assert paper.model == default.model and paper.ppo == default.ppo and paper.stage2_reward_weights == []
    original = resolve_preset("original")
    assert original.recipe == "original" and original.model.loco_ee_target and original.model.arm_fk_orientation
    assert (original.stage1_iterations, original.stage2_iterations) == (10_000, 40_000)
    for variant in ("unified", "two_stage", "cooperated", "roboduet"):
        cfg = resolve_preset(f"ablation_{variant}")
        assert cfg.variant == variant and cfg.recipe == "original_rotation" and cfg.num_envs == 4096
        assert cfg.switch_iteration == (600 if variant in ("two_stage", "roboduet") else 0)
        assert cfg.stage2_iterations == 40_000 and cfg.blend_iterations == 0
        w = cfg.stage2_weight_overrides()  # the recipe's switches were applied, the rotation reward's too
        assert w["arm_guidance"] == 0.0 and (w["ee_tracking"], w["ee_tracking_rotation"]) == (0.0, 1.0)
        assert cfg.model.loco_ee_target == cfg.cooperative


# ---------------------------------------------------------------------------------------------- precedence
def test_command_line_overrides_a_preset(monkeypatch) -> None:
    """A flag given on the command line wins over the preset's value; the preset's other values stay."""
    cfg = _resolved(["--preset", "shipped_roboduet", "--device", "cpu", "--num-envs", "8", "--stage1-iterations",
                     "3", "--no-cuda-graphs"], monkeypatch)
    assert cfg.num_envs == 8 and cfg.stage1_iterations == 3 and not cfg.cuda_graphs
    assert cfg.stage2_iterations == 40_000 and cfg.model.arm_fk_orientation and cfg.preset == "shipped_roboduet"
    cfg = _resolved(["--preset", "shipped_roboduet", "--device", "cpu", "--no-arm-fk-orientation"], monkeypatch)
    assert not cfg.model.arm_fk_orientation and cfg.num_envs is None


def test_a_presets_model_flag_wins_over_its_recipe_switch(tmp_path: Path, monkeypatch) -> None:
    """Model flags a preset names count as given: the recipe does not turn them back on (the command line still
    wins over both); settings the preset does not name take the recipe's values."""
    f = tmp_path / "no_target.json"
    f.write_text(json.dumps({"recipe": "original", "loco_ee_target": False, "stage2_reward_weights":
                             ["arm_guidance=-5"]}))
    cfg = _resolved(["--config", str(f), "--device", "cpu"], monkeypatch)
    assert cfg.recipe == "original" and not cfg.model.loco_ee_target
    assert cfg.model.arm_fk_orientation and cfg.model.arm_fk_position  # not named: the recipe's
    w = cfg.stage2_weight_overrides()
    assert w["arm_guidance"] == -5.0 and w["tracking_lin_vel"] == 0.7
    cfg = _resolved(["--config", str(f), "--device", "cpu", "--loco-ee-target"], monkeypatch)
    assert cfg.model.loco_ee_target


def test_config_file_works(tmp_path: Path, monkeypatch) -> None:
    """--config FILE loads settings of the presets' form (preset_version and doc optional); nested names are flat
    leaves (lr, hidden); ints are accepted for floats."""
    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"doc": "mine", "variant": "cooperated", "lr": 1, "hidden": [64, 32], "seed": 5,
                             "arm_entropy_coef": None}))
    cfg = _resolved(["--config", str(f), "--device", "cpu", "--seed", "6"], monkeypatch)
    assert cfg.variant == "cooperated" and cfg.ppo.lr == 1.0 and isinstance(cfg.ppo.lr, float)
    assert cfg.model.hidden == [64, 32] and cfg.seed == 6 and cfg.preset is None


# ---------------------------------------------------------------------------------------------- bad input
def _bad_inputs(tmp_path: Path) -> list[tuple[list[str], str]]:
    def write(name: str, text: str) -> str:
        p = tmp_path / name
        p.write_text(text)
        return str(p)

    return [
        (["--preset", "nope"], "unknown preset 'nope'"),
        (["--config", str(tmp_path / "missing.json")], "missing.json: no such file"),
        (["--config", write("unknown.json", '{"num_env": 4}')], "unknown setting 'num_env'"),
        (["--config", write("type.json", '{"num_envs": "many"}')], "num_envs must be an integer"),
        (["--config", write("bool.json", '{"stage1_iterations": true}')], "stage1_iterations must be an integer"),
        (["--config", write("list.json", '{"hidden": [64, "x"]}')], "hidden must be a list of integers"),
        (["--config", write("json.json", '{"num_envs": 4,')], "json.json: not valid JSON"),
        (["--config", write("array.json", '[1, 2]')], "array.json: expected a JSON object"),
        (["--config", write("resume.json", '{"resume": "x.pt"}')], "'resume' is not a setting"),
        (["--config", write("version.json", '{"preset_version": "one"}')], "preset_version must be an integer"),
        (["--preset", "paper", "--config", write("ok.json", "{}")], "--preset and --config exclude each other"),
        (["--preset", "paper", "--resume", "x.pt"], "--resume keeps its checkpoint's"),
    ]


def test_bad_preset_input_is_one_error_line(tmp_path: Path, capsys, monkeypatch) -> None:
    """Unknown preset, missing file, unknown key, bad value type, bad JSON, a continuation flag: one error line
    naming it, exit code 2, before any env is built."""
    import duetwarp.learning.runner as runner_mod

    def no_runner(*a, **k):
        raise AssertionError("a Runner was built")

    monkeypatch.setattr(runner_mod, "Runner", no_runner)
    train = _train()
    for argv, needle in _bad_inputs(tmp_path):
        rc, errors, err = run_main(train.main, [*argv, "--device", "cpu"], capsys)
        assert rc == 2, (argv, err)
        assert len(errors) == 1 and len(err.strip().splitlines()) == 1, (argv, err)
        assert needle in errors[0], (argv, errors)


# ---------------------------------------------------------------------------------------------- runs
def test_a_run_records_its_preset(tmp_path: Path) -> None:
    """train.py --preset NAME (one CPU iteration, 4 envs) stores the preset's name and version in config.json and
    the checkpoint's config; --resume keeps them."""
    from duetwarp.presets import load_preset
    from duetwarp.checkpoint import load_checkpoint

    train = _train()
    run = tmp_path / "run"
    assert train.main(["--preset", "shipped_roboduet", *TINY, "--run-dir", str(run)]) == 0
    stored = json.loads((run / "config.json").read_text())["train"]
    version = load_preset("shipped_roboduet").version
    assert stored["preset"] == "shipped_roboduet" and stored["preset_version"] == version
    assert stored["model"]["arm_fk_orientation"] and stored["stage1_iterations"] == 600 and stored["num_envs"] == 4
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ck["config"]["preset"] == "shipped_roboduet" and ck["config"]["preset_version"] == version
    assert train.main(["--resume", str(run / "checkpoints" / "latest.pt"), "--max-iterations", "2",
                       "--no-tensorboard", "--device", "cpu", "--no-cuda-graphs"]) == 0
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ck["iteration"] == 2 and ck["config"]["preset"] == "shipped_roboduet"


def test_ship_writes_the_preset_name(tmp_path: Path) -> None:
    """python -m duetwarp.deployment.ship copies the checkpoint config's preset (name and version) into the metadata
    JSON, and leaves it out for a run without one."""
    from duetwarp.deployment.ship import ship

    train = _train()
    run = tmp_path / "run"
    assert train.main(["--preset", "paper", *TINY, "--run-dir", str(run)]) == 0
    meta = ship(run / "checkpoints" / "lean.pt", tmp_path / "out" / "p.pt")
    assert meta["preset"] == "paper" and meta["preset_version"] >= 1
    assert json.loads((tmp_path / "out" / "p.json").read_text())["preset"] == "paper"
    plain = tmp_path / "plain"
    assert train.main([*TINY, "--run-dir", str(plain)]) == 0
    meta = ship(plain / "checkpoints" / "lean.pt", tmp_path / "out2" / "p.pt")
    assert "preset" not in meta


# ---------------------------------------------------------------------------------------------- the shipped policy
def test_shipped_roboduet_is_the_shipped_policys_settings() -> None:
    """The metadata JSON names preset shipped_roboduet; that preset (resolved on the defaults) has the JSON's robot,
    variant, env count and schedule, and every training setting of the checkpoint it was cut from
    (checkpoints/training/lean.pt: model flags, PPO, seed, rewards), the invocation-only ones aside."""
    from duetwarp.presets import resolve_preset
    from duetwarp.learning.resume import INVOCATION_FIELDS
    from duetwarp.deployment.ship import read_metadata

    meta = read_metadata(REPO / "checkpoints" / "go1_arx5_roboduet.pt")  # also checks the weights' SHA-256
    assert meta is not None and meta["preset"] == "shipped_roboduet"
    cfg = resolve_preset(meta["preset"])
    assert meta["preset_version"] == cfg.preset_version
    from duetwarp.config import CUDA_DEFAULT_ENVS

    assert cfg.num_envs is None and meta["num_envs"] == CUDA_DEFAULT_ENVS  # the device default: 4096 on CUDA
    assert (cfg.robot, cfg.variant) == (meta["robot"], meta["variant"])
    for key, value in meta["schedule"].items():
        want = cfg.switch_iteration + cfg.stage2_iterations if key == "total_iterations" else getattr(cfg, key)
        assert want == value, key
    ck = torch.load(REPO / "checkpoints" / "training" / "lean.pt", map_location="cpu", weights_only=False)
    stored = ck["config"]
    ours = {f.name: getattr(owner, f.name) for owner, f in leaf_fields(cfg)}
    assert stored["model"] == {k: ours[k] for k in stored["model"]}  # the model flags
    for key, value in flat_settings(stored).items():
        if key == "orientation_heuristic":  # the retired flag (now a stage2_reward_weights entry): off in that run
            assert value is False
            continue
        if key not in INVOCATION_FIELDS:
            want = CUDA_DEFAULT_ENVS if key == "num_envs" and ours[key] is None else ours[key]
            assert want == value, key
    for key in ("cuda_graphs", "tf32"):
        assert ours[key] == stored[key], key
