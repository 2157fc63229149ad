"""Distributions of every random draw DuetEnv makes (CPU device, thousands of envs, no physics steps).

Each draw is tested against its documented law (uniform unless said otherwise): mean and variance within a
few standard errors, a Kolmogorov-Smirnov test, |correlation| between components that must be independent,
re-draw schedules, and seed dependence. The env is built without a captured graph; resets and command
resampling are run eagerly, exactly the kernels the captured step launches.

The command draws (velocity, stage-1 pitch/roll, EE target, hold time) failed these tests before the
sampler fix: every component came from one unit draw (correlation 1), and the EE target never changed on
hold expiry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import warp as wp
from scipy import stats
from scipy.spatial.transform import Rotation

from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.kernels import env_kernels as K

N = 2048
"""Envs of the module's env (samples per reset round)."""
ROUNDS = 4
"""Full resets sampled per test (N * ROUNDS samples per marginal)."""
Z = 5.0
"""Tolerance in standard errors."""


def assert_uniform(x: np.ndarray, lo: float, hi: float, name: str) -> None:
    """x ~ U(lo, hi): support, mean and variance within Z standard errors, KS p > 1e-4."""
    x = np.asarray(x, np.float64).ravel()
    n = x.size
    w = hi - lo
    assert x.min() >= lo - 1e-6 and x.max() <= hi + 1e-6, f"{name}: outside [{lo}, {hi}]"
    se_mean = w / math.sqrt(12.0 * n)
    assert abs(x.mean() - 0.5 * (lo + hi)) < Z * se_mean, f"{name}: mean {x.mean():.4f} vs {(lo + hi) / 2:.4f}"
    var, se_var = w * w / 12.0, w * w * math.sqrt(1.0 / 80.0 - 1.0 / 144.0) / math.sqrt(n)
    assert abs(x.var() - var) < Z * se_var, f"{name}: variance {x.var():.5f} vs {var:.5f}"
    p = stats.kstest((x - lo) / w, "uniform").pvalue
    assert p > 1e-4, f"{name}: KS p = {p:.2e}"


def assert_independent(cols: dict[str, np.ndarray]) -> None:
    """Pairwise |Pearson correlation| below Z / sqrt(n) for every pair of named sample columns."""
    names = list(cols)
    x = np.stack([np.asarray(cols[k], np.float64).ravel() for k in names])
    c = np.corrcoef(x)
    lim = Z / math.sqrt(x.shape[1])
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert abs(c[i, j]) < lim, f"corr({names[i]}, {names[j]}) = {c[i, j]:.3f} (limit {lim:.3f})"


@pytest.fixture(scope="module")
def env() -> DuetEnv:
    """Stage-2 env, N envs, eager (no captured graph)."""
    return DuetEnv("go1_arx5", N, device="cpu", stage=2, cfg=EnvConfig().replace(seed=11), capture=False)


def _rounds(env: DuetEnv, stage: int, read) -> list:
    """ROUNDS full resets in the given stage; read(env) after each."""
    env.set_stage(stage)
    out = []
    for _ in range(ROUNDS):
        env.reset_all()
        out.append(read(env))
    return out


def test_velocity_commands_uniform_independent_with_zero_share(env: DuetEnv) -> None:
    """vx, vy, wz ~ U(range) independently; a zero_command_share of resamples is exactly zero."""
    c = np.concatenate(_rounds(env, 2, lambda e: e.commands.numpy()[:, :3].copy()))
    zero = np.all(c == 0.0, axis=1)
    share, n = env.cfg.commands.zero_command_share, len(c)
    assert abs(zero.mean() - share) < Z * math.sqrt(share * (1 - share) / n), f"zero share {zero.mean():.4f}"
    nz = c[~zero]
    r = env.cfg.commands.ranges
    for k, (name, rng) in enumerate((("vx", r.vx), ("vy", r.vy), ("wz", r.wz))):
        assert_uniform(nz[:, k], *rng, name)
    assert_independent({"vx": nz[:, 0], "vy": nz[:, 1], "wz": nz[:, 2]})


