"""How the rotation angle ζ relates to the included-angle errors α, β, γ: every evaluation we have against the paper.

For each evaluation (an ``eval.json`` of ``evaluate.py``; learned policies and the model-based baselines alike) and
each mode, the ratio ζ / mean(α, β, γ) of its mean errors [rad / rad], beside the same ratio of the paper's eight
ablation columns (``duetwarp/tables/paper_results.py``). Both sides use the same definitions: ζ = 2 arccos|⟨q_t, q_a⟩|
(the released `evaluation/test_tracking_error.py` and `duetwarp/tables/metrics.py`), α, β, γ the paper's three
atan2 angles (the original's order differs; the mean of the three does not).

``--per-sample NPZ`` (``evaluate.py --per-sample`` arrays) adds the wrap check: the released script takes |u − u*|
unwrapped, we wrap it to [0, π]. At the window's last step, on the samples without self-collision, it gives both
readings' means and the share of samples whose unwrapped difference passes π; and, where the file has the targets'
quaternions, the error structure: the policy's ratio beside that of random-axis errors of the same per-sample ζ.

    python lab/analysis/zeta_ratio.py --roots benchmarks/results \\
        --per-sample .device/ab_rottang_2026-12-25/main/c3/eval/samples_go1_arx5_still.npz \\
        --out benchmarks/results/zeta_ratio_cpu_2026-12-25
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from duetwarp.tables import metrics as M  # noqa: E402
from duetwarp.tables.paper_results import MODES, VARIANTS, paper_ablation_si  # noqa: E402

ANGLES = ("alpha", "beta", "gamma")


def kind_of(result: dict[str, Any]) -> str:
    """'learned' for a policy's evaluation, else the baseline's name (e.g. 'FB+IK')."""
    base = result.get("baseline")
    return "learned" if not base else str(base.get("name") or base.get("kind"))


def eval_rows(paths: list[Path]) -> list[dict[str, Any]]:
    """One row per (evaluation, mode) with finite α, β, γ, ζ means: kind, mode, the means [rad], their ratio and the
    file. An evaluation copied to several folders counts once (same kind, mode and means)."""
    rows, seen = [], set()
    for path in sorted(paths):
        try:
            results = json.loads(path.read_text()).get("results", {})
        except (OSError, ValueError, AttributeError):
            continue
        for res in results.values():
            if not isinstance(res, dict) or not isinstance(res.get("modes"), dict):
                continue
            for mode, vals in res["modes"].items():
                try:
                    abg = [float(vals[k][0]) for k in ANGLES]
                    zeta = float(vals["zeta"][0])
                except (KeyError, TypeError, IndexError, ValueError):
                    continue
                if not all(np.isfinite([*abg, zeta])) or min(abg) <= 0.0:
                    continue
                key = (kind_of(res), mode, *(round(v, 6) for v in (*abg, zeta)))
                if key in seen:
                    continue
                seen.add(key)
                mean = sum(abg) / 3.0
                rows.append({"kind": key[0], "mode": mode, "abg_mean": mean, "zeta": zeta, "ratio": zeta / mean,
                             "file": str(path)})
    return rows


def paper_rows() -> list[dict[str, Any]]:
    """The paper's eight ablation columns: variant, mode, mean(α, β, γ) and ζ [rad], their ratio."""
    out = []
    for mode in MODES:
        for variant in VARIANTS:
            abg = [paper_ablation_si(mode, variant, k)[0] for k in ANGLES]
            zeta = paper_ablation_si(mode, variant, "zeta")[0]
            mean = sum(abg) / 3.0
            out.append({"kind": f"paper {variant}", "mode": mode, "abg_mean": mean, "zeta": zeta, "ratio": zeta / mean})
    return out


def wrap_check(npz: Path) -> dict[str, Any]:
    """At the last window step, over the samples without self-collision: the wrapped and unwrapped |Δα|, |Δβ|,
    |Δγ| means [rad] and the share [%] whose unwrapped difference passes π."""
    d = np.load(npz)
    ok = ~np.asarray(d["self_collision"], bool)
    target = np.stack([d[f"target_{k}"] for k in ANGLES], axis=-1)[ok]
    achieved = M.included_angles_of_matrix(np.asarray(d["final_rot"], np.float64))[ok]
    raw = np.abs(achieved - target)
    wrapped = np.abs(M.wrap_to_pi(achieved - target))
    return {"file": str(npz), "n": int(ok.sum()), "wrapped": wrapped.mean(0).tolist(),
            "unwrapped": raw.mean(0).tolist(), "crossing_pct": (100.0 * (raw > np.pi).mean(0)).tolist(),
            "zeta_window": float(np.mean(d["err_zeta"][ok]))}


