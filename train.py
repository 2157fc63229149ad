"""Train RoboDuet policies: `python train.py --robot go1_arx5 [--variant roboduet] [--num-envs N] ...`.

Named settings: `python train.py --preset shipped_roboduet` (duetwarp/presets/; `python -m duetwarp.presets` lists
them) or `--config FILE` (a JSON file of the same form); flags given here win over the preset.

Multi-GPU: `torchrun --nproc_per_node=2 train.py ...` (one env copy per rank, gradients all-reduced).
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Parse the CLI into a TrainConfig and run the trainer; bad input exits with one line and code 2.

    With --resume (or --init-from), every training setting not given on the command line (robot, variant, env count,
    schedule, PPO settings, seed, ...) is taken from the checkpoint, which is checked before the env is built.
    Exit codes: 0 done (or stopped by --max-iterations / --max-minutes), 2 bad input (one ``error:`` line before the
    env is built; also another trainer in the run dir), 1 a diverged run (non-finite losses or parameters) or a CUDA
    graph capture failure, 130 Ctrl-C / SIGTERM.
    """
    from duetwarp.cli import configure_output, parse_dataclass
    from duetwarp.config import TrainConfig
    from duetwarp.presets import preset_names

    cfg, given, ns = parse_dataclass(TrainConfig, argv, prog="train.py", description=__doc__, help_notes={
        "resume": "Every training setting not given here (robot, variant, env count, schedule, PPO, seed) comes from "
                  "the checkpoint (never --max-iterations, a cap of one invocation); the run continues in the "
                  "checkpoint's run dir unless --run-dir is given. A larger --stage2-iterations extends the "
                  "schedule.",
        "run_dir": "With --resume: the checkpoint's own run dir.",
        "preset": f"Shipped: {', '.join(preset_names())}."}, extra=_add_config_flag)
    configure_output(ns.verbose)
    from duetwarp.cli import CliError, check_output_dir, print_error
    from duetwarp.config import UnknownVariantError
    from duetwarp.ppo import GraphCaptureError
    from duetwarp.learning.resume import RunDirBusyError, checkpoint_run_dir, inherit_settings
    from duetwarp.tables.robot_spec import UnknownRobotError
    from duetwarp.checkpoint import CheckpointError, load_checkpoint
    from duetwarp.learning.runner import DivergenceError, Runner
    from duetwarp.simulation.physics import DeviceUnavailableError

    try:
        preset_note = None
        if cfg.preset is not None or ns.config is not None:  # before the recipe, which keeps what the preset named
            preset_note, applied = _apply_preset(cfg, given, ns.config)
            given = set(given) | applied
        run_dir = cfg.run_dir
        source = cfg.resume or cfg.init_from  # a continuation keeps the run's settings too unless given
        ck = None
        if source:
            flag = "resume" if cfg.resume else "init-from"
            ck = load_checkpoint(source)
            taken = inherit_settings(cfg, ck, given)
            if taken:
                print(f"{flag}: from the checkpoint: " + ", ".join(f"{k.replace('_', '-')} {v}"
                                                                  for k, v in taken.items()), file=sys.stderr)
            cfg.validate()
            _warn_past_schedule(cfg)
            if ck["iteration"] >= cfg.total_iterations:
                raise CliError(_nothing_to_train(source, int(ck["iteration"]), cfg))
            if cfg.resume:
                run_dir = run_dir or checkpoint_run_dir(source, ck)
        if not cfg.resume and (not cfg.init_from or {"recipe", "recipe_without"} & set(given)):
            from duetwarp.recipes import apply_recipe

            cfg.validate()  # unknown recipe / switch names: one line before anything is set
            # a continuation keeps its run's resolved recipe unless --recipe is given
            applied = apply_recipe(cfg, given)
            if applied and cfg.recipe != "paper":
                print(f"recipe {cfg.recipe}: " + ", ".join(applied), file=sys.stderr)
        check_output_dir(run_dir or "runs", "--run-dir")
        if not source:
            cfg.validate()
            _warn_past_schedule(cfg)
        if preset_note:
            print(preset_note, file=sys.stderr)
        runner = Runner(cfg, checkpoint=ck)  # read once: the Runner checks it and drops it after restoring
        del ck  # no second copy of a full checkpoint's env state while training
    except (UnknownRobotError, UnknownVariantError, CheckpointError, DeviceUnavailableError, ValueError) as exc:
        return print_error(exc)
    try:
        path = runner.learn()
    except KeyboardInterrupt:
        return 130
    except RunDirBusyError as exc:  # another trainer took the run dir after the check before the env
        return print_error(exc)
    except (GraphCaptureError, DivergenceError) as exc:
        print_error(exc)
        return 1
    from duetwarp.ppo.distributed import shutdown

    shutdown()  # torchrun: leave the process group together
    if path is not None:
        print(f"final checkpoint: {path}")
    return 0


