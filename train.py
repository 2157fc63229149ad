"""Train RoboDuet policies: `python train.py --robot go1_arx5 [--variant roboduet] [--num-envs N] ...`.

Multi-GPU: `torchrun --nproc_per_node=2 train.py ...` (one env copy per rank, gradients all-reduced).
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Parse the CLI into a TrainConfig and run the trainer; bad input exits with one line and code 2."""
    import tyro

    from duetwarp.config import TrainConfig

    cfg = tyro.cli(TrainConfig, args=argv, description=__doc__)
    from duetwarp.config import UnknownVariantError
    from duetwarp.ppo import GraphCaptureError
    from duetwarp.robot_spec import UnknownRobotError
    from duetwarp.runner import CheckpointError, Runner
    from duetwarp.sim import DeviceUnavailableError

    try:
        runner = Runner(cfg)
    except (UnknownRobotError, UnknownVariantError, CheckpointError, DeviceUnavailableError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        path = runner.learn()
    except KeyboardInterrupt:
        return 130
    except GraphCaptureError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    from duetwarp.ppo.distributed import shutdown

    shutdown()  # torchrun: leave the process group together
    if path is not None:
        print(f"final checkpoint: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
