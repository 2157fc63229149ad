"""Training recipes (duetwarp/recipes.py) and the original recipe's new pieces: the recipe resolution, the reward
weights' axis pairing, the original's arm smoothness terms, the reverse-pitch termination, random episode phases,
arm reset noise, and the loco policy's EE-target input (widening, runner buffers, export)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import warp as wp

from duetwarp.config import ModelConfig, TrainConfig
from duetwarp.simulation.env_config import CommandRanges, EnvConfig, orientation_reward_k
from duetwarp.recipes import (ORIGINAL_SWITCHES, UnknownRecipeError, apply_env_overrides, apply_recipe, env_overrides,
                              recipe_switches)


# ---------------------------------------------------------------------------------------------- recipe resolution
def test_original_recipe_sets_every_switch_and_the_command_line_wins() -> None:
    """apply_recipe writes each switch's model settings and reward weights; a flag or weight given explicitly stays;
    applying it twice changes nothing; --recipe-without leaves one switch out."""
    cfg = TrainConfig(recipe="original")
    applied = apply_recipe(cfg)
    assert cfg.model.loco_ee_target and cfg.model.arm_fk_orientation
    w = cfg.stage2_weight_overrides()
    assert w["arm_guidance"] == 0.0 and w["orientation_heuristic"] == -2.0 and w["tracking_lin_vel"] == 0.7
    assert w["arm_smoothness"] == 0.0 and w["arm_action_rate"] == -0.1 and w["arm_control_smoothness_1"] == -0.1
    assert w["arm_action_smoothness_1"] == w["arm_action_smoothness_2"] == -0.5
    assert applied and apply_recipe(cfg) == [] and cfg.stage2_weight_overrides() == w
    # the command line wins: an explicit weight and an explicit model flag
    cfg = TrainConfig(recipe="original", stage2_reward_weights=["arm_guidance=-3"])
    cfg.model.loco_ee_target = False
    apply_recipe(cfg, given={"loco_ee_target", "stage2_reward_weights"})
    assert not cfg.model.loco_ee_target and cfg.stage2_weight_overrides()["arm_guidance"] == -3.0
    # one switch out
    cfg = TrainConfig(recipe="original", recipe_without=["loco_sees_target", "no_guidance_l1"])
    apply_recipe(cfg)
    assert not cfg.model.loco_ee_target and "arm_guidance" not in cfg.stage2_weight_overrides()
    assert cfg.model.arm_fk_orientation
    # the paper recipe is the code's defaults
    cfg = TrainConfig()
    assert apply_recipe(cfg) == [] and env_overrides("paper") == {}
    # unified: the cooperative actors' model inputs are skipped, the rewards apply
    cfg = TrainConfig(recipe="original", variant="unified")
    apply_recipe(cfg)
    cfg.validate()
    assert not cfg.model.loco_ee_target and cfg.stage2_weight_overrides()["arm_guidance"] == 0.0


def test_original_rotation_is_the_original_with_the_rotation_reward() -> None:
    """original_rotation resolves to the original's settings plus r_chi's weight 0 and the rotation row's 1; without
    its rotation_reward switch it is the original exactly (weights, model, env); a continuation's inherited weights
    stay untouched by the idempotent second application."""
    orig = TrainConfig(recipe="original")
    apply_recipe(orig)
    rot = TrainConfig(recipe="original_rotation")
    apply_recipe(rot)
    w, wo = rot.stage2_weight_overrides(), orig.stage2_weight_overrides()
    assert w["ee_tracking"] == 0.0 and w["ee_tracking_rotation"] == 1.0
    assert {k: v for k, v in w.items() if k not in ("ee_tracking", "ee_tracking_rotation")} == wo
    assert "ee_tracking" not in wo and "ee_tracking_rotation" not in wo
    assert rot.model == orig.model and env_overrides("original_rotation") == env_overrides("original")
    back = TrainConfig(recipe="original_rotation", recipe_without=["rotation_reward"])
    apply_recipe(back)
    assert back.stage2_weight_overrides() == wo and back.model == orig.model
    assert apply_recipe(rot) == [] and rot.stage2_weight_overrides() == w
    # the command line still wins over the switch
    cli = TrainConfig(recipe="original_rotation", stage2_reward_weights=["ee_tracking=0.5"])
    apply_recipe(cli, given={"stage2_reward_weights"})
    assert cli.stage2_weight_overrides()["ee_tracking"] == 0.5


def test_original_rotation_wide_draws_the_evaluation_orientations() -> None:
    """original_rotation_wide is original_rotation with the target's roll, pitch, yaw ranges set to the evaluation's
    (weights and model alike; without eval_orientation_ranges it is original_rotation exactly), and an env built with
    it draws each angle uniformly on +-pi/2 (tests/test_random_draws.py's tests), independent of the others."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.tables.metrics import EVAL_RANGES
    from test_random_draws import assert_independent, assert_uniform

    rot, wide = TrainConfig(recipe="original_rotation"), TrainConfig(recipe="original_rotation_wide")
    apply_recipe(rot)
    apply_recipe(wide)
    assert wide.stage2_weight_overrides() == rot.stage2_weight_overrides() and wide.model == rot.model
    ov, ov_rot = env_overrides("original_rotation_wide"), env_overrides("original_rotation")
    assert {k: v for k, v in ov.items() if k not in ("ranges.alpha", "ranges.beta", "ranges.gamma")} == ov_rot
    assert env_overrides("original_rotation_wide", ["eval_orientation_ranges"]) == ov_rot
    env_cfg = apply_env_overrides(EnvConfig().replace(seed=5), ov)
    r = env_cfg.commands.ranges
    assert (r.alpha, r.beta, r.gamma) == (EVAL_RANGES["alpha"], EVAL_RANGES["beta"], EVAL_RANGES["gamma"])
    assert (r.alpha, r.beta, r.gamma) != (CommandRanges().alpha, CommandRanges().beta, CommandRanges().gamma)
    assert r.l == (0.30, 0.77) and r.p == CommandRanges().p  # positions keep the recipe's ranges
    env = DuetEnv("go1_arx5", 1024, device="cpu", stage=2, cfg=env_cfg, capture=False)
    rpy = []
    for _ in range(4):
        env.reset_all()
        rpy.append(env.ee_target_rpy.numpy().copy())
    rpy = np.concatenate(rpy)
    for k, name in enumerate(("roll", "pitch", "yaw")):
        assert_uniform(rpy[:, k], -0.5 * math.pi, 0.5 * math.pi, name)
    assert_independent({"roll": rpy[:, 0], "pitch": rpy[:, 1], "yaw": rpy[:, 2]})


def test_recipe_env_overrides() -> None:
    """The original recipe's env settings land in an EnvConfig copy (ranges too); --recipe-without removes one."""
    base = EnvConfig()
    env = apply_env_overrides(base, env_overrides("original"))
    assert env.commands.ranges.l == (0.30, 0.77) and env.commands.ranges.p == base.commands.ranges.p
    assert env.resets.reverse_pitch_termination and env.resets.random_initial_episode_step
    assert env.resets.init_arm_joint_scale == (0.5, 1.5) and env.actions.store_clipped_actions
    assert not base.actions.store_clipped_actions
    assert not base.resets.reverse_pitch_termination and base.commands.ranges.l == (0.30, 0.70)  # the default is untouched
    env = apply_env_overrides(base, env_overrides("original", ["l_range_0p77", "arm_reset_noise"]))
    assert env.commands.ranges.l == base.commands.ranges.l and env.resets.init_arm_joint_scale == (1.0, 1.0) and env.resets.reverse_pitch_termination
    env.validate()
    assert len({s.name for s in ORIGINAL_SWITCHES}) == len(ORIGINAL_SWITCHES)


def test_unknown_recipe_or_switch_is_one_line(capsys) -> None:
    """train.py refuses an unknown recipe or switch with one error line before anything is built."""
    import train

    with pytest.raises(UnknownRecipeError, match="choose one of: paper, original"):
        recipe_switches("papers")
    with pytest.raises(UnknownRecipeError, match="not a switch of recipe 'paper'"):
        recipe_switches("paper", ["loco_sees_target"])
    for argv in (["--recipe", "nope"], ["--recipe", "original", "--recipe-without", "nope"]):
        assert train.main(["--device", "cpu", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:") and "nope" in err[0]


# ---------------------------------------------------------------------------------------------- reward axis pairing
def _included(R: np.ndarray) -> np.ndarray:
    """(alpha, beta, gamma) = (atan2(r21, r11), atan2(r32, r22), atan2(r13, r33)) of a rotation (paper's equation)."""
    return np.array([math.atan2(R[1, 0], R[0, 0]), math.atan2(R[2, 1], R[1, 1]), math.atan2(R[0, 2], R[2, 2])])


@pytest.mark.parametrize("axis,row", [("z", "gamma"), ("x", "alpha"), ("y", "beta")])
def test_orientation_reward_weights_follow_the_physical_axis(axis: str, row: str) -> None:
    """A small pure rotation about one physical axis costs delta / width of that axis' sampling range (roll = the
    alpha row, pitch = beta, yaw = gamma), whichever included angle carries it, as the original pairs them."""
    from scipy.spatial.transform import Rotation

    ranges = CommandRanges()
    k = np.array(orientation_reward_k(ranges))
    delta = 0.05
    cost = float(np.sum(k * np.abs(_included(Rotation.from_euler(axis, delta).as_matrix()))))
    lo, hi = getattr(ranges, row)
    assert cost == pytest.approx(delta / (hi - lo), rel=1e-6)


def test_env_uses_the_paired_weights() -> None:
    """DuetEnv's reward constants are orientation_reward_k of its command ranges."""
    from duetwarp.simulation.env import DuetEnv

    env = DuetEnv("go1_arx5", 2, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0))
    np.testing.assert_allclose(np.array(env.reward_params.k_abg), orientation_reward_k(env.cfg.commands.ranges), rtol=1e-6)


# ---------------------------------------------------------------------------------------------- env pieces
@pytest.fixture(scope="module")
def noisy_env():
    """Stage-2 env with the original's reset pieces (arm reset noise, random episode phases), 64 envs."""
    from duetwarp.simulation.env import DuetEnv

    cfg = EnvConfig().replace(seed=4, init_arm_joint_scale=(0.5, 1.5), random_initial_episode_step=True)
    return DuetEnv("go1_arx5", 64, device="cpu", stage=2, cfg=cfg)


def test_random_initial_episode_steps_are_spread(noisy_env) -> None:
    """random_initial_episode_step spreads the counters uniformly over [0, episode length); off, all start at 0."""
    steps = noisy_env.episode_step.numpy()
    top = noisy_env.max_episode_steps
    assert steps.min() >= 0 and steps.max() < top
    assert len(np.unique(steps)) > 50  # 64 draws of 1000 values
    # uniform: mean top/2 within 4 standard errors (std of U(0, top) = top / sqrt(12))
    assert abs(steps.mean() - top / 2) < 4 * top / math.sqrt(12 * len(steps))
    from duetwarp.simulation.env import DuetEnv

    plain = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=4))
    assert (plain.episode_step.numpy() == 0).all()


