"""DuetEnv on Warp's CPU device: shapes, finiteness, masked resets, determinism, stage semantics, rewards."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import CommandRanges, EnvConfig
from duetwarp.tables.metrics import euler_zyx_to_quat, included_angles, wrap_to_pi
from duetwarp.tables.rewards import TERM_INDEX, stage_weights

N = 16


def _run(env: DuetEnv, steps: int, seed: int, scale: float = 0.5) -> list[np.ndarray]:
    """Random actions from a fixed torch generator; returns the loco obs after every step."""
    g = torch.Generator().manual_seed(seed)
    v = env.torch()
    out = []
    for _ in range(steps):
        v.leg_actions.copy_(torch.randn(env.num_envs, 12, generator=g) * scale)
        v.arm_actions.copy_(torch.randn(env.num_envs, 8, generator=g) * scale)
        env.step()
        out.append(v.loco_obs.numpy().copy())
    return out


@pytest.fixture(scope="module")
def env1() -> DuetEnv:
    """Stage-1 env (shared by the tests of this module that do not depend on its history)."""
    return DuetEnv("go1_arx5", N, device="cpu", stage=1, cfg=EnvConfig().replace(seed=3))


@pytest.mark.parametrize("stage", [1, 2])
def test_random_rollout_shapes_finite_resets(stage: int) -> None:
    """16 envs x 200 random steps: buffer shapes, finite values, resets happen, NaN counter stays 0."""
    env = DuetEnv("go1_arx5", N, device="cpu", stage=stage, cfg=EnvConfig().replace(seed=1))
    v = env.torch()
    assert v.loco_obs.shape == (N, 47) and v.arm_obs.shape == (N, 31) and v.priv_obs.shape == (N, 24)
    assert v.rew_loco.shape == (N,) and v.dones.shape == (N,)
    dones = 0.0
    g = torch.Generator().manual_seed(0)
    for _ in range(200):
        v.leg_actions.copy_(torch.randn(N, 12, generator=g) * 2.0)
        v.arm_actions.copy_(torch.randn(N, 8, generator=g) * 2.0)
        env.step()
        for t in (v.loco_obs, v.arm_obs, v.priv_obs, v.rew_loco, v.rew_arm):
            assert torch.isfinite(t).all()
        dones += float(v.dones.sum())
    assert dones > 0, "violent random actions for 4 s should end some episodes"
    stats = env.pop_episode_stats()
    assert stats["episodes"] > 0 and stats["nan_resets"] == 0
    assert 0.0 < stats["episode_length_s"] <= env.cfg.resets.episode_length_s
    # stage semantics: stage 1 keeps the EE target zero; stage 2 samples it inside the training ranges
    tgt = env.ee_target.numpy()
    if stage == 1:
        assert np.all(tgt == 0.0) and np.all(v.arm_obs[:, 12:21].numpy() == 0.0)
    else:
        r = env.cfg.commands.ranges
        assert np.all((tgt[:, 0] >= r.l[0]) & (tgt[:, 0] <= r.l[1]))
        assert np.all(np.abs(tgt[:, 1]) <= r.p[1] + 1e-6) and np.all(np.abs(tgt[:, 2]) <= r.y[1] + 1e-6)


def test_same_seed_same_trajectory() -> None:
    """Two envs built with the same seed and fed the same actions produce identical observations."""
    a = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=EnvConfig().replace(seed=5))
    b = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=EnvConfig().replace(seed=5))
    oa, ob = _run(a, 60, seed=9), _run(b, 60, seed=9)
    assert all(np.array_equal(x, y) for x, y in zip(oa, ob))
    c = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=EnvConfig().replace(seed=6))
    oc = _run(c, 5, seed=9)
    assert not np.array_equal(oa[4], oc[4]), "another seed must give another trajectory"


@pytest.mark.parametrize("conditional", [True, False])
def test_only_masked_envs_change_on_reset(conditional: bool) -> None:
    """A forced reset of env 3 changes env 3 only; every other env continues bit-identically."""
    cfg = EnvConfig().replace(seed=11, conditional_reset=conditional)
    a = DuetEnv("go1_arx5", 8, device="cpu", stage=1, cfg=cfg)
    b = DuetEnv("go1_arx5", 8, device="cpu", stage=1, cfg=cfg)
    _run(a, 20, seed=2, scale=0.2)
    _run(b, 20, seed=2, scale=0.2)
    mask = np.zeros(8, bool)
    mask[3] = True
    b.request_reset(mask)
    oa, ob = _run(a, 15, seed=4, scale=0.2), _run(b, 15, seed=4, scale=0.2)
    others = ~mask
    for x, y in zip(oa, ob):
        assert np.array_equal(x[others], y[others])
    assert not np.array_equal(oa[-1][3], ob[-1][3])
    assert b.episode_step.numpy()[3] == 14 and a.episode_step.numpy()[3] == 35  # reset at the end of step 1


def test_stage2_guidance_sets_pitch_roll_commands() -> None:
    """Stage 2: the arm's 2 guidance actions become clip(0.4 a) pitch/roll commands; stage 1 ignores them."""
    env = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0))
    v = env.torch()
    a = torch.zeros(4, 8)
    a[:, 6] = torch.tensor([0.5, -0.5, 2.0, -2.0])
    a[:, 7] = torch.tensor([0.25, -0.25, 3.0, -3.0])
    v.arm_actions.copy_(a)
    env.step()
    cmd = env.commands.numpy()
    # pitch clip (-0.3, 0.4) in the measured sign: nose down to 0.4 rad, up to 0.3 (the original's (-0.4, 0.3) on a
    # command of the opposite sign)
    np.testing.assert_allclose(cmd[:, 3], [0.2, -0.2, 0.4, -0.3], atol=1e-6)
    np.testing.assert_allclose(cmd[:, 4], [0.1, -0.1, 0.4, -0.4], atol=1e-6)  # roll clip (-0.4, 0.4)
    np.testing.assert_allclose(v.loco_obs[:, 29:31].numpy(), cmd[:, 3:5], atol=1e-6)


