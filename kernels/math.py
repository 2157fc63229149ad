"""Rotation and frame math for duetwarp as typed Warp functions (float32, quaternions in Warp xyzw order).

Every ``@wp.func`` here is called by the env kernels (``env_kernels.py``, ``reward_terms.py``); the tests call
them through the batched kernels and wrappers of ``tests/kernel_harness.py``.

Conventions (docs/CONVENTIONS.md):

* world frame: z up, ground plane at z = 0; SI units [m, rad].
* quaternions: Warp ``wp.quat`` (x, y, z, w), unit norm, rotating body-frame vectors into the world.
* Euler angles: Z-Y-X, R = Rz(yaw) Ry(pitch) Rx(roll) (roll about x, pitch about y, yaw about z);
  this is scipy ``Rotation.from_euler('ZYX', [yaw, pitch, roll])``.
* yaw-only ("heading") base frame: origin at the base xy position and a fixed world height
  (``EnvConfig.ee_frame_height``, 0.38 m),
  axes rotated from the world by the base yaw only.
* spherical EE coordinates in that frame: x = l cos p cos y, y = l cos p sin y, z = l sin p
  (l radius m, p latitude rad in [-pi/2, pi/2], y longitude rad in (-pi, pi]).
* included angles (paper): [alpha, beta, gamma] = [atan2(r21, r11), atan2(r32, r22), atan2(r13, r33)]
  of R expressed in the yaw-only frame (1-based r_ij).  For a pure Z-Y-X rotation with |pitch| < pi/2,
  alpha equals the yaw exactly, beta is roll-like (about x) and gamma pitch-like (about y).
  The original code's ``quat_to_angle`` returns the same three numbers in the order (beta, gamma, alpha).
* 6D: first two columns of R, column-major (r11, r21, r31, r12, r22, r32) as in Zhou et al. 2019.
  (pytorch3d's ``matrix_to_rotation_6d``, used by the original's ``--use_rot6d``, takes two ROWS instead.)
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


# ----------------------------------------------------------------------------------------------
# quaternion helpers
# ----------------------------------------------------------------------------------------------


@wp.func
def quat_yaw(q: wp.quat) -> float:
    """Heading yaw (rad, about world z, in (-pi, pi]) of body quaternion q: atan2 of the body x axis in the world (= Z-Y-X yaw)."""
    fwd = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    return wp.atan2(fwd[1], fwd[0])


@wp.func
def quat_heading(q: wp.quat) -> wp.quat:
    """Yaw-only quaternion (rotation about world z by ``quat_yaw(q)``) of body quaternion q (xyzw)."""
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), quat_yaw(q))


@wp.func
def quat_to_rpy_zyx(q: wp.quat) -> wp.vec3:
    """Z-Y-X Euler angles (roll about x, pitch about y in [-pi/2, pi/2], yaw about z) in rad of unit quaternion q (xyzw)."""
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    roll = wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = wp.asin(wp.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = wp.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return wp.vec3(roll, pitch, yaw)


@wp.func
def projected_gravity(q: wp.quat) -> wp.vec3:
    """Unit world gravity direction (0, 0, -1) expressed in the base frame of quaternion q (xyzw)."""
    return wp.quat_rotate_inv(q, wp.vec3(0.0, 0.0, -1.0))


@wp.func
def world_to_yaw_frame(q_base: wp.quat, v_world: wp.vec3) -> wp.vec3:
    """Rotate a world-frame vector into the yaw-only frame of base quaternion q_base: Rz(-yaw) v (same units as v)."""
    yaw = quat_yaw(q_base)
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    return wp.vec3(c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], v_world[2])


@wp.func
def yaw_frame_to_world(q_base: wp.quat, v_yaw: wp.vec3) -> wp.vec3:
    """Rotate a vector given in the yaw-only frame of q_base back into the world frame: Rz(yaw) v (the IK
    baselines' target frames; same units as v)."""
    yaw = quat_yaw(q_base)
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    return wp.vec3(c * v_yaw[0] - s * v_yaw[1], s * v_yaw[0] + c * v_yaw[1], v_yaw[2])


# ----------------------------------------------------------------------------------------------
# Euler / matrix / 6D / included angles
# ----------------------------------------------------------------------------------------------


@wp.func
def euler_zyx_to_mat(roll: float, pitch: float, yaw: float) -> wp.mat33:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll) from Z-Y-X Euler angles in rad."""
    cr = wp.cos(roll)
    sr = wp.sin(roll)
    cp = wp.cos(pitch)
    sp = wp.sin(pitch)
    cy = wp.cos(yaw)
    sy = wp.sin(yaw)
    return wp.mat33(
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    )  # fmt: skip


@wp.func
def included_angles(R: wp.mat33) -> wp.vec3:
    """Paper's included angles (rad, each in (-pi, pi]): [atan2(r21, r11), atan2(r32, r22), atan2(r13, r33)] of R."""
    return wp.vec3(wp.atan2(R[1, 0], R[0, 0]), wp.atan2(R[2, 1], R[1, 1]), wp.atan2(R[0, 2], R[2, 2]))


