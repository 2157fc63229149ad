"""Tests of duetwarp.kernels.reward_terms on hand-built states and numpy references (Warp CPU device, through
tests/kernel_harness.py)."""

import math

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

import kernel_harness as kh
from duetwarp.kernels import reward_terms as rt

DEV = "cpu"
N = 64
E1 = math.exp(-1.0)


def _rng(seed: int) -> np.random.Generator:
    """Seeded numpy generator."""
    return np.random.default_rng(seed)


def _f32(x) -> np.ndarray:
    """float32 numpy copy."""
    return np.asarray(x, dtype=np.float32)


# ----------------------------------------------------------------------------------------------
# tracking
# ----------------------------------------------------------------------------------------------


def test_tracking_lin_vel() -> None:
    """exp(-|v - c|^2 / 0.25): 1 when perfect, e^-1 for a 0.5 m/s error, numpy on random inputs."""
    v = _f32([[0.7, -0.2], [1.0, 0.0], [0.0, 0.3]])
    c = _f32([[0.7, -0.2], [0.5, 0.0], [0.0, -0.2]])
    out = kh.tracking_lin_vel_batch(v, c, 0.25, DEV).numpy()
    np.testing.assert_allclose(out, [1.0, E1, E1], rtol=1e-6)
    r = _rng(0)
    v, c = _f32(r.normal(size=(N, 2))), _f32(r.normal(size=(N, 2)))
    ref = np.exp(-np.sum((v - c) ** 2, 1) / 0.25)
    np.testing.assert_allclose(kh.tracking_lin_vel_batch(v, c, 0.25, DEV).numpy(), ref, rtol=1e-5, atol=1e-7)


def test_tracking_ang_vel() -> None:
    """exp(-(w - c)^2 / 0.25): 1 when perfect, e^-1 for 0.5 rad/s error."""
    out = kh.tracking_ang_vel_batch(_f32([0.3, 1.0, -0.5]), _f32([0.3, 0.5, 0.0]), 0.25, DEV).numpy()
    np.testing.assert_allclose(out, [1.0, E1, E1], rtol=1e-6)


def test_contacts_shaped_force() -> None:
    """-(1/4) sum (1 - C)(1 - exp(-|F|^2/100)): 0 for loaded stance / unloaded swing feet, known value for a loaded swing foot."""
    f = np.zeros((3, 4, 3), np.float32)
    C = _f32([[1, 1, 1, 1], [1, 0, 0, 1], [1, 0, 0, 1]])
    f[0, :, 2] = 50.0  # all stance, loaded: perfect
    f[1, [0, 3], 2] = 60.0  # stance feet loaded, swing feet free: perfect
    f[2, [0, 3], 2] = 60.0
    f[2, 1] = [6.0, 0.0, 8.0]  # |F| = 10 N on a swing foot
    out = kh.tracking_contacts_shaped_force_batch(f, C, 100.0, DEV).numpy()
    np.testing.assert_allclose(out, [0.0, 0.0, -(1 - E1) / 4], atol=1e-7)
    r = _rng(1)
    f, C = _f32(r.normal(scale=10, size=(N, 4, 3))), _f32(r.uniform(size=(N, 4)))
    ref = -np.sum((1 - C) * (1 - np.exp(-np.sum(f**2, 2) / 100.0)), 1) / 4
    np.testing.assert_allclose(kh.tracking_contacts_shaped_force_batch(f, C, 100.0, DEV).numpy(), ref, atol=1e-6)


def test_contacts_shaped_vel() -> None:
    """-(1/4) sum C (1 - exp(-|v|^2/10)): 0 for still stance feet / moving swing feet; known value for a sliding stance foot."""
    v = np.zeros((2, 4, 3), np.float32)
    C = _f32([[1, 0, 0, 1], [1, 0, 0, 1]])
    v[:, 1] = [2.0, 0.0, 1.0]  # swing foot moving: not penalised
    v[1, 0] = [3.0, 1.0, 0.0]  # stance foot sliding, |v|^2 = 10
    out = kh.tracking_contacts_shaped_vel_batch(v, C, 10.0, DEV).numpy()
    np.testing.assert_allclose(out, [0.0, -(1 - E1) / 4], atol=1e-7)


# ----------------------------------------------------------------------------------------------
# base motion and orientation
# ----------------------------------------------------------------------------------------------


