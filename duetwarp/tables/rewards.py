"""Reward terms of both policies and their per-stage weights (the paper's reward table + the original's set).

The env computes every term's *raw* value per env in one kernel, into the column ``TERM_INDEX[name]`` of
``term_values`` (the kernel looks each column up by the term's name, so the table order is the only column
order; docs/EXTENDING.md says how to add a term); the reward of each policy is
``sum_i w[policy, i] * value_i * dt`` combined in the original's positive/negative form (see
``kernels/env_state.py``). Weights live in a device array, so a stage switch (or a blend) writes
new numbers and never changes code or the captured graph.

Stage 1 = the original's "pretrained" scales (walk-these-ways set without body-height tracking, plus
the paper's energy term). Stage 2 applies the paper's reward table: the Raibert term is replaced by
the hip constraint, velocity tracking is halved (paper: 1.0 -> 0.5 and 0.5 -> 0.25; the original code
uses 0.7 for v_xy — we follow the paper), and the EE tracking, arm smoothness and guidance terms
switch on. Terms the paper does not list keep the original's stage-2 values. Original-only stage-2
terms the paper does not list are in the table at stage-2 weight 0, and the original recipe
(``train.py --recipe original``, duetwarp.recipes) gives them the original's weights: orientation_heuristic (-2.0; also
train.py --stage2-reward-weights orientation_heuristic=-2) and the arm copies of action_rate / action_smoothness_1/2
plus the guidance's arm_control_smoothness_1 (-0.1 / -0.5 / -0.5 / -0.1, which replace the paper's r_smooth =
|a_{t-1} - a_t|^2 over the 8 arm actions). arm_control_limits is left out (the guidance is clipped instead). Both
policies receive every term except velocity tracking, which only the loco policy gets (as the original); r_chi is in
both.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardTerm:
    """One reward term: name, raw weights in stage 1 and stage 2, and which policies receive it."""

    name: str
    """Term name (also the logging key)."""
    stage1: float
    """Raw weight in stage 1 (multiplied by the policy dt = 0.02 s in the env)."""
    stage2: float
    """Raw weight in stage 2."""
    loco: bool = True
    """Whether the loco policy's reward includes the term."""
    arm: bool = True
    """Whether the arm policy's reward includes the term (the original gives the arm every term but
    velocity tracking)."""
    doc: str = ""
    """Formula, frame and units of the raw value."""