@wp.func
def rotation_angle(R_a: wp.mat33, R_b: wp.mat33) -> float:
    """Angle [rad, in [0, pi]] of the rotation that takes R_a to R_b (the geodesic distance, the evaluation's zeta):
    atan2(|axial(E)|, (tr E - 1) / 2) of E = R_a^T R_b, exact near 0 where an arccos of the trace is not."""
    E = wp.transpose(R_a) * R_b
    s = 0.5 * wp.length(wp.vec3(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]))
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    return wp.atan2(s, c)


# ----------------------------------------------------------------------------------------------
# spherical EE coordinates in the yaw-only base frame
# ----------------------------------------------------------------------------------------------


@wp.func
def lpy_from_point(p_frame: wp.vec3) -> wp.vec3:
    """(l [m], p [rad], y [rad]) of a point given in the yaw-only frame: l = |p|, p = atan2(z, |xy|), y = atan2(y, x)."""
    l = wp.length(p_frame)
    rxy = wp.sqrt(p_frame[0] * p_frame[0] + p_frame[1] * p_frame[1])
    return wp.vec3(l, wp.atan2(p_frame[2], rxy), wp.atan2(p_frame[1], p_frame[0]))


@wp.func
def ee_pos_in_yaw_frame(ee_pos: wp.vec3, base_pos: wp.vec3, base_quat: wp.quat, frame_height: float) -> wp.vec3:
    """World EE point [m] expressed in the yaw-only frame whose origin is (base x, base y, frame_height) in the world."""
    d = wp.vec3(ee_pos[0] - base_pos[0], ee_pos[1] - base_pos[1], ee_pos[2] - frame_height)
    return world_to_yaw_frame(base_quat, d)


@wp.func
def ee_rot_in_yaw_frame(ee_quat: wp.quat, base_quat: wp.quat) -> wp.mat33:
    """Rotation matrix of the EE (world quaternion ee_quat, xyzw) expressed in the yaw-only frame of base_quat."""
    q_rel = wp.mul(wp.quat_inverse(quat_heading(base_quat)), ee_quat)
    return wp.quat_to_matrix(q_rel)


@wp.func
def ee_pose_in_yaw_frame(ee_pos: wp.vec3, ee_quat: wp.quat, base_pos: wp.vec3, base_quat: wp.quat, frame_height: float):
    """Return (lpy, R): EE spherical coords (l [m], p [rad], y [rad]) and EE rotation, both in the yaw-only frame at frame_height [m]."""
    lpy = lpy_from_point(ee_pos_in_yaw_frame(ee_pos, base_pos, base_quat, frame_height))
    return lpy, ee_rot_in_yaw_frame(ee_quat, base_quat)
