"""TrainConfig's nested sections (PPOConfig, ModelConfig): flat keyword arguments, CLI flags under their old names,
resume settings from nested and older flat checkpoint configs, the model settings a checkpoint was trained with."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from duetwarp.cli import parse_dataclass
from duetwarp.config import ModelConfig, PPOConfig, TrainConfig, flat_settings, is_cooperative, is_two_stage
from duetwarp.learning.policy_io import model_config_from_checkpoint
from duetwarp.learning.resume import inherit_settings

REPO = Path(__file__).resolve().parents[1]


def test_variant_predicates() -> None:
    assert [is_cooperative(v) for v in ("roboduet", "cooperated", "two_stage", "unified")] == [1, 1, 0, 0]
    assert [is_two_stage(v) for v in ("roboduet", "cooperated", "two_stage", "unified")] == [1, 0, 1, 0]
    assert TrainConfig(variant="cooperated").cooperative and not TrainConfig(variant="cooperated").two_stage


def test_flat_keywords_reach_the_nested_sections() -> None:
    cfg = TrainConfig.from_settings(lr=1e-3, epochs=2, normalize_obs=True, seed=3)
    assert cfg.ppo == PPOConfig(lr=1e-3, epochs=2) and cfg.model == ModelConfig(normalize_obs=True) and cfg.seed == 3
    assert TrainConfig.from_settings(ppo=PPOConfig(clip=0.1), clip=0.3).ppo.clip == 0.3
    assert dataclasses.replace(cfg, seed=4).ppo.lr == 1e-3


def test_cli_keeps_the_flat_flag_names() -> None:
    cfg, given, _ = parse_dataclass(TrainConfig, ["--lr", "0.001", "--epochs", "2", "--mini-batches", "3", "--clip",
                                                  "0.1", "--entropy-coef", "0.02", "--normalize-obs", "--hidden",
                                                  "64", "32"], prog="train.py")
    assert (cfg.ppo.lr, cfg.ppo.epochs, cfg.ppo.mini_batches, cfg.ppo.clip, cfg.ppo.entropy_coef) == (
        0.001, 2, 3, 0.1, 0.02)
    assert cfg.model.normalize_obs and cfg.model.hidden == [64, 32]
    assert given == {"lr", "epochs", "mini_batches", "clip", "entropy_coef", "normalize_obs", "hidden"}


def test_resume_settings_from_nested_and_flat_configs() -> None:
    nested = dataclasses.asdict(TrainConfig.from_settings(lr=2e-4, epochs=3, normalize_obs=True))
    flat = flat_settings(nested)
    assert "ppo" not in flat and flat["lr"] == 2e-4 and flat["normalize_obs"] is True
    for stored in (nested, flat):  # a checkpoint of this code, one of the flat-config code before it
        cfg = TrainConfig.from_settings(epochs=7)
        taken = inherit_settings(cfg, {"config": stored, "robot": "go1_arx5", "variant": "roboduet",
                                       "num_envs": 8}, given={"epochs"})
        assert (cfg.ppo.lr, cfg.ppo.epochs, cfg.model.normalize_obs, cfg.num_envs) == (2e-4, 7, True, 8)
        assert set(taken) == {"lr", "normalize_obs", "num_envs"}


FLAT_CONFIG = {'robot': 'go1_arx5', 'variant': 'roboduet', 'device': 'auto', 'num_envs': 4096, 'seed': 0,
               'run_dir': '/tmp/duet_run', 'resume': None, 'init_from': None, 'max_minutes': 5.0,
               'stage1_iterations': 600, 'stage2_iterations': 40000, 'blend_iterations': 0, 'steps_per_env': 24,
               'epochs': 5, 'mini_batches': 4, 'lr': 0.0005, 'desired_kl': 0.01, 'clip': 0.2, 'gamma': 0.99,
               'lam': 0.95, 'entropy_coef': 0.01, 'max_grad_norm': 1.0, 'normalize_obs': False, 'save_interval': 200,
               'log_interval': 50, 'tensorboard': False, 'randomize': True, 'cuda_graphs': True, 'tf32': False,
               'max_iterations': None}
"""The config of a checkpoint written by the flat-config code (2026-12-16, chunk 2 of the RoboDuet run), verbatim."""


def test_model_config_of_a_flat_checkpoint() -> None:
    """A flat checkpoint config gives the ModelConfig defaults plus its flat model settings; a nested one its
    'model' section (the committed lean checkpoint is nested since 2026-12-16)."""
    import torch

    assert model_config_from_checkpoint({"config": FLAT_CONFIG}) == ModelConfig(normalize_obs=False)
    assert model_config_from_checkpoint({"config": dict(FLAT_CONFIG, normalize_obs=True)}) == ModelConfig(
        normalize_obs=True)
    ck = torch.load(REPO / "checkpoints/training/lean.pt", map_location="cpu", weights_only=False)
    assert "model" in ck["config"]
    assert model_config_from_checkpoint(ck) == ModelConfig(**ck["config"]["model"])


def test_train_config_has_its_real_signature_and_from_settings_takes_leaf_names() -> None:
    """TrainConfig's __init__ is the dataclass's own (what an IDE shows): its fields, the sections whole; flat leaf
    names of the sections go through TrainConfig.from_settings, which routes them (and refuses an unknown one)."""
    import inspect

    params = inspect.signature(TrainConfig).parameters
    assert "ppo" in params and "model" in params and "lr" not in params and "arm_fk_orientation" not in params
    with pytest.raises(TypeError):
        TrainConfig(lr=1e-3)
    cfg = TrainConfig.from_settings(lr=1e-3, arm_fk_orientation=True, num_envs=8)
    assert cfg.ppo.lr == 1e-3 and cfg.model.arm_fk_orientation and cfg.num_envs == 8
    with pytest.raises(TypeError):
        TrainConfig.from_settings(no_such_setting=1)


def test_an_old_orientation_heuristic_flag_resumes_as_its_weight_entry() -> None:
    """A checkpoint config of before 2026-12-24 with orientation_heuristic=True continues with the entry it stood
    for (orientation_heuristic=-2.0) unless the run already names that term; a False flag adds nothing."""
    from duetwarp.learning.resume import inherit_settings

    for stored, want in (({"orientation_heuristic": True}, ["orientation_heuristic=-2.0"]),
                         ({"orientation_heuristic": True, "stage2_reward_weights": ["arm_guidance=0"]},
                          ["orientation_heuristic=-2.0", "arm_guidance=0"]),
                         ({"orientation_heuristic": True, "stage2_reward_weights": ["orientation_heuristic=-1"]},
                          ["orientation_heuristic=-1"]),
                         ({"orientation_heuristic": False}, [])):
        cfg = TrainConfig()
        inherit_settings(cfg, {"config": stored}, given=())
        assert cfg.stage2_reward_weights == want, stored


def test_given_reward_weights_change_a_continuations_weights_per_term() -> None:
    """--init-from / --resume with --stage2-reward-weights keeps the checkpoint's entries for the terms not given
    (its recipe's), before the given ones; a given term replaces the stored entry; nothing given keeps the stored list."""
    from duetwarp.learning.resume import inherit_settings

    stored = {"stage2_reward_weights": ["arm_guidance=0", "orientation_heuristic=-2", "ee_tracking=1"]}
    cfg = TrainConfig(stage2_reward_weights=["ee_tracking=0", "ee_tracking_rotation=1"])
    taken = inherit_settings(cfg, {"config": dict(stored)}, given={"stage2_reward_weights"})
    want = ["arm_guidance=0", "orientation_heuristic=-2", "ee_tracking=0", "ee_tracking_rotation=1"]
    assert cfg.stage2_reward_weights == want and taken["stage2_reward_weights"] == want
    assert dict(w for w in cfg.stage2_weight_overrides().items()) == {
        "arm_guidance": 0.0, "orientation_heuristic": -2.0, "ee_tracking": 0.0, "ee_tracking_rotation": 1.0}
    cfg = TrainConfig()
    inherit_settings(cfg, {"config": dict(stored)}, given=())
    assert cfg.stage2_reward_weights == stored["stage2_reward_weights"]


def test_ee_rotation_k_and_tracking_w_reach_the_env_and_are_checked(tmp_path) -> None:
    """--ee-rotation-k and --ee-tracking-w set the EE-tracking rows' k and w in the env a run builds (its RewardParams
    and the run's env config), each on its own; unset, the env's defaults stay; a negative or non-finite value is one
    ValueError naming the flag."""
    from duetwarp.learning.runner import Runner
    from duetwarp.simulation.env_config import RewardConfig

    d = RewardConfig()
    for k, w, want_k, want_w in ((1.3, None, 1.3, d.ee_tracking_w), (None, 4.5, d.ee_rotation_k, 4.5),
                                 (None, None, d.ee_rotation_k, d.ee_tracking_w)):
        cfg = TrainConfig.from_settings(num_envs=2, device="cpu", run_dir=str(tmp_path / f"k{k}w{w}"),
                                        tensorboard=False, ee_rotation_k=k, ee_tracking_w=w,
                                        stage2_reward_weights=["ee_tracking=0", "ee_tracking_rotation=1"])
        r = Runner(cfg, quiet=True)
        assert r.env_cfg.rewards.ee_rotation_k == pytest.approx(want_k)
        assert r.env.reward_params.ee_rotation_k == pytest.approx(want_k)
        assert r.env_cfg.rewards.ee_tracking_w == pytest.approx(want_w)
        assert r.env.reward_params.ee_tracking_w == pytest.approx(want_w)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="ee-rotation-k"):
            TrainConfig.from_settings(ee_rotation_k=bad).validate()
        with pytest.raises(ValueError, match="ee-tracking-w"):
            TrainConfig.from_settings(ee_tracking_w=bad).validate()
