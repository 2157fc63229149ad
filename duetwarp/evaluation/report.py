"""Markdown tables laying our metrics beside the paper's (ablation and transfer tables) and atomic JSON.

"Ours" metric dicts use the keys of duetwarp.tables.metrics.summarize_metrics in SI units (m/s, rad/s, m, rad,
m^3, survival in %); each value may be a float, a (mean, std) pair or {"mean": .., "std": ..}.  They are
shown with the paper's per-row scaling (ablation table: printed = SI / 10^-2, survival unscaled).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from duetwarp.tables.paper_results import ABLATION, ABLATION_ROWS, MODES, ROBOTS, TRANSFER, TRANSFER_SCALE, VARIANTS

__all__ = [
    "as_mean_std",
    "format_mean_std",
    "table_values",
    "ablation_table_markdown",
    "transfer_table_markdown",
    "write_json",
    "write_text_atomic",
    "workspace_note",
    "baseline_table_markdown",
    "extreme_pose_table_markdown",
    "height_transfer_table_markdown",
]

_DASH = "–"


def as_mean_std(value: Any) -> tuple[float | None, float | None]:
    """Read a metric value (float, (mean, std), {"mean", "std"} or None) as (mean, std-or-None)."""
    if value is None:
        return None, None
    if isinstance(value, Mapping):
        mean = value.get("mean")
        std = value.get("std")
        return (None if mean is None else float(mean)), (None if std is None else float(std))
    if isinstance(value, (tuple, list, np.ndarray)) and np.ndim(value) == 1:
        if len(value) == 2:
            return float(value[0]), float(value[1])
        if len(value) == 1:
            return float(value[0]), None
        raise ValueError(f"metric value must be a scalar or a (mean, std) pair, got {value!r}")
    return float(value), None


def format_mean_std(mean: float | None, std: float | None, decimals: int = 2) -> str:
    """Format "mean±std" (or "mean" without std; "–" for missing / non-finite mean)."""
    if mean is None or not math.isfinite(mean):
        return _DASH
    if std is None or not math.isfinite(std):
        return f"{mean:.{decimals}f}"
    return f"{mean:.{decimals}f}±{std:.{decimals}f}"


def table_values(metrics: Mapping[str, Any], seeds: int) -> dict[str, Any]:
    """Metric values for a table: (mean, std) pairs with 2+ seeds, the mean alone with one seed (no spread was
    measured, so none is printed)."""
    if seeds > 1:
        return dict(metrics)
    return {k: as_mean_std(v)[0] for k, v in metrics.items()}


def _scaled(value: Any, scale: float, decimals: int) -> str:
    """Format an SI metric value divided by the paper's print scale."""
    mean, std = as_mean_std(value)
    return format_mean_std(
        None if mean is None else mean / scale, None if std is None else std / scale, decimals
    )


def _ours_cell(metrics: Mapping[str, Any], key: str, scale: float, decimals: int) -> str:
    """Our value of one table row; a workspace of 0 says why (no successful sample, or too few for a hull)."""
    text = _scaled(metrics.get(key), scale, decimals)
    if key == "workspace" and as_mean_std(metrics.get(key))[0] == 0.0:
        success = as_mean_std(metrics.get("success"))[0]
        if success is None:
            text += " (no hull)"
        elif success == 0.0:
            text += " (no successful sample)"
        else:
            text += " (too few successes for a hull)"
    return text


PAPER_SAMPLES = 200_000
"""Target samples per mode of the paper's evaluation: a workspace (the convex hull volume of the successful
targets) grows with the sample count, so ours compares with the paper's only at this count."""


