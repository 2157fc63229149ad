"""Per-env Warp kernels of DuetEnv: actions, disturbances, state extraction, rewards, terminations,
resets, command resampling and observations. One thread per env; world w owns the contiguous slices
``[w * coord_count, (w + 1) * coord_count)`` of ``joint_q`` etc.

Frames: "world" is z-up with the ground at z = 0; "body" is the trunk frame; "yaw frame" follows the
base heading only, origin at the base xy and ``ee_frame_height`` above the ground. Quaternions xyzw.

Layouts are data, never bare numbers: observation offsets and scales come from ``duetwarp.tables.obs_layout``
(``LOCO``/``ARM``/``PRIV`` = block name -> slot), reward-term columns from ``duetwarp.tables.rewards`` (``TERM`` = term
name -> column), state-buffer columns from the column tuples of ``duetwarp.tables.obs_layout`` (``BASE``, ``EE``,
``CMD``, ``EE_TGT``). Kernels read them as compile-time constants through ``wp.static(...)``.
"""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import gait as kg
from duetwarp.kernels import math as km
from duetwarp.kernels import reward_terms as kr
from duetwarp.tables.obs_layout import (ARM_OBS_LAYOUT, BASE_STATE_COLUMNS, COMMAND_COLUMNS, EE_STATE_COLUMNS,
                                 EE_TARGET_COLUMNS, LOCO_OBS_LAYOUT, PRIV_OBS_LAYOUT, block_slots, column_index,
                                 layout_size)
from duetwarp.tables.rewards import TERM_INDEX

LEG_JOINT_COUNT = 12
"""Leg joints, order FR, FL, RR, RL x (hip, thigh, calf)."""
ARM_JOINT_COUNT = 6
"""Arm joints j1..j6."""
GRIPPER_JOINT_COUNT = 2
"""Gripper fingers (held at their default)."""
JOINT_COUNT = LEG_JOINT_COUNT + ARM_JOINT_COUNT
"""Actuated joints of the per-env joint buffers (legs then arm)."""
LEG_ACTION_DIM = LEG_JOINT_COUNT
"""Loco policy actions: one per leg joint."""
ARM_ACTION_DIM = ARM_JOINT_COUNT + 2
"""Arm policy actions: 6 joints, then the 2 guidance actions (pitch, roll) at index ARM_JOINT_COUNT."""
FOOT_COUNT = 4
"""Feet FR, FL, RR, RL."""
FREE_JOINT_COORDS = 7
"""Coordinates of the floating base: position [m] then quaternion xyzw (the first of each world)."""
FREE_JOINT_DOFS = 6
"""Dofs of the floating base: linear [m/s] then angular velocity [rad/s] (the first of each world)."""
LOCO_OBS_DIM = layout_size(LOCO_OBS_LAYOUT)
ARM_OBS_DIM = layout_size(ARM_OBS_LAYOUT)
PRIV_OBS_DIM = layout_size(PRIV_OBS_LAYOUT)

LOCO = block_slots(LOCO_OBS_LAYOUT)
"""Loco observation blocks by name: offset, size, per-entry scales."""
ARM = block_slots(ARM_OBS_LAYOUT)
"""Arm observation blocks by name."""
PRIV = block_slots(PRIV_OBS_LAYOUT)
"""Privileged observation blocks by name."""
TERM = TERM_INDEX
"""Reward-term column of ``term_values`` by term name."""
BASE = column_index(BASE_STATE_COLUMNS)
"""Column of ``base_state`` by name."""
EE = column_index(EE_STATE_COLUMNS)
"""Column of ``ee_state`` by name."""
CMD = column_index(COMMAND_COLUMNS)
"""Column of ``commands`` by name."""
EE_TGT = column_index(EE_TARGET_COLUMNS)
"""Column of ``ee_target`` by name."""


