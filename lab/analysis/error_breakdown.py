"""Where the tracking error comes from: per-sample errors of `evaluate.py --per-sample` binned by target component.

    python lab/analysis/error_breakdown.py eval_out/samples_go1_arx5_still.npz [--out breakdown.md] \\
        [--against previous_chunk/samples_go1_arx5_still.npz]

Prints (and writes with --out) markdown tables: the overall D [m], zeta and theta [rad] (means over the samples
without self-collision, as the evaluation tables average them), the shares within the success thresholds, and
the same per bin of each target component: |roll|, |pitch|, |yaw| split at the training ranges' edges
(docs/CONVENTIONS.md: roll +-0.45 pi, pitch +-0.33 pi, yaw +-0.42 pi), l at the training range 0.3-0.7 m, p and
|y| in bands, with each bin's sample count and self-collision share. With the targets' quaternions (evaluate.py
writes them) it also bins by how far each target orientation is from the arm's default EE orientation (the pose
it starts from, from the robot's forward kinematics, `--robot`): whether the orientation error is the rotation
the arm never made, with each bin's mean rotation asked and the share of targets the EE ended further from than
the default pose is. Last, by the target's height above the ground, beside the ground's lower bound on D (targets
below the ground cannot be reached), each height band's share of the summed D and, where the file has the push's
minimum trunk heights, the share of the band's samples that fell in the survival push. With the final EE pose
(`final_rot`, evaluate.py since 2026-12-24), also each orientation axis's gain: the least-squares slope of the
achieved angle on the asked one (Z-Y-X yaw, pitch, roll and the included angles alpha, beta, gamma), over the
samples without self-collision, within the training ranges and outside them (1 = the axis tracked in full, 0 = the
arm ignores that part of the target).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from duetwarp.tables import metrics as M

PI = float(np.pi)
D_SUCCESS = 0.03
"""Success threshold on D [m]."""
THETA_SUCCESS = PI / 36
"""Success threshold on theta [rad]."""
BINS: tuple[tuple[str, str, bool, tuple[float, ...]], ...] = (
    ("|roll| [rad]", "target_roll", True, (0.0, 0.45 * PI, 0.5 * PI + 1e-9)),
    ("|pitch| [rad]", "target_pitch", True, (0.0, 0.33 * PI, 0.5 * PI + 1e-9)),
    ("|yaw| [rad]", "target_yaw", True, (0.0, 0.42 * PI, 0.5 * PI + 1e-9)),
    ("l [m]", "target_l", False, (0.0, 0.3, 0.7, 10.0)),
    ("p [rad]", "target_p", False, (-0.5 * PI - 1e-9, -0.2 * PI, 0.0, 0.2 * PI, 0.5 * PI + 1e-9)),
    ("|y| [rad]", "target_y", True, (0.0, 0.25 * PI, 0.5 * PI + 1e-9)),
)
"""(label, npz key, absolute value?, bin edges) of each breakdown."""


def row(z: dict[str, np.ndarray], mask: np.ndarray, asked: np.ndarray | None = None) -> dict[str, float]:
    """n, self-collision share [%], mean D / zeta / theta over the non-collided samples of mask, and the shares [%]
    of mask's samples with D <= 3 cm, theta <= 5 deg and both. With asked (the rotation [rad] each target is from
    the arm's default EE orientation): also its mean ("asked") and the share [%] with zeta above it ("zeta_above":
    the EE ended further from the target orientation than the default pose is), both over the non-collided ones."""
    coll = z["self_collision"].astype(bool)
    kept = mask & ~coll
    n = int(mask.sum())
    mean = lambda k: float(z[k][kept].mean()) if kept.any() else float("nan")  # noqa: E731
    share = lambda ok: float(100.0 * ok[mask].mean()) if n else float("nan")  # noqa: E731
    d_ok, t_ok = z["err_D"] <= D_SUCCESS, z["err_theta"] <= THETA_SUCCESS
    out = {"n": n, "collided": share(coll), "D": mean("err_D"), "zeta": mean("err_zeta"),
           "theta": mean("err_theta"), "D_ok": share(d_ok), "theta_ok": share(t_ok), "both_ok": share(d_ok & t_ok)}
    if asked is not None:
        out["asked"] = float(asked[kept].mean()) if kept.any() else float("nan")
        out["zeta_above"] = float(100.0 * (z["err_zeta"][kept] > asked[kept]).mean()) if kept.any() else float("nan")
    return out


DEFAULT_ANGLE_LABEL = "rotation from the default EE orientation [rad]"
"""Label of the breakdown by the target's angle from the default EE orientation."""
DEFAULT_ANGLE_EDGES: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0, PI + 1e-9)
"""Its bin edges [rad]."""


