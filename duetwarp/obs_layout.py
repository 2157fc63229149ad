"""Observation layouts as data: (name, size, scale, unit/frame) per block, in buffer order.

Saved with every checkpoint and export so evaluation, export and sim-to-sim replay read the layout
instead of re-deriving it. The kernels in ``kernels/env_kernels.py`` write exactly these blocks.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ObsBlock:
    """One contiguous block of an observation vector."""

    name: str
    """Block name."""
    size: int
    """Number of entries."""
    scale: float
    """Multiplier applied to the physical quantity."""
    unit: str
    """Physical unit and frame of the unscaled quantity."""


LOCO_OBS_LAYOUT: tuple[ObsBlock, ...] = (
    ObsBlock("leg_q_minus_default", 12, 1.0, "rad, joint space, order FR FL RR RL x hip thigh calf"),
    ObsBlock("leg_qd", 12, 0.05, "rad/s, joint space"),
    ObsBlock("base_roll_pitch", 2, 1.0, "rad, Z-Y-X Euler of the trunk in the world"),
    ObsBlock("commands", 5, 1.0, "vx*2 [m/s], vy*2 [m/s], wz*0.25 [rad/s] in the base yaw frame; pitch, roll [rad]"),
    ObsBlock("gait_clock", 4, 1.0, "sin(2 pi t_foot) for FR FL RR RL; 1 when the velocity command is zero"),
    ObsBlock("last_leg_action", 12, 1.0, "raw policy action of the previous step [-]"),
)
"""Loco policy observation (47), the paper's list."""

ARM_OBS_LAYOUT: tuple[ObsBlock, ...] = (
    ObsBlock("arm_q_minus_default", 6, 1.0, "rad, arm joints j1..j6"),
    ObsBlock("arm_qd", 6, 0.05, "rad/s, arm joints j1..j6"),
    ObsBlock("ee_target_lpy", 3, 1.0, "l [m], p [rad], y [rad] in the yaw frame 0.38 m above the ground"),
    ObsBlock("ee_target_6d", 6, 1.0, "first two columns of the target rotation in the yaw frame [-]"),
    ObsBlock("base_roll_pitch", 2, 1.0, "rad"),
    ObsBlock("last_arm_action", 8, 1.0, "6 joint + 2 guidance raw actions of the previous step [-]"),
)
"""Arm policy observation (31), the paper's list."""

PRIV_OBS_LAYOUT: tuple[ObsBlock, ...] = (
    ObsBlock("base_lin_vel", 3, 2.0, "m/s, trunk frame"),
    ObsBlock("base_ang_vel", 3, 0.25, "rad/s, trunk frame"),
    ObsBlock("projected_gravity", 3, 1.0, "unit gravity direction in the trunk frame [-]"),
    ObsBlock("base_height", 1, 1.0, "m above the ground"),
    ObsBlock("friction", 1, 1.0, "per-world Coulomb coefficient [-]"),
    ObsBlock("added_mass", 1, 1.0, "kg added to the trunk"),
    ObsBlock("motor_strength_minus_one", 1, 1.0, "PD gain factor - 1 [-]"),
    ObsBlock("foot_contact", 4, 1.0, "1 if the foot's vertical contact force > 1 N"),
    ObsBlock("ee_lpy", 3, 1.0, "current EE l [m], p, y [rad] in the yaw frame"),
    ObsBlock("ee_abg", 3, 1.0, "current EE included angles alpha, beta, gamma [rad] in the yaw frame"),
    ObsBlock("arm_collision", 1, 1.0, "1 if an arm collider touches anything"),
)
"""Privileged critic inputs (24); each critic sees its actor's observation + these."""


def layout_size(layout: tuple[ObsBlock, ...]) -> int:
    """Total length of a layout."""
    return sum(b.size for b in layout)


def layout_as_dict(layout: tuple[ObsBlock, ...]) -> list[dict]:
    """JSON-friendly form of a layout."""
    return [{"name": b.name, "size": b.size, "scale": b.scale, "unit": b.unit} for b in layout]
