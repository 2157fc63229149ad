"""Training recipes: the paper's text, and the released code that produced the paper's numbers.

The RoboDuet paper and its released code (locomanip-duet/RoboDuet) differ exactly where the two policies learn to
cooperate (docs/CONVENTIONS.md, "Recipes"). Both are kept here as named recipes, and every way the code departs from
the text is one named switch, so an A/B can run "original" against "paper", or "original without one switch":

    python train.py --recipe paper                                   # the paper's text (the default)
    python train.py --recipe original                                # the released code's training
    python train.py --recipe original --recipe-without loco_sees_target
    python train.py --recipe original_rotation                       # ours: the original + a rotation-angle reward
    python train.py --recipe original_rotation_wide                  # ours: + the evaluation's orientation ranges

A switch sets TrainConfig settings (reward weights, model inputs) and EnvConfig settings (terminations, resets,
command ranges). Settings given on the command line win over the recipe's: a stage-2 reward weight in
--stage2-reward-weights replaces the recipe's weight of that term, and a model flag given explicitly (e.g.
--no-arm-fk-orientation) is kept. The resolved settings are stored in the run's config (and so in every checkpoint),
so --resume and --init-from continue with them; ``env_overrides`` is a pure function of the recipe and its removed
switches, applied by the Runner to the env's config.

What the original recipe does not reproduce (documented in docs/CONVENTIONS.md): the 0.28 m base-height
termination (our Go1 + ARX5 sags to 0.277 m at zero action: 0.28 would end almost every early episode), the arm
actor's 29-frame history encoder and learned adaptation module (the FK inputs give its EE pose from the joint
encoders and IMU instead), the target given to the arm as the reward's three angles instead of 6D
(``--arm-target-angles`` adds them beside the 6D, for an A/B), the loco's 30-frame history, the guidance reaching
the loco in the same step (here one step later), the WTW velocity-command curriculum, arm_control_limits, and the
original's harder domain randomization.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from duetwarp.tables.metrics import EVAL_RANGES as _EVAL_RANGES

RECIPE_NAMES: tuple[str, ...] = ("paper", "original", "original_rotation", "original_rotation_wide")
"""Known recipes (train.py --recipe)."""


@dataclass(frozen=True)
class RecipeSwitch:
    """One way the released code's training departs from the paper's text."""

    name: str
    """Switch name (train.py --recipe-without NAME)."""
    doc: str
    """What it changes: paper vs code, with the original's file and function."""
    reward_weights: tuple[tuple[str, float], ...] = ()
    """Stage-2 raw reward weights it sets, ((term, weight), ...) (duetwarp.tables.rewards)."""
    model: tuple[tuple[str, Any], ...] = ()
    """ModelConfig settings it sets, ((field, value), ...)."""
    env: tuple[tuple[str, Any], ...] = ()
    """EnvConfig settings it sets, ((field, value), ...); ``ranges.<name>`` sets a CommandRanges field."""


