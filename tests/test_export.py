"""Export: TorchScript / ONNX equal the PyTorch policy, target math equals a numpy reference, sidecar, errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from duetwarp.deployment import export as E
from duetwarp.config import TrainConfig
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.tables.robot_spec import get_robot
from duetwarp.checkpoint import (CHECKPOINT_FORMAT, CheckpointError, env_config_to_dict, file_sha256,
                                 save_checkpoint)
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.learning.policy_io import build_policies, policy_meta

SPEC = get_robot("go1_arx5")
ATOL = 1e-5
"""Exported outputs must equal the PyTorch policy's to 1e-5 (absolute)."""
SAT_RAW_REL = 2e-6
"""Saturating test nets (head weights x60, |a| up to ~20): their raw actions are compared with an absolute
tolerance of SAT_RAW_REL * max|a| (~16 float32 ulps of the largest action: ONNX Runtime sums the 1024-wide
dot products in another order than torch). Their targets and guidance, the deployed quantities, still use ATOL."""


def _make_checkpoint(tmp: Path, variant: str, *, normalize: bool, seed: int = 0, saturate: bool = False
                     ) -> tuple[Path, object]:
    """Checkpoint of a fresh learner (optionally fitted normalizer / saturating heads), like Runner's payload."""
    torch.manual_seed(seed)
    cfg = TrainConfig.from_settings(variant=variant, normalize_obs=normalize, num_envs=1, device="cpu")
    alg = build_policies(variant, torch.device("cpu"), cfg)
    models = [alg.loco.actor_critic, alg.arm.actor_critic] if variant in E.COOPERATIVE_VARIANTS else [alg.actor_critic]
    with torch.no_grad():
        for m in models:
            if saturate:  # large outputs so that the +-10 action clip, joint limits and guidance clip engage
                for lin in [m.actor[-1]] if hasattr(m, "actor") else [m.leg_head, m.arm_head]:
                    lin.weight.mul_(60.0)
            if normalize:
                x = torch.randn(500, m.num_actor_obs) * 2.0 + 0.5
                m.update_normalizers(x, torch.randn(500, m.num_critic_obs))
    payload = {"format": CHECKPOINT_FORMAT, "robot": SPEC.name, "variant": variant, "num_envs": 1, "world_size": 1,
               "iteration": 7, "stage": 2, "config": dataclasses.asdict(cfg), "meta": policy_meta(SPEC.name, variant),
               "policies": alg.state_dict(), "rng": {}, "env_config": env_config_to_dict(EnvConfig())}
    path = save_checkpoint(tmp / f"{variant}{'_sat' if saturate else ''}.pt", payload, "lean")
    alg.eval_mode()
    return path, alg


def _reference(alg, variant: str, lo: torch.Tensor, ao: torch.Tensor) -> list[np.ndarray]:
    """Expected outputs: the learner's own deterministic actions + a numpy transcription of apply_actions_kernel."""
    cfg = EnvConfig()
    with torch.no_grad():
        if variant in E.COOPERATIVE_VARIANTS:
            leg_a = alg.loco.act_inference(lo).numpy().astype(np.float64)
            arm_a = alg.arm.act_inference(ao).numpy().astype(np.float64)
        else:
            a = alg.act_inference(torch.cat([lo, ao], 1)).numpy().astype(np.float64)
            leg_a, arm_a = a[:, :12], np.concatenate([a[:, 12:], np.zeros((len(a), 2))], 1)
    scale = np.array([0.125, 0.25, 0.25] * 4)  # hip 0.25 * 0.5, thigh and calf 0.25
    leg_t = np.clip(np.asarray(SPEC.default_leg_q) + scale * np.clip(leg_a, -10, 10), SPEC.leg_q_lower,
                    SPEC.leg_q_upper)
    arm_t = np.clip(np.asarray(SPEC.default_arm_q) + 0.25 * np.clip(arm_a[:, :6], -10, 10), SPEC.arm_q_lower,
                    SPEC.arm_q_upper)
    guid = np.stack([np.clip(0.4 * arm_a[:, 6], -0.3, 0.4), np.clip(0.4 * arm_a[:, 7], -0.4, 0.4)], 1)
    # the constants used above
    assert cfg.actions.guidance_pitch_clip == (-0.3, 0.4) and cfg.actions.leg_action_scale == 0.25
    return [leg_t, arm_t, guid, leg_a, arm_a]


