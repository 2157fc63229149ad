"""Learning curve of a chunked GPU training run, measured with the paper's evaluation protocol.

Each chunk folder (written by one `lab/device/train_chunk.sh` call) holds `progress.json` (iteration, stage,
env steps, cumulative training time, device) and `eval/eval.json` (evaluate.py on that chunk's lean
checkpoint). This script gathers them into `progress.md` (one table row per chunk, the paper's numbers
beside; θ is the pointing error and success the share within 3 cm / 5°, the workspace's criterion) and
`progress.png` (D, zeta, survival, workspace and move-mode velocity errors against env-steps and against
training minutes):

    python lab/device/training_progress.py benchmarks/results/training_go1_arx5_2026-12-16 [--fit chunk11:chunk17]

A run that continues another's line (the main line since 2026-12-25 took the original-recipe run's chunk01-12
and that run's side run rot_chunk13-15) names those chunks in its `landing.json`, ``"earlier": [{"label":
"original", "folder": "../training_go1_arx5_original_2026-12-24", "chunks": ["chunk01", ...]}, ...]`` (folder
relative to the run's): they come first in the table and the plot, named ``label/chunkNN``, so the curve covers the
whole line.

Below the table, `progress.md` gets the trend of D and zeta: least-squares lines in env-steps over runs of
chunks (by default the last 3 and the last 7; `--fit FIRST:LAST` names others), with the slope per 100 M
env-steps, the value each line gives at the paper's budget (`--budget`, 4,915 M env-steps: 50,000 iterations of
4096 envs x 24 steps) and the env-steps at which it would reach the paper's value. Env-steps, not iterations,
because a run may change its env count between chunks (the env-count A/B of 2026-12-24 tried continuing the
original-recipe run at 16,384 envs), and an iteration then stands for other samples. The per-chunk values swing (~0.01 rad in zeta
between checkpoints late in training), so a slope over few chunks is rough; the table gives the residual spread
beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from duetwarp.deployment.ship import ShipError, earlier_chunk_dirs
from duetwarp.tables.paper_results import paper_ablation_si

COLUMNS: tuple[tuple[str, str, str, float], ...] = (
    # (metric key, mode, header, scale to the table's unit)
    ("D", "still", "D still [m]", 1.0),
    ("D", "move", "D move [m]", 1.0),
    ("zeta", "still", "ζ still [rad]", 1.0),
    ("zeta", "move", "ζ move [rad]", 1.0),
    ("survival", "still", "surv. still [%]", 1.0),
    ("survival", "move", "surv. move [%]", 1.0),
    ("theta", "still", "θ still [rad]", 1.0),
    ("theta", "move", "θ move [rad]", 1.0),
    ("success", "still", "succ. still [%]", 1.0),
    ("success", "move", "succ. move [%]", 1.0),
    # D, ζ and θ average the samples without self-collision (the evaluation's rule), so a falling self-collision share
    # adds hard targets to those means: read them beside it
    ("self_collision", "still", "self-coll. still [%]", 1.0),
    ("self_collision", "move", "self-coll. move [%]", 1.0),
    ("workspace", "still", "WS still [m³]", 1.0),
    ("workspace", "move", "WS move [m³]", 1.0),
    ("vx", "move", "v_x move [m/s]", 1.0),
    ("vy", "move", "v_y move [m/s]", 1.0),
    ("wz", "move", "ω_z move [rad/s]", 1.0),
)
"""Table/plot columns: metric of eval.json, mode, header with unit, scale."""


def _chunk_row(d: Path, name: str) -> dict[str, Any] | None:
    """The row of one chunk folder (None without both progress.json and eval/eval.json)."""
    prog, ev = d / "progress.json", d / "eval" / "eval.json"
    if not (prog.is_file() and ev.is_file()):
        return None
    p = json.loads(prog.read_text())
    ev_d = json.loads(ev.read_text())
    modes = ev_d["results"]["default"]["modes"]
    row = {"chunk": name, **p, "eval_samples": (ev_d.get("config") or {}).get("samples")}
    for key, mode, _, scale in COLUMNS:
        row[f"{key}_{mode}"] = float(modes[mode][key][0]) * scale if key in modes[mode] else float("nan")
    return row


def earlier_chunks(root: Path) -> list[dict[str, Any]]:
    """The rows of the chunks root's landing.json names under "earlier" (another run's line this one continues), in
    its order, each named label/chunk (duetwarp.deployment.ship.earlier_chunk_dirs reads the file); ValueError for
    a malformed entry or a named chunk that has no progress.json and eval/eval.json."""
    try:
        dirs = earlier_chunk_dirs(root)
    except ShipError as exc:
        raise ValueError(str(exc)) from None
    rows = []
    for label, folder in dirs:
        row = _chunk_row(folder, label)
        if row is None:
            raise ValueError(f"{root / 'landing.json'}: earlier chunk {folder} has no progress.json and eval/eval.json")
        rows.append(row)
    return rows


def read_chunks(root: Path) -> list[dict[str, Any]]:
    """One row per chunk folder under root (sorted by name) that has both progress.json and eval/eval.json, after
    the earlier chunks its landing.json names (earlier_chunks)."""
    rows = earlier_chunks(root)
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        row = _chunk_row(d, d.name)
        if row is not None:
            rows.append(row)
    return rows


def paper_row() -> dict[str, float]:
    """The paper's RoboDuet numbers in the same columns (NaN where the paper has none)."""
    out = {}
    for key, mode, _, _ in COLUMNS:
        try:
            out[f"{key}_{mode}"] = float(paper_ablation_si(mode, "RoboDuet", key)[0])
        except KeyError:
            out[f"{key}_{mode}"] = float("nan")
    return out


