"""Sim-to-sim on the CPU: native MuJoCo replay of the shipped checkpoint, observation cross-check against DuetEnv,
guidance wiring, and agreement of the tracking errors between the two simulators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from duetwarp.deployment import sim2sim as S
from duetwarp.simulation.env import DuetEnv
from duetwarp.deployment.export import DeployPolicy, deploy_policy_from_checkpoint, policies_from_checkpoint
from duetwarp.checkpoint import load_checkpoint

CKPT = Path(__file__).resolve().parents[1] / "checkpoints" / "training" / "lean.pt"

OBS_TOL = 1e-5
"""Same state in both simulators -> same observation up to float32 arithmetic: Warp holds the state and does FK
in float32 (|q| < 5 rad -> ulp <= 5e-7; the EE point goes through 8 body transforms, each adding ~1 ulp of
~0.5 m, i.e. a few 1e-7 m), the numpy side works in float64 on the copied values. The worst entry we see is
~3e-7; 1e-5 leaves a 30x margin and is still far below any physically meaningful difference (and below
what a wrong sign, frame, scale or index would produce: >= 1e-3 for the states used here)."""

FREE_RUN_TOL = 1e-3
"""After 10 closed-loop policy steps (0.2 s, feet landing at ~0.06 s) started from the identical state, the
two solvers (MuJoCo Warp in float32 vs MuJoCo C in float64, same model) may drift apart; we observe <= 5e-5
per observation entry, so 1e-3 catches any modelling or wiring difference (e.g. a one-substep stale
kinematics read gives 1e-3 in roll/pitch) while tolerating solver round-off."""

TARGETS = [S.fixed_targets(1)[0], S.fixed_targets(4)[3]]
"""stand_front (clock all ones) and walk_forward (running clock)."""


@pytest.fixture(scope="module")
def ck() -> dict:
    """The shipped H100 checkpoint."""
    return load_checkpoint(CKPT)


@pytest.fixture(scope="module")
def policy(ck: dict) -> DeployPolicy:
    """Its deployable module."""
    return deploy_policy_from_checkpoint(ck, S.sim2sim_env_config())


@pytest.fixture(scope="module")
def env() -> DuetEnv:
    """DuetEnv with one world per entry of TARGETS (CPU, no randomization, deterministic resets)."""
    return S.make_newton_env("go1_arx5", len(TARGETS))


def _replay_at_newton_reset(env, policy, k: int) -> S.MujocoReplay:
    """MuJoCo replay started from Newton world k's reset state with the same target."""
    rep = S.MujocoReplay(env.spec, policy, S.sim2sim_env_config())
    rep.reset(S.newton_qpos(env, k, rep))
    rep.set_commands(TARGETS[k][1][0:3], TARGETS[k][1][3:9])
    return rep


def test_mujoco_replay_runs_with_shipped_checkpoint(policy) -> None:
    """3 s per target in native MuJoCo: finite errors, the robot stands, the walking target makes it walk."""
    proto = S.Sim2SimProtocol(hold_s=3.0, measure_s=1.0, settle_s=1.0)
    rows = S.run_mujoco(S.get_robot("go1_arx5"), policy, TARGETS, proto)
    for r in rows:
        assert all(np.isfinite(v) for v in r["errors"].values()), r
        assert r["survived"] and r["min_height"] > 0.26
        assert 0.0 < r["errors"]["D"] < 1.5 and r["errors"]["gamma"] < np.pi
    stand, walk = rows
    assert abs(stand["mean_vel"][0]) < 0.05 and walk["mean_vel"][0] > 0.15  # commanded 0 and 0.5 m/s


def test_observation_cross_check_at_reset(env, policy) -> None:
    """Both simulators at the same reset state (default pose): MuJoCo-side obs == DuetEnv obs (OBS_TOL)."""
    S.reset_newton(env, TARGETS)
    lo_n, ao_n = env.loco_obs.numpy(), env.arm_obs.numpy()
    for k, (name, tgt) in enumerate(TARGETS):
        rep = _replay_at_newton_reset(env, policy, k)
        lo, ao = rep.observe()
        np.testing.assert_allclose(lo, lo_n[k], atol=OBS_TOL, rtol=0, err_msg=f"loco obs {name}")
        np.testing.assert_allclose(ao, ao_n[k], atol=OBS_TOL, rtol=0, err_msg=f"arm obs {name}")
        # hand-known values of the default-pose reset
        np.testing.assert_allclose(lo[0:26], 0.0, atol=1e-6)  # joints at default, zero velocity, level trunk
        np.testing.assert_allclose(lo[26:29], [2 * tgt[0], 2 * tgt[1], 0.25 * tgt[2]])
        np.testing.assert_allclose(lo[31:35], 1.0 if name.startswith("stand") else [0.0, 0.0, 0.0, 0.0], atol=1e-6)
        R = Rotation.from_euler("ZYX", [tgt[8], tgt[7], tgt[6]]).as_matrix()  # Rz(yaw) Ry(pitch) Rx(roll)
        np.testing.assert_allclose(ao[12:21], np.concatenate([tgt[3:6], R[:, 0], R[:, 1]]), atol=1e-12)


