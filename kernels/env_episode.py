"""Episode kernels of DuetEnv's step: terminations (the reverse-pitch one included), the masked reset's new state and
the episode timers.

Frames, layouts and the launch structs: ``duetwarp.kernels.env_structs``."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import gait as kg
from duetwarp.kernels.env_structs import (ARM_ACTION_DIM, ARM_JOINT_COUNT, BASE, EE_TGT, EnvIndex, EpisodeLog,
                                          FOOT_COUNT, FREE_JOINT_DOFS, GRIPPER_JOINT_COUNT, Histories, JOINT_COUNT,
                                          JointDefaults, LEG_JOINT_COUNT, ResetParams, StepState)

@wp.kernel
def reverse_pitch_kernel(
    stage: wp.array(dtype=wp.int32),  # (1,) 1 or 2
    base_state: wp.array2d(dtype=wp.float32),  # (N, 16) columns BASE_STATE_COLUMNS
    ee_target: wp.array2d(dtype=wp.float32),  # (N, 6) columns EE_TARGET_COLUMNS
    ee_timer: wp.array(dtype=wp.int32),  # (N,) policy steps to the next EE target resample
    ee_hold: wp.array(dtype=wp.int32),  # (N,) hold time of the current target [policy steps]
    frame_height: float,  # EE target frame height above the ground [m]
    pitch_bound: float,  # [rad]
    dz_bound: float,  # [m]
    hold_share: float,  # [-]
    force_reset: wp.array(dtype=wp.int32),  # (N,) out: set to 1 where the body pitches away from the target
):
    """Stage 2: flag envs whose base pitches away from the EE target (the original's use_terminal_pitch): pitch <
    -pitch_bound while the target is > dz_bound below the base, or pitch > pitch_bound while it is > dz_bound above,
    once hold_share of the target's hold has passed (pitch positive = nose down). termination_kernel ends them."""
    e = wp.tid()
    if stage[0] != 2:
        return
    hold = ee_hold[e]
    if hold <= 0 or float(hold - ee_timer[e]) + 1.0e-4 < hold_share * float(hold):  # (float32 slack at the bound)
        return
    l = ee_target[e, wp.static(EE_TGT["l"])]
    p = ee_target[e, wp.static(EE_TGT["p"])]
    dz = l * wp.sin(p) + frame_height - base_state[e, wp.static(BASE["z"])]
    pitch = base_state[e, wp.static(BASE["pitch"])]
    if (pitch < -pitch_bound and dz < -dz_bound) or (pitch > pitch_bound and dz > dz_bound):
        force_reset[e] = 1


@wp.kernel
def termination_kernel(
    coord_count: int,
    dof_count: int,
    joint_q: wp.array(dtype=wp.float32),  # (N * coord_count,)
    joint_qd: wp.array(dtype=wp.float32),  # (N * dof_count,)
    base_state: wp.array2d(dtype=wp.float32),  # (N, 16) columns BASE_STATE_COLUMNS
    terminal_height: float,  # [m]
    max_episode_steps: int,
    rew_loco: wp.array(dtype=wp.float32),  # (N,) zeroed where the state is non-finite
    rew_arm: wp.array(dtype=wp.float32),  # (N,)
    episode_step: wp.array(dtype=wp.int32),  # (N,) incremented
    force_reset: wp.array(dtype=wp.int32),  # (N,) 1 = reset this env at this step (cleared here)
    dones: wp.array(dtype=wp.float32),  # (N,) out 1.0 if the episode ended this step
    time_outs: wp.array(dtype=wp.float32),  # (N,) out 1.0 if it ended by timeout only
    reset_env: wp.array(dtype=wp.int32),  # (N,) out
    world_mask: wp.array(dtype=wp.bool),  # (N + 1,) out for solver.reset
    art_mask: wp.array(dtype=wp.bool),  # (N,) out for eval_fk
    nan_count: wp.array(dtype=wp.int32),  # (1,) accumulated non-finite resets
    any_reset: wp.array(dtype=wp.int32),  # (1,) set to 1 if any env resets this step (zeroed before)
):
    """Flag envs to reset: fallen base, timeout, or any non-finite state (counted); zero their rewards if non-finite."""
    e = wp.tid()
    finite = bool(True)
    for c in range(coord_count):
        if not wp.isfinite(joint_q[e * coord_count + c]):
            finite = False
    for k in range(dof_count):
        if not wp.isfinite(joint_qd[e * dof_count + k]):
            finite = False
    if not (wp.isfinite(rew_loco[e]) and wp.isfinite(rew_arm[e])):
        finite = False
    step = episode_step[e] + 1
    episode_step[e] = step
    fell = base_state[e, wp.static(BASE["z"])] < terminal_height
    timeout = step >= max_episode_steps
    forced = force_reset[e] == 1
    force_reset[e] = 0
    done = fell or timeout or (not finite) or forced
    if not finite:
        wp.atomic_add(nan_count, 0, 1)
        rew_loco[e] = 0.0
        rew_arm[e] = 0.0
    d = float(0.0)
    t = float(0.0)
    r = int(0)
    if done:
        d = 1.0
        r = 1
        any_reset[0] = 1
        if timeout and finite and (not fell) and (not forced):
            t = 1.0
    dones[e] = d
    time_outs[e] = t
    reset_env[e] = r
    world_mask[e] = done
    art_mask[e] = done


@wp.kernel
def reset_kernel(
    idx: EnvIndex,
    joints: JointDefaults,
    params: ResetParams,
    reset_env: wp.array(dtype=wp.int32),  # (N,) 1 = reset env e
    rng: wp.array(dtype=wp.uint32),  # (N,) per-env RNG state (advanced)
    joint_q: wp.array(dtype=wp.float32),  # (N * coord_count,) out
    joint_qd: wp.array(dtype=wp.float32),  # (N * dof_count,) out
    hist: Histories,  # out: zeroed
    motor_offset: wp.array2d(dtype=wp.float32),  # (N, 12) out: redrawn [rad]
    episode_step: wp.array(dtype=wp.int32),  # (N,) out: 0
    gait_phase: wp.array(dtype=wp.float32),  # (N,) out: 0
    push_steps: wp.array(dtype=wp.int32),  # (N,) out: 0 (a running push ends)
    log: EpisodeLog,  # out: the finished episode's sums and length are added to the totals
):
    """Masked reset of env e: random yaw, standing height, default*U joints, random base velocity."""
    e = wp.tid()
    if reset_env[e] == 0:
        return
    s = rng[e]
    coord0 = e * idx.coord_count
    dof0 = e * idx.dof_count
    yaw = wp.pi * (2.0 * wp.randf(s) - 1.0)
    qy = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)
    joint_q[coord0 + 0] = 0.0
    joint_q[coord0 + 1] = 0.0
    joint_q[coord0 + 2] = params.init_height
    for k in range(4):
        joint_q[coord0 + 3 + k] = qy[k]
    for k in range(FREE_JOINT_DOFS):
        joint_qd[dof0 + k] = params.init_base_vel * (2.0 * wp.randf(s) - 1.0)
    for d in range(FREE_JOINT_DOFS, idx.dof_count):
        joint_qd[dof0 + d] = 0.0
    scale_lo = params.init_joint_scale[0]
    scale_hi = params.init_joint_scale[1]
    offset_lo = params.motor_offset[0]
    offset_hi = params.motor_offset[1]
    for j in range(LEG_JOINT_COUNT):
        q = joints.leg_q[j] * (scale_lo + (scale_hi - scale_lo) * wp.randf(s))
        joint_q[coord0 + idx.leg_coord[j]] = wp.clamp(q, joints.q_lower[j], joints.q_upper[j])
        motor_offset[e, j] = offset_lo + (offset_hi - offset_lo) * wp.randf(s)
        hist.leg_actions[e, j] = 0.0
        hist.last_leg_actions[e, j] = 0.0
        hist.last_last_leg_actions[e, j] = 0.0
        hist.last_leg_target[e, j] = 0.0
        hist.last_last_leg_target[e, j] = 0.0
    arm_lo = params.init_arm_joint_scale[0]
    arm_hi = params.init_arm_joint_scale[1]
    for j in range(ARM_JOINT_COUNT):
        q = joints.arm_q[j]
        if arm_hi != arm_lo:  # the original's default * U(0.5, 1.5) for every dof; no draw at a fixed scale
            q = wp.clamp(q * (arm_lo + (arm_hi - arm_lo) * wp.randf(s)), joints.q_lower[LEG_JOINT_COUNT + j],
                         joints.q_upper[LEG_JOINT_COUNT + j])
        joint_q[coord0 + idx.arm_coord[j]] = q
        hist.arm_target[e, j] = 0.0
        hist.last_arm_target[e, j] = 0.0
        hist.last_last_arm_target[e, j] = 0.0
    for j in range(GRIPPER_JOINT_COUNT):
        joint_q[coord0 + idx.grip_coord[j]] = joints.grip_q[j]
    for j in range(ARM_ACTION_DIM):
        hist.arm_actions[e, j] = 0.0
        hist.last_arm_actions[e, j] = 0.0
        hist.last_last_arm_actions[e, j] = 0.0
    for j in range(JOINT_COUNT):
        hist.last_dof_vel[e, j] = 0.0
    for f in range(FOOT_COUNT):
        hist.last_contacts[e, f] = 0
    wp.atomic_add(log.finished_count, 0, 1)
    wp.atomic_add(log.finished_length, 0, float(episode_step[e]))
    for i in range(log.episode_sums.shape[1]):
        wp.atomic_add(log.finished_sums, i, log.episode_sums[e, i])
        log.episode_sums[e, i] = 0.0
    episode_step[e] = 0
    gait_phase[e] = 0.0
    push_steps[e] = 0
    rng[e] = s


