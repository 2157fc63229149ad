"""What the arm's kinematics allow on the evaluation's targets: the best D and zeta an arm pose can reach, per target.

For each 6D target (the evaluation's own, read from an `evaluate.py --per-sample` file, or drawn from the
evaluation ranges), a multi-seed Levenberg-Marquardt IK of the ARX5 chain (`duetwarp.evaluation.ik.ArmIK`: the
robot file's joint limits, no collisions, no ground, no dynamics) finds the arm pose that minimises
``D^2 + (w * zeta)^2`` for a weight w [m/rad], with the trunk held at one pose. Two bodies are tried:

- ``fixed``: the trunk standing (stand height, level), as a floating base without whole-body control holds it;
- ``body``: the best over a grid of trunk pitch / roll / height within what the arm's guidance can command
  (ActionConfig.guidance_pitch_clip, guidance_roll_clip; a few centimetres of height), per target.

Each weight gives one (mean D, mean zeta) point of the arm's kinematic floor on these targets. The IK poses are
kinematically reachable, so the kinematics allow at least these errors (a missed IK optimum only means the true
floor is lower); collisions and the ground, which the floor ignores, can only raise what a real controller gets.
Compared with the policy's own per-sample errors on the same targets, it says how much of the policy's error is
the arm's and how much is left to learn:

    python lab/analysis/reach_floor.py --samples .../cpu_per_sample_1024_it16288/samples_go1_arx5_still.npz \\
        --out benchmarks/results/.../reach_floor_1024 [--device cpu] [--weights 0.05,0.1,0.3,1]

Writes reach_floor.md (tables) and reach_floor.npz (per-sample D [m] and zeta [rad] per body and weight).
The floor depends on the targets only (evaluate.py draws the same ones for every policy and both modes at a given
--samples and seed), so a later policy's per-sample file can be set beside a saved floor without solving again:
``--samples NEW.npz --floor OLD/reach_floor.npz`` (the targets must match).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install
# the sibling script error_breakdown.py, also when imported by a test
sys.path.insert(0, str(Path(__file__).resolve().parent))

from error_breakdown import HEIGHT_EDGES  # noqa: E402  (the bands' edges [m above the ground]: one table for both)


def trunk_grid(stand_height: float, pitch_clip: tuple[float, float], roll_clip: tuple[float, float], *,
               pitch_count: int = 5, roll_count: int = 3, height_offsets: tuple[float, ...] = (-0.08, 0.0, 0.03)
               ) -> np.ndarray:
    """Trunk poses (k, 3): pitch [rad, Z-Y-X, positive = nose down], roll [rad], height [m above the ground];
    the level standing pose is row 0."""
    rows = [(0.0, 0.0, stand_height)]
    for p in np.linspace(pitch_clip[0], pitch_clip[1], pitch_count):
        for r in np.linspace(roll_clip[0], roll_clip[1], roll_count):
            for dh in height_offsets:
                row = (float(p), float(r), stand_height + float(dh))
                if not np.allclose(row, rows[0]):
                    rows.append(row)
    return np.asarray(rows, np.float64)


def trunk_body_q(n: int, pitch: float, roll: float, height: float) -> np.ndarray:
    """(n, 7) world trunk transforms (x, y, z, qx, qy, qz, qw) at the origin: R = Ry(pitch) Rx(roll), yaw 0."""
    from duetwarp.tables.metrics import euler_zyx_to_quat

    row = np.concatenate([[0.0, 0.0, height], euler_zyx_to_quat(roll, pitch, 0.0)])
    return np.tile(row, (n, 1)).astype(np.float32)


def load_targets(samples: str | None, count: int, seed: int) -> dict[str, np.ndarray]:
    """Targets in the yaw frame: xyz (n, 3) m, quat (n, 4) xyzw, height above the ground (n,) m, and the
    policy's per-sample err_D / err_zeta / self_collision when read from an evaluate.py --per-sample file."""
    from duetwarp.tables import metrics as M
    from duetwarp.simulation.env_config import EnvConfig

    h0 = EnvConfig().commands.ee_frame_height
    if samples:
        d = np.load(samples)
        out = {"xyz": np.asarray(d["target_xyz"], np.float64), "quat": np.asarray(d["target_quat"], np.float64)}
        for k in ("err_D", "err_zeta", "self_collision"):
            if k in d.files:
                out[k] = np.asarray(d[k])
    else:
        c = M.sample_commands(count, M.EVAL_RANGES, seed, mode="still")
        out = {"xyz": c["xyz"], "quat": c["quat"]}
    out["height"] = out["xyz"][:, 2] + h0
    return out