def workspace_note(samples: int | None, reference: float | None = None, current: float | None = None) -> str:
    """Remark beside a workspace figure of `samples` samples per mode ("" at the paper's 200,000 or more, or when
    unknown): the hull grows with the sample count; with `reference` (our own 200,000-sample workspace of the same
    checkpoint, m^3) and `current` (this run's, m^3) also the ratio of the two."""
    if samples is None or samples >= PAPER_SAMPLES:
        return ""
    text = f"{samples:,} samples; the hull grows with N: compare at {PAPER_SAMPLES:,}"
    if reference is not None and math.isfinite(reference) and reference > 0:
        text += f"; this checkpoint at {PAPER_SAMPLES:,}: {reference / 1e-2:.2f}"
        if current is not None and math.isfinite(current):
            text += f", ratio {current / reference:.2f}"
    return text


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Render a GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def ablation_table_markdown(
    ours: Mapping[str, Any],
    variant: str = "RoboDuet",
    mode: str | Sequence[str] = MODES,
    paper_variants: Sequence[str] = VARIANTS,
    decimals: int = 2,
    samples: int | None = None,
    reference_workspace: Mapping[str, float] | None = None,
) -> str:
    """Markdown version of the paper's ablation table with our `variant` column beside the paper's.

    mode: "still" or "move" (then `ours` is one metrics dict) or a sequence of modes (then `ours` is
    {mode: metrics dict}).  Every row uses the paper's scaling (errors and workspace x10^2 of SI,
    survival in %), so our numbers read like the paper's.  `paper_variants` picks the paper columns
    (all four by default; the paper's column for `variant`, if any, is always included).
    samples: our samples per mode and seed; below the paper's 200,000 our workspace cells say so (the hull grows
    with the sample count), and with reference_workspace ({mode: our 200,000-sample workspace of the same
    checkpoint, m^3}) also give the ratio to it.
    """
    reference_workspace = reference_workspace or {}
    modes = [mode] if isinstance(mode, str) else list(mode)
    for m in modes:
        if m not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {m!r}")
    ours_by_mode: Mapping[str, Any] = {modes[0]: ours} if isinstance(mode, str) else ours
    cols = [v for v in paper_variants if v in VARIANTS]
    if variant in VARIANTS and variant not in cols:
        cols.append(variant)
    header = ["Metrics", ""]
    for m in modes:
        header += [f"{m.capitalize()}: {v} (paper)" for v in cols] + [f"{m.capitalize()}: {variant} (ours)"]
    rows = []
    for row in ABLATION_ROWS:
        cells = [row.group + (" ↓" if row.lower_is_better else " ↑"), f"{row.label} ({row.unit})"]
        for m in modes:
            for v in cols:
                cells.append(format_mean_std(*ABLATION[m][row.key][v], decimals=decimals))
            cell = _ours_cell(ours_by_mode.get(m) or {}, row.key, row.scale, decimals)
            if row.key == "workspace":
                note = workspace_note(samples, reference_workspace.get(m),
                                      as_mean_std((ours_by_mode.get(m) or {}).get("workspace"))[0])
                cell += f" ({note})" if note else ""
            cells.append(cell)
        rows.append(cells)
    caption = (
        "Ablation results (scaled by 10⁻²: printed = SI value × 100; survival rate in %, unscaled). "
        "Still = all velocity commands zero, Move = random velocity commands."
    )
    return caption + "\n\n" + _table(header, rows) + "\n"


def transfer_table_markdown(
    ours: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    robots: Sequence[str] = ROBOTS,
    samples: int | None = None,
) -> str:
    """Markdown version of the paper's transfer table (workspace m^3, survival %) with ours beside it.

    ours[robot][mode] is a metrics dict with "workspace" (m^3) and "survival" (%), mode in still/move;
    missing entries print as "–".  Robots not in the paper get "–" in the paper columns.  samples (ours per mode
    and seed) below the paper's 200,000 adds a caption line: our workspaces grow with the sample count.
    """
    ours = ours or {}
    header = ["X+ARX"]
    for key, name in (("workspace", "Workspace (m³)"), ("survival", "Survival Rate (%)")):
        for m in MODES:
            header += [f"{name} {m.capitalize()} (paper)", f"{name} {m.capitalize()} (ours)"]
    rows = []
    for robot in robots:
        cells = [robot]
        for key, decimals in (("workspace", 4), ("survival", 2)):
            for m in MODES:
                paper = TRANSFER.get(robot, {}).get(key, {}).get(m)
                cells.append(format_mean_std(paper, None, decimals))
                cells.append(_ours_cell(ours.get(robot, {}).get(m) or {}, key, TRANSFER_SCALE[key], decimals))
        rows.append(cells)
    caption = "Workspaces and survival rates of zero-shot policy transfer (policy trained on Go1+ARX5)."
    note = workspace_note(samples)
    if note:
        caption += f" Our workspaces: {note}."
    return caption + "\n\n" + _table(header, rows) + "\n"


