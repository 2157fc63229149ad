"""Observation layouts and the env's state-buffer columns as data: the single source of every offset and scale.

Each observation layout is (name, size, scale, unit/frame) per block, in buffer order. It is saved with every
checkpoint and export so evaluation, export and sim-to-sim replay read the layout instead of re-deriving it, and
the kernels in ``kernels/env_*.py`` read each block's offset and scale from here (``block_slots``, through
``wp.static``), so moving, resizing or rescaling a block is a change of this table only. The column tuples name
the columns of the env's per-env state buffers (``base_state``, ``ee_state``, ``commands``, ``ee_target``) the
same way (``column_index``). ``tests/test_layout_tables.py`` checks every block against its physical quantity.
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
    scale: float | tuple[float, ...]
    """Multiplier applied to the physical quantity: one for the whole block, or one per entry."""
    unit: str
    """Physical unit and frame of the unscaled quantity."""

    @property
    def scales(self) -> tuple[float, ...]:
        """The multiplier of each entry."""
        if isinstance(self.scale, tuple):
            if len(self.scale) != self.size:
                raise ValueError(f"block {self.name}: {len(self.scale)} scales for {self.size} entries")
            return self.scale
        return (float(self.scale),) * self.size


@dataclass(frozen=True)
class BlockSlot:
    """Where a block sits in its observation vector (what the kernels read)."""

    offset: int
    """Index of the block's first entry."""
    size: int
    """Number of entries."""
    scales: tuple[float, ...]
    """Multiplier of each entry."""


LOCO_OBS_LAYOUT: tuple[ObsBlock, ...] = (
    ObsBlock("leg_q_minus_default", 12, 1.0, "rad, joint space, order FR FL RR RL x hip thigh calf"),
    ObsBlock("leg_qd", 12, 0.05, "rad/s, joint space"),
    ObsBlock("base_roll_pitch", 2, 1.0, "rad, Z-Y-X Euler of the trunk in the world"),
    ObsBlock("commands", 5, (2.0, 2.0, 0.25, 1.0, 1.0),
             "vx [m/s], vy [m/s], wz [rad/s] in the base yaw frame; pitch, roll [rad]"),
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

LOCO_TARGET_BLOCKS: tuple[str, ...] = ("ee_target_lpy", "ee_target_6d")
"""Blocks of the arm observation that the loco actor and critic also get with ModelConfig.loco_ee_target (the
original's dog observation carries the EE target, ``commands_arm_obs[:, :6]``, in stage 2): appended after the loco
observation (actor) and after the privileged block (critic). Zeros in stage 1, as the env zeroes the target there."""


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


BASE_STATE_COLUMNS: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw", "vx_b", "vy_b", "vz_b",
                                       "wx_b", "wy_b", "wz_b", "gx_b", "gy_b", "gz_b", "vy_yaw")
"""Columns of the env's ``base_state``: world position of the trunk origin [m], Z-Y-X roll/pitch/yaw [rad],
trunk-frame velocity of the trunk origin [m/s] and angular velocity [rad/s], projected gravity [-], lateral
velocity in the yaw frame [m/s]."""

EE_STATE_COLUMNS: tuple[str, ...] = ("l", "p", "y", "alpha", "beta", "gamma",
                                     "r11", "r21", "r31", "r12", "r22", "r32")
"""Columns of the env's ``ee_state``: current EE l [m], p, y [rad], included angles alpha, beta, gamma [rad] and
the 6D encoding of the EE rotation, all in the yaw frame."""

COMMAND_COLUMNS: tuple[str, ...] = ("vx", "vy", "wz", "pitch", "roll")
"""Columns of the env's ``commands``: vx, vy [m/s], wz [rad/s] in the base yaw frame; base pitch, roll [rad]
(sampled in stage 1, the arm's guidance in stage 2)."""

EE_TARGET_COLUMNS: tuple[str, ...] = ("l", "p", "y", "alpha", "beta", "gamma")
"""Columns of the env's ``ee_target``: EE target l [m], p, y [rad] and included angles alpha, beta, gamma [rad]
in the yaw frame."""


