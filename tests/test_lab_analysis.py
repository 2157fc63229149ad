"""lab/analysis/ on the CPU: the research analyses (error breakdown, guidance probe, solver iterations, recipe reward
factors) on hand-made samples, hand-made policies and tiny CPU rollouts."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import run_main, script

REPO = Path(__file__).resolve().parents[1]
ANALYSIS = REPO / "lab" / "analysis"
"""The research analyses."""


def test_error_breakdown_bins_hand_made_samples(tmp_path: Path, capsys) -> None:
    """lab/analysis/error_breakdown.py on four hand-made samples: error means leave the self-collided one out,
    threshold shares count all, bins split at the training-range edges; a file without the arrays is one error."""
    eb = script("error_breakdown", ANALYSIS)
    z = {"err_D": np.array([0.01, 0.02, 0.5, 0.04]), "err_theta": np.array([0.01, 0.2, 0.01, 0.05]),
         "err_zeta": np.array([0.1, 0.2, 0.3, 0.4]), "self_collision": np.array([False, False, True, False]),
         "target_roll": np.array([0.1, 1.5, -1.5, 0.2]), "target_pitch": np.array([0.1, 0.1, 1.2, -1.2]),
         "target_yaw": np.zeros(4), "target_l": np.array([0.25, 0.5, 0.5, 0.75]),
         "target_p": np.array([0.1, 0.1, -1.0, 0.1]), "target_y": np.zeros(4)}
    t = eb.breakdown(z)
    a = t["all"][0][1]
    assert a["n"] == 4 and a["collided"] == 25.0
    assert a["D"] == pytest.approx(0.07 / 3) and a["zeta"] == pytest.approx(0.7 / 3)
    assert (a["D_ok"], a["theta_ok"], a["both_ok"]) == (50.0, 75.0, 25.0)
    (lo_name, lo), (hi_name, hi) = t["|roll| [rad]"]
    assert (lo["n"], hi["n"]) == (2, 2) and lo["D"] == pytest.approx(0.025) and hi["D"] == pytest.approx(0.02)
    assert hi["collided"] == 50.0 and lo_name == "[0.00, 1.41)"
    assert [r["n"] for _, r in t["l [m]"]] == [1, 2, 1]
    np.savez(tmp_path / "s.npz", **z)
    assert eb.main([str(tmp_path / "s.npz"), "--out", str(tmp_path / "b.md")]) == 0
    assert "| [1.41, 1.57) | 2 | 50.0 | 0.020 |" in (tmp_path / "b.md").read_text()
    np.savez(tmp_path / "bad.npz", err_D=z["err_D"])
    rc, errs, _ = run_main(eb.main, [str(tmp_path / "bad.npz")], capsys)
    assert rc == 2 and len(errs) == 1 and "lacks err_theta" in errs[0]


def test_error_breakdown_against_an_earlier_file_compares_on_the_common_sample_set(tmp_path: Path, capsys) -> None:
    """--against: both files' means over the samples neither counts as self-collided (a drop in self-collision must
    not read as worse tracking), the all-sample collision shares beside them; other targets are one error line."""
    eb = script("error_breakdown", ANALYSIS)
    base = {"target_roll": np.zeros(4), "target_pitch": np.zeros(4), "target_yaw": np.zeros(4),
            "target_l": np.array([0.3, 0.4, 0.5, 0.6]), "target_p": np.array([-1.0, 0.1, 0.2, 0.3]),
            "target_y": np.zeros(4), "err_theta": np.array([0.5, 0.1, 0.1, 0.1])}
    early = {**base, "err_D": np.array([0.9, 0.10, 0.20, 0.30]), "err_zeta": np.array([2.0, 0.6, 0.8, 1.0]),
             "self_collision": np.array([True, False, False, True])}
    late = {**base, "err_D": np.array([0.5, 0.08, 0.16, 0.9]), "err_zeta": np.array([1.5, 0.5, 0.7, 0.1]),
            "self_collision": np.array([False, False, False, True])}
    # the evaluation's own means: the later file looks worse in D (it now includes the hard first sample) ...
    assert eb.row(late, np.ones(4, bool))["D"] > eb.row(early, np.ones(4, bool))["D"]
    c = eb.common_sample_means(late, early)
    # ... but on the samples 1 and 2, kept in both, it tracks better
    assert c["n"] == 2 and c["D"] == pytest.approx(0.12) and c["D_earlier"] == pytest.approx(0.15)
    assert c["zeta"] == pytest.approx(0.6) and c["zeta_earlier"] == pytest.approx(0.7)
    assert (c["collided"], c["collided_earlier"]) == (25.0, 50.0)
    np.savez(tmp_path / "early.npz", **early)
    np.savez(tmp_path / "late.npz", **late)
    assert eb.main([str(tmp_path / "late.npz"), "--against", str(tmp_path / "early.npz"), "--robot", "none",
                    "--out", str(tmp_path / "b.md")]) == 0
    assert "| this file | 2 of 4 | 25.0 | 0.1200 | 0.6000 |" in (tmp_path / "b.md").read_text()
    np.savez(tmp_path / "other.npz", **{**early, "target_l": early["target_l"] + 0.1})
    rc, errs, _ = run_main(eb.main, [str(tmp_path / "late.npz"), "--against", str(tmp_path / "other.npz"),
                                     "--robot", "none"], capsys)
    assert rc == 2 and len(errs) == 1 and "different targets" in errs[0]


def test_error_breakdown_by_angle_from_the_default_orientation(tmp_path: Path) -> None:
    """The default-orientation table: its quaternion (x, y, z, w) to matrix step agrees with scipy; targets rotated by
    known angles from a reference land in the right bins; the robot's default EE rotation is a rotation; --robot
    none leaves the table out."""
    from scipy.spatial.transform import Rotation as Rot

    eb = script("error_breakdown", ANALYSIS)
    rng = np.random.default_rng(3)
    q = Rot.random(5, random_state=4).as_quat()
    np.testing.assert_allclose(eb.M.quat_to_matrix(q), Rot.from_quat(q).as_matrix(), atol=1e-12)  # the one it uses
    ref = Rot.from_euler("y", 0.4).as_matrix()
    angles = np.array([0.2, 0.7, 1.2, 1.3, 2.5])
    axes = rng.normal(size=(5, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    targets = Rot.from_matrix(ref) * Rot.from_rotvec(axes * angles[:, None])  # ref then a rotation of each angle
    np.testing.assert_allclose(eb.angle_from(targets.as_matrix(), ref), angles, atol=1e-9)
    z = {"err_D": np.full(5, 0.1), "err_theta": np.full(5, 0.3), "err_zeta": angles * 0.5,
         "self_collision": np.zeros(5, bool), "target_quat": targets.as_quat(),
         **{k: np.zeros(5) for k in ("target_roll", "target_pitch", "target_yaw", "target_p", "target_y")},
         "target_l": np.full(5, 0.5)}
    t = eb.breakdown(z, ref)[eb.DEFAULT_ANGLE_LABEL]
    assert [r["n"] for _, r in t] == [1, 1, 2, 0, 1]
    assert t[2][1]["zeta"] == pytest.approx(0.625)
    # the rotation asked beside ζ: each bin's mean angle, and the share whose ζ exceeds it (none: ζ = angle / 2)
    assert t[2][1]["asked"] == pytest.approx(1.25) and t[2][1]["zeta_above"] == 0.0
    t_above = eb.breakdown({**z, "err_zeta": np.where(angles < 0.5, 0.3, angles * 0.5)}, ref)[eb.DEFAULT_ANGLE_LABEL]
    assert t_above[0][1]["zeta_above"] == 100.0 and t_above[1][1]["zeta_above"] == 0.0
    assert "asked" not in eb.breakdown(z, ref)["l [m]"][0][1]
    assert "| [1.00, 1.50) | 2 | 0.0 | 0.100 | 0.62 | 1.25 | 0 | 0.30 |" in eb.markdown({"t": t})
    assert eb.DEFAULT_ANGLE_LABEL not in eb.breakdown(z)
    R0 = eb.default_ee_rotation("go1_arx5")
    np.testing.assert_allclose(R0.T @ R0, np.eye(3), atol=1e-6)
    assert np.linalg.det(R0) == pytest.approx(1.0, abs=1e-6)
    np.savez(tmp_path / "s.npz", **z)
    assert eb.main([str(tmp_path / "s.npz"), "--robot", "none", "--out", str(tmp_path / "b.md")]) == 0
    assert "default EE orientation" not in (tmp_path / "b.md").read_text()


def test_error_breakdown_axis_gains_recover_a_known_per_axis_gain(tmp_path: Path) -> None:
    """The axis-gain table: an EE that makes 0.5 of each asked yaw (plus an offset), 0.3 of the pitch and 0.9 of
    the roll gets exactly those gains, within and outside the training ranges; a self-collided sample with a wild
    final pose is left out; the Euler part agrees with scipy; the CLI prints the table only with final_rot."""
    from scipy.spatial.transform import Rotation as Rot

    eb = script("error_breakdown", ANALYSIS)
    rng = np.random.default_rng(5)
    n = 400
    rpy = rng.uniform(-0.5 * np.pi, 0.5 * np.pi, (n, 3)) * [1.0, 0.95, 1.0]  # pitch off the gimbal lock
    target = Rot.from_euler("ZYX", np.stack([rpy[:, 2], rpy[:, 1], rpy[:, 0]], 1))
    made = Rot.from_euler("ZYX", np.stack([0.5 * rpy[:, 2] + 0.1, 0.3 * rpy[:, 1], 0.9 * rpy[:, 0]], 1)).as_matrix()
    coll = np.zeros(n, bool)
    coll[0] = True
    made[0] = Rot.from_euler("ZYX", [3.0, -1.4, 2.0]).as_matrix()  # self-collided: not counted
    np.testing.assert_allclose(eb.orientation_angles(made)[1:, :3],
                               Rot.from_matrix(made[1:]).as_euler("ZYX"), atol=1e-9)
    z = {"err_D": np.full(n, 0.1), "err_theta": np.full(n, 0.3), "err_zeta": np.full(n, 0.5),
         "self_collision": coll, "target_quat": target.as_quat(), "final_rot": made,
         "target_roll": rpy[:, 0], "target_pitch": rpy[:, 1], "target_yaw": rpy[:, 2],
         "target_p": np.zeros(n), "target_y": np.zeros(n), "target_l": np.full(n, 0.5)}
    rows = eb.axis_gains(z)
    assert [r[0] for r in rows] == ["all", "within the training ranges", "outside them"]
    assert rows[0][1] == n - 1 and rows[1][1] + rows[2][1] == n - 1 and min(rows[1][1], rows[2][1]) > 50
    for _, _, gains in rows:
        np.testing.assert_allclose(gains[:3], [0.5, 0.3, 0.9], atol=1e-9)
    assert "| all | 399 | 0.50 | 0.30 | 0.90 |" in eb.markdown_gains(rows)
    np.savez(tmp_path / "s.npz", **z)
    assert eb.main([str(tmp_path / "s.npz"), "--robot", "none", "--out", str(tmp_path / "b.md")]) == 0
    assert "pitch gain" in (tmp_path / "b.md").read_text()
    np.savez(tmp_path / "old.npz", **{k: v for k, v in z.items() if k != "final_rot"})
    assert eb.main([str(tmp_path / "old.npz"), "--robot", "none", "--out", str(tmp_path / "o.md")]) == 0
    assert "pitch gain" not in (tmp_path / "o.md").read_text()


def test_error_breakdown_by_target_height_with_the_ground_bound() -> None:
    """Target heights 0.38 + l sin p: a target 0.12 m below the ground has a ground bound of 0.12 m on D, targets
    above the ground none; the bound and the D share leave the self-collided sample out; shares sum to 100."""
    eb = script("error_breakdown", ANALYSIS)
    p = np.array([-np.pi / 2, -np.pi / 2, 0.0, np.arcsin(-0.23 / 0.5), np.pi / 2])
    z = {"err_D": np.array([0.3, 0.9, 0.05, 0.15, 0.1]), "err_theta": np.full(5, 0.5), "err_zeta": np.full(5, 0.5),
         "self_collision": np.array([False, True, False, False, False]),
         "target_l": np.array([0.5, 0.6, 0.5, 0.5, 0.4]), "target_p": p}
    rows = dict(eb.height_breakdown(z, 0.38))  # heights -0.12, -0.22 (collided), 0.38, 0.15, 0.78
    assert [r["n"] for r in rows.values()] == [2, 0, 1, 0, 2]
    below = rows["< 0.0"]
    assert below["bound"] == pytest.approx(0.12) and below["D"] == pytest.approx(0.3) and below["collided"] == 50.0
    assert below["excess"] == pytest.approx(0.18)
    assert rows["[0.1, 0.2)"]["D"] == pytest.approx(0.15) and rows["[0.1, 0.2)"]["bound"] == 0.0
    assert rows[">= 0.3"]["D"] == pytest.approx(0.075)
    total = 0.3 + 0.05 + 0.15 + 0.1
    assert below["D_share"] == pytest.approx(100 * 0.3 / total)
    assert sum(r["D_share"] for r in rows.values() if r["n"]) == pytest.approx(100.0)
    md = eb.markdown_height(list(rows.items()))
    assert "| < 0.0 | 2 | 50.0 | 0.300 | 0.120 | 0.180 |" in md and md.rstrip().endswith("| nan |")
    # the push's minimum trunk heights: a sample at or below 0.26 m fell (self-collided ones count too)
    rows = dict(eb.height_breakdown({**z, "min_base_height": np.array([0.30, 0.20, 0.26, 0.31, 0.1])}, 0.38))
    assert rows["< 0.0"]["fell"] == 50.0 and rows[">= 0.3"]["fell"] == 100.0 and rows["[0.1, 0.2)"]["fell"] == 0.0
    assert np.isnan(rows["[0.0, 0.1)"]["fell"])


def _guidance_checkpoint(tmp_path: Path, guide_pitch_raw: float) -> Path:
    """A roboduet checkpoint whose loco actor outputs 0 (the PD holds the stance) and whose arm actor outputs the
    default arm pose and a constant guidance pitch action tanh(atanh(guide_pitch_raw)) = guide_pitch_raw."""
    import dataclasses
    import math

    from duetwarp.config import TrainConfig
    from duetwarp.checkpoint import CHECKPOINT_FORMAT, env_config_to_dict, save_checkpoint
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.learning.policy_io import build_policies, policy_meta

    cfg = TrainConfig(variant="roboduet", num_envs=1, device="cpu")
    alg = build_policies("roboduet", torch.device("cpu"), cfg)
    with torch.no_grad():
        for m in (alg.loco.actor_critic, alg.arm.actor_critic):
            m.actor[-1].weight.zero_()
            m.actor[-1].bias.zero_()
        alg.arm.actor_critic.actor[-1].bias[6] = math.atanh(guide_pitch_raw)
    payload = {"format": CHECKPOINT_FORMAT, "robot": "go1_arx5", "variant": "roboduet", "num_envs": 1, "world_size": 1,
               "iteration": 1, "stage": 2, "config": dataclasses.asdict(cfg),
               "meta": policy_meta("go1_arx5", "roboduet"), "policies": alg.state_dict(), "rng": {},
               "env_config": env_config_to_dict(EnvConfig())}
    return save_checkpoint(tmp_path / f"guide_{guide_pitch_raw}.pt", payload, "lean")


def test_guidance_probe_reports_the_clipped_command_and_the_target_heights(tmp_path: Path, capsys) -> None:
    """lab/analysis/guidance_probe.py on policies with a constant guidance action: the command it reports is
    0.4 a, clipped to the measured-sign (-0.3, 0.4) (0.625 -> +0.25 nose down; -0.9 -> -0.36 -> -0.3), the same at
    every latitude; heights are 0.38 + 0.55 sin p;
    a missing checkpoint is one error line."""
    gp = script("guidance_probe", ANALYSIS)
    rows = gp.probe(str(_guidance_checkpoint(tmp_path, 0.625)), envs_per_latitude=2, steps=60)
    assert [r["p"] for r in rows] == list(gp.LATITUDES)
    np.testing.assert_allclose([r["h"] for r in rows], 0.38 + 0.55 * np.sin(gp.LATITUDES), atol=1e-9)
    np.testing.assert_allclose([r["cmd"] for r in rows], 0.25, atol=1e-5)
    np.testing.assert_allclose([r["cmd_max"] for r in rows], 0.25, atol=1e-5)
    up = gp.probe(str(_guidance_checkpoint(tmp_path, -0.9)), envs_per_latitude=1, steps=4)
    np.testing.assert_allclose([r["cmd"] for r in up], -0.3, atol=1e-5)
    md = gp.markdown(rows, (-0.3, 0.4))
    assert md.count("\n") == 2 + len(gp.LATITUDES) and "| -1.2 | -0.13 | +0.250 |" in md
    rc, errs, _ = run_main(gp.main, ["--checkpoint", str(tmp_path / "none.pt")], capsys)
    assert rc == 2 and len(errs) == 1 and "no such file" in errs[0]


def test_solver_iterations_statistics_and_a_cpu_batch(tmp_path: Path, capsys) -> None:
    """lab/analysis/solver_iterations.py: its statistics on a hand-made (substeps, worlds) array, then one 4-env CPU
    batch of the shipped policy: one record per policy step of the protocol, iterations between 1 and the cap, the
    slowest world at least the mean; a missing checkpoint or a bad --out is one line and exit code 2."""
    si = script("solver_iterations", ANALYSIS)
    niter = np.array([[1, 2, 20], [1, 1, 3], [2, 20, 20], [1, 1, 1]])
    st = si.iteration_stats(niter, cap=20)
    assert st["mean_niter"] == pytest.approx(73 / 12) and st["mean_slowest_world"] == pytest.approx(44 / 4)
    assert st["max_niter"] == 20 and st["substeps_slowest_at_cap"] == pytest.approx(0.5)
    assert st["world_substeps_at_cap"] == pytest.approx(3 / 12) and st["worlds_ever_at_cap"] == 2
    out = tmp_path / "niter.json"
    assert si.main(["--num-envs", "4", "--mode", "move", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.evaluation.protocol import EvalProtocol

    p = EvalProtocol()
    assert res["recorded_substeps_per_batch"] == round((p.reach_s + p.measure_s + p.push_s) / EnvConfig().policy_dt)
    row = res["batches"][0]
    assert 1.0 <= row["mean_niter"] <= row["mean_slowest_world"] <= row["max_niter"] <= res["cap"] == 20
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["batch"] == 0
    assert si.main(["--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert si.main(["--out", str(tmp_path)]) == 2
    assert "error:" in capsys.readouterr().err


def test_recipe_reward_factors_weigh_one_rollout_both_ways() -> None:
    """lab/analysis/recipe_reward_factors.py: per term, the factor exp(w v) under each recipe's weights from one
    rollout; a term without weight in a recipe has none, the shared terms agree, and the L1 guidance term exists in
    the paper recipe only, the original's arm smoothness terms in the original only."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("rrf", ANALYSIS / "recipe_reward_factors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = mod.measure(str(REPO / "checkpoints" / "training" / "lean.pt"), envs=4, steps=4, warmup=2)
    t = res["terms"]
    assert t["arm_guidance"]["original_arm"] is None and 0.0 < t["arm_guidance"]["paper_arm"] <= 1.0
    assert (t["arm_action_smoothness_1"]["paper_arm"] is None
            and 0.0 < t["arm_action_smoothness_1"]["original_arm"] < 1.0)
    assert t["collision"]["paper_arm"] == t["collision"]["original_arm"]
    assert t["tracking_lin_vel"]["paper_arm"] is None  # positive term, and not in the arm's reward
    for key in ("all_negative_paper_arm", "all_negative_original_arm"):
        assert 0.0 < res[key] <= 1.0


