"""lab/analysis/arm_command_gap.py: its forward kinematics against the simulator's EE pose, its commanded arm targets
against the env's own target buffers, and its window alignment against the evaluation's own errors."""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from cli_harness import REPO, script
from duetwarp.kernels.env_structs import JOINT_COUNT, LEG_JOINT_COUNT
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.tables.obs_layout import BASE_COL, EE_LPY, EE_ROT6D

GAP = script("arm_command_gap", REPO / "lab" / "analysis")
ARM = slice(LEG_JOINT_COUNT, LEG_JOINT_COUNT + 6)


def _xyz(lpy: torch.Tensor) -> torch.Tensor:
    """Spherical (l, p, y) (n, 3) -> Cartesian (n, 3)."""
    l, p, y = lpy.unbind(-1)
    return torch.stack([l * p.cos() * y.cos(), l * p.cos() * y.sin(), l * p.sin()], -1)


def test_fk_at_the_actual_joint_angles_is_the_simulated_ee_pose() -> None:
    """On a randomized robot after random leg and arm actions (tilted, bobbing trunk; arm all over its range), FK
    of the simulator's arm joint angles from the simulator's trunk pose gives the env's EE point (yaw frame) and
    rotation to 1e-4 m / 1e-4, in every env, and its ee_state row scores the same errors as the env's."""
    env = DuetEnv("go1_arx5", 8, device="cpu", stage=2, cfg=EnvConfig().replace(seed=5, randomize=True))
    v = env.torch()
    g = torch.Generator().manual_seed(1)
    fk = GAP.ArmFK("go1_arx5", env.cfg.commands.ee_frame_height)
    for _ in range(25):
        v.leg_actions.copy_(0.3 * torch.randn(8, 12, generator=g))
        v.arm_actions.copy_(3.0 * torch.randn(8, 8, generator=g))
        env.step()
    base = torch.as_tensor(env.base_state.numpy(), dtype=torch.float64)
    q = torch.as_tensor(env.jq.numpy().reshape(8, JOINT_COUNT)[:, ARM], dtype=torch.float64)
    ee = torch.as_tensor(env.ee_state.numpy(), dtype=torch.float64)
    roll, pitch, z = base[:, BASE_COL["roll"]], base[:, BASE_COL["pitch"]], base[:, BASE_COL["z"]]
    assert base[:, BASE_COL["pitch"]].abs().max() > 0.02 and ee[:, EE_ROT6D].std(0).min() > 0.05  # poses differ
    point, R = fk.pose(q, roll, pitch, z)
    torch.testing.assert_close(point, _xyz(ee[:, EE_LPY]), atol=1e-4, rtol=0)
    torch.testing.assert_close(torch.cat([R[:, :, 0], R[:, :, 1]], 1), ee[:, EE_ROT6D], atol=1e-4, rtol=0)
    row = fk.ee_state(q, roll, pitch, z)
    torch.testing.assert_close(row[:, EE_LPY], ee[:, EE_LPY], atol=1e-4, rtol=0)
    # a wrong joint angle moves the pose well beyond the tolerance (the comparison can fail)
    bent = q.clone()
    bent[:, 3] += 0.05
    assert (fk.pose(bent, roll, pitch, z)[1] - R).abs().amax() > 1e-2


def test_commanded_targets_equal_the_envs_target_buffers() -> None:
    """After one step with known arm actions -- some beyond +-clip_actions, some whose target lies beyond a joint
    limit -- commanded_arm_targets gives the env's arm_target buffer and Newton's joint_target_q at the arm's
    coordinates, and flags exactly the joints whose raw target is beyond a limit."""
    n = 4
    env = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0))
    v = env.torch()
    a = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, -0.2],
                      [1.0, -5.0, 2.0, 0.5, -0.5, 1.5, 0.0, 0.0],  # j2: 0.8 - 1.25 < 0 (lower limit 0)
                      [15.0, 12.0, -20.0, 7.0, -7.0, 3.0, 0.0, 0.0],  # beyond +-10: clipped first
                      [-11.0, 4.0, 9.0, -6.9, 6.9, -1.0, 0.0, 0.0]])
    v.arm_actions.copy_(a)
    v.leg_actions.zero_()
    env.step()
    acfg = env.cfg.actions
    lo, hi = GAP.env_arm_limits(env)
    raw, tgt = GAP.commanded_arm_targets(a, env.spec.default_arm_q, acfg.arm_action_scale, acfg.clip_actions, lo, hi)
    buf = torch.as_tensor(env.arm_target.numpy(), dtype=torch.float64)
    torch.testing.assert_close(tgt, buf, atol=1e-6, rtol=0)
    coord = env.sim.layout.arm_coord
    jtq = env.sim.control.joint_target_q.numpy().reshape(n, -1)[:, coord]
    torch.testing.assert_close(tgt, torch.as_tensor(jtq, dtype=torch.float64), atol=1e-6, rtol=0)
    assert not torch.allclose(raw, tgt)  # some targets were clamped to a limit ...
    beyond = (raw < torch.as_tensor(lo)) | (raw > torch.as_tensor(hi))
    assert beyond[1, 1] and not beyond[0].any()
    assert torch.equal(beyond, raw != tgt)  # ... exactly those beyond one
    # the recorder's reading of that step uses the same numbers
    s = GAP.read_step(env, GAP.ArmFK("go1_arx5", env.cfg.commands.ee_frame_height))
    torch.testing.assert_close(s["target"], buf, atol=1e-6, rtol=0)
    torch.testing.assert_close(s["q"], torch.as_tensor(env.jq.numpy().reshape(n, JOINT_COUNT)[:, ARM],
                                                       dtype=torch.float64))
    assert wp.to_torch(env.arm_actions).shape == (n, 8)


def test_recorder_window_matches_the_evaluation(tmp_path) -> None:
    """A short protocol (0.2 s reach, 0.1 s window) of a fresh checkpoint through run(): the recorder's achieved
    errors equal evaluate()'s per-sample errors (the same window steps), FK(q) reproduces them, and the computed
    targets equal the env's buffer at every window step."""
    from duetwarp.config import TrainConfig
    from duetwarp.evaluation.protocol import EvalProtocol
    from duetwarp.learning.runner import Runner

    cfg = TrainConfig.from_settings(num_envs=4, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False,
                                    seed=0, stage1_iterations=0, stage2_iterations=1, variant="roboduet",
                                    randomize=False)
    ck = str(Runner(cfg, quiet=True).save(tmp_path / "fresh.pt"))
    proto = EvalProtocol(reach_s=0.2, measure_s=0.1, push_s=0.04)
    r = GAP.run(ck, samples=6, modes=("still",), device="cpu", num_envs=4, seed=0, proto=proto)
    z = r["per_sample"]["still"]
    assert z["ach_zeta"].shape == (6,) and z["gap_abs"].shape == (6, 6)
    c = GAP.checks(z)
    assert max(c[f"ach_vs_eval_{k}_max"] for k in GAP.ERROR_KEYS) < 1e-9, c
    assert c["fkq_point_diff_max_m"] < 1e-4 and c["fkq_angle_diff_max_rad"] < 1e-3, c
    np.testing.assert_allclose(z["fkq_zeta"], z["ach_zeta"], atol=1e-3)
    assert r["max_buffer_mismatch"] < 1e-6
    md = GAP.summarize(z)
    assert "ζ cmd" in md and "j6" in md