# ----------------------------------------------------------------------------------------------
# launch structs: per-world layout, constants, and the per-env buffers grouped by role
# ----------------------------------------------------------------------------------------------
@wp.struct
class EnvIndex:
    """Per-world layout constants (local indices) passed to the kernels."""

    coord_count: int
    dof_count: int
    body_count: int
    shape_count: int  # sensed shapes per world
    base_body: int
    ee_body: int
    leg_coord: wp.array(dtype=wp.int32)  # (12,) local coordinate index per leg joint
    leg_dof: wp.array(dtype=wp.int32)  # (12,) local dof index per leg joint
    arm_coord: wp.array(dtype=wp.int32)  # (6,)
    arm_dof: wp.array(dtype=wp.int32)  # (6,)
    grip_coord: wp.array(dtype=wp.int32)  # (2,) gripper finger coordinates
    foot_body: wp.array(dtype=wp.int32)  # (4,) calf bodies FR, FL, RR, RL
    foot_shape: wp.array(dtype=wp.int32)  # (4,) sensed-shape index of each foot sphere
    foot_offset: wp.array(dtype=wp.vec3)  # (4,) foot sphere centre in the calf frame [m]
    foot_radius: wp.array(dtype=wp.float32)  # (4,) [m]
    shape_category: wp.array(dtype=wp.int32)  # (shape_count,) 0 foot, 1 trunk/leg, 2 arm, -1 ignored
    ee_offset: wp.vec3  # EE point in the arm_link6 frame [m]


@wp.struct
class JointDefaults:
    """Default pose and hard limits of the actuated joints (legs then arm)."""

    leg_q: wp.array(dtype=wp.float32)  # (12,) [rad]
    arm_q: wp.array(dtype=wp.float32)  # (6,) [rad]
    grip_q: wp.array(dtype=wp.float32)  # (2,) [m]
    q_lower: wp.array(dtype=wp.float32)  # (18,) legs then arm [rad]
    q_upper: wp.array(dtype=wp.float32)  # (18,) [rad]


@wp.struct
class SimArrays:
    """The Newton state, model and control arrays the env kernels read (flat over all worlds)."""

    joint_q: wp.array(dtype=wp.float32)  # (N * coord_count,) [m, quat xyzw, rad]
    joint_qd: wp.array(dtype=wp.float32)  # (N * dof_count,) [m/s, rad/s]
    body_q: wp.array(dtype=wp.transform)  # world body frames [m, quat]
    body_qd: wp.array(dtype=wp.spatial_vector)  # (v_com world [m/s], w world [rad/s])
    body_com: wp.array(dtype=wp.vec3)  # COM in the body frame [m]
    joint_target_ke: wp.array(dtype=wp.float32)  # per-world PD stiffness [N m/rad]
    joint_target_kd: wp.array(dtype=wp.float32)  # per-world PD damping [N m s/rad]
    joint_effort_limit: wp.array(dtype=wp.float32)  # [N m]
    joint_target_q: wp.array(dtype=wp.float32)  # PD targets, coordinate layout [rad]
    shape_force: wp.array(dtype=wp.vec3)  # (N * sensed,) total contact force per sensed shape, world [N]


@wp.struct
class Histories:
    """Per-env actions, PD targets, joint velocities and contacts of this and earlier steps (one row per env)."""

    leg_actions: wp.array2d(dtype=wp.float32)  # (N, 12) raw leg actions of this step [-]
    last_leg_actions: wp.array2d(dtype=wp.float32)  # (N, 12) of the previous step
    last_last_leg_actions: wp.array2d(dtype=wp.float32)  # (N, 12) of the step before
    leg_target: wp.array2d(dtype=wp.float32)  # (N, 12) leg PD targets of this step [rad]
    last_leg_target: wp.array2d(dtype=wp.float32)  # (N, 12) [rad]
    last_last_leg_target: wp.array2d(dtype=wp.float32)  # (N, 12) [rad]
    arm_actions: wp.array2d(dtype=wp.float32)  # (N, 8) 6 joint + 2 guidance raw actions [-]
    last_arm_actions: wp.array2d(dtype=wp.float32)  # (N, 8)
    last_last_arm_actions: wp.array2d(dtype=wp.float32)  # (N, 8) of the step before
    arm_target: wp.array2d(dtype=wp.float32)  # (N, 6) arm PD targets of this step [rad]
    last_arm_target: wp.array2d(dtype=wp.float32)  # (N, 6) [rad]
    last_last_arm_target: wp.array2d(dtype=wp.float32)  # (N, 6) [rad]
    last_dof_vel: wp.array2d(dtype=wp.float32)  # (N, 18) legs + arm joint velocity of the last step [rad/s]
    last_contacts: wp.array2d(dtype=wp.int32)  # (N, 4) foot contact flags of the last step


