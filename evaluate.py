"""Evaluate a checkpoint with the paper's protocol: `python evaluate.py --samples 200000 --checkpoint PATH`.

Targets are sampled uniformly from the paper's evaluation ranges; each sample gets 4 s to reach its
target, errors are averaged over the next 2 s, then a random 10-20 N push on the base for 2 s decides
survival. Writes eval.json (every metric, the config, the checkpoint hash, timing) and a markdown table
laid out like the paper's (ablation table; with --transfer also the zero-shot transfer table). While it runs,
eval.partial.json holds every mode finished so far (so a run cut short keeps them); it is removed once eval.json
is written.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "go1_arx5_roboduet.pt"
"""Where the shipped RoboDuet policy lives (weights only, `python -m duetwarp.ship`; the .json beside it says how far
it was trained and how it evaluated); --checkpoint defaults to it once the file exists (until then --checkpoint is
required and --help says so)."""
PARTIAL_NAME = "eval.partial.json"
"""Written in --out after each finished mode ('partial': true, eval.json's layout with the finished modes only)."""


@dataclass
class EvalArgs:
    """Evaluation command line."""

    checkpoint: Optional[str] = None
    """Checkpoint written by train.py (a Go1+ARX5 checkpoint can be evaluated on another --robot)."""
    samples: int = 200_000
    """Target commands sampled per mode and seed."""
    robot: Optional[str] = None
    """Robot to evaluate on (default: the checkpoint's robot); zero-shot transfer when different."""
    mode: Literal["still", "move", "both"] = "both"
    """still = all velocity commands zero, move = velocity commands sampled too."""
    device: str = "auto"
    """'auto', 'cpu', 'cuda' or 'cuda:N'."""
    num_envs: Optional[int] = None
    """Samples simulated at once (default: equal batches of at most 16384 on CUDA, 64 on CPU)."""
    seed: list[int] = field(default_factory=lambda: [0])
    """One or more seeds; metrics are reported as mean +- std over seeds."""
    out: str = "eval_out"
    """Output folder for eval.json and table.md (also accepted as --output); checked before the evaluation.
    eval.partial.json there holds the finished modes while the evaluation runs."""
    transfer: bool = False
    """Also evaluate on go1_arx5, go2_arx5 and a1_arx5 and write the zero-shot transfer table."""
    per_sample: bool = False
    """Also write samples_<robot>_<mode>.npz (first seed): every target and its per-sample errors, self-collision,
    lowest base height during the push and success, for analyses beyond the table."""
    ranges: Optional[str] = None
    """JSON object (inline or a file path) overriding evaluation ranges, e.g. '{"l": [0.3, 0.7]}';
    keys vx vy wz l p y alpha beta gamma, values [low, high] in m/s, rad/s, m, rad."""
    baseline: Literal["none", "fb_ik", "afb_id"] = "none"
    """Model-based baseline instead of the checkpoint's policy: fb_ik = floating-base loco policy + batched IK,
    afb_id = IK + inverse-dynamics feed-forward + roll-adapting base (duetwarp/baselines.py)."""
    loco: Literal["checkpoint", "pd_stand"] = "checkpoint"
    """Baselines' leg actions: the checkpoint's loco actor, or pd_stand = zero actions (PD stance; no checkpoint)."""
    ik_thresholds: Optional[str] = None
    """RoboDuet eval.json whose mean D and zeta (still mode) are the baselines' IK success thresholds."""
    ik_max_distance: Optional[float] = None
    """IK threshold on the EE point error [m] (default: from --ik-thresholds, else the paper's RoboDuet 0.1108)."""
    ik_max_angle: Optional[float] = None
    """IK threshold on the orientation geodesic error [rad] (default: --ik-thresholds, else the paper's 0.4714)."""
    fb_gravity_comp: bool = True
    """FB+IK's arm position controller compensates gravity (off: the bare PD, which sags ~4 cm)."""
    scenario: Literal["protocol", "extreme_poses", "height_transfer"] = "protocol"
    """protocol = the sampled-target evaluation; extreme_poses / height_transfer = the paper's real-world tests
    (duetwarp/scenarios.py), for the checkpoint's policy or --baseline."""
    reps: int = 8
    """extreme_poses: repetitions per pose."""
    trials: int = 15
    """height_transfer: trials per transition."""


def _progress_printer():
    """Progress on stderr: on a terminal one bar per mode/seed, overwritten batch by batch; else one line per batch."""
    tty = sys.stderr.isatty()

    def show(msg: str, last: bool) -> None:
        if tty:
            print("\r" + msg + "\x1b[K", end="\n" if last else "", file=sys.stderr, flush=True)
        else:
            print(msg, file=sys.stderr, flush=True)

    return show


def parse_args(argv: list[str] | None = None):
    """(EvalArgs, namespace with --verbose) of a command line; --checkpoint defaults to DEFAULT_CHECKPOINT once that
    file exists and is required until then; --output is an alias of --out. Bad input exits with one line, code 2."""
    from duetwarp.cli import parse_dataclass

    has_default = DEFAULT_CHECKPOINT.is_file()
    words = sys.argv[1:] if argv is None else list(argv)
    pd_stand = "pd_stand" in words or "--loco=pd_stand" in words  # a PD-stance baseline needs no checkpoint
    args, _, ns = parse_dataclass(
        EvalArgs, argv, prog="evaluate.py", description=__doc__, aliases={"out": ("--output",)},
        defaults={"checkpoint": str(DEFAULT_CHECKPOINT)} if has_default else None,
        required=() if has_default or pd_stand else ("checkpoint",),
        help_notes=None if has_default else {"checkpoint": "The shipped policy (checkpoints/go1_arx5_roboduet.pt) is "
                                             "missing, so it is required (except with --baseline ... --loco "
                                             "pd_stand)."})
    return args, ns


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the protocol and write the report; bad input exits with one line and code 2."""
    from duetwarp.cli import CliError, check_output_dir, configure_output, print_error

    args, ns = parse_args(argv)
    configure_output(ns.verbose)
    from duetwarp.config import VARIANT_LABELS
    from duetwarp.evaluation import evaluate
    from duetwarp.paper_results import ROBOTS
    from duetwarp.report import ablation_table_markdown, table_values, transfer_table_markdown, write_json
    from duetwarp.robot_spec import ROBOT_NAMES, UnknownRobotError, get_robot
    from duetwarp.runner import CheckpointError, file_sha256
    from duetwarp.sim import DeviceUnavailableError

    ck = None if args.checkpoint is None else Path(args.checkpoint)
    baseline = None
    if args.baseline != "none" or args.scenario != "protocol" or args.loco != "checkpoint":
        from duetwarp.scenarios import baseline_from_args

        try:
            baseline = baseline_from_args(args)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if baseline is not None and baseline.loco == "pd_stand" and args.checkpoint in (None, str(DEFAULT_CHECKPOINT)):
            ck = None
    from duetwarp.ship import ShipError, describe, read_metadata

    try:
        check_output_dir(args.out, "--out")
        if ck is not None and not ck.is_file():
            raise CheckpointError(f"checkpoint not found: {ck}")
        shipped = None if ck is None else read_metadata(ck)  # a shipped policy's .json must describe this file
    except (CliError, CheckpointError, ShipError) as exc:
        return print_error(exc)
    if shipped is not None:
        print(describe(shipped), file=sys.stderr)
    if args.scenario != "protocol":
        if args.per_sample:
            print("error: --per-sample applies to the sampled-target protocol, not to --scenario", file=sys.stderr)
            return 2
        from duetwarp.scenarios import scenario_main

        return scenario_main(args, ck, baseline, _progress_printer())
    modes = ("still", "move") if args.mode == "both" else (args.mode,)
    import json as _json

    from duetwarp.metrics import EVAL_RANGES, validate_ranges

    ranges = dict(EVAL_RANGES)
    if args.ranges:
        try:
            text = Path(args.ranges).read_text() if Path(args.ranges).is_file() else args.ranges
            override = _json.loads(text)
            if not isinstance(override, dict):
                raise ValueError("must be a JSON object")
            unknown = sorted(set(override) - set(EVAL_RANGES))
            if unknown:
                raise ValueError(f"unknown key {unknown[0]!r}; keys: {', '.join(EVAL_RANGES)}")
            ranges.update(override)
            ranges = validate_ranges(ranges)
        except ValueError as exc:
            print(f"error: invalid --ranges: {exc}".replace("\n", " "), file=sys.stderr)
            return 2
    robots = list(ROBOT_NAMES) if args.transfer else [args.robot]
    results = {}
    out = Path(args.out)
    partial_path = out / PARTIAL_NAME
    sha = None if ck is None else file_sha256(ck)

    def keep_partial(name: str | None):
        """After each finished mode: write eval.partial.json with every mode finished so far (atomic)."""
        def write(res: dict) -> None:
            done = {**results, name or "default": res}
            write_json(partial_path, {"partial": True, "config": vars(args), "checkpoint_sha256": sha,
                                      "results": done})
        return write

    try:
        for name in robots:
            if name is not None:
                get_robot(name)
        for name in robots:
            results[name or "default"] = evaluate(
                None if ck is None else str(ck), robot=name, samples=args.samples, modes=modes,
                device=None if args.device == "auto" else args.device, num_envs=args.num_envs, seeds=args.seed,
                ranges=ranges, baseline=baseline, keep_samples=args.per_sample,
                progress=_progress_printer(), on_mode_done=keep_partial(name))
    except (CheckpointError, UnknownRobotError, DeviceUnavailableError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    first = next(iter(results.values()))
    variant_col = VARIANT_LABELS[first["variant"]] if baseline is None else first["baseline"]["name"]

    def flat(metrics: dict) -> dict:
        """Metrics for the tables: (mean, std) with 2+ seeds, the mean alone with one (no spread was measured)."""
        return table_values(metrics, len(args.seed))

    what = (f"{ck} ({first['variant']}, trained on {first['trained_robot']}, {first['iteration']} iterations)"
            if baseline is None else f"{variant_col} (loco: {baseline.loco}{'' if ck is None else ' of ' + str(ck)})")
    md = [f"# Evaluation of {what}\n",
          f"{args.samples} samples per mode and seed, seeds {args.seed}, device {first['device']}.\n"]
    for name, res in results.items():
        md.append(f"## {res['robot']}\n")
        md.append(ablation_table_markdown({m: flat(res["modes"][m]) for m in modes}, variant=variant_col,
                                          mode=modes))
    if baseline is not None or first["variant"] == "roboduet":
        from duetwarp.report import baseline_table_markdown

        md.append("## Solvability and workspace (model-based baselines)\n")
        md.append(baseline_table_markdown({variant_col: {m: flat(first["modes"][m]) for m in modes}}, modes=modes))
    if args.transfer:
        label = {"go1_arx5": "Go1", "go2_arx5": "Go2", "a1_arx5": "A1"}
        ours = {label[r]: {m: flat(results[r]["modes"][m]) for m in modes} for r in results if r in label}
        md.append("## Zero-shot transfer\n")
        md.append(transfer_table_markdown(ours, robots=ROBOTS))
    text = "\n".join(md)
    payload = {"config": vars(args), "checkpoint_sha256": sha, "results": results}
    if shipped is not None:
        payload["shipped_policy"] = shipped
    if args.per_sample:
        import numpy as _np

        out.mkdir(parents=True, exist_ok=True)
        for name, res in results.items():
            for mode, arrays in res.pop("per_sample").items():
                _np.savez_compressed(out / f"samples_{res['robot']}_{mode}.npz", **arrays)
    write_json(out / "eval.json", payload)
    (out / "table.md").write_text(text)
    partial_path.unlink(missing_ok=True)  # eval.json now holds everything the partial file had
    print(text)
    print(f"wrote {out / 'eval.json'} and {out / 'table.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