def test_stage1_holds_arm_at_default(env1: DuetEnv) -> None:
    """Stage 1: arm actions are ignored and the arm joints stay at the default pose under PD."""
    v = env1.torch()
    for _ in range(50):
        v.leg_actions.zero_()
        v.arm_actions.fill_(3.0)
        env1.step()
    arm_dev = v.arm_obs[:, :6].abs().max().item()
    assert arm_dev < 0.1


def test_stage_switch_changes_weights_not_graph(env1: DuetEnv) -> None:
    """set_stage writes new reward weights in place; the captured graph object is unchanged."""
    graph = env1.graph
    env1.set_stage(2)
    np.testing.assert_array_equal(env1.weights.numpy(), stage_weights(2))
    assert env1.graph is graph
    env1.set_stage(1)
    np.testing.assert_array_equal(env1.weights.numpy(), stage_weights(1))


def test_ee_tracking_reward_is_one_at_the_current_pose() -> None:
    """With the EE target set to the EE's own (l, p, y, roll, pitch, yaw), r_chi = 1; a far target gives less."""
    env = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0, randomize=False))
    v = env.torch()
    for _ in range(30):  # settle
        v.leg_actions.zero_()
        v.arm_actions.zero_()
        env.step()
    ee = env.ee_state.numpy()
    R_cols = np.stack([ee[:, 6:9], ee[:, 9:12]], axis=-1)
    rpy = []
    for c in R_cols:
        x, y = c[:, 0], c[:, 1]
        R = np.stack([x, y, np.cross(x, y)], axis=1)
        yaw, pitch, roll = Rotation.from_matrix(R).as_euler("ZYX")
        rpy.append((roll, pitch, yaw))
    target = np.concatenate([ee[:, :3], np.asarray(rpy)], axis=1)
    env.set_commands(velocity=np.zeros((4, 3)), ee_lpy_rpy=target)
    env.refresh_state()  # recompute every term on the current state (no physics step)
    r = env.term_values.numpy()[:, TERM_INDEX["ee_tracking"]]
    np.testing.assert_allclose(r, 1.0, atol=1e-4)
    np.testing.assert_allclose(env.term_values.numpy()[:, TERM_INDEX["ee_tracking_rotation"]], 1.0, atol=1e-4)
    far = target.copy()
    far[:, 0] += 0.3
    far[:, 3] += 1.0
    env.set_commands(ee_lpy_rpy=far)
    env.refresh_state()
    r_far = env.term_values.numpy()[:, TERM_INDEX["ee_tracking"]]
    # independent numpy value of r_chi: exp(-w k_l 0.3) * exp(-sum k_u |wrap(abg - abg*)|)
    k = env.reward_params
    abg_target = included_angles(euler_zyx_to_quat(far[:, 3], far[:, 4], far[:, 5]))
    d_abg = np.abs(wrap_to_pi(ee[:, 3:6] - abg_target))
    k_abg = np.array([k.k_abg[0], k.k_abg[1], k.k_abg[2]])
    expected = np.exp(-env.cfg.rewards.ee_tracking_w * k.k_lpy[0] * 0.3 - (d_abg * k_abg).sum(axis=1))
    np.testing.assert_allclose(r_far, expected, rtol=1e-3, atol=1e-5)
    # the rotation-angle row: exp(-w k_l 0.3) * exp(-k theta), theta from the EE's rotation to the far target's
    R_ee = Rotation.from_euler("ZYX", np.asarray(rpy)[:, ::-1])
    theta = (R_ee.inv() * Rotation.from_euler("ZYX", far[:, 5:2:-1])).magnitude()
    assert theta.min() > 0.3  # the far target turns the EE by a sizeable angle
    expected_rot = np.exp(-env.cfg.rewards.ee_tracking_w * k.k_lpy[0] * 0.3 - env.cfg.rewards.ee_rotation_k * theta)
    np.testing.assert_allclose(env.term_values.numpy()[:, TERM_INDEX["ee_tracking_rotation"]], expected_rot,
                               rtol=1e-3, atol=1e-5)


