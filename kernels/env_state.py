"""State extraction and rewards of DuetEnv's step: base / EE / feet / joint state from Newton's, every reward term of
both policies and their combination (post_physics_kernel).

Frames, layouts and the launch structs: ``duetwarp.kernels.env_structs``."""

from __future__ import annotations

import warp as wp

from duetwarp.kernels import gait as kg
from duetwarp.kernels import math as km
from duetwarp.kernels import reward_terms as kr
from duetwarp.kernels.env_structs import (ARM_ACTION_DIM, ARM_JOINT_COUNT, BASE, CMD, EE, EE_TGT, EnvIndex,
                                          FOOT_COUNT, Histories, JOINT_COUNT, JointDefaults, LEG_JOINT_COUNT,
                                          RewardParams, SimArrays, StepState, TERM)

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
    """EE spherical position and included angles of env e in the yaw frame into st.ee_state; returns (lpy, abg, R_rel):
    R_rel the EE rotation in the yaw frame."""
    X_ee = sim.body_q[e * idx.body_count + idx.ee_body]
    p_ee = wp.transform_point(X_ee, idx.ee_offset)
    lpy, R_rel = km.ee_pose_in_yaw_frame(p_ee, wp.transform_get_rotation(X_ee), p_base, q_base, frame_height)
    abg = km.included_angles(R_rel)
    for k in range(3):
        st.ee_state[e, wp.static(EE["l"]) + k] = lpy[k]
        st.ee_state[e, wp.static(EE["alpha"]) + k] = abg[k]
        st.ee_state[e, wp.static(EE["r11"]) + k] = R_rel[k, 0]
        st.ee_state[e, wp.static(EE["r12"]) + k] = R_rel[k, 1]
    return lpy, abg, R_rel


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
    ee_target_rpy: wp.array2d(dtype=wp.float32),  # (N, 3) the target's Z-Y-X roll, pitch, yaw in the yaw frame [rad]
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
    lpy, abg, R_ee = write_ee_state(e, idx, sim, p_base, q_base, rp.frame_height, st)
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
    R_t = km.euler_zyx_to_mat(ee_target_rpy[e, 0], ee_target_rpy[e, 1], ee_target_rpy[e, 2])
    term_values[e, wp.static(TERM["ee_tracking_rotation"])] = kr.r_ee_tracking_rotation(
        lpy, lpy_t, R_ee, R_t, rp.ee_tracking_w, rp.k_lpy, rp.ee_rotation_k)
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