def test_stage1_pitch_roll_uniform_and_independent_of_velocity(env: DuetEnv) -> None:
    """Stage 1 draws the body pitch/roll commands in their ranges, independent of each other and of vx."""
    c = np.concatenate(_rounds(env, 1, lambda e: e.commands.numpy().copy()))
    r = env.cfg.commands.ranges
    assert_uniform(c[:, 3], *r.pitch, "pitch")
    assert_uniform(c[:, 4], *r.roll, "roll")
    nz = ~np.all(c[:, :3] == 0.0, axis=1)
    assert_independent({"pitch": c[nz, 3], "roll": c[nz, 4], "vx": c[nz, 0], "wz": c[nz, 2]})


def test_ee_targets_uniform_independent_and_consistent(env: DuetEnv) -> None:
    """l, p, y and the Z-Y-X Euler roll/pitch/yaw are six independent uniforms; the 6D target is R's
    first two columns (scipy reference)."""
    rows = _rounds(env, 2, lambda e: (e.ee_target.numpy().copy(), e.ee_target_rpy.numpy().copy(),
                                      e.ee_target_6d.numpy().copy(), e.commands.numpy()[:, 0].copy()))
    lpy = np.concatenate([a[:, :3] for a, _, _, _ in rows])
    rpy = np.concatenate([b for _, b, _, _ in rows])
    r6 = np.concatenate([c for _, _, c, _ in rows])
    vx = np.concatenate([d for _, _, _, d in rows])
    r = env.cfg.commands.ranges
    cols = {"l": lpy[:, 0], "p": lpy[:, 1], "y": lpy[:, 2], "roll": rpy[:, 0], "pitch": rpy[:, 1], "yaw": rpy[:, 2]}
    for (name, x), rng in zip(cols.items(), (r.l, r.p, r.y, r.alpha, r.beta, r.gamma)):
        assert_uniform(x, *rng, name)
    assert_independent({**cols, "vx": vx})
    R = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()  # intrinsic yaw-pitch-roll = Z-Y-X
    np.testing.assert_allclose(r6[:, :3], R[:, :, 0], atol=2e-5)
    np.testing.assert_allclose(r6[:, 3:], R[:, :, 1], atol=2e-5)


def test_ee_hold_time_uniform_integer_steps(env: DuetEnv) -> None:
    """The hold drawn at reset is int(U(lo, hi) / dt) policy steps: uniform on the integers in between, and
    independent of the target it holds."""
    rows = _rounds(env, 2, lambda e: (e.ee_timer.numpy().copy(), e.ee_target.numpy()[:, 0].copy()))
    h = np.concatenate([a for a, _ in rows])
    assert_independent({"hold": h, "l": np.concatenate([b for _, b in rows])})
    lo, hi = (round(s / env.dt) for s in env.cfg.commands.ee_resample_s)
    assert h.min() >= lo and h.max() <= hi - 1
    counts = np.bincount(h - lo, minlength=hi - lo)
    assert stats.chisquare(counts).pvalue > 1e-4
    assert abs(h.mean() - (lo + hi - 1) / 2) < Z * (hi - lo) / math.sqrt(12 * len(h))


