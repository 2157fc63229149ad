"""Is the arm's tracking error the policy's choice or its execution? The commanded joint targets' pose against the pose reached.

The evaluation's orientation error ζ stays far above what the arm's kinematics allow on the same targets
(reach_floor.py). Either the policy *commands* arm joint targets whose forward kinematics are already far from the
target pose (its choice), or it commands a good pose and the arm's PD drive does not get there (execution: gravity
sag under the effort limits, joint limits, self-collision, contacts). This runs the evaluation protocol itself
(``duetwarp.evaluation.protocol.evaluate``: targets drawn per sample, 4 s to reach, errors averaged over the next
2 s, deterministic actions, the checkpoint's own env config under the evaluation settings) and, at every policy step
of the measurement window, reads from the env's buffers (nothing in the library is changed; the policy is wrapped
from outside by replacing ``protocol.build_policy`` for the run):

- the achieved EE pose (``ee_state``, what the evaluation averages) and the joint angles q (``StepState.jq``);
- the commanded arm targets q* = clip(default + arm_action_scale * clip(a, +-clip_actions), joint limits) -- what
  ``apply_actions_kernel`` writes into ``arm_target`` and Newton's ``joint_target_q`` -- and the unclipped
  default + scale * a, to tell how often the policy asks beyond a joint limit;
- the pose the arm would have at q*: forward kinematics of the arm chain (``duetwarp.ppo.arm_fk.ArmOrientationFK``,
  the MJCF's chain) from the same trunk pose (its roll, pitch and height; the yaw-only frame ``ee_frame_height``
  above the ground), as a second ``ee_state`` that the evaluation's own ``window_errors`` scores against the targets;
- FK(q) of the same chain, which must equal the achieved pose (a consistency check, printed);
- the arm's PD torque against its effort limit and q against its joint limits.

Units: D [m], ζ and θ [rad] (the evaluation's definitions, ``window_errors``), joint gaps q* - q [rad], shares [%].
Per sample everything is a mean over the window's steps (shares: of the window's steps, or of the samples with the
condition at any step where said). Rows: all samples, those without self-collision (the set the evaluation's tables
average), the self-collided ones (collided or fell before the push, as the evaluation counts them), and the
collision-free ones split by |target pitch| at error_breakdown.py's edge 0.33 pi (1.04 rad).

    python lab/analysis/arm_command_gap.py --checkpoint CK.pt --samples 512 [--mode still|move|both] \\
        --out benchmarks/results/arm_command_gap_<device>_<date> [--num-envs 64] [--seed 0] [--device cpu]

Writes arm_command_gap.md (tables), arm_command_gap.npz (per-sample arrays per mode, ``<mode>_<name>``) and
arm_command_gap.json (configuration, timing, consistency checks) in --out. On a 2-core CPU machine 512 still samples
(8 batches of 64) took 73 s (2026-12-24, benchmarks/results/arm_command_gap_cpu_2026-12-24/).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling error_breakdown.py, also from a test

from error_breakdown import BINS  # noqa: E402  (the |pitch| bin edges of the existing breakdown)

PITCH_EDGE = float(next(edges for _, key, _, edges in BINS if key == "target_pitch")[1])
"""|target pitch| edge [rad] of error_breakdown.py's pitch bins (0.33 pi = 1.037 rad)."""
ARM = 6
"""Arm joints."""
LIMIT_MARGIN = 0.02
"""A joint angle within this of a joint limit [rad] counts as at the limit."""
TORQUE_SATURATION = 0.99
"""A PD torque of at least this share of the effort limit counts as saturated."""
ERROR_KEYS = ("D", "zeta", "theta")
"""The evaluation's errors compared here."""