def solve_floor(targets: dict[str, np.ndarray], weights: list[float], *, robot: str = "go1_arx5",
                device: str = "cpu", seeds: int = 32, iterations: int = 96, body: bool = True,
                log=print) -> dict[str, np.ndarray]:
    """Per-sample IK errors: keys ``{fixed,body}_D_w{w}`` [m] and ``{fixed,body}_zeta_w{w}`` [rad], plus the
    chosen trunk pose index ``body_pose_w{w}`` and the grid ``trunk_grid`` (k, 3)."""
    import warp as wp

    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.evaluation.ik import ArmIK, IKConfig, ik_joint_limits
    from duetwarp.tables.robot_spec import get_robot

    spec = get_robot(robot)
    ec = EnvConfig()
    lower, upper = ik_joint_limits(spec, ec.actions.clip_actions, ec.actions.arm_action_scale)
    n = len(targets["xyz"])
    grid = trunk_grid(spec.stand_height, ec.actions.guidance_pitch_clip, ec.actions.guidance_roll_clip)
    poses = grid if body else grid[:1]
    out: dict[str, np.ndarray] = {"trunk_grid": grid}
    with wp.ScopedDevice(device):
        xyz = wp.array(targets["xyz"].astype(np.float32), dtype=wp.vec3)
        quat = wp.array(targets["quat"].astype(np.float32), dtype=wp.vec4)
        seed_q = wp.array(np.tile(np.asarray(spec.default_arm_q, np.float32), (n, 1)), dtype=wp.float32)
        for w in weights:
            t0 = time.time()
            iks = ArmIK(spec, n, device=device, lower=lower, upper=upper,
                        cfg=IKConfig(seeds=seeds, iterations=iterations, rot_weight=float(w)))
            D = np.empty((len(poses), n))
            Z = np.empty((len(poses), n))
            for k, (pitch, roll, height) in enumerate(poses):
                bq = wp.array(trunk_body_q(n, pitch, roll, height), dtype=wp.transform)
                iks.set_yaw_targets(bq, 1, 0, ec.commands.ee_frame_height, xyz, quat)
                iks.solve(seed_q, first=True)
                D[k], Z[k] = iks.dist.numpy(), iks.angle.numpy()
            cost = D ** 2 + (w * Z) ** 2
            best = np.argmin(cost, axis=0)
            tag = f"w{w:g}"
            out[f"fixed_D_{tag}"], out[f"fixed_zeta_{tag}"] = D[0], Z[0]
            if body:
                out[f"body_D_{tag}"] = D[best, np.arange(n)]
                out[f"body_zeta_{tag}"] = Z[best, np.arange(n)]
                out[f"body_pose_{tag}"] = best
            log(f"w={w:g} m/rad: fixed D {D[0].mean():.3f} m zeta {Z[0].mean():.3f} rad"
                + (f"; body D {out[f'body_D_{tag}'].mean():.3f} zeta {out[f'body_zeta_{tag}'].mean():.3f}"
                   if body else "") + f" ({len(poses)} trunk poses, {time.time() - t0:.0f} s)")
    return out


