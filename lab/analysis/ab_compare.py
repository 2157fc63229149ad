"""An A/B of training recipes side by side: per-chunk evaluations, the cooperation probe, learning curves.

Each arm is a folder of chunk folders (`c1`, `c2`, ... or `chunk01`, ...: one `lab/device/train_chunk.sh` output
each, in training order) holding `progress.json`, `eval/eval.json` (the paper's protocol on that chunk's lean
checkpoint), `metrics.jsonl` (the run's every-iteration metrics; a resumed chunk's file repeats the earlier rows),
and optionally `lean.pt`. This script lands the arms in one result folder and writes what decides the A/B:

    python lab/analysis/ab_compare.py --arm paper=/tmp/ab/paper --arm original=/tmp/ab/original \\
        --out benchmarks/results/ab_recipe_h200_2026-12-24 [--probe] [--height-transfer] [--metrics-every 5]

- `summary.md`: per arm and chunk, env-steps, D [m], zeta [rad], survival and self-collision [%] in both modes
  (20,000-sample evaluations, still / move); the step from each chunk to the next (the checkpoint-to-checkpoint
  swing the difference between the arms has to beat); each later arm against the first at equal env-steps (the first
  arm's values interpolated between its chunks: arms from other calls land at other env-steps), or with `--at
  train-minutes` at equal training minutes (an env-count A/B, whose arms share one GPU and differ in env-steps per
  minute), with `--env-steps-offset NAME=M` adding M million env-steps to an arm whose run's counter leaves them out
  (a `--init-loco-from` run's loco prior, for the ablation table at equal env-steps); the low targets' D and
  self-collision of each arm's last chunk when it holds the per-sample arrays (`evaluate.py --per-sample`), and
  then each later arm against the first on their common samples chunk by chunk (D, ζ, pitch gain); with
  `--height-transfer`, the height-transfer scenario of each last chunk (successes strict and relaxed, hold D);
  and, with `--probe`, the guidance probe of each arm's last chunk (`guidance_probe.py`: base pitch [rad] and height
  [m] per target latitude) with its cooperation slope, base pitch for the lowest target minus base pitch for the
  highest (0 for a body that ignores the target's height).
- `curves.png`: zeta and D of the evaluations, and training curves (the EE-tracking reward term, the guidance
  noise `arm/std_tanh`) against env-steps; with `--probe`, `probe.png`: base pitch and height against target height.
- `<arm>/<chunk>/`: each chunk's progress.json, eval.json, table.md, logs and any markdown analysis already in the
  chunk folder (guidance probe, error breakdown, height transfer); `<arm>/metrics_every<N>.jsonl.gz`: every N-th
  iteration of the last chunk's metrics (docs/RESULTS_POLICY.md: no file above 1 MiB). No checkpoint is copied.

It refuses an existing output folder (nothing is overwritten).
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

METRICS: tuple[tuple[str, str, float, str], ...] = (
    # (eval key, header, scale, format)
    ("D", "D [m]", 1.0, "{:.3f}"),
    ("zeta", "ζ [rad]", 1.0, "{:.3f}"),
    ("survival", "survival [%]", 1.0, "{:.2f}"),
    ("self_collision", "self-collision [%]", 1.0, "{:.1f}"),
)
"""Evaluation metrics of the summary table, each as still / move."""

AXES: dict[str, tuple[str, str, float]] = {
    "env-steps": ("env_steps", "env-steps [M]", 1e-6),
    "train-minutes": ("train_seconds", "training minutes", 1.0 / 60.0),
}
"""What the arms are matched on (`--at`): {name: (progress.json key, label, scale to the label's unit)}. Training
minutes are the run's own `train_seconds` (a checkpoint's count carries on through --init-from and --resume): equal
GPU-minutes for arms that shared one GPU in the same calls, as an env-count A/B needs."""

MODES: tuple[str, ...] = ("still", "move")
"""Evaluation modes (docs/CONVENTIONS.md)."""

COPIED: tuple[str, ...] = ("progress.json", "train.log", "chunk.log", "eval.log")
"""Files of a chunk folder landed as they are (besides eval/eval.json, eval/table.md and *.md)."""


def chunk_dirs(arm_dir: Path) -> list[Path]:
    """An arm's chunk folders in training order (by their progress.json's iteration); ValueError when none."""
    dirs = [d for d in arm_dir.iterdir() if d.is_dir() and (d / "progress.json").is_file()]
    if not dirs:
        raise ValueError(f"{arm_dir}: no chunk folders (subfolders with progress.json)")
    return sorted(dirs, key=lambda d: json.loads((d / "progress.json").read_text())["iteration"])


def read_chunk(d: Path) -> dict[str, Any]:
    """One chunk: its name, progress.json fields and the evaluation's per-mode metric means (None: no eval)."""
    prog = json.loads((d / "progress.json").read_text())
    ev = d / "eval" / "eval.json"
    modes = None
    if ev.is_file():
        res = json.loads(ev.read_text())["results"]["default"]["modes"]
        modes = {m: {k: float(v[0]) for k, v in res[m].items()} for m in MODES if m in res}
    return {"name": d.name, "iteration": int(prog["iteration"]), "env_steps": int(prog["env_steps"]),
            "train_seconds": float(prog.get("train_seconds", 0.0)), "device": prog.get("device", ""), "modes": modes}


