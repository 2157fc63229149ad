"""Newton model building: replicated worlds stand under PD on Warp's CPU device (graph-captured)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp

from duetwarp.tables.robot_spec import ROBOT_NAMES, get_robot
from duetwarp.simulation.physics import DeviceUnavailableError, DuetSim, resolve_device


def _standing_height_band(spec) -> tuple[float, float]:
    """Trunk-height band from the leg kinematics at the default pose (independent of the simulator).

    Upper: the trunk cannot stand higher than with the legs at their default angles plus the foot
    radius (PD sag only lowers it). Lower: the knee (thigh end) must stay above the ground, i.e. the
    trunk at least at thigh_length * cos(thigh angle + allowed sag) above the ground.
    """
    q = np.asarray(spec.default_leg_q).reshape(4, 3)
    lt, lc, r = spec.thigh_length, spec.calf_length, spec.foot_radius
    heights = lt * np.cos(q[:, 1]) + lc * np.cos(q[:, 1] + q[:, 2]) + r
    upper = float(heights.max()) + 0.01
    lower = float(lt * math.cos(1.2)) + 0.10  # knee above ground with 0.4 rad extra thigh flexion + body clearance
    return lower, upper


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_robots_stand_under_pd(name: str) -> None:
    """8 worlds hold the default pose for 2 s: finite, height in band, feet on the ground, arm holds its pose."""
    spec = get_robot(name)
    n = 8
    sim = DuetSim(spec, n, device="cpu")
    graph = sim.capture()
    lay = sim.layout
    steps = int(round(2.0 / (sim.cfg.dt * sim.cfg.decimation))) - 2  # capture ran 2 policy steps
    lower, upper = _standing_height_band(spec)
    heights = []
    for _ in range(steps):
        wp.capture_launch(graph)
        heights.append(sim.state_0.joint_q.numpy().reshape(n, -1)[:, 2].copy())
    q = sim.state_0.joint_q.numpy().reshape(n, -1)
    qd = sim.state_0.joint_qd.numpy().reshape(n, -1)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
    heights = np.asarray(heights)
    assert heights[-1].min() > lower, (heights[-1], lower)
    assert heights.max() < upper, (heights.max(), upper)
    # settled: base nearly at rest after 2 s
    assert np.abs(qd[:, :6]).max() < 0.05
    # identical worlds evolve identically (no cross-world coupling)
    assert np.allclose(q, q[:1], atol=1e-5)
    # feet touch the ground: foot sphere bottoms within 5 mm of z = 0
    body_q = sim.state_0.body_q.numpy().reshape(n, lay.body_count, 7)
    for f in range(4):
        X = body_q[:, lay.foot_body[f]]
        p, quat = X[:, :3], X[:, 3:]
        # rotate the foot offset by the calf quaternion (xyzw)
        v = lay.foot_offset[f]
        xyz, w = quat[:, :3], quat[:, 3:4]
        t = 2.0 * np.cross(xyz, v)
        centre = p + v + w * t + np.cross(xyz, t)
        bottom = centre[:, 2] - lay.foot_radius[f]
        assert np.all(np.abs(bottom) < 0.005), (f, bottom)
    # the arm holds its default pose under PD (gravity sag below 0.1 rad per joint)
    arm_q = q[:, lay.arm_coord]
    assert np.abs(arm_q - np.asarray(spec.default_arm_q)).max() < 0.1
    assert sim.overflow_count() == 0


def test_layout_is_derived_from_names() -> None:
    """Indices come from labels: leg/arm coordinates are distinct, after the 7 free-joint coordinates."""
    spec = get_robot("go1_arx5")
    sim = DuetSim(spec, 2, device="cpu")
    lay = sim.layout
    idx = np.concatenate([lay.leg_coord, lay.arm_coord, lay.gripper_coord])
    assert len(set(idx.tolist())) == 20 and idx.min() >= 7 and idx.max() < lay.coord_count
    assert lay.body_names[lay.base_body] == spec.base_body
    assert lay.body_names[lay.ee_body] == spec.ee_body
    assert [lay.body_names[b] for b in lay.foot_body] == list(spec.foot_body_names)
    # gains reached the model
    ke = sim.model.joint_target_ke.numpy().reshape(2, -1)
    assert np.allclose(ke[0, lay.leg_dof], spec.leg_kp)
    assert np.allclose(ke[1, lay.arm_dof], spec.arm_kp)


def test_cuda_request_without_gpu_fails_clearly() -> None:
    """Asking for CUDA on a CPU-only machine raises one clear error."""
    if wp.get_cuda_device_count() > 0:
        pytest.skip("machine has a CUDA device")
    with pytest.raises(DeviceUnavailableError, match="no CUDA device"):
        resolve_device("cuda")


def test_the_linesearch_cap_is_said_once_in_words(capsys) -> None:
    """MJWarp's per-kernel print of the line-search cap is switched off at build time; a world flagged in the
    overflow observable is reported once per process, in one line naming the cap and the world count."""
    import numpy as np
    from mujoco_warp import OverflowType

    import duetwarp.simulation.physics as P
    from duetwarp.tables.robot_spec import get_robot

    sim = DuetSim(get_robot("go1_arx5"), 3, device="cpu")
    bit = int(OverflowType.LS_ITERATIONS)
    assert int(sim.solver.mjw_model.opt.warn_overflow) & bit == 0
    assert int(sim.solver.mjw_model.opt.warn_overflow) & int(OverflowType.NEFC)  # the other warnings stay on
    P._LINESEARCH_CAP_TOLD = False
    assert sim.linesearch_cap_worlds() == 0 and not sim.report_linesearch_cap("start")
    sim.overflow_obs.overflow.assign(np.array([bit, 0, bit | int(OverflowType.NEFC)], np.int32))
    assert sim.linesearch_cap_worlds() == 2
    assert sim.report_linesearch_cap("iteration 50") and not sim.report_linesearch_cap("iteration 100")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "20-iteration cap in 2 of 3 worlds (iteration 50)" in err[0]
    P._LINESEARCH_CAP_TOLD = False