def test_standing_clock_and_observation_layout() -> None:
    """Zero velocity command -> clock [1,1,1,1]; non-zero -> sin(2 pi phase) of the trot offsets."""
    env = DuetEnv("go1_arx5", 2, device="cpu", stage=1, cfg=EnvConfig().replace(seed=0, randomize=False))
    env.set_commands(velocity=np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]]))
    env.step()
    obs = env.torch().loco_obs.numpy()
    np.testing.assert_allclose(obs[0, 31:35], 1.0)
    t = env.gait_phase.numpy()[1]
    phases = np.array([t, t + 0.5, t + 0.5, t]) % 1.0  # FR, FL, RR, RL with theta = [0.5, 0, 0]
    np.testing.assert_allclose(obs[1, 31:35], np.sin(2 * math.pi * phases), atol=1e-5)
    np.testing.assert_allclose(obs[1, 26], 2.0 * 0.8, atol=1e-6)  # vx scaled by 2


def test_invalid_ranges_fail_clearly() -> None:
    """An inverted command range raises ValueError with one line naming it."""
    with pytest.raises(ValueError, match="invalid command range l"):
        EnvConfig().replace(ranges=CommandRanges(l=(0.7, 0.3))).validate()


def test_exact_state_restore() -> None:
    """get_state/set_state reproduce the continuation bit for bit."""
    a = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=2))
    _run(a, 10, seed=1)
    st = a.get_state()
    ra = _run(a, 10, seed=5)
    b = DuetEnv("go1_arx5", 4, device="cpu", stage=1, cfg=EnvConfig().replace(seed=99))
    b.set_state(st)
    rb = _run(b, 10, seed=5)
    assert all(np.array_equal(x, y) for x, y in zip(ra, rb))


def test_non_finite_state_resets_only_that_env_and_is_counted() -> None:
    """A NaN injected into one world's joint velocities resets that env, bumps the counter, never leaks."""
    env = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=4, randomize=False))
    _run(env, 5, seed=0, scale=0.1)
    ref = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=4, randomize=False))
    _run(ref, 5, seed=0, scale=0.1)
    qd = env.sim.state_0.joint_qd.numpy().reshape(4, -1)
    qd[2, 8] = np.nan
    env.sim.state_0.joint_qd.assign(qd.reshape(-1))
    oa, ob = _run(env, 6, seed=3, scale=0.1), _run(ref, 6, seed=3, scale=0.1)
    assert int(env.nan_count.numpy()[0]) == 1 and int(ref.nan_count.numpy()[0]) == 0
    assert env.pop_episode_stats()["nan_resets"] == 1.0
    for x in oa:
        assert np.all(np.isfinite(x))
    assert (np.all(np.isfinite(env.sim.state_0.joint_q.numpy()))
            and np.all(np.isfinite(env.sim.state_0.joint_qd.numpy())))
    others = np.array([True, True, False, True])
    for x, y in zip(oa, ob):
        assert np.array_equal(x[others], y[others])  # other worlds untouched by the NaN and its reset


def test_gravity_randomization_reaches_the_solver() -> None:
    """A per-world gravity offset (here +2.5..3 m/s^2 on x) makes the standing robot drift toward +x."""
    cfg = EnvConfig().replace(seed=0, randomize=True, friction_range=(1.0, 1.0), added_mass_range=(0.0, 0.0),
                    motor_strength_range=(1.0, 1.0), motor_offset_range=(0.0, 0.0), init_base_vel=0.0,
                    init_joint_scale=(1.0, 1.0), gravity_offset_range=(2.5, 3.0))
    env = DuetEnv("go1_arx5", 2, device="cpu", stage=1, cfg=cfg)
    g = env.sim.model.gravity.numpy()
    assert np.all(g[:2, 0] >= 2.5) and np.all(np.abs(g[:2, 2] + 9.81) <= 3.0)
    flat = DuetEnv("go1_arx5", 2, device="cpu", stage=1, cfg=cfg.replace(gravity_offset_range=(0.0, 0.0)))
    for e in (env, flat):
        e.set_commands(velocity=np.zeros((2, 3)))
        _run(e, 25, seed=0, scale=0.0)
    # body-frame x velocity / roll-pitch differ: gravity tilts toward +x (world) -> base pitches or slides
    drift = env.base_state.numpy()[:, 0] - flat.base_state.numpy()[:, 0]
    assert np.all(drift > 0.002), drift


