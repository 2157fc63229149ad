"""duetwarp.checkpoint: the on-disk format reads without running code, round-trips numpy state exactly, tells its
kinds apart, reads format-1 files through the legacy path, and carries the env config a run trained with."""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from duetwarp.checkpoint import (CHECKPOINT_FORMAT, CheckpointError, checkpoint_kind, decode_arrays, encode_arrays,
                                 env_config_from_checkpoint, env_config_to_dict, load_checkpoint, require_kind,
                                 save_checkpoint)
from duetwarp.simulation.env_config import EVALUATION_PROTOCOL, CommandRanges, EnvConfig, evaluation_env_config
from duetwarp.simulation.env_config import SimConfig


def _payload(**extra) -> dict:
    """A minimal payload of the shape Runner.lean_payload writes (policies as a tensor dict)."""
    return {"robot": "go1_arx5", "variant": "roboduet", "num_envs": 2, "world_size": 1, "iteration": 3, "stage": 2,
            "config": {"recipe": "paper", "recipe_without": ()}, "meta": {},
            "policies": {"loco": {"model": {"w": torch.arange(6.0).reshape(2, 3)}}},
            "env_config": env_config_to_dict(EnvConfig()), **extra}


def _state_arrays() -> dict[str, np.ndarray]:
    """Arrays of every dtype an env state holds (Warp arrays' numpy copies), with awkward shapes."""
    rng = np.random.default_rng(0)
    return {"q": rng.standard_normal((4, 19)).astype(np.float32), "steps": np.arange(4, dtype=np.int32),
            "rng_state": rng.integers(0, 2**32, size=4, dtype=np.uint32), "done": np.array([True, False, True, True]),
            "flags": np.zeros((0, 3), dtype=np.uint8), "dt": np.float64(0.005), "transform": rng.random((4, 7))}


def test_numpy_state_round_trips_exactly_and_loads_weights_only(tmp_path: Path) -> None:
    """A full checkpoint's env state and numpy / Python / torch RNG states come back with the same dtype, shape and
    bytes; the file itself is readable by torch.load(weights_only=True) with no allowlist at all."""
    np.random.seed(5)
    np.random.standard_normal()  # a cached gaussian in numpy's legacy state
    rng = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(), "cuda": None}
    state = _state_arrays()
    path = save_checkpoint(tmp_path / "full.pt", _payload(rng=rng, env_state=state), "full")
    raw = torch.load(path, map_location="cpu", weights_only=True)  # no numpy globals needed
    assert raw["format"] == CHECKPOINT_FORMAT and raw["kind"] == "full"
    ck = load_checkpoint(path)
    assert ck["kind"] == "full" and checkpoint_kind(ck) == "full"
    for k, v in state.items():
        got = ck["env_state"][k]
        assert isinstance(got, np.ndarray) and got.dtype == np.asarray(v).dtype and got.shape == np.shape(v)
        assert got.tobytes() == np.asarray(v).tobytes()
    np.random.set_state(ck["rng"]["numpy"])  # restores: the next draws equal those after the saved state
    a = np.random.standard_normal(3)
    np.random.set_state(rng["numpy"])
    assert np.array_equal(a, np.random.standard_normal(3))
    random.setstate(ck["rng"]["python"])
    assert ck["rng"]["python"] == rng["python"]
    assert torch.equal(ck["rng"]["torch"], rng["torch"])
    back = decode_arrays(encode_arrays({"t": (np.arange(3, dtype=np.int64), [np.float32(2.5)])}))
    assert back["t"][0].dtype == np.int64 and back["t"][1][0].dtype == np.float32 and isinstance(back["t"], tuple)


def test_a_pickle_carrying_a_payload_is_refused_without_running_it(tmp_path: Path) -> None:
    """A file whose unpickling would create a marker file (as any code could run) is refused with one line and the
    marker never appears; the same file read the unsafe way does create it (the payload is live)."""
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    evil = tmp_path / "evil.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "kind": "lean", "policies": {}, "x": Payload()}, evil)
    with pytest.raises(CheckpointError, match="refused") as info:
        load_checkpoint(evil)
    assert "\n" not in str(info.value) and not marker.exists()
    torch.load(evil, weights_only=False)  # the reference: unpickling for real runs the payload
    assert marker.exists()