ORIGINAL_SWITCHES: tuple[RecipeSwitch, ...] = (
    RecipeSwitch(
        "no_guidance_l1",
        "no L1 guidance penalty: the paper's r_guide = |phi - a^G| at -10 on both policies is absent from the code's "
        "reward scales (go1_gym/envs/rewards/rewards.py _reward_arm_orientation_control has no scale in "
        "legged_robot_config.py or scripts/auto_train.py); only the squared orientation_control (-10) stays",
        reward_weights=(("arm_guidance", 0.0),)),
    RecipeSwitch(
        "loco_sees_target",
        "the loco policy observes the EE target in stage 2 (go1_gym/envs/automatic/__init__.py get_dog_observations: "
        "commands_arm_obs[:, :6], zeros before the switch); the paper's loco observation list has none",
        model=(("loco_ee_target", True),)),
    RecipeSwitch(
        "orientation_heuristic",
        "stage-2 orientation_heuristic at -2 on both policies: base pitch 0.4 rad nose down for targets > 0.1 m below "
        "the base, 0.3 nose up for targets > 0.4 m above (rewards.py _reward_orientation_heuristic, "
        "legged_robot_config.py hybrid.reward_scales); not in the paper",
        reward_weights=(("orientation_heuristic", -2.0),)),
    RecipeSwitch(
        "reverse_pitch_termination",
        "stage 2: an episode ends when the body pitches > 0.2 rad away from a target > 0.1 m below or above the base "
        "after 60 % of its hold (legged_robot.py check_termination, hybrid.rewards.use_terminal_pitch); not in the "
        "paper",
        env=(("reverse_pitch_termination", True),)),
    RecipeSwitch(
        "arm_smoothness_original",
        "the code's arm smoothness terms instead of the paper's r_smooth (-0.1 on the 8 raw arm actions): "
        "arm_action_rate -0.1 on the 6 joint actions, arm_action_smoothness_1/2 -0.5 on the 1st/2nd differences of "
        "the arm PD targets, arm_control_smoothness_1 -0.1 on the guidance commands' change (scripts/auto_train.py, "
        "rewards.py)",
        reward_weights=(("arm_smoothness", 0.0), ("arm_action_rate", -0.1), ("arm_action_smoothness_1", -0.5),
                        ("arm_action_smoothness_2", -0.5), ("arm_control_smoothness_1", -0.1))),
    RecipeSwitch(
        "velocity_weight_0p7",
        "stage-2 tracking_lin_vel weight 0.7 (scripts/auto_train.py: 0.7 x 1.0); the paper halves it to 0.5",
        reward_weights=(("tracking_lin_vel", 0.7),)),
    RecipeSwitch(
        "l_range_0p77",
        "EE target radius l up to 0.77 m (go1_gym/envs/automatic/legged_robot_config.py commands l range); the "
        "paper's range table says 0.70",
        env=(("ranges.l", (0.30, 0.77)),)),
    RecipeSwitch(
        "random_episode_phase",
        "episode counters start spread over the episode length (init_at_random_ep_len=True, scripts/auto_train.py), "
        "so timeouts and command re-draws are not synchronised across envs",
        env=(("random_initial_episode_step", True),)),
    RecipeSwitch(
        "arm_reset_noise",
        "at reset every dof, the arm's too, starts at default x U(0.5, 1.5) (legged_robot.py _reset_dofs); ours held "
        "the arm exactly at its default",
        env=(("init_arm_joint_scale", (0.5, 1.5)),)),
    RecipeSwitch(
        "clipped_action_history",
        "the clipped actions (+-clip_actions) replace the raw ones in the env's action buffers, so the observations' "
        "previous actions and the action-rate / smoothness rewards read them (go1_gym/envs/automatic/legged_robot.py "
        "step: self.actions = torch.clip(actions, -clip_actions, clip_actions)); the paper's text is silent, ours fed "
        "back the raw policy actions (EnvConfig.actions.store_clipped_actions)",
        env=(("store_clipped_actions", True),)),
    RecipeSwitch(
        "arm_ee_pose_input",
        "the arm actor gets an estimate of its own EE pose (go1_gym_learn/ppo_cse_automatic/arm_ac.py: the adaptation "
        "module regresses EE l, p, y and quaternion from a 29-frame history); here the exact, deployable forward "
        "kinematics of the arm chain from its joint angles and base roll/pitch: EE orientation and position "
        "(ModelConfig.arm_fk_orientation, arm_fk_position)",
        model=(("arm_fk_orientation", True), ("arm_fk_position", True))),
)
"""The original recipe's switches, in the order docs/CONVENTIONS.md lists them."""

ROTATION_REWARD = RecipeSwitch(
    "rotation_reward",
    "ours, in neither the paper nor the released code: the stage-2 EE-tracking reward pays the rotation angle from "
    "the EE's orientation to the target's (the evaluation's zeta), exp(-w D(l, p, y)) exp(-k theta) "
    "(ee_tracking_rotation, k = RewardConfig.ee_rotation_k), in place of r_chi's included-angle sum (ee_tracking 0); "
    "it beat the original recipe by 0.026-0.056 rad of zeta on common samples (BENCHMARKS.md, 2026-12-25)",
    reward_weights=(("ee_tracking", 0.0), ("ee_tracking_rotation", 1.0)))
"""The main line's one change to the original recipe (2026-12-25)."""

EVAL_ORIENTATION_RANGES = RecipeSwitch(
    "eval_orientation_ranges",
    "ours, in neither the paper nor the released code: the EE target's Z-Y-X roll, pitch and yaw are drawn in the "
    "evaluation's ranges, +-pi/2 each (duetwarp.tables.metrics.EVAL_RANGES; the released evaluation script "
    "evaluation/test_tracking_error.py draws them so), instead of the training table's roll +-0.45 pi, pitch "
    "+-0.33 pi, yaw +-0.42 pi, which leave about half of the evaluation's targets outside the trained orientations "
    "(BENCHMARKS.md, 2026-12-25); positions keep the recipe's ranges",
    env=tuple((f"ranges.{name}", _EVAL_RANGES[name]) for name in ("alpha", "beta", "gamma")))
