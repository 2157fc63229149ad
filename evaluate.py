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
"""Where the shipped RoboDuet policy lives (weights only, `python -m duetwarp.deployment.ship`; the .json beside it
says how far it was trained and how it evaluated); --checkpoint defaults to it once the file exists (until then
--checkpoint is required and --help says so)."""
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
    """Also write samples_<robot>_<mode>.npz (first seed): every target and its per-sample errors, the EE pose at
    the measurement window's last step (final_lpy, final_rot) and the trunk's (final_base_z, final_base_rp),
    self-collision, lowest base height during the push and success, for analyses beyond the table."""
    env_defaults: bool = False
    """Build the env from this version's EnvConfig defaults (and the run's recipe) instead of the env config stored
    in the checkpoint (what it trained with: action scales and clips, control, observations); either way the
    evaluation's own settings (no randomization, no pushes: duetwarp.simulation.env_config.EVALUATION_PROTOCOL) go
    over it. Checkpoints written before 2026-12-24 store none and use the defaults, with a warning."""
    ranges: Optional[str] = None
    """JSON object (inline or a file path) overriding evaluation ranges, e.g. '{"l": [0.3, 0.7]}';
    keys vx vy wz l p y alpha beta gamma, values [low, high] in m/s, rad/s, m, rad."""
    baseline: Literal["none", "fb_ik", "afb_id"] = "none"
    """Model-based baseline instead of the checkpoint's policy: fb_ik = floating-base loco policy + batched IK,
    afb_id = IK + inverse-dynamics feed-forward + roll-adapting base (duetwarp/evaluation/baselines.py)."""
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
    (duetwarp/evaluation/scenarios.py), for the checkpoint's policy or --baseline."""
    reps: int = 8
    """extreme_poses: repetitions per pose."""
    trials: int = 15
    """height_transfer: trials per transition."""
    video: Optional[str] = None
    """--scenario only: folder for one MP4 per pose / transition (one repetition or trial each on a 1-env env,
    640x480 at 25 fps, EE target drawn; needs the viewer extra), recorded after the scenario's eval.json."""
    overwrite: bool = False
    """Write into a non-empty --out folder: its earlier eval.json, table.md, eval.partial.json and samples_*.npz are
    deleted when the work starts (other files stay). Without it a non-empty --out is refused, so no earlier
    evaluation or scenario is replaced silently."""


OUTPUT_GLOBS = ("eval.json", "table.md", PARTIAL_NAME, "samples_*.npz")
"""The files evaluate.py writes in --out (every mode); --overwrite deletes these of an earlier run."""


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


def check_values(args: EvalArgs) -> None:
    """CliError (one line naming the flag) for values no evaluation can run with, before anything is loaded."""
    from duetwarp.cli import CliError

    if args.samples < 1:
        raise CliError(f"--samples must be >= 1, got {args.samples}")
    if args.num_envs is not None and args.num_envs < 1:
        raise CliError(f"--num-envs must be >= 1, got {args.num_envs}")
    repeated = sorted({s for s in args.seed if args.seed.count(s) > 1})
    if repeated:
        raise CliError(f"--seed {' '.join(map(str, args.seed))} repeats seed {repeated[0]}: give distinct seeds "
                       "(a mean +- std over a repeated seed is no spread)")
    if args.scenario != "protocol" and len(args.seed) > 1:
        raise CliError(f"--seed: --scenario {args.scenario} runs one seed, got {len(args.seed)}")


def read_ranges(value: str) -> dict:
    """--ranges (a JSON object inline or in a file) -> validated evaluation ranges; ValueError naming the file or
    saying why the text is not one."""
    import json as _json

    from duetwarp.tables.metrics import EVAL_RANGES, validate_ranges

    path = Path(value)
    if path.is_file():
        try:
            text = path.read_text()
        except OSError as exc:
            raise ValueError(f"cannot read {path} ({exc.strerror or type(exc).__name__})") from None
        where = f"file {path}"
    elif path.is_dir():
        raise ValueError(f"{path} is a folder; give a JSON file or an inline JSON object")
    elif value.lstrip().startswith("{"):
        text, where = value, "inline JSON"
    else:
        raise ValueError(f"no such file {value} (and it is not an inline JSON object such as "
                         "'{\"l\": [0.3, 0.7]}')")
    try:
        override = _json.loads(text)
    except ValueError as exc:
        raise ValueError(f"{where} is not valid JSON ({exc})") from None
    if not isinstance(override, dict):
        raise ValueError(f"{where} must hold a JSON object")
    unknown = sorted(set(override) - set(EVAL_RANGES))
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r}; keys: {', '.join(EVAL_RANGES)}")
    return validate_ranges({**EVAL_RANGES, **override})


