"""Action kernels of DuetEnv's step: raw actions -> PD joint targets and the guidance command, and the base pushes.

Frames, layouts and the launch structs: ``duetwarp.kernels.env_structs``."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels.env_structs import (ARM_ACTION_DIM, ARM_JOINT_COUNT, ActionParams, CMD, EnvIndex,
                                          GRIPPER_JOINT_COUNT, Histories, JointDefaults, LEG_JOINT_COUNT)

# actions -> PD targets (coordinate layout), guidance -> loco pitch/roll commands
# ----------------------------------------------------------------------------------------------
@wp.kernel
def apply_actions_kernel(
    idx: EnvIndex,
    joints: JointDefaults,
    params: ActionParams,
    stage: wp.array(dtype=wp.int32),  # (1,) 1 or 2
    hist: Histories,  # reads leg/arm actions (clips them in place if params.store_clipped), writes leg/arm_target
    motor_offset: wp.array2d(dtype=wp.float32),  # (N, 12) [rad]
    commands: wp.array2d(dtype=wp.float32),  # (N, 5) out: pitch/roll overwritten in stage 2
    joint_target_q: wp.array(dtype=wp.float32),  # (N * coord_count,) out: Newton control targets (coord layout)
):
    """Write leg/arm/gripper PD targets; in stage 2 turn the arm's 2 guidance actions into pitch/roll commands. With
    params.store_clipped the action buffers keep the clipped actions (the released code's self.actions)."""
    e = wp.tid()
    coord0 = e * idx.coord_count
    clip = params.clip_actions
    keep = params.store_clipped != 0  # the clipped action replaces the raw one (the obs and rewards read it)
    for j in range(LEG_JOINT_COUNT):
        a = wp.clamp(hist.leg_actions[e, j], -clip, clip)
        if keep:
            hist.leg_actions[e, j] = a
        t = joints.leg_q[j] + params.leg_scale[j] * a + motor_offset[e, j]
        t = wp.clamp(t, joints.q_lower[j], joints.q_upper[j])
        hist.leg_target[e, j] = t
        joint_target_q[coord0 + idx.leg_coord[j]] = t
    arm_on = stage[0] == 2
    if keep:
        for j in range(ARM_ACTION_DIM):  # 6 joint + 2 guidance actions
            hist.arm_actions[e, j] = wp.clamp(hist.arm_actions[e, j], -clip, clip)
    for j in range(ARM_JOINT_COUNT):
        t = joints.arm_q[j]
        if arm_on:
            a = wp.clamp(hist.arm_actions[e, j], -clip, clip)
            t = wp.clamp(t + params.arm_scale * a, joints.q_lower[LEG_JOINT_COUNT + j],
                         joints.q_upper[LEG_JOINT_COUNT + j])
        hist.arm_target[e, j] = t
        joint_target_q[coord0 + idx.arm_coord[j]] = t
    for j in range(GRIPPER_JOINT_COUNT):
        joint_target_q[coord0 + idx.grip_coord[j]] = joints.grip_q[j]
    if arm_on:
        guide = params.guidance_scale
        commands[e, wp.static(CMD["pitch"])] = wp.clamp(guide * hist.arm_actions[e, ARM_JOINT_COUNT], params.pitch_clip[0],
                                                        params.pitch_clip[1])
        commands[e, wp.static(CMD["roll"])] = wp.clamp(guide * hist.arm_actions[e, ARM_JOINT_COUNT + 1], params.roll_clip[0],
                                                       params.roll_clip[1])


@wp.kernel
def push_kernel(
    push_force: wp.array2d(dtype=wp.float32),  # (N, 3) world-frame force on the base COM [N]
    push_steps: wp.array(dtype=wp.int32),  # (N,) remaining policy steps of the push
    dof_count: int,
    joint_f: wp.array(dtype=wp.float32),  # (N * dof_count,) generalized forces; free-joint slots 0..5
):
    """Write the (persistent) base push wrench into the free-joint slots of control.joint_f."""
    e = wp.tid()
    on = push_steps[e] > 0
    for k in range(3):
        f = float(0.0)
        if on:
            f = push_force[e, k]
        joint_f[e * dof_count + k] = f
        joint_f[e * dof_count + 3 + k] = 0.0
    if on:
        push_steps[e] = push_steps[e] - 1


@wp.kernel
def random_push_kernel(
    period_steps: int,  # policy steps between pushes (0 = off)
    duration_steps: int,  # policy steps a push lasts
    f_lo: float,  # [N]
    f_hi: float,  # [N]
    episode_step: wp.array(dtype=wp.int32),  # (N,)
    rng: wp.array(dtype=wp.uint32),  # (N,) per-env RNG state (advanced)
    push_force: wp.array2d(dtype=wp.float32),  # (N, 3) out: world-frame force on the base COM [N]
    push_steps: wp.array(dtype=wp.int32),  # (N,) out: remaining policy steps of the push
):
    """Start a random horizontal push of magnitude U(f_lo, f_hi) every period_steps (training option)."""
    e = wp.tid()
    if period_steps <= 0:
        return
    if episode_step[e] > 0 and episode_step[e] % period_steps == 0:
        s = rng[e]
        mag = f_lo + (f_hi - f_lo) * wp.randf(s)
        ang = 2.0 * wp.pi * wp.randf(s)
        push_force[e, 0] = mag * wp.cos(ang)
        push_force[e, 1] = mag * wp.sin(ang)
        push_force[e, 2] = 0.0
        push_steps[e] = duration_steps
        rng[e] = s