def cooperation_slope(rows: list[dict[str, float]]) -> float:
    """Base pitch [rad] for the lowest probed target minus that for the highest (positive: the body pitches nose
    down for low targets and up for high ones, as RoboDuet's cooperation does; 0: the body ignores the height)."""
    lo = min(rows, key=lambda r: r["h"])
    hi = max(rows, key=lambda r: r["h"])
    return lo["pitch"] - hi["pitch"]


END_SLACK: float = 0.005
"""How far past an end of the first arm's range (a fraction of that end's value) a chunk still counts as at that end:
chunks cut by the same `--max-minutes` end a second or so apart (35.87 vs 35.88 training minutes), and a chunk that
ends 0.8 s after the reference's last one is the same point in time, not outside the range."""


def interpolate(xs: list[float], ys: list[float], x: float, slack: float = 0.0) -> float | None:
    """ys at x by linear interpolation over increasing xs; None outside [xs[0], xs[-1]] widened at each end by
    ``slack`` × |that end| (a point in the widening takes the end's value)."""
    if not xs or x < xs[0] - slack * abs(xs[0]) or x > xs[-1] + slack * abs(xs[-1]):
        return None
    x = min(max(x, xs[0]), xs[-1])
    for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
        if x0 <= x <= x1:
            return y0 if x1 == x0 else y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return ys[-1]  # a single point, x == xs[0]


def matched_differences(arms: dict[str, list[dict[str, Any]]], at: str = "env-steps",
                        ) -> list[tuple[str, str, float, dict, dict]]:
    """Each later arm's evaluated chunks against the first arm at the same ``at`` (a key of AXES: env-steps or
    training minutes): (arm, chunk, x in the axis' unit, {mode: Δζ [rad]}, {mode: ΔD [m]}), the first arm's values
    interpolated between its chunks; chunks outside its range (widened by END_SLACK) are left out."""
    key, _, scale = AXES[at]
    names = list(arms)
    ref = [c for c in arms[names[0]] if c["modes"] is not None]
    xs = [c[key] for c in ref]
    out = []
    for arm in names[1:]:
        for c in arms[arm]:
            if c["modes"] is None:
                continue
            dz, dd = {}, {}
            for m in MODES:
                z = interpolate(xs, [r["modes"][m]["zeta"] for r in ref], c[key], END_SLACK)
                d = interpolate(xs, [r["modes"][m]["D"] for r in ref], c[key], END_SLACK)
                if z is None or d is None:
                    break
                dz[m], dd[m] = c["modes"][m]["zeta"] - z, c["modes"][m]["D"] - d
            else:
                out.append((arm, c["name"], c[key] * scale, dz, dd))
    return out


LOW_BANDS: tuple[str, ...] = ("< 0.0", "[0.0, 0.1)")
"""Target-height bands of error_breakdown.height_breakdown reported as "low targets" (height above the ground [m])."""


def per_sample_arrays(chunk_dir: Path, mode: str) -> dict[str, Any] | None:
    """A chunk's per-sample arrays of one mode (eval/samples_*_<mode>.npz, written by evaluate.py --per-sample) as
    {name: array}; None when the chunk has none."""
    import numpy as np

    files = sorted((chunk_dir / "eval").glob(f"samples_*_{mode}.npz"))
    if not files:
        return None
    with np.load(files[0]) as z:
        return {k: z[k] for k in z.files}


