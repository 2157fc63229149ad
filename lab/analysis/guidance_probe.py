"""How much a policy uses the body for low and high EE targets: its guidance pitch command and the base pitch.

RoboDuet's whole-body reach comes from the arm policy's guidance actions, which command the loco policy's base
pitch and roll: a target below the base needs the body pitched nose down. This probe holds one EE target per env
(l fixed, latitude p in bands from below the ground to well above the base, longitudes spread), zero velocity
commands, runs the policy's deterministic actions on a standing robot and reports, per latitude, the target's
height above the ground, the mean guidance pitch command [rad] and its maximum over the envs, the base's Z-Y-X
pitch [rad] (positive = nose down) and height [m], averaged over the second half of the run:

    python lab/analysis/guidance_probe.py --checkpoint checkpoints/go1_arx5_roboduet.pt [--device cpu]

With ``--channels`` it runs the probe four times, cutting at inference the two channels by which the body can
serve the arm: the loco actor's own view of the EE target (original recipe, ``loco_sees_target``) and the arm's
guidance commands; it then prints the guidance pitch command, base pitch, base height and the EE position error D
per target height for each.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

LATITUDES: tuple[float, ...] = (-1.2, -0.8, -0.4, 0.0, 0.4, 0.8)
"""Target latitudes p [rad] probed (yaw-frame spherical coordinates)."""


def probe(checkpoint: str, *, device: str = "cpu", envs_per_latitude: int = 8, radius: float = 0.55,
          steps: int = 200, seed: int = 1, loco_target: bool = True, guidance: bool = True,
          pitch_command: float | None = None) -> list[dict[str, float]]:
    """One row per latitude: p [rad], target height above the ground h [m], mean / max guidance pitch command
    [rad], mean base pitch [rad], base height [m] and EE position error D [m] (the EE point's distance from the
    target point, both from their l, p, y in the yaw frame) over the second half of `steps` policy steps.

    The two channels by which the body can serve the arm can be cut at inference (the policies as trained,
    CHANNELS): ``loco_target=False`` zeroes the EE-target columns of a target-seeing loco actor's input (as in
    stage 1), ``guidance=False`` zeroes the arm's two guidance actions (pitch and roll commands 0), and
    ``pitch_command`` [rad] replaces them with a constant pitch command (roll 0): does the loco still follow a
    command it is given?"""
    import torch

    from duetwarp.simulation.env import DuetEnv
    from duetwarp.tables.obs_layout import BASE_STATE_COLUMNS, COMMAND_COLUMNS
    from duetwarp.config import is_cooperative
    from duetwarp.learning.policy_io import (LOCO_TARGET_START, LOCO_TARGET_STOP, load_policies, loco_input,
                                             loco_sees_target, write_cooperative_actions)
    from duetwarp.tables.metrics import lpy_to_xyz
    from duetwarp.tables.obs_layout import ARM_JOINT_ACTIONS, EE_LPY
    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.simulation.env_config import evaluation_env_config

    ck = load_checkpoint(checkpoint)
    if not is_cooperative(str(ck.get("variant"))):
        raise ValueError(f"{checkpoint} is a {ck.get('variant')} policy: only cooperative policies have guidance")
    alg = load_policies(ck, device)
    n = envs_per_latitude * len(LATITUDES)
    cfg = evaluation_env_config(env_config_from_checkpoint(ck, source=checkpoint), seed=seed)
    env = DuetEnv(str(ck.get("robot", "go1_arx5")), n, device=device, stage=2, cfg=cfg)
    views = env.torch()
    p = np.repeat(LATITUDES, envs_per_latitude)
    y = np.tile(np.linspace(-0.8, 0.8, envs_per_latitude), len(LATITUDES))
    zeros = np.zeros(n)
    env.set_commands(np.zeros((n, 3)), np.stack([np.full(n, radius), p, y, zeros, zeros, zeros], 1))
    pitch_col, z_col = BASE_STATE_COLUMNS.index("pitch"), BASE_STATE_COLUMNS.index("z")
    cmd_col = COMMAND_COLUMNS.index("pitch")
    sees_target = loco_sees_target(alg.loco.actor_critic)
    target_xyz = lpy_to_xyz(np.stack([np.full(n, radius), p, y], axis=1))
    cmd, pitch, height, dist = [], [], [], []
    with torch.no_grad():
        for t in range(steps):
            arm = alg.arm.act_inference(views.arm_obs)
            x = loco_input(views.loco_obs, views.arm_obs, sees_target)
            if sees_target and not loco_target:
                x = x.clone()
                x[:, x.shape[1] - (LOCO_TARGET_STOP - LOCO_TARGET_START):] = 0.0
            if not guidance or pitch_command is not None:
                arm = arm.clone()
                arm[:, ARM_JOINT_ACTIONS:] = 0.0
                if pitch_command is not None:
                    arm[:, ARM_JOINT_ACTIONS] = pitch_command / cfg.actions.guidance_scale
            write_cooperative_actions(views, alg.loco.act_inference(x), arm)
            env.step()
            if t >= steps // 2:
                base = env.base_state.numpy()
                cmd.append(env.commands.numpy()[:, cmd_col].copy())
                pitch.append(base[:, pitch_col].copy())
                height.append(base[:, z_col].copy())
                lpy = env.ee_state.numpy()[:, EE_LPY]
                dist.append(np.linalg.norm(lpy_to_xyz(lpy) - target_xyz, axis=1))
    c, ph, z, d = np.mean(cmd, 0), np.mean(pitch, 0), np.mean(height, 0), np.mean(dist, 0)
    rows = []
    for lat in LATITUDES:
        m = p == lat
        rows.append({"p": lat, "h": cfg.commands.ee_frame_height + radius * float(np.sin(lat)),
                     "cmd": float(c[m].mean()), "cmd_max": float(c[m].max()), "pitch": float(ph[m].mean()),
                     "z": float(z[m].mean()), "D": float(d[m].mean())})
    return rows


COMMAND_PAIR: tuple[float, float] = (0.3, -0.2)
"""Constant pitch commands [rad] that command_response holds in place of the guidance."""


def command_response(checkpoint: str, *, commands: tuple[float, float] = COMMAND_PAIR, **kw) -> float:
    """How far the loco follows a pitch command it is given: the mean base pitch [rad] over the probed target
    heights under the constant pitch command commands[0] minus that under commands[1] (probe's pitch_command; kw
    go to probe). commands[0] - commands[1] for a loco that follows exactly, 0 for one that ignores the command."""
    mean = [float(np.mean([r["pitch"] for r in probe(checkpoint, pitch_command=c, **kw)])) for c in commands]
    return mean[0] - mean[1]


CHANNELS: tuple[tuple[str, dict[str, bool]], ...] = (
    ("as trained", {}),
    ("loco without the target input", {"loco_target": False}),
    ("no guidance (pitch, roll commands 0)", {"guidance": False}),
    ("neither", {"loco_target": False, "guidance": False}),
)
"""The conditions of ``--channels``: the policies as trained, and with each channel by which the body can serve the
arm cut at inference (probe's loco_target and guidance)."""


def channels_markdown(results: list[tuple[str, list[dict[str, float]]]]) -> str:
    """Guidance pitch command, base pitch, base height and D per target height under each condition, with the
    difference lowest minus highest target and the mean over the three lowest targets."""
    rows = results[0][1]
    head = " | ".join(f"{r['h']:+.2f}" for r in rows)
    lines = [f"| condition | quantity | {head} | lowest - highest | mean of the 3 lowest |",
             "|---|---|" + "---|" * len(rows) + "---|---|"]
    for name, rs in results:
        for key, label in (("cmd", "guidance pitch command [rad]"), ("pitch", "base pitch [rad]"),
                           ("z", "base height [m]"), ("D", "D [m]")):
            vals = [r[key] for r in rs]
            lines.append(f"| {name} | {label} | " + " | ".join(f"{v:+.3f}" if key in ("cmd", "pitch") else f"{v:.3f}"
                                                          for v in vals)
                         + f" | {vals[0] - vals[-1]:+.3f} | {np.mean(vals[:3]):.3f} |")
    return "\n".join(lines) + "\n"


def markdown(rows: list[dict[str, float]], clip: tuple[float, float]) -> str:
    """The probe's rows as a markdown table, with the guidance clip named."""
    lines = [f"| target p [rad] | target height above ground [m] | guidance pitch command [rad] (clip {clip[0]:+.1f} / "
             f"{clip[1]:+.1f}) | its max over the envs [rad] | base pitch [rad] | base height [m] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['p']:+.1f} | {r['h']:+.2f} | {r['cmd']:+.3f} | {r['cmd_max']:+.3f} | {r['pitch']:+.3f} | "
                     f"{r['z']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: run the probe and print (and with --out write) the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(REPO / "checkpoints" / "go1_arx5_roboduet.pt"),
                    help="a cooperative (RoboDuet / cooperated) checkpoint (default: the shipped policy)")
    ap.add_argument("--device", default="cpu", help="warp/torch device (cpu, cuda)")
    ap.add_argument("--envs-per-latitude", type=int, default=8, help="envs (longitudes) per latitude")
    ap.add_argument("--steps", type=int, default=200, help="policy steps (0.02 s each); the second half is averaged")
    ap.add_argument("--channels", action="store_true",
                    help="run the probe as trained and with the loco's target input and/or the guidance cut "
                         "(CHANNELS), and print base pitch, height and D per target height for each")
    ap.add_argument("--pitch-command", type=float, default=None, metavar="RAD",
                    help="replace the arm's guidance by this constant pitch command [rad] (roll 0), within the "
                         "guidance clip")
    ap.add_argument("--out", help="markdown file to write")
    ap.add_argument("--verbose", action="store_true", help="show Warp's banner and module-load lines")
    a = ap.parse_args(argv)
    if a.envs_per_latitude < 1 or a.steps < 2:
        print("error: --envs-per-latitude must be >= 1 and --steps >= 2", file=sys.stderr)
        return 2
    if a.channels and a.pitch_command is not None:
        print("error: --pitch-command and --channels go apart (the channels cut the policy's own guidance)",
              file=sys.stderr)
        return 2
    if not Path(a.checkpoint).is_file():
        print(f"error: {a.checkpoint}: no such file", file=sys.stderr)
        return 2
    from duetwarp.cli import configure_output
    from duetwarp.simulation.env_config import EnvConfig
    from duetwarp.learning.policy_io import CheckpointError

    configure_output(a.verbose)
    kw = dict(device=a.device, envs_per_latitude=a.envs_per_latitude, steps=a.steps)
    try:
        if a.channels:
            text = channels_markdown([(name, probe(a.checkpoint, **kw, **cut)) for name, cut in CHANNELS])
        else:
            text = markdown(probe(a.checkpoint, pitch_command=a.pitch_command, **kw),
                            EnvConfig().actions.guidance_pitch_clip)
    except (CheckpointError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
