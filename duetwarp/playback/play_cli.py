"""play.py: the command line of playback (a scripted trajectory to USD / PNG / video / HTML, or the live browser
viewer with --viewer)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence
from duetwarp.playback.trajectories import TrajectoryError
from duetwarp.playback.record import SHIPPED_CHECKPOINT, play


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of play.py."""
    from duetwarp.cli import Parser, add_verbose

    p = Parser(prog="play.py", description="Play a checkpoint on a scripted command trajectory "
                                "and record a USD file (and optionally a PNG strip), a video (--video) or a "
                                "self-contained HTML (--html); or drive it live in a browser (--viewer viser).")
    has_default = SHIPPED_CHECKPOINT.is_file()
    p.add_argument("--checkpoint", required=not has_default, default=str(SHIPPED_CHECKPOINT) if has_default else None,
                   help="checkpoint .pt written by train.py (default: the shipped policy, "
                        "checkpoints/go1_arx5_roboduet.pt)")
    p.add_argument("--trajectory", default=None,
                   help="waypoint JSON (see examples/trajectories/) or a showcase name: extreme_poses, height_transfer "
                        "(duetwarp/playback/showcase.py); required unless --viewer")
    p.add_argument("--record", default=None, help="output .usd/.usda/.usdc (one frame per policy step)")
    p.add_argument("--png", default=None, help="optional PNG strip of a few frames of env 0")
    p.add_argument("--png-frames", type=int, default=4, help="frames in the PNG strip (evenly spaced)")
    p.add_argument("--png-renderer", choices=("camera", "stick"), default="camera",
                   help="camera: Newton SensorCamera ray tracer; stick: matplotlib stick figure")
    p.add_argument("--video", default=None, help="output .mp4 or .gif of env 0, ray-traced, EE target drawn "
                   "(needs the viewer extra)")
    p.add_argument("--video-size", default="640x480", help="video frame WIDTHxHEIGHT [px], even numbers")
    p.add_argument("--video-fps", type=float, default=25.0,
                   help="video frames per second; divides the 50 Hz policy rate")
    p.add_argument("--html", default=None, help="output .html: the rollout of env 0 as one self-contained file that "
                   "opens in a browser without a server (viser; needs the viewer extra)")
    p.add_argument("--viewer", choices=("viser",), default=None,
                   help="viser: live browser viewer with teleoperation (1 env, real time; needs the viewer extra)")
    p.add_argument("--host", default="127.0.0.1", help="--viewer: interface to listen on (0.0.0.0 = every interface: "
                   "anyone on the network can drive the robot)")
    p.add_argument("--port", type=int, default=8080, help="--viewer: port (the next free one if taken)")
    p.add_argument("--num-envs", type=int, default=4, help="envs side by side (same commands)")
    p.add_argument("--device", default="auto", help="'auto' (cuda if available, else cpu; with --viewer: cpu, "
                   "where one env runs in real time), 'cpu', 'cuda' or 'cuda:N'")
    p.add_argument("--robot", default=None, help="robot name (default: the checkpoint's)")
    p.add_argument("--duration", type=float, default=None, help="seconds to play (default: the trajectory's; "
                   "--viewer: until Ctrl-C)")
    p.add_argument("--spacing", type=float, default=1.5, help="distance between envs in the USD [m]")
    p.add_argument("--seed", type=int, default=0, help="env seed (initial joint noise)")
    p.add_argument("--env-defaults", action="store_true",
                   help="build the env from this version's EnvConfig defaults, not the checkpoint's stored config")
    add_verbose(p)
    return p


def _trajectory_robot(args: argparse.Namespace) -> str:
    """The robot a showcase trajectory is built for: --robot, else the checkpoint's."""
    if args.robot:
        return args.robot
    from duetwarp.checkpoint import load_checkpoint

    return str(load_checkpoint(args.checkpoint)["robot"])