def low_targets(chunk_dir: Path, frame_height: float) -> dict[str, dict[str, dict[str, float]]] | None:
    """{mode: {band: height_breakdown row}} of a chunk's per-sample arrays for the LOW_BANDS; None when the chunk has
    none."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from error_breakdown import height_breakdown

    out: dict[str, dict[str, dict[str, float]]] = {}
    for m in MODES:
        z = per_sample_arrays(chunk_dir, m)
        if z is not None:
            rows = dict(height_breakdown(z, frame_height))
            out[m] = {band: rows[band] for band in LOW_BANDS}
    return out or None


def common_samples(dirs: dict[str, list[Path]]) -> list[tuple[str, str, str, dict[str, float], float, float]]:
    """Each later arm against the first on the samples neither counts as self-collided, chunk by chunk of the same
    name where both hold the per-sample arrays (evaluate.py --per-sample draws the same targets at a given --samples
    and seed): [(arm, chunk, mode, error_breakdown.common_sample_means(arm, first), the arm's pitch gain, the first
    arm's pitch gain)], the gains within the training ranges (error_breakdown.axis_gains, NaN where the arrays
    have no final EE pose). Chunks of other target sets are left out."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from error_breakdown import GAIN_AXES, axis_gains, common_sample_means

    def pitch_gain(z: dict[str, Any]) -> float:
        if "final_rot" not in z:
            return float("nan")
        rows = dict((label, g) for label, _, g in axis_gains(z))
        return float(rows["within the training ranges"][GAIN_AXES.index("pitch")])

    names = list(dirs)
    first = {d.name: d for d in dirs[names[0]]}
    out = []
    for arm in names[1:]:
        for d in dirs[arm]:
            if d.name not in first:
                continue
            for m in MODES:
                z, ref = per_sample_arrays(d, m), per_sample_arrays(first[d.name], m)
                if z is None or ref is None:
                    continue
                try:
                    c = common_sample_means(z, ref)
                except ValueError:
                    continue
                out.append((arm, d.name, m, c, pitch_gain(z), pitch_gain(ref)))
    return out


def height_transfer(lean: Path, out: Path, *, device: str, trials: int) -> dict[str, Any]:
    """evaluate.py --scenario height_transfer on a lean checkpoint (a subprocess, into `out`): its RoboDuet result
    (success / total at 3 cm / 5 deg, relaxed_success, per-transition hold errors). RuntimeError when it fails."""
    import subprocess

    cmd = [sys.executable, str(REPO / "evaluate.py"), "--checkpoint", str(lean), "--scenario", "height_transfer",
           "--trials", str(trials), "--device", device, "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"height transfer of {lean} failed (rc {r.returncode}): {tail}")
    return json.loads((out / "eval.json").read_text())["results"]["RoboDuet"]


COMMAND_RESPONSE = "command response (+0.3 vs -0.2 rad)"
"""--channels column: guidance_probe.command_response with its default commands (+0.3, -0.2 rad) [rad]; 0.5 for a
loco that follows its pitch command exactly, 0 for one that ignores it."""


TRAINING_TERMS: tuple[tuple[str, str], ...] = (
    ("term/arm_guidance", "body pitch and roll from the guidance command, L1 [rad]"),
    ("term/orientation_control", "orientation_control (squared) [rad²]"),
    ("term/ee_tracking", "EE-tracking reward term"),
)
"""Training metrics the summary gives per chunk (mean over the chunk's last ``TRAINING_WINDOW`` iterations): how far
the body stays from the pitch / roll the arm commands (the loco's command following, whatever the reward weights),
and the EE-tracking term."""
TRAINING_WINDOW = 100
"""Iterations averaged for each chunk's training metrics (the last ones before the chunk's checkpoint)."""


def training_means(rows: list[dict[str, Any]], chunks: list[dict[str, Any]], key: str,
                   window: int = TRAINING_WINDOW) -> list[float | None]:
    """Per chunk, the mean of metrics ``key`` over the stage-2 rows of its last ``window`` iterations (iteration in
    (chunk iteration - window, chunk iteration]); None where no such row holds the key."""
    out: list[float | None] = []
    for c in chunks:
        vals = [float(r[key]) for r in rows if c["iteration"] - window < int(r.get("iteration", -1)) <= c["iteration"]
                and r.get("stage", 2) == 2 and key in r]
        out.append(sum(vals) / len(vals) if vals else None)
    return out


KL_SPIKE = 0.1
"""A PPO update's mean KL above this counts as a spike (10x the adaptive lr's 0.01 target)."""
LR_FLOOR = 1e-5
"""The adaptive lr's lower bound (PPO lr_bounds[0]); an iteration whose lr is within 1 % of it counts as at the floor."""
HEALTH_POLICIES: tuple[str, ...] = ("loco", "arm")
"""Learners the health table reads (metrics keys ``<policy>/kl``, ``<policy>/lr``)."""


def learner_health(rows: list[dict[str, Any]], chunks: list[dict[str, Any]]) -> list[dict[str, float] | None]:
    """Per chunk, over its own stage-2 iterations (after the previous chunk's iteration; the first chunk from the
    rows' first iteration on): per policy in HEALTH_POLICIES the share of iterations whose mean KL exceeds KL_SPIKE
    (``<p>_spike``), the share whose lr sits at LR_FLOOR (``<p>_floor``), the largest KL (``<p>_max``), and the
    iteration count (``n``); None for a chunk without such rows."""
    out: list[dict[str, float] | None] = []
    prev = min((int(r.get("iteration", 0)) for r in rows), default=1) - 1
    for c in chunks:
        own = [r for r in rows if prev < int(r.get("iteration", -1)) <= c["iteration"] and r.get("stage", 2) == 2]
        prev = c["iteration"]
        if not own:
            out.append(None)
            continue
        h: dict[str, float] = {"n": float(len(own))}
        for p in HEALTH_POLICIES:
            kl = [float(r[f"{p}/kl"]) for r in own if f"{p}/kl" in r]
            lr = [float(r[f"{p}/lr"]) for r in own if f"{p}/lr" in r]
            if kl:
                h[f"{p}_spike"] = sum(k > KL_SPIKE for k in kl) / len(kl)
                h[f"{p}_max"] = max(kl)
            if lr:
                h[f"{p}_floor"] = sum(x <= LR_FLOOR * 1.01 for x in lr) / len(lr)
        out.append(h)
    return out


def summary_markdown(arms: dict[str, list[dict[str, Any]]], probes: dict[str, list[dict[str, float]]],
                     lows: dict[str, dict[str, dict[str, dict[str, float]]]] | None = None,
                     transfers: dict[str, dict[str, Any]] | None = None,
                     channels: dict[str, dict[str, float]] | None = None,
                     metrics: dict[str, list[dict[str, Any]]] | None = None,
                     responses: dict[str, list[float | None]] | None = None, at: str = "env-steps",
                     offsets: dict[str, float] | None = None,
                     commons: list[tuple[str, str, str, dict[str, float], float, float]] | None = None) -> str:
    """The A/B's summary: per-chunk evaluation rows, chunk-to-chunk steps, the arms at equal env-steps, the training
    metrics of ``TRAINING_TERMS`` per chunk (``metrics``: {arm: its last chunk's metrics rows}), the low targets' D
    (``lows``: {arm: low_targets(...)} of its last chunk), the probe table and (``channels``: {arm: {condition:
    cooperation slope}}) the slope with each channel cut (guidance_probe.CHANNELS), and (``responses``: {arm: one
    command response [rad] or None per chunk}) the loco's command following chunk by chunk; the arms are matched
    at equal ``at`` (AXES), and with training minutes the evaluation rows give each chunk's minutes too;
    ``offsets`` ({arm: env-steps [M] added to its counter, --env-steps-offset}) are said under the heading;
    ``commons`` (common_samples) gives each later arm against the first on their common samples, chunk by chunk."""
    minutes = at == "train-minutes"
    head = (["arm", "chunk", "iteration", "env-steps [M]"] + (["training minutes"] if minutes else [])
            + [f"{h} {m}" for _, h, _, _ in METRICS for m in MODES])
    lines = ["## Evaluations (20,000 samples per mode, the paper's protocol)", ""]
    if offsets:
        said = ", ".join(f"{arm} +{m:g} M" for arm, m in offsets.items())
        lines += [f"Env-steps include env-steps the runs' own counters leave out (--env-steps-offset: {said}; e.g. "
                  "a --init-loco-from run's loco prior's stage 1), so all arms count from the same start.", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    steps: list[str] = []
    for arm, chunks in arms.items():
        prev = None
        for c in chunks:
            if c["modes"] is None:
                continue
            cells = [arm, c["name"], str(c["iteration"]), f"{c['env_steps'] / 1e6:.0f}"]
            if minutes:
                cells.append(f"{c['train_seconds'] / 60.0:.1f}")
            for key, _, scale, fmt in METRICS:
                cells += [fmt.format(c["modes"][m][key] * scale) if m in c["modes"] else "–" for m in MODES]
            lines.append("| " + " | ".join(cells) + " |")
            if prev is not None:
                d = {m: c["modes"][m]["zeta"] - prev["modes"][m]["zeta"] for m in MODES}
                dd = {m: c["modes"][m]["D"] - prev["modes"][m]["D"] for m in MODES}
                steps.append(f"| {arm} | {prev['name']} → {c['name']} | {d['still']:+.3f} / {d['move']:+.3f} | "
                             f"{dd['still']:+.3f} / {dd['move']:+.3f} |")
            prev = c
    if steps:
        lines += ["", "Chunk-to-chunk steps (the swing a difference between the arms has to beat):", "",
                  "| arm | chunks | Δζ still / move [rad] | ΔD still / move [m] |", "|---|---|---|---|"] + steps
    versus = matched_differences(arms, at)
    if versus:
        first = next(iter(arms))
        label = AXES[at][1]
        lines += ["", f"Against {first} at equal {label.split(' [')[0]} ({first}'s value interpolated linearly between "
                  "its chunks; negative = lower than it):", "",
                  f"| arm | chunk | {label} | Δζ still / move [rad] | ΔD still / move [m] |",
                  "|---|---|---|---|---|"]
        for arm, name, x, dz, dd in versus:
            lines.append(f"| {arm} | {name} | {x:.0f} | {dz['still']:+.3f} / {dz['move']:+.3f} | "
                         f"{dd['still']:+.3f} / {dd['move']:+.3f} |")
    train_rows = []
    for arm, chunks in arms.items():
        rows = (metrics or {}).get(arm, [])
        means = [training_means(rows, chunks, key) for key, _ in TRAINING_TERMS]
        for k, c in enumerate(chunks):
            if any(m[k] is not None for m in means):
                train_rows.append(f"| {arm} | {c['name']} | {c['iteration']} | "
                                  + " | ".join("–" if m[k] is None else f"{m[k]:.4f}" for m in means) + " |")
    if train_rows:
        lines += ["", f"Training, mean over each chunk's last {TRAINING_WINDOW} stage-2 iterations (metrics.jsonl; "
                  "the loco follows the guidance when the first column is small):", "",
                  "| arm | chunk | iteration | " + " | ".join(h for _, h in TRAINING_TERMS) + " |",
                  "|---|---|---|" + "---|" * len(TRAINING_TERMS)] + train_rows
    health_rows = []
    for arm, chunks in arms.items():
        for c, h in zip(chunks, learner_health((metrics or {}).get(arm, []), chunks)):
            if h is None:
                continue
            cells = []
            for p in HEALTH_POLICIES:
                cells += [f"{100 * h[f'{p}_spike']:.1f}" if f"{p}_spike" in h else "–",
                          f"{100 * h[f'{p}_floor']:.1f}" if f"{p}_floor" in h else "–",
                          f"{h[f'{p}_max']:.3g}" if f"{p}_max" in h else "–"]
            health_rows.append(f"| {arm} | {c['name']} | {h['n']:.0f} | " + " | ".join(cells) + " |")
    if health_rows:
        lines += ["", f"Learner health over each chunk's own stage-2 iterations (metrics.jsonl): the share of PPO "
                  f"updates whose mean KL exceeds {KL_SPIKE:g}, the share whose adaptive lr sits at its {LR_FLOOR:g} "
                  "floor, and the largest KL:", "",
                  "| arm | chunk | iterations | " + " | ".join(f"{p} KL > {KL_SPIKE:g} [%] | {p} lr at floor [%] | "
                                                              f"{p} max KL" for p in HEALTH_POLICIES) + " |",
                  "|---|---|---|" + "---|" * (3 * len(HEALTH_POLICIES))] + health_rows
    if lows:
        lines += ["", "Low targets, last chunk (`error_breakdown.py`'s height bands; D over the samples without "
                  "self-collision, as the evaluation averages it):", "",
                  "| arm | target height above ground [m] | n | D still / move [m] | self-collided still / move [%] |",
                  "|---|---|---|---|---|"]
        for arm, low in lows.items():
            for band in LOW_BANDS:
                rs = [low.get(m, {}).get(band) for m in MODES]
                if all(r is not None for r in rs):
                    lines.append(f"| {arm} | {band} | {rs[0]['n']} | {rs[0]['D']:.3f} / {rs[1]['D']:.3f} | "
                                 f"{rs[0]['collided']:.1f} / {rs[1]['collided']:.1f} |")
    if commons:
        first = next(iter(arms))
        lines += ["", f"Against {first} on the common samples (the samples neither evaluation counts as self-collided, "
                  "same chunk, same targets; `error_breakdown.py --against`), with each pitch gain (the slope of the "
                  "achieved pitch on the asked one, within the training ranges):", "",
                  f"| arm | chunk | mode | n | D {first} / arm [m] | ΔD [m] | ζ {first} / arm [rad] | Δζ [rad] | "
                  f"pitch gain {first} / arm |", "|---|---|---|---|---|---|---|---|---|"]
        for arm, chunk, m, c, g, g_ref in commons:
            lines.append(f"| {arm} | {chunk} | {m} | {c['n']} | {c['D_earlier']:.4f} / {c['D']:.4f} | "
                         f"{c['D'] - c['D_earlier']:+.4f} | {c['zeta_earlier']:.4f} / {c['zeta']:.4f} | "
                         f"{c['zeta'] - c['zeta_earlier']:+.3f} | {g_ref:.2f} / {g:.2f} |")
    if transfers:
        lines += ["", "Height transfer, last chunk (`evaluate.py --scenario height_transfer`; successes at 3 cm / 5° "
                  "per hold, relaxed at 5 cm / 30°; pick / place D [m] per transition):", "",
                  "| arm | success | relaxed | " + " | ".join(
                      f"{t['transition']} pick / place D" for t in next(iter(transfers.values()))["transitions"])
                  + " |", "|---|---|---|" + "---|" * len(next(iter(transfers.values()))["transitions"])]
        for arm, t in transfers.items():
            cells = [arm, f"{t['success']}/{t['total']}", f"{t['relaxed_success']}/{t['total']}"]
            cells += [f"{x['pick_D']:.3f} / {x['place_D']:.3f}" for x in t["transitions"]]
            lines.append("| " + " | ".join(cells) + " |")
    if probes:
        names = list(probes)
        lines += ["", "## Cooperation: what the body does for low and high targets (guidance_probe.py, last chunk)",
                  "", "Deterministic actions, zero velocity command, l = 0.55 m, 8 longitudes per latitude; base pitch "
                  "positive = nose down.", "",
                  "| target p [rad] | target height [m] | " + " | ".join(
                      f"{a}: guidance cmd [rad] | {a}: base pitch [rad] | {a}: base height [m]" for a in names) + " |",
                  "|---|---|" + "---|---|---|" * len(names)]
        for i, r in enumerate(probes[names[0]]):
            cells = [f"{r['p']:+.1f}", f"{r['h']:+.2f}"]
            for a in names:
                q = probes[a][i]
                cells += [f"{q['cmd']:+.3f}", f"{q['pitch']:+.3f}", f"{q['z']:.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "Cooperation slope (base pitch for the lowest target minus that for the highest, rad): "
                  + ", ".join(f"{a} {cooperation_slope(probes[a]):+.3f}" for a in names) + "."]
    if channels:
        conds = list(next(iter(channels.values())))
        lines += ["", "## Which channel carries it (guidance_probe.py --channels, last chunk)", "",
                  "Cooperation slope [rad] with each channel cut at inference: the loco actor's EE-target input "
                  "zeroed, the arm's guidance actions zeroed; and how far the loco follows a pitch command it is "
                  "given (the guidance replaced by constant commands; 0.5 = exactly).", "",
                  "| arm | " + " | ".join(conds) + " |", "|---|" + "---|" * len(conds)]
        for arm, row in channels.items():
            lines.append(f"| {arm} | " + " | ".join(f"{row[c]:+.3f}" for c in conds) + " |")
    if responses:
        lines += ["", "The loco's response to a held pitch command, chunk by chunk (mean base pitch under +0.3 rad minus "
                  "under -0.2 rad in place of the guidance, over the probed target heights; 0.5 = exact following):",
                  "", "| arm | chunk | env-steps [M] | command response [rad] |", "|---|---|---|---|"]
        for arm, rs in responses.items():
            for c, r in zip(arms[arm], rs):
                if r is not None:
                    lines.append(f"| {arm} | {c['name']} | {c['env_steps'] / 1e6:.0f} | {r:+.3f} |")
    return "\n".join(lines) + "\n"


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """The rows of a metrics.jsonl, one per iteration (a repeated iteration keeps its last row), in order."""
    rows: dict[int, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            rows[int(r.get("iteration", -1))] = r
    return [rows[i] for i in sorted(rows)]


def plot(arms: dict[str, list[dict[str, Any]]], metrics: dict[str, list[dict[str, Any]]], out: Path,
         *, steps_per_iteration: dict[str, float], at: str = "env-steps") -> None:
    """curves.png: evaluation zeta and D (still solid, move dashed) and two training curves, against ``at`` (AXES;
    ``steps_per_iteration``: that axis' raw units per iteration of each arm, for the training curves)."""
    xkey, label, scale = AXES[at]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for i, (arm, chunks) in enumerate(arms.items()):
        color = f"C{i}"
        ev = [c for c in chunks if c["modes"] is not None]
        x = [c[xkey] * scale for c in ev]
        for j, (key, title) in enumerate((("zeta", "ζ [rad] (evaluation)"), ("D", "D [m] (evaluation)"))):
            for m, style in zip(MODES, ("-", "--")):
                ax[0, j].plot(x, [c["modes"][m][key] for c in ev], style, marker="o", color=color, label=f"{arm} {m}")
            ax[0, j].set_title(title)
        rows = metrics.get(arm, [])
        if rows:
            last = chunks[-1]  # the last row sits at the last chunk's value, earlier ones one rate step per iteration
            xs = [(last[xkey] - (last["iteration"] - r["iteration"]) * steps_per_iteration[arm]) * scale for r in rows]
            for j, (key, title) in enumerate((("term/ee_tracking", "EE-tracking reward term (training)"),
                                              ("arm/std_tanh", "guidance noise arm/std_tanh (training)"))):
                ys = [r.get(key, float("nan")) for r in rows]
                ax[1, j].plot(xs, ys, color=color, lw=0.6, label=arm)
                ax[1, j].set_title(title)
    for a in ax.flat:
        a.set_xlabel(label)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    tmp = out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)


def plot_probes(probes: dict[str, list[dict[str, float]]], out: Path) -> None:
    """probe.png: each arm's base pitch [rad] (nose down positive) and base height [m] against the target's height
    above the ground [m], from the guidance probe of its last chunk."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, (arm, rows) in enumerate(probes.items()):
        h = [r["h"] for r in rows]
        ax[0].plot(h, [r["pitch"] for r in rows], marker="o", color=f"C{i}",
                   label=f"{arm} (slope {cooperation_slope(rows):+.2f} rad)")
        ax[1].plot(h, [r["z"] for r in rows], marker="o", color=f"C{i}", label=arm)
    ax[0].axhline(0.0, color="0.6", lw=0.8)
    ax[0].set_ylabel("base pitch [rad] (nose down +)")
    ax[1].set_ylabel("base height [m]")
    for a in ax:
        a.set_xlabel("target height above the ground [m]")
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("What the body does for low and high targets (guidance probe, standing, l = 0.55 m)", fontsize=10)
    fig.tight_layout()
    tmp = out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)


def land(arm: str, dirs: list[Path], out: Path, *, metrics_every: int) -> None:
    """Copy an arm's chunk summaries into out/<arm>/ and every metrics_every-th metrics row of its last chunk."""
    for d in dirs:
        dst = out / arm / d.name
        dst.mkdir(parents=True)
        for f in COPIED:
            if (d / f).is_file():
                shutil.copy2(d / f, dst / f)
        for f in ("eval.json", "table.md"):
            if (d / "eval" / f).is_file():
                shutil.copy2(d / "eval" / f, dst / f)
        for f in d.glob("*.md"):
            shutil.copy2(f, dst / f.name)
    last = dirs[-1] / "metrics.jsonl"
    if last.is_file():
        rows = read_metrics(last)
        with gzip.open(out / arm / f"metrics_every{metrics_every}.jsonl.gz", "wt") as f:
            for r in rows[::metrics_every]:
                f.write(json.dumps(r) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Command line: land the arms, write summary.md and curves.png."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", action="append", required=True, metavar="NAME=DIR",
                    help="an arm: its name and its folder of chunk folders (give two or more)")
    ap.add_argument("--out", required=True, help="result folder to create (refused if it exists)")
    ap.add_argument("--probe", action="store_true",
                    help="run guidance_probe.py on each arm's last lean.pt (CPU, ~1 min each)")
    ap.add_argument("--channels", action="store_true",
                    help="with --probe: also the probe with the loco's target input and/or the guidance cut "
                         "(guidance_probe.py --channels), and the loco's response to constant pitch commands on "
                         "every chunk's lean.pt (~3 min more per arm, ~1 min more per chunk)")
    ap.add_argument("--height-transfer", action="store_true",
                    help="run the height-transfer scenario on each arm's last lean.pt (CPU, ~1.5 min each)")
    ap.add_argument("--trials", type=int, default=15, help="height-transfer trials per transition")
    ap.add_argument("--metrics-every", type=int, default=5, help="keep every N-th iteration's metrics row")
    ap.add_argument("--device", default="cpu", help="device of the probe")
    ap.add_argument("--env-steps-offset", action="append", default=[], metavar="NAME=MILLIONS",
                    help="add this many million env-steps to an arm's counter, for arms whose runs count from "
                         "different starts (a --init-loco-from run leaves out its loco prior's stage 1: 59 M for "
                         "600 iterations at 4096 envs), as the ablation table at equal env-steps needs")
    ap.add_argument("--at", choices=tuple(AXES), default="env-steps",
                    help="match the arms at equal env-steps (recipe A/Bs) or at equal training minutes (env-count "
                         "A/Bs, whose arms shared one GPU in the same calls)")
    a = ap.parse_args(argv)
    arms_in: dict[str, Path] = {}
    for spec in a.arm:
        name, sep, folder = spec.partition("=")
        if not sep or not name or not folder:
            print(f"error: --arm {spec!r}: expected NAME=DIR", file=sys.stderr)
            return 2
        if name in arms_in:
            print(f"error: --arm {name} given twice", file=sys.stderr)
            return 2
        if not Path(folder).is_dir():
            print(f"error: --arm {name}: {folder}: no such folder", file=sys.stderr)
            return 2
        arms_in[name] = Path(folder)
    if len(arms_in) < 2:
        print("error: an A/B needs two or more --arm", file=sys.stderr)
        return 2
    if a.metrics_every < 1:
        print("error: --metrics-every must be >= 1", file=sys.stderr)
        return 2
    out = Path(a.out)
    if out.exists():
        print(f"error: {out} exists already (nothing overwritten)", file=sys.stderr)
        return 2
    try:
        dirs = {arm: chunk_dirs(p) for arm, p in arms_in.items()}
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.channels and not a.probe:
        print("error: --channels needs --probe", file=sys.stderr)
        return 2
    if a.probe or a.height_transfer:
        missing = [arm for arm, ds in dirs.items() if not (ds[-1] / "lean.pt").is_file()]
        if missing:
            what = "--probe" if a.probe else "--height-transfer"
            print(f"error: {what}: no lean.pt in the last chunk of {', '.join(missing)}", file=sys.stderr)
            return 2
    if a.trials < 1:
        print("error: --trials must be >= 1", file=sys.stderr)
        return 2
    offsets: dict[str, float] = {}
    for spec in a.env_steps_offset:
        name, sep, value = spec.partition("=")
        try:
            millions = float(value)
        except ValueError:
            millions = float("nan")
        if not sep or name not in arms_in or not millions >= 0.0:
            print(f"error: --env-steps-offset {spec!r}: expected NAME=MILLIONS with NAME one of the arms "
                  f"({', '.join(arms_in)}) and MILLIONS >= 0", file=sys.stderr)
            return 2
        offsets[name] = millions
    arms = {arm: [read_chunk(d) for d in ds] for arm, ds in dirs.items()}
    added = {arm: int(round(millions * 1e6)) for arm, millions in offsets.items()}  # env-steps per arm
    for arm, n in added.items():
        for c in arms[arm]:
            c["env_steps"] += n
    probes: dict[str, list[dict[str, float]]] = {}
    channels: dict[str, dict[str, float]] = {}
    responses: dict[str, list[float | None]] = {}
    if a.probe:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from guidance_probe import CHANNELS, channels_markdown, command_response, markdown, probe

        from duetwarp.cli import configure_output
        from duetwarp.simulation.env_config import EnvConfig

        configure_output(False)
        for arm, ds in dirs.items():
            probes[arm] = probe(str(ds[-1] / "lean.pt"), device=a.device)
            (ds[-1] / "guidance_probe.md").write_text(markdown(probes[arm], EnvConfig().actions.guidance_pitch_clip))
            if a.channels:
                runs = [(CHANNELS[0][0], probes[arm])] + [
                    (name, probe(str(ds[-1] / "lean.pt"), device=a.device, **cut)) for name, cut in CHANNELS[1:]]
                (ds[-1] / "guidance_channels.md").write_text(channels_markdown(runs))
                channels[arm] = {name: cooperation_slope(rows) for name, rows in runs}
                responses[arm] = [command_response(str(d / "lean.pt"), device=a.device)
                                  if (d / "lean.pt").is_file() else None for d in ds]
                channels[arm][COMMAND_RESPONSE] = responses[arm][-1]
    metrics = {arm: read_metrics(ds[-1] / "metrics.jsonl") for arm, ds in dirs.items()
               if (ds[-1] / "metrics.jsonl").is_file()}
    spi: dict[str, float] = {}
    key = AXES[a.at][0]
    for arm, chunks in arms.items():
        rows = metrics.get(arm, [])
        first_it = rows[0]["iteration"] if rows else 0
        if len(chunks) > 1 and chunks[-1]["iteration"] > chunks[0]["iteration"]:  # from the chunks: a count carried
            spi[arm] = ((chunks[-1][key] - chunks[0][key])  # over from an --init-from checkpoint cancels
                        / (chunks[-1]["iteration"] - chunks[0]["iteration"]))
        else:
            span = chunks[-1]["iteration"] - first_it + 1
            raw = chunks[-1][key] - (added.get(arm, 0) if key == "env_steps" else 0)
            spi[arm] = raw / span if span > 0 else 0.0
    from duetwarp.simulation.env_config import EnvConfig

    frame_height = EnvConfig().commands.ee_frame_height
    lows = {arm: low for arm, ds in dirs.items() if (low := low_targets(ds[-1], frame_height)) is not None}
    transfers: dict[str, dict[str, Any]] = {}
    if a.height_transfer:
        import tempfile

        for arm, ds in dirs.items():
            with tempfile.TemporaryDirectory() as tmp_ht:
                try:
                    transfers[arm] = height_transfer(ds[-1] / "lean.pt", Path(tmp_ht) / "ht", device=a.device,
                                                     trials=a.trials)
                except RuntimeError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 1
                shutil.copy2(Path(tmp_ht) / "ht" / "table.md", ds[-1] / "height_transfer.md")
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for arm, ds in dirs.items():
        land(arm, ds, tmp, metrics_every=a.metrics_every)
    if probes:
        (tmp / "probes.json").write_text(json.dumps(probes, indent=1) + "\n")
        plot_probes(probes, tmp / "probe.png")
    if transfers:
        (tmp / "height_transfer.json").write_text(json.dumps(transfers, indent=1) + "\n")
    text = summary_markdown(arms, probes, lows, transfers, channels, metrics, responses, a.at, offsets,
                            common_samples(dirs))
    (tmp / "summary.md").write_text(text)
    plot(arms, metrics, tmp / "curves.png", steps_per_iteration=spi, at=a.at)
    tmp.rename(out)
    print(text, end="")
    print(f"wrote {out}/ (summary.md, curves.png, {', '.join(arms)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
