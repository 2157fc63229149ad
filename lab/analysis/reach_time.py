"""Is the policy's tracking error a slow reach or where it settles? The paper's protocol on the same targets with
more time to reach them: each reach time's window-mean errors (the protocol's 2 s window right after the reach),
on the samples that self-collide in none of the runs.

    python lab/analysis/reach_time.py --checkpoint lean.pt --samples 256 --num-envs 128 --reach-s 4 10 \
        --out results/reach_time

If the errors fall with the reach time, the policy is still converging when the protocol measures it; if they stay,
the pose it holds is where it settles. The survival push is cut to one step (survival is not read here).
Writes reach_time.md (the table) and reach_time.json (the means and the per-sample errors of each run).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from duetwarp.evaluation.protocol import EvalProtocol, evaluate  # noqa: E402

METRICS = ("D", "zeta", "theta", "alpha", "beta", "gamma")
"""Per-sample errors compared: D [m], the rotation angle zeta [rad], theta [rad], the included-angle errors [rad]."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="lean.pt or a full checkpoint")
    ap.add_argument("--samples", type=int, default=256, help="targets (default 256)")
    ap.add_argument("--num-envs", type=int, default=128, help="envs per batch (default 128)")
    ap.add_argument("--reach-s", type=float, nargs="+", default=[4.0, 10.0],
                    help="reach times to compare [s] (default 4 10; the protocol's is 4)")
    ap.add_argument("--mode", choices=("still", "move"), default="still")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0, help="target seed (the protocol's: 0)")
    ap.add_argument("--out", required=True, help="output folder (created; must be empty or new)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if out.exists() and any(out.iterdir()):
        print(f"error: {out} is not empty", file=sys.stderr)
        return 2
    if not Path(a.checkpoint).is_file():
        print(f"error: {a.checkpoint}: no such file", file=sys.stderr)
        return 2
    if a.samples < 1 or a.num_envs < 1 or min(a.reach_s) <= 0:
        print("error: --samples, --num-envs and every --reach-s must be > 0", file=sys.stderr)
        return 2
    if len(set(a.reach_s)) != len(a.reach_s):
        print(f"error: --reach-s {' '.join(f'{r:g}' for r in a.reach_s)}: each reach time once", file=sys.stderr)
        return 2
    runs = {}
    for r in a.reach_s:
        res = evaluate(a.checkpoint, samples=a.samples, modes=(a.mode,), device=a.device, num_envs=a.num_envs,
                       seeds=(a.seed,), proto=EvalProtocol(reach_s=r, push_s=0.02), keep_samples=True)
        runs[r] = res["per_sample"][a.mode]
        print(f"reach {r:g} s: done ({res['elapsed_s']:.0f} s)", flush=True)
    ok = ~np.any([runs[r]["self_collision"].astype(bool) for r in a.reach_s], axis=0)
    means = {r: {m: float(runs[r][f"err_{m}"][ok].mean()) for m in METRICS} for r in a.reach_s}
    base = a.reach_s[0]
    lines = [f"Reach time against the window-mean errors, `{a.checkpoint}` ({a.mode}, {a.samples} targets, seed "
             f"{a.seed}; {int(ok.sum())} samples without self-collision in every run; the window is the 2 s after the "
             f"reach):", "",
             "| reach [s] | D [m] | ζ [rad] | θ [rad] | α [rad] | β [rad] | γ [rad] | Δζ vs " f"{base:g} s ± s.e. [rad] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in a.reach_s:
        d = runs[r]["err_zeta"][ok] - runs[base]["err_zeta"][ok]
        se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
        mm = means[r]
        lines.append(f"| {r:g} | {mm['D']:.4f} | {mm['zeta']:.4f} | {mm['theta']:.4f} | {mm['alpha']:.4f} | "
                     f"{mm['beta']:.4f} | {mm['gamma']:.4f} | {d.mean():+.4f} ± {se:.4f} |")
    out.mkdir(parents=True, exist_ok=True)
    (out / "reach_time.md").write_text("\n".join(lines) + "\n")
    (out / "reach_time.json").write_text(json.dumps({
        "checkpoint": a.checkpoint, "mode": a.mode, "samples": a.samples, "seed": a.seed, "common": int(ok.sum()),
        "means": {f"{r:g}": means[r] for r in a.reach_s},
        "per_sample": {f"{r:g}": {m: runs[r][f"err_{m}"].round(5).tolist() for m in METRICS}
                       | {"self_collision": runs[r]["self_collision"].astype(bool).tolist()} for r in a.reach_s}}))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
