"""Which robot shapes trip the `collision` reward term, and what they touch (ground or the robot itself).

Runs DuetEnv in a few cases and, after every env step, reads the same contact buffers the reward kernel
reads: `env.contacts` (the MuJoCo contacts of the last physics substep, exported by SolverMuJoCo: shape pair
per contact) and `env.observables.contact_f` (the force of each contact). Per sensed shape it accumulates
the force from the ground and the force from other robot shapes separately (same sign convention as
Newton's SensorContact: +f on shape0, -f on shape1), and checks that their sum equals
`env.contact_sensor.total_force`, the array the reward kernel thresholds. A shape is *penalized* on an
env-step when |total force| > RewardConfig.collision_force (0.1 N) and it is not a foot sphere, exactly as the kernel.

Cases (all with the training env config unless --no-randomize):
  stand_s1        stage 1, zero actions (PD standing at the default pose), zero velocity commands
  policy_s1_walk  stage 1, the checkpoint's loco policy, walking velocity commands (vx in --vx, held)
  policy_s1_train stage 1, the loco policy, the env's own command sampler (as in training)
  policy_s2_walk  stage 2, both policies, walking commands, the env's EE targets
The policy cases need --checkpoint. --cone / --impratio override SimConfig's contact settings
(`--cone pyramidal` reproduces the setting before 2026-12-16, under which the calf capsules touched the
ground on high-friction worlds; benchmarks/results/contact_histogram_cpu_2026-12-16.json).

    python lab/analysis/contact_histogram.py --device cpu --num-envs 32 --steps 300 \\
        --checkpoint /tmp/ckpt_out/go1_arx5_roboduet_short_h100.pt --out /tmp/contacts.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

EARLY_STEPS = 25
"""Env-steps after a reset counted as the reset transient (0.5 s: the drop from the spawn height)."""
MU_BINS = np.array([0.0, 0.75, 1.0, 1.25, 1.5, 1.75, 10.0])
"""Per-world friction coefficient bins of the by-friction table (training draws U(0.5, 2.0))."""


def shape_names(env) -> list[str]:
    """'<body>/<geom>' of each sensed local shape (order of env.sensed_local)."""
    model, lay = env.sim.model, env.sim.layout
    labels = list(model.shape_label)
    body = model.shape_body.numpy()
    out = []
    for s in env.sensed_local:
        b = int(body[s])
        out.append(f"{lay.body_names[b] if b >= 0 else 'world'}/{labels[s].rsplit('/', 1)[-1]}")
    return out


class ContactRecorder:
    """Accumulates per sensed shape: penalized env-steps, ground/self split, force sums, counterpart shapes."""

    def __init__(self, env) -> None:
        """Index tables of the env's model (robot shapes per world, the global ground shape)."""
        self.env = env
        lay, model = env.sim.layout, env.sim.model
        self.n, self.S = env.num_envs, len(env.sensed_local)
        self.names = shape_names(env)
        self.category = lay.shape_category[env.sensed_local]
        shape_world = model.shape_world.numpy()
        self.ground = set(int(i) for i in np.nonzero(shape_world < 0)[0])
        # global shape -> sensed row (world * S + k), -1 otherwise; global shape -> local shape (-1: ground)
        total = model.shape_count
        self.row = np.full(total, -1, np.int64)
        self.local = np.full(total, -1, np.int64)
        for w in range(self.n):
            g = w * lay.shape_count + env.sensed_local
            self.row[g] = w * self.S + np.arange(self.S)
            self.local[w * lay.shape_count: (w + 1) * lay.shape_count] = np.arange(lay.shape_count)
        self.all_names = {}
        labels = list(model.shape_label)
        body = model.shape_body.numpy()
        for s in range(lay.shape_count):
            b = int(body[s])
            self.all_names[s] = f"{lay.body_names[b] if b >= 0 else 'world'}/{labels[s].rsplit('/', 1)[-1]}"
        thr = float(env.cfg.rewards.collision_force)
        self.thr = thr
        z = lambda: np.zeros(self.S)  # noqa: E731
        self.pen, self.pen_ground, self.pen_self, self.pen_early = z(), z(), z(), z()
        self.force_sum, self.ground_force_sum, self.self_force_sum = z(), z(), z()
        self.touch = z()  # any contact row at all (even below the threshold)
        self.partners: list[dict[str, int]] = [dict() for _ in range(self.S)]
        self.env_steps = 0
        self.early_env_steps = 0
        self.term_sum = 0.0
        self.kernel_mismatch = 0
        self.max_sum_error = 0.0
        self.resets = 0
        self.base_h_sum = 0.0
        # per-world friction bins: penalized shapes and the sink of loaded feet into the ground
        self.mu = env.friction.numpy().astype(np.float64)
        self.bin = np.clip(np.searchsorted(MU_BINS, self.mu, side="right") - 1, 0, len(MU_BINS) - 2)
        nb = len(MU_BINS) - 1
        self.bin_pen, self.bin_steps = np.zeros(nb), np.zeros(nb)
        self.bin_sink, self.bin_feet = np.zeros(nb), np.zeros(nb)
        self.radius = env.sim.layout.foot_radius.astype(np.float64)

    def record(self) -> None:
        """Read the contacts of the step just taken and accumulate (host copies; diagnostic only)."""
        env = self.env
        n, S = self.n, self.S
        cnt = int(env.contacts.rigid_contact_count.numpy()[0])
        s0 = env.contacts.rigid_contact_shape0.numpy()[:cnt]
        s1 = env.contacts.rigid_contact_shape1.numpy()[:cnt]
        f = env.observables.contact_f.numpy()[:cnt, :3].astype(np.float64)
        fg = np.zeros((n * S, 3))
        fs = np.zeros((n * S, 3))
        touched = np.zeros(n * S, bool)
        pairs = []
        for a, b, fk in zip(s0, s1, f):
            a, b = int(a), int(b)
            ground = a in self.ground or b in self.ground
            for me, other, sign in ((a, b, 1.0), (b, a, -1.0)):
                r = self.row[me] if me >= 0 else -1
                if r < 0:
                    continue
                touched[r] = True
                (fg if ground else fs)[r] += sign * fk
                if np.linalg.norm(fk) > 0.0:
                    pairs.append((r, "ground" if other in self.ground else self.all_names[int(self.local[other])],
                                  float(np.linalg.norm(fk))))
        total = env.contact_sensor.total_force.numpy().astype(np.float64)
        self.max_sum_error = max(self.max_sum_error, float(np.abs(total - fg - fs).max(initial=0.0)))
        tn = np.linalg.norm(total, axis=1).reshape(n, S)
        gn = np.linalg.norm(fg, axis=1).reshape(n, S)
        sn = np.linalg.norm(fs, axis=1).reshape(n, S)
        pen = (tn > self.thr) & (self.category[None, :] > 0)
        ep = env.episode_step.numpy()
        early = (ep < EARLY_STEPS)[:, None]
        self.pen += pen.sum(0)
        self.pen_early += (pen & early).sum(0)
        self.pen_ground += (pen & (gn > self.thr)).sum(0)
        self.pen_self += (pen & (sn > self.thr)).sum(0)
        self.force_sum += np.where(pen, tn, 0.0).sum(0)
        self.ground_force_sum += np.where(pen, gn, 0.0).sum(0)
        self.self_force_sum += np.where(pen, sn, 0.0).sum(0)
        self.touch += touched.reshape(n, S).sum(0)
        penf = pen.reshape(-1)
        for r, other, _ in pairs:
            if penf[r]:
                d = self.partners[r % S]
                d[other] = d.get(other, 0) + 1
        term = env.term_values.numpy()[:, 13]
        self.term_sum += float(term.sum())
        self.kernel_mismatch += int(np.count_nonzero(np.abs(term - pen.sum(1)) > 0.5))
        self.env_steps += n
        self.early_env_steps += int(early.sum())
        self.resets += int(np.count_nonzero(env.dones.numpy() > 0.5))
        self.base_h_sum += float(env.base_state.numpy()[:, 2].sum())
        fz = env.foot_pos.numpy().reshape(n, -1, 3)[:, :, 2]
        loaded = env.foot_contact.numpy() > 0
        sink = np.where(loaded, self.radius[None, :] - fz, 0.0)
        np.add.at(self.bin_pen, self.bin, pen.sum(1))
        np.add.at(self.bin_steps, self.bin, 1.0)
        np.add.at(self.bin_sink, self.bin, sink.sum(1))
        np.add.at(self.bin_feet, self.bin, loaded.sum(1))

    def summary(self) -> dict[str, Any]:
        """Per-shape rows (penalized shapes first, by frequency) and per-case totals."""
        rows = []
        for k in np.argsort(-self.pen, kind="stable"):
            p = float(self.pen[k])
            top = sorted(self.partners[k].items(), key=lambda kv: -kv[1])[:4]
            rows.append({
                "shape": self.names[k], "category": int(self.category[k]),
                "penalized_fraction": p / self.env_steps,
                "ground_fraction": float(self.pen_ground[k]) / self.env_steps,
                "self_fraction": float(self.pen_self[k]) / self.env_steps,
                "early_fraction_of_penalized": float(self.pen_early[k]) / p if p else 0.0,
                "mean_force_N": float(self.force_sum[k]) / p if p else 0.0,
                "mean_ground_force_N": float(self.ground_force_sum[k]) / p if p else 0.0,
                "mean_self_force_N": float(self.self_force_sum[k]) / p if p else 0.0,
                "touch_fraction": float(self.touch[k]) / self.env_steps,
                "partners": {name: c for name, c in top},
            })
        pen_total = float(self.pen.sum())
        return {
            "env_steps": self.env_steps,
            "penalized_per_env_step": pen_total / self.env_steps,
            "reward_term_mean": self.term_sum / self.env_steps,
            "kernel_mismatch_env_steps": self.kernel_mismatch,
            "max_force_sum_error_N": self.max_sum_error,
            "share_in_first_steps_after_reset": float(self.pen_early.sum()) / pen_total if pen_total else 0.0,
            "env_steps_in_first_steps_after_reset": self.early_env_steps / self.env_steps,
            "early_steps": EARLY_STEPS,
            "resets": self.resets,
            "mean_base_height_m": self.base_h_sum / self.env_steps,
            "by_friction": [{"mu": [float(MU_BINS[b]), float(MU_BINS[b + 1])], "envs": int(np.sum(self.bin == b)),
                             "penalized_per_env_step": float(self.bin_pen[b] / self.bin_steps[b])
                             if self.bin_steps[b] else None,
                             "mean_loaded_foot_sink_mm": float(1e3 * self.bin_sink[b] / self.bin_feet[b])
                             if self.bin_feet[b] else None} for b in range(len(MU_BINS) - 1)],
            "shapes": rows,
        }