def _add_config_flag(parser) -> None:
    """train.py --config FILE (a settings file of the presets' form; not a TrainConfig field)."""
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="JSON file of train.py settings in the presets' form (duetwarp/presets/*.json: "
                             "TrainConfig leaf names such as num_envs, lr, arm_fk_orientation; preset_version and doc "
                             "optional), applied like --preset: flags given here win. Excludes --preset, --resume and "
                             "--init-from.")


def _apply_preset(cfg, given, config_file):
    """Apply --preset NAME or --config FILE to a new run's cfg under the flags given; returns (the console line that
    names it and what it set, the setting names it set: they count as given for the recipe). One-line errors."""
    from duetwarp.cli import CliError
    from duetwarp.presets import apply_preset, load_config_file, load_preset

    flag = f"--preset {cfg.preset}" if cfg.preset is not None else f"--config {config_file}"
    if cfg.preset is not None and config_file is not None:
        raise CliError("--preset and --config exclude each other (copy the preset's file, duetwarp/presets/"
                       f"{cfg.preset}.json, edit it and give it with --config)")
    if cfg.resume or cfg.init_from:
        raise CliError(f"{flag} sets a new run's settings and {'--resume' if cfg.resume else '--init-from'} keeps "
                       "its checkpoint's: leave the preset out (give flags to change settings)")
    preset = load_preset(cfg.preset) if cfg.preset is not None else load_config_file(config_file)
    applied = apply_preset(cfg, preset, set(given))
    name = f"preset {preset.name} (version {preset.version})" if preset.name else preset.source
    shown = ", ".join(f"{k.replace('_', '-')} {v}" for k, v in preset.settings.items() if k in applied)
    kept = sorted("--" + k.replace("_", "-") for k in set(preset.settings) - applied)
    note = f"{name}: {shown or 'nothing'}" + (f"; given here instead: {', '.join(kept)}" if kept else "")
    return note, applied


def _warn_past_schedule(cfg) -> None:
    """Warn (stderr) that a --max-iterations past the schedule's end does not extend the schedule."""
    end = cfg.switch_iteration + cfg.stage2_iterations
    if cfg.max_iterations is not None and cfg.max_iterations > end:
        print(f"warning: --max-iterations {cfg.max_iterations} is past the end of the schedule (iteration {end}): "
              f"training stops at iteration {end}; --max-iterations only stops a run early, a larger "
              "--stage2-iterations trains longer", file=sys.stderr)


def _nothing_to_train(source: str, iteration: int, cfg) -> str:
    """The error of a continuation whose checkpoint is already at the iteration this invocation would stop at,
    with the advice that lets it go on: a larger --stage2-iterations at the schedule's end, else --max-iterations."""
    switch, end = cfg.switch_iteration, cfg.switch_iteration + cfg.stage2_iterations
    if iteration < end:  # stopped by this invocation's --max-iterations, not by the schedule
        return (f"checkpoint {source} is at iteration {iteration} and --max-iterations {cfg.max_iterations} stops "
                f"this invocation at iteration {cfg.max_iterations}: nothing to train; give a --max-iterations above "
                f"{iteration} (the schedule ends at iteration {end}) or leave it out")
    schedule = (f"--stage1-iterations {cfg.stage1_iterations} + --stage2-iterations {cfg.stage2_iterations}"
                if cfg.two_stage else f"--stage2-iterations {cfg.stage2_iterations}")
    return (f"checkpoint {source} is at iteration {iteration}, the end of its schedule ({schedule}): nothing to "
            f"train; to go on, pass a --stage2-iterations above {iteration - switch} (the schedule then ends at "
            f"iteration {switch} + --stage2-iterations)")


if __name__ == "__main__":
    sys.exit(main())