def test_push_moves_the_base() -> None:
    """set_push applies a world-frame force on the base COM for the given time (evaluation's 10-20 N push)."""
    cfg = EnvConfig().replace(seed=0, randomize=False, init_base_vel=0.0, init_joint_scale=(1.0, 1.0))
    env = DuetEnv("go1_arx5", 2, device="cpu", stage=1, cfg=cfg)
    env.set_commands(velocity=np.zeros((2, 3)))
    _run(env, 10, seed=0, scale=0.0)
    y0 = env.base_state.numpy()[:, 1].copy()
    env.set_push(np.array([[0.0, 60.0, 0.0], [0.0, 0.0, 0.0]]), duration_s=0.3)
    _run(env, 15, seed=0, scale=0.0)
    dy = env.base_state.numpy()[:, 1] - y0
    assert dy[0] > abs(dy[1]) + 0.05, dy  # the unpushed world only settles by millimetres
    assert env.push_steps.numpy().max() == 0  # the push ended after its duration


@pytest.mark.parametrize("robot", ["go2_arx5", "a1_arx5"])
def test_transfer_robots_run_in_the_env(robot: str) -> None:
    """The Go2 and A1 platforms build with the same observation/action sizes and step stably."""
    env = DuetEnv(robot, 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0))
    obs = _run(env, 30, seed=0, scale=0.2)
    v = env.torch()
    assert v.loco_obs.shape == (4, 47) and v.arm_obs.shape == (4, 31)
    assert all(np.all(np.isfinite(o)) for o in obs) and int(env.nan_count.numpy()[0]) == 0


def test_orientation_heuristic_term_and_weight_follow_the_env_state() -> None:
    """Stage 2: the orientation_heuristic column is (pitch - 0.4)^2 / (pitch + 0.3)^2 / 0 of the env's own base pitch
    and target-minus-base height (l sin p + 0.38 m - z_base), recomputed here in numpy; its weight is 0 by default
    (the paper's table) and the RewardConfig.stage2_reward_weights entry in both policies' rows when set."""
    from duetwarp.tables.obs_layout import BASE_STATE_COLUMNS, EE_TARGET_COLUMNS

    col = TERM_INDEX["orientation_heuristic"]
    off = DuetEnv("go1_arx5", 2, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0, randomize=False))
    assert off.weights.numpy()[:, col].tolist() == [0.0, 0.0]
    env = DuetEnv("go1_arx5", 16, device="cpu", stage=2,
                  cfg=EnvConfig().replace(seed=3, randomize=False,
                                          stage2_reward_weights=(("orientation_heuristic", -2.0),)))
    np.testing.assert_array_equal(env.weights.numpy()[:, col], [-2.0, -2.0])
    np.testing.assert_array_equal(np.delete(env.weights.numpy(), col, 1), np.delete(stage_weights(2), col, 1))
    v = env.torch()
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(40):
        v.arm_actions.copy_(torch.as_tensor(rng.normal(0.0, 0.5, (16, 8)), dtype=torch.float32))
        env.step()
        base, tgt = env.base_state.numpy(), env.ee_target.numpy()
        pitch, z = base[:, BASE_STATE_COLUMNS.index("pitch")], base[:, BASE_STATE_COLUMNS.index("z")]
        l, p = tgt[:, EE_TARGET_COLUMNS.index("l")], tgt[:, EE_TARGET_COLUMNS.index("p")]
        dz = l * np.sin(p) + 0.38 - z
        ref = np.where(dz < -0.1, (pitch - 0.4) ** 2, np.where(dz > 0.4, (pitch + 0.3) ** 2, 0.0))
        live = env.dones.numpy() == 0  # a reset env's state and target are already the next episode's
        np.testing.assert_allclose(env.term_values.numpy()[live, col], ref[live], atol=1e-5)
        seen |= {int(np.sign(d)) for d in np.where(dz < -0.1, -1, np.where(dz > 0.4, 1, 0))[live]}
    assert seen == {-1, 0, 1}  # targets below, beside and above the base were all checked
