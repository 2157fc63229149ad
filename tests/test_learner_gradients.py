"""lab/analysis/learner_gradients.py: the surrogate's log-std gradient against the Gaussian policy-gradient formula, the
gradient noise scale against synthetic gradients of known mean and covariance, and one tiny CPU measurement on the
committed lean checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import REPO, script
from duetwarp.ppo.models import ActorCritic
from duetwarp.ppo.storage import MiniBatch

SG = script("learner_gradients", REPO / "lab" / "analysis")
LEAN = REPO / "checkpoints" / "training" / "lean.pt"


def _batch(ac: ActorCritic, n: int, gen: torch.Generator) -> tuple[MiniBatch, np.ndarray]:
    """A rollout-policy batch of n samples drawn from ac, with random normalized advantages; also z [n, A]."""
    obs = torch.randn(n, 10, generator=gen)
    critic = torch.randn(n, 14, generator=gen)
    with torch.no_grad():
        mean = ac.act_inference(obs)
        std = ac.std.expand_as(mean)
        z = torch.randn(mean.shape, generator=gen)
        actions = mean + std * z
        lp, _, value = ac.evaluate(obs, critic, actions)
    adv = torch.randn(n, 1, generator=gen)
    adv = (adv - adv.mean()) / adv.std()
    batch = MiniBatch(obs, critic, actions, value.reshape(n, -1), adv, value.reshape(n, -1) + adv,
                      lp.reshape(n, -1), mean, std)
    return batch, z.numpy().astype(np.float64)


def test_log_std_gradients_match_the_gaussian_policy_gradient() -> None:
    """At the rollout policy (ratio 1) d surrogate / d log_std_i = -mean(A (z_i^2 - 1)) (numpy), and the entropy
    term's gradient is -entropy_coef for every action, tanh-squashed ones included."""
    torch.manual_seed(0)
    ac = ActorCritic(10, 14, 8, hidden=(32, 16), init_std=0.3, tanh_last=2)
    with torch.no_grad():
        ac.log_std.copy_(torch.linspace(-3.5, -0.5, 8))
    gen = torch.Generator().manual_seed(1)
    batch, z = _batch(ac, 512, gen)
    g_surr, g_ent, g_w = SG.surrogate_gradients(ac, batch, clip=0.2, entropy_coef=0.03)
    assert g_w.shape == (sum(w.numel() for w in ac.actor.parameters()),) and np.abs(g_w).max() > 0
    adv = batch.advantages.numpy().astype(np.float64)
    expected = -(adv * (z ** 2 - 1.0)).mean(0)
    np.testing.assert_allclose(g_surr, expected, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(g_ent, np.full(8, -0.03), rtol=1e-6)
    # advantages that favour the samples far from the mean ask for more noise: a negative surrogate gradient
    far = torch.as_tensor((z ** 2 - 1.0).mean(1, keepdims=True), dtype=torch.float32)
    g_far, _, _ = SG.surrogate_gradients(ac, batch._replace(advantages=far), clip=0.2, entropy_coef=0.0)
    assert (g_far < 0).all()


def test_summarize_is_the_mean_and_standard_error() -> None:
    """Rollout mean and standard error against hand-computed values."""
    per = np.array([[1.0, 0.0], [3.0, 0.0], [5.0, 3.0]])
    mean, sem = SG.summarize(per)
    np.testing.assert_allclose(mean, [3.0, 1.0])
    np.testing.assert_allclose(sem, [2.0 / np.sqrt(3.0), np.sqrt(3.0) / np.sqrt(3.0)])


def test_noise_scale_recovers_a_known_mean_and_covariance() -> None:
    """Per-rollout means of b samples, g_r = G + N(0, s^2 / b I): the estimators give |G|^2, tr(Sigma) = P s^2 and
    B_simple = P s^2 / |G|^2 within their sampling error, and a zero-mean gradient gives a far larger B_simple."""
    rng = np.random.default_rng(3)
    p, b, r, s2 = 4000, 256, 60, 1.5
    mean = np.full(p, 1.0 / np.sqrt(p))  # |G|^2 = 1
    per = mean + rng.normal(0.0, np.sqrt(s2 / b), (r, p))
    ns = SG.noise_scale(per, b)
    assert ns["grad_sq"] == pytest.approx(1.0, rel=0.1)
    assert ns["trace_sigma"] == pytest.approx(p * s2, rel=0.05)
    assert ns["b_simple"] == pytest.approx(p * s2, rel=0.12)
    assert 0 < ns["b_simple_sem"] < 0.15 * ns["b_simple"]
    assert 0 < ns["grad_sq_sem"] < 0.1  # |G|^2 = 1 is resolved
    assert ns["grad_sq"] > 2 * ns["grad_sq_sem"]
    flat = SG.noise_scale(rng.normal(0.0, np.sqrt(s2 / b), (r, p)), b)
    assert not flat["b_simple"] < 10 * p * s2 and abs(flat["grad_sq"]) < 3 * flat["grad_sq_sem"]
    with pytest.raises(ValueError, match="three rollouts"):
        SG.noise_scale(per[:2], b)


def test_noise_scale_estimators_are_unbiased_with_few_rollouts() -> None:
    """With only 4 rollouts per estimate the two-batch estimators still average to |G|^2 and tr(Sigma) (the naive
    ones, |g_Rb|^2 and b (|g_b|^2 - |g_Rb|^2), would be 25 % off here)."""
    rng = np.random.default_rng(5)
    p, b, r, s2 = 500, 100, 4, 1.0
    mean = np.full(p, 1.0 / np.sqrt(p))
    est = [SG.noise_scale(mean + rng.normal(0.0, np.sqrt(s2 / b), (r, p)), b) for _ in range(200)]
    assert np.mean([e["grad_sq"] for e in est]) == pytest.approx(1.0, rel=0.05)
    assert np.mean([e["trace_sigma"] for e in est]) == pytest.approx(p * s2, rel=0.05)


def test_first_layer_columns_are_the_weight_gradient_columns() -> None:
    """Slicing the flattened actor gradient gives exactly W.grad[:, block] of the first layer, per rollout; the input
    blocks add up to the actors' input widths (31 + 6 + 4 for the arm with both features, 47 for the loco)."""
    torch.manual_seed(2)
    ac = ActorCritic(10, 14, 8, hidden=(6, 5), tanh_last=2)
    per = []
    cols = []
    for _ in range(2):
        x = torch.randn(7, 10)
        ac.zero_grad()
        ac.actor(x).square().sum().backward()
        per.append(torch.cat([w.grad.reshape(-1) for w in ac.actor.parameters()]).numpy())
        cols.append(ac.actor[0].weight.grad[:, 3:7].numpy().copy())
    got = SG.first_layer_columns(np.stack(per), 6, 10, 3, 4)
    np.testing.assert_array_equal(got, np.stack(cols).reshape(2, -1))
    assert sum(w for _, w in SG.input_blocks("arm", fk=True, error=True)) == 41
    assert sum(w for _, w in SG.input_blocks("arm", fk=False, error=False)) == 31
    assert sum(w for _, w in SG.input_blocks("loco", fk=True, error=True)) == 47
    # the original recipe's inputs: the arm's FK EE position after its FK features, the loco's EE target after its
    # observation (the model's widths: policy_io.build_algorithm)
    from duetwarp.learning.policy_io import LOCO_TARGET_DIM
    from duetwarp.ppo.arm_fk import feature_dim
    arm = SG.input_blocks("arm", fk=True, error=False, position=True)
    assert sum(w for _, w in arm) == 31 + feature_dim(fk=True, error=False, position=True) == 40
    assert arm[-1] == ("fk_ee_position (feature)", 3)
    loco = SG.input_blocks("loco", fk=True, error=False, position=True, loco_target=True)
    assert sum(w for _, w in loco) == 47 + LOCO_TARGET_DIM == 56
    assert [b for b, _ in loco[-2:]] == ["ee_target_lpy (target)", "ee_target_6d (target)"]


def test_explained_variance_by_hand() -> None:
    """A perfect critic explains 1, a constant one 0, values off by a noise of half the returns' variance 0.5."""
    ret = np.array([1.0, -1.0, 1.0, -1.0])
    assert SG.explained_variance(ret, ret) == 1.0
    assert SG.explained_variance(ret, np.zeros(4)) == 0.0
    assert SG.explained_variance(ret, ret + np.sqrt(0.5) * np.array([1.0, 1.0, -1.0, -1.0])) == pytest.approx(0.5)


@pytest.mark.skipif(not LEAN.is_file(), reason="needs the committed lean checkpoint")
def test_measures_both_learners_of_the_committed_checkpoint(tmp_path: Path) -> None:
    """Three 4-env rollouts on the CPU with the arm's σ halved and the orientation-error input added: per learner
    one row per action, the loco's own std and half the arm's, the entropy term -0.01 per action (the checkpoint's
    coefficient), finite gradients that differ between rollouts, input blocks that tile the actor's input."""
    out = tmp_path / "g"
    assert SG.main(["--checkpoint", str(LEAN), "--num-envs", "4", "--rollouts", "3", "--warmup", "0",
                    "--arm-std-scale", "0.5", "--arm-orientation-error", "--out", str(out), "--quiet"]) == 0
    res = json.loads((out / "learner_gradients.json").read_text())
    ck = torch.load(LEAN, map_location="cpu", weights_only=False)
    assert res["iteration"] == ck["iteration"]
    for name, count in (("loco", 12), ("arm", 8)):
        d = res["learners"][name]
        log_std = ck["policies"][name]["model"]["log_std"].double().numpy()
        np.testing.assert_allclose(d["std"], np.exp(log_std) * (0.5 if name == "arm" else 1.0), rtol=1e-6)
        assert len(d["actions"]) == count and np.allclose(d["entropy_grad"], -0.01)
        per = np.asarray(d["per_rollout"])
        assert per.shape == (3, count) and np.isfinite(per).all() and not np.allclose(per[0], per[1])
        assert d["noise_scale"]["samples_per_rollout"] == 4 * 24 and d["noise_scale"]["trace_sigma"] > 0
        blocks = d["input_blocks"]
        assert blocks[0]["columns"][0] == 0 and all(a["columns"][1] == b["columns"][0]
                                                    for a, b in zip(blocks, blocks[1:]))
    assert res["learners"]["arm"]["actions"][-2:] == ["guidance pitch", "guidance roll"]
    arm_blocks = res["learners"]["arm"]["input_blocks"]  # widened by the zero-weighted orientation-error input
    assert res["arm_orientation_error"] and arm_blocks[-1]["block"] == "orientation_error (feature)"
    assert arm_blocks[-1]["columns"] == [37, 41] and arm_blocks[-1]["weights"] == 4 * 512
    assert res["learners"]["loco"]["actions"][0] == "FR_hip_joint"
    md = (out / "learner_gradients.md").read_text()
    assert "| arm_joint1 |" in md and "## Gradient noise scale" in md and "## Critics" in md
    assert all(-1.0 < res["learners"][n]["value_explained_variance"] <= 1.0 for n in ("loco", "arm"))


@pytest.mark.skipif(not LEAN.is_file(), reason="needs the committed lean checkpoint")
def test_bad_input_is_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A missing checkpoint, a non-empty output folder, a bad std scale and a unified checkpoint stop before any
    work with one error line, rc 2."""
    with pytest.raises(SystemExit) as exc:
        SG.main(["--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "no such file" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(SystemExit) as exc:
        SG.main(["--checkpoint", str(LEAN), "--out", str(tmp_path / "full")])
    assert exc.value.code == 2 and "not empty" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        SG.main(["--checkpoint", str(LEAN), "--arm-std-scale", "0", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "--arm-std-scale > 0" in capsys.readouterr().err
    ck = torch.load(LEAN, map_location="cpu", weights_only=False)
    torch.save({**ck, "variant": "unified"}, tmp_path / "unified.pt")
    assert SG.main(["--checkpoint", str(tmp_path / "unified.pt"), "--out", str(tmp_path / "u")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: learner_gradients.py measures the cooperative learners (loco, arm); "
                   f"{tmp_path / 'unified.pt'} is a unified checkpoint"] and not (tmp_path / "u").exists()
