"""RoboDuet / walk-these-ways reward terms as pure typed Warp functions of per-env quantities (float32).

Every term returns the *unweighted* value; the env multiplies by the stage's weight (and by dt, as
the original does) outside. The terms' constants (sigmas, thresholds, stance, clearance, ...) are arguments:
their one home is ``duetwarp.simulation.env_config.EnvConfig``, passed in through ``env_kernels.RewardParams``.  Penalties return a non-negative magnitude (weight < 0), except the two
WTW contact-shaping terms which keep the original's sign (value in [-1, 0], weight +4).

Data layout.  Variable-length per-env vectors are read from 1-D Warp arrays as ``n`` consecutive
entries starting at ``start``.  An env kernel can pass either a flat array (e.g. Newton's
``state.joint_qd`` with ``start = env * dofs_per_env + leg_offset``) or one row of a 2-D array
(``arr2d[env]`` with ``start = 0``).  All arrays of one call share the same ``start`` unless stated.
Per-foot 3-vectors (positions, velocities, contact forces) are 4 consecutive ``wp.vec3`` entries in
foot order FR, FL, RR, RL; per-foot scalars from the gait (phases, desired contacts) are ``wp.vec4``.
Leg joint order is FR, FL, RR, RL x (hip, thigh, calf), so the hips are entries 0, 3, 6, 9.

The tests call each ``@wp.func`` through a batched kernel and wrapper in ``tests/kernel_harness.py``.

Choices where the paper and the original code differ (the paper wins):

* Orientation control: the commanded (pitch, roll) are the desired Z-Y-X base pitch/roll (same sign
  as the measured base pitch/roll used by the guidance term).  The original builds its desired base
  quaternion as quat(x, -roll_cmd) * quat(y, -pitch_cmd), i.e. the opposite sign and X-then-Y order.
* Foot clearance target: paper footswing height 0.06 m, target = 0.06 * swing_phase + 0.02 (foot
  radius).  The original uses 0.04 * swing_phase + 0.02 (peak foot-centre height 0.06 m).
* EE tracking r_chi: angle differences (p, y, alpha, beta, gamma) are wrapped to [-pi, pi]; the
  original does not wrap.
* Arm smoothness r_smooth = |a_{t-1} - a_t|^2 takes the arm-action slice as (start, n): the paper
  does not say whether the 6 joint actions, the 2 guidance actions or all 8 (the original's -0.1
  terms are arm_action_rate over the 6 joints and arm_control_smoothness_1 over the 2 guidance).
* Guidance r_guide = |pitch - a_p| + |roll - a_r| (paper, weight -10 in stage 2); the original has no
  such term and instead uses orientation_control (weight -10) with the guidance as the command.
"""

import warp as wp

from duetwarp.kernels.math import quat_yaw, rotation_angle

wp.set_module_options({"enable_backward": False})

# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------


@wp.func
def wrap_to_pi(x: float) -> float:
    """Angle x [rad] wrapped to [-pi, pi)."""
    two_pi = 6.28318530718
    return x - two_pi * wp.floor((x + 3.14159265359) / two_pi)


@wp.func
def sum_sq(a: wp.array(dtype=float), start: int, n: int) -> float:
    """Sum of squares of a[start : start + n]."""
    s = float(0.0)
    for i in range(n):
        v = a[start + i]
        s += v * v
    return s


@wp.func
def sum_sq_diff(a: wp.array(dtype=float), b: wp.array(dtype=float), start: int, n: int) -> float:
    """Sum over i of (b[start+i] - a[start+i])^2."""
    s = float(0.0)
    for i in range(n):
        d = b[start + i] - a[start + i]
        s += d * d
    return s


@wp.func
def foot_contacts(foot_force: wp.array(dtype=wp.vec3), start: int, threshold: float) -> wp.vec4:
    """Per-foot contact flags (1.0/0.0) [FR, FL, RR, RL]: world contact force z [N] > threshold (EnvConfig.foot_contact_force)."""
    c = wp.vec4(0.0)
    for k in range(4):
        if foot_force[start + k][2] > threshold:
            c[k] = 1.0
    return c


# ----------------------------------------------------------------------------------------------
# locomotion tracking
# ----------------------------------------------------------------------------------------------


@wp.func
def r_tracking_lin_vel(v_xy: wp.vec2, cmd_xy: wp.vec2, sigma: float) -> float:
    """exp(-|v_xy - v_cmd|^2 / sigma); v_xy base-frame linear velocity [m/s], v_cmd base-frame command [m/s], sigma 0.25."""
    d = v_xy - cmd_xy
    return wp.exp(-wp.dot(d, d) / sigma)