@wp.struct
class StepState:
    """Per-env quantities the state/reward kernel derives each step (read by the observation kernel)."""

    jq: wp.array2d(dtype=wp.float32)  # (N, 18) legs + arm joint positions [rad]
    jqd: wp.array2d(dtype=wp.float32)  # (N, 18) [rad/s]
    tau: wp.array2d(dtype=wp.float32)  # (N, 18) PD torque of the last substep's state [N m]
    foot_pos: wp.array2d(dtype=wp.vec3)  # (N, 4) world foot-sphere centres [m]
    foot_vel: wp.array2d(dtype=wp.vec3)  # (N, 4) world foot-centre velocity [m/s]
    foot_force: wp.array2d(dtype=wp.vec3)  # (N, 4) world foot contact force [N]
    base_state: wp.array2d(dtype=wp.float32)  # (N, 16) columns BASE_STATE_COLUMNS
    ee_state: wp.array2d(dtype=wp.float32)  # (N, 12) columns EE_STATE_COLUMNS
    foot_contact: wp.array2d(dtype=wp.int32)  # (N, 4) 1 if the vertical foot force > foot_contact_force
    collision_flag: wp.array(dtype=wp.int32)  # (N,) 1 if an arm shape touches anything this step


@wp.struct
class WorldParams:
    """Per-world physical parameters randomized at start."""

    friction: wp.array(dtype=wp.float32)  # (N,) Coulomb coefficient [-]
    added_mass: wp.array(dtype=wp.float32)  # (N,) mass added to the trunk [kg]
    motor_strength: wp.array(dtype=wp.float32)  # (N,) PD gain factor [-]


@wp.struct
class EpisodeLog:
    """Per-env episode sums and their totals over the episodes finished since the last read."""

    episode_sums: wp.array2d(dtype=wp.float32)  # (N, T) sum of the weighted loco contributions per term
    finished_sums: wp.array(dtype=wp.float32)  # (T,) accumulated episode sums of finished episodes
    finished_count: wp.array(dtype=wp.int32)  # (1,)
    finished_length: wp.array(dtype=wp.float32)  # (1,) accumulated episode lengths [steps]


@wp.struct
class ActionParams:
    """Action scaling and guidance settings (EnvConfig)."""

    leg_scale: wp.array(dtype=wp.float32)  # (12,) [rad per unit action]
    arm_scale: float  # [rad per unit action]
    clip_actions: float  # actions are clipped to +-clip_actions [-]
    guidance_scale: float  # guidance command per unit action [rad]
    pitch_clip: wp.vec2  # (low, high) of the guidance pitch command [rad]
    roll_clip: wp.vec2  # (low, high) of the guidance roll command [rad]


@wp.struct
class ResetParams:
    """Initial-state randomization of a reset (EnvConfig)."""

    init_height: float  # trunk height [m]
    init_joint_scale: wp.vec2  # leg joints = default * U(low, high) [-]
    init_arm_joint_scale: wp.vec2  # arm joints = default * U(low, high) [-]; no draw when low == high
    init_base_vel: float  # base velocity components in +-init_base_vel [m/s, rad/s]
    motor_offset: wp.vec2  # per-env leg target offset U(low, high) [rad]


