"""lab/analysis/reach_time.py: each reach time's per-sample errors are the protocol's own on the same targets
(evaluate() with that reach time, run here), a longer reach gives other errors, its table's means and differences
are recomputed from its per-sample output over the samples that self-collide in no run, and bad input is one error
line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cli_harness import REPO, script
from duetwarp.evaluation.protocol import EvalProtocol, evaluate

RT = script("reach_time", REPO / "lab" / "analysis")
LEAN = REPO / "checkpoints" / "training" / "lean.pt"


@pytest.mark.skipif(not LEAN.is_file(), reason="needs the committed lean checkpoint")
def test_reach_times_run_the_protocol_on_the_same_targets_and_the_table_reads_the_common_samples(
        tmp_path: Path) -> None:
    out = tmp_path / "rt"
    assert RT.main(["--checkpoint", str(LEAN), "--samples", "6", "--num-envs", "6", "--reach-s", "0.2", "1.0",
                    "--out", str(out)]) == 0
    d = json.loads((out / "reach_time.json").read_text())
    ps = d["per_sample"]
    z02, z1 = np.array(ps["0.2"]["zeta"]), np.array(ps["1"]["zeta"])
    ref = evaluate(str(LEAN), samples=6, modes=("still",), device="cpu", num_envs=6, seeds=(0,),
                   proto=EvalProtocol(reach_s=0.2, push_s=0.02), keep_samples=True)["per_sample"]["still"]
    np.testing.assert_allclose(z02, ref["err_zeta"], atol=1e-5, rtol=0)  # the protocol's errors, same targets
    np.testing.assert_allclose(ps["0.2"]["D"], ref["err_D"], atol=1e-5, rtol=0)
    assert np.abs(z1 - z02).max() > 1e-3  # 0.8 s more moves the arm: other errors
    ok = ~(np.array(ps["0.2"]["self_collision"]) | np.array(ps["1"]["self_collision"]))
    assert d["common"] == int(ok.sum()) > 0
    for key, m in d["means"].items():
        for name in ("D", "zeta", "theta"):
            assert m[name] == pytest.approx(np.array(ps[key][name])[ok].mean(), abs=1e-4)
    lines = (out / "reach_time.md").read_text().splitlines()
    assert next(ln for ln in lines if ln.startswith("| 0.2 |")).endswith("| +0.0000 ± 0.0000 |")
    diff = (z1 - z02)[ok]
    row1 = next(ln for ln in lines if ln.startswith("| 1 |"))
    assert row1.endswith(f"| {diff.mean():+.4f} ± {diff.std(ddof=1) / np.sqrt(len(diff)):.4f} |")


def test_bad_input_is_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert RT.main(["--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "o")]) == 2
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    assert RT.main(["--checkpoint", str(LEAN), "--out", str(tmp_path / "full")]) == 2
    assert RT.main(["--checkpoint", str(LEAN), "--reach-s", "0", "--out", str(tmp_path / "o")]) == 2
    assert RT.main(["--checkpoint", str(LEAN), "--reach-s", "4", "4", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4 and all(e.startswith("error:") for e in err)
    assert not (tmp_path / "o").exists()
