"""The tables are the layout: every reward-term column holds its r_* function's value, every observation block holds
its physical quantity times its scale, at the offset the table gives (Warp CPU device).

One seeded stage-2 step on a hand-set state (frozen velocity commands and EE targets, fixed random actions, a few
warm-up steps so that the action histories and contacts are non-trivial). Each reward column is compared, by term
name, with the term's r_* function evaluated on the step's inputs; each observation block, by block name, with an
independent numpy computation of its quantity from the Newton state (scipy rotations). A column or block written
at another index than its table row fails here; a table row without a check here fails too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
import kernel_harness as kh
from duetwarp.tables.obs_layout import (ARM_OBS_LAYOUT, BASE_STATE_COLUMNS, EE_STATE_COLUMNS, LOCO_OBS_LAYOUT,
                                        PRIV_OBS_LAYOUT, block_slots, column_index)
from duetwarp.tables.rewards import REWARD_TERMS, TERM_INDEX

N = 6
DEV = "cpu"
BASE = column_index(BASE_STATE_COLUMNS)
EE = column_index(EE_STATE_COLUMNS)


def _np(a) -> np.ndarray:
    """Host copy of a Warp array."""
    return a.numpy().copy()


@pytest.fixture(scope="module")
def step() -> dict:
    """Run the hand-set step; return the env, the inputs it read before the step and every buffer after it."""
    # non-default reward constants: the kernels must read them from the config (their one home)
    cfg = EnvConfig().replace(seed=21, lin_vel_sigma=0.3, ang_vel_sigma=0.2, contact_force_sigma=90.0, contact_vel_sigma=8.0,
                    soft_dof_pos_limit=0.85, foot_contact_force=1.5, collision_force=0.2, foot_clearance=0.07,
                    stance_length=0.42, stance_width=0.32, gait_frequency=2.5, ee_tracking_w=2.5, ee_rotation_k=0.7,
                    orientation_heuristic_dz=(0.09, 0.11), orientation_heuristic_pitch=(0.35, -0.25))
    env = DuetEnv("go1_arx5", N, device=DEV, stage=2, cfg=cfg, capture=False)
    v = env.torch()
    lin = np.linspace(0.3, 1.0, N, dtype=np.float32)
    vel = np.stack([lin, -0.4 * lin, 0.6 - lin], 1)
    ee_rpy = np.stack([0.45 + 0.1 * lin, 0.4 * lin - 0.2, 0.8 * lin, 0.3 * lin, -0.4 * lin, 0.5 - lin], 1)
    env.set_commands(vel, ee_rpy)
    g = torch.Generator().manual_seed(4)
    for _ in range(6):
        v.leg_actions.copy_(0.4 * torch.randn(N, 12, generator=g))
        v.leg_actions[0, 2::3] = -6.0  # env 0 drives its calves past 90 % of their range (dof_pos_limits > 0)
        v.arm_actions.copy_(0.4 * torch.randn(N, 8, generator=g))
        before = {k: _np(getattr(env, k)) for k in (
            "last_leg_actions", "last_last_leg_actions", "last_leg_target", "last_last_leg_target",
            "last_arm_actions", "last_last_arm_actions", "last_arm_target", "last_last_arm_target", "last_dof_vel",
            "last_contacts", "gait_phase")}
        env.step()
    assert not env.dones.numpy().any(), "the hand-set step must not reset an env"
    after = {k: _np(getattr(env, k)) for k in (
        "leg_actions", "arm_actions", "leg_target", "arm_target", "commands", "ee_target", "ee_target_rpy", "base_state", "ee_state", "term_values",
        "loco_obs", "arm_obs", "priv_obs", "foot_contact", "friction", "added_mass", "motor_strength", "gait_phase")}
    nj = 18
    for k in ("jq", "jqd", "tau"):
        after[k] = _np(getattr(env, k)).reshape(N, nj)
    for k in ("foot_pos", "foot_vel", "foot_force"):
        after[k] = _np(getattr(env, k)).reshape(N, 4, 3)
    after["shape_force"] = _np(env.contact_sensor.total_force).reshape(N, -1, 3)
    return {"env": env, "before": before, "after": after, "vel": vel, "ee_rpy": ee_rpy}


# ------------------------------------------------------------------------------------------ reward columns
def _expected_terms(d: dict) -> dict[str, np.ndarray]:
    """Each term's r_* function evaluated on the step's inputs (the batched wrappers of the wp.funcs)."""
    env, b, a = d["env"], d["before"], d["after"]
    cfg, rp = env.cfg, env.reward_params
    bs, cmd, L = a["base_state"], a["commands"], 12
    v_b = bs[:, BASE["vx_b"]:BASE["vz_b"] + 1]
    w_b = bs[:, BASE["wx_b"]:BASE["wz_b"] + 1]
    g_b = bs[:, BASE["gx_b"]:BASE["gz_b"] + 1]
    phases, _, desired = kh.gait_step(wp_array(b["gait_phase"]), cmd[:, :3], dt=0.0, device=DEV)
    phases, desired = phases.numpy(), desired.numpy()
    cat = env.index.shape_category.numpy()
    contact_filt = ((a["foot_contact"] == 1) | (b["last_contacts"] == 1)).astype(np.float32)
    p_base = bs[:, BASE["x"]:BASE["z"] + 1]
    q_base = Rotation.from_euler("ZYX", bs[:, [BASE["yaw"], BASE["pitch"], BASE["roll"]]]).as_quat()
    lo, hi = env.q_lower.numpy(), env.q_upper.numpy()
    ee, tgt = a["ee_state"], a["ee_target"]
    k_lpy, k_abg = tuple(rp.k_lpy), tuple(rp.k_abg)
    f = lambda w: w.numpy()  # noqa: E731
    return {
        "tracking_lin_vel": f(kh.tracking_lin_vel_batch(v_b[:, :2], cmd[:, :2], cfg.rewards.lin_vel_sigma, DEV)),
        "tracking_ang_vel": f(kh.tracking_ang_vel_batch(w_b[:, 2], cmd[:, 2], cfg.rewards.ang_vel_sigma, DEV)),
        "tracking_contacts_shaped_force": f(kh.tracking_contacts_shaped_force_batch(a["foot_force"], desired,
                                                                                    cfg.rewards.contact_force_sigma, DEV)),
        "tracking_contacts_shaped_vel": f(kh.tracking_contacts_shaped_vel_batch(a["foot_vel"], desired,
                                                                                cfg.rewards.contact_vel_sigma, DEV)),
        "lin_vel_z": f(kh.lin_vel_z_batch(v_b, DEV)),
        "ang_vel_xy": f(kh.ang_vel_xy_batch(w_b, DEV)),
        "orientation_control": f(kh.orientation_control_batch(g_b, cmd[:, 3:5], (0.0, 0.0, -1.0), DEV)),
        "torques": f(kh.torques_batch(a["tau"][:, :L], DEV)),
        "dof_vel": f(kh.dof_vel_batch(a["jqd"][:, :L], DEV)),
        "dof_acc": f(kh.dof_acc_batch(a["jqd"][:, :L], b["last_dof_vel"][:, :L], cfg.policy_dt, DEV)),
        "action_rate": f(kh.action_rate_batch(a["leg_actions"], b["last_leg_actions"], DEV)),
        "action_smoothness_1": f(kh.action_smoothness_1_batch(a["leg_target"], b["last_leg_target"],
                                                              b["last_leg_actions"], DEV)),
        "action_smoothness_2": f(kh.action_smoothness_2_batch(a["leg_target"], b["last_leg_target"],
                                                              b["last_last_leg_target"], b["last_leg_actions"],
                                                              b["last_last_leg_actions"], DEV)),
        "collision": f(kh.collision_batch(a["shape_force"], cat, cfg.rewards.collision_force, DEV)[0]),
        "dof_pos_limits": f(kh.dof_pos_limits_batch(a["jq"], lo, hi, cfg.rewards.soft_dof_pos_limit, DEV)),
        "feet_slip": f(kh.feet_slip_batch(a["foot_vel"], contact_filt, DEV)),
        "feet_clearance_cmd_linear": f(kh.feet_clearance_cmd_linear_batch(
            a["foot_pos"], phases, desired, cfg.rewards.foot_clearance, float(env.index.foot_radius.numpy()[0]), DEV)),
        "raibert_heuristic": f(kh.raibert_heuristic_batch(a["foot_pos"], p_base, q_base, phases, cmd[:, [0, 2]],
                                                          cfg.rewards.gait_frequency, cfg.rewards.stance_length, cfg.rewards.stance_width,
                                                          DEV)),
        "loco_energy": f(kh.energy_batch(a["tau"][:, :L], a["jqd"][:, :L], DEV)),
        "hip_action_l2": f(kh.hip_action_l2_batch(a["leg_actions"], DEV)),
        "ee_tracking": f(kh.ee_tracking_batch(ee[:, 0:3], tgt[:, 0:3], ee[:, 3:6], tgt[:, 3:6], cfg.rewards.ee_tracking_w,
                                              k_lpy, k_abg, DEV)),
        "ee_tracking_rotation": _ee_tracking_rotation_reference(ee, tgt, a["ee_target_rpy"], cfg.rewards.ee_tracking_w,
                                                                np.array(k_lpy), cfg.rewards.ee_rotation_k),
        "arm_smoothness": f(kh.arm_smoothness_batch(a["arm_actions"], b["last_arm_actions"], DEV)),
        "arm_action_rate": f(kh.action_rate_batch(a["arm_actions"][:, :6], b["last_arm_actions"][:, :6], DEV)),
        "arm_action_smoothness_1": f(kh.action_smoothness_1_batch(a["arm_target"], b["last_arm_target"],
                                                                  b["last_arm_actions"][:, :6], DEV)),
        "arm_action_smoothness_2": f(kh.action_smoothness_2_batch(
            a["arm_target"], b["last_arm_target"], b["last_last_arm_target"], b["last_arm_actions"][:, :6],
            b["last_last_arm_actions"][:, :6], DEV)),
        "arm_control_smoothness_1": cfg.actions.guidance_scale ** 2 * np.sum(
            (a["arm_actions"][:, 6:] - b["last_arm_actions"][:, 6:]) ** 2, axis=1),
        "arm_guidance": f(kh.arm_guidance_batch(bs[:, [BASE["roll"], BASE["pitch"]]], cmd[:, 3:5], DEV)),
        "orientation_heuristic": f(kh.orientation_heuristic_batch(
            np.stack([bs[:, BASE["pitch"]], tgt[:, 0] * np.sin(tgt[:, 1]) + cfg.commands.ee_frame_height - bs[:, BASE["z"]]], 1),
            cfg.rewards.orientation_heuristic_dz, cfg.rewards.orientation_heuristic_pitch, DEV)),
        "arm_dof_vel": f(kh.dof_vel_batch(a["jqd"][:, L:], DEV)),
        "arm_dof_acc": f(kh.dof_acc_batch(a["jqd"][:, L:], b["last_dof_vel"][:, L:], cfg.policy_dt, DEV)),
        "arm_energy": f(kh.energy_batch(a["tau"][:, L:], a["jqd"][:, L:], DEV)),
    }


def _ee_tracking_rotation_reference(ee: np.ndarray, tgt: np.ndarray, tgt_rpy: np.ndarray, w: float, k_lpy: np.ndarray,
                                    k_rot: float) -> np.ndarray:  # fmt: skip
    """numpy / scipy ee_tracking_rotation: exp(-w sum k|d(l, p, y)|) exp(-k_rot theta), theta between the EE rotation
    (its 6D columns in ee_state, completed by their cross product) and the target's Z-Y-X roll, pitch, yaw."""
    x, y = ee[:, EE["r11"]:EE["r31"] + 1], ee[:, EE["r12"]:EE["r32"] + 1]
    R = np.stack([x, y, np.cross(x, y)], axis=2)
    R_t = Rotation.from_euler("ZYX", tgt_rpy[:, ::-1]).as_matrix()
    theta = (Rotation.from_matrix(R_t).inv() * Rotation.from_matrix(R)).magnitude()
    d = ee[:, 0:3] - tgt[:, 0:3]
    d[:, 1:] = (d[:, 1:] + np.pi) % (2 * np.pi) - np.pi
    return np.exp(-w * (np.abs(d) @ k_lpy) - k_rot * theta)