def _step_commands(env: DuetEnv, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Run only the command kernel for `steps` policy steps (no resets); returns targets (steps, N, 6) and
    velocity commands (steps, N, 3)."""
    env.reset_env.zero_()
    tg, vc = [], []
    for _ in range(steps):
        wp.launch(K.command_kernel, dim=env.num_envs,
                  inputs=[env.command_params, env.stage_arr, env.reset_env, env.freeze_commands],
                  outputs=[env.vel_timer, env.ee_timer, env.ee_hold, env.rng, env.commands, env.ee_target,
                           env.ee_target_6d, env.ee_target_rpy])
        tg.append(env.ee_target.numpy().copy())
        vc.append(env.commands.numpy()[:, :3].copy())
    return np.stack(tg), np.stack(vc)


def test_redraw_schedule_over_one_episode(env: DuetEnv) -> None:
    """Over one 20 s episode the EE target is re-drawn about 20 s / 2.5 s times (renewal count of the hold law,
    computed independently by numpy), each re-draw is a new independent target, and the velocity command is
    re-drawn exactly every vel_resample_s."""
    env.set_stage(2)
    env.reset_all()
    steps = env.max_episode_steps
    first = env.ee_target.numpy().copy()
    first_v = env.commands.numpy()[:, :3].copy()
    tg, vc = _step_commands(env, steps)
    changes = np.any(np.diff(np.concatenate([first[None], tg]), axis=0) != 0.0, axis=2)  # (steps, N)
    per_env = changes.sum(0)
    # reference: renewal process of holds int(U(lo, hi)) steps, first hold drawn at reset
    lo, hi = (s / env.dt for s in env.cfg.commands.ee_resample_s)
    g = np.random.default_rng(0)
    holds = np.floor(g.uniform(lo, hi, size=(200_000, 20))).astype(int)
    ref = (np.cumsum(holds, axis=1) <= steps).sum(1)
    se = math.sqrt(ref.var() / N + ref.var() / len(ref))
    assert abs(per_env.mean() - ref.mean()) < Z * se, f"re-draws/episode {per_env.mean():.3f} vs {ref.mean():.3f}"
    assert 7.0 < per_env.mean() < 8.5  # ~ 20 s / 2.5 s
    # a re-drawn target is independent of the one it replaces
    t_idx, e_idx = np.nonzero(changes)
    before = np.where(t_idx[:, None] > 0, tg[np.maximum(t_idx - 1, 0), e_idx], first[e_idx])
    after = tg[t_idx, e_idx]
    assert_independent({"l_before": before[:, 0], "l_after": after[:, 0], "p_after": after[:, 1]})
    assert_uniform(after[:, 0], *env.cfg.commands.ranges.l, "re-drawn l")
    hold = env.ee_hold.numpy()  # the current target's hold time, as drawn [policy steps]
    assert hold.min() >= int(lo) and hold.max() < hi and (env.ee_timer.numpy() <= hold).all()
    # velocity: re-drawn every vel_period steps after the reset (step 0), at the same steps in every env
    vchg = np.any(np.diff(np.concatenate([first_v[None], vc]), axis=0) != 0.0, axis=2)  # (steps, N)
    period = env.command_params.vel_period
    redraw_steps = np.nonzero(vchg.any(1))[0] + 1  # 1-based policy step of each change
    assert np.array_equal(redraw_steps, np.arange(period, steps + 1, period)), redraw_steps
    assert vchg[redraw_steps - 1].mean() > 0.8  # nearly every env changes (zero-to-zero re-draws do not)


def test_reset_state_distributions(env: DuetEnv) -> None:
    """Reset: yaw ~ U(-pi, pi), base velocity components ~ U(+-init_base_vel) independently, leg joints
    default * U(init_joint_scale) (joints whose range stays inside the limits), motor offsets ~ U(range)."""
    lay, cfg = env.sim.layout, env.cfg

    def read(e: DuetEnv):
        q = e.sim.state_0.joint_q.numpy().reshape(N, lay.coord_count).copy()
        qd = e.sim.state_0.joint_qd.numpy().reshape(N, lay.dof_count).copy()
        return q, qd, e.motor_offset.numpy().copy()

    rows = _rounds(env, 2, read)
    q = np.concatenate([a for a, _, _ in rows])
    qd = np.concatenate([b for _, b, _ in rows])
    off = np.concatenate([c for _, _, c in rows])
    yaw = Rotation.from_quat(q[:, 3:7]).as_euler("ZYX")[:, 0]
    assert_uniform(yaw, -math.pi, math.pi, "yaw")
    v = cfg.resets.init_base_vel
    vel = {f"qd{k}": qd[:, k] for k in range(6)}
    for name, x in vel.items():
        assert_uniform(x, -v, v, name)
    assert_independent({**vel, "yaw": yaw})
    d = np.asarray(env.spec.default_leg_q)
    lo_lim, hi_lim = np.asarray(env.spec.leg_q_lower), np.asarray(env.spec.leg_q_upper)
    s_lo, s_hi = cfg.resets.init_joint_scale
    tested = 0
    leg = q[:, lay.leg_coord]
    for j in range(K.LEG_JOINT_COUNT):
        a, b = sorted((d[j] * s_lo, d[j] * s_hi))
        if abs(d[j]) > 1e-3 and a >= lo_lim[j] and b <= hi_lim[j]:
            assert_uniform(leg[:, j] / d[j], s_lo, s_hi, f"leg joint {j} scale")
            tested += 1
    assert tested >= 8
    assert_independent({f"leg{j}": leg[:, j] for j in (1, 2, 4, 5)})
    for j in range(K.LEG_JOINT_COUNT):
        assert_uniform(off[:, j], *cfg.resets.motor_offset_range, f"motor offset {j}")
    assert_independent({f"off{j}": off[:, j] for j in range(0, K.LEG_JOINT_COUNT, 3)})


def test_per_world_domain_randomization(env: DuetEnv) -> None:
    """Friction, added trunk mass and motor strength per world: uniform in their ranges, mutually independent."""
    cfg = env.cfg
    mu, dm, ks = env.friction.numpy(), env.added_mass.numpy(), env.motor_strength.numpy()
    assert_uniform(mu, *cfg.randomization.friction_range, "friction")
    assert_uniform(dm, *cfg.randomization.added_mass_range, "added mass")
    assert_uniform(ks, *cfg.randomization.motor_strength_range, "motor strength")
    assert_independent({"friction": mu, "added_mass": dm, "motor_strength": ks})


def test_push_direction_and_magnitude() -> None:
    """random_push_kernel: horizontal force of magnitude U(f_lo, f_hi) in a uniform direction, independent."""
    n, period = 20_000, 100
    g = np.random.default_rng(3)
    rng = wp.array(DuetEnv._seed_states(g.integers(0, 2**31 - 1, size=n)), dtype=wp.uint32, device="cpu")
    step = wp.array(np.full(n, period, np.int32), device="cpu")
    force = wp.zeros((n, 3), dtype=wp.float32, device="cpu")
    steps = wp.zeros(n, dtype=wp.int32, device="cpu")
    wp.launch(K.random_push_kernel, dim=n, inputs=[period, 7, 10.0, 20.0, step, rng, force, steps], device="cpu")
    f = force.numpy()
    assert np.all(f[:, 2] == 0.0) and np.all(steps.numpy() == 7)
    mag = np.hypot(f[:, 0], f[:, 1])
    ang = np.arctan2(f[:, 1], f[:, 0])
    assert_uniform(mag, 10.0, 20.0, "push magnitude")
    assert_uniform(ang, -math.pi, math.pi, "push direction")
    assert_independent({"mag": mag, "cos": np.cos(ang), "sin": np.sin(ang)})


def test_seeds_and_envs_draw_differently(env: DuetEnv) -> None:
    """Every env draws its own targets; another env seed gives other draws; the same seed the same draws."""
    env.set_stage(2)
    env.reset_all()
    a = env.ee_target.numpy()[:, 0].copy()
    assert len(np.unique(a)) > 0.99 * N
    n = 64
    e1 = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig().replace(seed=21), capture=False)
    e2 = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig().replace(seed=22), capture=False)
    e3 = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig().replace(seed=21), capture=False)
    t1, t2, t3 = (e.ee_target.numpy() for e in (e1, e2, e3))
    assert np.array_equal(t1, t3)
    assert np.mean(np.all(t1 != t2, axis=1)) > 0.95