def _print_warnings(warnings: list[str], limit: int = 4) -> None:
    """The first `limit` warnings on stderr, then how many more there were."""
    for w in warnings[:limit]:
        print(f"warning: {w}", file=sys.stderr)
    if len(warnings) > limit:
        print(f"warning: ... and {len(warnings) - limit} more warnings", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry: returns 0 on success, 2 with a one-line 'error:' message on bad input."""
    from duetwarp.cli import CliError, check_output_file, configure_output, print_error

    args = build_parser().parse_args(argv)
    configure_output(args.verbose)
    from duetwarp.checkpoint import CheckpointError
    from duetwarp.playback.showcase import SHOWCASES, load_play_trajectory
    from duetwarp.simulation.physics import DeviceUnavailableError

    try:
        if not Path(args.checkpoint).is_file():
            raise CheckpointError(f"checkpoint not found: {args.checkpoint}")
        if args.trajectory is None and args.viewer is None:
            raise CliError("--trajectory is required (a waypoint JSON or one of: " + ", ".join(SHOWCASES)
                           + ") unless --viewer is given")
        traj = None
        if args.trajectory is not None:
            robot = _trajectory_robot(args) if args.trajectory in SHOWCASES else "go1_arx5"
            traj = load_play_trajectory(args.trajectory, robot)
        if args.viewer is not None:
            given = [f for f, v in (("--record", args.record), ("--png", args.png), ("--video", args.video),
                                    ("--html", args.html)) if v is not None]
            if given:
                raise CliError(f"--viewer runs live; {given[0]} writes a file of a scripted play: "
                               f"give one or the other")
            if not 0 <= args.port <= 65535:
                raise CliError(f"--port must be in [0, 65535], got {args.port}")
            if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
                raise CliError(f"--duration must be a finite number of seconds > 0, got {args.duration}")
            from duetwarp.playback.viewer import viewer_main

            return viewer_main(args, traj)
        if args.record is not None:
            check_output_file(args.record, "--record", (".usd", ".usda", ".usdc"))
        if args.png is not None:
            check_output_file(args.png, "--png")
        video_size = None
        if args.video is not None:
            from duetwarp.playback import video as V

            check_output_file(args.video, "--video", V.VIDEO_SUFFIXES)
            video_size = V.parse_size(args.video_size)
            V.frame_stride(args.video_fps, 0.02)
            V.require_imageio()
        if args.html is not None:
            check_output_file(args.html, "--html", (".html",))
            from duetwarp.playback.viewer import require_viser

            try:
                require_viser()
            except RuntimeError as exc:
                raise CliError(str(exc).replace("--viewer", "--html")) from None
            from duetwarp.playback.viewer import export_html

            res = export_html(args.checkpoint, traj, args.html, robot=args.robot,
                              device=None if args.device == "auto" else args.device, seed=args.seed,
                              duration=args.duration, progress=lambda s: print(s, file=sys.stderr))
            _print_warnings(res.warnings)
            print(f"HTML: {res.path} ({res.size / 2**20:.1f} MiB, {res.frames} frames over {res.duration:.1f} s, "
                  f"mean D {res.D_mean:.3f} m)")
            if args.record is None and args.png is None and args.video is None:
                return 0
        if args.record is None and args.png is None and args.video is None and args.html is None:
            print("note: neither --record, --png nor --video given; playing without writing files", file=sys.stderr)
        res = play(args.checkpoint, traj, args.record, num_envs=args.num_envs,
                   device=None if args.device == "auto" else args.device,
                   robot=args.robot, png=args.png, png_frames=args.png_frames, png_renderer=args.png_renderer,
                   duration=args.duration, spacing=args.spacing, seed=args.seed, env_defaults=args.env_defaults,
                   progress=lambda s: print(s, file=sys.stderr), video=args.video, video_size=video_size,
                   video_fps=args.video_fps)
    except (TrajectoryError, CheckpointError, DeviceUnavailableError, CliError, ValueError, KeyError) as exc:
        return print_error(exc.args[0] if isinstance(exc, KeyError) and exc.args else exc)
    _print_warnings(res.warnings)
    print(res.summary())
    return 0
