"""The paper's ablation table with all four of our rows, and its conclusions checked on our numbers.

The paper compares four ways of training the same robot (Unified, Two-Stage, Cooperative, RoboDuet; `train.py
--variant unified | two_stage | cooperated | roboduet`) and reads three conclusions from the table: two-stage
training buys survival, the cooperative split buys tracking and workspace, and RoboDuet gets both. This module puts
our evaluations (`evaluate.py` eval.json files, one per variant) beside the paper's four columns, with the paper's
scaling, and tests each conclusion on our numbers as the same paired difference the paper's table gives:

    python -m duetwarp.evaluation.ablation --eval Unified=eval_unified/eval.json --eval Two-Stage=... \\
        --eval Cooperative=... --eval RoboDuet=... [--swing 0.01] [--out ablation.md]

A conclusion *holds here* when our difference has the paper's sign and is larger than ``--swing`` (the run-to-run
or checkpoint-to-checkpoint spread of that metric, in the metric's SI unit; 0 by default, so only the sign counts).
Variants may be given by the paper's column name or by the `--variant` name (unified, two_stage, cooperated,
roboduet); a variant not given leaves its cells and the conclusions that need it empty.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from duetwarp.config import VARIANT_LABELS
from duetwarp.evaluation.report import as_mean_std, write_text_atomic
from duetwarp.tables.paper_results import ABLATION, ABLATION_ROWS, MODES, VARIANTS, ablation_row, paper_ablation_si

__all__ = ["CONCLUSIONS", "Conclusion", "ablation_comparison_markdown", "conclusions_markdown", "load_eval_modes",
           "main", "variant_label"]

_DASH = "–"


@dataclass(frozen=True)
class Conclusion:
    """One of the paper's readings of its ablation table as a paired difference: metric of `better` minus metric
    of `worse`, expected to be positive for a higher-is-better metric (survival, workspace) and negative for an
    error."""

    claim: str
    """The paper's conclusion, in words."""
    metric: str
    """Ablation metric key (duetwarp.tables.paper_results.ABLATION_ROWS)."""
    better: str
    """The variant the claim says gains (paper column name)."""
    worse: str
    """The variant it is compared with (paper column name)."""


CONCLUSIONS: tuple[Conclusion, ...] = (
    Conclusion("two-stage training buys survival", "survival", "Two-Stage", "Unified"),
    Conclusion("two-stage training buys survival", "survival", "RoboDuet", "Cooperative"),
    Conclusion("the cooperative split buys tracking", "D", "Cooperative", "Unified"),
    Conclusion("the cooperative split buys tracking", "zeta", "Cooperative", "Unified"),
    Conclusion("the cooperative split buys tracking", "D", "RoboDuet", "Two-Stage"),
    Conclusion("the cooperative split buys tracking", "zeta", "RoboDuet", "Two-Stage"),
    Conclusion("the cooperative split buys workspace", "workspace", "Cooperative", "Unified"),
    Conclusion("the cooperative split buys workspace", "workspace", "RoboDuet", "Two-Stage"),
)
"""The paper's conclusions, each as the pairs of its table that show it (the same difference in both modes)."""


def variant_label(name: str) -> str:
    """The paper's column name of a variant given as a column name or a --variant name; ValueError otherwise."""
    if name in VARIANTS:
        return name
    if name in VARIANT_LABELS:
        return VARIANT_LABELS[name]
    raise ValueError(f"unknown variant {name!r}; choose one of: {', '.join(VARIANTS)} "
                     f"(or {', '.join(VARIANT_LABELS)})")