REWARD_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("tracking_lin_vel", 1.0, 0.5, arm=False,
               doc="exp(-|v_xy - v_xy_cmd|^2 / 0.25); v in the base yaw frame [m/s]"),
    RewardTerm("tracking_ang_vel", 0.5, 0.25, arm=False,
               doc="exp(-(w_z - w_z_cmd)^2 / 0.25); w_z base yaw rate [rad/s]"),
    RewardTerm("tracking_contacts_shaped_force", 4.0, 4.0,
               doc="-sum_feet (1 - desired_contact) * (1 - exp(-|F_foot|^2 / 100)); F [N]"),
    RewardTerm("tracking_contacts_shaped_vel", 4.0, 4.0,
               doc="-sum_feet desired_contact * (1 - exp(-|v_foot|^2 / 10)); v [m/s]"),
    RewardTerm("lin_vel_z", -0.02, -0.02, doc="v_z^2 of the base in the body frame [m^2/s^2]"),
    RewardTerm("ang_vel_xy", -0.001, -0.001, doc="|w_xy|^2 of the base in the body frame [rad^2/s^2]"),
    RewardTerm("orientation_control", -5.0, -10.0,
               doc="|g_xy(body) - g_xy(commanded pitch, roll)|^2, projected gravity [-]"),
    RewardTerm("torques", -1e-4, -1e-4, doc="sum_legs tau^2 [N^2 m^2]"),
    RewardTerm("dof_vel", -1e-4, -1e-4, doc="sum_legs qd^2 [rad^2/s^2]"),
    RewardTerm("dof_acc", -2.5e-7, -2.5e-7, doc="sum_legs ((qd - qd_prev)/dt)^2 [rad^2/s^4]"),
    RewardTerm("action_rate", -0.01, -0.01, doc="sum_legs (a_t - a_{t-1})^2 [-]"),
    RewardTerm("action_smoothness_1", -0.1, -0.1, doc="sum_legs (target_t - target_{t-1})^2 [rad^2]"),
    RewardTerm("action_smoothness_2", -0.1, -0.1,
               doc="sum_legs (target_t - 2 target_{t-1} + target_{t-2})^2 [rad^2]"),
    RewardTerm("collision", -5.0, -5.0,
               doc="count of trunk/thigh/calf/arm shapes in contact (> 0.1 N), feet excluded [-]"),
    RewardTerm("dof_pos_limits", -10.0, -10.0,
               doc="sum over legs+arm of the excursion beyond 90 % of the joint range [rad]"),
    RewardTerm("feet_slip", -0.04, -0.04, doc="sum_feet contact * |v_foot_xy|^2 [m^2/s^2]"),
    RewardTerm("feet_clearance_cmd_linear", -30.0, -30.0,
               doc="sum_feet (z_foot - z_target(phase))^2 * (1 - desired_contact); z [m], target 0.06 m"),
    RewardTerm("raibert_heuristic", -10.0, 0.0,
               doc="|p_foot_xy - p_foot_xy_cmd(s_cmd = [0.45, 0.3], v_cmd, phase)|^2 in the base yaw frame [m^2]"),
    RewardTerm("loco_energy", -4e-5, -4e-5, doc="sum_legs |tau * qd|^2 [W^2] (paper: -0.00004)"),
    RewardTerm("hip_action_l2", 0.0, -0.05, doc="sum_hips a_t^2 [-]"),
    RewardTerm("ee_tracking", 0.0, 1.0,
               doc="exp(-w sum_{l,p,y} k_u|u - u*|) * exp(-sum_{alpha,beta,gamma} k_u|u - u*|), k_u = 1/range [-]"),
    RewardTerm("ee_tracking_rotation", 0.0, 0.0,
               doc="exp(-w sum_{l,p,y} k_u|u - u*|) * exp(-k theta), theta the angle of the rotation from the EE's"
                   " to the target's (the evaluation's zeta) [rad], k = RewardConfig.ee_rotation_k [1/rad]: r_chi with"
                   " every axis paid alike (ours, in neither the paper nor the original); off (weight 0) unless given a"
                   " stage-2 weight (train.py --stage2-reward-weights ee_tracking=0 ee_tracking_rotation=1) [-]"),
    RewardTerm("arm_smoothness", 0.0, -0.1, doc="|a_arm_{t-1} - a_arm_t|^2 over the 8 arm actions [-]"),
    RewardTerm("arm_guidance", 0.0, -10.0,
               doc="|phi_t - a_G_t|_1: base (pitch, roll) vs the guidance commands [rad]"),
    RewardTerm("orientation_heuristic", 0.0, 0.0,
               doc="(pitch - 0.4)^2 if the EE target is > 0.1 m below the base, (pitch + 0.3)^2 if > 0.4 m above,"
                   " else 0;"
                   " base Z-Y-X pitch [rad^2]; the original's stage-2 shaping, off (weight 0) unless"
                   " given a stage-2 weight (train.py --stage2-reward-weights orientation_heuristic=-2)"),
    RewardTerm("arm_action_rate", 0.0, 0.0,
               doc="sum_arm_joints (a_t - a_{t-1})^2 over the 6 raw joint actions [-]; the original's stage-2"
                   " arm_action_rate (-0.1), off in the paper recipe (duetwarp.recipes)"),
    RewardTerm("arm_action_smoothness_1", 0.0, 0.0,
               doc="sum_arm_joints (q*_t - q*_{t-1})^2 of the arm PD targets [rad^2], entry skipped on an episode's"
                   " first step; the original's arm_action_smoothness_1 (-0.5), off in the paper recipe"),
    RewardTerm("arm_action_smoothness_2", 0.0, 0.0,
               doc="sum_arm_joints (q*_t - 2 q*_{t-1} + q*_{t-2})^2 of the arm PD targets [rad^2], skipped on an"
                   " episode's first two steps; the original's arm_action_smoothness_2 (-0.5), off in the paper"
                   " recipe"),
    RewardTerm("arm_control_smoothness_1", 0.0, 0.0,
               doc="sum_{pitch,roll} (s a_G_t - s a_G_{t-1})^2, s = guidance_scale (0.4 rad per unit action): the"
                   " change of the unclipped guidance commands [rad^2]; the original's arm_control_smoothness_1 (-0.1),"
                   " off in the paper recipe"),
    RewardTerm("arm_dof_vel", 0.0, -1e-3, doc="sum_arm qd^2 [rad^2/s^2]"),
    RewardTerm("arm_dof_acc", 0.0, -2.5e-6, doc="sum_arm ((qd - qd_prev)/dt)^2 [rad^2/s^4]"),
    RewardTerm("arm_energy", 0.0, -4e-5, doc="sum_arm |tau * qd|^2 [W^2]"),
)