@wp.kernel
def advance_kernel(
    dt: float,  # policy step [s]
    gait_frequency: float,  # [Hz]
    st: StepState,  # reads foot_contact
    hist: Histories,  # out: shifted
    gait_phase: wp.array(dtype=wp.float32),  # (N,) out [cycles]
):
    """Shift action/target histories, store contacts and advance the gait phase by dt * frequency (mod 1)."""
    e = wp.tid()
    for j in range(LEG_JOINT_COUNT):
        hist.last_last_leg_actions[e, j] = hist.last_leg_actions[e, j]
        hist.last_leg_actions[e, j] = hist.leg_actions[e, j]
        hist.last_last_leg_target[e, j] = hist.last_leg_target[e, j]
        hist.last_leg_target[e, j] = hist.leg_target[e, j]
    for j in range(ARM_ACTION_DIM):
        hist.last_last_arm_actions[e, j] = hist.last_arm_actions[e, j]
        hist.last_arm_actions[e, j] = hist.arm_actions[e, j]
    for j in range(ARM_JOINT_COUNT):
        hist.last_last_arm_target[e, j] = hist.last_arm_target[e, j]
        hist.last_arm_target[e, j] = hist.arm_target[e, j]
    for f in range(FOOT_COUNT):
        hist.last_contacts[e, f] = st.foot_contact[e, f]
    gait_phase[e] = kg.gait_advance(gait_phase[e], dt, gait_frequency)