def summarize(targets: dict[str, np.ndarray], floor: dict[str, np.ndarray], weights: list[float]) -> str:
    """Markdown tables: per weight and body, mean D / zeta and the 3 cm / 5 deg share, on all targets and on the
    policy's collision-free ones beside the policy's own means; then zeta per target-height band.  The share
    within 3 cm / 5 deg uses zeta (the success thresholds of duetwarp.tables.metrics; theta <= zeta)."""
    from duetwarp.tables.metrics import SUCCESS_ANGLE, SUCCESS_DISTANCE

    has_policy = "err_D" in targets
    keep = ~targets["self_collision"].astype(bool) if has_policy and "self_collision" in targets else \
        np.ones(len(targets["xyz"]), bool)
    bodies = [b for b in ("fixed", "body") if f"{b}_D_w{weights[0]:g}" in floor]
    lines = [f"Targets: {len(keep)} ({int(keep.sum())} without the policy's self-collision). Kinematic IK floor "
             "(no collisions, no ground): mean over the targets.", ""]
    head = ("| body | w [m/rad] | D, all [m] | ζ, all [rad] | within 3 cm / 5° [%] | D, policy's set [m] | "
            "ζ, policy's set [rad] |")
    lines += [head, "|---|---|---|---|---|---|---|"]
    for b in bodies:
        for w in weights:
            D, Z = floor[f"{b}_D_w{w:g}"], floor[f"{b}_zeta_w{w:g}"]
            ok = 100.0 * np.mean((D <= SUCCESS_DISTANCE) & (Z <= SUCCESS_ANGLE))
            lines.append(f"| {b} | {w:g} | {D.mean():.3f} | {Z.mean():.3f} | {ok:.1f} | {D[keep].mean():.3f} | "
                         f"{Z[keep].mean():.3f} |")
    if has_policy:
        lines.append(f"| policy | – | – | – | – | {targets['err_D'][keep].mean():.3f} | "
                     f"{targets['err_zeta'][keep].mean():.3f} |")
    lines += ["", "ζ [rad] per target height (policy's collision-free targets; the floor at each weight, "
              f"{bodies[-1]} trunk):", ""]
    hdr = ["height [m]", "n"] + [f"floor w={w:g}" for w in weights] + (["policy"] if has_policy else [])
    lines += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    h = targets["height"]
    for lo, hi in zip(HEIGHT_EDGES[:-1], HEIGHT_EDGES[1:]):
        m = keep & (h >= lo) & (h < hi)
        if not m.any():
            continue
        label = (f"< {hi:g}" if lo == HEIGHT_EDGES[0]
                 else f"≥ {lo:g}" if hi == HEIGHT_EDGES[-1] else f"{lo:g}-{hi:g}")
        row = [label, str(int(m.sum()))] + [f"{floor[f'{bodies[-1]}_zeta_w{w:g}'][m].mean():.3f}" for w in weights]
        if has_policy:
            row.append(f"{targets['err_zeta'][m].mean():.3f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI: solve the floor, print the tables and write reach_floor.md / .npz / .json under --out."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", help="evaluate.py --per-sample file (samples_<robot>_<mode>.npz): its targets")
    ap.add_argument("--count", type=int, default=1024, help="without --samples: targets drawn from EVAL_RANGES")
    ap.add_argument("--seed", type=int, default=0, help="without --samples: seed of the drawn targets")
    ap.add_argument("--robot", default="go1_arx5")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--weights", default="0.05,0.1,0.3,1", help="comma-separated w [m/rad] of D^2 + (w zeta)^2")
    ap.add_argument("--seeds", type=int, default=32, help="IK seeds per target")
    ap.add_argument("--iterations", type=int, default=96, help="LM iterations per solve")
    ap.add_argument("--no-body", action="store_true", help="only the level standing trunk")
    ap.add_argument("--floor", help="a saved reach_floor.npz of the same targets: tabulate it, do not solve")
    ap.add_argument("--out", required=True, help="output folder (must not hold a reach_floor.md)")
    a = ap.parse_args(argv)
    try:
        weights = [float(x) for x in a.weights.split(",") if x.strip()]
    except ValueError:
        print(f"error: --weights must be comma-separated numbers, got {a.weights!r}", file=sys.stderr)
        return 2
    if not weights or min(weights) <= 0:
        print("error: --weights must be positive", file=sys.stderr)
        return 2
    for flag, path in (("--samples", a.samples), ("--floor", a.floor)):
        if path and not Path(path).is_file():
            print(f"error: {flag} {path}: no such file", file=sys.stderr)
            return 2
    out = Path(a.out)
    if (out / "reach_floor.md").exists():
        print(f"error: {out}/reach_floor.md exists already", file=sys.stderr)
        return 2
    targets = load_targets(a.samples, a.count, a.seed)
    if a.floor:
        saved = np.load(a.floor)
        floor = {k: saved[k] for k in saved.files if k != "height"}
        weights = sorted(float(k[len("fixed_D_w"):]) for k in floor if k.startswith("fixed_D_w"))
        if saved["height"].shape != targets["height"].shape or not np.allclose(saved["height"], targets["height"]):
            print(f"error: --floor {a.floor} was solved for other targets than {a.samples or 'the drawn ones'}",
                  file=sys.stderr)
            return 2
    else:
        floor = solve_floor(targets, weights, robot=a.robot, device=a.device, seeds=a.seeds,
                            iterations=a.iterations, body=not a.no_body)
    md = summarize(targets, floor, weights)
    print(md)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "reach_floor.npz", height=targets["height"], **floor)
    (out / "reach_floor.md").write_text(md)
    (out / "reach_floor.json").write_text(json.dumps({
        "samples": a.samples, "floor": a.floor, "count": len(targets["xyz"]), "robot": a.robot, "weights": weights,
        "seeds": a.seeds, "iterations": a.iterations, "body": any(k.startswith("body_D_") for k in floor),
        "trunk_grid": floor["trunk_grid"].tolist()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