@wp.func
def r_tracking_ang_vel(wz: float, cmd_wz: float, sigma: float) -> float:
    """exp(-(w_yaw - w_cmd)^2 / sigma); w_yaw base-frame z angular velocity [rad/s], sigma 0.25."""
    d = wz - cmd_wz
    return wp.exp(-d * d / sigma)


@wp.func
def r_tracking_contacts_shaped_force(
    foot_force: wp.array(dtype=wp.vec3), start: int, desired_contact: wp.vec4, sigma: float
) -> float:
    """WTW: -(1/4) sum_i (1 - C_i) (1 - exp(-|F_i|^2 / sigma)); F_i foot contact force [N], C_i desired contact, sigma 100. In [-1, 0]."""
    s = float(0.0)
    for k in range(4):
        f = foot_force[start + k]
        s -= (1.0 - desired_contact[k]) * (1.0 - wp.exp(-wp.dot(f, f) / sigma))
    return s / 4.0


@wp.func
def r_tracking_contacts_shaped_vel(
    foot_vel: wp.array(dtype=wp.vec3), start: int, desired_contact: wp.vec4, sigma: float
) -> float:
    """WTW: -(1/4) sum_i C_i (1 - exp(-|v_i|^2 / sigma)); v_i world foot linear velocity [m/s], sigma 10. In [-1, 0]."""
    s = float(0.0)
    for k in range(4):
        v = foot_vel[start + k]
        s -= desired_contact[k] * (1.0 - wp.exp(-wp.dot(v, v) / sigma))
    return s / 4.0


# ----------------------------------------------------------------------------------------------
# base motion / orientation
# ----------------------------------------------------------------------------------------------


@wp.func
def r_lin_vel_z(vz: float) -> float:
    """v_z^2; v_z base-frame vertical linear velocity [m/s]."""
    return vz * vz


@wp.func
def r_ang_vel_xy(wx: float, wy: float) -> float:
    """w_x^2 + w_y^2; base-frame roll/pitch rates [rad/s]."""
    return wx * wx + wy * wy


@wp.func
def desired_projected_gravity(pitch_cmd: float, roll_cmd: float, gravity_dir: wp.vec3) -> wp.vec3:
    """gravity_dir (unit, world) seen from a base with Z-Y-X pitch_cmd, roll_cmd [rad] and zero yaw: (Ry(p) Rx(r))^T g."""
    q = wp.mul(
        wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), pitch_cmd),
        wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), roll_cmd),
    )
    return wp.quat_rotate_inv(q, gravity_dir)


@wp.func
def r_orientation_control(proj_grav: wp.vec3, pitch_cmd: float, roll_cmd: float, gravity_dir: wp.vec3) -> float:
    """sum_{x,y} (g_b - g_des)^2: base-frame projected gravity g_b vs that of a base at the commanded Z-Y-X pitch/roll [rad].

    Original (WTW/RoboDuet ``_reward_orientation_control``): same squared xy difference of projected
    gravity, but with desired quaternion quat(x, -roll_cmd) * quat(y, -pitch_cmd) (opposite sign
    convention).  Here commands use the measured-pitch/roll sign, so base pitch = pitch_cmd and
    roll = roll_cmd give exactly 0.  gravity_dir is the unit world gravity direction, normally (0, 0, -1).
    """
    gd = desired_projected_gravity(pitch_cmd, roll_cmd, gravity_dir)
    dx = proj_grav[0] - gd[0]
    dy = proj_grav[1] - gd[1]
    return dx * dx + dy * dy


@wp.func
def r_orientation_heuristic(pitch: float, target_dz: float, low_dz: float, high_dz: float, low_pitch: float,
                            high_pitch: float) -> float:
    """Original-only stage-2 shaping (``_reward_orientation_heuristic``): (pitch - low_pitch)^2 when the EE target
    is more than -low_dz below the base (target_dz < low_dz), (pitch - high_pitch)^2 when it is more than high_dz
    above it, else 0. pitch: base Z-Y-X pitch (positive = nose down) [rad]; target_dz: target height minus base
    height [m] (the original: l sin p + 0.38 - base_z)."""
    if target_dz < low_dz:
        return (pitch - low_pitch) * (pitch - low_pitch)
    if target_dz > high_dz:
        return (pitch - high_pitch) * (pitch - high_pitch)
    return 0.0


