"""duetwarp.evaluation.ablation: the four-row ablation table beside the paper's and its conclusions on our numbers,
checked against the paper's own table as an independent reference (fed back as "ours", it must reproduce the
paper's differences and every conclusion must hold)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli_harness import run_main
from duetwarp.evaluation import ablation as ab
from duetwarp.tables.paper_results import ABLATION, ABLATION_ROWS, MODES, VARIANTS, paper_ablation_si


def paper_as_ours() -> dict:
    """The paper's table in our eval format: {variant: {mode: {key: [SI mean, SI std]}}}."""
    return {v: {m: {r.key: list(paper_ablation_si(m, v, r.key)) for r in ABLATION_ROWS} for m in MODES}
            for v in VARIANTS}


def test_the_papers_own_numbers_reproduce_its_differences_and_conclusions() -> None:
    """Fed the paper's table, every conclusion's difference equals the paper's and holds; the table shows each of
    our cells equal to the paper's (same scaling), e.g. Unified's still D 14.47 and RoboDuet's move survival 99.96."""
    text = ab.conclusions_markdown(paper_as_ours())
    rows = [ln for ln in text.splitlines()[2:]]
    assert len(rows) == 2 * len(ab.CONCLUSIONS)
    for ln in rows:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert cells[3] == cells[4] and cells[5] == "yes", ln
    # the figure: two stages buy +8.3 survival points still over Unified
    assert "| two-stage training buys survival | Survival Rate: Two-Stage − Unified | still | +8.3100 | +8.3100 | yes |" \
        in text
    table = ab.ablation_comparison_markdown(paper_as_ours())
    d_still = next(ln for ln in table.split("**Move**")[0].splitlines() if ln.startswith("| D (m)"))
    assert d_still.count("14.47") == 2 and d_still.count("11.08") == 2
    surv_move = next(ln for ln in table.split("**Move**")[1].splitlines() if ln.startswith("| Survival Rate"))
    assert surv_move.count("99.96") == 2


def test_a_reversed_difference_or_one_within_the_swing_does_not_hold() -> None:
    """Our Unified surviving more than our Two-Stage makes that pair 'no'; a swing larger than a difference turns
    'yes' into 'no'; a variant not given leaves its pairs '–'."""
    ours = paper_as_ours()
    ours["Unified"]["still"]["survival"] = [99.0, 0.0]
    text = ab.conclusions_markdown(ours)
    line = next(ln for ln in text.splitlines() if "Two-Stage − Unified | still" in ln)
    assert line.endswith("| no |") and "-3.3400" in line
    wide = ab.conclusions_markdown(paper_as_ours(), swing=0.05)  # D differs by ~0.03-0.04 m, zeta by ~0.03 rad
    assert next(ln for ln in wide.splitlines() if "D: Cooperative − Unified | still" in ln).endswith("| no |")
    assert next(ln for ln in wide.splitlines() if "Two-Stage − Unified | still" in ln).endswith("| yes |")
    partial = {k: v for k, v in paper_as_ours().items() if k != "Cooperative"}
    line = next(ln for ln in ab.conclusions_markdown(partial).splitlines() if "Cooperative − Unified | move" in ln)
    assert line.endswith("| – | – |")
    assert "| – |" in ab.ablation_comparison_markdown(partial)


def test_cli_reads_eval_files_and_refuses_bad_input(tmp_path: Path, capsys) -> None:
    """The command line reads evaluate.py eval.json files by paper or --variant name and writes the markdown; a
    missing file, an unknown or repeated variant, a malformed --eval and an existing --out are one error line."""
    paths = {}
    for v, name in zip(VARIANTS, ("unified", "two_stage", "Cooperative", "roboduet")):
        p = tmp_path / f"{v}.json"
        p.write_text(json.dumps({"results": {"default": {"modes": paper_as_ours()[v]}}}))
        paths[name] = p
    out = tmp_path / "ablation.md"
    rc, err, _ = run_main(ab.main, [a for n, p in paths.items() for a in ("--eval", f"{n}={p}")] + ["--out", str(out)],
                          capsys)
    assert rc == 0 and not err
    text = out.read_text()
    assert "**Still**" in text and text.count("| yes |") == 2 * len(ab.CONCLUSIONS)
    assert f"{ABLATION['still']['zeta']['RoboDuet'][0]:.2f}" in text
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    for argv, msg in ((["--eval", f"unified={tmp_path / 'nope.json'}"], "no such file"),
                      (["--eval", f"unified={bad}"], "not an evaluate.py eval.json"),
                      (["--eval", f"fancy={paths['unified']}"], "unknown variant"),
                      (["--eval", f"unified={paths['unified']}", "--eval", f"Unified={paths['unified']}"], "twice"),
                      (["--eval", str(paths["unified"])], "VARIANT=EVAL_JSON"),
                      (["--eval", f"unified={paths['unified']}", "--out", str(out)], "exists already")):
        rc, err, _ = run_main(ab.main, argv, capsys)
        assert rc == 2 and len(err) == 1 and msg in err[0], (argv, err)