def angle_from(rot: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] (n,) of ref^T rot for rotations rot (n, 3, 3) and one reference ref (3, 3)."""
    rel = np.einsum("ji,njk->nik", ref, rot)
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))


def default_ee_rotation(robot: str) -> np.ndarray:
    """The EE rotation (3, 3) in the yaw-only frame at the arm's default joint angles on a level trunk."""
    import torch

    from duetwarp.evaluation.protocol import rot6d_to_matrix
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT
    from duetwarp.ppo.arm_fk import ArmOrientationFK

    width = sum(b.size for b in ARM_OBS_LAYOUT)
    r6 = ArmOrientationFK(robot)(torch.zeros(1, width))[0].double()  # zero offsets = the default pose
    return rot6d_to_matrix(r6).numpy()


def breakdown(z: dict[str, np.ndarray], default_rot: np.ndarray | None = None
              ) -> dict[str, list[tuple[str, dict[str, float]]]]:
    """{"all": [("all", row)], label: [(bin label, row), ...]} for every BINS entry, plus the angle from default_rot
    (3, 3) when it is given and z holds target_quat."""
    n = len(z["err_D"])
    out = {"all": [("all", row(z, np.ones(n, dtype=bool)))]}
    binned = [(label, np.abs(z[key]) if absolute else z[key], edges, None) for label, key, absolute, edges in BINS]
    if default_rot is not None and "target_quat" in z:
        asked = angle_from(M.quat_to_matrix(z["target_quat"]), default_rot)
        binned.append((DEFAULT_ANGLE_LABEL, asked, DEFAULT_ANGLE_EDGES, asked))
    for label, x, edges, asked in binned:
        out[label] = [(f"[{lo:.2f}, {hi:.2f})", row(z, (x >= lo) & (x < hi), asked))
                      for lo, hi in zip(edges[:-1], edges[1:])]
    return out


TRAINING_RANGES: tuple[tuple[str, float], ...] = tuple((key, edges[1]) for _, key, _, edges in BINS
                                                       if key in ("target_roll", "target_pitch", "target_yaw"))
"""Half-widths [rad] of the training's Z-Y-X orientation ranges (BINS' inner edges), for the axis-gain table."""
GAIN_AXES: tuple[str, ...] = ("yaw", "pitch", "roll", "α", "β", "γ")
"""Columns of the axis-gain table: Z-Y-X Euler angles, then the paper's included angles."""