def _collision_force() -> float:
    """The reward kernel's contact-force threshold [N] (RewardConfig.collision_force, passed to the kernel)."""
    from duetwarp.simulation.env_config import EnvConfig

    return float(EnvConfig().rewards.collision_force)


def run_case(name: str, args, policy=None) -> dict[str, Any]:
    """Build an env for one case, run --steps steps, return the recorder summary."""
    import warp as wp

    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.simulation.env_config import SimConfig

    stage = 2 if name.endswith("s2_walk") else 1
    sim = dataclasses.replace(SimConfig(), **{k: v for k, v in (("cone", args.cone), ("impratio", args.impratio))
                                              if v is not None})
    cfg = EnvConfig().replace(seed=args.seed, randomize=not args.no_randomize, sim=sim)
    env = DuetEnv(args.robot, args.num_envs, device=args.device, cfg=cfg, stage=stage)
    n = env.num_envs
    rng = np.random.default_rng(args.seed)
    if name == "stand_s1":
        env.set_commands(velocity=np.zeros((n, 3)))
    elif name.endswith("_walk"):
        v = np.zeros((n, 3))
        v[:, 0] = rng.uniform(args.vx[0], args.vx[1], size=n)
        env.set_commands(velocity=v)  # freezes the sampler: the EE targets stay at their reset draw
    views = env.torch()
    rec = ContactRecorder(env)
    for _ in range(args.steps):
        if policy is None:
            views.leg_actions.zero_()
            views.arm_actions.zero_()
        else:
            policy(views)
            if stage == 1:
                views.arm_actions.zero_()
        env.step()
        rec.record()
    wp.synchronize()
    out = rec.summary()
    out.update({"case": name, "stage": stage, "num_envs": n, "steps": args.steps})
    return out


