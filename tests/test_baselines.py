"""Model-based baselines (FB+IK, AFB+ID) and the extreme-pose / height-transfer scenarios, on Warp's CPU device.

References are independent of the code under test: a numpy forward kinematics read from the MJCF, scipy
rotations, and physics sanity (a PD-held arm under gravity)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

from cli_harness import run_main, script
from duetwarp.tables import metrics as M
from duetwarp.evaluation.baselines import BaselineConfig, ModelBasedPolicy
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.evaluation.protocol import EvalProtocol, run_batch
from duetwarp.evaluation.ik import ArmIK, arm_mjcf_path, ik_joint_limits, numpy_arm_fk
from duetwarp.tables.robot_spec import get_robot

REPO = Path(__file__).resolve().parents[1]
SPEC = get_robot("go1_arx5")


@pytest.fixture(scope="module")
def env8() -> DuetEnv:
    """8 standing envs without randomization (stage 2, arm active)."""
    return DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=EnvConfig().replace(randomize=False, init_base_vel=0.0,
                                                                       init_joint_scale=(1.0, 1.0)))


def test_ik_reaches_reachable_targets_and_fails_far_ones() -> None:
    """Targets = numpy FK of random joint angles: IK solutions reproduce them (numpy FK of the solution within 5 mm and
    0.02 rad); a target 2 m away is reported as an IK failure."""
    lo, hi = ik_joint_limits(SPEC, 10.0, 0.25)
    n = 24
    rng = np.random.default_rng(0)
    q = rng.uniform(lo, hi, size=(n, 6))
    fk = [numpy_arm_fk(arm_mjcf_path(SPEC), qi, SPEC.ee_offset) for qi in q]
    pos = np.array([p for p, _ in fk], np.float32)
    quat = np.array([Rot.from_matrix(R).as_quat() for _, R in fk], np.float32)
    pos[-1] = [2.0, 0.0, 0.0]  # unreachable
    ik = ArmIK(SPEC, n, device="cpu", lower=lo, upper=hi, max_distance=0.005, max_angle=0.02)
    ik.set_targets(wp.array(pos, dtype=wp.vec3), wp.array(quat, dtype=wp.vec4))
    ik.solve(wp.array(np.tile(np.asarray(SPEC.default_arm_q, np.float32), (n, 1))))
    ok, sol = ik.ok.numpy(), ik.q.numpy()
    assert ok[-1] == 0 and ik.dist.numpy()[-1] > 1.0
    assert ok[:-1].mean() >= 0.9, ok  # multi-seed LM solves (almost) every reachable target
    for i in np.nonzero(ok[:-1])[0]:
        p, R = numpy_arm_fk(arm_mjcf_path(SPEC), sol[i], SPEC.ee_offset)
        assert np.linalg.norm(p - pos[i]) < 0.005
        assert Rot.from_matrix(R.T @ Rot.from_quat(quat[i]).as_matrix()).magnitude() < 0.02
        assert np.all(sol[i] >= lo - 1e-6) and np.all(sol[i] <= hi + 1e-6)


def _reachable_commands(env: DuetEnv, rng: np.random.Generator) -> dict:
    """Targets inside the arm's reach: numpy FK of moderate random joint angles, mounted on the settled standing
    trunk, expressed in the yaw frame (metrics.sample_commands layout, zero velocity)."""
    n = env.num_envs
    env.reset_all()
    v = env.torch()
    for _ in range(40):
        v.leg_actions.zero_()
        v.arm_actions.zero_()
        env.step()
    lay = env.sim.layout
    bq = env.sim.state_0.body_q.numpy().reshape(n, lay.body_count, 7)[:, lay.base_body]
    q = np.column_stack([rng.uniform(-0.8, 0.8, n), rng.uniform(0.8, 1.8, n), rng.uniform(0.8, 1.8, n),
                         rng.uniform(-0.6, 0.6, (n, 3))])
    xyz, quat = [], []
    for i in range(n):
        p, R = numpy_arm_fk(arm_mjcf_path(env.spec), q[i], env.spec.ee_offset)
        Rt = Rot.from_quat(bq[i, 3:])
        Ry = Rot.from_euler("z", Rt.as_euler("ZYX")[0])
        pw = bq[i, :3] + Rt.apply(np.asarray(env.spec.arm_mount_pos_in_trunk) + p)
        xyz.append(Ry.inv().apply(pw - np.array([bq[i, 0], bq[i, 1], env.cfg.commands.ee_frame_height])))
        quat.append((Ry.inv() * Rt * Rot.from_matrix(R)).as_quat())
    xyz, quat = np.array(xyz), np.array(quat)
    yaw, pitch, roll = Rot.from_quat(quat).as_euler("ZYX").T
    cmds = M.sample_commands(n, M.EVAL_RANGES, rng=0, mode="still")
    lpy = np.column_stack([np.linalg.norm(xyz, axis=1), np.arctan2(xyz[:, 2], np.linalg.norm(xyz[:, :2], axis=1)),
                           np.arctan2(xyz[:, 1], xyz[:, 0])])
    cmds.update(l=lpy[:, 0], p=lpy[:, 1], y=lpy[:, 2], roll=roll, pitch=pitch, yaw=yaw, xyz=xyz,
                quat=M.euler_zyx_to_quat(roll, pitch, yaw))
    return cmds


def test_fb_ik_reaches_reachable_targets_through_the_protocol(env8: DuetEnv) -> None:
    """FB+IK (PD-stance base, zero velocity) through run_batch + the evaluation summary: mean D < 2 cm, nonzero
    success and workspace, no IK failures; the same targets with IK off (arm held) give D > 10 cm."""
    cmds = _reachable_commands(env8, np.random.default_rng(1))
    proto = EvalProtocol(reach_s=3.0, measure_s=0.5, push_s=0.2)
    cfg = BaselineConfig(kind="fb_ik", loco="pd_stand", ik_max_distance=0.01, ik_max_angle=0.05)
    pol = ModelBasedPolicy(env8, cfg, None)
    res = run_batch(env8, pol, cmds, proto, np.random.default_rng(0))
    tl = np.stack([cmds["l"], cmds["p"], cmds["y"]], 1)
    s = M.summarize_errors(res["errors"], tl, res["self_collision"], res["min_base_height"])
    assert not res["flags"]["ik_failure"].any()
    assert s["D"] < 0.02, s["D"]
    assert s["success"] > 0 and s["workspace"] > 0
    # break it: thresholds no solution can meet -> every target fails, the arm stays at default, D is large
    bad = ModelBasedPolicy(env8, BaselineConfig(kind="fb_ik", loco="pd_stand", ik_max_distance=1e-9,
                                                ik_max_angle=1e-9), None)
    res_bad = run_batch(env8, bad, cmds, proto, np.random.default_rng(0))
    assert res_bad["flags"]["ik_failure"].all() and res_bad["errors"]["D"].mean() > 0.1


def test_inverse_dynamics_holds_static_arm_against_gravity() -> None:
    """Arm posed out to the left and settled, then its PD gains cut to 2 %: with AFB+ID's inverse-dynamics
    feed-forward the joints stay put (every joint drifts < 0.05 rad over 1 s, the gravity-loaded pitch joints move
    < 0.1 rad/s; the residue is the PD-stance trunk swaying); without it the arm falls (drift > 0.3 rad)."""
    import newton

    drift = {}
    pose = np.array([[1.2, 1.0, 0.6, 0.3, 0.2, 0.0]] * 2, np.float32)
    for ff in (1.0, 0.0):
        env = DuetEnv("go1_arx5", 2, device="cpu", stage=2, cfg=EnvConfig().replace(randomize=False, init_base_vel=0.0,
                                                                          init_joint_scale=(1.0, 1.0)))
        lay, m, v = env.sim.layout, env.sim.model, env.torch()
        pol = ModelBasedPolicy(env, BaselineConfig(kind="afb_id", loco="pd_stand", ff_gain=ff, roll_gain=0.0), None)
        pol.reset_arm()
        pol.goal.assign(pose)  # the arm slews to the pose with full gains and settles
        for _ in range(100):
            pol(v)
            env.step()
        ke, kd = m.joint_target_ke.numpy(), m.joint_target_kd.numpy()
        arm = (np.arange(2)[:, None] * lay.dof_count + lay.arm_dof[None]).ravel()
        ke[arm] *= 0.02
        kd[arm] *= 0.02
        m.joint_target_ke.assign(ke)
        m.joint_target_kd.assign(kd)
        env.sim.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)
        q0 = env.sim.state_0.joint_q.numpy().reshape(2, -1)[:, lay.arm_coord].copy()
        if ff:
            assert np.abs(q0 - pose).max() < 0.05  # settled at the pose (full gains + feed-forward)
        for _ in range(50):
            pol(v)
            env.step()
        qn = env.sim.state_0.joint_q.numpy().reshape(2, -1)[:, lay.arm_coord]
        qd = env.sim.state_0.joint_qd.numpy().reshape(2, -1)[:, lay.arm_dof]
        drift[ff] = np.abs(qn - q0).max()
        if ff:  # the pitch chain that carries the arm's weight (joints 2-4, y axes) is at rest; the
            # z-axis joint 1 carries no gravity load and wobbles at +-0.1 rad/s with the low-gain trunk sway
            assert np.abs(qd[:, 1:4]).max() < 0.1, qd
    assert drift[1.0] < 0.05 and drift[0.0] > 0.3, drift


def test_scenarios_end_to_end_cli(tmp_path: Path) -> None:
    """evaluate.py --scenario extreme_poses (FB+IK, 1 rep) and height_transfer (AFB+ID, 1 trial) write their tables."""
    from duetwarp.evaluation.scenarios import run_scenario

    ex = run_scenario("extreme_poses", None, baseline=BaselineConfig(kind="fb_ik", loco="pd_stand"), device="cpu",
                      reps=1)
    assert len(ex["poses"]) == 5 and 0 <= ex["self_collision"] <= 100 and ex["ik_failure"] is not None
    assert ex["poses"][4]["ik_failure"] == 100.0  # pose 5 (full reach, pointing back at the head) is unsolvable
    assert ex["poses"][0]["ik_failure"] == 0.0 and ex["poses"][0]["success"] == 100.0  # pose 1 is ordinary
    out = tmp_path / "ht"
    p = subprocess.run([sys.executable, str(REPO / "evaluate.py"), "--scenario", "height_transfer", "--baseline",
                        "afb_id", "--loco", "pd_stand", "--trials", "1", "--device", "cpu", "--output", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    data = json.loads((out / "eval.json").read_text())
    res = data["results"]["AFB+ID"]
    assert [r["transition"] for r in res["transitions"]] == ["0->20", "20->60", "60->100", "100->0"]
    assert res["total"] == 4 and 0 <= res["success"] <= 4
    assert "9/15" in (out / "table.md").read_text()  # the paper's AFB+ID count beside ours


@pytest.mark.parametrize("args,needle", [
    (["--baseline", "fb_ik", "--loco", "pd_stand", "--ik-max-distance", "-1"], "--ik-max-distance must be"),
    (["--baseline", "fb_ik", "--loco", "pd_stand", "--ik-thresholds", "/nonexistent.json"], "not found"),
    (["--loco", "pd_stand"], "--loco pd_stand only applies"),
])
def test_baseline_bad_input(args: list[str], needle: str, capsys, monkeypatch) -> None:
    """Bad baseline input: one error line, exit code 2, before any simulation (evaluate.py's main)."""
    monkeypatch.chdir(REPO)
    rc, lines, err = run_main(script("evaluate").main, ["--samples", "4", "--device", "cpu", *args], capsys)
    assert rc == 2
    assert len(lines) == 1 and needle in lines[0], err[-2000:]


def test_baseline_judged_at_its_ik_thresholds() -> None:
    """A baseline's solvability_at_thr uses the thresholds its IK was given (RoboDuet's means), not its own mean
    errors: recomputed here from the per-sample errors."""
    from duetwarp.evaluation.protocol import evaluate

    cfg = BaselineConfig(kind="fb_ik", loco="pd_stand", ik_max_distance=0.2, ik_max_angle=0.9)
    r = evaluate(None, baseline=cfg, samples=4, num_envs=4, device="cpu", modes=("still",), keep_samples=True,
                 proto=EvalProtocol(reach_s=1.0, measure_s=0.2, push_s=0.1))
    m, z = r["modes"]["still"], r["per_sample"]["still"]
    assert (m["thr_D"][0], m["thr_zeta"][0]) == (0.2, 0.9)
    at = (z["err_D"] <= 0.2) & (z["err_zeta"] <= 0.9) & ~z["self_collision"]
    assert m["solvability_at_thr"][0] == pytest.approx(100.0 * at.mean())


def test_thresholds_from_roboduet_results(tmp_path: Path) -> None:
    """The IK thresholds are read from a RoboDuet eval.json's still-mode mean D and zeta."""
    from duetwarp.evaluation.baselines import BaselineError, thresholds_from_results

    f = tmp_path / "eval.json"
    f.write_text(json.dumps({"results": {"default": {"baseline": None, "modes": {"still": {
        "D": [0.12, 0.0], "zeta": [0.5, 0.0]}}}}}))
    assert thresholds_from_results(f) == (0.12, 0.5)
    f.write_text(json.dumps({"results": {"default": {"baseline": {"name": "FB+IK"}, "modes": {}}}}))
    with pytest.raises(BaselineError, match="not a RoboDuet"):
        thresholds_from_results(f)
    assert math.isclose(BaselineConfig().ik_max_distance, 0.1108) and math.isclose(BaselineConfig().ik_max_angle,
                                                                                    0.4714)


def test_baseline_table_shows_both_readings_and_their_gains() -> None:
    """report.baseline_table_markdown: strict and mean-error columns per mode, and the RoboDuet - FB+IK gain of
    each reading beside the paper's 14.83 (hand-computed)."""
    from duetwarp.evaluation.report import baseline_table_markdown

    rows = {"RoboDuet": {"still": {"solvability": (1.0, 0.0), "solvability_at_thr": (40.0, 0.0),
                                   "workspace": (0.1, 0.0), "self_collision": (10.0, 0.0)}},
            "FB+IK": {"still": {"solvability": (20.0, 0.0), "solvability_at_thr": (30.5, 0.0),
                                "ik_failure": (50.0, 0.0)}}}
    md = baseline_table_markdown(rows, modes=("still",))
    head = next(line for line in md.splitlines() if line.startswith("| Method"))
    assert "Still: Solvability at mean D, ζ (%)" in head and "Still: Workspace at mean D, ζ (m³)" in head
    assert "RoboDuet − FB+IK solvability = -19.00 points (paper +14.83)" in md
    assert "RoboDuet − FB+IK solvability at mean D, ζ = +9.50 points (paper +14.83)" in md
