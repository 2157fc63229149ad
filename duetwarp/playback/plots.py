"""PNG plots (matplotlib, Agg backend, headless) of training runs, evaluation workspaces and benchmarks.

CLI::

    python -m duetwarp.playback.plots training RUN_DIR --out training.png      # RUN_DIR/metrics.jsonl
    python -m duetwarp.playback.plots workspace EVAL_JSON --out workspace.png  # evaluation JSON with workspace_points
    python -m duetwarp.playback.plots throughput BENCH_JSON --out bench.png    # benchmarks/suite.py JSON

Inputs:

* training: ``metrics.jsonl`` of a run dir, one JSON dict of scalars per iteration with ``iteration``,
  ``loco_reward``, ``arm_reward`` (stage 2 only), ``episode_length_s``, ``stage`` and ``term/<name>``
  (per-step mean of the raw, unweighted reward term).
* workspace: the ``eval.json`` that ``evaluate.py`` writes (``{"results": {robot or "default": result}}``, one
  panel per mode, per robot with --transfer), or one evaluation result whose successful target points (m,
  Cartesian, in the yaw-only base frame 0.38 m above the ground) are listed per mode, either as
  ``{"workspace_points": {mode: [[x, y, z], ...]}}`` or as ``{"modes": {mode: {"workspace_points": [...]}}}``.
* throughput: ``{"meta": {...}, "rows": [{"num_envs": n, "physics": {"steps_per_s": ...}, "env": ...,
  "rollout": ..., "train": ...}]}`` (env steps per second per part).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TRACKING_TERMS: tuple[str, ...] = ("tracking_lin_vel", "tracking_ang_vel", "ee_tracking")
"""Raw tracking reward terms (in [0, 1], higher is better) drawn on the training figure."""
PENALTY_TERMS: tuple[str, ...] = ("collision", "orientation_control", "arm_guidance", "dof_pos_limits")
"""Raw penalty terms (>= 0, lower is better) drawn on the training figure."""
BENCH_PARTS: tuple[str, ...] = ("physics", "env", "rollout", "train")
"""Benchmark parts, one line each on the throughput figure."""


class PlotError(ValueError):
    """An input file is missing or lacks what a plot needs (one-line message)."""


def _pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: str | Path) -> Path:
    """Write a figure to out as PNG (creating the folder) and close it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=100)
    _pyplot().close(fig)
    return out


