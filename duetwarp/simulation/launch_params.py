"""The constant launch structs of DuetEnv's kernels, each filled from the EnvConfig section it mirrors:
``ActionParams`` <- ``actions``, ``RewardParams`` <- ``rewards`` (and the command ranges' scales), ``CommandParams``
<- ``commands``, ``ResetParams`` <- ``resets`` (duetwarp.kernels.env_structs)."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import env_kernels as K
from duetwarp.simulation.env_config import EnvConfig, orientation_reward_k


def action_params(cfg: EnvConfig, leg_scale: wp.array) -> K.ActionParams:
    """ActionParams of cfg.actions; leg_scale: the per-leg-joint scale array [rad per unit action] (its own buffer)."""
    a = cfg.actions
    ap = K.ActionParams()
    ap.leg_scale, ap.arm_scale, ap.clip_actions = leg_scale, a.arm_action_scale, a.clip_actions
    ap.guidance_scale = a.guidance_scale
    ap.store_clipped = int(a.store_clipped_actions)
    ap.pitch_clip, ap.roll_clip = wp.vec2(*a.guidance_pitch_clip), wp.vec2(*a.guidance_roll_clip)
    return ap


REWARD_SCALARS: tuple[str, ...] = (
    "lin_vel_sigma", "ang_vel_sigma", "contact_force_sigma", "contact_vel_sigma", "soft_dof_pos_limit",
    "foot_contact_force", "collision_force", "foot_clearance", "stance_length", "stance_width", "gait_frequency",
    "ee_tracking_w", "ee_rotation_k")
"""Scalars of RewardConfig that RewardParams holds under the same name."""


def reward_params(cfg: EnvConfig, dt: float) -> K.RewardParams:
    """RewardParams of cfg.rewards, the ranges' scales of r_chi (1 / width per component) and the target frame's
    height; dt: the policy step [s]."""
    rw, r = cfg.rewards, cfg.commands.ranges
    rp = K.RewardParams()
    rp.dt = dt
    rp.sigma_neg = rw.reward_sigma_neg
    for name in REWARD_SCALARS:
        setattr(rp, name, getattr(rw, name))
    rp.k_lpy = wp.vec3(*(1.0 / max(b - a, 1e-6) for a, b in (r.l, r.p, r.y)))
    rp.k_abg = wp.vec3(*orientation_reward_k(r))
    rp.frame_height = cfg.commands.ee_frame_height
    rp.heuristic_dz = wp.vec2(*rw.orientation_heuristic_dz)
    rp.heuristic_pitch = wp.vec2(*rw.orientation_heuristic_pitch)
    rp.guidance_scale = cfg.actions.guidance_scale
    return rp


def command_params(cfg: EnvConfig, dt: float) -> K.CommandParams:
    """CommandParams of cfg.commands: the sampling ranges and the resampling periods in policy steps of dt [s]."""
    c, r = cfg.commands, cfg.commands.ranges
    cp = K.CommandParams()
    cp.vx, cp.vy, cp.wz = wp.vec2(*r.vx), wp.vec2(*r.vy), wp.vec2(*r.wz)
    cp.pitch, cp.roll = wp.vec2(*r.pitch), wp.vec2(*r.roll)
    cp.l, cp.p, cp.y = wp.vec2(*r.l), wp.vec2(*r.p), wp.vec2(*r.y)
    cp.ee_roll, cp.ee_pitch, cp.ee_yaw = wp.vec2(*r.alpha), wp.vec2(*r.beta), wp.vec2(*r.gamma)
    cp.vel_period = max(1, int(round(c.vel_resample_s / dt)))
    cp.ee_hold = wp.vec2(c.ee_resample_s[0] / dt, c.ee_resample_s[1] / dt)
    cp.zero_share = c.zero_command_share
    return cp


def reset_params(cfg: EnvConfig, init_height: float) -> K.ResetParams:
    """ResetParams of cfg.resets; init_height: the robot's trunk height at a reset [m]."""
    s = cfg.resets
    rs = K.ResetParams()
    rs.init_height = float(init_height)
    rs.init_joint_scale = wp.vec2(*s.init_joint_scale)
    rs.init_arm_joint_scale = wp.vec2(*s.init_arm_joint_scale)
    rs.init_base_vel = s.init_base_vel
    rs.motor_offset = wp.vec2(*s.motor_offset_range)
    return rs


__all__ = ["action_params", "command_params", "reset_params", "reward_params"]
