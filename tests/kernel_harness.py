"""Test harness for the env's Warp functions: one batched kernel (prefix ``_k_``) and one Python wrapper (suffix
``_batch``) per ``@wp.func`` of ``duetwarp.kernels.math`` / ``gait`` / ``reward_terms`` that the tests check.

Each wrapper takes (N, ...) numpy / torch / Warp arrays on "cpu" or "cuda" and returns freshly allocated (N,)
Warp arrays; 2-D inputs are (N, n) rows. This is test scaffolding only: the env never launches these kernels.
(No ``from __future__ import annotations`` here: the kernel factories' closures need evaluated annotations.)
"""

from typing import Any

import numpy as np
import warp as wp

from duetwarp.kernels import gait as kg
from duetwarp.kernels import math as km
from duetwarp.kernels import reward_terms as kr

wp.set_module_options({"enable_backward": False})


def as_warp(x: Any, dtype: Any, device: str = "cpu") -> wp.array:
    """Return ``x`` (wp.array, torch tensor, numpy array or nested list) as a Warp array of ``dtype`` on ``device``."""
    if dtype is float:
        dtype = wp.float32
    if isinstance(x, wp.array):
        return x if x.device == wp.get_device(device) else x.to(device)
    if type(x).__module__.startswith("torch"):
        wp.init()
        a = wp.from_torch(x.contiguous().float(), dtype=dtype)
        return a if a.device == wp.get_device(device) else a.to(device)
    return wp.array(np.ascontiguousarray(np.asarray(x, dtype=np.float32)), dtype=dtype, device=device)


def launch_map(kernel: Any, n: int, inputs: list, out_dtypes: list, device: str = "cpu") -> list:
    """Launch a 1-D batched kernel over ``n`` envs with ``inputs`` then fresh outputs of ``out_dtypes``; return them."""
    outs = [wp.empty(n, dtype=d, device=device) for d in out_dtypes]
    wp.launch(kernel, dim=n, inputs=list(inputs) + outs, device=device)
    return outs


def _run(kernel: Any, first: wp.array, inputs: list, device: str, out_dtype: Any = float) -> wp.array:
    """Launch kernel over first.shape[0] envs with inputs and return its single output."""
    return launch_map(kernel, first.shape[0], inputs, [out_dtype], device)[0]


def _unary(kernel: Any, x: Any, in_dtype: Any, out_dtype: Any, device: str) -> wp.array:
    """Run a one-input batched kernel and return its single output array."""
    a = as_warp(x, in_dtype, device)
    return launch_map(kernel, a.shape[0], [a], [out_dtype], device)[0]


def _vec3(v: Any) -> wp.vec3:
    """Host tuple -> wp.vec3."""
    return wp.vec3(*[float(x) for x in v])


# ----------------------------------------------------------------------------------------------
# duetwarp.kernels.math
# ----------------------------------------------------------------------------------------------


def _map1(func: Any, in_dtype: Any, out_dtype: Any) -> Any:
    """Batched kernel out[i] = func(x[i]) of a one-argument wp.func."""

    @wp.kernel(module="unique")
    def k(x: wp.array(dtype=in_dtype), out: wp.array(dtype=out_dtype)):
        i = wp.tid()
        out[i] = func(x[i])

    return k


def _map1_batch(func: Any, in_dtype: Any, out_dtype: Any, doc: str) -> Any:
    """Python wrapper (N, ...) -> (N,) Warp array of the batched kernel of a one-argument wp.func."""
    kernel = _map1(func, in_dtype, out_dtype)

    def batch(x: Any, device: str = "cpu") -> wp.array:
        return _unary(kernel, x, in_dtype, out_dtype, device)

    batch.__doc__ = doc
    return batch


quat_yaw_batch = _map1_batch(km.quat_yaw, wp.quat, float, "Heading yaw [rad] of (N, 4) xyzw quaternions.")
quat_heading_batch = _map1_batch(km.quat_heading, wp.quat, wp.quat, "Yaw-only quaternions of (N, 4) xyzw ones.")
quat_to_rpy_zyx_batch = _map1_batch(km.quat_to_rpy_zyx, wp.quat, wp.vec3,
                                    "Z-Y-X (roll, pitch, yaw) [rad] of (N, 4) xyzw quaternions.")