def wp_array(x: np.ndarray):
    """float32 Warp array on the test device."""
    import warp as wp

    return wp.array(np.asarray(x, np.float32), dtype=float, device=DEV)


def test_every_reward_column_is_its_term(step: dict) -> None:
    """term_values[:, TERM_INDEX[name]] equals r_name on the step's inputs, for every table row."""
    expected = _expected_terms(step)
    assert set(expected) == {t.name for t in REWARD_TERMS}, "every table row needs its check here"
    got = step["after"]["term_values"]
    assert got.shape[1] == len(REWARD_TERMS)
    for name, want in expected.items():
        col = got[:, TERM_INDEX[name]]
        np.testing.assert_allclose(col, want, rtol=2e-4, atol=1e-6, err_msg=f"reward column {name}")
    zero = [n for n, w in expected.items() if not np.any(np.abs(w) > 1e-6) and n != "collision"]
    assert not zero, f"the hand-set state leaves {zero} at zero: a moved column would go unnoticed"


# ------------------------------------------------------------------------------------------ observation blocks
def _quantities(d: dict) -> dict[str, dict[str, np.ndarray]]:
    """Unscaled physical quantity of every observation block, from the Newton state and the set commands."""
    env, a = d["env"], d["after"]
    lay, spec, s, model = env.sim.layout, env.spec, env.sim.state_0, env.sim.model
    q = s.joint_q.numpy().reshape(N, lay.coord_count)
    qd = s.joint_qd.numpy().reshape(N, lay.dof_count)
    body_q = s.body_q.numpy().reshape(N, lay.body_count, 7)
    body_qd = s.body_qd.numpy().reshape(N, lay.body_count, 6)
    com = model.body_com.numpy().reshape(N, lay.body_count, 3)
    trunk = body_q[:, lay.base_body]
    R = Rotation.from_quat(trunk[:, 3:7])
    yaw, pitch, roll = R.as_euler("ZYX").T
    w_world = body_qd[:, lay.base_body, 3:6]
    v_origin = body_qd[:, lay.base_body, 0:3] - np.cross(w_world, R.apply(com[:, lay.base_body]))
    # gait clock of the trot offsets theta = [0.5, 0, 0] (FR, FL, RR, RL); every command here is non-zero
    t = a["gait_phase"]
    clock = np.sin(2 * math.pi * (np.stack([t, t + 0.5, t + 0.5, t], 1) % 1.0))
    # EE in the yaw frame at the frame height
    X_ee = body_q[:, lay.ee_body]
    R_ee = Rotation.from_quat(X_ee[:, 3:7])
    p_ee = X_ee[:, :3] + R_ee.apply(np.asarray(spec.ee_offset))
    heading = Rotation.from_euler("z", np.arctan2(R.apply([1, 0, 0])[:, 1], R.apply([1, 0, 0])[:, 0])[:, None])
    rel = heading.inv().apply(p_ee - np.stack([trunk[:, 0], trunk[:, 1], np.full(N, env.cfg.commands.ee_frame_height)], 1))
    lpy = np.stack([np.linalg.norm(rel, axis=1), np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1])),
                    np.arctan2(rel[:, 1], rel[:, 0])], 1)
    Rm = (heading.inv() * R_ee).as_matrix()
    abg = np.stack([np.arctan2(Rm[:, 1, 0], Rm[:, 0, 0]), np.arctan2(Rm[:, 2, 1], Rm[:, 1, 1]),
                    np.arctan2(Rm[:, 0, 2], Rm[:, 2, 2])], 1)
    ee_rpy = d["ee_rpy"]
    R_tgt = Rotation.from_euler("ZYX", ee_rpy[:, [5, 4, 3]]).as_matrix()
    cat = env.index.shape_category.numpy()
    force = a["shape_force"]
    foot_force = force[:, env.index.foot_shape.numpy()]
    arm_touch = (np.linalg.norm(force[:, cat == 2], axis=2) > env.cfg.rewards.collision_force).any(axis=1)
    cmd = a["commands"]
    return {
        "loco": {
            "leg_q_minus_default": q[:, lay.leg_coord] - np.asarray(spec.default_leg_q),
            "leg_qd": qd[:, lay.leg_dof],
            "base_roll_pitch": np.stack([roll, pitch], 1),
            "commands": np.concatenate([d["vel"], cmd[:, 3:5]], 1),
            "gait_clock": clock,
            "last_leg_action": a["leg_actions"],
        },
        "arm": {
            "arm_q_minus_default": q[:, lay.arm_coord] - np.asarray(spec.default_arm_q),
            "arm_qd": qd[:, lay.arm_dof],
            "ee_target_lpy": ee_rpy[:, :3],
            "ee_target_6d": np.concatenate([R_tgt[:, :, 0], R_tgt[:, :, 1]], 1),
            "base_roll_pitch": np.stack([roll, pitch], 1),
            "last_arm_action": a["arm_actions"],
        },
        "priv": {
            "base_lin_vel": R.inv().apply(v_origin),
            "base_ang_vel": R.inv().apply(w_world),
            "projected_gravity": R.inv().apply([0.0, 0.0, -1.0]),
            "base_height": trunk[:, 2:3],
            "friction": a["friction"][:, None],
            "added_mass": a["added_mass"][:, None],
            "motor_strength_minus_one": a["motor_strength"][:, None] - 1.0,
            "foot_contact": (foot_force[:, :, 2] > env.cfg.rewards.foot_contact_force).astype(np.float32),
            "ee_lpy": lpy,
            "ee_abg": abg,
            "arm_collision": arm_touch[:, None].astype(np.float32),
        },
    }