"""Train on the orientations the evaluation asks for (2026-12-25): tried as a main-line candidate, not better after
133 M env-steps of its own (BENCHMARKS.md, fourteenth session)."""

RECIPES: dict[str, tuple[RecipeSwitch, ...]] = {
    "paper": (), "original": ORIGINAL_SWITCHES,
    "original_rotation": (*ORIGINAL_SWITCHES, ROTATION_REWARD),
    "original_rotation_wide": (*ORIGINAL_SWITCHES, ROTATION_REWARD, EVAL_ORIENTATION_RANGES)}
"""Switches of each recipe (the paper recipe is the code's defaults); ``original_rotation`` less
``rotation_reward`` is ``original``, ``original_rotation_wide`` less ``eval_orientation_ranges`` is
``original_rotation``."""


class UnknownRecipeError(ValueError):
    """A recipe or switch name that does not exist (one-line message listing the choices)."""


def recipe_switches(recipe: str, without: Collection[str] = ()) -> tuple[RecipeSwitch, ...]:
    """The switches of a recipe less the named ones; UnknownRecipeError for an unknown recipe or switch name."""
    if recipe not in RECIPES:
        raise UnknownRecipeError(f"unknown recipe {recipe!r}; choose one of: {', '.join(RECIPE_NAMES)}")
    switches = RECIPES[recipe]
    names = {s.name for s in switches}
    unknown = sorted(set(without) - names)
    if unknown:
        have = ", ".join(sorted(names)) if names else "none (it is the code's defaults)"
        raise UnknownRecipeError(f"--recipe-without {', '.join(unknown)}: not a switch of recipe {recipe!r} "
                                 f"(its switches: {have})")
    return tuple(s for s in switches if s.name not in set(without))


def apply_recipe(cfg: Any, given: Collection[str] = ()) -> list[str]:
    """Write a TrainConfig's recipe (cfg.recipe less cfg.recipe_without) into its settings, in place: each switch's
    ModelConfig fields unless the command line gave them (``given``: field names) or the variant is unified (they are
    inputs of the two cooperative actors), and its stage-2 reward weights
    before cfg.stage2_reward_weights unless that already names the term (the command line wins). Returns what it set,
    as "name=value" strings. Idempotent, so applying it to an already resolved config changes nothing."""
    set_here: list[str] = []
    given = set(given)
    weights = list(cfg.stage2_reward_weights)
    named = {str(e).partition("=")[0] for e in weights}
    prepend: list[str] = []
    for sw in recipe_switches(cfg.recipe, cfg.recipe_without):
        for name, value in sw.model:
            if name in given or not cfg.cooperative:  # model inputs of the two cooperative actors only
                continue
            if getattr(cfg.model, name) != value:
                setattr(cfg.model, name, value)
                set_here.append(f"{name}={value}")
        for term, w in sw.reward_weights:
            if term not in named:
                prepend.append(f"{term}={w:g}")
                named.add(term)
    if prepend:
        cfg.stage2_reward_weights = prepend + weights
        set_here.extend(prepend)
    return set_here


def env_overrides(recipe: str, without: Collection[str] = ()) -> dict[str, Any]:
    """EnvConfig settings of a recipe less the named switches, {field: value} (``ranges.<name>`` for CommandRanges)."""
    out: dict[str, Any] = {}
    for sw in recipe_switches(recipe, without):
        out.update(dict(sw.env))
    return out


def apply_env_overrides(env_cfg: Any, overrides: dict[str, Any]) -> Any:
    """A copy of an EnvConfig with env_overrides' settings (``ranges.<name>`` into its CommandRanges)."""
    ranges = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("ranges.")}
    flat = {k: v for k, v in overrides.items() if not k.startswith("ranges.")}
    if ranges:
        flat["ranges"] = dataclasses.replace(env_cfg.commands.ranges, **ranges)
    return env_cfg.replace(**flat) if flat else env_cfg


__all__ = ["EVAL_ORIENTATION_RANGES", "ORIGINAL_SWITCHES", "RECIPES", "RECIPE_NAMES", "ROTATION_REWARD", "RecipeSwitch", "UnknownRecipeError",
           "apply_env_overrides", "apply_recipe", "env_overrides", "recipe_switches"]