@wp.struct
class RewardParams:
    """Constants of the reward terms, copied from EnvConfig (their one home) by DuetEnv."""

    dt: float  # policy step [s]
    sigma_neg: float  # negative-part scale of r = r_pos exp(r_neg / sigma_neg) [-]
    lin_vel_sigma: float  # [m^2/s^2]
    ang_vel_sigma: float  # [rad^2/s^2]
    contact_force_sigma: float  # [N^2]
    contact_vel_sigma: float  # [m^2/s^2]
    soft_dof_pos_limit: float  # share of the joint range [-]
    foot_contact_force: float  # [N]
    collision_force: float  # [N]
    foot_clearance: float  # swing apex above the contact [m]
    stance_length: float  # Raibert s_x [m]
    stance_width: float  # Raibert s_y [m]
    gait_frequency: float  # [Hz]
    ee_tracking_w: float  # position weight w of r_chi [-]
    k_lpy: wp.vec3  # 1 / sampling range of l [1/m], p, y [1/rad]
    k_abg: wp.vec3  # 1 / sampling range of alpha, beta, gamma [1/rad]
    frame_height: float  # EE target frame height above the ground [m]
    heuristic_dz: wp.vec2  # orientation_heuristic: (low, high) target-minus-base height bounds [m]
    heuristic_pitch: wp.vec2  # orientation_heuristic: base pitch asked for below / above them [rad]
    guidance_scale: float  # guidance command per unit action [rad] (arm_control_smoothness_1)


@wp.struct
class CommandParams:
    """Sampling ranges (low, high) and resampling periods of the commands."""

    vx: wp.vec2
    vy: wp.vec2
    wz: wp.vec2
    pitch: wp.vec2
    roll: wp.vec2
    l: wp.vec2
    p: wp.vec2
    y: wp.vec2
    ee_roll: wp.vec2
    ee_pitch: wp.vec2
    ee_yaw: wp.vec2
    vel_period: int  # [policy steps]
    ee_hold: wp.vec2  # [policy steps] low, high
    zero_share: float


# ----------------------------------------------------------------------------------------------
# actions -> PD targets (coordinate layout), guidance -> loco pitch/roll commands
# ----------------------------------------------------------------------------------------------
@wp.kernel
def apply_actions_kernel(
    idx: EnvIndex,
    joints: JointDefaults,
    params: ActionParams,
    stage: wp.array(dtype=wp.int32),  # (1,) 1 or 2
    hist: Histories,  # reads leg/arm actions, writes leg_target and arm_target
    motor_offset: wp.array2d(dtype=wp.float32),  # (N, 12) [rad]
    commands: wp.array2d(dtype=wp.float32),  # (N, 5) out: pitch/roll overwritten in stage 2
    joint_target_q: wp.array(dtype=wp.float32),  # (N * coord_count,) out: Newton control targets (coord layout)
):
    """Write leg/arm/gripper PD targets; in stage 2 turn the arm's 2 guidance actions into pitch/roll commands."""
    e = wp.tid()
    coord0 = e * idx.coord_count
    clip = params.clip_actions
    for j in range(LEG_JOINT_COUNT):
        a = wp.clamp(hist.leg_actions[e, j], -clip, clip)
        t = joints.leg_q[j] + params.leg_scale[j] * a + motor_offset[e, j]
        t = wp.clamp(t, joints.q_lower[j], joints.q_upper[j])
        hist.leg_target[e, j] = t
        joint_target_q[coord0 + idx.leg_coord[j]] = t
    arm_on = stage[0] == 2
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