@wp.func
def r_arm_guidance(roll: float, pitch: float, guide_pitch: float, guide_roll: float) -> float:
    """Paper r_guide = |phi_t - a^G_t| (L1): |pitch - a_p| + |roll - a_r|; base Z-Y-X roll/pitch and guidance commands in rad."""
    return wp.abs(pitch - guide_pitch) + wp.abs(roll - guide_roll)


# ----------------------------------------------------------------------------------------------
# joint-space regularisers
# ----------------------------------------------------------------------------------------------


@wp.func
def r_torques(tau: wp.array(dtype=float), start: int, n: int) -> float:
    """sum tau_i^2 over n joints [N m]."""
    return sum_sq(tau, start, n)


@wp.func
def r_dof_vel(qd: wp.array(dtype=float), start: int, n: int) -> float:
    """sum qd_i^2 over n joints [rad/s]."""
    return sum_sq(qd, start, n)


@wp.func
def r_dof_acc(qd: wp.array(dtype=float), qd_last: wp.array(dtype=float), start: int, n: int, dt: float) -> float:
    """sum ((qd_last_i - qd_i) / dt)^2 over n joints; qd in rad/s, dt policy step (s, 0.02)."""
    return sum_sq_diff(qd, qd_last, start, n) / (dt * dt)


@wp.func
def r_action_rate(a: wp.array(dtype=float), a_last: wp.array(dtype=float), start: int, n: int) -> float:
    """sum (a_last_i - a_i)^2 over n raw policy actions."""
    return sum_sq_diff(a, a_last, start, n)


@wp.func
def r_arm_smoothness(a: wp.array(dtype=float), a_last: wp.array(dtype=float), start: int, n: int) -> float:
    """Paper r_smooth = |a_{t-1} - a_t|^2 over n arm actions (paper leaves open which: joints, guidance or all 8)."""
    return sum_sq_diff(a, a_last, start, n)


@wp.func
def r_action_smoothness_1(
    tgt: wp.array(dtype=float), tgt_last: wp.array(dtype=float), a_last: wp.array(dtype=float), start: int, n: int
) -> float:
    """WTW: sum (q*_t - q*_{t-1})^2 of joint position targets [rad], entry skipped where a_last == 0 (first step)."""
    s = float(0.0)
    for i in range(n):
        if a_last[start + i] != 0.0:
            d = tgt[start + i] - tgt_last[start + i]
            s += d * d
    return s


@wp.func
def r_action_smoothness_2(
    tgt: wp.array(dtype=float),
    tgt_last: wp.array(dtype=float),
    tgt_last_last: wp.array(dtype=float),
    a_last: wp.array(dtype=float),
    a_last_last: wp.array(dtype=float),
    start: int,
    n: int,
) -> float:
    """WTW: sum (q*_t - 2 q*_{t-1} + q*_{t-2})^2 of joint targets [rad], skipped where a_last == 0 or a_last_last == 0."""
    s = float(0.0)
    for i in range(n):
        if a_last[start + i] != 0.0 and a_last_last[start + i] != 0.0:
            d = tgt[start + i] - 2.0 * tgt_last[start + i] + tgt_last_last[start + i]
            s += d * d
    return s


@wp.func
def r_dof_pos_limits(
    q: wp.array(dtype=float),
    q_start: int,
    lower: wp.array(dtype=float),
    upper: wp.array(dtype=float),
    lim_start: int,
    n: int,
    soft: float,
) -> float:
    """sum over n joints of the excursion [rad] of q outside the soft range m -/+ soft * (upper - lower) / 2 (soft 0.9)."""
    s = float(0.0)
    for i in range(n):
        lo = lower[lim_start + i]
        hi = upper[lim_start + i]
        m = 0.5 * (lo + hi)
        h = 0.5 * (hi - lo) * soft
        x = q[q_start + i]
        s += wp.max(m - h - x, 0.0) + wp.max(x - (m + h), 0.0)
    return s


@wp.func
def r_energy(tau: wp.array(dtype=float), qd: wp.array(dtype=float), start: int, n: int) -> float:
    """Paper r_energy (without its -0.00004 weight): sum |tau_i qd_i|^2 over n joints [W^2]."""
    s = float(0.0)
    for i in range(n):
        p = tau[start + i] * qd[start + i]
        s += p * p
    return s


@wp.func
def r_hip_action_l2(a: wp.array(dtype=float), start: int) -> float:
    """Paper r_hip = sum_hip a_t^2: squared raw actions of the 4 hips at a[start + 0, 3, 6, 9] (FR, FL, RR, RL)."""
    s = float(0.0)
    for k in range(4):
        v = a[start + 3 * k]
        s += v * v
    return s


