"""Constants, layouts and launch structs of the per-env Warp kernels of DuetEnv (one module per phase of the step:
env_actions, env_state, env_episode, env_commands, env_observations; env_kernels names them all). One thread per
env; world w owns the contiguous slices ``[w * coord_count, (w + 1) * coord_count)`` of ``joint_q`` etc.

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
    store_clipped: int  # 1: the clipped actions replace the raw ones in the action buffers (obs, rewards) [-]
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
    ee_rotation_k: float  # k of ee_tracking_rotation's rotation-angle factor exp(-k theta) [1/rad]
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