# ---------------------------------------------------------------------------------------------- kinematics
class ArmFK:
    """Forward kinematics of the arm chain from a trunk pose to the EE point and rotation in the yaw-only frame.

    ``pose(q, roll, pitch, z)``: arm joint angles q (n, 6) [rad], trunk Z-Y-X roll and pitch (n,) [rad] and trunk
    origin height z (n,) [m above the ground] -> (EE point (n, 3) [m] in the yaw-only frame whose origin is
    frame_height above the ground below the trunk origin, EE rotation (n, 3, 3) in that frame), float64. The chain
    is duetwarp.ppo.arm_fk.ArmOrientationFK's (the MJCF's fixed transforms and hinge axes, RobotSpec.ee_offset),
    fed a synthetic arm observation holding only q - default and the roll / pitch."""

    def __init__(self, robot: str, frame_height: float) -> None:
        """Chain of robot; frame_height [m] is EnvConfig.commands.ee_frame_height."""
        import torch

        from duetwarp.ppo.arm_fk import ArmOrientationFK
        from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots, layout_size
        from duetwarp.tables.robot_spec import get_robot

        self.fk = ArmOrientationFK(robot, with_position=True).double()
        slots = block_slots(ARM_OBS_LAYOUT)
        self.width = layout_size(ARM_OBS_LAYOUT)
        self.q_offset = slots["arm_q_minus_default"].offset
        self.rp_offset = slots["base_roll_pitch"].offset
        self.default = torch.as_tensor(get_robot(robot).default_arm_q, dtype=torch.float64)
        self.frame_height = float(frame_height)

    def pose(self, q, roll, pitch, z):
        """(point (n, 3) m, rotation (n, 3, 3)) in the yaw-only frame; torch float64 in, torch float64 out."""
        import torch

        from duetwarp.evaluation.protocol import rot6d_to_matrix

        q = torch.as_tensor(q, dtype=torch.float64)
        n = q.shape[0]
        obs = torch.zeros(n, self.width, dtype=torch.float64)
        obs[:, self.q_offset:self.q_offset + ARM] = q - self.default
        obs[:, self.rp_offset] = torch.as_tensor(roll, dtype=torch.float64)
        obs[:, self.rp_offset + 1] = torch.as_tensor(pitch, dtype=torch.float64)
        with torch.no_grad():
            out = self.fk(obs)  # (n, 6 + 3): 6D rotation, then the EE point relative to the trunk origin
        point = out[:, 6:9].clone()
        point[:, 2] += torch.as_tensor(z, dtype=torch.float64) - self.frame_height
        return point, rot6d_to_matrix(out[:, 0:6])

    def ee_state(self, q, roll, pitch, z):
        """The pose at q as an ``ee_state`` row (n, 12) in EE_STATE_COLUMNS order: l [m], p, y, alpha, beta,
        gamma [rad], the 6D rotation (first two columns) -- what the evaluation's window_errors reads."""
        import torch

        from duetwarp.ppo.arm_fk import included_angles

        point, R = self.pose(q, roll, pitch, z)
        return torch.cat([lpy_from_point(point), included_angles(R), R[:, :, 0], R[:, :, 1]], dim=1)


def lpy_from_point(p):
    """(n, 3) yaw-frame points [m] -> (l [m], p [rad], y [rad]) as km.lpy_from_point (torch)."""
    import torch

    l = torch.linalg.vector_norm(p, dim=-1)
    return torch.stack([l, torch.atan2(p[:, 2], torch.hypot(p[:, 0], p[:, 1])), torch.atan2(p[:, 1], p[:, 0])], 1)


def commanded_arm_targets(arm_actions, default_q, scale: float, clip: float, lower, upper):
    """(raw, target) arm joint targets (n, 6) [rad] of arm actions (n, >= 6) as apply_actions_kernel forms them in
    stage 2: raw = default + scale * clamp(a, -clip, clip); target = raw clamped to [lower, upper] (torch float64)."""
    import torch

    a = torch.as_tensor(arm_actions, dtype=torch.float64)[:, :ARM].clamp(-clip, clip)
    d, lo, hi = (torch.as_tensor(x, dtype=torch.float64) for x in (default_q, lower, upper))
    raw = d + scale * a
    return raw, torch.minimum(torch.maximum(raw, lo), hi)