def test_arm_reset_noise_is_default_times_uniform(noisy_env) -> None:
    """With init_arm_joint_scale (0.5, 1.5) every arm joint starts at default * U(0.5, 1.5) (clamped); the default
    (1, 1) keeps the arm exactly at its default."""
    env = noisy_env
    lay = env.sim.layout
    q = env.sim.state_0.joint_q.numpy().reshape(env.num_envs, lay.coord_count)
    arm_coord = env.index.arm_coord.numpy()
    default = env.default_arm_q.numpy()
    lo = env.q_lower.numpy()[12:]
    hi = env.q_upper.numpy()[12:]
    arm_q = q[:, arm_coord]
    moving = np.abs(default) > 1e-3
    assert moving.any(), "the ARX5 default pose has non-zero joints"
    ratio = arm_q[:, moving] / default[moving]
    inside = (arm_q[:, moving] > lo[moving] + 1e-6) & (arm_q[:, moving] < hi[moving] - 1e-6)
    r = ratio[inside]
    assert r.min() >= 0.5 - 1e-5 and r.max() <= 1.5 + 1e-5 and r.std() > 0.2  # U(0.5, 1.5): std 0.289
    assert abs(r.mean() - 1.0) < 4 * 0.289 / math.sqrt(r.size)
    np.testing.assert_allclose(arm_q[:, ~moving], 0.0, atol=1e-6)  # default 0 stays 0 (multiplicative)
    from duetwarp.simulation.env import DuetEnv

    plain = DuetEnv("go1_arx5", 4, device="cpu", stage=2, cfg=EnvConfig().replace(seed=4))
    qp = plain.sim.state_0.joint_q.numpy().reshape(4, lay.coord_count)[:, arm_coord]
    np.testing.assert_array_equal(qp, np.broadcast_to(default, qp.shape))