# ----------------------------------------------------------------------------------------------
# state extraction + rewards + terminations (one thread per env)
# ----------------------------------------------------------------------------------------------
@wp.func
def write_base_state(e: int, idx: EnvIndex, sim: SimArrays, st: StepState):
    """Trunk-origin pose and velocities of env e into st.base_state; returns (p_base [m], q_base, v_body [m/s],
    w_body [rad/s], g_body [-], rpy [rad])."""
    body0 = e * idx.body_count
    X_base = sim.body_q[body0 + idx.base_body]
    p_base = wp.transform_get_translation(X_base)
    q_base = wp.transform_get_rotation(X_base)
    v_com = wp.spatial_top(sim.body_qd[body0 + idx.base_body])
    w_world = wp.spatial_bottom(sim.body_qd[body0 + idx.base_body])
    v_origin = v_com - wp.cross(w_world, wp.quat_rotate(q_base, sim.body_com[body0 + idx.base_body]))
    v_body = wp.quat_rotate_inv(q_base, v_origin)
    w_body = wp.quat_rotate_inv(q_base, w_world)
    g_body = km.projected_gravity(q_base)
    rpy = km.quat_to_rpy_zyx(q_base)
    for k in range(3):
        st.base_state[e, wp.static(BASE["x"]) + k] = p_base[k]
        st.base_state[e, wp.static(BASE["roll"]) + k] = rpy[k]
        st.base_state[e, wp.static(BASE["vx_b"]) + k] = v_body[k]
        st.base_state[e, wp.static(BASE["wx_b"]) + k] = w_body[k]
        st.base_state[e, wp.static(BASE["gx_b"]) + k] = g_body[k]
    st.base_state[e, wp.static(BASE["vy_yaw"])] = km.world_to_yaw_frame(q_base, v_origin)[1]
    return p_base, q_base, v_body, w_body, g_body, rpy


@wp.func
def write_ee_state(e: int, idx: EnvIndex, sim: SimArrays, p_base: wp.vec3, q_base: wp.quat, frame_height: float,
                   st: StepState):  # fmt: skip
    """EE spherical position and included angles of env e in the yaw frame into st.ee_state; returns (lpy, abg)."""
    X_ee = sim.body_q[e * idx.body_count + idx.ee_body]
    p_ee = wp.transform_point(X_ee, idx.ee_offset)
    lpy, R_rel = km.ee_pose_in_yaw_frame(p_ee, wp.transform_get_rotation(X_ee), p_base, q_base, frame_height)
    abg = km.included_angles(R_rel)
    for k in range(3):
        st.ee_state[e, wp.static(EE["l"]) + k] = lpy[k]
        st.ee_state[e, wp.static(EE["alpha"]) + k] = abg[k]
        st.ee_state[e, wp.static(EE["r11"]) + k] = R_rel[k, 0]
        st.ee_state[e, wp.static(EE["r12"]) + k] = R_rel[k, 1]
    return lpy, abg


@wp.func
def write_feet(e: int, idx: EnvIndex, sim: SimArrays, contact_force: float, last_contacts: wp.array2d(dtype=wp.int32),
               st: StepState) -> wp.vec4:  # fmt: skip
    """Foot positions, velocities, contact forces and flags of env e into st; returns the filtered contacts
    (in contact now or at the last step, 1/0) [FR, FL, RR, RL]."""
    body0 = e * idx.body_count
    shape0 = e * idx.shape_count
    for f in range(FOOT_COUNT):
        foot_body = body0 + idx.foot_body[f]
        X_f = sim.body_q[foot_body]
        p_f = wp.transform_point(X_f, idx.foot_offset[f])
        w_f = wp.spatial_bottom(sim.body_qd[foot_body])
        st.foot_pos[e, f] = p_f
        st.foot_vel[e, f] = wp.spatial_top(sim.body_qd[foot_body]) + wp.cross(
            w_f, p_f - wp.transform_point(X_f, sim.body_com[foot_body]))
        st.foot_force[e, f] = sim.shape_force[shape0 + idx.foot_shape[f]]
    contact = kr.foot_contacts(st.foot_force[e], 0, contact_force)
    contact_filt = wp.vec4(0.0)
    for f in range(FOOT_COUNT):
        st.foot_contact[e, f] = int(contact[f])
        if contact[f] > 0.5 or last_contacts[e, f] == 1:
            contact_filt[f] = 1.0
    return contact_filt