@pytest.mark.parametrize("which,layout", [("loco", LOCO_OBS_LAYOUT), ("arm", ARM_OBS_LAYOUT),
                                          ("priv", PRIV_OBS_LAYOUT)])
def test_every_observation_block_is_its_quantity_times_its_scale(step: dict, which: str, layout: tuple) -> None:
    """obs[:, offset:offset + size] == scale * quantity for every block of the layout, at the table's offset."""
    quantities = _quantities(step)[which]
    assert set(quantities) == {b.name for b in layout}, "every block needs its check here"
    obs = step["after"][f"{which}_obs"]
    for name, slot in block_slots(layout).items():
        want = np.asarray(quantities[name], np.float64).reshape(N, slot.size) * np.asarray(slot.scales)
        got = obs[:, slot.offset:slot.offset + slot.size]
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=2e-4, err_msg=f"{which} observation block {name}")
    assert obs.shape[1] == sum(b.size for b in layout)


def test_layout_helpers() -> None:
    """block_slots accumulates offsets, expands scalar scales, rejects duplicate names and wrong scale counts."""
    slots = block_slots(LOCO_OBS_LAYOUT)
    assert slots["leg_qd"].offset == 12 and slots["leg_qd"].scales == (0.05,) * 12
    assert slots["commands"].offset == 26 and slots["commands"].scales == (2.0, 2.0, 0.25, 1.0, 1.0)
    assert slots["last_leg_action"].offset + 12 == DuetEnv.LOCO_OBS_DIM
    from duetwarp.tables.obs_layout import ObsBlock

    with pytest.raises(ValueError, match="twice"):
        block_slots((ObsBlock("a", 1, 1.0, ""), ObsBlock("a", 2, 1.0, "")))
    with pytest.raises(ValueError, match="2 scales for 3"):
        block_slots((ObsBlock("a", 3, (1.0, 2.0), ""),))