@pytest.fixture(scope="module", params=[("roboduet", True, False), ("unified", False, False),
                                        ("roboduet", False, True), ("unified", True, True)],
                ids=["cooperative", "unified", "cooperative-saturating", "unified-saturating"])
def exported(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    """(variant, learner, checkpoint path, export paths, saturating) for cooperative and unified checkpoints."""
    variant, normalize, saturate = request.param
    tmp = tmp_path_factory.mktemp(variant)
    path, alg = _make_checkpoint(tmp, variant, normalize=normalize, saturate=saturate)
    paths = E.export(path, tmp / "out")
    return variant, alg, path, paths, saturate


def _obs(batch: int, seed: int, scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random raw observations."""
    g = torch.Generator().manual_seed(seed)
    return torch.randn(batch, 47, generator=g) * scale, torch.randn(batch, 31, generator=g) * scale


def test_exported_files_match_pytorch_policy(exported) -> None:
    """TorchScript and ONNX Runtime outputs equal the learner's actions and the numpy target reference."""
    variant, alg, ck_path, paths, saturate = exported
    for batch, seed in ((1, 1), (37, 2)):  # dynamic batch
        lo, ao = _obs(batch, seed, scale=2.0)
        ref = _reference(alg, variant, lo, ao)
        ts = E.run_exported(paths["torchscript"], lo, ao)["torchscript"]
        ox = E.run_exported(paths["onnx"], lo, ao)["onnx"]
        policy, _ = E.load_deploy_policy(ck_path)
        with torch.no_grad():
            mod = list(policy(lo, ao))
        for name, r, a, b, c in zip(E.OUTPUT_NAMES, ref, mod, ts, ox):
            assert a.shape == r.shape, name
            raw = name.endswith("actions")
            tol = SAT_RAW_REL * max(1.0, float(np.abs(r).max())) if (saturate and raw) else ATOL
            for got, who in ((a, "module"), (b, "torchscript"), (c, "onnx")):
                np.testing.assert_allclose(got.numpy(), r, atol=tol, rtol=0, err_msg=f"{variant} {name} {who}")
    if not saturate:
        return
    # the clips really engaged (otherwise the reference would not test them)
    lo, ao = _obs(256, 3, scale=2.0)
    leg_t, arm_t, guid, leg_a, arm_a = _reference(alg, variant, lo, ao)
    assert np.abs(leg_a).max() > 10.0
    assert np.isclose(leg_t, SPEC.leg_q_lower).any() or np.isclose(leg_t, SPEC.leg_q_upper).any()
    if variant in E.COOPERATIVE_VARIANTS:
        assert np.isclose(guid[:, 0], -0.3).any() and np.abs(arm_a[:, 6:]).max() <= 1.0  # tanh guidance head
    else:
        assert np.all(guid == 0.0) and np.all(arm_a[:, 6:] == 0.0)


def test_sidecar_contents(exported) -> None:
    """Sidecar: robot/variant, joint order and numbers from the spec, scales, layouts, dt, hashes, wiring note."""
    variant, _, ck_path, paths, saturate = exported
    meta = json.loads(paths["sidecar"].read_text())
    assert meta["robot"] == "go1_arx5" and meta["variant"] == variant
    assert meta["cooperative"] == (variant in E.COOPERATIVE_VARIANTS)
    assert meta["checkpoint_sha256"] == file_sha256(ck_path)
    for key in ("torchscript", "onnx"):
        assert meta["files"][key]["sha256"] == file_sha256(paths[key])
    j = meta["joints"]
    assert j["order"] == list(SPEC.leg_joint_names + SPEC.arm_joint_names + SPEC.gripper_joint_names)
    assert j["order"][:3] == ["FR_hip_joint", "FR_thigh_joint", "FR_calf_joint"]
    assert j["kp"][:12] == [35.0] * 12 and j["kd"][12:18] == list(SPEC.arm_kd)
    assert j["effort_limit"][2] == 35.55 and j["default_q"][:3] == [-0.1, 0.8, -1.5]
    a = meta["actions"]
    assert a["leg_scale"] == [0.125, 0.25, 0.25] * 4 and a["arm_scale"] == 0.25 and a["clip_actions"] == 10.0
    assert a["guidance_pitch_clip"] == [-0.3, 0.4] and a["guidance_roll_clip"] == [-0.4, 0.4]
    assert meta["policy_dt_s"] == pytest.approx(0.02)
    assert sum(b["size"] for b in meta["inputs"]["loco_obs"]["layout"]) == 47
    assert sum(b["size"] for b in meta["inputs"]["arm_obs"]["layout"]) == 31
    assert all("unit" in b for b in meta["inputs"]["arm_obs"]["layout"])
    assert meta["outputs"]["guidance"]["into_next_loco_obs_index"] == [29, 30]
    assert "t+1" in meta["guidance_wiring"] and "t-1" in meta["guidance_wiring"]
    assert meta["verification"]["max_abs_diff_torchscript"] == 0
    assert meta["verification"]["max_abs_diff_onnx"] < (1e-4 if saturate else ATOL)


def test_deploy_policy_returns_the_actions_the_next_observation_carries(tmp_path: Path) -> None:
    """With store_clipped_actions the module's leg/arm actions are clip(a, +-10) (what the env feeds back, the
    original recipe), without it the raw ones; the targets and guidance are the same either way; the sidecar says
    which."""
    from duetwarp.checkpoint import load_checkpoint

    path, alg = _make_checkpoint(tmp_path, "roboduet", normalize=False, saturate=True)
    ck = load_checkpoint(path)
    lo, ao = _obs(64, 9)
    raw = _reference(alg, "roboduet", lo, ao)
    assert (np.abs(raw[3]) > 10).any() and (np.abs(raw[4]) > 10).any()  # the clip binds
    for store in (False, True):
        cfg = EnvConfig().replace(store_clipped_actions=store)
        policy = E.deploy_policy_from_checkpoint(ck, cfg)
        with torch.no_grad():
            out = [o.numpy().astype(np.float64) for o in policy(lo, ao)]
        for got, want in zip(out[:3], raw[:3]):
            np.testing.assert_allclose(got, want, atol=ATOL)
        for got, want in zip(out[3:], raw[3:]):
            want = np.clip(want, -10, 10) if store else want
            np.testing.assert_allclose(got, want, atol=SAT_RAW_REL * np.abs(raw[3:][0]).max() + ATOL)
        meta = E.sidecar(ck, SPEC, "sha", cfg)
        assert meta["actions"]["store_clipped_actions"] is store
        assert meta["outputs"]["leg_actions"]["notes"].startswith("clipped" if store else "raw")


def test_shipped_checkpoint_deploy_policy() -> None:
    """The H100 checkpoint loads into a DeployPolicy whose actions equal its learner's on realistic observations."""
    path = Path(__file__).resolve().parents[1] / "checkpoints" / "training" / "lean.pt"
    policy, ck = E.load_deploy_policy(path)
    alg = E.policies_from_checkpoint(ck)
    lo, ao = _obs(16, 4, scale=0.3)
    with torch.no_grad():
        out = policy(lo, ao)
        torch.testing.assert_close(out[3], alg.loco.act_inference(lo), atol=ATOL, rtol=0)
        torch.testing.assert_close(out[4], alg.arm.act_inference(ao), atol=ATOL, rtol=0)
    scripted = torch.jit.script(policy)
    for a, b in zip(out, scripted(lo, ao)):
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_cli_and_errors(tmp_path: Path, capsys) -> None:
    """CLI writes the three files; missing, corrupt, foreign and mismatched checkpoints give one-line errors, rc 2."""
    path, _ = _make_checkpoint(tmp_path, "cooperated", normalize=False, seed=1)
    assert E.main([str(path), "--out", str(tmp_path / "x"), "--no-verify"]) == 0
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["policy.json", "policy.onnx", "policy.ts"]
    capsys.readouterr()
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(path.read_bytes()[:1000])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": 1}, foreign)
    wrong = tmp_path / "wrong.pt"
    ck = torch.load(path, weights_only=False)
    ck["variant"] = "unified"  # cooperative weights labelled unified
    torch.save(ck, wrong)
    for p, needle in ((tmp_path / "missing.pt", "not found"), (bad, "corrupt"), (foreign, "not a duetwarp"),
                      (wrong, "do not fit")):
        assert E.main([str(p), "--out", str(tmp_path / "y")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error:") and needle in err and "\n" not in err, err
    with pytest.raises(CheckpointError):
        E.load_deploy_policy(tmp_path / "missing.pt")