# ----------------------------------------------------------------------------------------------
# feet
# ----------------------------------------------------------------------------------------------


@wp.func
def r_feet_slip(foot_vel: wp.array(dtype=wp.vec3), start: int, contact_filt: wp.vec4) -> float:
    """WTW: sum_i c_i |v_xy,i|^2; world foot velocity [m/s], c_i = contact now OR last step (1/0, see foot_contacts)."""
    s = float(0.0)
    for k in range(4):
        v = foot_vel[start + k]
        s += contact_filt[k] * (v[0] * v[0] + v[1] * v[1])
    return s


@wp.func
def swing_height_phase(phi: float) -> float:
    """WTW swing-height profile of a raw foot phase [cycles]: 0 in stance [0, 0.5], rising to 1 at 0.75, 0 at 1."""
    return 1.0 - wp.abs(1.0 - wp.clamp(phi * 2.0 - 1.0, 0.0, 1.0) * 2.0)


@wp.func
def r_feet_clearance_cmd_linear(
    foot_pos: wp.array(dtype=wp.vec3),
    start: int,
    foot_phase: wp.vec4,
    desired_contact: wp.vec4,
    swing_height: float,
    foot_radius: float,
) -> float:
    """WTW: sum_i (h_cmd * swing_phase_i + r_foot - z_i)^2 (1 - C_i); z_i world foot-centre height [m], h_cmd 0.06 (paper)."""
    s = float(0.0)
    for k in range(4):
        target = swing_height * swing_height_phase(foot_phase[k]) + foot_radius
        d = target - foot_pos[start + k][2]
        s += d * d * (1.0 - desired_contact[k])
    return s


@wp.func
def raibert_offset_phase(phi: float) -> float:
    """WTW Raibert phase |1 - 2 phi| - 0.5 of a raw foot phase [cycles]: +0.5 at 0 and 1, -0.5 at mid-cycle."""
    return wp.abs(1.0 - 2.0 * phi) - 0.5


@wp.func
def r_raibert_heuristic(
    foot_pos: wp.array(dtype=wp.vec3),
    start: int,
    base_pos: wp.vec3,
    base_quat: wp.quat,
    foot_phase: wp.vec4,
    vx_cmd: float,
    wz_cmd: float,
    freq: float,
    stance_length: float,
    stance_width: float,
) -> float:
    """WTW Raibert heuristic: sum_i |p_xy,i - p*_xy,i|^2 of feet in the yaw-only base frame [m], paper s_cmd = [0.45, 0.3].

    Nominal [FR, FL, RR, RL]: x = +-L/2 (front +), y = -+W/2 (left +).  Offsets per foot with
    phase_i = |1 - 2 phi_i| - 0.5: dx = phase_i vx_cmd (0.5 / f), dy = phase_i (wz_cmd L/2) (0.5 / f),
    dy negated for the rear feet.  foot_pos world foot-centre positions [m], base_pos world [m],
    vx_cmd m/s, wz_cmd rad/s, freq Hz (3).
    """
    s = float(0.0)
    half_l = 0.5 * stance_length
    half_w = 0.5 * stance_width
    scale = 0.5 / freq
    yaw = quat_yaw(base_quat)
    c = wp.cos(yaw)
    sn = wp.sin(yaw)
    for k in range(4):
        d = foot_pos[start + k] - base_pos
        rel = wp.vec2(c * d[0] + sn * d[1], -sn * d[0] + c * d[1])  # world_to_yaw_frame, xy only
        ph = raibert_offset_phase(foot_phase[k])
        x_nom = half_l
        y_sign = -1.0
        if k >= 2:
            x_nom = -half_l
        if k == 1 or k == 3:
            y_sign = 1.0
        y_off = ph * wz_cmd * half_l * scale
        if k >= 2:
            y_off = -y_off
        dx = x_nom + ph * vx_cmd * scale - rel[0]
        dy = y_sign * half_w + y_off - rel[1]
        s += dx * dx + dy * dy
    return s


# ----------------------------------------------------------------------------------------------
# arm / EE
# ----------------------------------------------------------------------------------------------