def load_eval_modes(path: str | Path) -> dict[str, dict[str, Any]]:
    """{mode: metrics} of an evaluate.py eval.json (its single policy's result); ValueError with one line for a
    missing, unreadable or other file."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    try:
        results = json.loads(p.read_text())["results"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{p}: not an evaluate.py eval.json ({exc.__class__.__name__})") from None
    if not isinstance(results, dict) or len(results) != 1:
        raise ValueError(f"{p}: expected one evaluated policy, found {len(results) if isinstance(results, dict) else 0}")
    modes = next(iter(results.values())).get("modes", {})
    if not set(MODES) & set(modes):
        raise ValueError(f"{p}: no {' or '.join(MODES)} results")
    return {m: modes[m] for m in MODES if m in modes}


def _ours(ours: Mapping[str, Mapping[str, Any]], variant: str, mode: str, key: str) -> float | None:
    """Our SI mean of a metric, or None when that variant / mode / metric was not given."""
    return as_mean_std((ours.get(variant) or {}).get(mode, {}).get(key))[0]


def ablation_comparison_markdown(ours: Mapping[str, Mapping[str, Mapping[str, Any]]], decimals: int = 2) -> str:
    """The ablation table, one per mode: a row per metric, for each variant the paper's cell beside ours, both with
    the paper's scaling (errors and workspace x10^2 of SI, survival in %). ours: {paper column: {mode: metrics}}."""
    out = ["Ablation table, ours beside the paper's (scaled by 10⁻²: printed = SI value × 100; survival in %)."]
    for mode in MODES:
        header = ["Metric"] + [f"{v} ({who})" for v in VARIANTS for who in ("paper", "ours")]
        lines = [f"**{mode.capitalize()}**", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in ABLATION_ROWS:
            cells = [f"{row.label} ({row.unit}) {'↓' if row.lower_is_better else '↑'}"]
            for v in VARIANTS:
                cells.append(f"{ABLATION[mode][row.key][v][0]:.{decimals}f}")
                value = _ours(ours, v, mode, row.key)
                cells.append(_DASH if value is None else f"{value / row.scale:.{decimals}f}")
            lines.append("| " + " | ".join(cells) + " |")
        out += ["", *lines]
    return "\n".join(out) + "\n"


def conclusions_markdown(ours: Mapping[str, Mapping[str, Mapping[str, Any]]], swing: float = 0.0,
                         conclusions: Sequence[Conclusion] = CONCLUSIONS) -> str:
    """Each conclusion's pairs: the paper's difference and ours (SI units: m, rad, m^3, survival points), and whether
    it holds here (our difference has the paper's sign and exceeds `swing` [the metric's SI unit])."""
    lines = [f"| the paper's conclusion | difference | mode | paper | ours | holds here (sign, > {swing:g}) |",
             "|---|---|---|---|---|---|"]
    for c in conclusions:
        row = ablation_row(c.metric)
        for mode in MODES:
            paper = paper_ablation_si(mode, c.better, c.metric)[0] - paper_ablation_si(mode, c.worse, c.metric)[0]
            a, b = _ours(ours, c.better, mode, c.metric), _ours(ours, c.worse, mode, c.metric)
            if a is None or b is None:
                mine, verdict = _DASH, _DASH
            else:
                d = a - b
                want = -1.0 if row.lower_is_better else 1.0
                mine = f"{d:+.4f}"
                verdict = "yes" if d * want > swing and paper * want > 0 else "no"
            lines.append(f"| {c.claim} | {row.label}: {c.better} − {c.worse} | {mode} | {paper:+.4f} | {mine} | "
                         f"{verdict} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: read the variants' eval.json files, print (and with --out write) both tables."""
    ap = argparse.ArgumentParser(prog="python -m duetwarp.evaluation.ablation", description=__doc__.splitlines()[0])
    ap.add_argument("--eval", action="append", required=True, metavar="VARIANT=EVAL_JSON",
                    help="a variant (paper column or --variant name) and its evaluate.py eval.json; repeat per variant")
    ap.add_argument("--swing", type=float, default=0.0,
                    help="a difference counts only beyond this spread (the metric's SI unit; default 0: the sign)")
    ap.add_argument("--out", help="markdown file to write (refused if it exists)")
    a = ap.parse_args(argv)
    ours: dict[str, dict[str, Any]] = {}
    try:
        for spec in a.eval:
            name, sep, path = spec.partition("=")
            if not sep or not path:
                raise ValueError(f"--eval {spec!r}: expected VARIANT=EVAL_JSON")
            label = variant_label(name)
            if label in ours:
                raise ValueError(f"--eval: {label} given twice")
            ours[label] = load_eval_modes(path)
        if a.swing < 0:
            raise ValueError("--swing must be >= 0")
        if a.out and Path(a.out).exists():
            raise ValueError(f"{a.out} exists already (nothing overwritten)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = ablation_comparison_markdown(ours) + "\nThe paper's conclusions on our numbers:\n\n" + \
        conclusions_markdown(ours, a.swing)
    print(text, end="")
    if a.out:
        write_text_atomic(a.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