def test_original_arm_smoothness_terms_against_numpy(noisy_env) -> None:
    """arm_action_rate, arm_action_smoothness_1/2 and arm_control_smoothness_1 of a random stage-2 rollout equal
    numpy on the actions and the arm PD targets clamp(default + 0.25 clip(a, 10), limits), recomputed here."""
    from duetwarp.tables.rewards import TERM_INDEX

    env = noisy_env
    v = env.torch()
    g = torch.Generator().manual_seed(3)
    default = env.default_arm_q.numpy()
    lo, hi = env.q_lower.numpy()[12:], env.q_upper.numpy()[12:]
    acts, tgts, terms, dones = [], [], [], []
    for _ in range(12):
        a = torch.randn(env.num_envs, 8, generator=g) * 0.8
        v.arm_actions.copy_(a)
        v.leg_actions.copy_(torch.randn(env.num_envs, 12, generator=g) * 0.3)
        env.step()
        a = a.numpy()
        acts.append(a)
        tgts.append(np.clip(default + env.cfg.actions.arm_action_scale * np.clip(a[:, :6], -10, 10), lo, hi))
        terms.append(env.term_values.numpy().copy())
        dones.append(v.dones.numpy().copy())
    np.testing.assert_allclose(env.arm_target.numpy(), tgts[-1], atol=1e-6)
    s = env.cfg.actions.guidance_scale
    checked = 0
    for t in range(2, 12):
        ok = (dones[t - 1] == 0) & (dones[t - 2] == 0)  # no reset inside the three steps
        tv = terms[t][ok]
        rate = np.sum((acts[t][:, :6] - acts[t - 1][:, :6]) ** 2, 1)[ok]
        sm1 = np.sum((tgts[t] - tgts[t - 1]) ** 2, 1)[ok]
        sm2 = np.sum((tgts[t] - 2 * tgts[t - 1] + tgts[t - 2]) ** 2, 1)[ok]
        ctl = s * s * np.sum((acts[t][:, 6:] - acts[t - 1][:, 6:]) ** 2, 1)[ok]
        for name, want in (("arm_action_rate", rate), ("arm_action_smoothness_1", sm1),
                           ("arm_action_smoothness_2", sm2), ("arm_control_smoothness_1", ctl)):
            np.testing.assert_allclose(tv[:, TERM_INDEX[name]], want, rtol=1e-4, atol=1e-6, err_msg=name)
        checked += int(ok.sum())
    assert checked > 300