def clear_outputs(out: Path) -> list[Path]:
    """--overwrite: delete the files an earlier evaluate.py run left in out (OUTPUT_GLOBS); returns them."""
    gone = sorted({p for pattern in OUTPUT_GLOBS for p in out.glob(pattern) if p.is_file()})
    for p in gone:
        p.unlink()
    return gone


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, run the protocol (or a scenario) and write the report; bad input exits with one line and
    code 2 before the work; Ctrl-C stops with one line and code 130, keeping the finished modes in
    eval.partial.json."""
    import time

    args, ns = parse_args(argv)
    started = time.time()
    try:
        return _main(args, ns)
    except KeyboardInterrupt:
        partial = Path(args.out) / PARTIAL_NAME
        try:
            mine = partial.is_file() and partial.stat().st_mtime >= started
        except OSError:
            mine = False
        if mine:
            import json as _json

            try:
                done = [f"{r} {m}" if r != "default" else m for r, res in
                        _json.loads(partial.read_text())["results"].items() for m in res["modes"]]
            except (OSError, ValueError, KeyError, AttributeError):
                done = ["?"]
            print(f"interrupted: the finished modes ({', '.join(done)}) are kept in {partial}", file=sys.stderr)
        else:
            print(f"interrupted before a mode finished: nothing written to {args.out}", file=sys.stderr)
        return 130


def _main(args: EvalArgs, ns) -> int:
    """main() after parsing (Ctrl-C is main's)."""
    from duetwarp.cli import CliError, check_output_dir, configure_output, print_error

    configure_output(ns.verbose)
    from duetwarp.config import VARIANT_LABELS
    from duetwarp.evaluation.protocol import (CPU_SECONDS_PER_SAMPLE, check_memory, default_num_envs, evaluate,
                                              format_duration)
    from duetwarp.tables.paper_results import ROBOTS
    from duetwarp.evaluation.report import (ablation_table_markdown, table_values, transfer_table_markdown, write_json,
                                            write_text_atomic)
    from duetwarp.tables.robot_spec import ROBOT_NAMES, UnknownRobotError, get_robot
    from duetwarp.checkpoint import CheckpointError, file_sha256
    from duetwarp.simulation.physics import DeviceUnavailableError, resolve_device

    ck = None if args.checkpoint is None else Path(args.checkpoint)
    try:
        check_values(args)
    except CliError as exc:
        return print_error(exc)
    from duetwarp.evaluation.scenarios import baseline_from_args

    try:
        baseline = baseline_from_args(args)  # also refuses baseline-only flags without --baseline
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if baseline is not None and baseline.loco == "pd_stand" and args.checkpoint in (None, str(DEFAULT_CHECKPOINT)):
        ck = None
    from duetwarp.deployment.ship import ShipError, describe, read_metadata, reference_evaluation

    try:
        check_output_dir(args.out, "--out", overwrite=args.overwrite)
        if ck is not None and not ck.is_file():
            raise CheckpointError(f"checkpoint not found: {ck}")
        shipped = None if ck is None else read_metadata(ck)  # a shipped policy's .json must describe this file
    except (CliError, CheckpointError, ShipError) as exc:
        return print_error(exc)
    if shipped is not None:
        print(describe(shipped), file=sys.stderr)
    out = Path(args.out)

    def start_writing() -> None:
        """The work starts: with --overwrite, the earlier run's outputs go now (the folder never mixes two runs)."""
        if args.overwrite and out.is_dir():
            gone = clear_outputs(out)
            if gone:
                print(f"--overwrite: deleted the earlier {', '.join(p.name for p in gone)} in {out}", file=sys.stderr)

    if args.video is not None:
        from duetwarp.playback.video import VideoError, require_imageio

        try:
            if args.scenario == "protocol":
                raise CliError("--video applies to --scenario extreme_poses / height_transfer")
            check_output_dir(args.video, "--video", overwrite=args.overwrite)
            require_imageio()
        except (CliError, VideoError) as exc:
            return print_error(exc)
    if args.scenario != "protocol":
        if args.per_sample:
            print("error: --per-sample applies to the sampled-target protocol, not to --scenario", file=sys.stderr)
            return 2
        from duetwarp.evaluation.scenarios import scenario_main

        if args.robot is not None:
            try:
                get_robot(args.robot)
            except UnknownRobotError as exc:
                return print_error(exc)
        start_writing()
        rc = scenario_main(args, ck, baseline, _progress_printer())
        if rc == 0 and args.video is not None:
            from duetwarp.playback.video import record_scenario_videos

            written = record_scenario_videos(args.scenario, None if ck is None else str(ck), args.video,
                                             baseline=baseline, robot=args.robot,
                                             device=None if args.device == "auto" else args.device, seed=args.seed[0],
                                             progress=_progress_printer())
            print(f"wrote {len(written)} videos in {args.video}", file=sys.stderr)
        return rc
    modes = ("still", "move") if args.mode == "both" else (args.mode,)
    from duetwarp.tables.metrics import EVAL_RANGES

    ranges = dict(EVAL_RANGES)
    if args.ranges:
        try:
            ranges = read_ranges(args.ranges)
        except ValueError as exc:
            print(f"error: invalid --ranges: {exc}".replace("\n", " "), file=sys.stderr)
            return 2
    robots = list(ROBOT_NAMES) if args.transfer else [args.robot]
    results = {}
    partial_path = out / PARTIAL_NAME
    try:
        for name in robots:
            if name is not None:
                get_robot(name)
        dev = resolve_device(None if args.device == "auto" else args.device)
        n = args.num_envs or default_num_envs(args.samples, dev)
        check_memory(args.samples, n, dev, keep_samples=args.per_sample)
    except (UnknownRobotError, DeviceUnavailableError, ValueError) as exc:
        return print_error(exc)
    if dev == "cpu":
        runs = len(robots) * len(modes) * len(args.seed)
        batches = runs * -(-args.samples // n)
        per_batch = n * CPU_SECONDS_PER_SAMPLE
        parts = ([f"{len(robots)} robots"] if len(robots) > 1 else []) + [
            f"{len(modes)} mode{'s' if len(modes) > 1 else ''}",
            f"{len(args.seed)} seed{'s' if len(args.seed) > 1 else ''}",
            f"{args.samples} samples"]
        hint = "; a CUDA device takes minutes, --samples 2000 gives a quick look" if batches * per_batch > 600 else ""
        print(f"warning: evaluating on the CPU: {batches} batches of {n} envs ({' x '.join(parts)}), about "
              f"{format_duration(batches * per_batch)} at ~{per_batch:.1f} s per batch on a typical CPU (the progress "
              f"lines show this machine's pace and ETA){hint}", file=sys.stderr)
    sha = None if ck is None else file_sha256(ck)

    def keep_partial(name: str | None):
        """After each finished mode: write eval.partial.json with every mode finished so far (atomic)."""
        def write(res: dict) -> None:
            done = {**results, name or "default": res}
            write_json(partial_path, {"partial": True, "config": vars(args), "checkpoint_sha256": sha,
                                      "results": done})
        return write

    start_writing()
    try:
        for name in robots:
            results[name or "default"] = evaluate(
                None if ck is None else str(ck), robot=name, samples=args.samples, modes=modes,
                device=dev, num_envs=n, seeds=args.seed,
                ranges=ranges, baseline=baseline, keep_samples=args.per_sample, env_defaults=args.env_defaults,
                progress=_progress_printer(), on_mode_done=keep_partial(name))
    except (CheckpointError, UnknownRobotError, DeviceUnavailableError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    first = next(iter(results.values()))
    variant_col = VARIANT_LABELS[first["variant"]] if baseline is None else first["baseline"]["name"]

    def flat(metrics: dict) -> dict:
        """Metrics for the tables: (mean, std) with 2+ seeds, the mean alone with one (no spread was measured)."""
        return table_values(metrics, len(args.seed))

    # our own 200,000-sample workspace of this very checkpoint (a shipped policy's metadata quotes it), for the
    # ratio beside a smaller run's workspace; only where the protocol is the same (policy, ranges, robot)
    ref = None
    if baseline is None and not args.ranges and args.samples < 200_000 and ck is not None:
        ref = reference_evaluation(sha, [ck.with_suffix(".json"), DEFAULT_CHECKPOINT.with_suffix(".json")])

    def ref_workspace(res: dict) -> dict | None:
        """{mode: reference workspace m^3} for one robot's result, None where the reference is of another robot."""
        if ref is None or ref.get("robot") != res["robot"]:
            return None
        return {m: v["workspace"] for m, v in ref["modes"].items() if isinstance(v, dict) and "workspace" in v}

    what = (f"{ck} ({first['variant']}, trained on {first['trained_robot']}, {first['iteration']} iterations)"
            if baseline is None else f"{variant_col} (loco: {baseline.loco}{'' if ck is None else ' of ' + str(ck)})")
    md = [f"# Evaluation of {what}\n",
          f"{args.samples} samples per mode and seed, seeds {args.seed}, device {first['device']}.\n"]
    if ref is not None and any(ref_workspace(r) for r in results.values()):
        md.append(f"Workspace ratios are to this checkpoint's own 200,000-sample evaluation ({ref['source']}).\n")
    for name, res in results.items():
        md.append(f"## {res['robot']}\n")
        md.append(ablation_table_markdown({m: flat(res["modes"][m]) for m in modes}, variant=variant_col,
                                          mode=modes, samples=args.samples, reference_workspace=ref_workspace(res)))
    if baseline is not None or first["variant"] == "roboduet":
        from duetwarp.evaluation.report import baseline_table_markdown

        md.append("## Solvability and workspace (model-based baselines)\n")
        md.append(baseline_table_markdown({variant_col: {m: flat(first["modes"][m]) for m in modes}}, modes=modes))
    if args.transfer:
        label = {"go1_arx5": "Go1", "go2_arx5": "Go2", "a1_arx5": "A1"}
        ours = {label[r]: {m: flat(results[r]["modes"][m]) for m in modes} for r in results if r in label}
        md.append("## Zero-shot transfer\n")
        md.append(transfer_table_markdown(ours, robots=ROBOTS, samples=args.samples))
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
    write_text_atomic(out / "table.md", text)
    partial_path.unlink(missing_ok=True)  # eval.json now holds everything the partial file had
    print(text)
    print(f"wrote {out / 'eval.json'} and {out / 'table.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
