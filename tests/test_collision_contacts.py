"""The `collision` reward term: zero for a robot standing on its feet at any training friction, and it
counts the trunk/leg/arm shapes of a robot lying on the ground (lab/analysis/contact_histogram.py measures
the per-shape histogram; docs/CONVENTIONS.md, "Friction cone")."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.tables.rewards import TERM_NAMES
from duetwarp.simulation.env_config import SimConfig

COLLISION = TERM_NAMES.index("collision")


def _nominal_env(mu: float, n: int = 2, **kw) -> DuetEnv:
    """Identical worlds at the default pose (no reset noise), every pair friction mu, zero velocity commands."""
    cfg = EnvConfig().replace(seed=0, randomize=False, init_joint_scale=(1.0, 1.0), init_base_vel=0.0,
                    motor_offset_range=(0.0, 0.0), sim=SimConfig(ground_friction=mu), **kw)
    env = DuetEnv("go1_arx5", n, device="cpu", cfg=cfg, stage=1)
    env.set_commands(velocity=np.zeros((n, 3)))
    return env


@pytest.mark.parametrize("mu", [2.0])
def test_standing_robot_has_no_penalized_contacts(mu: float) -> None:
    """Zero actions (PD standing), friction at the top of the training range: the feet carry the robot,
    sink at most a few mm, and no calf/trunk/arm shape touches anything (collision term 0 on every step).

    With the pyramidal cone MuJoCo softens the normal direction by 2 mu^2 (1 + mu^2) / impratio: at mu = 2
    the foot spheres sank 14-20 mm and the calf capsules carried load (1.9 penalized shapes per step)."""
    env = _nominal_env(mu)
    coll, sink = [], []
    radius = env.sim.layout.foot_radius
    for t in range(150):
        env.step()
        if t >= 50:  # settled
            coll.append(env.term_values.numpy()[:, COLLISION].copy())
            sink.append(radius[None, :] - env.foot_pos.numpy().reshape(env.num_envs, 4, 3)[:, :, 2])
    coll, sink = np.asarray(coll), np.asarray(sink)
    assert np.all(env.foot_contact.numpy() == 1)
    assert coll.max() == 0.0, f"{coll.mean():.2f} penalized contacts per step on a standing robot at mu={mu}"
    assert sink.max() < 0.005, f"foot spheres sink {1e3 * sink.max():.1f} mm into the ground at mu={mu}"


def test_robot_lying_on_its_side_counts_contacts() -> None:
    """Trunk put on the ground on its side (termination off): hips/thighs/trunk/arm touch the ground and the
    term counts them (at least one shape per step), while a foot sphere alone would not count."""
    env = _nominal_env(1.0, terminal_height=-1.0)
    n, lay = env.num_envs, env.sim.layout
    q = env.sim.state_0.joint_q.numpy().reshape(n, lay.coord_count)
    qd = env.sim.state_0.joint_qd.numpy().reshape(n, lay.dof_count)
    s = np.sin(0.25 * np.pi)
    q[:, 0:7] = [0.0, 0.0, 0.15, s, 0.0, 0.0, s]  # 90 deg roll about x (xyzw), trunk centre 0.15 m up
    qd[:] = 0.0
    env.sim.state_0.joint_q.assign(q.reshape(-1))
    env.sim.state_0.joint_qd.assign(qd.reshape(-1))
    coll = []
    for t in range(60):
        env.step()
        if t >= 20:
            coll.append(env.term_values.numpy()[:, COLLISION].copy())
    coll = np.asarray(coll)
    assert np.abs(env.base_state.numpy()[:, 3]).min() > 1.0  # still on its side
    assert coll.min() >= 1.0, coll.min()
    assert int(env.dones.numpy().sum()) == 0
    wp.synchronize()


def test_contact_histogram_script_accounts_for_every_penalized_contact(tmp_path) -> None:
    """lab/analysis/contact_histogram.py on the old pyramidal cone: its per-contact ground/self sums add up to the
    sensor's total force, its penalized count equals the reward term on every env-step, and the shapes it
    blames are calf capsules against the ground (the 2026-12-16 finding)."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "lab" / "analysis" / "contact_histogram.py"
    spec = importlib.util.spec_from_file_location("contact_histogram", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "h.json"
    assert mod.main(["--num-envs", "8", "--steps", "40", "--cases", "stand_s1", "--cone", "pyramidal",
                     "--out", str(out)]) == 0
    (case,) = json.loads(out.read_text())["cases"]
    assert case["kernel_mismatch_env_steps"] == 0
    assert case["max_force_sum_error_N"] < 1e-2
    assert case["penalized_per_env_step"] == pytest.approx(case["reward_term_mean"], abs=1e-9)
    assert case["penalized_per_env_step"] > 0.1
    blamed = [s for s in case["shapes"] if s["penalized_fraction"] > 0]
    assert blamed and all(s["shape"].endswith("_calf_collision") for s in blamed)
    assert all(s["ground_fraction"] == s["penalized_fraction"] and s["self_fraction"] == 0.0 for s in blamed)