@wp.func
def write_joints(e: int, idx: EnvIndex, sim: SimArrays, st: StepState):
    """Leg then arm joint positions, velocities and the PD torque MuJoCo applies (per-world gains, clipped) of env e."""
    coord0 = e * idx.coord_count
    dof0 = e * idx.dof_count
    for j in range(JOINT_COUNT):
        c = int(0)
        d = int(0)
        if j < LEG_JOINT_COUNT:
            c = idx.leg_coord[j]
            d = idx.leg_dof[j]
        else:
            c = idx.arm_coord[j - LEG_JOINT_COUNT]
            d = idx.arm_dof[j - LEG_JOINT_COUNT]
        q = sim.joint_q[coord0 + c]
        qd = sim.joint_qd[dof0 + d]
        t = sim.joint_target_ke[dof0 + d] * (sim.joint_target_q[coord0 + c] - q) - sim.joint_target_kd[dof0 + d] * qd
        limit = sim.joint_effort_limit[dof0 + d]
        st.jq[e, j] = q
        st.jqd[e, j] = qd
        st.tau[e, j] = wp.clamp(t, -limit, limit)


@wp.func
def combine_rewards(e: int, weights: wp.array2d(dtype=wp.float32), dt: float, sigma_neg: float,
                    term_values: wp.array2d(dtype=wp.float32), episode_sums: wp.array2d(dtype=wp.float32)):  # fmt: skip
    """Both policies' rewards r = r_pos exp(r_neg / sigma_neg) (the original's form) from the contributions
    w * value * dt of env e's terms (non-finite values zeroed); adds the loco contributions to episode_sums.
    Returns (r_loco, r_arm)."""
    pos0 = float(0.0)
    neg0 = float(0.0)
    pos1 = float(0.0)
    neg1 = float(0.0)
    for i in range(term_values.shape[1]):
        v = term_values[e, i]
        if not wp.isfinite(v):
            v = 0.0
        term_values[e, i] = v
        c0 = weights[0, i] * v * dt
        c1 = weights[1, i] * v * dt
        episode_sums[e, i] = episode_sums[e, i] + c0
        if c0 > 0.0:
            pos0 += c0
        else:
            neg0 += c0
        if c1 > 0.0:
            pos1 += c1
        else:
            neg1 += c1
    return pos0 * wp.exp(neg0 / sigma_neg), pos1 * wp.exp(neg1 / sigma_neg)