projected_gravity_batch = _map1_batch(km.projected_gravity, wp.quat, wp.vec3,
                                      "World (0, 0, -1) in the base frame of (N, 4) xyzw quaternions.")
included_angles_batch = _map1_batch(km.included_angles, wp.mat33, wp.vec3,
                                    "Paper included angles (alpha, beta, gamma) [rad] of (N, 3, 3) rotations.")
lpy_from_point_batch = _map1_batch(km.lpy_from_point, wp.vec3, wp.vec3,
                                   "(l [m], p, y [rad]) of (N, 3) yaw-frame points [m].")


@wp.kernel
def _k_rotation_angle(R_a: wp.array(dtype=wp.mat33), R_b: wp.array(dtype=wp.mat33), out: wp.array(dtype=float)):
    """Batched rotation_angle."""
    i = wp.tid()
    out[i] = km.rotation_angle(R_a[i], R_b[i])


def rotation_angle_batch(R_a: Any, R_b: Any, device: str = "cpu") -> wp.array:
    """rotation_angle [rad] of (N, 3, 3) rotation pairs."""
    a = as_warp(R_a, wp.mat33, device)
    return _run(_k_rotation_angle, a, [a, as_warp(R_b, wp.mat33, device)], device)


@wp.kernel
def _k_world_to_yaw_frame(q: wp.array(dtype=wp.quat), v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    """Batched world_to_yaw_frame."""
    i = wp.tid()
    out[i] = km.world_to_yaw_frame(q[i], v[i])


@wp.kernel
def _k_yaw_frame_to_world(q: wp.array(dtype=wp.quat), v: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    """Batched yaw_frame_to_world."""
    i = wp.tid()
    out[i] = km.yaw_frame_to_world(q[i], v[i])


@wp.kernel
def _k_euler_zyx_to_mat(rpy: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.mat33)):
    """Batched euler_zyx_to_mat; rpy rows are (roll, pitch, yaw) rad."""
    i = wp.tid()
    e = rpy[i]
    out[i] = km.euler_zyx_to_mat(e[0], e[1], e[2])


@wp.kernel
def _k_ee_pose_in_yaw_frame(
    ee_pos: wp.array(dtype=wp.vec3),
    ee_quat: wp.array(dtype=wp.quat),
    base_pos: wp.array(dtype=wp.vec3),
    base_quat: wp.array(dtype=wp.quat),
    frame_height: float,
    out_lpy: wp.array(dtype=wp.vec3),
    out_R: wp.array(dtype=wp.mat33),
):
    """Batched ee_pose_in_yaw_frame."""
    i = wp.tid()
    lpy, R = km.ee_pose_in_yaw_frame(ee_pos[i], ee_quat[i], base_pos[i], base_quat[i], frame_height)
    out_lpy[i] = lpy
    out_R[i] = R


def world_to_yaw_frame_batch(q_base: Any, v_world: Any, device: str = "cpu") -> wp.array:
    """Rotate (N, 3) world vectors into the yaw-only frames of (N, 4) base quaternions -> (N,) vec3."""
    q = as_warp(q_base, wp.quat, device)
    return launch_map(_k_world_to_yaw_frame, q.shape[0], [q, as_warp(v_world, wp.vec3, device)], [wp.vec3], device)[0]


def yaw_frame_to_world_batch(q_base: Any, v_yaw: Any, device: str = "cpu") -> wp.array:
    """Rotate (N, 3) yaw-frame vectors back into the world for (N, 4) base quaternions -> (N,) vec3."""
    q = as_warp(q_base, wp.quat, device)
    return launch_map(_k_yaw_frame_to_world, q.shape[0], [q, as_warp(v_yaw, wp.vec3, device)], [wp.vec3], device)[0]


def euler_zyx_to_mat_batch(rpy: Any, device: str = "cpu") -> wp.array:
    """Rz(yaw) Ry(pitch) Rx(roll) of (N, 3) rows (roll, pitch, yaw) [rad] -> (N,) mat33."""
    return _unary(_k_euler_zyx_to_mat, rpy, wp.vec3, wp.mat33, device)


def ee_pose_in_yaw_frame_batch(
    ee_pos: Any, ee_quat: Any, base_pos: Any, base_quat: Any, frame_height: float = 0.38, device: str = "cpu"
) -> tuple:
    """(lpy (N,) vec3, R (N,) mat33) of world EE poses in the yaw-only base frames at world height frame_height [m]."""
    a = as_warp(ee_pos, wp.vec3, device)
    ins = [a, as_warp(ee_quat, wp.quat, device), as_warp(base_pos, wp.vec3, device), as_warp(base_quat, wp.quat, device)]
    lpy, R = launch_map(_k_ee_pose_in_yaw_frame, a.shape[0], ins + [float(frame_height)], [wp.vec3, wp.mat33], device)
    return lpy, R


# ----------------------------------------------------------------------------------------------
# duetwarp.kernels.gait
# ----------------------------------------------------------------------------------------------


@wp.kernel
def _k_gait_step(
    gait_t: wp.array(dtype=float),
    cmd: wp.array(dtype=wp.vec3),
    dt: float,
    freq: float,
    theta: wp.vec3,
    shape: wp.vec3,  # (kappa, stance fraction, standing threshold)
    out_phases: wp.array(dtype=wp.vec4),
    out_clock: wp.array(dtype=wp.vec4),
    out_desired: wp.array(dtype=wp.vec4),
):
    """Advance gait_t [cycles] in place by dt*freq, then write raw phases, clock and desired contacts per env."""
    i = wp.tid()
    kappa, stance, stand_threshold = shape[0], shape[1], shape[2]
    t = kg.gait_advance(gait_t[i], dt, freq)
    gait_t[i] = t
    c = cmd[i]
    phases = kg.foot_phases(t, theta[0], theta[1], theta[2])
    standing = kg.is_standing(c[0], c[1], c[2], stand_threshold)
    out_phases[i] = phases
    out_clock[i] = kg.gait_clock(phases, standing, stance)
    out_desired[i] = kg.desired_contact_states(phases, standing, kappa, stance)


@wp.kernel
def _k_smoothed_contact(phi: wp.array(dtype=float), kappa: float, stance: float, out: wp.array(dtype=float)):
    """Batched smoothed_contact of scalar phases."""
    i = wp.tid()
    out[i] = kg.smoothed_contact(phi[i], kappa, stance)


def gait_step(
    gait_t: wp.array,
    cmd_vel: Any,
    dt: float = 0.02,
    freq: float = 3.0,
    theta: tuple = kg.GAIT_THETA,
    kappa: float = float(kg.KAPPA_GAIT),
    stance: float = float(kg.STANCE_FRACTION),
    stand_threshold: float = float(kg.STAND_CMD_NORM),
    device: str = "cpu",
) -> tuple:
    """Advance the (N,) float32 Warp array gait_t in place and return (phases, clock, desired) (N,) vec4 arrays.

    cmd_vel: (N, 3) rows (vx [m/s], vy [m/s], wz [rad/s]). dt = 0 evaluates at the current counter.
    """
    cmd = as_warp(cmd_vel, wp.vec3, device)
    n = gait_t.shape[0]
    ins = [gait_t, cmd, float(dt), float(freq), _vec3(theta), _vec3((kappa, stance, stand_threshold))]
    phases, clock, desired = launch_map(_k_gait_step, n, ins, [wp.vec4, wp.vec4, wp.vec4], device)
    return phases, clock, desired


def smoothed_contact_batch(phi: Any, kappa: float = 0.07, stance: float = 0.5, device: str = "cpu") -> wp.array:
    """Smoothed desired contact state (N,) float32 of (N,) foot phases [cycles]."""
    a = as_warp(phi, float, device)
    return launch_map(_k_smoothed_contact, a.shape[0], [a, float(kappa), float(stance)], [float], device)[0]


# ----------------------------------------------------------------------------------------------
# duetwarp.kernels.reward_terms
# ----------------------------------------------------------------------------------------------


@wp.kernel
def _k_tracking_lin_vel(v: wp.array(dtype=wp.vec2), cmd: wp.array(dtype=wp.vec2), sigma: float,
                        out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_tracking_lin_vel."""
    i = wp.tid()
    out[i] = kr.r_tracking_lin_vel(v[i], cmd[i], sigma)


@wp.kernel
def _k_tracking_ang_vel(wz: wp.array(dtype=float), cmd: wp.array(dtype=float), sigma: float,
                        out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_tracking_ang_vel."""
    i = wp.tid()
    out[i] = kr.r_tracking_ang_vel(wz[i], cmd[i], sigma)


@wp.kernel
def _k_contacts_shaped_force(f: wp.array2d(dtype=wp.vec3), c: wp.array(dtype=wp.vec4), sigma: float,
                             out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_tracking_contacts_shaped_force."""
    i = wp.tid()
    out[i] = kr.r_tracking_contacts_shaped_force(f[i], 0, c[i], sigma)


@wp.kernel
def _k_contacts_shaped_vel(v: wp.array2d(dtype=wp.vec3), c: wp.array(dtype=wp.vec4), sigma: float,
                           out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_tracking_contacts_shaped_vel."""
    i = wp.tid()
    out[i] = kr.r_tracking_contacts_shaped_vel(v[i], 0, c[i], sigma)


@wp.kernel
def _k_lin_vel_z(v: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """Batched r_lin_vel_z of base-frame linear velocities."""
    i = wp.tid()
    out[i] = kr.r_lin_vel_z(v[i][2])


@wp.kernel
def _k_ang_vel_xy(w: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """Batched r_ang_vel_xy of base-frame angular velocities."""
    i = wp.tid()
    out[i] = kr.r_ang_vel_xy(w[i][0], w[i][1])


@wp.kernel
def _k_orientation_control(g: wp.array(dtype=wp.vec3), pr_cmd: wp.array(dtype=wp.vec2), gdir: wp.vec3,
                           out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_orientation_control; pr_cmd rows (pitch_cmd, roll_cmd) [rad]."""
    i = wp.tid()
    out[i] = kr.r_orientation_control(g[i], pr_cmd[i][0], pr_cmd[i][1], gdir)


@wp.kernel
def _k_arm_guidance(rp: wp.array(dtype=wp.vec2), guide_pr: wp.array(dtype=wp.vec2), out: wp.array(dtype=float)):
    """Batched r_arm_guidance; rp rows (roll, pitch), guide_pr rows (a_pitch, a_roll) [rad]."""
    i = wp.tid()
    out[i] = kr.r_arm_guidance(rp[i][0], rp[i][1], guide_pr[i][0], guide_pr[i][1])


@wp.kernel
def _k_orientation_heuristic(pitch_dz: wp.array(dtype=wp.vec2), dz_bounds: wp.vec2, pitch_targets: wp.vec2,
                             out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_orientation_heuristic; pitch_dz rows (base pitch [rad], target-minus-base height [m])."""
    i = wp.tid()
    out[i] = kr.r_orientation_heuristic(pitch_dz[i][0], pitch_dz[i][1], dz_bounds[0], dz_bounds[1], pitch_targets[0],
                                        pitch_targets[1])


@wp.kernel
def _k_sum_sq(a: wp.array2d(dtype=float), out: wp.array(dtype=float)):
    """Batched r_torques / r_dof_vel over full rows."""
    i = wp.tid()
    out[i] = kr.r_torques(a[i], 0, a.shape[1])


@wp.kernel
def _k_dof_acc(qd: wp.array2d(dtype=float), qd_last: wp.array2d(dtype=float), dt: float, out: wp.array(dtype=float)):
    """Batched r_dof_acc over full rows."""
    i = wp.tid()
    out[i] = kr.r_dof_acc(qd[i], qd_last[i], 0, qd.shape[1], dt)


def _rows2(func: Any) -> Any:
    """Batched kernel out[i] = func(a[i], b[i], 0, n) of a wp.func over the full rows of two (N, n) arrays."""

    @wp.kernel(module="unique")
    def k(a: wp.array2d(dtype=float), b: wp.array2d(dtype=float), out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = func(a[i], b[i], 0, a.shape[1])

    return k


_k_action_rate = _rows2(kr.r_action_rate)
_k_arm_smoothness = _rows2(kr.r_arm_smoothness)
_k_energy = _rows2(kr.r_energy)


@wp.kernel
def _k_action_smoothness_1(t: wp.array2d(dtype=float), t1: wp.array2d(dtype=float), a1: wp.array2d(dtype=float),
                           out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_action_smoothness_1 over full rows."""
    i = wp.tid()
    out[i] = kr.r_action_smoothness_1(t[i], t1[i], a1[i], 0, t.shape[1])


@wp.kernel
def _k_action_smoothness_2(t: wp.array2d(dtype=float), t1: wp.array2d(dtype=float), t2: wp.array2d(dtype=float),
                           a1: wp.array2d(dtype=float), a2: wp.array2d(dtype=float), out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_action_smoothness_2 over full rows."""
    i = wp.tid()
    out[i] = kr.r_action_smoothness_2(t[i], t1[i], t2[i], a1[i], a2[i], 0, t.shape[1])


@wp.kernel
def _k_dof_pos_limits(q: wp.array2d(dtype=float), lo: wp.array(dtype=float), hi: wp.array(dtype=float), soft: float,
                      out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_dof_pos_limits; limits (n,) shared by all envs."""
    i = wp.tid()
    out[i] = kr.r_dof_pos_limits(q[i], 0, lo, hi, 0, q.shape[1], soft)


@wp.kernel
def _k_hip_action_l2(a: wp.array2d(dtype=float), out: wp.array(dtype=float)):
    """Batched r_hip_action_l2 of (N, 12) leg actions."""
    i = wp.tid()
    out[i] = kr.r_hip_action_l2(a[i], 0)


@wp.kernel
def _k_feet_slip(v: wp.array2d(dtype=wp.vec3), c: wp.array(dtype=wp.vec4), out: wp.array(dtype=float)):
    """Batched r_feet_slip."""
    i = wp.tid()
    out[i] = kr.r_feet_slip(v[i], 0, c[i])


@wp.kernel
def _k_foot_contacts(f: wp.array2d(dtype=wp.vec3), thr: float, out: wp.array(dtype=wp.vec4)):
    """Batched foot_contacts."""
    i = wp.tid()
    out[i] = kr.foot_contacts(f[i], 0, thr)


@wp.kernel
def _k_feet_clearance(p: wp.array2d(dtype=wp.vec3), ph: wp.array(dtype=wp.vec4), c: wp.array(dtype=wp.vec4),
                      h: float, r: float, out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_feet_clearance_cmd_linear."""
    i = wp.tid()
    out[i] = kr.r_feet_clearance_cmd_linear(p[i], 0, ph[i], c[i], h, r)


@wp.kernel
def _k_raibert(p: wp.array2d(dtype=wp.vec3), bpos: wp.array(dtype=wp.vec3), bquat: wp.array(dtype=wp.quat),
               ph: wp.array(dtype=wp.vec4), cmd: wp.array(dtype=wp.vec2), freq: float, length: float, width: float,
               out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_raibert_heuristic; cmd rows (vx_cmd [m/s], wz_cmd [rad/s])."""
    i = wp.tid()
    out[i] = kr.r_raibert_heuristic(p[i], 0, bpos[i], bquat[i], ph[i], cmd[i][0], cmd[i][1], freq, length, width)


@wp.kernel
def _k_ee_tracking(lpy: wp.array(dtype=wp.vec3), lpy_cmd: wp.array(dtype=wp.vec3), abg: wp.array(dtype=wp.vec3),
                   abg_cmd: wp.array(dtype=wp.vec3), w: float, k_lpy: wp.vec3, k_abg: wp.vec3,
                   out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_ee_tracking."""
    i = wp.tid()
    out[i] = kr.r_ee_tracking(lpy[i], lpy_cmd[i], abg[i], abg_cmd[i], w, k_lpy, k_abg)


@wp.kernel
def _k_collision(f: wp.array2d(dtype=wp.vec3), category: wp.array(dtype=wp.int32), thr: float,
                 out: wp.array(dtype=float), arm: wp.array(dtype=wp.int32)):  # fmt: skip
    """Batched r_collision and arm_in_contact over full rows of per-shape contact forces."""
    i = wp.tid()
    out[i] = kr.r_collision(f[i], 0, category, f.shape[1], thr)
    arm[i] = kr.arm_in_contact(f[i], 0, category, f.shape[1], thr)


def tracking_lin_vel_batch(v_xy: Any, cmd_xy: Any, sigma: float = 0.25, device: str = "cpu") -> wp.array:
    """r_tracking_lin_vel of (N, 2) base-frame velocities and commands [m/s]."""
    a = as_warp(v_xy, wp.vec2, device)
    return _run(_k_tracking_lin_vel, a, [a, as_warp(cmd_xy, wp.vec2, device), float(sigma)], device)


def tracking_ang_vel_batch(wz: Any, cmd_wz: Any, sigma: float = 0.25, device: str = "cpu") -> wp.array:
    """r_tracking_ang_vel of (N,) yaw rates and commands [rad/s]."""
    a = as_warp(wz, float, device)
    return _run(_k_tracking_ang_vel, a, [a, as_warp(cmd_wz, float, device), float(sigma)], device)


def tracking_contacts_shaped_force_batch(foot_force: Any, desired: Any, sigma: float = 100.0,
                                         device: str = "cpu") -> wp.array:  # fmt: skip
    """r_tracking_contacts_shaped_force of (N, 4, 3) foot contact forces [N] and (N, 4) desired contacts."""
    a = as_warp(foot_force, wp.vec3, device)
    return _run(_k_contacts_shaped_force, a, [a, as_warp(desired, wp.vec4, device), float(sigma)], device)


def tracking_contacts_shaped_vel_batch(foot_vel: Any, desired: Any, sigma: float = 10.0,
                                       device: str = "cpu") -> wp.array:  # fmt: skip
    """r_tracking_contacts_shaped_vel of (N, 4, 3) foot velocities [m/s] and (N, 4) desired contacts."""
    a = as_warp(foot_vel, wp.vec3, device)
    return _run(_k_contacts_shaped_vel, a, [a, as_warp(desired, wp.vec4, device), float(sigma)], device)


def lin_vel_z_batch(base_lin_vel: Any, device: str = "cpu") -> wp.array:
    """r_lin_vel_z of (N, 3) base-frame linear velocities [m/s]."""
    a = as_warp(base_lin_vel, wp.vec3, device)
    return _run(_k_lin_vel_z, a, [a], device)


def ang_vel_xy_batch(base_ang_vel: Any, device: str = "cpu") -> wp.array:
    """r_ang_vel_xy of (N, 3) base-frame angular velocities [rad/s]."""
    a = as_warp(base_ang_vel, wp.vec3, device)
    return _run(_k_ang_vel_xy, a, [a], device)


def orientation_control_batch(proj_grav: Any, pitch_roll_cmd: Any, gravity_dir: tuple = (0.0, 0.0, -1.0),
                              device: str = "cpu") -> wp.array:  # fmt: skip
    """r_orientation_control of (N, 3) projected gravity and (N, 2) rows (pitch_cmd, roll_cmd) [rad]."""
    a = as_warp(proj_grav, wp.vec3, device)
    return _run(_k_orientation_control, a, [a, as_warp(pitch_roll_cmd, wp.vec2, device), _vec3(gravity_dir)], device)


def arm_guidance_batch(roll_pitch: Any, guide_pitch_roll: Any, device: str = "cpu") -> wp.array:
    """r_arm_guidance of (N, 2) base (roll, pitch) and (N, 2) guidance (a_pitch, a_roll) [rad]."""
    a = as_warp(roll_pitch, wp.vec2, device)
    return _run(_k_arm_guidance, a, [a, as_warp(guide_pitch_roll, wp.vec2, device)], device)


def orientation_heuristic_batch(pitch_dz: Any, dz_bounds: tuple = (-0.1, 0.4), pitch_targets: tuple = (0.4, -0.3),
                                device: str = "cpu") -> wp.array:  # fmt: skip
    """r_orientation_heuristic of (N, 2) rows (base pitch [rad], target-minus-base height [m])."""
    a = as_warp(pitch_dz, wp.vec2, device)
    return _run(_k_orientation_heuristic, a, [a, wp.vec2(*dz_bounds), wp.vec2(*pitch_targets)], device)


def torques_batch(tau: Any, device: str = "cpu") -> wp.array:
    """r_torques of (N, n) joint torques [N m]."""
    a = as_warp(tau, float, device)
    return _run(_k_sum_sq, a, [a], device)


def dof_vel_batch(qd: Any, device: str = "cpu") -> wp.array:
    """r_dof_vel of (N, n) joint velocities [rad/s]."""
    a = as_warp(qd, float, device)
    return _run(_k_sum_sq, a, [a], device)


def dof_acc_batch(qd: Any, qd_last: Any, dt: float = 0.02, device: str = "cpu") -> wp.array:
    """r_dof_acc of (N, n) current and previous joint velocities [rad/s], policy dt [s]."""
    a = as_warp(qd, float, device)
    return _run(_k_dof_acc, a, [a, as_warp(qd_last, float, device), float(dt)], device)


def action_rate_batch(a: Any, a_last: Any, device: str = "cpu") -> wp.array:
    """r_action_rate of (N, n) current and previous raw actions."""
    x = as_warp(a, float, device)
    return _run(_k_action_rate, x, [x, as_warp(a_last, float, device)], device)


def arm_smoothness_batch(a: Any, a_last: Any, device: str = "cpu") -> wp.array:
    """r_arm_smoothness of (N, n) current and previous arm actions."""
    x = as_warp(a, float, device)
    return _run(_k_arm_smoothness, x, [x, as_warp(a_last, float, device)], device)


def action_smoothness_1_batch(tgt: Any, tgt_last: Any, a_last: Any, device: str = "cpu") -> wp.array:
    """r_action_smoothness_1 of (N, n) joint targets [rad] at t, t-1 and the (N, n) previous actions (mask)."""
    x = as_warp(tgt, float, device)
    return _run(_k_action_smoothness_1, x, [x, as_warp(tgt_last, float, device), as_warp(a_last, float, device)], device)


def action_smoothness_2_batch(tgt: Any, tgt_last: Any, tgt_last_last: Any, a_last: Any, a_last_last: Any,
                              device: str = "cpu") -> wp.array:  # fmt: skip
    """r_action_smoothness_2 of (N, n) joint targets at t, t-1, t-2 and previous actions at t-1, t-2 (masks)."""
    x = as_warp(tgt, float, device)
    ins = [x] + [as_warp(v, float, device) for v in (tgt_last, tgt_last_last, a_last, a_last_last)]
    return _run(_k_action_smoothness_2, x, ins, device)


def dof_pos_limits_batch(q: Any, lower: Any, upper: Any, soft: float = 0.9, device: str = "cpu") -> wp.array:
    """r_dof_pos_limits of (N, n) joint positions [rad] with (n,) hard limits shared by all envs."""
    x = as_warp(q, float, device)
    return _run(_k_dof_pos_limits, x, [x, as_warp(lower, float, device), as_warp(upper, float, device), float(soft)],
                device)  # fmt: skip


def energy_batch(tau: Any, qd: Any, device: str = "cpu") -> wp.array:
    """r_energy of (N, n) joint torques [N m] and velocities [rad/s]."""
    x = as_warp(tau, float, device)
    return _run(_k_energy, x, [x, as_warp(qd, float, device)], device)


def hip_action_l2_batch(leg_actions: Any, device: str = "cpu") -> wp.array:
    """r_hip_action_l2 of (N, 12) leg actions in FR, FL, RR, RL x (hip, thigh, calf) order."""
    x = as_warp(leg_actions, float, device)
    return _run(_k_hip_action_l2, x, [x], device)


def feet_slip_batch(foot_vel: Any, contact_filt: Any, device: str = "cpu") -> wp.array:
    """r_feet_slip of (N, 4, 3) world foot velocities [m/s] and (N, 4) filtered contact flags."""
    x = as_warp(foot_vel, wp.vec3, device)
    return _run(_k_feet_slip, x, [x, as_warp(contact_filt, wp.vec4, device)], device)


def foot_contacts_batch(foot_force: Any, threshold: float = 1.0, device: str = "cpu") -> wp.array:
    """foot_contacts (N,) vec4 of (N, 4, 3) world foot contact forces [N]."""
    x = as_warp(foot_force, wp.vec3, device)
    return _run(_k_foot_contacts, x, [x, float(threshold)], device, wp.vec4)


def feet_clearance_cmd_linear_batch(foot_pos: Any, foot_phase: Any, desired: Any, swing_height: float = 0.06,
                                    foot_radius: float = 0.02, device: str = "cpu") -> wp.array:  # fmt: skip
    """r_feet_clearance_cmd_linear of (N, 4, 3) world foot positions [m], (N, 4) raw phases and desired contacts."""
    x = as_warp(foot_pos, wp.vec3, device)
    ins = [x, as_warp(foot_phase, wp.vec4, device), as_warp(desired, wp.vec4, device), float(swing_height),
           float(foot_radius)]  # fmt: skip
    return _run(_k_feet_clearance, x, ins, device)


def raibert_heuristic_batch(foot_pos: Any, base_pos: Any, base_quat: Any, foot_phase: Any, cmd_vx_wz: Any,
                            freq: float = 3.0, stance_length: float = 0.45, stance_width: float = 0.30,
                            device: str = "cpu") -> wp.array:  # fmt: skip
    """r_raibert_heuristic of (N, 4, 3) world foot positions, (N, 3) base pos, (N, 4) xyzw quats, (N, 4) phases, (N, 2) (vx, wz)."""
    x = as_warp(foot_pos, wp.vec3, device)
    ins = [x, as_warp(base_pos, wp.vec3, device), as_warp(base_quat, wp.quat, device),
           as_warp(foot_phase, wp.vec4, device), as_warp(cmd_vx_wz, wp.vec2, device), float(freq),
           float(stance_length), float(stance_width)]  # fmt: skip
    return _run(_k_raibert, x, ins, device)


def ee_tracking_batch(lpy: Any, lpy_cmd: Any, abg: Any, abg_cmd: Any, w: float, k_lpy: tuple, k_abg: tuple,
                      device: str = "cpu") -> wp.array:  # fmt: skip
    """r_ee_tracking of (N, 3) measured / commanded (l, p, y) and (alpha, beta, gamma), weight w, 1/range vectors."""
    x = as_warp(lpy, wp.vec3, device)
    ins = [x, as_warp(lpy_cmd, wp.vec3, device), as_warp(abg, wp.vec3, device), as_warp(abg_cmd, wp.vec3, device),
           float(w), _vec3(k_lpy), _vec3(k_abg)]  # fmt: skip
    return _run(_k_ee_tracking, x, ins, device)


@wp.kernel
def _k_ee_tracking_rotation(lpy: wp.array(dtype=wp.vec3), lpy_cmd: wp.array(dtype=wp.vec3), R: wp.array(dtype=wp.mat33),
                            R_cmd: wp.array(dtype=wp.mat33), w: float, k_lpy: wp.vec3, k_rot: float,
                            out: wp.array(dtype=float)):  # fmt: skip
    """Batched r_ee_tracking_rotation."""
    i = wp.tid()
    out[i] = kr.r_ee_tracking_rotation(lpy[i], lpy_cmd[i], R[i], R_cmd[i], w, k_lpy, k_rot)


def ee_tracking_rotation_batch(lpy: Any, lpy_cmd: Any, R: Any, R_cmd: Any, w: float, k_lpy: tuple, k_rot: float,
                               device: str = "cpu") -> wp.array:  # fmt: skip
    """r_ee_tracking_rotation of (N, 3) measured / commanded (l, p, y), (N, 3, 3) rotations, weight w, k_rot [1/rad]."""
    x = as_warp(lpy, wp.vec3, device)
    ins = [x, as_warp(lpy_cmd, wp.vec3, device), as_warp(R, wp.mat33, device), as_warp(R_cmd, wp.mat33, device),
           float(w), _vec3(k_lpy), float(k_rot)]  # fmt: skip
    return _run(_k_ee_tracking_rotation, x, ins, device)


def collision_batch(shape_force: Any, category: Any, threshold: float = 0.1, device: str = "cpu") -> tuple:
    """(r_collision (N,) float32, arm_in_contact (N,) int32) of (N, n, 3) per-shape contact forces [N] and the (n,)
    shape categories (0 foot, 1 trunk/leg, 2 arm, -1 not sensed)."""
    x = as_warp(shape_force, wp.vec3, device)
    c = wp.array(np.asarray(category, dtype=np.int32), dtype=wp.int32, device=device)
    count, arm = launch_map(_k_collision, x.shape[0], [x, c, float(threshold)], [float, wp.int32], device)
    return count, arm