def markdown(rows: list[dict[str, Any]]) -> str:
    """The progress table (one row per chunk, then the paper's RoboDuet row). "train [min]" is the run's cumulative
    training wall time; "GPU share" the fraction of the GPU its chunk had (progress.json's gpu_share: 1 / the arms of
    a lab/device/ab_chunk.sh call, 1 alone; blank where the chunk's file predates it); "eval samples" the chunk's
    evaluation's samples per mode (its eval.json config)."""
    head = ["chunk", "device", "envs", "iteration", "stage", "env-steps [M]", "train [min]", "GPU share",
            "eval samples"] + [c[2] for c in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        share, n_eval = r.get("gpu_share"), r.get("eval_samples")
        cells = [r["chunk"], r.get("device", "?"), str(r.get("num_envs", "?")), str(r["iteration"]), str(r["stage"]),
                 f"{r['env_steps'] / 1e6:.0f}", f"{r['train_seconds'] / 60:.1f}",
                 "" if share is None else f"{float(share):.2f}", "" if n_eval is None else f"{int(n_eval):,}"]
        cells += ["" if r[f"{k}_{m}"] != r[f"{k}_{m}"] else f"{r[f'{k}_{m}']:.3f}" for k, m, _, _ in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    p = paper_row()
    lines.append("| paper (RoboDuet) | | 4096 | 50000 | 2 | 4915 | | | 200,000 | " + " | ".join(
        "" if p[f"{k}_{m}"] != p[f"{k}_{m}"] else f"{p[f'{k}_{m}']:.3f}" for k, m, _, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


TREND_COLUMNS: tuple[str, ...] = ("zeta_still", "zeta_move", "D_still", "D_move")
"""Row keys whose trend is fitted (rad, rad, m, m): errors, lower is better."""


def fit_span(rows: list[dict[str, Any]], first: str, last: str) -> list[dict[str, Any]]:
    """The rows from chunk `first` to chunk `last` (names, inclusive, in table order); ValueError naming a missing
    chunk, or if the span holds fewer than two chunks."""
    names = [r["chunk"] for r in rows]
    for n in (first, last):
        if n not in names:
            raise ValueError(f"--fit: no chunk {n} with progress.json and eval/eval.json")
    i, j = names.index(first), names.index(last)
    if j - i < 1:
        raise ValueError(f"--fit {first}:{last}: a fit needs two chunks or more, in table order")
    return rows[i:j + 1]


PAPER_BUDGET_M: float = 50000 * 4096 * 24 / 1e6
"""The paper's training budget [M env-steps]: 50,000 iterations of 4096 envs x 24 steps (4,915 M)."""


def trend(rows: list[dict[str, Any]], key: str, budget_m: float, target: float) -> dict[str, float]:
    """Least-squares line of rows[key] (a lower-is-better error: TREND_COLUMNS) against env-steps [M]: slope per
    100 M env-steps, the residual RMS, the value at budget_m and the env-steps [M] past the last chunk where the
    falling line comes down to target (NaN if none: the line rises or is flat, so it only meets a target it is
    already below by getting worse, or it met the target before the last chunk)."""
    import numpy as np

    x = np.array([r["env_steps"] / 1e6 for r in rows], dtype=float)  # [M env-steps]
    y = np.array([r[key] for r in rows], dtype=float)
    ok = np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2 or np.ptp(x) == 0:
        return {"slope_per_100m": float("nan"), "rms": float("nan"), "at_end": float("nan"), "reach": float("nan")}
    slope, icpt = np.polyfit(x, y, 1)
    rms = float(np.sqrt(np.mean((y - (slope * x + icpt)) ** 2)))
    reach = (target - icpt) / slope if slope < 0 else float("nan")
    if not reach > x[-1]:  # the line met the target before the last chunk, or does not fall
        reach = float("nan")
    return {"slope_per_100m": float(slope * 100.0), "rms": rms, "at_end": float(slope * budget_m + icpt),
            "reach": float(reach)}


def trend_markdown(rows: list[dict[str, Any]], spans: list[tuple[str, str]], budget_m: float) -> str:
    """The trend table: one row per (span, metric)."""
    p = paper_row()
    lines = [f"Trend (least-squares line in env-steps; value at {budget_m:,.0f} M env-steps, and where the line "
             "meets the paper's):", "",
             "| chunks | env-steps [M] | metric | slope per 100 M env-steps | residual RMS | at the budget "
             "| paper | reaches the paper at env-steps [M] |", "|---|---|---|---|---|---|---|---|"]
    for first, last in spans:
        span = fit_span(rows, first, last)
        for key in TREND_COLUMNS:
            t = trend(span, key, budget_m, p[key])
            reach = "–" if t["reach"] != t["reach"] else f"{t['reach']:,.0f}"
            lines.append(f"| {first}-{last} | {span[0]['env_steps'] / 1e6:.0f}-{span[-1]['env_steps'] / 1e6:.0f} | "
                         f"{key} | {t['slope_per_100m']:+.4f} | {t['rms']:.4f} | {t['at_end']:.3f} | {p[key]:.3f} | "
                         f"{reach} |")
    return "\n".join(lines) + "\n"


def default_spans(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """The last 3 and the last 7 chunks (as far as there are chunks; a span needs two)."""
    if len(rows) < 2:
        return []
    spans = []
    for k in (3, 7):
        span = (rows[max(0, len(rows) - k)]["chunk"], rows[-1]["chunk"])
        if span not in spans:
            spans.append(span)
    return spans


def plot(rows: list[dict[str, Any]], out: Path) -> None:
    """progress.png: one panel per metric family, against env-steps [M] (top row) and cumulative training minutes
    (bottom row: the GPU-minutes the chunks' training took), paper values dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_x = (("env-steps [M]", [r["env_steps"] / 1e6 for r in rows]),
              ("training time [min]", [r["train_seconds"] / 60 for r in rows]))
    p = paper_row()
    panels = (("D [m]", ("D",)), ("ζ [rad]", ("zeta",)), ("survival [%]", ("survival",)),
              ("workspace [m³]", ("workspace",)), ("velocity error (move)", ("vx", "vy", "wz")))
    fig, grid = plt.subplots(len(axes_x), len(panels), figsize=(4 * len(panels), 3.2 * len(axes_x)), squeeze=False)
    for (xlabel, x), row_axes in zip(axes_x, grid):
        for ax, (title, keys) in zip(row_axes, panels):
            for key in keys:
                modes = ("move",) if key in ("vx", "vy", "wz") else ("still", "move")
                for mode in modes:
                    name = f"{key}_{mode}"
                    line, = ax.plot(x, [r[name] for r in rows], "o-", label=f"{key} {mode}")
                    if p[name] == p[name]:
                        ax.axhline(p[name], ls="--", lw=0.8, color=line.get_color())
            ax.set_title(title)
            ax.set_xlabel(xlabel)
            ax.legend(fontsize=7)
    fig.suptitle("RoboDuet go1_arx5: paper-protocol evaluation per training chunk (dashed: paper)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Write progress.md and progress.png into the run's results folder."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="folder with one subfolder per chunk")
    ap.add_argument("--fit", action="append", default=[], metavar="FIRST:LAST",
                    help="chunks (folder names, inclusive) to fit a trend line over; repeatable "
                         "(default: the last 3 and the last 7)")
    ap.add_argument("--budget", type=float, default=PAPER_BUDGET_M,
                    help="env-steps [M] at which the trend lines are read off (default: the paper's 4,915 M)")
    args = ap.parse_args(argv)
    if not args.root.is_dir():
        print(f"error: {args.root} is not a folder", file=sys.stderr)
        return 2
    try:
        rows = read_chunks(args.root)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: no chunk folder with progress.json and eval/eval.json under {args.root}", file=sys.stderr)
        return 2
    try:
        spans = [tuple(f.split(":")) for f in args.fit] or default_spans(rows)
        if any(len(sp) != 2 for sp in spans):
            raise ValueError("--fit takes FIRST:LAST (two chunk folder names)")
        text = markdown(rows) + ("\n" + trend_markdown(rows, spans, args.budget) if spans else "")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    (args.root / "progress.md").write_text(text)
    plot(rows, args.root / "progress.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
