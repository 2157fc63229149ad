"""Observation kernel of DuetEnv's step: the loco, arm and privileged observations from the step state.

Frames, layouts and the launch structs: ``duetwarp.kernels.env_structs``."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import gait as kg
from duetwarp.kernels.env_structs import (ARM, ARM_ACTION_DIM, ARM_JOINT_COUNT, ARM_OBS_DIM, BASE, CMD, EE, EE_TGT,
                                          EnvIndex, FOOT_COUNT, Histories, JointDefaults, LEG_JOINT_COUNT, LOCO,
                                          LOCO_OBS_DIM, PRIV, PRIV_OBS_DIM, StepState, WorldParams)

@wp.kernel
def observation_kernel(
    idx: EnvIndex,
    joints: JointDefaults,
    joint_q: wp.array(dtype=wp.float32),  # (N * coord_count,) of the observed state
    joint_qd: wp.array(dtype=wp.float32),  # (N * dof_count,)
    st: StepState,  # reads base_state, ee_state, foot_contact, collision_flag
    commands: wp.array2d(dtype=wp.float32),  # (N, 5) columns COMMAND_COLUMNS
    ee_target: wp.array2d(dtype=wp.float32),  # (N, 6) columns EE_TARGET_COLUMNS
    ee_target_6d: wp.array2d(dtype=wp.float32),  # (N, 6) 6D encoding of the target rotation
    gait_phase: wp.array(dtype=wp.float32),  # (N,) [cycles]
    hist: Histories,  # reads last_leg_actions, last_arm_actions
    world: WorldParams,
    obs_clip: float,
    loco_obs: wp.array2d(dtype=wp.float32),  # (N, LOCO_OBS_DIM) out
    arm_obs: wp.array2d(dtype=wp.float32),  # (N, ARM_OBS_DIM) out
    priv_obs: wp.array2d(dtype=wp.float32),  # (N, PRIV_OBS_DIM) out
):
    """Fill the loco, arm and privileged observations; every block at its duetwarp.tables.obs_layout offset and scale."""
    e = wp.tid()
    coord0 = e * idx.coord_count
    dof0 = e * idx.dof_count
    base_state = st.base_state
    ee_state = st.ee_state
    # loco observation (duetwarp.tables.obs_layout.LOCO_OBS_LAYOUT)
    for j in range(LEG_JOINT_COUNT):
        loco_obs[e, wp.static(LOCO["leg_q_minus_default"].offset) + j] = wp.static(
            LOCO["leg_q_minus_default"].scales[0]) * (joint_q[coord0 + idx.leg_coord[j]] - joints.leg_q[j])
        loco_obs[e, wp.static(LOCO["leg_qd"].offset) + j] = wp.static(LOCO["leg_qd"].scales[0]) * joint_qd[
            dof0 + idx.leg_dof[j]]
        loco_obs[e, wp.static(LOCO["last_leg_action"].offset) + j] = wp.static(LOCO["last_leg_action"].scales[0]) * (
            wp.clamp(hist.last_leg_actions[e, j], -obs_clip, obs_clip))
    for k in range(2):
        loco_obs[e, wp.static(LOCO["base_roll_pitch"].offset) + k] = wp.static(
            LOCO["base_roll_pitch"].scales[0]) * base_state[e, wp.static(BASE["roll"]) + k]
    for k in range(wp.static(LOCO["commands"].size)):
        loco_obs[e, wp.static(LOCO["commands"].offset) + k] = wp.static(LOCO["commands"].scales[k]) * commands[e, k]
    phases = kg.foot_phases(gait_phase[e], kg.GAIT_THETA1, kg.GAIT_THETA2, kg.GAIT_THETA3)
    standing = kg.is_standing(commands[e, wp.static(CMD["vx"])], commands[e, wp.static(CMD["vy"])],
                              commands[e, wp.static(CMD["wz"])], kg.STAND_CMD_NORM)
    clock = kg.gait_clock(phases, standing, kg.STANCE_FRACTION)
    for f in range(FOOT_COUNT):
        loco_obs[e, wp.static(LOCO["gait_clock"].offset) + f] = wp.static(LOCO["gait_clock"].scales[0]) * clock[f]
    # arm observation (ARM_OBS_LAYOUT)
    for j in range(ARM_JOINT_COUNT):
        arm_obs[e, wp.static(ARM["arm_q_minus_default"].offset) + j] = wp.static(
            ARM["arm_q_minus_default"].scales[0]) * (joint_q[coord0 + idx.arm_coord[j]] - joints.arm_q[j])
        arm_obs[e, wp.static(ARM["arm_qd"].offset) + j] = wp.static(ARM["arm_qd"].scales[0]) * joint_qd[
            dof0 + idx.arm_dof[j]]
    for k in range(3):
        arm_obs[e, wp.static(ARM["ee_target_lpy"].offset) + k] = wp.static(ARM["ee_target_lpy"].scales[0]) * (
            ee_target[e, wp.static(EE_TGT["l"]) + k])
    for k in range(6):
        arm_obs[e, wp.static(ARM["ee_target_6d"].offset) + k] = wp.static(ARM["ee_target_6d"].scales[0]) * (
            ee_target_6d[e, k])
    for k in range(2):
        arm_obs[e, wp.static(ARM["base_roll_pitch"].offset) + k] = wp.static(
            ARM["base_roll_pitch"].scales[0]) * base_state[e, wp.static(BASE["roll"]) + k]
    for j in range(ARM_ACTION_DIM):
        arm_obs[e, wp.static(ARM["last_arm_action"].offset) + j] = wp.static(ARM["last_arm_action"].scales[0]) * (
            wp.clamp(hist.last_arm_actions[e, j], -obs_clip, obs_clip))
    # privileged observation (PRIV_OBS_LAYOUT)
    for k in range(3):
        priv_obs[e, wp.static(PRIV["base_lin_vel"].offset) + k] = wp.static(PRIV["base_lin_vel"].scales[0]) * (
            base_state[e, wp.static(BASE["vx_b"]) + k])
        priv_obs[e, wp.static(PRIV["base_ang_vel"].offset) + k] = wp.static(PRIV["base_ang_vel"].scales[0]) * (
            base_state[e, wp.static(BASE["wx_b"]) + k])
        priv_obs[e, wp.static(PRIV["projected_gravity"].offset) + k] = wp.static(
            PRIV["projected_gravity"].scales[0]) * base_state[e, wp.static(BASE["gx_b"]) + k]
    priv_obs[e, wp.static(PRIV["base_height"].offset)] = wp.static(PRIV["base_height"].scales[0]) * base_state[
        e, wp.static(BASE["z"])]
    priv_obs[e, wp.static(PRIV["friction"].offset)] = wp.static(PRIV["friction"].scales[0]) * world.friction[e]
    priv_obs[e, wp.static(PRIV["added_mass"].offset)] = wp.static(PRIV["added_mass"].scales[0]) * world.added_mass[e]
    priv_obs[e, wp.static(PRIV["motor_strength_minus_one"].offset)] = wp.static(
        PRIV["motor_strength_minus_one"].scales[0]) * (world.motor_strength[e] - 1.0)
    for f in range(FOOT_COUNT):
        priv_obs[e, wp.static(PRIV["foot_contact"].offset) + f] = wp.static(PRIV["foot_contact"].scales[0]) * float(
            st.foot_contact[e, f])
    for k in range(3):
        priv_obs[e, wp.static(PRIV["ee_lpy"].offset) + k] = wp.static(PRIV["ee_lpy"].scales[0]) * ee_state[
            e, wp.static(EE["l"]) + k]
        priv_obs[e, wp.static(PRIV["ee_abg"].offset) + k] = wp.static(PRIV["ee_abg"].scales[0]) * ee_state[
            e, wp.static(EE["alpha"]) + k]
    priv_obs[e, wp.static(PRIV["arm_collision"].offset)] = wp.static(PRIV["arm_collision"].scales[0]) * float(
        st.collision_flag[e])
    # sanitize: never hand a non-finite value to the learner
    for k in range(LOCO_OBS_DIM):
        v = loco_obs[e, k]
        if not wp.isfinite(v):
            v = 0.0
        loco_obs[e, k] = wp.clamp(v, -obs_clip, obs_clip)
    for k in range(ARM_OBS_DIM):
        v = arm_obs[e, k]
        if not wp.isfinite(v):
            v = 0.0
        arm_obs[e, k] = wp.clamp(v, -obs_clip, obs_clip)
    for k in range(PRIV_OBS_DIM):
        v = priv_obs[e, k]
        if not wp.isfinite(v):
            v = 0.0
        priv_obs[e, k] = wp.clamp(v, -obs_clip, obs_clip)