def test_recipe_reward_factors_by_height_uses_the_checkpoints_own_weights(capsys) -> None:
    """--by-height weighs the rollout with the checkpoint's own stage-2 weights: the original recipe's run pays no
    L1 guidance (factor exactly 1) and the paper recipe's shipped policy no orientation heuristic, while the other
    recipe's term costs something; the bands split every recorded step once; an unknown term is one error line."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("rrf", ANALYSIS / "recipe_reward_factors.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    terms = ("arm_guidance", "orientation_heuristic")
    wide = ((-5.0, 0.3), (0.3, 5.0))
    orig = mod.by_height(str(REPO / "checkpoints" / "training" / "original_recipe_lean.pt"), terms=terms, envs=8,
                         steps=6, warmup=2, bands=wide)
    paper = mod.by_height(str(REPO / "checkpoints" / "go1_arx5_roboduet.pt"), terms=terms, envs=8, steps=6,
                          warmup=2, bands=wide)
    for res in (orig, paper):
        assert sum(r["n"] for r in res["bands"]) == 8 * 6
    assert all(r["arm_guidance_arm"] == 1.0 for r in orig["bands"])
    assert any(r["arm_guidance_arm"] < 1.0 for r in paper["bands"])
    assert all(r["orientation_heuristic_arm"] == 1.0 for r in paper["bands"])
    assert "orientation_heuristic=-2" in orig["weights"]
    for r in orig["bands"] + paper["bands"]:
        assert 0.0 < r["all_negative_arm"] <= 1.0 and r["arm_ee_tracking_after_factor"] <= r["ee_tracking"]
    rc = mod.main(["--by-height", "--terms", "no_such_term", "--checkpoint",
                   str(REPO / "checkpoints" / "go1_arx5_roboduet.pt")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error")]
    assert rc == 2 and len(err) == 1 and "no_such_term" in err[0]


def test_ab_compare_lands_arms_and_tabulates_chunks_and_cooperation(tmp_path: Path, capsys) -> None:
    """lab/analysis/ab_compare.py on two hand-made arms: chunk rows in training order (not by folder name) with the
    evaluation means, chunk-to-chunk steps, every N-th metrics row of the last chunk, the chunks' markdown files
    landed and no checkpoint; the cooperation slope is low-target minus high-target base pitch; an existing output
    folder, a single arm or a malformed --arm is one error line."""
    ab = script("ab_compare", ANALYSIS)

    def arm(name: str, zetas: tuple[float, ...]) -> Path:
        for k, z in enumerate(zetas):
            d = tmp_path / name / f"x{9 - k}"  # folder names sort against the training order
            (d / "eval").mkdir(parents=True)
            it = 600 + 100 * (k + 1)
            (d / "progress.json").write_text(json.dumps({"iteration": it, "env_steps": 1000 * (it - 600)}))
            modes = {m: {"D": [0.1 + k, 0.0], "zeta": [z + (m == "move"), 0.0], "survival": [99.0, 0.0],
                         "self_collision": [5.0, 0.0]} for m in ("still", "move")}
            (d / "eval" / "eval.json").write_text(json.dumps({"results": {"default": {"modes": modes}}}))
            (d / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i, "arm/std_tanh": 0.1,
                                                                 "term/ee_tracking": i / 1e3}) + "\n"
                                                     for i in range(601, it + 1)))
            (d / "lean.pt").write_bytes(b"x")
            (d / "note.md").write_text(f"{name} {k}\n")
        return tmp_path / name

    a, b = arm("a", (1.3, 1.0)), arm("b", (1.2, 0.8))
    out = tmp_path / "out"
    rc, err, _ = run_main(ab.main, ["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(out), "--metrics-every", "10"],
                          capsys)
    assert rc == 0 and not err
    text = (out / "summary.md").read_text()
    assert "| a | x9 | 700 | 0 | 0.100 | 0.100 | 1.300 | 2.300 |" in text
    assert "| b | x8 | 800 | 0 | 1.100 | 1.100 | 0.800 | 1.800 |" in text
    assert "| a | x9 → x8 | -0.300 / -0.300 | +1.000 / +1.000 |" in text
    # training means over each chunk's last 100 iterations: ee_tracking = i / 1000 -> mean of 601..700 and 701..800
    assert "| a | x9 | 700 | – | – | 0.6505 |" in text and "| b | x8 | 800 | – | – | 0.7505 |" in text
    rows = [json.loads(ln) for ln in __import__("gzip").open(out / "b" / "metrics_every10.jsonl.gz", "rt")]
    assert [r["iteration"] for r in rows] == list(range(601, 801, 10))
    assert (out / "a" / "x8" / "note.md").read_text() == "a 1\n" and (out / "a" / "x8" / "eval.json").is_file()
    assert not list(out.rglob("*.pt")) and (out / "curves.png").stat().st_size > 1000
    probe_rows = [{"p": -1.2, "h": -0.1, "pitch": 0.3}, {"p": 0.0, "h": 0.4, "pitch": 0.1},
                  {"p": 0.8, "h": 0.8, "pitch": -0.1}]
    assert ab.cooperation_slope(probe_rows) == pytest.approx(0.4)
    # --env-steps-offset adds to one arm's counter (a --init-loco-from run's loco prior) and says so: b's chunks move
    # from 0.1 / 0.2 M to 0.15 / 0.25 M env-steps, so its last one falls outside a's range in the matched table
    assert "| b | x9 | 0 | " in text and "| b | x8 | 0 | " in text  # matched rows without the offset
    out_off = tmp_path / "out_off"
    rc, err, _ = run_main(ab.main, ["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(out_off),
                                    "--env-steps-offset", "b=0.05"], capsys)
    text_off = (out_off / "summary.md").read_text()
    assert rc == 0 and "--env-steps-offset: b +0.05 M" in text_off
    assert "| b | x9 | 0 | " in text_off and "| b | x8 | 0 | " not in text_off
    for argv, msg in ((["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(out)], "exists already"),
                      (["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(tmp_path / "o5"), "--env-steps-offset",
                        "c=59"], "NAME=MILLIONS"),
                      (["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(tmp_path / "o6"), "--env-steps-offset",
                        "b=-1"], "NAME=MILLIONS"),
                      (["--arm", f"a={a}", "--out", str(tmp_path / "o2")], "two or more"),
                      (["--arm", str(a), "--arm", f"b={b}", "--out", str(tmp_path / "o3")], "NAME=DIR"),
                      (["--arm", f"a={a}", "--arm", f"b={b}", "--out", str(tmp_path / "o4"), "--channels"],
                       "needs --probe")):
        rc, err, _ = run_main(ab.main, argv, capsys)
        assert rc == 2 and len(err) == 1 and msg in err[0]
    arms = {"a": [ab.read_chunk(d) for d in ab.chunk_dirs(a)]}
    md = ab.summary_markdown(arms, {}, None, None, {"a": {"as trained": 0.488, "guidance cut": 0.45}})
    assert "| arm | as trained | guidance cut |" in md and "| a | +0.488 | +0.450 |" in md
    assert "Which channel" not in ab.summary_markdown(arms, {}, None, None, None)
    md = ab.summary_markdown(arms, {}, None, None, None, None, {"a": [0.201, None]})
    assert "| a | x9 | 0 | +0.201 |" in md and "| a | x8 | 0 |" not in md  # a chunk without a response: no row


def test_ab_compare_training_means_per_chunk() -> None:
    """training_means averages a metric over each chunk's last `window` iterations, stage-2 rows only, and gives
    None for a chunk no row of which holds the key."""
    ab = script("ab_compare", ANALYSIS)
    rows = [{"iteration": i, "stage": 1 if i <= 10 else 2, "term/arm_guidance": float(i)} for i in range(1, 31)]
    rows += [{"iteration": i, "stage": 2} for i in range(31, 41)]
    chunks = [{"iteration": 12}, {"iteration": 25}, {"iteration": 40}]
    got = ab.training_means(rows, chunks, "term/arm_guidance", window=5)
    # chunk 1: iterations 8..12, of which 11 and 12 are stage 2; chunk 2: 21..25; chunk 3: no row has the key
    assert got == [pytest.approx(11.5), pytest.approx(23.0), None]


def test_ab_compare_matches_arms_at_equal_env_steps() -> None:
    """matched_differences interpolates the first arm between its chunks at each later chunk's env-steps and leaves
    out chunks outside its range; interpolate is linear and None outside."""
    ab = script("ab_compare", ANALYSIS)
    assert ab.interpolate([0.0, 10.0], [1.0, 3.0], 2.5) == pytest.approx(1.5)
    assert ab.interpolate([0.0, 10.0], [1.0, 3.0], 11.0) is None and ab.interpolate([5.0], [2.0], 5.0) == 2.0
    # a point just past an end (within slack x that end) takes the end's value; further out it is still outside
    assert ab.interpolate([2.0, 10.0], [1.0, 3.0], 10.04, slack=0.005) == 3.0
    assert ab.interpolate([2.0, 10.0], [1.0, 3.0], 1.995, slack=0.005) == 1.0
    assert ab.interpolate([2.0, 10.0], [1.0, 3.0], 10.06, slack=0.005) is None

    def chunk(name: str, steps: float, zeta: float, d: float) -> dict:
        return {"name": name, "env_steps": steps, "modes": {m: {"zeta": zeta, "D": d, "survival": 99.0,
                                                                  "self_collision": 1.0} for m in ("still", "move")}}

    arms = {"ctl": [chunk("c1", 100, 1.0, 0.4), chunk("c2", 200, 0.8, 0.2)],
            "x": [chunk("c1", 150, 0.85, 0.35), chunk("c2", 250, 0.5, 0.1)]}
    (row,) = ab.matched_differences(arms)
    assert row[:3] == ("x", "c1", 150 / 1e6)
    assert row[3]["still"] == pytest.approx(-0.05) and row[4]["move"] == pytest.approx(0.05)
    # at equal training minutes (an env-count A/B: the arm with more envs has more env-steps per minute)
    for arms_c, secs in zip(arms.values(), ((600.0, 1200.0), (300.0, 900.0))):
        for c, t in zip(arms_c, secs):
            c["train_seconds"], c["iteration"] = t, int(t)
    (row,) = ab.matched_differences(arms, "train-minutes")  # x c1 at 5 min is before ctl's first chunk
    assert row[:3] == ("x", "c2", 15.0)
    assert row[3]["still"] == pytest.approx(0.5 - 0.9) and row[4]["move"] == pytest.approx(0.1 - 0.3)
    md = ab.summary_markdown(arms, {}, at="train-minutes")
    assert "| arm | chunk | iteration | env-steps [M] | training minutes | D [m] still |" in md
    assert "| x | c2 | 900 | 0 | 15.0 | 0.100 |" in md
    assert "Against ctl at equal training minutes" in md and "| x | c2 | 15 | -0.400 / -0.400 |" in md
    # chunks cut by the same --max-minutes end a second or so apart: the later arm's last chunk, 0.8 s after the
    # reference's last, is compared with it (END_SLACK), not left out as outside its range
    arms["x"][1]["train_seconds"] = 1200.8
    (row,) = ab.matched_differences(arms, "train-minutes")
    assert row[:2] == ("x", "c2") and row[3]["still"] == pytest.approx(0.5 - 0.8)


def test_ab_compare_low_targets_reads_the_per_sample_arrays(tmp_path: Path) -> None:
    """low_targets bins a chunk's per-sample arrays by target height above the ground (frame height + l sin p): a
    target below the ground and one 5 cm above it land in their bands, D averages the samples without self-collision
    and the self-collided share counts them all; no arrays, None."""
    ab = script("ab_compare", ANALYSIS)
    (tmp_path / "eval").mkdir()
    assert ab.low_targets(tmp_path, 0.38) is None
    p = np.array([-1.2, -1.2, np.arcsin(-0.33 / 0.5), 0.3])  # heights 0.38 + 0.5 sin p: -0.086, -0.086, 0.05, 0.53
    z = {"target_l": np.full(4, 0.5), "target_p": p, "err_D": np.array([0.3, 0.9, 0.05, 0.01]),
         "err_zeta": np.zeros(4), "err_theta": np.zeros(4), "self_collision": np.array([False, True, False, False])}
    for m in ("still", "move"):
        np.savez(tmp_path / "eval" / f"samples_go1_arx5_{m}.npz", **z)
    low = ab.low_targets(tmp_path, 0.38)
    below, near = low["still"]["< 0.0"], low["move"]["[0.0, 0.1)"]
    assert below["n"] == 2 and below["D"] == pytest.approx(0.3) and below["collided"] == pytest.approx(50.0)
    assert near["n"] == 1 and near["D"] == pytest.approx(0.05)


def test_ab_compare_common_samples_per_chunk(tmp_path: Path) -> None:
    """common_samples compares each later arm with the first on the samples neither self-collided, chunk by chunk of
    the same name: D and zeta means over that set (a sample either arm collided on is left out of both), the pitch
    gain within the training ranges from the final EE pose; a chunk the first arm lacks, or of other targets, is
    left out; summary_markdown tabulates the rows."""
    from scipy.spatial.transform import Rotation

    ab = script("ab_compare", ANALYSIS)
    rng = np.random.default_rng(3)
    n = 200
    rpy = rng.uniform(-0.9, 0.9, (n, 3))  # roll, pitch, yaw within the training ranges
    quat = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat()
    base = {"target_l": rng.uniform(0.3, 0.7, n), "target_p": rng.uniform(-1, 1, n), "target_y": rng.uniform(-1, 1, n),
            "target_roll": rpy[:, 0], "target_pitch": rpy[:, 1], "target_yaw": rpy[:, 2], "target_quat": quat,
            "err_theta": np.zeros(n)}

    def write(d: Path, zeta: np.ndarray, D: np.ndarray, collided: np.ndarray, pitch_gain: float | None,
              targets: dict | None = None) -> None:
        (d / "eval").mkdir(parents=True)
        z = {**(targets or base), "err_zeta": zeta, "err_D": D, "self_collision": collided}
        if pitch_gain is not None:  # the EE makes pitch_gain x the asked pitch, the asked roll and yaw in full
            z["final_rot"] = Rotation.from_euler("ZYX", np.stack([rpy[:, 2], pitch_gain * rpy[:, 1], rpy[:, 0]],
                                                                 1)).as_matrix()
        for m in ("still", "move"):
            np.savez(d / "eval" / f"samples_go1_arx5_{m}.npz", **z)

    za, zb = rng.uniform(0.2, 1.5, n), rng.uniform(0.2, 1.5, n)
    Da, Db = rng.uniform(0.0, 0.3, n), rng.uniform(0.0, 0.3, n)
    ca, cb = np.zeros(n, bool), np.zeros(n, bool)
    ca[:20], cb[10:40] = True, True
    write(tmp_path / "a" / "c1", za, Da, ca, 0.3)
    write(tmp_path / "b" / "c1", zb, Db, cb, 0.6)
    write(tmp_path / "b" / "c2", zb, Db, cb, 0.6)  # the first arm has no c2
    other = {**base, "target_l": base["target_l"] + 0.1}
    write(tmp_path / "a" / "c3", za, Da, ca, None)
    write(tmp_path / "b" / "c3", zb, Db, cb, None, targets=other)  # other targets
    dirs = {"a": [tmp_path / "a" / c for c in ("c1", "c3")], "b": [tmp_path / "b" / c for c in ("c1", "c2", "c3")]}
    rows = ab.common_samples(dirs)
    assert [(r[0], r[1], r[2]) for r in rows] == [("b", "c1", "still"), ("b", "c1", "move")]
    keep = ~(ca | cb)
    _, _, _, c, g, g_ref = rows[0]
    assert c["n"] == int(keep.sum()) == 160
    assert c["zeta"] - c["zeta_earlier"] == pytest.approx(zb[keep].mean() - za[keep].mean())
    assert c["D"] - c["D_earlier"] == pytest.approx(Db[keep].mean() - Da[keep].mean())
    assert g == pytest.approx(0.6, abs=0.02) and g_ref == pytest.approx(0.3, abs=0.02)
    arms = {"a": [], "b": []}
    md = ab.summary_markdown(arms, {}, commons=rows)
    dz = zb[keep].mean() - za[keep].mean()
    assert f"| b | c1 | still | 160 | {Da[keep].mean():.4f} / {Db[keep].mean():.4f} |" in md
    assert f"| {dz:+.3f} | 0.30 / 0.60 |" in md


def test_ab_compare_height_transfer_rows_and_a_failed_run(tmp_path: Path, monkeypatch) -> None:
    """The summary's height-transfer table gives each arm's strict and relaxed counts and its hold D per transition;
    a failing evaluate.py run is a RuntimeError naming its last stderr line."""
    import subprocess

    ab = script("ab_compare", ANALYSIS)
    t = {"success": 3, "total": 60, "relaxed_success": 20,
         "transitions": [{"transition": "0->20", "pick_D": 0.05, "place_D": 0.01},
                         {"transition": "20->60", "pick_D": 0.02, "place_D": 0.03}]}
    arms = {"a": [{"name": "c1", "iteration": 1, "env_steps": 1, "modes": None}]}
    text = ab.summary_markdown(arms, {}, None, {"a": t})
    assert "| a | 3/60 | 20/60 | 0.050 / 0.010 | 0.020 / 0.030 |" in text and "0->20 pick / place D" in text

    def failing(cmd, **kw):
        assert "--scenario" in cmd and cmd[cmd.index("--trials") + 1] == "4"
        return subprocess.CompletedProcess(cmd, 2, "", "warp banner\nerror: no such checkpoint\n")

    monkeypatch.setattr(subprocess, "run", failing)
    with pytest.raises(RuntimeError, match="rc 2.*error: no such checkpoint"):
        ab.height_transfer(tmp_path / "lean.pt", tmp_path / "ht", device="cpu", trials=4)


def test_ab_compare_probe_plot_is_written(tmp_path: Path) -> None:
    """plot_probes writes a PNG (atomically: no temp file left) from two arms' probe rows."""
    ab = script("ab_compare", ANALYSIS)
    rows = [{"p": p, "h": 0.38 + 0.55 * np.sin(p), "cmd": 0.0, "cmd_max": 0.0, "pitch": -0.2 * p, "z": 0.35}
            for p in (-1.2, 0.0, 0.8)]
    out = tmp_path / "probe.png"
    ab.plot_probes({"a": rows, "b": [{**r, "pitch": 0.05} for r in rows]}, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    assert list(tmp_path.iterdir()) == [out]


def test_ee_pose_estimators_history_frames_and_a_tiny_rollout(tmp_path: Path) -> None:
    """lab/analysis/ee_pose_estimators.py: the learned estimator's history holds the current frame then the older
    ones, newest first, with zeros before the episode's first frame; rotation angles are exact on known rotations;
    on a tiny CPU rollout of a fresh policy the FK estimate matches the simulated EE pose (away from episode starts)
    far better than a learned one, and the files are written."""
    ep = script("ee_pose_estimators", ANALYSIS)
    T, N, D = 5, 2, 3
    obs = np.arange(1, T + 1, dtype=np.float32)[:, None, None] * np.ones((T, N, D), np.float32)
    obs[:, 1] *= 10.0
    first = np.zeros((T, N), bool)
    first[3, 1] = True  # env 1 starts a new episode at frame 3
    h = ep.histories(obs, first, 3).reshape(T, N, 3, D)
    np.testing.assert_array_equal(h[4, 0, :, 0], [5, 4, 3])
    np.testing.assert_array_equal(h[1, 0, :, 0], [2, 1, 0])  # before the recording began: zeros
    np.testing.assert_array_equal(h[3, 1, :, 0], [40, 0, 0])  # the reset clears the older frames
    np.testing.assert_array_equal(h[4, 1, :, 0], [50, 40, 0])
    from scipy.spatial.transform import Rotation
    a = Rotation.from_rotvec([[0.0, 0.0, 0.3], [0.2, -0.1, 0.4]]).as_matrix()
    b = Rotation.from_rotvec([[0.0, 0.0, 0.0], [0.2, -0.1, 0.4]]).as_matrix()
    np.testing.assert_allclose(ep.matrix_geodesic_distance(a, b), [0.3, 0.0], atol=1e-6)  # the angle it reports
    six = np.concatenate([a[..., :, 0], a[..., :, 1]], axis=-1)
    np.testing.assert_allclose(ep.rot6d_to_mat(six), a, atol=1e-12)

    from duetwarp.config import TrainConfig
    from duetwarp.learning.runner import Runner

    cfg = TrainConfig.from_settings(num_envs=4, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False,
                                    seed=0, stage1_iterations=0, stage2_iterations=1, variant="cooperated",
                                    randomize=False)
    ck = str(Runner(cfg, quiet=True).save(tmp_path / "fresh.pt"))
    data = ep.collect(ck, envs=6, steps=40, warmup=5, seed=0)
    assert data["arm_obs"].shape == (40, 6, 31) and data["pos"].shape == (40, 6, 3)
    rows = ep.measure(data, noise=[(0.0, 0.0)], epochs=2, seed=0)
    by = {r["estimator"]: r for r in rows}
    assert by["fk"]["pos_mean_m"] < 1e-4 and by["fk"]["rot_mean_rad"] < 1e-3
    assert by["learned_history"]["pos_mean_m"] > 10 * by["fk"]["pos_mean_m"]
    assert ep.main(["--checkpoint", str(tmp_path / "missing.pt")]) == 2


def test_guidance_probe_channels_cut_the_guidance_and_the_loco_target(tmp_path: Path, monkeypatch,
                                                                      capsys) -> None:
    """guidance_probe's channel cuts: guidance=False zeroes the commanded pitch of a constant-guidance policy (0.25
    as trained), pitch_command replaces it (within the clip); loco_target=False zeroes the EE-target columns a
    target-seeing loco actor gets (and only those), and is a no-op for a loco without the input; D is the EE point's
    distance from the target, so it grows with the target's distance from the arm's fixed default pose; the channel
    table has one row per condition and quantity; --pitch-command with --channels is one error line."""
    gp = script("guidance_probe", ANALYSIS)
    ck = str(_guidance_checkpoint(tmp_path, 0.625))
    cut = gp.probe(ck, envs_per_latitude=1, steps=6, guidance=False)
    np.testing.assert_allclose([r["cmd"] for r in cut], 0.0, atol=1e-7)
    same = gp.probe(ck, envs_per_latitude=1, steps=6, loco_target=False)
    np.testing.assert_allclose([r["cmd"] for r in same], 0.25, atol=1e-5)
    ds = [r["D"] for r in same]
    assert min(ds) > 0.0 and max(ds) > 2 * min(ds)
    held = gp.probe(ck, envs_per_latitude=1, steps=6, pitch_command=-0.2)  # replaces the policy's +0.25
    np.testing.assert_allclose([r["cmd"] for r in held], -0.2, atol=1e-6)
    clipped = gp.probe(ck, envs_per_latitude=1, steps=4, pitch_command=-0.5)
    np.testing.assert_allclose([r["cmd"] for r in clipped], -0.3, atol=1e-6)

    from duetwarp.learning import policy_io
    from duetwarp.learning.policy_io import LOCO_TARGET_DIM
    from duetwarp.ppo.models import ActorCritic

    seen: list[torch.Tensor] = []
    real = policy_io.load_policies

    def with_target_loco(ck_, device, *a, **k):
        alg = real(ck_, device, *a, **k)
        old = alg.loco.actor_critic
        new = ActorCritic(old.num_actor_obs + LOCO_TARGET_DIM, old.num_critic_obs + LOCO_TARGET_DIM, old.num_actions,
                          hidden=(8,))
        alg.loco.actor_critic = new
        alg.loco.act_inference = lambda x: (seen.append(x.clone()), torch.zeros(x.shape[0], 12))[1]
        return alg

    monkeypatch.setattr(policy_io, "load_policies", with_target_loco)
    monkeypatch.setattr(policy_io, "loco_sees_target", lambda ac: ac.num_actor_obs > 47)
    gp.probe(ck, envs_per_latitude=1, steps=3)
    assert all(float(x[:, -LOCO_TARGET_DIM:].abs().sum()) > 0 for x in seen)
    kept = [x[:, :-LOCO_TARGET_DIM].clone() for x in seen]
    seen.clear()
    gp.probe(ck, envs_per_latitude=1, steps=3, loco_target=False)
    assert all(float(x[:, -LOCO_TARGET_DIM:].abs().sum()) == 0 for x in seen)
    for a, b in zip(kept, seen):
        torch.testing.assert_close(a, b[:, :-LOCO_TARGET_DIM])
    md = gp.channels_markdown([(name, same) for name, _ in gp.CHANNELS])
    assert md.count("\n") == 2 + 4 * len(gp.CHANNELS)
    rc, errs, _ = run_main(gp.main, ["--checkpoint", ck, "--channels", "--pitch-command", "0.3"], capsys)
    assert rc == 2 and len(errs) == 1 and "go apart" in errs[0]


def _zeta_ratio():
    spec = importlib.util.spec_from_file_location("zeta_ratio", ANALYSIS / "zeta_ratio.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_zeta_ratio_rows_paper_columns_and_wrap_check(tmp_path: Path, capsys) -> None:
    """zeta_ratio.py: ζ / mean(α, β, γ) per evaluation and mode, a copied evaluation counted once, a baseline by its
    name, unreadable files skipped; the paper's RoboDuet still column from its printed numbers; the wrap check's
    wrapped and unwrapped readings of hand-built rotations; a missing root is one error line."""
    zr = _zeta_ratio()

    def ev(abg, zeta, baseline=None):
        modes = {"still": {**{k: [v, 0.0] for k, v in zip(("alpha", "beta", "gamma"), abg)}, "zeta": [zeta, 0.0]}}
        return json.dumps({"results": {"default": {"baseline": baseline, "modes": modes}}})

    for sub, text in (("a", ev((0.4, 0.3, 0.5), 0.8)), ("copy", ev((0.4, 0.3, 0.5), 0.8)),
                      ("ik", ev((0.5, 0.5, 0.5), 0.75, {"name": "FB+IK"})), ("bad", "{not json")):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "eval.json").write_text(text)
    rows = zr.eval_rows(sorted(tmp_path.rglob("eval.json")))
    assert sorted((r["kind"], round(r["ratio"], 12)) for r in rows) == [("FB+IK", 1.5), ("learned", 2.0)]
    paper = {(p["kind"], p["mode"]): p["ratio"] for p in zr.paper_rows()}
    assert len(paper) == 8
    assert paper[("paper RoboDuet", "still")] == pytest.approx(0.4714 / ((0.3917 + 0.4544 + 0.3938) / 3))

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    # sample 0: target alpha 3.1, achieved Rz(-3.1) (alpha -3.1, beta = atan2(0, cos) = pi, gamma 0); sample 1
    # self-collided (left out); the released script's unwrapped |da| is 6.2, ours wrapped 2 pi - 6.2
    npz = tmp_path / "s.npz"
    np.savez(npz, self_collision=np.array([False, True]), target_alpha=np.array([3.1, 0.0]),
             target_beta=np.array([0.5, 0.0]), target_gamma=np.array([0.0, 0.0]),
             final_rot=np.stack([rz(-3.1), rz(1.0)]), err_zeta=np.array([0.2, 9.0]))
    w = zr.wrap_check(npz)
    assert w["n"] == 1 and w["zeta_window"] == pytest.approx(0.2)
    assert w["unwrapped"] == pytest.approx([6.2, np.pi - 0.5, 0.0])
    assert w["wrapped"] == pytest.approx([2 * np.pi - 6.2, np.pi - 0.5, 0.0])
    assert w["crossing_pct"] == [100.0, 0.0, 0.0]
    assert "| ours: learned | 1 |" in zr.report(rows, zr.paper_rows(), [w])
    assert zr.main(["--roots", str(tmp_path / "nowhere")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_ab_compare_learner_health_per_chunk() -> None:
    """learner_health counts, over each chunk's own stage-2 iterations, the updates whose KL exceeds 0.1 and whose lr
    sits at its 1e-5 floor, per policy, with the largest KL; the summary shows them as percentages."""
    ab = script("ab_compare", ANALYSIS)
    rows = [{"iteration": i, "stage": 2, "loco/kl": 0.5 if i in (3, 4, 12) else 0.01,
             "loco/lr": 1e-5 if i in (4, 5) else 3e-4, "arm/kl": 0.012, "arm/lr": 2.6e-4} for i in range(1, 21)]
    rows += [{"iteration": 21, "stage": 1, "loco/kl": 9.0, "loco/lr": 1e-5}]  # stage 1: left out
    chunks = [{"iteration": 10, "name": "c1"}, {"iteration": 21, "name": "c2"}, {"iteration": 30, "name": "c3"}]
    h = ab.learner_health(rows, chunks)
    assert h[0]["n"] == 10 and h[0]["loco_spike"] == pytest.approx(0.2) and h[0]["loco_floor"] == pytest.approx(0.2)
    assert h[0]["loco_max"] == 0.5 and h[0]["arm_spike"] == 0.0 and h[0]["arm_max"] == pytest.approx(0.012)
    assert h[1]["n"] == 10 and h[1]["loco_spike"] == pytest.approx(0.1) and h[1]["loco_floor"] == 0.0
    assert h[2] is None
    arms = {"a": [{**c, "modes": None} for c in chunks]}
    md = ab.summary_markdown(arms, {}, metrics={"a": rows})
    assert "| a | c1 | 10 | 20.0 | 20.0 | 0.5 | 0.0 | 0.0 | 0.012 |" in md
    assert "| a | c2 | 10 | 10.0 | 0.0 | 0.5 |" in md and "| a | c3 |" not in md


def test_update_kl_records_every_minibatch_step(tmp_path) -> None:
    """update_kl.py resumes a checkpoint for one iteration and records each learner's 5 x 4 minibatch steps: the
    first step of an update runs on the rollout policy, so its KL is zero up to rounding, and later steps move; the
    worst sample's observation has the loco's width; an existing --out is refused."""
    uk = script("update_kl", ANALYSIS)
    ck = REPO / "checkpoints" / "training" / "original_recipe_lean.pt"
    if not ck.is_file():
        pytest.skip("checkpoints/training/original_recipe_lean.pt is not in this working tree")
    out = tmp_path / "kl"
    assert uk.main(["--checkpoint", str(ck), "--iterations", "1", "--num-envs", "8", "--out", str(out)]) == 0
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    for name in ("loco", "arm"):
        own = [s for s in steps if s["policy"] == name]
        assert [s["step"] for s in own] == list(range(20))
        assert abs(own[0]["mean"]) < 1e-5 and own[0]["dmu_max"] < 1e-4  # the rollout policy itself
        assert max(s["mean"] for s in own[1:]) > 10 * abs(own[0]["mean"])  # the update moves it
        assert all(s["max"] >= s["q999"] >= s["q500"] for s in own)
    worst = json.loads((out / "worst_obs.json").read_text())
    loco = [w for w in worst if w["policy"] == "loco"]
    assert len(loco) == 1 and len(loco[0]["obs"]) == 56 and len(loco[0]["mu_old"]) == 12  # 47 + the 9 target inputs
    from duetwarp.checkpoint import load_checkpoint

    it = int(load_checkpoint(ck)["iteration"]) + 1
    md = (out / "summary.md").read_text()
    assert f"| loco | {it} |" in md and f"| arm | {it} |" in md
    assert uk.main(["--checkpoint", str(ck), "--iterations", "1", "--out", str(out)]) == 2
    assert uk.main(["--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "kl2")]) == 2
    assert not (tmp_path / "kl2").exists()


def test_zeta_ratio_error_structure_against_scipy(tmp_path: Path) -> None:
    """error_structure: ζ and the included-angle errors of hand-built rotations against scipy; errors about a random
    axis give the reference's ratio, errors about the EE x axis (which leave α untouched) a higher one; the rotation
    helpers equal scipy's."""
    from scipy.spatial.transform import Rotation

    zr = _zeta_ratio()
    rng = np.random.default_rng(1)
    n = 4000
    targets = Rotation.random(n, random_state=2)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.1, 1.2, n)
    np.testing.assert_allclose(zr.M.axis_angle_matrix(axis, angle), Rotation.from_rotvec(axis * angle[:, None]).as_matrix(),
                               atol=1e-12)

    def npz(name, achieved):
        p = tmp_path / name
        np.savez(p, self_collision=np.zeros(n, bool), target_quat=targets.as_quat(), final_rot=achieved.as_matrix())
        return p

    random_err = targets * Rotation.from_rotvec(axis * angle[:, None])  # errors in the EE frame
    e = zr.error_structure(npz("random.npz", random_err), seed=5)
    assert e["n"] == n and e["zeta"] == pytest.approx(angle.mean(), rel=1e-9)
    ref_abg = np.abs(zr.M.wrap_to_pi(zr.M.included_angles_of_matrix(random_err.as_matrix())
                                     - zr.M.included_angles_of_matrix(targets.as_matrix()))).mean()
    assert e["abg"] == pytest.approx(ref_abg, rel=1e-9)
    assert e["ratio"] == pytest.approx(e["ratio_random"], rel=0.05)  # random errors look like the reference
    x_err = targets * Rotation.from_rotvec(np.outer(angle, [1.0, 0.0, 0.0]))
    x = zr.error_structure(npz("x.npz", x_err), seed=5)
    assert x["zeta"] == pytest.approx(angle.mean(), rel=1e-9) and x["ratio"] > x["ratio_random"] + 0.15
    md = zr.report([{"kind": "learned", "zeta": 0.8, "ratio": 2.0}], zr.paper_rows(), [], [x])
    assert "Error structure" in md and f"| {x['ratio']:.2f} | {x['abg_random']:.3f} |" in md