def print_table(res: dict[str, Any], top: int) -> None:
    """One case as a per-shape table (penalized fraction of env-steps, ground/self split, mean force)."""
    print(f"\n== {res['case']} (stage {res['stage']}, {res['num_envs']} envs x {res['steps']} steps): "
          f"{res['penalized_per_env_step']:.3f} penalized shapes per env-step "
          f"(reward term mean {res['reward_term_mean']:.3f}, kernel mismatches {res['kernel_mismatch_env_steps']}); "
          f"{100 * res['share_in_first_steps_after_reset']:.0f}% of them in the first {res['early_steps']} steps "
          f"after a reset ({100 * res['env_steps_in_first_steps_after_reset']:.0f}% of env-steps); "
          f"{res['resets']} resets; mean base height {res['mean_base_height_m']:.3f} m")
    print(f"{'shape':34s} {'pen.frac':>8s} {'ground':>7s} {'self':>7s} {'early':>6s} {'|F| N':>7s} "
          f"{'Fgnd N':>7s} {'Fself N':>7s}  partners (penalized env-steps)")
    for r in res["shapes"][:top]:
        if r["penalized_fraction"] == 0.0 and r["touch_fraction"] == 0.0:
            continue
        partners = ", ".join(f"{k}:{v}" for k, v in r["partners"].items())
        print(f"{r['shape']:34s} {r['penalized_fraction']:8.4f} {r['ground_fraction']:7.4f} {r['self_fraction']:7.4f} "
              f"{r['early_fraction_of_penalized']:6.2f} {r['mean_force_N']:7.2f} {r['mean_ground_force_N']:7.2f} "
              f"{r['mean_self_force_N']:7.2f}  {partners}")
    print("by world friction: " + "; ".join(
        f"mu {b['mu'][0]:.2f}-{b['mu'][1]:.2f} ({b['envs']} envs): {b['penalized_per_env_step']:.3f}/step, "
        f"loaded-foot sink {b['mean_loaded_foot_sink_mm']:.1f} mm"
        for b in res["by_friction"] if b["envs"] and b["mean_loaded_foot_sink_mm"] is not None))


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="go1_arx5")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=None, help="policy checkpoint for the policy cases")
    ap.add_argument("--cases", default=None,
                    help="comma list (default: stand_s1, and the policy cases with a checkpoint)")
    ap.add_argument("--vx", type=float, nargs=2, default=(0.3, 1.0), help="walking vx command range [m/s]")
    ap.add_argument("--no-randomize", action="store_true", help="no domain randomization (default: training config)")
    ap.add_argument("--cone", default=None, help="override SimConfig.cone ('pyramidal' / 'elliptic')")
    ap.add_argument("--impratio", type=float, default=None, help="override SimConfig.impratio")
    ap.add_argument("--top", type=int, default=40, help="table rows per case")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)

    cases = args.cases.split(",") if args.cases else (
        ["stand_s1"] + (["policy_s1_walk", "policy_s1_train", "policy_s2_walk"] if args.checkpoint else []))
    policy = None
    ck_meta = None
    if any(c.startswith("policy") for c in cases):
        if not args.checkpoint:
            print("the policy cases need --checkpoint", file=sys.stderr)
            return 2
        import torch

        from duetwarp.evaluation.protocol import PolicyAdapter
        from duetwarp.checkpoint import load_checkpoint
        from duetwarp.simulation.physics import resolve_device

        ck = load_checkpoint(args.checkpoint)
        dev = resolve_device(args.device)
        policy = PolicyAdapter(ck, torch.device("cuda" if dev.startswith("cuda") else "cpu"))
        ck_meta = {"path": args.checkpoint, "robot": ck["robot"], "variant": ck["variant"],
                   "iteration": ck["iteration"], "stage": ck["stage"]}
    results = []
    t0 = time.perf_counter()
    for c in cases:
        res = run_case(c, args, policy if c.startswith("policy") else None)
        results.append(res)
        print_table(res, args.top)
    from duetwarp.simulation.env_config import SimConfig

    sim = dataclasses.replace(SimConfig(), **{k: v for k, v in (("cone", args.cone), ("impratio", args.impratio))
                                              if v is not None})
    out = {"robot": args.robot, "device": args.device, "cone": sim.cone, "impratio": sim.impratio,
           "num_envs": args.num_envs, "steps": args.steps,
           "seed": args.seed, "randomize": not args.no_randomize, "collision_force_N": _collision_force(),
           "checkpoint": ck_meta, "elapsed_s": time.perf_counter() - t0, "cases": results}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