def _read_json(path: str | Path, what: str) -> Any:
    """Parse a JSON file or raise PlotError naming what it should be."""
    path = Path(path)
    if not path.is_file():
        raise PlotError(f"{what} not found: {path}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlotError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None


def _json_input(obj: str | Path | Mapping[str, Any], what: str) -> tuple[Mapping[str, Any], str]:
    """(parsed object, name for messages) from an already-loaded mapping or a JSON file path."""
    if isinstance(obj, Mapping):
        return obj, what.replace("JSON", "result")
    return _read_json(obj, what), str(obj)


# ------------------------------------------------------------------------------------------ training
def read_metrics(run_dir: str | Path) -> list[dict[str, float]]:
    """Rows of RUN_DIR/metrics.jsonl (or a metrics.jsonl path), sorted by iteration; blank lines skipped."""
    path = Path(run_dir)
    if path.is_dir():
        path = path / "metrics.jsonl"
    if not path.is_file():
        raise PlotError(f"no metrics.jsonl at {path} (is {run_dir} a run directory written by train.py?)")
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            raise PlotError(f"{path}: line {n} is not JSON") from None
        if not isinstance(row, dict) or "iteration" not in row:
            raise PlotError(f"{path}: line {n} has no 'iteration'")
        rows.append(row)
    if not rows:
        raise PlotError(f"{path} is empty")
    return sorted(rows, key=lambda r: r["iteration"])


def _series(rows: list[dict[str, float]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """(iterations, values) of the rows that have a finite value for key."""
    it = [r["iteration"] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    val = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return np.asarray(it, dtype=np.float64), np.asarray(val, dtype=np.float64)


def plot_training(run_dir: str | Path, out: str | Path, title: str | None = None) -> dict[str, Any]:
    """Rewards per policy, episode length and key raw terms vs iteration; returns {'series': [...], 'stage2_at'}."""
    rows = read_metrics(run_dir)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    drawn: list[str] = []
    stage2 = [r["iteration"] for r in rows if r.get("stage") == 2]
    stage2_at = min(stage2) if stage2 else None
    panels = [
        (axes[0, 0], ("loco_reward", "arm_reward"), "mean reward per step [-]", "rewards per policy"),
        (axes[0, 1], ("episode_length_s",), "episode length [s]", "finished episodes"),
        (axes[1, 0], tuple(f"term/{t}" for t in TRACKING_TERMS), "raw term (per-step mean) [-]", "tracking terms"),
        (axes[1, 1], tuple(f"term/{t}" for t in PENALTY_TERMS), "raw term (per-step mean)", "penalty terms"),
    ]
    for ax, keys, ylabel, name in panels:
        any_drawn = False
        for key in keys:
            x, y = _series(rows, key)
            if len(x):
                ax.plot(x, y, label=key.removeprefix("term/"), lw=1.4)
                drawn.append(key)
                any_drawn = True
        if stage2_at is not None:
            ax.axvline(stage2_at, color="0.5", ls="--", lw=1)
        ax.set(ylabel=ylabel, title=name)
        ax.grid(alpha=0.3)
        if any_drawn:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "not logged", transform=ax.transAxes, ha="center", va="center", color="0.4")
    for ax in axes[1]:
        ax.set_xlabel("iteration")
    if not drawn:
        plt.close(fig)
        raise PlotError(f"{run_dir}: metrics.jsonl has none of the plotted keys "
                        f"(loco_reward, episode_length_s, term/...)")
    label = title or str(run_dir)
    if stage2_at is not None:
        label += f"  (dashed: stage 2 from iteration {stage2_at})"
    fig.suptitle(label, fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    return {"series": drawn, "stage2_at": stage2_at, "iterations": len(rows)}


# ------------------------------------------------------------------------------------------ workspace
def workspace_points(result: Mapping[str, Any], source: str = "evaluation JSON") -> dict[str, np.ndarray]:
    """Per-mode (N, 3) successful target points [m] from an evaluation result (either layout, see module doc) or
    from evaluate.py's eval.json (keys "<robot> <mode>" when it holds several robots)."""
    results = result.get("results")
    if isinstance(results, Mapping) and results and "workspace_points" not in result and "modes" not in result:
        out_all: dict[str, np.ndarray] = {}
        for name, res in results.items():
            if not isinstance(res, Mapping):
                raise PlotError(f"{source}: results[{name!r}] is not an evaluation result")
            for mode, arr in workspace_points(res, f"{source} results[{name!r}]").items():
                out_all[mode if len(results) == 1 else f"{res.get('robot', name)} {mode}"] = arr
        return out_all
    found: dict[str, Any] = {}
    top = result.get("workspace_points")
    if isinstance(top, Mapping):
        found.update(top)
    for mode, val in (result.get("modes") or {}).items():
        if isinstance(val, Mapping) and "workspace_points" in val:
            found.setdefault(mode, val["workspace_points"])
    if not found:
        raise PlotError(f"{source} has no 'workspace_points' (neither top-level nor per mode); re-run the "
                        f"evaluation with a version that stores the successful target points")
    out = {}
    for mode, pts in found.items():
        arr = np.asarray(pts, dtype=np.float64)
        if arr.size == 0:
            arr = arr.reshape(0, 3)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise PlotError(f"{source}: workspace_points[{mode!r}] must be a list of [x, y, z], got shape {arr.shape}")
        out[str(mode)] = arr[np.all(np.isfinite(arr), axis=1)]
    return out


def plot_workspace(eval_json: str | Path | Mapping[str, Any], out: str | Path) -> dict[str, dict[str, float]]:
    """3-D scatter of the successful targets with their convex hull, one panel per mode.

    Returns {mode: {'points': n, 'volume': hull volume m^3 (0 if < 4 points or degenerate)}}.
    """
    from duetwarp.tables.metrics import convex_hull_volume

    result, source = _json_input(eval_json, "evaluation JSON")
    pts = workspace_points(result, source)
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    n = len(pts)
    fig = plt.figure(figsize=(5.2 * n, 5.0))
    info: dict[str, dict[str, float]] = {}
    for k, (mode, p) in enumerate(pts.items()):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        vol = convex_hull_volume(p)
        info[mode] = {"points": int(len(p)), "volume": vol}
        if len(p):
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=4, c=p[:, 2], cmap="viridis", alpha=0.7, depthshade=False)
        if vol > 0:
            from scipy.spatial import ConvexHull

            hull = ConvexHull(p)
            tris = [p[s] for s in hull.simplices]
            ax.add_collection3d(Poly3DCollection(tris, alpha=0.12, facecolor="tab:orange", edgecolor="tab:orange",
                                                 linewidths=0.2))
        ax.scatter([0], [0], [0], marker="+", s=60, color="k")  # frame origin (base xy, 0.38 m high)
        ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
        hull_txt = f"hull {vol:.3f} m$^3$" if vol > 0 else "no hull (< 4 points or flat)"
        ax.set_title(f"{mode}: {len(p)} successful targets, {hull_txt}", fontsize=9)
        if len(p):
            lo, hi = p.min(axis=0), p.max(axis=0)
            c, r = 0.5 * (lo + hi), max(0.5 * float(np.max(hi - lo)), 0.05)
            ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r))
    fig.suptitle("EE workspace (yaw-only base frame, origin 0.38 m above the ground; + = origin)", fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    return info


# ------------------------------------------------------------------------------------------ throughput
def throughput_series(bench: Mapping[str, Any],
                      source: str = "benchmark JSON") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{part: (num_envs, steps_per_s)} sorted by env count, for each part present in the rows."""
    rows = bench.get("rows") if isinstance(bench, Mapping) else None
    if not rows:
        raise PlotError(f"{source} has no 'rows' (expected the JSON written by benchmarks/suite.py)")
    out = {}
    for part in BENCH_PARTS:
        pairs = sorted((float(r["num_envs"]), float(r[part]["steps_per_s"])) for r in rows
                       if isinstance(r.get(part), Mapping) and "steps_per_s" in r[part] and "num_envs" in r)
        if pairs:
            out[part] = (np.array([a for a, _ in pairs]), np.array([b for _, b in pairs]))
    if not out:
        raise PlotError(f"{source}: no row has a part with 'steps_per_s' ({', '.join(BENCH_PARTS)})")
    return out


def plot_throughput(bench_json: str | Path | Mapping[str, Any],
                    out: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Env steps/s vs env count (log x), one line per part; returns the plotted series."""
    bench, source = _json_input(bench_json, "benchmark JSON")
    series = throughput_series(bench, source)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for part, (x, y) in series.items():
        ax.plot(x, y / 1e6, marker="o", label=part)
    ax.set_xscale("log", base=2)
    ticks = sorted({float(v) for x, _ in series.values() for v in x})
    ax.set_xticks(ticks, [f"{int(t)}" if float(t).is_integer() else f"{t:g}" for t in ticks])
    ax.minorticks_off()
    ax.set(xlabel="parallel envs", ylabel="env steps per second [millions]", ylim=(0, None))
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    meta = bench.get("meta", {}) if isinstance(bench, Mapping) else {}
    bits = [str(meta[k]) for k in ("device", "robot", "date") if k in meta]
    ax.set_title("throughput" + (f" ({', '.join(bits)})" if bits else ""), fontsize=10)
    fig.tight_layout()
    _save(fig, out)
    return series


# ------------------------------------------------------------------------------------------ CLI
def main(argv: Sequence[str] | None = None) -> int:
    """CLI: training | workspace | throughput; 0 on success, 2 with a one-line 'error:' message."""
    from duetwarp.cli import CliError, Parser, add_verbose, check_output_file, print_error

    p = Parser(prog="python -m duetwarp.playback.plots", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="kind", required=True, parser_class=Parser)
    for kind, arg, hlp in (("training", "run_dir", "run directory with metrics.jsonl"),
                           ("workspace", "eval_json", "eval.json of evaluate.py (or a result with workspace_points)"),
                           ("throughput", "bench_json", "benchmark JSON of benchmarks/suite.py")):
        s = sub.add_parser(kind, help=hlp)
        s.add_argument(arg, help=hlp)
        s.add_argument("--out", required=True, help="output PNG (checked before the plot is made)")
        add_verbose(s)
    args = p.parse_args(argv)
    try:
        check_output_file(args.out, "--out")
        if args.kind == "training":
            res = plot_training(args.run_dir, args.out)
            print(f"wrote {args.out}: {res['iterations']} iterations, {len(res['series'])} series")
        elif args.kind == "workspace":
            res = plot_workspace(args.eval_json, args.out)
            parts = ", ".join(f"{m}: {v['points']} points, hull {v['volume']:.4f} m^3" for m, v in res.items())
            print(f"wrote {args.out}: {parts}")
        else:
            res = plot_throughput(args.bench_json, args.out)
            print(f"wrote {args.out}: parts {', '.join(res)}")
    except (PlotError, CliError) as exc:
        return print_error(exc)
    return 0


__all__ = ["PlotError", "read_metrics", "plot_training", "workspace_points", "plot_workspace",
           "throughput_series", "plot_throughput", "main"]

if __name__ == "__main__":
    raise SystemExit(main())