def orientation_angles(rot: np.ndarray) -> np.ndarray:
    """(n, 6) [yaw, pitch, roll (Z-Y-X Euler), alpha, beta, gamma (included angles)] [rad] of rotations (n, 3, 3)."""
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    pitch = np.arcsin(np.clip(-rot[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    return np.concatenate([np.stack([yaw, pitch, roll], axis=1), M.included_angles_of_matrix(rot)], axis=1)


def axis_gains(z: dict[str, np.ndarray]) -> list[tuple[str, int, np.ndarray]]:
    """[(label, n, gains (6,) in GAIN_AXES order)] for the samples without self-collision: all, within the training
    ranges, outside them. A gain is the least-squares slope (with intercept) of the achieved angle at the window's
    last step on the target's; NaN for fewer than 3 samples."""
    kept = ~z["self_collision"].astype(bool)
    inside = np.all([np.abs(z[k]) <= h for k, h in TRAINING_RANGES], axis=0)
    asked = orientation_angles(M.quat_to_matrix(z["target_quat"]))
    made = orientation_angles(z["final_rot"])
    out = []
    for label, m in (("all", kept), ("within the training ranges", kept & inside),
                     ("outside them", kept & ~inside)):
        if m.sum() < 3:
            out.append((label, int(m.sum()), np.full(len(GAIN_AXES), np.nan)))
            continue
        a, b = asked[m], made[m]
        da, db = a - a.mean(0), b - b.mean(0)
        out.append((label, int(m.sum()), (da * db).sum(0) / (da * da).sum(0)))
    return out


def markdown_gains(rows: list[tuple[str, int, np.ndarray]]) -> str:
    """The axis-gain table."""
    lines = ["| samples without self-collision | n | " + " | ".join(f"{a} gain" for a in GAIN_AXES) + " |",
             "|" + "---|" * (2 + len(GAIN_AXES))]
    lines += [f"| {label} | {n} | " + " | ".join(f"{g:.2f}" for g in gains) + " |" for label, n, gains in rows]
    return "\n".join(lines) + "\n"


HEIGHT_EDGES: tuple[float, ...] = (-10.0, 0.0, 0.1, 0.2, 0.3, 10.0)
"""Bin edges of the target's height above the ground [m]."""


def height_breakdown(z: dict[str, np.ndarray], frame_height: float) -> list[tuple[str, dict[str, float]]]:
    """Rows by the target's height above the ground h = frame_height + l sin p [m] (a flat ground at z = 0; the
    target frame's origin is frame_height above it), each with the mean ground bound max(0, -h) of D (an EE point
    cannot go below the ground) and D minus that bound, over the bin's samples without self-collision, and "fell":
    the share [%] of all the bin's samples whose trunk went below the survival height in the push (NaN without
    min_base_height in z; 100 minus it is the evaluation's survival rate of the bin)."""
    h = frame_height + z["target_l"] * np.sin(z["target_p"])
    bound = np.maximum(0.0, -h)
    kept_all = ~z["self_collision"].astype(bool)
    fell = ~M.survival_mask(z["min_base_height"]) if "min_base_height" in z else None
    rows = []
    for lo, hi in zip(HEIGHT_EDGES[:-1], HEIGHT_EDGES[1:]):
        mask = (h >= lo) & (h < hi)
        r = row(z, mask)
        kept = mask & kept_all
        r["bound"] = float(bound[kept].mean()) if kept.any() else float("nan")
        r["excess"] = r["D"] - r["bound"]
        r["D_share"] = float(z["err_D"][kept].sum() / max(z["err_D"][kept_all].sum(), 1e-12) * 100.0)
        r["fell"] = float(100.0 * fell[mask].mean()) if fell is not None and mask.any() else float("nan")
        if lo == HEIGHT_EDGES[0]:
            name = f"< {hi:.1f}"
        elif hi == HEIGHT_EDGES[-1]:
            name = f">= {lo:.1f}"
        else:
            name = f"[{lo:.1f}, {hi:.1f})"
        rows.append((name, r))
    return rows


def markdown_height(rows: list[tuple[str, dict[str, float]]]) -> str:
    """The height breakdown as one markdown table."""
    lines = ["| target height above ground [m] | n | self-collided [%] | D [m] | ground bound of D [m] | "
             "D − bound [m] | share of the summed D [%] | D ≤ 3 cm [%] | fell in the push [%] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows:
        lines.append(f"| {name} | {r['n']} | {r['collided']:.1f} | {r['D']:.3f} | {r['bound']:.3f} | "
                     f"{r['excess']:.3f} | {r['D_share']:.1f} | {r['D_ok']:.1f} | {r['fell']:.1f} |")
    return "\n".join(lines) + "\n"


def common_sample_means(z: dict[str, np.ndarray], earlier: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean D [m], zeta and theta [rad] of both evaluations over the samples that neither counts as self-collided.

    The evaluation averages its errors over the samples without self-collision, so a policy that collides less
    adds hard targets (low, near the body) to its own means: its D and zeta can rise while it tracks every target
    better. Two evaluations of the same targets (evaluate.py draws the same ones at a given --samples and seed)
    compared on one common set say how the tracking itself changed. ValueError when the target sets differ."""
    if z["err_D"].shape != earlier["err_D"].shape or any(
            k in z and k in earlier and not np.allclose(z[k], earlier[k])
            for k in ("target_l", "target_p", "target_y")):
        raise ValueError("the two files hold different targets (another --samples or --seed?)")
    kept = ~z["self_collision"].astype(bool) & ~earlier["self_collision"].astype(bool)
    out: dict[str, float] = {"n": int(kept.sum()), "n_all": int(kept.size)}
    for key in ("D", "zeta", "theta"):
        out[f"{key}_earlier"] = float(earlier[f"err_{key}"][kept].mean()) if kept.any() else float("nan")
        out[key] = float(z[f"err_{key}"][kept].mean()) if kept.any() else float("nan")
    out["collided_earlier"] = float(100.0 * earlier["self_collision"].astype(bool).mean())
    out["collided"] = float(100.0 * z["self_collision"].astype(bool).mean())
    return out


def markdown_common(c: dict[str, float]) -> str:
    """The --against table: earlier and this file on the common set."""
    return ("| on the samples without self-collision in both | n | self-collided [%] (all samples) | D [m] | "
            "ζ [rad] | θ [rad] |\n|---|---|---|---|---|---|\n"
            f"| earlier (--against) | {c['n']} of {c['n_all']} | {c['collided_earlier']:.1f} | {c['D_earlier']:.4f} | "
            f"{c['zeta_earlier']:.4f} | {c['theta_earlier']:.4f} |\n"
            f"| this file | {c['n']} of {c['n_all']} | {c['collided']:.1f} | {c['D']:.4f} | {c['zeta']:.4f} | "
            f"{c['theta']:.4f} |\n")


def markdown(tables: dict[str, list[tuple[str, dict[str, float]]]]) -> str:
    """The breakdown as one markdown table per target component (the default-orientation table with the rotation
    asked beside ζ)."""
    parts = []
    for label, rows in tables.items():
        asked = bool(rows) and all("asked" in r for _, r in rows)
        cols = [label, "n", "self-collided [%]", "D [m]", "ζ [rad]"] + (
            ["rotation asked [rad]", "ζ above it [%]"] if asked else []) + [
            "θ [rad]", "D ≤ 3 cm [%]", "θ ≤ 5° [%]", "both [%]"]
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for name, r in rows:
            extra = f"{r['asked']:.2f} | {r['zeta_above']:.0f} | " if asked else ""
            lines.append(f"| {name} | {r['n']} | {r['collided']:.1f} | {r['D']:.3f} | {r['zeta']:.2f} | {extra}"
                         f"{r['theta']:.2f} | {r['D_ok']:.1f} | {r['theta_ok']:.1f} | {r['both_ok']:.1f} |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: read the npz, print the tables, optionally write them."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("samples", help="samples_<robot>_<mode>.npz written by evaluate.py --per-sample")
    ap.add_argument("--out", help="markdown file to write")
    ap.add_argument("--robot", default="go1_arx5", help="robot whose default EE orientation the targets are "
                    "compared with (default go1_arx5; 'none' skips that table)")
    ap.add_argument("--frame-height", type=float, default=0.38,
                    help="height of the EE target frame's origin above the ground [m] (CommandConfig.ee_frame_height)")
    ap.add_argument("--against", metavar="EARLIER.npz",
                    help="an earlier evaluation of the same targets (e.g. the previous chunk's): add a table of both "
                    "files' D, zeta and theta on the samples that neither counts as self-collided")
    a = ap.parse_args(argv)
    files = {}
    for name in [a.samples] + ([a.against] if a.against else []):
        try:
            with np.load(name) as f:
                z = {k: f[k] for k in f.files}
            missing = sorted(({"err_D", "err_zeta", "err_theta", "self_collision"} | {b[1] for b in BINS}) - set(z))
            if missing:
                raise ValueError(f"lacks {', '.join(missing)} (not written by evaluate.py --per-sample?)")
        except (OSError, ValueError) as exc:
            print(f"error: {name}: {exc}", file=sys.stderr)
            return 2
        files[name] = z
    z = files[a.samples]
    common = ""
    if a.against:
        try:
            common = markdown_common(common_sample_means(z, files[a.against])) + "\n"
        except ValueError as exc:
            print(f"error: --against {a.against}: {exc}", file=sys.stderr)
            return 2
    ref = None if a.robot == "none" else default_ee_rotation(a.robot)
    text = common + markdown(breakdown(z, ref)) + "\n" + markdown_height(height_breakdown(z, a.frame_height))
    if "final_rot" in z and "target_quat" in z:
        text += "\n" + markdown_gains(axis_gains(z))
    print(text, end="")
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