@wp.func
def ee_pos_error_weighted(lpy: wp.vec3, lpy_cmd: wp.vec3, k_lpy: wp.vec3) -> float:
    """Delta(l, p, y) = k_l |l - l*| + k_p |wrap(p - p*)| + k_y |wrap(y - y*)|; k_u = 1 / sampling range [1/m, 1/rad]."""
    return (
        k_lpy[0] * wp.abs(lpy[0] - lpy_cmd[0])
        + k_lpy[1] * wp.abs(wrap_to_pi(lpy[1] - lpy_cmd[1]))
        + k_lpy[2] * wp.abs(wrap_to_pi(lpy[2] - lpy_cmd[2]))
    )


@wp.func
def ee_ori_error_weighted(abg: wp.vec3, abg_cmd: wp.vec3, k_abg: wp.vec3) -> float:
    """Delta(alpha, beta, gamma) = sum_u k_u |wrap(u - u*)| over the included angles [rad]; k_u = 1 / sampling range."""
    return (
        k_abg[0] * wp.abs(wrap_to_pi(abg[0] - abg_cmd[0]))
        + k_abg[1] * wp.abs(wrap_to_pi(abg[1] - abg_cmd[1]))
        + k_abg[2] * wp.abs(wrap_to_pi(abg[2] - abg_cmd[2]))
    )


@wp.func
def r_ee_tracking(
    lpy: wp.vec3, lpy_cmd: wp.vec3, abg: wp.vec3, abg_cmd: wp.vec3, w: float, k_lpy: wp.vec3, k_abg: wp.vec3
) -> float:
    """Paper r_chi = exp(-w Delta(l, p, y)) exp(-Delta(alpha, beta, gamma)) in (0, 1]; 1 at perfect tracking (angles wrapped).

    lpy / lpy_cmd: (l [m], p [rad], y [rad]) in the yaw-only frame; abg / abg_cmd: included angles [rad] of
    the EE rotation in that frame; k_u = 1 / sampling range of u.  Original: w = 3 (orientation weight
    1), ranges l 0.47 m, p 0.9 pi, y pi.  Pairing k with the included angles: the paper's
    alpha = atan2(r21, r11) is the yaw-like angle, beta roll-like, gamma pitch-like, so each gets the
    range of its own physical axis (the original's pairing): k_abg = (1 / yaw width, 1 / roll width,
    1 / pitch width), from duetwarp.simulation.env_config.orientation_reward_k (the paper's table lists alpha
    +-0.45 pi, beta +-0.33 pi, gamma +-0.42 pi in roll/pitch/yaw order).
    """
    return wp.exp(-w * ee_pos_error_weighted(lpy, lpy_cmd, k_lpy) - ee_ori_error_weighted(abg, abg_cmd, k_abg))


@wp.func
def r_ee_tracking_rotation(
    lpy: wp.vec3, lpy_cmd: wp.vec3, R: wp.mat33, R_cmd: wp.mat33, w: float, k_lpy: wp.vec3, k_rot: float
) -> float:
    """r_chi with the rotation angle for the orientation part: exp(-w Delta(l, p, y)) exp(-k_rot theta) in (0, 1].

    theta [rad]: angle of the rotation from the EE's R to the target's R_cmd (both in the yaw-only frame), the
    evaluation's zeta; k_rot [1/rad] (RewardConfig.ee_rotation_k). Ours, in neither the paper nor the original: the
    included angles of r_ee_tracking pay ~3x less per radian of zeta for pitch errors than for yaw errors
    (benchmarks/results/axis_gains_cpu_2026-12-24/reward_vs_zeta.md); this form pays every axis alike."""
    return wp.exp(-w * ee_pos_error_weighted(lpy, lpy_cmd, k_lpy) - k_rot * rotation_angle(R, R_cmd))


@wp.func
def r_collision(
    shape_force: wp.array(dtype=wp.vec3), start: int, category: wp.array(dtype=wp.int32), n: int, threshold: float
) -> float:
    """Number of the n sensed shapes shape_force[start : start + n] of category > 0 (trunk/leg 1, arm 2; feet 0 and
    unsensed -1 excluded) whose contact force norm [N] exceeds threshold; category (n,) is shared by all envs."""
    c = float(0.0)
    for j in range(n):
        if category[j] > 0:
            if wp.length(shape_force[start + j]) > threshold:
                c += 1.0
    return c


@wp.func
def arm_in_contact(
    shape_force: wp.array(dtype=wp.vec3), start: int, category: wp.array(dtype=wp.int32), n: int, threshold: float
) -> int:
    """1 if any arm shape (category 2) of shape_force[start : start + n] has a contact force norm [N] > threshold."""
    touch = int(0)
    for j in range(n):
        if category[j] == 2:
            if wp.length(shape_force[start + j]) > threshold:
                touch = 1
    return touch