def test_format_1_files_read_through_the_legacy_path(tmp_path: Path) -> None:
    """A file as duetwarp wrote before 2026-12-24 (format 1: numpy arrays pickled as such, lean / policy_only flags)
    loads with weights_only and the numpy allowlist; its kind comes from the flags; the legacy allowlist still
    refuses anything that is not an array."""
    old = {"format": 1, "lean": True, "robot": "go1_arx5", "variant": "roboduet", "iteration": 2, "stage": 2,
           "config": {"recipe": "original"}, "policies": {"w": torch.ones(2)},
           "rng": {"numpy": np.random.get_state()}, "arr": np.arange(5, dtype=np.uint32)}
    path = tmp_path / "old.pt"
    torch.save(old, path)
    with pytest.raises(Exception):  # the plain safe load does not read numpy arrays
        torch.load(path, weights_only=True)
    ck = load_checkpoint(path)
    assert ck["kind"] == "lean" and ck["arr"].dtype == np.uint32 and np.array_equal(ck["arr"], np.arange(5))
    torch.save({**old, "policy_only": True}, path)
    assert load_checkpoint(path)["kind"] == "weights"
    del old["lean"]
    old["env_state"] = {"a": np.zeros(2)}
    torch.save(old, path)
    assert load_checkpoint(path)["kind"] == "full"