@wp.kernel
def post_physics_kernel(
    idx: EnvIndex,
    rp: RewardParams,
    joints: JointDefaults,
    sim: SimArrays,
    commands: wp.array2d(dtype=wp.float32),  # (N, 5) columns COMMAND_COLUMNS
    ee_target: wp.array2d(dtype=wp.float32),  # (N, 6) columns EE_TARGET_COLUMNS
    gait_phase: wp.array(dtype=wp.float32),  # (N,) gait counter [cycles]
    hist: Histories,  # read; last_dof_vel is updated to this step's joint velocity
    weights: wp.array2d(dtype=wp.float32),  # (2, T) raw weights: loco row, arm row
    st: StepState,  # out
    term_values: wp.array2d(dtype=wp.float32),  # (N, T) out: raw values, columns TERM
    episode_sums: wp.array2d(dtype=wp.float32),  # (N, T) out: accumulated weighted loco contributions
    rew_loco: wp.array(dtype=wp.float32),  # (N,) out
    rew_arm: wp.array(dtype=wp.float32),  # (N,) out
):
    """Compute base/EE/foot/joint state, every reward term (by its table column) and both policies' rewards."""
    e = wp.tid()
    p_base, q_base, v_body, w_body, g_body, rpy = write_base_state(e, idx, sim, st)
    lpy, abg = write_ee_state(e, idx, sim, p_base, q_base, rp.frame_height, st)
    shape0 = e * idx.shape_count
    n_coll = kr.r_collision(sim.shape_force, shape0, idx.shape_category, idx.shape_count, rp.collision_force)
    st.collision_flag[e] = kr.arm_in_contact(sim.shape_force, shape0, idx.shape_category, idx.shape_count,
                                             rp.collision_force)
    contact_filt = write_feet(e, idx, sim, rp.foot_contact_force, hist.last_contacts, st)
    write_joints(e, idx, sim, st)

    # --- gait
    cmd_vx = commands[e, wp.static(CMD["vx"])]
    cmd_vy = commands[e, wp.static(CMD["vy"])]
    cmd_wz = commands[e, wp.static(CMD["wz"])]
    cmd_pitch = commands[e, wp.static(CMD["pitch"])]
    cmd_roll = commands[e, wp.static(CMD["roll"])]
    phases = kg.foot_phases(gait_phase[e], kg.GAIT_THETA1, kg.GAIT_THETA2, kg.GAIT_THETA3)
    standing = kg.is_standing(cmd_vx, cmd_vy, cmd_wz, kg.STAND_CMD_NORM)
    eff_phases = kg.effective_phases(phases, standing)
    desired = kg.desired_contact_states(phases, standing, kg.KAPPA_GAIT, kg.STANCE_FRACTION)

    # --- reward terms, each into its table column
    jq = st.jq[e]
    jqd = st.jqd[e]
    tau = st.tau[e]
    last_jqd = hist.last_dof_vel[e]
    foot_pos = st.foot_pos[e]
    foot_vel = st.foot_vel[e]
    g_dir = wp.vec3(0.0, 0.0, -1.0)
    term_values[e, wp.static(TERM["tracking_lin_vel"])] = kr.r_tracking_lin_vel(
        wp.vec2(v_body[0], v_body[1]), wp.vec2(cmd_vx, cmd_vy), rp.lin_vel_sigma)
    term_values[e, wp.static(TERM["tracking_ang_vel"])] = kr.r_tracking_ang_vel(w_body[2], cmd_wz, rp.ang_vel_sigma)
    term_values[e, wp.static(TERM["tracking_contacts_shaped_force"])] = kr.r_tracking_contacts_shaped_force(
        st.foot_force[e], 0, desired, rp.contact_force_sigma)
    term_values[e, wp.static(TERM["tracking_contacts_shaped_vel"])] = kr.r_tracking_contacts_shaped_vel(
        foot_vel, 0, desired, rp.contact_vel_sigma)
    term_values[e, wp.static(TERM["lin_vel_z"])] = kr.r_lin_vel_z(v_body[2])
    term_values[e, wp.static(TERM["ang_vel_xy"])] = kr.r_ang_vel_xy(w_body[0], w_body[1])
    term_values[e, wp.static(TERM["orientation_control"])] = kr.r_orientation_control(g_body, cmd_pitch, cmd_roll,
                                                                                        g_dir)
    term_values[e, wp.static(TERM["torques"])] = kr.r_torques(tau, 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["dof_vel"])] = kr.r_dof_vel(jqd, 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["dof_acc"])] = kr.r_dof_acc(jqd, last_jqd, 0, LEG_JOINT_COUNT, rp.dt)
    term_values[e, wp.static(TERM["action_rate"])] = kr.r_action_rate(
        hist.leg_actions[e], hist.last_leg_actions[e], 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["action_smoothness_1"])] = kr.r_action_smoothness_1(
        hist.leg_target[e], hist.last_leg_target[e], hist.last_leg_actions[e], 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["action_smoothness_2"])] = kr.r_action_smoothness_2(
        hist.leg_target[e], hist.last_leg_target[e], hist.last_last_leg_target[e], hist.last_leg_actions[e],
        hist.last_last_leg_actions[e], 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["collision"])] = n_coll
    term_values[e, wp.static(TERM["dof_pos_limits"])] = kr.r_dof_pos_limits(
        jq, 0, joints.q_lower, joints.q_upper, 0, JOINT_COUNT, rp.soft_dof_pos_limit)
    term_values[e, wp.static(TERM["feet_slip"])] = kr.r_feet_slip(foot_vel, 0, contact_filt)
    term_values[e, wp.static(TERM["feet_clearance_cmd_linear"])] = kr.r_feet_clearance_cmd_linear(
        foot_pos, 0, eff_phases, desired, rp.foot_clearance, idx.foot_radius[0])
    term_values[e, wp.static(TERM["raibert_heuristic"])] = kr.r_raibert_heuristic(
        foot_pos, 0, p_base, q_base, eff_phases, cmd_vx, cmd_wz, rp.gait_frequency, rp.stance_length,
        rp.stance_width)
    term_values[e, wp.static(TERM["loco_energy"])] = kr.r_energy(tau, jqd, 0, LEG_JOINT_COUNT)
    term_values[e, wp.static(TERM["hip_action_l2"])] = kr.r_hip_action_l2(hist.leg_actions[e], 0)
    lpy_t = wp.vec3(ee_target[e, wp.static(EE_TGT["l"])], ee_target[e, wp.static(EE_TGT["p"])],
                    ee_target[e, wp.static(EE_TGT["y"])])
    abg_t = wp.vec3(ee_target[e, wp.static(EE_TGT["alpha"])], ee_target[e, wp.static(EE_TGT["beta"])],
                    ee_target[e, wp.static(EE_TGT["gamma"])])
    term_values[e, wp.static(TERM["ee_tracking"])] = kr.r_ee_tracking(lpy, lpy_t, abg, abg_t, rp.ee_tracking_w,
                                                                      rp.k_lpy, rp.k_abg)
    term_values[e, wp.static(TERM["arm_smoothness"])] = kr.r_arm_smoothness(hist.arm_actions[e],
                                                                            hist.last_arm_actions[e], 0,
                                                                            ARM_ACTION_DIM)
    term_values[e, wp.static(TERM["arm_action_rate"])] = kr.r_action_rate(hist.arm_actions[e],
                                                                          hist.last_arm_actions[e], 0,
                                                                          ARM_JOINT_COUNT)
    term_values[e, wp.static(TERM["arm_action_smoothness_1"])] = kr.r_action_smoothness_1(
        hist.arm_target[e], hist.last_arm_target[e], hist.last_arm_actions[e], 0, ARM_JOINT_COUNT)
    term_values[e, wp.static(TERM["arm_action_smoothness_2"])] = kr.r_action_smoothness_2(
        hist.arm_target[e], hist.last_arm_target[e], hist.last_last_arm_target[e], hist.last_arm_actions[e],
        hist.last_last_arm_actions[e], 0, ARM_JOINT_COUNT)
    term_values[e, wp.static(TERM["arm_control_smoothness_1"])] = rp.guidance_scale * rp.guidance_scale * (
        kr.sum_sq_diff(hist.arm_actions[e], hist.last_arm_actions[e], ARM_JOINT_COUNT, 2))
    term_values[e, wp.static(TERM["arm_guidance"])] = kr.r_arm_guidance(rpy[0], rpy[1], cmd_pitch, cmd_roll)
    target_dz = lpy_t[0] * wp.sin(lpy_t[1]) + rp.frame_height - p_base[2]
    term_values[e, wp.static(TERM["orientation_heuristic"])] = kr.r_orientation_heuristic(
        rpy[1], target_dz, rp.heuristic_dz[0], rp.heuristic_dz[1], rp.heuristic_pitch[0], rp.heuristic_pitch[1])
    term_values[e, wp.static(TERM["arm_dof_vel"])] = kr.r_dof_vel(jqd, LEG_JOINT_COUNT, ARM_JOINT_COUNT)
    term_values[e, wp.static(TERM["arm_dof_acc"])] = kr.r_dof_acc(jqd, last_jqd, LEG_JOINT_COUNT, ARM_JOINT_COUNT, rp.dt)
    term_values[e, wp.static(TERM["arm_energy"])] = kr.r_energy(tau, jqd, LEG_JOINT_COUNT, ARM_JOINT_COUNT)
    for j in range(JOINT_COUNT):
        hist.last_dof_vel[e, j] = st.jqd[e, j]

    r_loco, r_arm = combine_rewards(e, weights, rp.dt, rp.sigma_neg, term_values, episode_sums)
    rew_loco[e] = r_loco
    rew_arm[e] = r_arm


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