def test_policy_io_loads_without_the_simulator() -> None:
    """duetwarp.learning.policy_io (checkpoint weights <-> policies, used by ship, export and the native-MuJoCo replay) takes
    its sizes from the tables (obs_layout), which equal the env's and the kernels': importing it loads neither Warp
    nor Newton."""
    import subprocess
    import sys

    code = ("import sys, duetwarp.learning.policy_io; "
            "print(int('warp' in sys.modules), int('newton' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "0"]
    from duetwarp.tables import obs_layout as o
    from duetwarp.kernels import env_kernels as K

    for name in ("LOCO_OBS_DIM", "ARM_OBS_DIM", "PRIV_OBS_DIM", "LEG_ACTION_DIM", "ARM_ACTION_DIM"):
        assert getattr(o, name) == getattr(DuetEnv, name) == getattr(K, name), name
    assert o.ARM_JOINT_ACTIONS == K.ARM_JOINT_COUNT


def test_named_column_spans_cover_their_columns() -> None:
    """The Python readers' spans of commands and ee_state name exactly the columns the kernels' tables give them."""
    from duetwarp.kernels import env_kernels as K
    from duetwarp.tables.obs_layout import (CMD_BODY, CMD_VELOCITY, COMMAND_COLUMNS, EE_LPY, EE_ROT6D,
                                            EE_STATE_COLUMNS, column_span)

    assert COMMAND_COLUMNS[CMD_VELOCITY] == ("vx", "vy", "wz") and COMMAND_COLUMNS[CMD_BODY] == ("pitch", "roll")
    assert (CMD_VELOCITY.start, CMD_BODY.start) == (K.CMD["vx"], K.CMD["pitch"])
    assert EE_STATE_COLUMNS[EE_LPY] == ("l", "p", "y") and EE_LPY.start == K.EE["l"]
    assert EE_STATE_COLUMNS[EE_ROT6D] == ("r11", "r21", "r31", "r12", "r22", "r32") and EE_ROT6D.start == K.EE["r11"]
    with pytest.raises(ValueError):
        column_span(COMMAND_COLUMNS, "roll", "vx")