def env_arm_limits(env) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (6,) [rad] of the arm joints as the env clamps its targets (JointDefaults.q_lower/q_upper)."""
    from duetwarp.kernels.env_structs import LEG_JOINT_COUNT

    lo, hi = env.q_lower.numpy(), env.q_upper.numpy()
    return lo[LEG_JOINT_COUNT:LEG_JOINT_COUNT + ARM].astype(np.float64), \
        hi[LEG_JOINT_COUNT:LEG_JOINT_COUNT + ARM].astype(np.float64)


def read_step(env, fk: ArmFK) -> dict[str, Any]:
    """One step's reading of env (after its step): achieved ee_state, q, commanded targets (from the env's arm
    actions, and the env's own arm_target buffer), the FK poses at the targets and at q, and the arm's PD torques
    (torch float64 host tensors)."""
    import torch
    import warp as wp

    from duetwarp.kernels.env_structs import JOINT_COUNT, LEG_JOINT_COUNT
    from duetwarp.tables.obs_layout import BASE_COL

    n = env.num_envs
    arm = slice(LEG_JOINT_COUNT, LEG_JOINT_COUNT + ARM)
    t = lambda a: wp.to_torch(a).detach().to("cpu", torch.float64).clone()  # noqa: E731
    base = t(env.base_state)
    q = t(env.jq).view(n, JOINT_COUNT)[:, arm]
    tau = t(env.tau).view(n, JOINT_COUNT)[:, arm]
    actions = t(env.arm_actions)
    lo, hi = env_arm_limits(env)
    acfg = env.cfg.actions
    raw, target = commanded_arm_targets(actions, env.spec.default_arm_q, acfg.arm_action_scale, acfg.clip_actions,
                                        lo, hi)
    roll, pitch, z = base[:, BASE_COL["roll"]], base[:, BASE_COL["pitch"]], base[:, BASE_COL["z"]]
    return {"ee": t(env.ee_state), "q": q, "tau": tau, "actions": actions[:, :ARM], "raw": raw, "target": target,
            "buffer_target": t(env.arm_target), "ee_cmd": fk.ee_state(target, roll, pitch, z),
            "ee_fkq": fk.ee_state(q, roll, pitch, z)}


# ---------------------------------------------------------------------------------------------- recording
class CommandGapRecorder:
    """The evaluation's policy, wrapped: before each policy call it reads the state the previous env step left
    (run_batch records the window's ee_state right after steps reach .. reach + measure - 1, so calls
    reach + 1 .. reach + measure see exactly those states) and at the window's end turns the readings into
    per-sample window means (``batches``, one dict per batch, in the evaluation's order)."""

    def __init__(self, inner: Callable, env, proto) -> None:
        """inner: the policy evaluate() built; env: its env; proto: its EvalProtocol."""
        self.inner, self.env = inner, env
        self.fk = ArmFK(env.spec.name, env.cfg.commands.ee_frame_height)
        self.reach = int(round(proto.reach_s / env.dt))
        self.meas = int(round(proto.measure_s / env.dt))
        lo, hi = env_arm_limits(env)
        import torch

        self.lower, self.upper = torch.as_tensor(lo), torch.as_tensor(hi)
        self.effort = torch.as_tensor(np.asarray(env.spec.arm_effort_limit, np.float64))
        self.batches: list[dict[str, np.ndarray]] = []
        self.max_buffer_mismatch = 0.0
        self.calls = 0
        self.cmds: dict[str, np.ndarray] | None = None
        self.steps: list[dict[str, Any]] = []

    def begin_batch(self, env, cmds: dict[str, np.ndarray]) -> None:
        """run_batch calls this once the batch's targets are set: keep them, restart the step count."""
        begin = getattr(self.inner, "begin_batch", None)
        if begin is not None:
            begin(env, cmds)
        self.cmds = {k: np.asarray(v) for k, v in cmds.items()}
        self.calls = 0
        self.steps = []

    def __call__(self, v) -> None:
        """Read the previous step's state when it is a window step, then let the policy act."""
        k = self.calls - 1 - self.reach  # window index of the step just taken
        if 0 <= k < self.meas:
            s = read_step(self.env, self.fk)
            self.max_buffer_mismatch = max(self.max_buffer_mismatch,
                                           float((s["target"] - s["buffer_target"]).abs().max()))
            self.steps.append(s)
            if k == self.meas - 1:
                self.batches.append(self._finish())
                self.steps = []
        self.calls += 1
        self.inner(v)

    def _finish(self) -> dict[str, np.ndarray]:
        """Per-sample window means of this batch's readings."""
        import torch

        from duetwarp.evaluation.protocol import lpy_to_xyz as xyz
        from duetwarp.evaluation.protocol import rot6d_to_matrix, rotation_angle, window_errors
        from duetwarp.tables import metrics as M
        from duetwarp.tables.obs_layout import EE_LPY, EE_ROT6D

        c = self.cmds
        st = {key: torch.stack([s[key] for s in self.steps]) for key in self.steps[0]}  # (T, n, ...)
        T, n = st["q"].shape[:2]
        zero_vel = torch.zeros(T, n, 3, dtype=torch.float64)
        targets = (torch.zeros(n, 3, dtype=torch.float64),
                   torch.as_tensor(np.stack([c["l"], c["p"], c["y"]], 1), dtype=torch.float64),
                   torch.as_tensor(M.quat_to_matrix(c["quat"]), dtype=torch.float64))
        out: dict[str, np.ndarray] = {}
        for tag, ee in (("ach", st["ee"]), ("cmd", st["ee_cmd"]), ("fkq", st["ee_fkq"])):
            errs = window_errors(zero_vel, ee, *targets)
            for key in ERROR_KEYS:
                out[f"{tag}_{key}"] = errs[key].numpy()

        ach, cmd, fkq = (st[k] for k in ("ee", "ee_cmd", "ee_fkq"))
        R = {k: rot6d_to_matrix(st[k][..., EE_ROT6D]) for k in ("ee", "ee_cmd", "ee_fkq")}
        out["exec_D"] = torch.linalg.vector_norm(xyz(cmd[..., EE_LPY]) - xyz(ach[..., EE_LPY]), dim=-1).mean(0).numpy()
        out["exec_zeta"] = rotation_angle(R["ee_cmd"], R["ee"]).mean(0).numpy()
        out["fkq_point_diff_max"] = torch.linalg.vector_norm(xyz(fkq[..., EE_LPY]) - xyz(ach[..., EE_LPY]),
                                                             dim=-1).amax(0).numpy()
        out["fkq_angle_diff_max"] = rotation_angle(R["ee_fkq"], R["ee"]).amax(0).numpy()
        gap = st["target"] - st["q"]
        out["gap_abs"] = gap.abs().mean(0).numpy()
        out["gap_signed"] = gap.mean(0).numpy()
        out["q_mean"] = st["q"].mean(0).numpy()
        out["target_mean"] = st["target"].mean(0).numpy()
        out["raw_target_mean"] = st["raw"].mean(0).numpy()
        beyond = (st["raw"] < self.lower) | (st["raw"] > self.upper)
        out["beyond_limit_share"] = beyond.double().mean(0).numpy()  # of the window's steps, per joint
        out["beyond_limit_any"] = beyond.any(0).numpy()  # (n, 6) at any window step
        clip = self.env.cfg.actions.clip_actions
        out["action_clipped_share"] = (st["actions"].abs() >= clip).double().mean(0).numpy()
        out["torque_saturated_share"] = (st["tau"].abs() >= TORQUE_SATURATION * self.effort).double().mean(0).numpy()
        at_limit = (st["q"] <= self.lower + LIMIT_MARGIN) | (st["q"] >= self.upper - LIMIT_MARGIN)
        out["q_at_limit_share"] = at_limit.double().mean(0).numpy()
        return out


def run(checkpoint: str, *, samples: int, modes: Sequence[str] = ("still",), device: str = "cpu",
        num_envs: int | None = None, seed: int = 0, proto=None,
        progress: Callable[[str, bool], None] | None = None) -> dict[str, Any]:
    """The evaluation protocol (protocol.evaluate, keep_samples) with a CommandGapRecorder around its policy.

    Returns {"evaluation": evaluate()'s result without per_sample, "per_sample": {mode: {name: array}}} where each
    mode's arrays are evaluate.py --per-sample's (targets, err_*, self_collision, ...) plus the recorder's (ach_*,
    cmd_*, fkq_*, exec_*, gap_*, ... see CommandGapRecorder._finish), "max_buffer_mismatch" [rad] (the computed
    targets against the env's arm_target buffer) and "elapsed_s"."""
    import duetwarp.evaluation.protocol as P

    holder: dict[str, CommandGapRecorder] = {}
    original = P.build_policy

    def build(env, ck, baseline=None):
        if baseline is not None:
            raise ValueError("arm_command_gap measures a checkpoint's policy, not a baseline")
        holder["rec"] = CommandGapRecorder(original(env, ck, baseline), env, proto or P.EvalProtocol())
        return holder["rec"]

    t0 = time.perf_counter()
    P.build_policy = build
    try:
        res = P.evaluate(checkpoint, samples=samples, modes=tuple(modes), device=device, num_envs=num_envs,
                         seeds=(seed,), proto=proto, keep_samples=True, progress=progress)
    finally:
        P.build_policy = original
    elapsed = time.perf_counter() - t0
    rec = holder["rec"]
    n = res["num_envs"]
    per_mode_batches = -(-samples // n)
    if len(rec.batches) != per_mode_batches * len(modes):
        raise RuntimeError(f"recorded {len(rec.batches)} batches, expected {per_mode_batches * len(modes)}")
    per_sample = res.pop("per_sample")
    for i, mode in enumerate(modes):
        chunk = rec.batches[i * per_mode_batches:(i + 1) * per_mode_batches]
        for key in chunk[0]:
            per_sample[mode][key] = np.concatenate([b[key] for b in chunk])[:samples]  # the last batch's pad goes
    return {"evaluation": res, "per_sample": per_sample, "max_buffer_mismatch": rec.max_buffer_mismatch,
            "elapsed_s": elapsed}


# ---------------------------------------------------------------------------------------------- tables
def row_masks(z: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    """(label, mask) of the table rows: all, without / with self-collision, and the collision-free samples by
    |target pitch| at PITCH_EDGE."""
    coll = z["self_collision"].astype(bool)
    steep = np.abs(z["target_pitch"]) >= PITCH_EDGE
    return [("all", np.ones(len(coll), bool)), ("no self-collision (evaluation's set)", ~coll),
            ("self-collided", coll), (f"|pitch| < {PITCH_EDGE:.2f}, no self-coll.", ~coll & ~steep),
            (f"|pitch| ≥ {PITCH_EDGE:.2f}, no self-coll.", ~coll & steep)]


def _m(x: np.ndarray, mask: np.ndarray, fmt: str = "{:.3f}", scale: float = 1.0) -> str:
    """Formatted mean of x over mask (axis 0), '–' when the mask is empty."""
    return fmt.format(scale * float(np.mean(x[mask]))) if mask.any() else "–"


def summarize(z: dict[str, np.ndarray]) -> str:
    """Markdown tables of one mode's per-sample arrays (run()'s per_sample[mode])."""
    rows = row_masks(z)
    lines = ["Achieved = the evaluation's errors of the EE pose reached; commanded = the same errors of the pose the "
             "arm would have with its 6 joints exactly at the commanded targets q* (FK from the same trunk pose). "
             "Execution gap = distance / rotation angle between those two poses. Window means per sample, then the "
             "mean over the row's samples.", "",
             "| samples | n | D ach [m] | D cmd [m] | ζ ach [rad] | ζ cmd [rad] | θ ach [rad] | θ cmd [rad] | "
             "exec. gap [m] | exec. gap [rad] | ζ cmd < ζ ach [%] | a target beyond a limit [%] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, m in rows:
        better = z["cmd_zeta"] < z["ach_zeta"]
        lines.append(f"| {label} | {int(m.sum())} | {_m(z['ach_D'], m)} | {_m(z['cmd_D'], m)} | "
                     f"{_m(z['ach_zeta'], m)} | {_m(z['cmd_zeta'], m)} | {_m(z['ach_theta'], m)} | "
                     f"{_m(z['cmd_theta'], m)} | {_m(z['exec_D'], m)} | {_m(z['exec_zeta'], m)} | "
                     f"{_m(better, m, '{:.1f}', 100)} | {_m(z['beyond_limit_any'].any(1), m, '{:.1f}', 100)} |")
    joints = [f"j{j + 1}" for j in range(ARM)]
    lines += ["", "Mean |q* − q| [rad] per arm joint (window mean per sample):", "",
              "| samples | " + " | ".join(joints) + " |", "|---|" + "---|" * ARM]
    for label, m in rows:
        lines.append(f"| {label} | " + " | ".join(_m(z["gap_abs"][:, j], m) for j in range(ARM)) + " |")
    for label, m in rows[:3]:
        if not m.any():
            continue
        lines += ["", f"Per joint, {label} ({int(m.sum())} samples): gaps [rad]; shares [%] of the window's steps "
                  "unless 'samples'.", "",
                  "| quantity | " + " | ".join(joints) + " |", "|---|" + "---|" * ARM]
        spec = [("mean q* − q [rad]", "gap_signed", "{:+.3f}", 1.0),
                ("mean \\|q* − q\\| [rad]", "gap_abs", "{:.3f}", 1.0),
                ("mean q* [rad]", "target_mean", "{:+.3f}", 1.0),
                ("mean q [rad]", "q_mean", "{:+.3f}", 1.0),
                ("raw target beyond a limit [% steps]", "beyond_limit_share", "{:.1f}", 100.0),
                ("raw target beyond a limit [% samples]", "beyond_limit_any", "{:.1f}", 100.0),
                ("action at ±clip [% steps]", "action_clipped_share", "{:.1f}", 100.0),
                (f"PD torque ≥ {TORQUE_SATURATION:.0%} of effort limit [% steps]", "torque_saturated_share",
                 "{:.1f}", 100.0),
                (f"q within {LIMIT_MARGIN} rad of a limit [% steps]", "q_at_limit_share", "{:.1f}", 100.0)]
        for name, key, fmt, scale in spec:
            lines.append(f"| {name} | " + " | ".join(_m(z[key][:, j], m, fmt, scale) for j in range(ARM)) + " |")
    return "\n".join(lines) + "\n"


def checks(z: dict[str, np.ndarray]) -> dict[str, float]:
    """Consistency of one mode's arrays: the recorder's achieved errors against evaluate()'s err_* (same window:
    should be ~0), FK(q) against the simulated EE pose (max over samples and steps, m / rad)."""
    return {**{f"ach_vs_eval_{k}_max": float(np.abs(z[f"ach_{k}"] - z[f"err_{k}"]).max()) for k in ERROR_KEYS},
            "fkq_point_diff_max_m": float(z["fkq_point_diff_max"].max()),
            "fkq_angle_diff_max_rad": float(z["fkq_angle_diff_max"].max())}


def main(argv: list[str] | None = None) -> int:
    """CLI: run the protocol with the recorder, print the tables and write the md / npz / json in --out."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="checkpoint (full or lean) as evaluate.py --checkpoint")
    ap.add_argument("--samples", type=int, default=512, help="targets per mode (evaluate.py --samples)")
    ap.add_argument("--mode", choices=("still", "move", "both"), default="still")
    ap.add_argument("--num-envs", type=int, default=None, help="envs per batch (default: evaluate.py's, <= 64 on CPU)")
    ap.add_argument("--seed", type=int, default=0, help="evaluation seed (evaluate.py --seed)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", required=True, help="output folder (must not hold an arm_command_gap.md)")
    a = ap.parse_args(argv)
    if not Path(a.checkpoint).is_file():
        print(f"error: --checkpoint {a.checkpoint}: no such file", file=sys.stderr)
        return 2
    if a.samples < 1:
        print(f"error: --samples must be >= 1, got {a.samples}", file=sys.stderr)
        return 2
    out = Path(a.out)
    if (out / "arm_command_gap.md").exists():
        print(f"error: {out}/arm_command_gap.md exists already", file=sys.stderr)
        return 2
    modes = ("still", "move") if a.mode == "both" else (a.mode,)

    def progress(msg: str, last: bool) -> None:
        print(msg, file=sys.stderr, flush=True)

    r = run(a.checkpoint, samples=a.samples, modes=modes, device=a.device, num_envs=a.num_envs, seed=a.seed,
            progress=progress)
    ev = r["evaluation"]
    md = [f"# Commanded vs achieved arm pose: {a.checkpoint}\n",
          f"{ev['variant']}, {ev['iteration']} iterations, robot {ev['robot']}; {a.samples} samples per mode, seed "
          f"{a.seed}, {ev['num_envs']} envs per batch, device {ev['device']}, env config: {ev['env_config_source']}; "
          f"{r['elapsed_s']:.0f} s.\n"]
    check = {}
    for mode in modes:
        z = r["per_sample"][mode]
        check[mode] = checks(z)
        c = check[mode]
        md.append(f"## {mode}\n")
        md.append(f"Checks: recorder's achieved errors vs the evaluation's, max |Δ| D {c['ach_vs_eval_D_max']:.1e} m, "
                  f"ζ {c['ach_vs_eval_zeta_max']:.1e} rad; FK(q) vs the simulated EE pose, max "
                  f"{c['fkq_point_diff_max_m']:.1e} m, {c['fkq_angle_diff_max_rad']:.1e} rad; computed targets vs "
                  f"the env's arm_target buffer, max {r['max_buffer_mismatch']:.1e} rad.\n")
        md.append(summarize(z))
    text = "\n".join(md)
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "arm_command_gap.npz",
                        **{f"{mode}_{k}": v for mode in modes for k, v in r["per_sample"][mode].items()})
    (out / "arm_command_gap.md").write_text(text)
    (out / "arm_command_gap.json").write_text(json.dumps({
        "checkpoint": a.checkpoint, "samples": a.samples, "modes": list(modes), "seed": a.seed,
        "num_envs": ev["num_envs"], "device": ev["device"], "elapsed_s": r["elapsed_s"], "variant": ev["variant"],
        "iteration": ev["iteration"], "env_config_source": ev["env_config_source"], "checks": check,
        "max_buffer_mismatch_rad": r["max_buffer_mismatch"],
        "evaluation_means": {m: {k: ev["modes"][m][k] for k in ("D", "zeta", "theta", "self_collision")}
                             for m in modes}}, indent=1))
    print(f"wrote {out}/arm_command_gap.md, .npz, .json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