def _jsonable(obj: Any) -> Any:
    """Convert numpy types/arrays, tuples, paths and non-finite floats (-> None) to JSON values."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | os.PathLike[str], payload: Any) -> Path:
    """Atomically write payload as JSON (temp file in the same folder + fsync + os.replace).

    numpy scalars/arrays and tuples become plain JSON; NaN/inf become null.  Parent folders are
    created.  Returns the final path.
    """
    text = json.dumps(_jsonable(payload), indent=2, sort_keys=False, allow_nan=False)
    return write_text_atomic(path, text + "\n")


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Atomically write text (UTF-8) at path: temp file in the same folder + fsync + os.replace, so a reader or a
    run cut short never sees half a file.  Parent folders are created.  Returns the final path."""
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    try:
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; give the result ordinary file permissions
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return dest


# --------------------------------------------------------------------------------------------------
# Model-based baselines and the two real-world tests (issue 19)
# --------------------------------------------------------------------------------------------------

#: The paper's numbers for the baseline comparisons (solvability: only the difference is printed).
PAPER_SOLVABILITY_GAIN = 14.83
"""RoboDuet's solvability minus FB+IK's, percentage points (paper, Fig. "Comparison of Solvability")."""
PAPER_EXTREME = {"FB+IK": {"self_collision": 50.0, "ik_failure": 60.0}, "RoboDuet": {"self_collision": 5.0}}
"""Extreme-pose table (%): self-collision and IK failure rates."""
PAPER_TRANSFER_TASK = {"FB+IK": (3, 7, 0, 0), "AFB+ID": (9, 13, 6, 4), "RoboDuet": (10, 12, 8, 9)}
"""Height-transfer table: successes out of 15 for 0->20, 20->60, 60->100, 100->0 cm."""


def baseline_table_markdown(rows: Mapping[str, Mapping[str, Any]], modes: Sequence[str] = MODES) -> str:
    """Solvability / workspace / IK failure / self-collision per method (rows[method][mode] = metrics dict, SI:
    solvability and rates in %, workspace m^3), with the paper's RoboDuet - FB+IK solvability gain beside ours.
    Solvability and workspace appear twice: at the protocol's success thresholds (3 cm / 5 deg) and, where the
    metrics carry them, at RoboDuet's mean D and zeta (``*_at_thr``; the paper's "same error threshold") and by the
    released script's any-step rule (``*_any_step``)."""
    cols = (("solvability", "Solvability (%)", 2), ("workspace", "Workspace (m³)", 4),
            ("solvability_at_thr", "Solvability at mean D, ζ (%)", 2),
            ("workspace_at_thr", "Workspace at mean D, ζ (m³)", 4),
            ("solvability_any_step", "Solvability, any step (%)", 2),
            ("workspace_any_step", "Workspace, any step (m³)", 4),
            ("ik_failure", "IK failure (%)", 2), ("self_collision", "Self-collision (%)", 2))
    header = ["Method"] + [f"{m.capitalize()}: {title}" for m in modes for _, title, _ in cols]
    out = []
    for method, per_mode in rows.items():
        cells = [method]
        for m in modes:
            mm = per_mode.get(m) or {}
            for key, _, dec in cols:
                cells.append(format_mean_std(*as_mean_std(mm.get(key)), decimals=dec))
        out.append(cells)
    lines = [f"Solvability and workspace under the same protocol (paper: RoboDuet's solvability is "
             f"{PAPER_SOLVABILITY_GAIN:.2f} points above FB+IK's). \"at mean D, ζ\": a sample counts when D and ζ "
             "are within RoboDuet's mean errors (a RoboDuet run: its own; a baseline: the thresholds its IK was given) "
             "instead of 3 cm / 5°. \"any step\": within D < 3 cm and ζ < 5° at any step of the measurement window "
             "(the released evaluation script's rule for its workspace points) instead of window means of D and θ.",
             "", _table(header, out)]
    if "RoboDuet" in rows and "FB+IK" in rows:
        for m in modes:
            for key, what in (("solvability", "solvability"), ("solvability_at_thr", "solvability at mean D, ζ")):
                a = as_mean_std((rows["RoboDuet"].get(m) or {}).get(key))[0]
                b = as_mean_std((rows["FB+IK"].get(m) or {}).get(key))[0]
                if a is not None and b is not None:
                    lines.append(f"\n{m.capitalize()}: RoboDuet − FB+IK {what} = {a - b:+.2f} points "
                                 f"(paper {PAPER_SOLVABILITY_GAIN:+.2f}).")
    return "\n".join(lines) + "\n"