def error_structure(npz: Path, seed: int = 0) -> dict[str, Any]:
    """Whether a policy's orientation errors keep the included angles: at the window's last step, on the samples
    without self-collision, the rotation angle ζ from target to achieved, the mean wrapped |Δα|, |Δβ|, |Δγ| and their
    ratio, beside the same for a reference that turns each target by the sample's own ζ about a random axis (in the
    EE frame, uniform on the sphere, ``seed``). A policy ratio above the reference's means errors that the three
    angles see less than chance would: rotations that leave α, β, γ nearly right."""
    d = np.load(npz)
    ok = ~np.asarray(d["self_collision"], bool)
    r_t = M.quat_to_matrix(np.asarray(d["target_quat"], np.float64)[ok])
    r_a = np.asarray(d["final_rot"], np.float64)[ok]
    zeta = M.matrix_geodesic_distance(r_t, r_a)
    abg_t = M.included_angles_of_matrix(r_t)

    def abg_err(r: np.ndarray) -> float:
        return float(np.abs(M.wrap_to_pi(M.included_angles_of_matrix(r) - abg_t)).mean())

    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(len(zeta), 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    r_ref = r_t @ M.axis_angle_matrix(axis, zeta)
    pol, ref = abg_err(r_a), abg_err(r_ref)
    z = float(zeta.mean())
    return {"file": str(npz), "n": int(ok.sum()), "zeta": z, "abg": pol, "ratio": z / pol, "abg_random": ref,
            "ratio_random": float(M.matrix_geodesic_distance(r_t, r_ref).mean()) / ref}


def _span(rows: list[dict[str, Any]]) -> str:
    r = np.array([x["ratio"] for x in rows])
    return f"{r.min():.2f} | {np.median(r):.2f} | {r.max():.2f}"


def report(rows: list[dict[str, Any]], paper: list[dict[str, Any]], wraps: list[dict[str, Any]],
           structures: list[dict[str, Any]] | None = None) -> str:
    """The markdown summary: the ratio's span per kind of controller, the paper's columns, the wrap check and the
    error structure (error_structure) of the per-sample files that have the targets' quaternions."""
    lines = ["| controller | evaluations (modes) | ζ span [rad] | ζ / mean(α, β, γ): min | median | max |",
             "|---|---|---|---|---|---|"]
    for kind in sorted({r["kind"] for r in rows}, key=lambda k: (k != "learned", k)):
        sub = [r for r in rows if r["kind"] == kind]
        z = [r["zeta"] for r in sub]
        lines.append(f"| ours: {kind} | {len(sub)} | {min(z):.3f}-{max(z):.3f} | {_span(sub)} |")
    z = [r["zeta"] for r in paper]
    lines.append(f"| the paper's ablation columns | {len(paper)} | {min(z):.3f}-{max(z):.3f} | {_span(paper)} |")
    lines += ["", "| paper column | mode | mean(α, β, γ) [rad] | ζ [rad] | ratio |", "|---|---|---|---|---|"]
    lines += [f"| {p['kind'][6:]} | {p['mode']} | {p['abg_mean']:.3f} | {p['zeta']:.3f} | {p['ratio']:.2f} |"
              for p in paper]
    if wraps:
        lines += ["", "Wrap check, last window step, samples without self-collision (α, β, γ):", "",
                  "| per-sample file | n | wrapped mean [rad] | unwrapped mean [rad] | unwrapped past π [%] |",
                  "|---|---|---|---|---|"]
        for w in wraps:
            f3 = lambda v, p=3: " / ".join(f"{x:.{p}f}" for x in v)  # noqa: E731
            lines.append(f"| `{w['file']}` | {w['n']} | {f3(w['wrapped'])} | {f3(w['unwrapped'])} | "
                         f"{f3(w['crossing_pct'], 1)} |")
    if structures:
        lines += ["", "Error structure, last window step, samples without self-collision: the policy's ζ / mean(α, β, "
                  "γ) beside a reference that turns each target by the sample's own ζ about a random axis (a ratio "
                  "above the reference's: rotations the three angles see less than chance would):", "",
                  "| per-sample file | n | ζ [rad] | mean(α, β, γ) [rad] | ratio | random axis: mean(α, β, γ) [rad] "
                  "| random axis: ratio |", "|---|---|---|---|---|---|---|"]
        lines += [f"| `{e['file']}` | {e['n']} | {e['zeta']:.3f} | {e['abg']:.3f} | {e['ratio']:.2f} | "
                  f"{e['abg_random']:.3f} | {e['ratio_random']:.2f} |" for e in structures]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--roots", nargs="+", type=Path, default=[REPO / "benchmarks" / "results"],
                    help="folders searched for eval.json (recursively)")
    ap.add_argument("--per-sample", nargs="*", type=Path, default=[], help="evaluate.py --per-sample .npz files")
    ap.add_argument("--out", type=Path, default=None, help="folder for summary.md and rows.json (else stdout)")
    a = ap.parse_args(argv)
    for p in [*a.roots, *a.per_sample]:
        if not p.exists():
            print(f"error: {p}: no such file or folder", file=sys.stderr)
            return 2
    rows = eval_rows([f for root in a.roots for f in root.rglob("eval.json")])
    if not rows:
        print(f"error: no eval.json with alpha, beta, gamma and zeta under {', '.join(map(str, a.roots))}",
              file=sys.stderr)
        return 2
    structures = [error_structure(p) for p in a.per_sample if "target_quat" in np.load(p).files]
    text = report(rows, paper_rows(), [wrap_check(p) for p in a.per_sample], structures)
    if a.out is None:
        print(text, end="")
        return 0
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "summary.md").write_text(text)
    (a.out / "rows.json").write_text(json.dumps(rows, indent=0) + "\n")
    print(f"wrote {a.out}/summary.md, rows.json ({len(rows)} rows)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