def test_lin_vel_z_and_ang_vel_xy() -> None:
    """lin_vel_z = vz^2, ang_vel_xy = wx^2 + wy^2 (z ignored)."""
    v = _f32([[1.0, 2.0, 0.3], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(kh.lin_vel_z_batch(v, DEV).numpy(), [0.09, 0.0], atol=1e-7)
    w = _f32([[0.3, 0.4, 5.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(kh.ang_vel_xy_batch(w, DEV).numpy(), [0.25, 0.0], atol=1e-7)


def _proj_grav(pitch: np.ndarray, roll: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Projected gravity (base frame) of Z-Y-X bases, via scipy."""
    R = Rot.from_euler("ZYX", np.stack([yaw, pitch, roll], 1))
    return R.inv().apply([0.0, 0.0, -1.0])


def test_orientation_control() -> None:
    """0 when the base Z-Y-X pitch/roll equal the command (any yaw); (sin p)^2 for a flat base and pitch command p."""
    r = _rng(2)
    p, ro, y = r.uniform(-0.4, 0.4, N), r.uniform(-0.4, 0.4, N), r.uniform(-np.pi, np.pi, N)
    g = _f32(_proj_grav(p, ro, y))
    out = kh.orientation_control_batch(g, _f32(np.stack([p, ro], 1)), (0, 0, -1), DEV).numpy()
    np.testing.assert_allclose(out, 0.0, atol=1e-10)
    flat = _f32([[0, 0, -1], [0, 0, -1]])
    out = kh.orientation_control_batch(flat, _f32([[0.3, 0.0], [0.0, -0.2]]), (0, 0, -1), DEV).numpy()
    np.testing.assert_allclose(out, [math.sin(0.3) ** 2, math.sin(0.2) ** 2], rtol=1e-5)
    # random base vs random command: numpy reference
    pc, rc = r.uniform(-0.4, 0.4, N), r.uniform(-0.4, 0.4, N)
    gd = _proj_grav(pc, rc, np.zeros(N))
    ref = np.sum((g[:, :2] - gd[:, :2]) ** 2, 1)
    out = kh.orientation_control_batch(g, _f32(np.stack([pc, rc], 1)), (0, 0, -1), DEV).numpy()
    np.testing.assert_allclose(out, ref, atol=1e-6)


def test_arm_guidance() -> None:
    """|pitch - a_p| + |roll - a_r| (rad)."""
    rp = _f32([[0.1, 0.2], [0.0, -0.3], [0.05, 0.1]])  # (roll, pitch)
    g = _f32([[0.2, 0.1], [0.1, 0.0], [0.3, -0.05]])  # (a_pitch, a_roll)
    np.testing.assert_allclose(kh.arm_guidance_batch(rp, g, DEV).numpy(), [0.0, 0.4, 0.3], atol=1e-6)


def test_orientation_heuristic() -> None:
    """(pitch - 0.4)^2 below dz -0.1 m, (pitch + 0.3)^2 above 0.4 m, 0 in between (the bounds themselves are in
    between), against a numpy reference on random rows and on hand-made ones."""
    r = _rng(21)
    pitch, dz = r.uniform(-0.6, 0.6, N), r.uniform(-0.6, 0.9, N)
    ref = np.where(dz < -0.1, (pitch - 0.4) ** 2, np.where(dz > 0.4, (pitch + 0.3) ** 2, 0.0))
    out = kh.orientation_heuristic_batch(_f32(np.stack([pitch, dz], 1)), device=DEV).numpy()
    np.testing.assert_allclose(out, ref, atol=1e-6)
    assert (ref > 0).sum() > N // 4 and (ref == 0).sum() > N // 10  # both branches and the dead band are sampled
    hand = _f32([[0.4, -0.3], [0.0, -0.3], [0.0, 0.5], [-0.3, 0.5], [0.2, 0.0], [0.2, -0.1], [0.2, 0.4]])
    np.testing.assert_allclose(kh.orientation_heuristic_batch(hand, device=DEV).numpy(),
                               [0.0, 0.16, 0.09, 0.0, 0.0, 0.0, 0.0], atol=1e-6)
    other = kh.orientation_heuristic_batch(hand, (-0.5, 0.6), (0.1, 0.0), DEV).numpy()  # parameters are used
    np.testing.assert_allclose(other, 0.0, atol=1e-6)


# ----------------------------------------------------------------------------------------------
# joint-space terms
# ----------------------------------------------------------------------------------------------


def test_sum_of_squares_terms() -> None:
    """torques, dof_vel, dof_acc, action_rate, arm_smoothness and energy against numpy on random rows."""
    r = _rng(3)
    a, b = _f32(r.normal(size=(N, 12))), _f32(r.normal(size=(N, 12)))
    np.testing.assert_allclose(kh.torques_batch(a, DEV).numpy(), np.sum(a**2, 1), rtol=1e-5)
    np.testing.assert_allclose(kh.dof_vel_batch(b, DEV).numpy(), np.sum(b**2, 1), rtol=1e-5)
    np.testing.assert_allclose(kh.dof_acc_batch(a, b, 0.02, DEV).numpy(), np.sum(((b - a) / 0.02) ** 2, 1), rtol=1e-5)
    np.testing.assert_allclose(kh.action_rate_batch(a, b, DEV).numpy(), np.sum((b - a) ** 2, 1), rtol=1e-5)
    a6, b6 = a[:, :6].copy(), b[:, :6].copy()
    np.testing.assert_allclose(kh.arm_smoothness_batch(a6, b6, DEV).numpy(), np.sum((b6 - a6) ** 2, 1), rtol=1e-5)
    np.testing.assert_allclose(kh.energy_batch(a, b, DEV).numpy(), np.sum((a * b) ** 2, 1), rtol=1e-5)
    # hand case: perfect (no change) gives 0, one joint changing by 0.1 rad/s in one step gives (0.1/0.02)^2 = 25
    z = np.zeros((1, 12), np.float32)
    one = z.copy()
    one[0, 4] = 0.1
    np.testing.assert_allclose(kh.dof_acc_batch(z, z, 0.02, DEV).numpy(), [0.0])
    np.testing.assert_allclose(kh.dof_acc_batch(one, z, 0.02, DEV).numpy(), [25.0], rtol=1e-5)
    np.testing.assert_allclose(kh.energy_batch(_f32([[2.0, 3.0]]), _f32([[0.5, -1.0]]), DEV).numpy(), [10.0])


def test_action_smoothness_masks() -> None:
    """First / second differences of joint targets, skipping entries whose previous action(s) are exactly 0."""
    t0 = _f32([[1.0, 1.0, 1.0]])
    t1 = _f32([[0.8, 0.5, 1.0]])
    t2 = _f32([[0.7, 0.5, 0.0]])
    a1 = _f32([[0.3, 0.0, 0.2]])  # entry 1: first step after reset -> skipped
    a2 = _f32([[0.1, 0.4, 0.0]])  # entry 2: skipped in the 2nd difference
    out1 = kh.action_smoothness_1_batch(t0, t1, a1, DEV).numpy()
    np.testing.assert_allclose(out1, [0.2**2 + 0.0**2], rtol=1e-5)
    out2 = kh.action_smoothness_2_batch(t0, t1, t2, a1, a2, DEV).numpy()
    np.testing.assert_allclose(out2, [(1.0 - 1.6 + 0.7) ** 2], rtol=1e-4)


def test_dof_pos_limits() -> None:
    """Soft limits (0.9 of the range, centred): 0 inside, excursion beyond the soft limit outside."""
    lo, hi = _f32([-1.0, 0.0, -2.0]), _f32([1.0, 2.0, 0.0])  # soft: [-0.9, 0.9], [0.1, 1.9], [-1.9, -0.1]
    q = _f32([[0.0, 1.0, -1.0], [0.95, 0.0, -2.2], [-1.2, 2.0, 0.3]])
    out = kh.dof_pos_limits_batch(q, lo, hi, 0.9, DEV).numpy()
    np.testing.assert_allclose(out, [0.0, 0.05 + 0.1 + 0.3, 0.3 + 0.1 + 0.4], atol=1e-5)


def test_hip_action_l2() -> None:
    """Squares of the 4 hip actions (entries 0, 3, 6, 9 of FR, FL, RR, RL x hip/thigh/calf)."""
    a = _rng(4).normal(size=(2, 12)).astype(np.float32)
    a[:, [0, 3, 6, 9]] = [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_allclose(kh.hip_action_l2_batch(a, DEV).numpy(), [30.0, 30.0], rtol=1e-6)


# ----------------------------------------------------------------------------------------------
# feet
# ----------------------------------------------------------------------------------------------


def test_foot_contacts_and_slip() -> None:
    """Contacts from Fz > 1 N; slip = sum over contact feet of horizontal speed^2 (vz ignored)."""
    f = np.zeros((1, 4, 3), np.float32)
    f[0, :, 2] = [5.0, 0.5, 2.0, 0.0]
    np.testing.assert_array_equal(kh.foot_contacts_batch(f, 1.0, DEV).numpy(), [[1, 0, 1, 0]])
    v = _f32([[[0.3, 0.4, 1.0], [1.0, 1.0, 0.0], [0.0, 0.1, 0.0], [2.0, 0.0, 0.0]]])
    out = kh.feet_slip_batch(v, _f32([[1, 0, 1, 0]]), DEV).numpy()
    np.testing.assert_allclose(out, [0.25 + 0.01], rtol=1e-5)
    np.testing.assert_allclose(kh.feet_slip_batch(np.zeros((1, 4, 3)), _f32([[1, 1, 1, 1]]), DEV).numpy(), [0.0])


def test_feet_clearance() -> None:
    """Swing foot at mid-swing (phase 0.75, C = 0) at 0.06 + 0.02 m gives 0; at 0.02 m gives 0.06^2; stance feet ignored."""
    ph = _f32([[0.25, 0.75, 0.75, 0.25]] * 2)
    C = _f32([[1, 0, 0, 1]] * 2)
    p = np.zeros((2, 4, 3), np.float32)
    p[0, :, 2] = [0.02, 0.08, 0.08, 0.5]  # stance foot height irrelevant
    p[1, :, 2] = [0.02, 0.02, 0.08, 0.02]
    out = kh.feet_clearance_cmd_linear_batch(p, ph, C, 0.06, 0.02, DEV).numpy()
    np.testing.assert_allclose(out, [0.0, 0.06**2], atol=1e-7)
    # swing phase profile: phase 0.625 -> target 0.06 * 0.5 + 0.02 = 0.05, foot on the ground (0.02): (0.03)^2
    out = kh.feet_clearance_cmd_linear_batch(
        np.full((1, 4, 3), 0.02, np.float32), _f32([[0.625, 0.2, 0.2, 0.2]]), _f32([[0, 1, 1, 1]]), 0.06, 0.02, DEV
    ).numpy()
    np.testing.assert_allclose(out, [0.03**2], rtol=1e-4)


def _raibert_targets(phase: np.ndarray, vx: float, wz: float, f: float = 3.0, L: float = 0.45, W: float = 0.3):
    """Independent numpy Raibert targets (4, 2) in the yaw frame for FR, FL, RR, RL."""
    nom = np.array([[L / 2, -W / 2], [L / 2, W / 2], [-L / 2, -W / 2], [-L / 2, W / 2]])
    ph = np.abs(1 - 2 * phase) - 0.5
    dx = ph * vx * 0.5 / f
    dy = ph * wz * L / 2 * 0.5 / f * np.array([1, 1, -1, -1])
    return nom + np.stack([dx, dy], 1)


def test_raibert_heuristic() -> None:
    """Feet exactly at the Raibert targets (tilted, yawed, moved base) give 0; a known xy offset gives its squared norm."""
    r = _rng(5)
    phase = np.array([0.1, 0.6, 0.6, 0.1])
    vx, wz = 0.8, -0.5
    yaw, pitch, roll = 0.7, 0.2, -0.1
    base_pos = np.array([1.0, -2.0, 0.3])
    q = Rot.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    tgt = _raibert_targets(phase, vx, wz)
    heights = r.uniform(0.0, 0.1, 4)
    rel_yaw = np.concatenate([tgt, heights[:, None] - base_pos[2]], 1)
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    feet = base_pos + rel_yaw @ Rz.T
    off = np.array([[0.01, 0.0], [0.0, -0.02], [0.0, 0.0], [0.03, 0.04]])
    feet_off = feet + np.concatenate([off, np.zeros((4, 1))], 1) @ Rz.T
    fp = _f32(np.stack([feet, feet_off]))
    out = kh.raibert_heuristic_batch(fp, _f32([base_pos] * 2), _f32([q] * 2), _f32([phase] * 2), _f32([[vx, wz]] * 2),
                                     3.0, 0.45, 0.30, DEV).numpy()  # fmt: skip
    np.testing.assert_allclose(out, [0.0, np.sum(off**2)], atol=2e-6)
    # standing still with feet at the nominal stance: 0
    nom = np.array([[0.225, -0.15, 0.02], [0.225, 0.15, 0.02], [-0.225, -0.15, 0.02], [-0.225, 0.15, 0.02]])
    out = kh.raibert_heuristic_batch(_f32([nom]), _f32([[0, 0, 0.3]]), _f32([[0, 0, 0, 1]]), _f32([phase]),
                                     _f32([[0.0, 0.0]]), device=DEV).numpy()  # fmt: skip
    np.testing.assert_allclose(out, [0.0], atol=1e-7)


# ----------------------------------------------------------------------------------------------
# EE tracking and collisions
# ----------------------------------------------------------------------------------------------

K_LPY = (1 / 0.47, 1 / (0.9 * np.pi), 1 / np.pi)
K_ABG = (1 / (0.9 * np.pi), 1 / (2 * np.pi / 3), 1 / (5 * np.pi / 6))


def test_ee_tracking() -> None:
    """r_chi = 1 at perfect tracking; exp(-w k_l dl) for a radius error; angle differences wrap across +-pi."""
    lpy = _f32([[0.5, 0.2, -0.3]] * 3)
    abg = _f32([[0.1, -0.2, 0.3], [0.1, -0.2, 0.3], [np.pi - 0.05, 0.0, 0.0]])
    lpy_cmd = lpy.copy()
    lpy_cmd[1, 0] += 0.047
    abg_cmd = abg.copy()
    abg_cmd[2, 0] = -np.pi + 0.05  # true error 0.1 rad, unwrapped 2 pi - 0.1
    out = kh.ee_tracking_batch(lpy, lpy_cmd, abg, abg_cmd, 3.0, K_LPY, K_ABG, DEV).numpy()
    np.testing.assert_allclose(out, [1.0, math.exp(-3.0 * 0.047 / 0.47), math.exp(-0.1 * K_ABG[0])], rtol=1e-4)
    r = _rng(6)
    lpy, lpy_cmd = _f32(r.uniform(-1, 1, (N, 3))), _f32(r.uniform(-1, 1, (N, 3)))
    abg, abg_cmd = _f32(r.uniform(-np.pi, np.pi, (N, 3))), _f32(r.uniform(-np.pi, np.pi, (N, 3)))
    wrap = lambda x: (x + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    d_lpy = np.abs(np.concatenate([lpy[:, :1] - lpy_cmd[:, :1], wrap(lpy[:, 1:] - lpy_cmd[:, 1:])], 1)) @ np.array(K_LPY)
    d_abg = np.abs(wrap(abg - abg_cmd)) @ np.array(K_ABG)
    ref = np.exp(-2.0 * d_lpy) * np.exp(-d_abg)
    out = kh.ee_tracking_batch(lpy, lpy_cmd, abg, abg_cmd, 2.0, K_LPY, K_ABG, DEV).numpy()
    np.testing.assert_allclose(out, ref, rtol=1e-4)


def test_rotation_angle_is_the_geodesic_distance() -> None:
    """rotation_angle(R_a, R_b) = |log(R_a^T R_b)| (scipy's magnitude) for random pairs, near 0 and near pi."""
    r = _rng(11)
    Ra = Rot.random(N, random_state=r)
    rel = Rot.random(N, random_state=r)
    small = Rot.from_rotvec(r.normal(size=(8, 3)) * 1e-3)  # precise where an arccos of the trace is not
    axes = r.normal(size=(8, 3))
    big = Rot.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True) * (np.pi - 1e-3))
    rel = Rot.concatenate([rel[: N - 16], small, big])
    Rb = Ra * rel
    out = kh.rotation_angle_batch(Ra.as_matrix(), Rb.as_matrix(), DEV).numpy()
    ref = (Ra.inv() * Rb).magnitude()
    np.testing.assert_allclose(out, ref, atol=2e-5)
    np.testing.assert_allclose(out[N - 16 : N - 8], small.magnitude(), rtol=2e-3)
    np.testing.assert_allclose(kh.rotation_angle_batch(Rb.as_matrix(), Ra.as_matrix(), DEV).numpy(), ref, atol=2e-5)


def test_ee_tracking_rotation() -> None:
    """exp(-w Delta(l, p, y)) exp(-k theta): 1 at perfect tracking, k theta for a rotation about any one axis (the same
    pay per radian for roll, pitch and yaw), and the numpy reference on random poses."""
    lpy = _f32([[0.5, 0.2, -0.3]] * 4)
    R = Rot.from_euler("ZYX", [0.3, -0.2, 0.1]).as_matrix()
    Rs = np.stack([R] * 4)
    Rc = np.stack([R, R @ Rot.from_euler("x", 0.4).as_matrix(), R @ Rot.from_euler("y", 0.4).as_matrix(),
                   R @ Rot.from_euler("z", 0.4).as_matrix()])  # fmt: skip
    out = kh.ee_tracking_rotation_batch(lpy, lpy, Rs, Rc, 3.0, K_LPY, 0.6, DEV).numpy()
    np.testing.assert_allclose(out, [1.0] + [math.exp(-0.6 * 0.4)] * 3, rtol=1e-5)
    r = _rng(12)
    lpy, lpy_cmd = _f32(r.uniform(-1, 1, (N, 3))), _f32(r.uniform(-1, 1, (N, 3)))
    Ra, Rb = Rot.random(N, random_state=r), Rot.random(N, random_state=r)
    wrap = lambda x: (x + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    d_lpy = np.abs(np.concatenate([lpy[:, :1] - lpy_cmd[:, :1], wrap(lpy[:, 1:] - lpy_cmd[:, 1:])], 1)) @ np.array(K_LPY)
    ref = np.exp(-2.0 * d_lpy - 0.8 * (Ra.inv() * Rb).magnitude())
    out = kh.ee_tracking_rotation_batch(lpy, lpy_cmd, Ra.as_matrix(), Rb.as_matrix(), 2.0, K_LPY, 0.8, DEV).numpy()
    np.testing.assert_allclose(out, ref, rtol=1e-4)


def test_collision_counts() -> None:
    """Counts trunk/leg/arm shapes (category > 0) with |F| > 0.1 N; feet (0) and unsensed (-1) never count; the arm
    flag is set by an arm shape (category 2) only."""
    cat = [1, 0, 2, 1, -1]
    f = np.zeros((3, 5, 3), np.float32)
    f[0, 0] = [0.0, 0.0, 0.2]
    f[0, 2] = [0.05, 0.05, 0.05]  # |F| = 0.087 < 0.1
    f[0, 3] = [3.0, 0.0, 0.0]
    f[1, :, 1] = 1.0  # every shape touches: foot and unsensed excluded
    f[2, 1] = [0.0, 0.0, 50.0]  # only the foot
    count, arm = kh.collision_batch(f, cat, 0.1, DEV)
    np.testing.assert_allclose(count.numpy(), [2.0, 3.0, 0.0])
    np.testing.assert_array_equal(arm.numpy(), [0, 1, 0])


# ----------------------------------------------------------------------------------------------
# usage from an env-style kernel with flat arrays and offsets
# ----------------------------------------------------------------------------------------------


@wp.kernel
def _env_style(
    qd: wp.array(dtype=float),
    tau: wp.array(dtype=float),
    dofs_per_env: int,
    foot_f: wp.array(dtype=wp.vec3),
    desired: wp.array(dtype=wp.vec4),
    out: wp.array2d(dtype=float),
):
    """Call reward funcs on flat Newton-style arrays: legs at offset 0, arm at offset 12 of each env's dofs."""
    e = wp.tid()
    s = e * dofs_per_env
    out[e, 0] = rt.r_dof_vel(qd, s, 12)
    out[e, 1] = rt.r_energy(tau, qd, s, 12)
    out[e, 2] = rt.r_dof_vel(qd, s + 12, 6)
    out[e, 3] = rt.r_tracking_contacts_shaped_force(foot_f, e * 4, desired[e], 100.0)


def test_env_style_flat_arrays() -> None:
    """Reward funcs read the right slices of flat per-world arrays when called from another kernel."""
    r = _rng(7)
    n_env, ndof = 5, 20
    qd, tau = _f32(r.normal(size=n_env * ndof)), _f32(r.normal(size=n_env * ndof))
    ff, C = _f32(r.normal(scale=10, size=(n_env * 4, 3))), _f32(r.uniform(size=(n_env, 4)))
    out = wp.zeros((n_env, 4), dtype=float, device=DEV)
    ins = [wp.array(qd, dtype=float, device=DEV), wp.array(tau, dtype=float, device=DEV), ndof,
           wp.array(ff, dtype=wp.vec3, device=DEV), wp.array(C, dtype=wp.vec4, device=DEV), out]  # fmt: skip
    wp.launch(_env_style, dim=n_env, inputs=ins, device=DEV)
    o = out.numpy()
    q2, t2 = qd.reshape(n_env, ndof), tau.reshape(n_env, ndof)
    np.testing.assert_allclose(o[:, 0], np.sum(q2[:, :12] ** 2, 1), rtol=1e-5)
    np.testing.assert_allclose(o[:, 1], np.sum((q2[:, :12] * t2[:, :12]) ** 2, 1), rtol=1e-5)
    np.testing.assert_allclose(o[:, 2], np.sum(q2[:, 12:18] ** 2, 1), rtol=1e-5)
    f2 = ff.reshape(n_env, 4, 3)
    ref = -np.sum((1 - C) * (1 - np.exp(-np.sum(f2**2, 2) / 100.0)), 1) / 4
    np.testing.assert_allclose(o[:, 3], ref, atol=1e-6)


# ----------------------------------------------------------------------------------------------
# CUDA parity (skipped without a GPU)
# ----------------------------------------------------------------------------------------------


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu() -> None:
    """Every batched math / gait / reward wrapper gives the same result on cuda:0 as on cpu."""
    r = _rng(8)
    n = 1000
    q = _f32(Rot.random(n, random_state=1).as_quat())
    q2 = _f32(Rot.random(n, random_state=2).as_quat())
    v3, v3b = _f32(r.normal(size=(n, 3))), _f32(r.normal(size=(n, 3)))
    f4, c4 = _f32(r.normal(size=(n, 4, 3)) * 10), _f32(r.uniform(size=(n, 4)))
    a12, b12, v2 = _f32(r.normal(size=(n, 12))), _f32(r.normal(size=(n, 12))), _f32(r.normal(size=(n, 2)))
    R = _f32(Rot.from_quat(q).as_matrix())
    cases = {
        "yaw": lambda d: kh.quat_yaw_batch(q, d),
        "rpy": lambda d: kh.quat_to_rpy_zyx_batch(q, d),
        "heading": lambda d: kh.quat_heading_batch(q, d),
        "yaw_frame": lambda d: kh.world_to_yaw_frame_batch(q, v3, d),
        "euler": lambda d: kh.euler_zyx_to_mat_batch(v3, d),
        "abg": lambda d: kh.included_angles_batch(R, d),
        "lpy": lambda d: kh.lpy_from_point_batch(v3, d),
        "ee_lpy": lambda d: kh.ee_pose_in_yaw_frame_batch(v3, q, v3b, q2, 0.38, d)[0],
        "ee_R": lambda d: kh.ee_pose_in_yaw_frame_batch(v3, q, v3b, q2, 0.38, d)[1],
        "gait": lambda d: kh.gait_step(wp.array(c4[:, 0].copy(), dtype=float, device=d), v3, 0.02, device=d)[2],
        "force": lambda d: kh.tracking_contacts_shaped_force_batch(f4, c4, 100.0, d),
        "vel": lambda d: kh.tracking_contacts_shaped_vel_batch(f4, c4, 10.0, d),
        "ori": lambda d: kh.orientation_control_batch(v3, v2, (0, 0, -1), d),
        "smooth2": lambda d: kh.action_smoothness_2_batch(a12, b12, a12, b12, a12, d),
        "limits": lambda d: kh.dof_pos_limits_batch(a12, -np.ones(12), np.ones(12), 0.9, d),
        "contacts": lambda d: kh.foot_contacts_batch(f4, 1.0, d),
        "clearance": lambda d: kh.feet_clearance_cmd_linear_batch(f4, c4, c4, 0.06, 0.02, d),
        "raibert": lambda d: kh.raibert_heuristic_batch(f4, v3, q, c4, v2, device=d),
        "ee_track": lambda d: kh.ee_tracking_batch(v3, v3b, v3, v3b * 2, 3.0, K_LPY, K_ABG, d),
        "collision": lambda d: kh.collision_batch(f4, [1, 0, 2, 1], 0.1, d)[0],
    }
    for name, fn in cases.items():
        np.testing.assert_allclose(fn("cuda:0").numpy(), fn("cpu").numpy(), rtol=1e-5, atol=1e-4, err_msg=name)