def loco_target_columns() -> tuple[int, int]:
    """(start, stop) of the LOCO_TARGET_BLOCKS in the arm observation (they are adjacent and unscaled)."""
    slots = block_slots(ARM_OBS_LAYOUT)
    first, last = slots[LOCO_TARGET_BLOCKS[0]], slots[LOCO_TARGET_BLOCKS[-1]]
    start, stop = first.offset, last.offset + last.size
    if sum(slots[b].size for b in LOCO_TARGET_BLOCKS) != stop - start:
        raise ValueError("LOCO_TARGET_BLOCKS must be adjacent in ARM_OBS_LAYOUT")
    return start, stop


def layout_size(layout: tuple[ObsBlock, ...]) -> int:
    """Total length of a layout."""
    return sum(b.size for b in layout)


def block_slots(layout: tuple[ObsBlock, ...]) -> dict[str, BlockSlot]:
    """Offset, size and per-entry scales of every block, by name (names must be unique within a layout)."""
    out: dict[str, BlockSlot] = {}
    offset = 0
    for b in layout:
        if b.name in out:
            raise ValueError(f"block name {b.name} appears twice in one layout")
        out[b.name] = BlockSlot(offset, b.size, b.scales)
        offset += b.size
    return out


def column_index(columns: tuple[str, ...]) -> dict[str, int]:
    """Column index of every name of a column tuple."""
    return {name: i for i, name in enumerate(columns)}


def layout_as_dict(layout: tuple[ObsBlock, ...]) -> list[dict]:
    """JSON-friendly form of a layout."""
    return [{"name": b.name, "size": b.size, "scale": list(b.scale) if isinstance(b.scale, tuple) else b.scale,
             "unit": b.unit} for b in layout]


BASE_COL: dict[str, int] = column_index(BASE_STATE_COLUMNS)
"""Column of ``base_state`` by name, for Python readers of the buffer (the kernels use the same table)."""
EE_COL: dict[str, int] = column_index(EE_STATE_COLUMNS)
"""Column of ``ee_state`` by name."""
BASE_VEL_COLS: list[int] = [BASE_COL["vx_b"], BASE_COL["vy_b"], BASE_COL["wz_b"]]
"""``base_state`` columns of the achieved v_x, v_y [m/s] and omega_z [rad/s] (trunk frame) that velocity tracking
compares with the commands."""
CMD_COL: dict[str, int] = column_index(COMMAND_COLUMNS)
"""Column of ``commands`` by name."""


def column_span(columns: tuple[str, ...], first: str, last: str) -> slice:
    """slice from column first to column last (inclusive) of a column tuple; ValueError unless first <= last."""
    i, j = columns.index(first), columns.index(last)
    if i > j:
        raise ValueError(f"column {first} comes after {last}")
    return slice(i, j + 1)


CMD_VELOCITY = column_span(COMMAND_COLUMNS, "vx", "wz")
"""``commands`` columns of the velocity command vx, vy [m/s], wz [rad/s]."""
CMD_BODY = column_span(COMMAND_COLUMNS, "pitch", "roll")
"""``commands`` columns of the base pitch, roll command [rad] (the guidance in stage 2)."""
EE_LPY = column_span(EE_STATE_COLUMNS, "l", "y")
"""``ee_state`` columns of the EE's spherical position l [m], p, y [rad]."""
EE_ROT6D = column_span(EE_STATE_COLUMNS, "r11", "r32")
"""``ee_state`` columns of the 6D encoding of the EE rotation (first two rotation-matrix columns)."""


LOCO_OBS_DIM: int = layout_size(LOCO_OBS_LAYOUT)
"""Width of the loco observation (47)."""
ARM_OBS_DIM: int = layout_size(ARM_OBS_LAYOUT)
"""Width of the arm observation (31)."""
PRIV_OBS_DIM: int = layout_size(PRIV_OBS_LAYOUT)
"""Width of the privileged critic block (24)."""
LEG_ACTION_DIM: int = 12
"""Loco policy actions: one per leg joint, FR FL RR RL x hip thigh calf [-] (= kernels.env_kernels.LEG_ACTION_DIM)."""
ARM_JOINT_ACTIONS: int = 6
"""Arm joint actions at the start of the arm action vector (= kernels.env_kernels.ARM_JOINT_COUNT)."""
ARM_ACTION_DIM: int = ARM_JOINT_ACTIONS + 2
"""Arm policy actions: 6 joints, then the 2 guidance actions (pitch, roll) [-]."""
