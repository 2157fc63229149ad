"""Command kernels of DuetEnv's step: velocity / body / EE-target resampling and setting an EE target from (l, p, y,
roll, pitch, yaw).

Frames, layouts and the launch structs: ``duetwarp.kernels.env_structs``."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import math as km
from duetwarp.kernels.env_structs import (CMD, CommandParams, EE_TGT)

@wp.kernel
def command_kernel(
    cp: CommandParams,
    stage: wp.array(dtype=wp.int32),  # (1,) 1 or 2
    reset_env: wp.array(dtype=wp.int32),  # (N,) 1 = env e was reset this step
    freeze: wp.array(dtype=wp.int32),  # (1,) 1 = never resample (evaluation sets commands itself)
    vel_timer: wp.array(dtype=wp.int32),  # (N,) policy steps to the next velocity resample
    ee_timer: wp.array(dtype=wp.int32),  # (N,) policy steps to the next EE target resample
    ee_hold: wp.array(dtype=wp.int32),  # (N,) out: hold time of the current EE target [policy steps]
    rng: wp.array(dtype=wp.uint32),  # (N,) per-env RNG state (advanced)
    commands: wp.array2d(dtype=wp.float32),  # (N, 5) columns COMMAND_COLUMNS
    ee_target: wp.array2d(dtype=wp.float32),  # (N, 6) columns EE_TARGET_COLUMNS
    ee_target_6d: wp.array2d(dtype=wp.float32),  # (N, 6) 6D encoding of the target rotation
    ee_target_rpy: wp.array2d(dtype=wp.float32),  # (N, 3) sampled Z-Y-X Euler roll, pitch, yaw [rad]
):
    """Resample velocity commands every vel_period and EE targets every U(ee_hold) steps, or at reset.

    Every draw calls ``wp.randf(s, ...)`` here, on this kernel's local state ``s``: Warp passes scalars to a
    ``wp.func`` by value, so a helper that draws from a state it was given never advances the caller's state
    (each call would return the same number). Rule in docs/CONVENTIONS.md."""
    e = wp.tid()
    rst = reset_env[e] == 1
    if rst and stage[0] == 2:
        # a new episode starts without guidance: the previous episode's last pitch/roll command is cleared
        commands[e, wp.static(CMD["pitch"])] = 0.0
        commands[e, wp.static(CMD["roll"])] = 0.0
    if freeze[0] == 1:
        return
    s = rng[e]
    vt = vel_timer[e] - 1
    if rst or vt <= 0:
        vt = cp.vel_period
        if wp.randf(s) < cp.zero_share:
            commands[e, wp.static(CMD["vx"])] = 0.0
            commands[e, wp.static(CMD["vy"])] = 0.0
            commands[e, wp.static(CMD["wz"])] = 0.0
        else:
            commands[e, wp.static(CMD["vx"])] = wp.randf(s, cp.vx[0], cp.vx[1])
            commands[e, wp.static(CMD["vy"])] = wp.randf(s, cp.vy[0], cp.vy[1])
            commands[e, wp.static(CMD["wz"])] = wp.randf(s, cp.wz[0], cp.wz[1])
        if stage[0] == 1:
            commands[e, wp.static(CMD["pitch"])] = wp.randf(s, cp.pitch[0], cp.pitch[1])
            commands[e, wp.static(CMD["roll"])] = wp.randf(s, cp.roll[0], cp.roll[1])
    vel_timer[e] = vt
    et = ee_timer[e] - 1
    if stage[0] == 1:
        for k in range(6):
            ee_target[e, k] = 0.0
            ee_target_6d[e, k] = 0.0
        for k in range(3):
            ee_target_rpy[e, k] = 0.0
        ee_timer[e] = 0
        ee_hold[e] = 0
    else:
        if rst or et <= 0:
            et = int(wp.randf(s, cp.ee_hold[0], cp.ee_hold[1]))
            ee_hold[e] = et
            l = wp.randf(s, cp.l[0], cp.l[1])
            p = wp.randf(s, cp.p[0], cp.p[1])
            y = wp.randf(s, cp.y[0], cp.y[1])
            roll = wp.randf(s, cp.ee_roll[0], cp.ee_roll[1])
            pitch = wp.randf(s, cp.ee_pitch[0], cp.ee_pitch[1])
            yaw = wp.randf(s, cp.ee_yaw[0], cp.ee_yaw[1])
            set_ee_target(e, l, p, y, roll, pitch, yaw, ee_target, ee_target_6d, ee_target_rpy)
        ee_timer[e] = et
    rng[e] = s


@wp.func
def set_ee_target(
    e: int,
    l: float,
    p: float,
    y: float,
    roll: float,
    pitch: float,
    yaw: float,
    ee_target: wp.array2d(dtype=wp.float32),
    ee_target_6d: wp.array2d(dtype=wp.float32),
    ee_target_rpy: wp.array2d(dtype=wp.float32),
):
    """Store an EE target given spherical position [m, rad] and Z-Y-X Euler orientation [rad]."""
    R = km.euler_zyx_to_mat(roll, pitch, yaw)
    abg = km.included_angles(R)
    ee_target[e, wp.static(EE_TGT["l"])] = l
    ee_target[e, wp.static(EE_TGT["p"])] = p
    ee_target[e, wp.static(EE_TGT["y"])] = y
    for k in range(3):
        ee_target[e, wp.static(EE_TGT["alpha"]) + k] = abg[k]
        ee_target_6d[e, k] = R[k, 0]
        ee_target_6d[e, 3 + k] = R[k, 1]
    ee_target_rpy[e, 0] = roll
    ee_target_rpy[e, 1] = pitch
    ee_target_rpy[e, 2] = yaw


@wp.kernel
def set_ee_target_kernel(
    lpy_rpy: wp.array2d(dtype=wp.float32),  # (N, 6) l [m], p, y, roll, pitch, yaw [rad]
    ee_target: wp.array2d(dtype=wp.float32),
    ee_target_6d: wp.array2d(dtype=wp.float32),
    ee_target_rpy: wp.array2d(dtype=wp.float32),
):
    """Set EE targets for every env from explicit values (evaluation, scripted play)."""
    e = wp.tid()
    set_ee_target(e, lpy_rpy[e, 0], lpy_rpy[e, 1], lpy_rpy[e, 2], lpy_rpy[e, 3], lpy_rpy[e, 4], lpy_rpy[e, 5],
                  ee_target, ee_target_6d, ee_target_rpy)