def test_kinds_versions_and_bad_files(tmp_path: Path) -> None:
    """require_kind names what a kind cannot do; a newer format, a non-duetwarp dict and a truncated file are
    refused with one line each; encode_checkpoint refuses a payload without its env config."""
    lean = load_checkpoint(save_checkpoint(tmp_path / "lean.pt", _payload(), "lean"))
    weights = load_checkpoint(save_checkpoint(tmp_path / "w.pt", _payload(), "weights"))
    assert (lean["kind"], weights["kind"]) == ("lean", "weights")
    assert weights["lean"] and weights["policy_only"]  # format-1 readers' flags stay
    require_kind(lean, "lean.pt", ("full", "lean"), "--init-from")
    with pytest.raises(CheckpointError, match="--resume: it is lean"):
        require_kind(lean, "lean.pt", ("full",), "--resume")
    with pytest.raises(CheckpointError, match="shipped policy"):
        require_kind(weights, "w.pt", ("full", "lean"), "--init-from")
    torch.save({"format": CHECKPOINT_FORMAT + 1, "policies": {}}, tmp_path / "new.pt")
    with pytest.raises(CheckpointError, match="newer than this duetwarp reads"):
        load_checkpoint(tmp_path / "new.pt")
    torch.save({"weights": torch.ones(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a duetwarp checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    data = (tmp_path / "lean.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "cut.pt")
    with pytest.raises(ValueError, match="env_config"):
        save_checkpoint(tmp_path / "x.pt", {k: v for k, v in _payload().items() if k != "env_config"}, "lean")
    with pytest.raises(ValueError, match="env_state"):
        save_checkpoint(tmp_path / "x.pt", _payload(), "full")


def test_env_config_round_trips_and_old_files_get_defaults_and_recipe(tmp_path: Path, capsys) -> None:
    """A non-default EnvConfig (nested sim and ranges, tuples, the reward-weight pairs) comes back equal from a
    checkpoint; unknown settings are refused; a file without one gets today's defaults plus its recipe's env
    overrides (original: l up to 0.77 m) and one warning per file; env_defaults ignores a stored one."""
    cfg = EnvConfig().replace(arm_action_scale=0.5, guidance_pitch_clip=(-0.2, 0.3), sim=SimConfig(decimation=2),
                    ranges=CommandRanges(l=(0.25, 0.6)), stage2_reward_weights=(("arm_guidance", 0.0),),
                    reverse_pitch_termination=True)
    ck = load_checkpoint(save_checkpoint(tmp_path / "c.pt", _payload(env_config=env_config_to_dict(cfg)), "lean"))
    assert env_config_from_checkpoint(ck) == cfg
    assert env_config_from_checkpoint(ck, env_defaults=True) == EnvConfig()
    bad = {**ck, "env_config": {**ck["env_config"], "warp_drive": 1}}
    with pytest.raises(CheckpointError, match="unknown EnvConfig setting"):
        env_config_from_checkpoint(bad)
    old = {k: v for k, v in ck.items() if k != "env_config"}
    old["config"] = {"recipe": "original", "recipe_without": []}
    got = env_config_from_checkpoint(old, source="old.pt")
    assert got.commands.ranges.l[1] == pytest.approx(0.77) and got.resets.reverse_pitch_termination
    env_config_from_checkpoint(old, source="old.pt")
    assert capsys.readouterr().err.count("carries no env config") == 1


def test_evaluation_keeps_the_trained_interface_and_sets_the_protocol() -> None:
    """evaluation_env_config keeps what the policy trained with (action scales, clips, control) and sets exactly
    EVALUATION_PROTOCOL and the seed over it."""
    trained = EnvConfig().replace(arm_action_scale=0.5, clip_actions=5.0, randomize=True, push_interval_s=8.0,
                        reverse_pitch_termination=True, random_initial_episode_step=True,
                        init_arm_joint_scale=(0.5, 1.5), stage2_reward_weights=(("arm_guidance", 0.0),), seed=9)
    ev = evaluation_env_config(trained, seed=3, episode_length_s=30.0)
    assert (ev.actions.arm_action_scale, ev.actions.clip_actions, ev.seed, ev.resets.episode_length_s) == (
        0.5, 5.0, 3, 30.0)
    got, before = ev.settings(), trained.settings()
    for name, value in EVALUATION_PROTOCOL.items():
        assert got[name] == value
    changed = {name for name in got if got[name] != before[name]}
    assert changed == set(EVALUATION_PROTOCOL) | {"seed", "episode_length_s"}


def test_export_takes_the_action_constants_from_the_checkpoint(tmp_path: Path) -> None:
    """The deployable module scales arm actions by the checkpoint's stored arm_action_scale (0.5 here, default
    0.25): its arm targets move twice as far from the default pose as with --env-defaults."""
    from duetwarp.config import TrainConfig
    from duetwarp.deployment.export import deploy_policy_from_checkpoint, sidecar
    from duetwarp.tables.obs_layout import ARM_OBS_DIM, LOCO_OBS_DIM
    from duetwarp.learning.policy_io import build_policies, policy_meta
    from duetwarp.tables.robot_spec import get_robot

    torch.manual_seed(0)
    tcfg = TrainConfig(variant="roboduet", num_envs=1, device="cpu")
    alg = build_policies("roboduet", torch.device("cpu"), tcfg)
    payload = _payload(config=dataclasses.asdict(tcfg), meta=policy_meta("go1_arx5", "roboduet"),
                       policies=alg.state_dict(),
                       env_config=env_config_to_dict(EnvConfig().replace(arm_action_scale=0.5)))
    ck = load_checkpoint(save_checkpoint(tmp_path / "c.pt", payload, "lean"))
    stored = deploy_policy_from_checkpoint(ck)
    default = deploy_policy_from_checkpoint(ck, EnvConfig())
    lo, ao = torch.randn(3, LOCO_OBS_DIM), torch.randn(3, ARM_OBS_DIM)
    with torch.no_grad():
        a, b = stored(lo, ao)[1] - stored.default_arm_q, default(lo, ao)[1] - default.default_arm_q
    inside = (b.abs() > 1e-4) & ((default(lo, ao)[1] - default.arm_q_upper).abs() > 1e-3)
    assert int(inside.sum()) > 3  # enough arm targets strictly inside the limits to compare
    assert torch.allclose(a[inside], 2.0 * b[inside], atol=1e-5)
    assert stored.arm_scale == 0.5 and default.arm_scale == 0.25
    meta = sidecar(ck, get_robot("go1_arx5"), "sha")
    assert meta["env_config"]["actions"]["arm_action_scale"] == 0.5 and meta["env_config_source"] == "checkpoint"
    assert (meta["robot"], meta["variant"]) == ("go1_arx5", "roboduet")
    assert meta["model"] == dataclasses.asdict(tcfg.model)  # the inputs the actors were built with
