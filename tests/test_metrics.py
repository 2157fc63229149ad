"""Tests of duetwarp.tables.metrics / paper_results / report against hand-computed cases and scipy references."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from duetwarp.tables import metrics as M
from duetwarp.tables import paper_results as P
from duetwarp.evaluation import report as R

PI = math.pi


def _quat_z(angle: float) -> np.ndarray:
    """xyzw quaternion of a rotation by angle (rad) about z."""
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def _quat_x(angle: float) -> np.ndarray:
    """xyzw quaternion of a rotation by angle (rad) about x."""
    return np.array([math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)])


def _xyz_to_lpy(xyz: np.ndarray) -> np.ndarray:
    """Independent inverse of the spherical convention: Cartesian (N, 3) -> (l, p, y)."""
    l = np.linalg.norm(xyz, axis=1)
    return np.stack([l, np.arcsin(xyz[:, 2] / l), np.arctan2(xyz[:, 1], xyz[:, 0])], axis=1)


# ------------------------------------------------------------------------------------------ ranges


def test_ranges_match_paper_table() -> None:
    assert M.TRAIN_RANGES["vx"] == (-1.0, 1.0)
    assert M.EVAL_RANGES["vx"] == (-1.5, 1.5)
    assert M.TRAIN_RANGES["wz"] == (-0.6, 0.6) and M.EVAL_RANGES["wz"] == (-1.0, 1.0)
    assert M.TRAIN_RANGES["l"] == (0.3, 0.7) and M.EVAL_RANGES["l"] == (0.2, 0.8)
    for key, frac in (("p", 0.45), ("y", 0.5), ("alpha", 0.45), ("beta", 0.33), ("gamma", 0.42)):
        assert M.TRAIN_RANGES[key] == pytest.approx((-frac * PI, frac * PI))
    for key in ("p", "y", "alpha", "beta", "gamma"):
        assert M.EVAL_RANGES[key] == pytest.approx((-PI / 2, PI / 2))
    # v_y (not in the table): training +-0.6, evaluation +-1.0; evaluation range contains training range
    assert M.TRAIN_RANGES["vy"] == (-0.6, 0.6) and M.EVAL_RANGES["vy"] == (-1.0, 1.0)
    for k in M.RANGE_KEYS:
        assert M.EVAL_RANGES[k][0] <= M.TRAIN_RANGES[k][0] and M.EVAL_RANGES[k][1] >= M.TRAIN_RANGES[k][1]


@pytest.mark.parametrize("ranges", [M.TRAIN_RANGES, M.EVAL_RANGES])
def test_sample_commands_in_range_and_modes(ranges: dict) -> None:
    n = 20000
    move = M.sample_commands(n, ranges, np.random.default_rng(0), mode="move")
    still = M.sample_commands(n, ranges, np.random.default_rng(0), mode="still")
    for key in ("vx", "vy", "wz", "l", "p", "y"):
        lo, hi = ranges[key]
        assert move[key].shape == (n,)
        assert np.all(move[key] >= lo) and np.all(move[key] <= hi)
        # uniform: spans nearly the whole range
        assert move[key].min() < lo + 0.01 * (hi - lo) and move[key].max() > hi - 0.01 * (hi - lo)
    for euler, key in M.EULER_FROM_RANGE.items():
        lo, hi = ranges[key]
        assert np.all(move[euler] >= lo) and np.all(move[euler] <= hi)
    for key in ("vx", "vy", "wz"):
        assert np.all(still[key] == 0.0)
        assert np.any(move[key] != 0.0)
    # pose samples do not depend on the mode
    for key in ("l", "p", "y", "roll", "pitch", "yaw"):
        np.testing.assert_array_equal(still[key], move[key])
    # quaternion = scipy's intrinsic Z-Y-X (R = Rz Ry Rx), up to sign; xyz from (l, p, y)
    ref = Rotation.from_euler("ZYX", np.stack([move["yaw"], move["pitch"], move["roll"]], 1)).as_quat()
    dots = np.abs(np.sum(ref * move["quat"], axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(move["xyz"], axis=1), move["l"], atol=1e-12)
    np.testing.assert_allclose(move["xyz"][:, 2], move["l"] * np.sin(move["p"]), atol=1e-12)
    # included angle alpha equals yaw when |pitch| < pi/2
    np.testing.assert_allclose(move["alpha"], move["yaw"], atol=1e-9)
    # reproducible with the same seed (int seeds accepted)
    a = M.sample_commands(5, ranges, 7, mode="move")
    b = M.sample_commands(5, ranges, 7, mode="move")
    np.testing.assert_array_equal(a["l"], b["l"])


@pytest.mark.parametrize(
    "key,bad",
    [("l", (0.8, 0.2)), ("vx", (float("nan"), 1.0)), ("p", (-1.0, float("inf"))), ("vy", (1.0,))],
)
def test_bad_ranges_raise(key: str, bad: tuple) -> None:
    ranges = dict(M.EVAL_RANGES)
    ranges[key] = bad
    with pytest.raises(ValueError, match=key):
        M.sample_commands(10, ranges, 0)


def test_missing_key_and_bad_mode_raise() -> None:
    ranges = dict(M.EVAL_RANGES)
    del ranges["gamma"]
    with pytest.raises(ValueError, match="gamma"):
        M.validate_ranges(ranges)
    with pytest.raises(ValueError, match="mode"):
        M.sample_commands(3, M.EVAL_RANGES, 0, mode="run")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        M.sample_commands(-1, M.EVAL_RANGES, 0)
    # a zero-width range is fine
    ranges = dict(M.EVAL_RANGES, l=(0.5, 0.5))
    assert np.all(M.sample_commands(4, ranges, 0)["l"] == 0.5)


# ------------------------------------------------------------------------------------------ errors


def test_zero_errors_when_achieved_equals_target() -> None:
    c = M.sample_commands(500, M.EVAL_RANGES, np.random.default_rng(1), mode="move")
    vel = np.stack([c["vx"], c["vy"], c["wz"]], 1)
    lpy = np.stack([c["l"], c["p"], c["y"]], 1)
    errs = (M.velocity_errors(vel, vel), M.position_errors(lpy, lpy), M.orientation_errors(c["quat"], c["quat"]))
    for d in errs:
        for name, v in d.items():
            assert v.shape == (500,), name
            np.testing.assert_allclose(v, 0.0, atol=1e-7, err_msg=name)
    # -q is the same rotation
    np.testing.assert_allclose(M.quat_geodesic_distance(c["quat"], -c["quat"]), 0.0, atol=1e-7)


def test_velocity_errors_known_offsets() -> None:
    t = np.array([[1.0, -0.5, 0.2], [0.0, 0.0, 0.0]])
    a = np.array([[0.7, -0.1, -0.3], [0.1, 0.0, 1.0]])
    e = M.velocity_errors(t, a)
    np.testing.assert_allclose(e["vx"], [0.3, 0.1])
    np.testing.assert_allclose(e["vy"], [0.4, 0.0])
    np.testing.assert_allclose(e["wz"], [0.5, 1.0])


def test_position_errors_known_offsets() -> None:
    # same direction, l differs by 0.1 -> D = 0.1
    e = M.position_errors(np.array([[0.5, 0.3, -0.7]]), np.array([[0.6, 0.3, -0.7]]))
    np.testing.assert_allclose([e["l"][0], e["p"][0], e["y"][0], e["D"][0]], [0.1, 0.0, 0.0, 0.1], atol=1e-12)
    # latitude offset on a sphere: chord length 2 l sin(dp/2)
    l, dp = 0.5, 0.3
    e = M.position_errors(np.array([[l, 0.1, 0.4]]), np.array([[l, 0.1 + dp, 0.4]]))
    assert e["p"][0] == pytest.approx(dp)
    assert e["D"][0] == pytest.approx(2 * l * math.sin(dp / 2))
    # longitude offset on the equator, wrapping: 3.1 vs -3.1 -> 2 pi - 6.2 = 0.0832
    e = M.position_errors(np.array([[0.4, 0.0, 3.1]]), np.array([[0.4, 0.0, -3.1]]))
    assert e["y"][0] == pytest.approx(2 * PI - 6.2)
    assert e["D"][0] == pytest.approx(2 * 0.4 * math.sin((2 * PI - 6.2) / 2))
    # longitude offset at latitude p: circle radius l cos p
    e = M.position_errors(np.array([[0.5, 0.6, 0.0]]), np.array([[0.5, 0.6, 0.5]]))
    assert e["D"][0] == pytest.approx(2 * 0.5 * math.cos(0.6) * math.sin(0.25))


def test_wrap_to_pi() -> None:
    np.testing.assert_allclose(M.wrap_to_pi(np.array([0.0, 3.1 - (-3.1), -6.2, 2 * PI, 7.0])),
                               [0.0, 6.2 - 2 * PI, 2 * PI - 6.2, 0.0, 7.0 - 2 * PI], atol=1e-12)
    w = M.wrap_to_pi(np.linspace(-20, 20, 1001))
    assert np.all(w >= -PI) and np.all(w < PI)


def test_included_angles_match_matrix_definition() -> None:
    rng = np.random.default_rng(3)
    q = Rotation.random(200, random_state=4).as_quat()  # scipy: xyzw
    m = Rotation.from_quat(q).as_matrix()
    abg = M.included_angles(q * rng.uniform(0.5, 2.0, (200, 1)))  # un-normalised input is normalised
    np.testing.assert_allclose(abg[:, 0], np.arctan2(m[:, 1, 0], m[:, 0, 0]), atol=1e-10)
    np.testing.assert_allclose(abg[:, 1], np.arctan2(m[:, 2, 1], m[:, 1, 1]), atol=1e-10)
    np.testing.assert_allclose(abg[:, 2], np.arctan2(m[:, 0, 2], m[:, 2, 2]), atol=1e-10)


def test_orientation_wrapping_alpha_beta() -> None:
    # alpha = yaw for a rotation about z: 3.1 vs -3.1 -> 0.0832 (not 6.2)
    e = M.orientation_errors(_quat_z(3.1)[None], _quat_z(-3.1)[None])
    assert e["alpha"][0] == pytest.approx(2 * PI - 6.2, abs=1e-9)
    assert e["beta"][0] == pytest.approx(0.0, abs=1e-9) and e["gamma"][0] == pytest.approx(0.0, abs=1e-9)
    assert e["zeta"][0] == pytest.approx(2 * PI - 6.2, abs=1e-9)
    # beta = roll for a rotation about x
    e = M.orientation_errors(_quat_x(3.1)[None], _quat_x(-3.1)[None])
    assert e["beta"][0] == pytest.approx(2 * PI - 6.2, abs=1e-9)
    assert e["alpha"][0] == pytest.approx(0.0, abs=1e-9)


def test_zeta_theta_known_rotations() -> None:
    ident = np.array([[0.0, 0.0, 0.0, 1.0]])
    rz90 = _quat_z(PI / 2)[None]
    rx90 = _quat_x(PI / 2)[None]
    e = M.orientation_errors(ident, rz90)
    assert e["zeta"][0] == pytest.approx(PI / 2)
    assert e["alpha"][0] == pytest.approx(PI / 2)
    assert e["theta"][0] == pytest.approx(0.0, abs=1e-12)  # default u = z is unchanged by Rz
    assert M.axis_angle_error(ident, rz90, u=(1.0, 0.0, 0.0))[0] == pytest.approx(PI / 2)
    assert M.axis_angle_error(ident, rx90)[0] == pytest.approx(PI / 2)
    assert M.axis_angle_error(ident, _quat_x(PI)[None])[0] == pytest.approx(PI)
    # 3x-scaled, sign-flipped quaternion gives the same distance
    assert M.quat_geodesic_distance(3.0 * ident, -2.0 * rz90)[0] == pytest.approx(PI / 2)
    # zeta against scipy's relative-rotation magnitude, and theta <= zeta always
    qa = Rotation.random(300, random_state=1)
    qb = Rotation.random(300, random_state=2)
    zeta = M.quat_geodesic_distance(qa.as_quat(), qb.as_quat())
    np.testing.assert_allclose(zeta, (qa.inv() * qb).magnitude(), atol=1e-9)
    # its matrix form: the same angle from the rotation matrices (scipy's), either order
    np.testing.assert_allclose(M.matrix_geodesic_distance(qa.as_matrix(), qb.as_matrix()), zeta, atol=1e-6)
    np.testing.assert_allclose(M.matrix_geodesic_distance(qb.as_matrix(), qa.as_matrix()), zeta, atol=1e-6)
    theta = M.axis_angle_error(qa.as_quat(), qb.as_quat())
    ref = np.arccos(np.clip(np.sum(qa.apply([0, 0, 1]) * qb.apply([0, 0, 1]), 1), -1, 1))
    np.testing.assert_allclose(theta, ref, atol=1e-7)
    assert np.all(theta <= zeta + 1e-9)
    with pytest.raises(ValueError):
        M.axis_angle_error(ident, rz90, u=(0.0, 0.0, 0.0))


def test_window_axis_averages_per_step_errors() -> None:
    t = np.zeros((2, 3))
    a = np.zeros((4, 2, 3))  # (T, N, 3)
    a[:, 0, 0] = [0.1, 0.2, 0.3, 0.4]
    a[:, 1, 2] = [-1.0, 1.0, -1.0, 1.0]
    e = M.velocity_errors(t, a, window_axis=0)
    np.testing.assert_allclose(e["vx"], [0.25, 0.0])
    np.testing.assert_allclose(e["wz"], [0.0, 1.0])
    np.testing.assert_allclose(M.velocity_errors(t, a, window_axis=-3)["vx"], [0.25, 0.0])
    with pytest.raises(ValueError):
        M.velocity_errors(t, a, window_axis=2)  # the component axis
    lpy_t = np.array([[0.5, 0.0, 0.0]])
    lpy_a = np.array([[[0.6, 0.0, 0.0]], [[0.8, 0.0, 0.0]]])
    e = M.position_errors(lpy_t, lpy_a, window_axis=0)
    np.testing.assert_allclose([e["l"][0], e["D"][0]], [0.2, 0.2])
    q = np.stack([_quat_z(0.1), _quat_z(0.3)])[:, None]  # (T=2, N=1, 4)
    e = M.orientation_errors(np.array([[0, 0, 0, 1.0]]), q, window_axis=0)
    np.testing.assert_allclose([e["alpha"][0], e["zeta"][0]], [0.2, 0.2])


# ------------------------------------------------------------------------------ rates & workspace


def test_survival() -> None:
    h = np.array([0.30, 0.27, 0.26, 0.25, np.nan])
    np.testing.assert_array_equal(M.survival_mask(h), [True, True, False, False, False])
    assert M.survival_rate(h) == pytest.approx(40.0)
    per_step = np.array([[0.3, 0.3, 0.3], [0.3, 0.2, 0.27], [0.31, 0.3, 0.4]])  # (T, N)
    assert M.survival_rate(per_step, window_axis=0) == pytest.approx(100.0 * 2 / 3)
    assert M.survival_rate(np.full(10, 0.35)) == 100.0
    assert math.isnan(M.survival_rate(np.array([])))


def test_success_and_solvability() -> None:
    d = np.array([0.01, 0.03, 0.031, 0.0])
    th = np.array([0.01, PI / 36, 0.0, 0.1])
    np.testing.assert_array_equal(M.success_mask(d, th), [True, True, False, False])
    assert M.solvability(d, th) == pytest.approx(50.0)
    assert M.solvability(d, th, np.array([True, False, False, False])) == pytest.approx(25.0)


def _box_corners(sx: float, sy: float, sz: float) -> np.ndarray:
    """The 8 corners of an axis-aligned box [0, sx] x [0, sy] x [0, sz]."""
    return np.array([[x, y, z] for x in (0, sx) for y in (0, sy) for z in (0, sz)], dtype=float)


def test_convex_hull_volume() -> None:
    rng = np.random.default_rng(0)
    cube = np.vstack([_box_corners(1, 1, 1), rng.uniform(0, 1, (200, 3))])
    assert M.convex_hull_volume(cube) == pytest.approx(1.0)
    box = np.vstack([_box_corners(2, 3, 4), rng.uniform(0, 1, (50, 3)) * [2, 3, 4]])
    assert M.convex_hull_volume(box[rng.permutation(len(box))]) == pytest.approx(24.0)
    # regular tetrahedron-ish: unit simplex has volume 1/6
    simplex = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    assert M.convex_hull_volume(simplex) == pytest.approx(1 / 6)
    # degenerate sets
    assert M.convex_hull_volume(np.zeros((0, 3))) == 0.0
    assert M.convex_hull_volume(_box_corners(1, 1, 1)[:3]) == 0.0
    coplanar = np.c_[rng.uniform(0, 1, (100, 2)), np.full(100, 0.3)]
    assert M.convex_hull_volume(coplanar) == 0.0
    tilted = coplanar @ Rotation.from_euler("xyz", [0.3, -0.4, 1.0]).as_matrix().T
    assert M.convex_hull_volume(tilted) == 0.0
    collinear = np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0])
    assert M.convex_hull_volume(collinear) == 0.0
    assert M.convex_hull_volume(np.ones((10, 3))) == 0.0


def test_workspace_volume_uses_successful_collision_free_targets() -> None:
    rng = np.random.default_rng(5)
    cube = _box_corners(0.2, 0.2, 0.2) + [0.3, -0.1, -0.1]  # 0.008 m^3, in front of the base
    inner = rng.uniform(0, 0.2, (40, 3)) + [0.3, -0.1, -0.1]
    far = np.array([[0.7, 0.4, 0.4], [0.2, -0.5, 0.5], [0.6, 0.0, -0.5]])  # outside the cube
    xyz = np.vstack([cube, inner, far, far])
    lpy = _xyz_to_lpy(xyz)
    n_ok = len(cube) + len(inner)
    d = np.zeros(len(xyz))
    th = np.zeros(len(xyz))
    coll = np.zeros(len(xyz), dtype=bool)
    d[n_ok : n_ok + 3] = 0.05  # far points #1: not reached (distance)
    coll[n_ok + 3 :] = True  # far points #2: reached but self-collided
    assert M.workspace_volume(lpy, d, th, coll) == pytest.approx(0.008)
    assert M.workspace_volume(lpy, d, th, None) > 0.008  # collided far points now count
    th[:] = 0.1  # nothing within pi/36
    assert M.workspace_volume(lpy, d, th, coll) == 0.0


def test_aggregate_seeds() -> None:
    assert M.mean_std([1.0, 2.0, 3.0]) == pytest.approx((2.0, math.sqrt(2 / 3)))
    assert M.mean_std([1.0, 2.0, 3.0], ddof=1) == pytest.approx((2.0, 1.0))
    agg = M.aggregate_seeds([{"D": 0.1, "survival": 90.0}, {"D": 0.3, "survival": 100.0}])
    assert agg["D"] == pytest.approx((0.2, 0.1)) and agg["survival"] == pytest.approx((95.0, 5.0))
    with pytest.raises(ValueError):
        M.aggregate_seeds([{"D": 0.1}, {"l": 0.1}])
    with pytest.raises(ValueError):
        M.aggregate_seeds([])


def test_solvability_at_mean_error_thresholds() -> None:
    """The paper's "same error threshold" reading: by default a run is judged at its own mean D and zeta (the means
    leave the self-collided sample out, as the tables do); explicit thresholds (a baseline's IK thresholds) replace
    them; zeta, not theta, is the orientation criterion; the hull uses the same samples."""
    n = 6
    errs = {k: np.zeros(n) for k in ("vx", "vy", "wz", "l", "p", "y", "alpha", "beta", "gamma")}
    errs["D"] = np.array([0.01, 0.05, 0.2, 0.02, 0.1, 0.3])
    errs["theta"] = np.array([0.01, 0.5, 0.5, 0.02, 0.1, 0.1])
    errs["zeta"] = np.array([0.2, 0.6, 1.5, 0.1, 0.5, 0.9])
    coll = np.array([False, False, False, True, False, False])
    tl = np.array([[0.5, 0.0, 0.0], [0.5, 0.5, 0.0], [0.6, 0.0, 0.7], [0.4, 0.2, 0.2], [0.7, -0.4, 0.3],
                   [0.3, 0.1, -0.5]])
    s = M.summarize_errors(errs, tl, coll)
    # own means over the 5 uncollided samples: D 0.66 / 5 = 0.132 m, zeta 3.7 / 5 = 0.74 rad
    assert (s["thr_D"], s["thr_zeta"]) == pytest.approx((0.132, 0.74))
    # within both: samples 0, 1, 4 (sample 3 is within but collided; 2 and 5 exceed) -> 3 / 6
    assert s["solvability_at_thr"] == pytest.approx(50.0)
    assert s["solvability"] == pytest.approx(100.0 / 6)  # strict 3 cm / 5 deg: sample 0 only
    assert s["workspace_at_thr"] == 0.0  # 3 points span no volume
    t = M.summarize_errors(errs, tl, coll, pose_thresholds=(0.25, 1.6))  # adds sample 2 -> 4 points, a tetrahedron
    assert (t["thr_D"], t["thr_zeta"]) == (0.25, 1.6) and t["solvability_at_thr"] == pytest.approx(400.0 / 6)
    xyz = M.lpy_to_xyz(tl[[0, 1, 2, 4]])
    ref = abs(np.linalg.det(np.stack([xyz[1] - xyz[0], xyz[2] - xyz[0], xyz[3] - xyz[0]]))) / 6.0
    assert t["workspace_at_thr"] == pytest.approx(ref)
    # theta would admit sample 5 (theta 0.1) under (0.3, 0.2); zeta 0.9 keeps it out
    u = M.summarize_errors(errs, tl, coll, pose_thresholds=(0.3, 0.2))
    assert u["solvability_at_thr"] == pytest.approx(100.0 / 6)  # only sample 0 (zeta 0.2)


def test_summarize_metrics() -> None:
    n = 6
    tv = np.zeros((n, 3))
    av = np.tile([0.1, -0.2, 0.3], (n, 1))
    tl = np.tile([0.5, 0.0, 0.0], (n, 1))
    al = tl.copy()
    al[:, 0] += 0.01  # D = 0.01 everywhere
    tq = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    aq = np.tile(_quat_z(0.02), (n, 1))
    coll = np.array([False] * 5 + [True])
    aq[5] = _quat_x(1.0)  # collided sample has a big error; excluded from the error means
    out = M.summarize_metrics(tv, av, tl, al, tq, aq, coll, min_base_height=np.array([0.3] * 5 + [0.1]))
    assert (out["vx"], out["vy"], out["wz"]) == pytest.approx((0.1, 0.2, 0.3))
    assert out["D"] == pytest.approx(0.01) and out["l"] == pytest.approx(0.01)
    assert out["alpha"] == pytest.approx(0.02) and out["zeta"] == pytest.approx(0.02)
    assert out["success"] == pytest.approx(100.0 * 5 / 6)
    assert out["solvability"] == pytest.approx(100.0 * 5 / 6)
    assert out["survival"] == pytest.approx(100.0 * 5 / 6)
    assert out["workspace"] == 0.0  # all targets at the same point
    assert out["n"] == n
    # same data with a (T, N, .) window of identical steps gives the same numbers
    win = M.summarize_metrics(tv, np.stack([av] * 3), tl, np.stack([al] * 3), tq, np.stack([aq] * 3), coll,
                              window_axis=0)
    for k in ("vx", "D", "alpha", "zeta", "success"):
        assert win[k] == pytest.approx(out[k])


# ---------------------------------------------------------------------------- paper data & report


def test_paper_results_data() -> None:
    assert P.ABLATION["still"]["zeta"]["RoboDuet"] == (47.14, 0.00)
    assert P.ABLATION["move"]["vx"]["RoboDuet"] == (9.7, 0.00)
    assert P.ABLATION["still"]["survival"]["Unified"] == (87.35, 0.78)
    for mode in P.MODES:
        assert set(P.ABLATION[mode]) == {r.key for r in P.ABLATION_ROWS}
        for key in P.ABLATION[mode]:
            assert set(P.ABLATION[mode][key]) == set(P.VARIANTS)
    # the two tables agree for Go1 / RoboDuet once scaled
    for mode in P.MODES:
        for key in ("workspace", "survival"):
            si = P.paper_ablation_si(mode, "RoboDuet", key)[0]
            assert si == pytest.approx(P.paper_transfer("Go1", key, mode))
    assert P.paper_ablation_si("still", "RoboDuet", "D")[0] == pytest.approx(0.1108)
    assert P.ablation_row("survival").scale == 1.0 and P.ablation_row("D").scale == 1e-2


def test_ablation_markdown_contains_paper_and_scaled_ours() -> None:
    ours = {"D": (0.1234, 0.0011), "zeta": 0.4321, "survival": 97.5, "workspace": {"mean": 0.8, "std": 0.01}}
    md = R.ablation_table_markdown(ours, "RoboDuet", "still")
    for s in ("47.14±0.00", "11.08±0.00", "98.20±0.01", "85.79±0.02", "51.36±0.46", "Two-Stage"):
        assert s in md
    assert "12.34±0.11" in md and "43.21" in md and "97.50" in md and "80.00±1.00" in md
    assert "47.53" not in md  # move column not requested
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + len(P.ABLATION_ROWS)
    assert len({ln.count("|") for ln in lines}) == 1  # rectangular table
    both = R.ablation_table_markdown({"still": ours, "move": {"D": 0.1}}, "Cooperative", ("still", "move"))
    assert "47.53±0.00" in both and "10.00" in both and "9.70±0.00" in both
    with pytest.raises(ValueError):
        R.ablation_table_markdown(ours, "RoboDuet", "walk")


def test_transfer_markdown() -> None:
    md = R.transfer_table_markdown({"Go2": {"still": {"workspace": 0.81234, "survival": (95.0, 1.0)}}})
    for s in ("0.8579", "0.8705", "0.8552", "0.8121", "98.20", "93.21", "97.07", "0.8123", "95.00±1.00"):
        assert s in md
    assert "–" in md  # missing ours entries
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + 3


def test_write_json_atomic(tmp_path) -> None:
    path = tmp_path / "sub" / "result.json"
    payload = {"a": np.float32(1.5), "b": np.arange(3), "c": (1, 2), "d": float("nan"), "e": np.bool_(True)}
    assert R.write_json(path, payload) == path
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [0, 1, 2], "c": [1, 2], "d": None, "e": True}
    R.write_json(path, {"x": 1})
    assert json.loads(path.read_text()) == {"x": 1}
    assert os.listdir(path.parent) == ["result.json"]  # no temp files left behind
    with pytest.raises(TypeError):
        R.write_json(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"x": 1}  # failed write leaves the old file intact
    assert os.listdir(path.parent) == ["result.json"]