def extreme_pose_table_markdown(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Extreme-pose table: per method (results[method] = run_extreme_poses output) self-collision and IK failure
    rates (%) beside the paper's, then the per-pose breakdown; the caption names the repetitions run (its "reps")."""
    rows = []
    for method, r in results.items():
        p = PAPER_EXTREME.get(method, {})
        rows.append([method, format_mean_std(p.get("self_collision"), None), format_mean_std(r["self_collision"], None),
                     format_mean_std(p.get("ik_failure"), None), format_mean_std(r.get("ik_failure"), None),
                     format_mean_std(r["success"], None)])
    reps = sorted({int(r["reps"]) for r in results.values() if "reps" in r})
    each = (f"{reps[0]} repetitions each" if len(reps) == 1 else
            "repetitions each: " + ", ".join(f"{m} {r['reps']}" for m, r in results.items() if "reps" in r)
            if reps else "repetitions each as run")
    md = [f"Self-collision and IK failure rate on the five extreme 6D poses (%, {each}).", "",
          _table(["Method", "Self-collision (paper)", "Self-collision (ours)", "IK failure (paper)",
                  "IK failure (ours)", "Reached (ours)"], rows), ""]
    per = []
    for method, r in results.items():
        for i, p in enumerate(r["poses"], 1):
            per.append([method, str(i), "[" + ", ".join(f"{v:.2f}" for v in p["pose"]) + "]",
                        format_mean_std(p["self_collision"], None), format_mean_std(p.get("ik_failure"), None),
                        format_mean_std(p["success"], None), f"{p['D']:.3f}"])
    md += ["Per pose ([l m, p, y, roll, pitch, yaw rad], yaw frame):", "",
           _table(["Method", "Pose", "Target", "Self-collision (%)", "IK failure (%)", "Reached (%)", "D (m)"], per)]
    return "\n".join(md) + "\n"


def height_transfer_table_markdown(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Transfer-task table: successes per transition and method (results[method] = run_height_transfer output)
    beside the paper's real-world counts."""
    trans = ("0->20", "20->60", "60->100", "100->0")
    header = (["Method"] + [f"{t} (paper)" for t in trans] + [f"{t} (ours)" for t in trans]
              + ["Avg (paper)", "Avg (ours)"])
    rows = []
    for method, r in results.items():
        ours = {row["transition"]: row for row in r["transitions"]}
        paper = PAPER_TRANSFER_TASK.get(method)
        cells = [method]
        cells += [f"{p}/15" for p in paper] if paper else [_DASH] * 4
        cells += [f"{ours[t]['success']}/{ours[t]['trials']}" if t in ours else _DASH for t in trans]
        cells += [f"{sum(paper)}/60" if paper else _DASH, f"{r['success']}/{r['total']}"]
        relaxed = r.get("relaxed_success")
        cells.append(_DASH if relaxed is None else f"{relaxed}/{r['total']}")
        rows.append(cells)
    thr = next((r["relaxed_threshold"] for r in results.values() if "relaxed_threshold" in r), None)
    relaxed_note = (f" \"Avg (ours, relaxed)\" counts a hold at D <= {100 * thr['D_m']:.0f} cm and theta <= "
                    f"{math.degrees(thr['theta_rad']):.0f} deg (our stated looser bar, not a paper figure)."
                    if thr else "")
    text = ("Height-transfer task: successful pick-and-place trials per change in height (cm) at D <= 3 cm and "
            "theta <= 5 deg per hold. The paper's counts are real-world VR-teleoperated grasp successes, which no "
            "fixed pose threshold reproduces; ours are simulated scripted trials on fixed targets (0 and 20 cm point "
            "straight down, beyond the +-60 deg pitch the arm is trained on; the 100 cm target lies at l = 0.87 m, "
            "beyond the 0.70 m range)." + relaxed_note + "\n\n" + _table(header + ["Avg (ours, relaxed)"], rows) + "\n")
    holds = [(m, row) for m, r in results.items() for row in r["transitions"] if "pick_D" in row]
    if holds:
        hrows = [[m, row["transition"], f"{row['pick_D']:.3f}", f"{math.degrees(row['pick_theta']):.1f}",
                  f"{row['place_D']:.3f}", f"{math.degrees(row['place_theta']):.1f}"] for m, row in holds]
        text += ("\nHold-level errors (mean over the trials of the hold-averaged errors):\n\n"
                 + _table(["Method", "transition (cm)", "pick D (m)", "pick theta (deg)", "place D (m)",
                           "place theta (deg)"], hrows) + "\n")
    return text
