"""Learning curve of a chunked GPU training run, measured with the paper's evaluation protocol.

Each chunk folder (written by one `benchmarks/train_chunk.sh` call) holds `progress.json` (iteration, stage,
env steps, cumulative training time, device) and `eval/eval.json` (evaluate.py on that chunk's lean
checkpoint). This script gathers them into `progress.md` (one table row per chunk, the paper's numbers
beside; θ is the pointing error and success the share within 3 cm / 5°, the workspace's criterion) and
`progress.png` (D, zeta, survival, workspace and move-mode velocity errors against training
minutes):

    python benchmarks/training_progress.py benchmarks/results/training_go1_arx5_2026-12-16
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from duetwarp.paper_results import paper_ablation_si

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
    ("workspace", "still", "WS still [m³]", 1.0),
    ("workspace", "move", "WS move [m³]", 1.0),
    ("vx", "move", "v_x move [m/s]", 1.0),
    ("vy", "move", "v_y move [m/s]", 1.0),
    ("wz", "move", "ω_z move [rad/s]", 1.0),
)
"""Table/plot columns: metric of eval.json, mode, header with unit, scale."""


def read_chunks(root: Path) -> list[dict[str, Any]]:
    """One row per chunk folder under root (sorted by name) that has both progress.json and eval/eval.json."""
    rows = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        prog, ev = d / "progress.json", d / "eval" / "eval.json"
        if not (prog.is_file() and ev.is_file()):
            continue
        p = json.loads(prog.read_text())
        modes = json.loads(ev.read_text())["results"]["default"]["modes"]
        row = {"chunk": d.name, **p}
        for key, mode, _, scale in COLUMNS:
            row[f"{key}_{mode}"] = float(modes[mode][key][0]) * scale if key in modes[mode] else float("nan")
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
    """The progress table (one row per chunk, then the paper's RoboDuet row)."""
    head = ["chunk", "device", "iteration", "stage", "env-steps [M]", "train [min]"] + [c[2] for c in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["chunk"], r.get("device", "?"), str(r["iteration"]), str(r["stage"]),
                 f"{r['env_steps'] / 1e6:.0f}", f"{r['train_seconds'] / 60:.1f}"]
        cells += ["" if r[f"{k}_{m}"] != r[f"{k}_{m}"] else f"{r[f'{k}_{m}']:.3f}" for k, m, _, _ in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    p = paper_row()
    lines.append("| paper (RoboDuet) | | 50000 | 2 | 4915 | | " + " | ".join(
        "" if p[f"{k}_{m}"] != p[f"{k}_{m}"] else f"{p[f'{k}_{m}']:.3f}" for k, m, _, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], out: Path) -> None:
    """progress.png: one panel per metric family against cumulative training minutes, paper values dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r["train_seconds"] / 60 for r in rows]
    p = paper_row()
    panels = (("D [m]", ("D",)), ("ζ [rad]", ("zeta",)), ("survival [%]", ("survival",)),
              ("workspace [m³]", ("workspace",)), ("velocity error (move)", ("vx", "vy", "wz")))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.4))
    for ax, (title, keys) in zip(axes, panels):
        for key in keys:
            modes = ("move",) if key in ("vx", "vy", "wz") else ("still", "move")
            for mode in modes:
                name = f"{key}_{mode}"
                line, = ax.plot(t, [r[name] for r in rows], "o-", label=f"{key} {mode}")
                if p[name] == p[name]:
                    ax.axhline(p[name], ls="--", lw=0.8, color=line.get_color())
        ax.set_title(title)
        ax.set_xlabel("training time [min]")
        ax.legend(fontsize=7)
    fig.suptitle("RoboDuet go1_arx5: paper-protocol evaluation per training chunk (dashed: paper)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Write progress.md and progress.png into the run's results folder."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="folder with one subfolder per chunk")
    args = ap.parse_args(argv)
    if not args.root.is_dir():
        print(f"error: {args.root} is not a folder", file=sys.stderr)
        return 2
    rows = read_chunks(args.root)
    if not rows:
        print(f"error: no chunk folder with progress.json and eval/eval.json under {args.root}", file=sys.stderr)
        return 2
    (args.root / "progress.md").write_text(markdown(rows))
    plot(rows, args.root / "progress.png")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