@pytest.mark.parametrize("store", [True, False])
def test_clipped_action_history(store: bool) -> None:
    """With store_clipped_actions (the original recipe's clipped_action_history) the env's action buffers, the
    observations' previous actions and the action-rate terms carry clip(a, +-10) as the released code's self.actions
    does; without it (the paper recipe) the raw actions (the observation clipped at obs_clip 100). Against numpy on a
    two-step rollout with actions beyond the clip."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, LOCO_OBS_LAYOUT, block_slots
    from duetwarp.tables.rewards import TERM_INDEX

    cfg = EnvConfig().replace(seed=2, store_clipped_actions=store)
    env = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=cfg)
    v = env.torch()
    c, oc = env.cfg.actions.clip_actions, env.cfg.obs_clip
    g = torch.Generator().manual_seed(7)
    acts = []
    for _ in range(2):
        leg = torch.randn(8, 12, generator=g) * 30.0  # most entries beyond +-10, a few beyond +-100
        arm = torch.randn(8, 8, generator=g) * 30.0
        v.leg_actions.copy_(leg)
        v.arm_actions.copy_(arm)
        env.step()
        acts.append((leg.numpy(), arm.numpy()))
    assert not v.dones.numpy().any()
    (leg0, arm0), (leg1, arm1) = acts
    kept = (lambda a: np.clip(a, -c, c)) if store else (lambda a: a)
    np.testing.assert_allclose(env.leg_actions.numpy(), kept(leg1), rtol=1e-6)
    np.testing.assert_allclose(env.arm_actions.numpy(), kept(arm1), rtol=1e-6)
    lo = block_slots(LOCO_OBS_LAYOUT)["last_leg_action"]
    ao = block_slots(ARM_OBS_LAYOUT)["last_arm_action"]
    np.testing.assert_allclose(v.loco_obs.numpy()[:, lo.offset:lo.offset + lo.size], np.clip(kept(leg1), -oc, oc),
                               rtol=1e-6)
    np.testing.assert_allclose(v.arm_obs.numpy()[:, ao.offset:ao.offset + ao.size], np.clip(kept(arm1), -oc, oc),
                               rtol=1e-6)
    terms = env.term_values.numpy()
    np.testing.assert_allclose(terms[:, TERM_INDEX["action_rate"]], np.sum((kept(leg1) - kept(leg0)) ** 2, 1),
                               rtol=1e-4)
    np.testing.assert_allclose(terms[:, TERM_INDEX["arm_action_rate"]],
                               np.sum((kept(arm1[:, :6]) - kept(arm0[:, :6])) ** 2, 1), rtol=1e-4)
    assert (np.abs(leg1) > c).mean() > 0.5  # the clip binds in this rollout


def test_reverse_pitch_kernel_cases() -> None:
    """reverse_pitch_kernel flags exactly the envs whose base pitches > 0.2 rad away from a target > 0.1 m below or
    above it, once 60 % of the hold has passed, in stage 2 only (independent table of cases)."""
    from duetwarp.kernels import env_kernels as K
    from duetwarp.tables.obs_layout import BASE_STATE_COLUMNS, EE_TARGET_COLUMNS

    frame, base_z = 0.38, 0.30
    # (pitch [rad], target height vs base [m], hold elapsed share, expected flag)
    cases = [(-0.25, -0.2, 0.7, 1), (-0.15, -0.2, 0.7, 0), (0.3, -0.2, 0.7, 0), (-0.25, -0.2, 0.5, 0),
             (0.25, 0.2, 0.7, 1), (0.25, 0.05, 0.7, 0), (-0.3, 0.2, 0.9, 0), (-0.25, -0.05, 0.9, 0),
             (0.21, 0.12, 0.61, 1), (-0.21, -0.12, 0.6, 1)]
    n, hold = len(cases), 100
    base = np.zeros((n, len(BASE_STATE_COLUMNS)), np.float32)
    tgt = np.zeros((n, len(EE_TARGET_COLUMNS)), np.float32)
    timer = np.zeros(n, np.int32)
    for i, (pitch, dz, share, _) in enumerate(cases):
        base[i, BASE_STATE_COLUMNS.index("z")] = base_z
        base[i, BASE_STATE_COLUMNS.index("pitch")] = pitch
        p = -math.pi / 2 * 0.9 if dz < 0 else math.pi / 2 * 0.9  # l sin(p) + frame - base_z = dz
        tgt[i, EE_TARGET_COLUMNS.index("p")] = p
        tgt[i, EE_TARGET_COLUMNS.index("l")] = (dz - frame + base_z) / math.sin(p)
        timer[i] = hold - int(round(share * hold))
    for stage, want in ((2, [c[3] for c in cases]), (1, [0] * n)):
        out = wp.zeros(n, dtype=wp.int32, device="cpu")
        wp.launch(K.reverse_pitch_kernel, dim=n, device="cpu",
                  inputs=[wp.array([stage], dtype=wp.int32, device="cpu"), wp.array(base, device="cpu"),
                          wp.array(tgt, device="cpu"), wp.array(timer, device="cpu"),
                          wp.array(np.full(n, hold, np.int32), device="cpu"), frame, 0.2, 0.1, 0.6],
                  outputs=[out])
        assert out.numpy().tolist() == want


def test_reverse_pitch_termination_ends_episodes_in_the_env() -> None:
    """In a stage-2 env whose targets all lie far below the base and whose pitch bound (-1 rad) makes any standing
    pitch count as pitching away, every env ends once 60 % of its 100-step hold has passed, not before (the counter
    of a hold reads 0 steps elapsed at its first step, so the first termination is at step 61); with the switch off
    the same rollout does not end."""
    from duetwarp.simulation.env import DuetEnv

    def rollout(on: bool) -> tuple[int, int]:
        cfg = EnvConfig().replace(seed=2, reverse_pitch_termination=on, reverse_pitch=-1.0, episode_length_s=20.0)
        env = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=cfg)
        v = env.torch()
        lpy_rpy = np.tile(np.array([0.6, -1.2, 0.0, 0.0, 0.0, 0.0], np.float32), (8, 1))  # ~0.54 m below the frame
        env.set_commands(velocity=np.zeros((8, 3), np.float32), ee_lpy_rpy=lpy_rpy, freeze=False)
        env.ee_hold.assign(np.full(8, 100, np.int32))
        env.ee_timer.assign(np.full(8, 100, np.int32))
        first = -1
        for t in range(70):
            v.leg_actions.zero_()
            v.arm_actions.zero_()
            env.step()
            if first < 0 and float(v.dones.sum()) > 0:
                first = t + 1
        return first, int(env.pop_episode_stats()["episodes"])

    first_on, episodes_on = rollout(True)
    first_off, episodes_off = rollout(False)
    assert first_on == 61 and episodes_on == 8  # 60 % of a 100-step hold
    assert first_off == -1 and episodes_off == 0


# ---------------------------------------------------------------------------------------------- loco EE-target input
def _loco_models():
    from duetwarp.learning.policy_io import build_policies

    plain = build_policies("roboduet", torch.device("cpu"), TrainConfig(cuda_graphs=False)).loco.actor_critic
    cfg = TrainConfig.from_settings(cuda_graphs=False, model=ModelConfig(loco_ee_target=True))
    wide = build_policies("roboduet", torch.device("cpu"), cfg).loco.actor_critic
    return plain, wide


def test_loco_target_widening_keeps_actions_and_values() -> None:
    """widen_loco_state puts a plain loco policy into the target-reading one with zero columns: same actions and
    values for any target, for a full learner state and a weights-only one; the widths follow the layout."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.learning.policy_io import LOCO_TARGET_DIM, loco_input, loco_sees_target, widen_loco_state
    from duetwarp.ppo.algorithm import PPO

    plain, wide = _loco_models()
    assert LOCO_TARGET_DIM == 9 and not loco_sees_target(plain) and loco_sees_target(wide)
    torch.manual_seed(0)
    for p in plain.parameters():
        p.data.normal_(0.0, 0.3)
    learner = PPO(plain, cuda_graph=False)
    learner.init_storage(4, 2)
    g = torch.Generator().manual_seed(1)
    L, P = DuetEnv.LOCO_OBS_DIM, DuetEnv.PRIV_OBS_DIM
    obs, arm = torch.randn(32, L, generator=g), torch.randn(32, DuetEnv.ARM_OBS_DIM, generator=g)
    priv, target = torch.randn(32, P, generator=g), arm[:, 12:21]
    for state in (learner.state_dict(), {"model": plain.state_dict()}):
        widened = widen_loco_state(state, wide)
        wide.load_state_dict(widened["model"])
        torch.testing.assert_close(wide.act_inference(loco_input(obs, arm, True)), plain.act_inference(obs))
        torch.testing.assert_close(wide.value(torch.cat([obs, priv, target], 1)), plain.value(torch.cat([obs, priv], 1)))
        assert ("optimizer" in widened) == ("optimizer" in state)