TERM_NAMES: tuple[str, ...] = tuple(t.name for t in REWARD_TERMS)
TERM_INDEX: dict[str, int] = {n: i for i, n in enumerate(TERM_NAMES)}
TERM_COUNT: int = len(REWARD_TERMS)


ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT: float = -2.0
"""The original's stage-2 raw weight of orientation_heuristic (``Cfg.hybrid.reward_scales``)."""


def parse_weight_overrides(entries: Iterable[str | tuple[str, float]]) -> dict[str, float]:
    """The one reader of stage-2 reward-weight overrides: ``NAME=WEIGHT`` strings (``train.py
    --stage2-reward-weights``, presets, recipes) or ``(name, weight)`` pairs (``EnvConfig.rewards``) -> {term: raw
    weight}, a later entry for a term winning; ValueError with one line for an entry that is not NAME=WEIGHT, names
    no table term or gives a non-finite weight."""
    out: dict[str, float] = {}
    for entry in entries:
        if isinstance(entry, str):
            name, sep, value = entry.partition("=")
            try:
                weight = float(value) if sep else float("nan")
            except ValueError:
                weight = float("nan")
        else:
            name, weight, sep = str(entry[0]), float(entry[1]), "="
        if not sep or not math.isfinite(weight):
            raise ValueError(f"--stage2-reward-weights {entry!r}: expected NAME=WEIGHT with a finite weight")
        if name not in TERM_INDEX:
            raise ValueError(f"--stage2-reward-weights {entry!r}: no reward term {name!r} (terms: "
                             f"{', '.join(TERM_INDEX)})")
        out[name] = weight
    return out


def stage_weights(stage: int, *, stage2_overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """Raw weight matrix (2, TERM_COUNT) for stage 1 or 2: row 0 loco policy, row 1 arm policy. stage2_overrides
    replaces the stage-2 weight of the named terms (e.g. {"orientation_heuristic": -2.0}); unknown names raise."""
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage}")
    overrides = dict(stage2_overrides or {})
    unknown = sorted(set(overrides) - set(TERM_INDEX))
    if unknown:
        raise ValueError(f"unknown reward term(s) {unknown}")
    w = np.zeros((2, TERM_COUNT), dtype=np.float32)
    for i, t in enumerate(REWARD_TERMS):
        v = t.stage1 if stage == 1 else overrides.get(t.name, t.stage2)
        w[0, i] = v if t.loco else 0.0
        w[1, i] = v if t.arm else 0.0
    return w


def blended_weights(progress: float, *, stage2_overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """Weights linearly blended from stage 1 (progress 0) to stage 2 (progress 1)."""
    p = float(np.clip(progress, 0.0, 1.0))
    return (1.0 - p) * stage_weights(1) + p * stage_weights(2, stage2_overrides=stage2_overrides)
