"""Sim-to-sim: replay an exported policy in native MuJoCo and compare its tracking with Newton (DuetEnv).

The MuJoCo side loads the robot's scene file (``spec.scene_path``, which includes the same MJCF from
``robots/``), sets the control settings DuetEnv uses (dt 0.005 s, 4 substeps per 0.02 s policy step,
position actuators with the spec's PD gains / effort limits / armature, implicitfast, SimConfig's cone and
impratio, friction 1.0, Newton solver with SimConfig's iteration caps) and computes every observation with numpy from
MuJoCo's ``qpos``/``qvel``/``xpos``/``xmat`` - none of the Warp kernels is used. The policy is the
deployable :class:`duetwarp.deployment.export.DeployPolicy` (or an exported ``.ts``/``.onnx`` file) with the env's
guidance wiring: the arm's guidance output of step t is the loco pitch/roll command of step t + 1.

The Newton side runs the same targets through ``DuetEnv`` (CPU, ``randomize=False``, frozen commands
via ``env.set_commands``) with the training-side policy objects of the checkpoint. Both simulators start
from the identical state (Newton's reset state, default pose, zero velocity, copied into MuJoCo).

Per target (held ``hold_s`` = 6 s, errors averaged over the last ``measure_s`` = 2 s as in the evaluation
protocol): velocity errors vx, vy [m/s], wz [rad/s]; EE errors l [m], p, y [rad], D [m], alpha, beta,
gamma [rad]; survival = the trunk stays above 0.26 m after the first ``settle_s`` and (Newton) the
episode never terminated.

CLI: ``python -m duetwarp.deployment.sim2sim CHECKPOINT [--targets N] [--out out.json]
[--policy-file DIR/policy.onnx]``.

The package: ``protocol`` (targets, timing, geometry, errors), ``mujoco_side`` (native MuJoCo replay,
policy files), ``newton_side`` (DuetEnv run, state transfer); the comparison, its report and the CLI are here.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np

from duetwarp.deployment.export import deploy_policy_from_checkpoint
from duetwarp.tables.robot_spec import get_robot
from duetwarp.checkpoint import CheckpointError, env_config_from_checkpoint, file_sha256, load_checkpoint
from duetwarp.deployment.sim2sim.mujoco_side import (MjIndex, MujocoReplay, build_mujoco_model, check_policy_file,
                                                     policy_from_file, run_mujoco)
from duetwarp.deployment.sim2sim.newton_side import (copy_newton_state, initial_obs_difference, make_newton_env,
                                                     newton_qpos, reset_newton, run_newton, sim2sim_env_config)
from duetwarp.deployment.sim2sim.protocol import (ERROR_KEYS, GAIT_FREQUENCY, TARGET_KEYS, TARGETS, PolicyFn,
                                                  Sim2SimProtocol, aggregate, euler_zyx_to_mat, fixed_targets,
                                                  gait_clock, included_angles_of, lpy_of_point, quat_wxyz_to_rpy,
                                                  rot6d_to_mat, rot_6d, rot_z)


def compare(checkpoint: str | Path, *, n_targets: int | None = 6, proto: Sim2SimProtocol | None = None,
            policy_file: str | Path | None = None, progress: Callable[[str], None] | None = print) -> dict[str, Any]:
    """Run the fixed targets in native MuJoCo and in Newton; returns per-target and aggregate results."""
    proto = proto or Sim2SimProtocol()
    ck = load_checkpoint(checkpoint)
    if policy_file:
        check_policy_file(policy_file, checkpoint)
    spec = get_robot(str(ck["robot"]))
    cfg = sim2sim_env_config(env_config_from_checkpoint(ck, source=checkpoint))
    targets = fixed_targets(n_targets)
    policy: PolicyFn = policy_from_file(policy_file) if policy_file else deploy_policy_from_checkpoint(ck, cfg)
    t0 = time.perf_counter()
    env = make_newton_env(spec.name, len(targets), cfg)
    reset_newton(env, targets)
    probe = MujocoReplay(spec, policy, cfg)
    obs_diff = initial_obs_difference(env, probe, targets)
    starts = [newton_qpos(env, k, probe) for k in range(len(targets))]
    if progress:
        progress(f"initial observations: max |MuJoCo - Newton| = {obs_diff:.2e}")
    t1 = time.perf_counter()
    newton_rows = run_newton(env, ck, targets, proto)
    t2 = time.perf_counter()
    mj_rows = run_mujoco(spec, policy, targets, proto, cfg, start_qpos=starts)
    t3 = time.perf_counter()
    if progress:
        progress(f"newton {t2 - t1:.1f} s, mujoco {t3 - t2:.1f} s (env build {t1 - t0:.1f} s)")
    for a, b in zip(mj_rows, newton_rows):
        a["ee_xyz_gap_to_newton"] = float(np.linalg.norm(np.subtract(a["mean_ee_xyz"], b["mean_ee_xyz"])))
        a["max_height_gap_to_newton"] = float(np.max(np.abs(np.subtract(a["heights"], b["heights"]))))
    return {
        "checkpoint": str(checkpoint), "checkpoint_sha256": file_sha256(checkpoint), "robot": spec.name,
        "variant": ck["variant"], "iteration": int(ck.get("iteration", -1)),
        "policy": str(policy_file) if policy_file else "DeployPolicy from the checkpoint",
        "protocol": dataclasses.asdict(proto), "device": "cpu", "mujoco_version": mujoco.__version__,
        "targets": [{"name": n, **dict(zip(TARGET_KEYS, t.tolist()))} for n, t in targets],
        "initial_obs_max_abs_diff": obs_diff,
        "mujoco": {"per_target": mj_rows, "mean": aggregate(mj_rows)},
        "newton": {"per_target": newton_rows, "mean": aggregate(newton_rows)},
        "elapsed_s": {"newton": t2 - t1, "mujoco": t3 - t2},
    }


UNITS = {"vx": "m/s", "vy": "m/s", "wz": "rad/s", "l": "m", "p": "rad", "y": "rad", "D": "m", "alpha": "rad",
         "beta": "rad", "gamma": "rad", "survival": "%"}
"""Units of the reported columns."""


def markdown(res: dict[str, Any]) -> str:
    """Markdown tables of a compare() result: mean errors side by side, then per target D / gamma / survival."""
    mj, nt = res["mujoco"]["mean"], res["newton"]["mean"]
    lines = ["| metric | MuJoCo (native C) | Newton (DuetEnv) | abs diff |", "| --- | ---: | ---: | ---: |"]
    for k in ERROR_KEYS + ("survival",):
        fmt, dfmt = ("{:.1f}", "{:.1f}") if k == "survival" else ("{:.3f}", "{:.1e}")
        cells = (fmt.format(mj[k]), fmt.format(nt[k]), dfmt.format(abs(mj[k] - nt[k])))
        lines.append(f"| {k} [{UNITS[k]}] | " + " | ".join(cells) + " |")
    lines += ["", "| target | D MuJoCo [m] | D Newton [m] | gamma MuJoCo [rad] | gamma Newton [rad] | "
              "min trunk z MuJoCo / Newton [m] | survived MuJoCo / Newton | window-mean EE gap [m] | "
              "max trunk z gap [m] |",
              "| --- | ---: | ---: | ---: | ---: | ---: | :---: | ---: | ---: |"]
    for a, b in zip(res["mujoco"]["per_target"], res["newton"]["per_target"]):
        yn = lambda r: "yes" if r["survived"] else "no"  # noqa: E731
        lines.append(f"| {a['name']} | {a['errors']['D']:.3f} | {b['errors']['D']:.3f} | {a['errors']['gamma']:.3f} | "
                     f"{b['errors']['gamma']:.3f} | {a['min_height']:.3f} / {b['min_height']:.3f} | "
                     f"{yn(a)} / {yn(b)} | "
                     f"{a['ee_xyz_gap_to_newton']:.1e} | {a['max_height_gap_to_newton']:.1e} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """CLI: run compare() and print the tables (and write --json)."""
    from duetwarp.cli import CliError, Parser, add_verbose, check_output_file, configure_output, print_error

    ap = Parser(prog="python -m duetwarp.deployment.sim2sim", description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="duetwarp checkpoint (.pt)")
    ap.add_argument("--targets", type=int, default=6, help=f"number of fixed targets (1..{len(TARGETS)}, default 6)")
    ap.add_argument("--out", "--json", dest="out", default=None,
                    help="write the full result here as JSON (also accepted as --json; checked before the run)")
    ap.add_argument("--policy-file", default=None, help="replay an exported policy.ts / policy.onnx in MuJoCo instead")
    ap.add_argument("--hold-s", type=float, default=Sim2SimProtocol.hold_s, help="seconds per target")
    ap.add_argument("--measure-s", type=float, default=Sim2SimProtocol.measure_s, help="measured window [s]")
    add_verbose(ap)
    args = ap.parse_args(argv)
    configure_output(args.verbose)
    try:
        proto = check_timing(args.hold_s, args.measure_s)
        fixed_targets(args.targets)  # --targets in range, before the checkpoint is read
        if args.out:
            check_output_file(args.out, "--out")
        res = compare(args.checkpoint, n_targets=args.targets, policy_file=args.policy_file, proto=proto,
                      progress=lambda s: print(s, file=sys.stderr))
    except (CheckpointError, CliError, ValueError) as exc:
        return print_error(exc)
    except ImportError as exc:  # onnxruntime for --policy-file *.onnx
        return print_error(f"{exc} (install the [export] extra: pip install -e '.[export]')")
    print(markdown(res))
    if args.out:
        from duetwarp.evaluation.report import write_text_atomic

        write_text_atomic(args.out, json.dumps(res, indent=1))
    return 0


def check_timing(hold_s: float, measure_s: float) -> Sim2SimProtocol:
    """The protocol of --hold-s / --measure-s, checked before anything is built: CliError (one line naming the
    flags) for a non-finite value or a window that does not fit (0 < --measure-s <= --hold-s, --hold-s above the
    settle time)."""
    import math

    from duetwarp.cli import CliError
    from duetwarp.deployment.export import POLICY_DT

    for flag, value in (("--hold-s", hold_s), ("--measure-s", measure_s)):
        if not math.isfinite(value):
            raise CliError(f"{flag} must be a finite number of seconds, got {value}")
    proto = Sim2SimProtocol(hold_s=hold_s, measure_s=measure_s)
    try:
        proto.steps(POLICY_DT)
    except ValueError:
        raise CliError(f"need 0 < --measure-s <= --hold-s and --hold-s above the {proto.settle_s:g} s settle time "
                       f"(policy steps of {POLICY_DT:g} s), got --hold-s {hold_s:g} "
                       f"--measure-s {measure_s:g}") from None
    return proto


__all__ = ["MujocoReplay", "Sim2SimProtocol", "TARGETS", "fixed_targets", "TARGET_KEYS", "ERROR_KEYS",
           "build_mujoco_model",
           "compare", "run_mujoco", "run_newton", "make_newton_env", "reset_newton", "sim2sim_env_config",
           "copy_newton_state", "newton_qpos", "initial_obs_difference", "policy_from_file", "check_policy_file",
           "markdown", "main",
           "check_timing",
           "gait_clock", "quat_wxyz_to_rpy", "euler_zyx_to_mat", "rot_6d", "rot6d_to_mat", "lpy_of_point",
           "included_angles_of", "aggregate", "rot_z", "GAIT_FREQUENCY", "MjIndex", "PolicyFn"]