def test_runner_feeds_the_loco_its_target() -> None:
    """A run with --loco-ee-target feeds the loco actor [loco_obs | arm obs target blocks] and its critic
    [loco_obs | priv | target]; zeros in stage 1, the sampled target in stage 2."""
    from duetwarp.learning.runner import Runner

    cfg = TrainConfig.from_settings(device="cpu", num_envs=4, stage1_iterations=1, stage2_iterations=1, steps_per_env=2,
                      tensorboard=False, cuda_graphs=False, model=ModelConfig(loco_ee_target=True))
    r = Runner(cfg, quiet=True)
    v = r.views
    r._fill_obs()
    torch.testing.assert_close(r.loco_actor_obs[:, :47], v.loco_obs)
    assert (r.loco_actor_obs[:, 47:] == 0).all() and (r.loco_critic_obs[:, -9:] == 0).all()
    r._enter_stage2()
    r.env.step()
    r._fill_obs()
    target = v.arm_obs[:, 12:21]
    assert target.abs().sum() > 0
    torch.testing.assert_close(r.loco_actor_obs[:, 47:], target)
    torch.testing.assert_close(r.loco_critic_obs[:, 47 + 24:], target)
    assert r.alg.loco.actor_critic.num_actor_obs == 56


def test_export_passes_the_target_to_the_loco() -> None:
    """The exported pair gives a target-reading loco policy the arm obs' target columns (same as loco_input)."""
    from duetwarp.deployment.export import CooperativeActors
    from duetwarp.learning.policy_io import build_policies, loco_input

    cfg = TrainConfig.from_settings(cuda_graphs=False, model=ModelConfig(loco_ee_target=True))
    alg = build_policies("roboduet", torch.device("cpu"), cfg)
    actors = CooperativeActors(alg.loco.actor_critic, alg.arm.actor_critic).eval()
    g = torch.Generator().manual_seed(2)
    lo, ao = torch.randn(5, 47, generator=g), torch.randn(5, 31, generator=g)
    legs, _ = actors(lo, ao)
    torch.testing.assert_close(legs, alg.loco.actor_critic.act_inference(loco_input(lo, ao, True)))
    changed = ao.clone()
    changed[:, 12:21] += 1.0
    assert not torch.allclose(actors(lo, changed)[0], legs)  # it reads the target


def test_reward_weight_overrides_have_one_reader() -> None:
    """The command line's NAME=WEIGHT strings and EnvConfig's (name, weight) pairs go through one parser with the same
    result and the same one-line refusals."""
    from duetwarp.tables.rewards import parse_weight_overrides

    assert parse_weight_overrides(["arm_guidance=0", "orientation_heuristic=-2", "arm_guidance=-1"]) == \
        parse_weight_overrides((("arm_guidance", 0.0), ("orientation_heuristic", -2.0), ("arm_guidance", -1.0))) == \
        {"arm_guidance": -1.0, "orientation_heuristic": -2.0}
    for bad in (["no_term=1"], (("no_term", 1.0),)):
        with pytest.raises(ValueError, match="no reward term"):
            parse_weight_overrides(bad)
    with pytest.raises(ValueError, match="finite weight"):
        EnvConfig().replace(stage2_reward_weights=(("arm_guidance", float("inf")),)).validate()
    with pytest.raises(ValueError, match="NAME=WEIGHT"):
        TrainConfig(stage2_reward_weights=["arm_guidance"]).stage2_weight_overrides()