def test_observation_cross_check_mid_run(env, policy, ck) -> None:
    """After 15 policy steps in Newton, its state copied into MuJoCo gives the same obs (velocities, tilt, clock)."""
    S.reset_newton(env, TARGETS)
    alg = policies_from_checkpoint(ck)
    v = env.torch()
    with torch.no_grad():
        for _ in range(15):
            v.arm_actions.copy_(alg.arm.act_inference(v.arm_obs))
            v.leg_actions.copy_(alg.loco.act_inference(v.loco_obs))
            env.step()
    lo_n, ao_n = env.loco_obs.numpy(), env.arm_obs.numpy()
    for k, (name, _) in enumerate(TARGETS):
        rep = S.MujocoReplay(env.spec, policy, S.sim2sim_env_config())
        S.copy_newton_state(env, k, rep)
        lo, ao = rep.observe()
        np.testing.assert_allclose(lo, lo_n[k], atol=OBS_TOL, rtol=0, err_msg=f"loco obs {name}")
        np.testing.assert_allclose(ao, ao_n[k], atol=OBS_TOL, rtol=0, err_msg=f"arm obs {name}")
        assert np.abs(lo[12:24]).max() > 1e-3 and np.abs(ao[6:12]).max() > 1e-3  # moving joints
        assert np.abs(lo[24:26]).max() > 1e-3 and np.abs(lo[29:31]).max() > 1e-3  # tilt, guidance commands
    assert np.abs(lo_n[1, 31:35] - 1.0).max() > 0.1  # the walking world's clock is running


def test_guidance_wiring_and_free_run_agreement(env, policy, ck) -> None:
    """The arm's guidance of step t is the loco pitch/roll command of step t+1 in both simulators; free runs agree."""
    S.reset_newton(env, TARGETS)
    reps = [_replay_at_newton_reset(env, policy, k) for k in range(len(TARGETS))]
    alg = policies_from_checkpoint(ck)
    v = env.torch()
    np.testing.assert_array_equal(v.loco_obs[:, 29:31].numpy(), 0.0)  # nothing guided yet
    with torch.no_grad():
        g0 = policy(v.loco_obs.clone(), v.arm_obs.clone())[2].numpy()
        assert np.abs(g0).min() > 1e-4 and np.abs(g0).max() > 1e-3  # real guidance (the wiring checks use atol 1e-6)
        for t in range(10):
            v.arm_actions.copy_(alg.arm.act_inference(v.arm_obs))
            v.leg_actions.copy_(alg.loco.act_inference(v.loco_obs))
            env.step()
            for rep in reps:
                rep.step()
            if t == 0:
                np.testing.assert_allclose(v.loco_obs[:, 29:31].numpy(), g0, atol=1e-6)
                for k, rep in enumerate(reps):
                    np.testing.assert_allclose(rep.observe()[0][29:31], g0[k], atol=1e-6)
    for k, rep in enumerate(reps):
        lo, ao = rep.observe()
        np.testing.assert_allclose(lo, v.loco_obs.numpy()[k], atol=FREE_RUN_TOL, rtol=0)
        np.testing.assert_allclose(ao, v.arm_obs.numpy()[k], atol=FREE_RUN_TOL, rtol=0)


def test_tracking_errors_agree_between_simulators(env, policy, ck) -> None:
    """2 s per target in both simulators from the same start: errors and survival agree (the replay is trustworthy)."""
    proto = S.Sim2SimProtocol(hold_s=2.0, measure_s=1.0, settle_s=1.0)
    S.reset_newton(env, TARGETS)
    starts = [S.newton_qpos(env, k, S.MujocoReplay(env.spec, policy)) for k in range(len(TARGETS))]
    newton = S.run_newton(env, ck, TARGETS, proto)
    mj = S.run_mujoco(env.spec, policy, TARGETS, proto, S.sim2sim_env_config(), start_qpos=starts)
    for a, b in zip(mj, newton):
        assert a["survived"] == b["survived"]
        for key in S.ERROR_KEYS:
            assert abs(a["errors"][key] - b["errors"][key]) < 2e-3, (a["name"], key, a["errors"][key], b["errors"][key])
        assert np.max(np.abs(np.subtract(a["heights"], b["heights"]))) < 2e-3
    assert S.aggregate(mj)["survival"] == S.aggregate(newton)["survival"] == 100.0


def test_numpy_geometry_against_scipy() -> None:
    """The replay's independent numpy helpers agree with scipy on random rotations."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-1.5, -1.4, -3.1], [1.5, 1.4, 3.1])
        R = Rotation.from_euler("ZYX", rpy[::-1])
        np.testing.assert_allclose(S.euler_zyx_to_mat(*rpy), R.as_matrix(), atol=1e-12)
        x, y, z, w = R.as_quat()
        np.testing.assert_allclose(S.quat_wxyz_to_rpy(np.array([w, x, y, z])), rpy, atol=1e-9)
        np.testing.assert_allclose(S.rot6d_to_mat(S.rot_6d(R.as_matrix())), R.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(S.lpy_of_point(np.array([0.0, 0.5, 0.5])), [np.sqrt(0.5), np.pi / 4, np.pi / 2])
    np.testing.assert_allclose(S.gait_clock(0.25, np.array([0.5, 0, 0])), [1, -1, -1, 1], atol=1e-12)
    np.testing.assert_array_equal(S.gait_clock(0.25, np.array([0.05, 0.05, 0.0])), 1.0)


def test_cli_errors(capsys) -> None:
    """Missing checkpoint and a bad --targets value: one-line errors, exit code 2."""
    assert S.main(["/nonexistent/ck.pt"]) == 2
    assert "not found" in capsys.readouterr().err
    assert S.main([str(CKPT), "--targets", "0"]) == 2
    assert "--targets" in capsys.readouterr().err
