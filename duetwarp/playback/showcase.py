"""The paper's two real-world tests as continuous command trajectories, for watching a policy (play.py --video /
--html / the browser viewer's buttons); evaluate.py --scenario measures them (duetwarp/evaluation/scenarios.py).

Both are :class:`duetwarp.playback.trajectories.Trajectory` objects in the same frames and units as a waypoint file: EE
targets [l m, p, y, roll, pitch, yaw rad] in the yaw-only frame 0.38 m above the ground under the base, velocity
commands [vx, vy m/s, wz rad/s] in the base yaw frame. Commands change as steps (two waypoints ``STEP_S`` apart),
as the scenarios set them. Unlike a waypoint file they are not limited to the evaluation ranges: extreme poses 4
and 5 lie beyond them on purpose (that is the test).

* ``extreme_poses``: the default pose for 1 s, then each of the five ``scenarios.EXTREME_POSES`` for
  ``POSE_HOLD_S`` s (the protocol's 4 s reach + 2 s window) with ``BETWEEN_S`` s at the default pose between them
  (the scenario resets the env between poses; a rollout cannot, so the arm comes back first).
* ``height_transfer``: one trial per transition (0 -> 20, 20 -> 60, 60 -> 100, 100 -> 0 cm) with the scenario's
  targets (``scenarios.transfer_targets``, one draw per surface from a generator seeded with ``seed``) and
  timing: pick target 4 s + hold 1 s, walk forward 2 s at 0.5 m/s carrying at the default pose, stop 1 s, place
  target 4 s + hold 1 s, then 1 s back at the default pose.
"""

from __future__ import annotations

import numpy as np

from duetwarp.playback.trajectories import FRAME_HEIGHT, Trajectory, TrajectoryError, load_trajectory

SHOWCASES: tuple[str, ...] = ("extreme_poses", "height_transfer")
"""Names play.py --trajectory accepts instead of a file."""
STEP_S: float = 1e-3
"""Width [s] of a command step (shorter than a policy step, so the command jumps between two steps)."""
POSE_HOLD_S: float = 6.0
"""Time [s] on each extreme pose (4 s reach + 2 s measurement window of the protocol)."""
BETWEEN_S: float = 2.0
"""Time [s] back at the default pose between two extreme poses."""


def default_pose(spec) -> np.ndarray:
    """The EE command [l m, p, y, roll, pitch, yaw rad] where the arm rests at reset: the robot's default EE point
    (``default_ee_pos_in_trunk``, trunk frame) on a level trunk 2 cm below its initial height, level gripper (the
    carry pose of scenarios.run_height_transfer)."""
    from duetwarp.evaluation.scenarios import xyz_to_lpy

    xyz = np.asarray(spec.default_ee_pos_in_trunk, np.float64) + np.array(
        [0.0, 0.0, spec.init_base_height - 0.02 - FRAME_HEIGHT])
    return np.concatenate([xyz_to_lpy(xyz[None])[0], np.zeros(3)])


class _Builder:
    """Collects step-wise commands: hold(ee, vel, seconds) appends a segment."""

    def __init__(self) -> None:
        """Empty trajectory at t = 0."""
        self.t, self.times, self.ee, self.vel = 0.0, [], [], []

    def hold(self, ee: np.ndarray, vel: tuple[float, float, float], seconds: float) -> None:
        """Command (ee, vel) from now for `seconds` [s] (a step from the previous segment)."""
        start = self.t if not self.times else self.t + STEP_S
        for t in (start, self.t + seconds):
            self.times.append(t)
            self.ee.append(np.asarray(ee, np.float64))
            self.vel.append(np.asarray(vel, np.float64))
        self.t += seconds

    def build(self, description: str, source: str) -> Trajectory:
        """The Trajectory of the segments so far."""
        return Trajectory(np.asarray(self.times), np.stack(self.ee), np.stack(self.vel), description, source)


def extreme_poses_trajectory(spec) -> Trajectory:
    """The five extreme poses one after the other (module doc)."""
    from duetwarp.evaluation.scenarios import EXTREME_POSES

    home = default_pose(spec)
    b = _Builder()
    b.hold(home, (0.0, 0.0, 0.0), 1.0)
    for pose in EXTREME_POSES:
        b.hold(np.asarray(pose), (0.0, 0.0, 0.0), POSE_HOLD_S)
        b.hold(home, (0.0, 0.0, 0.0), BETWEEN_S)
    return b.build("the paper's five extreme poses (duetwarp/evaluation/scenarios.py), each held 6 s, "
                   "default pose between",
                   "showcase:extreme_poses")


def height_transfer_trajectory(spec, seed: int = 0) -> Trajectory:
    """One height-transfer trial per transition (module doc); targets drawn as the scenario draws them."""
    from duetwarp.evaluation.scenarios import SURFACE_HEIGHTS, SURFACE_PITCH, TRANSITIONS, transfer_targets

    rng = np.random.default_rng(seed)
    home = default_pose(spec)
    b = _Builder()
    b.hold(home, (0.0, 0.0, 0.0), 1.0)
    for a, c in TRANSITIONS:
        pick = transfer_targets(SURFACE_HEIGHTS[a], SURFACE_PITCH[a], 1, rng, FRAME_HEIGHT)[0]
        place = transfer_targets(SURFACE_HEIGHTS[c], SURFACE_PITCH[c], 1, rng, FRAME_HEIGHT)[0]
        b.hold(pick, (0.0, 0.0, 0.0), 5.0)
        b.hold(home, (0.5, 0.0, 0.0), 2.0)
        b.hold(home, (0.0, 0.0, 0.0), 1.0)
        b.hold(place, (0.0, 0.0, 0.0), 5.0)
        b.hold(home, (0.0, 0.0, 0.0), 1.0)
    return b.build("height transfer 0->20->60->100->0 cm, one trial per transition (duetwarp/evaluation/scenarios.py)",
                   "showcase:height_transfer")


def showcase(name: str, spec, seed: int = 0) -> Trajectory:
    """The named showcase trajectory for robot spec; TrajectoryError for an unknown name."""
    if name == "extreme_poses":
        return extreme_poses_trajectory(spec)
    if name == "height_transfer":
        return height_transfer_trajectory(spec, seed)
    raise TrajectoryError(f"unknown showcase {name!r}; choose one of: {', '.join(SHOWCASES)}")


def load_play_trajectory(text: str, robot: str) -> Trajectory:
    """play.py --trajectory: a showcase name (SHOWCASES) or a waypoint JSON file (duetwarp.playback.trajectories)."""
    if text in SHOWCASES:
        from duetwarp.tables.robot_spec import get_robot

        return showcase(text, get_robot(robot))
    return load_trajectory(text)


__all__ = ["SHOWCASES", "default_pose", "extreme_poses_trajectory", "height_transfer_trajectory", "showcase",
           "load_play_trajectory"]
