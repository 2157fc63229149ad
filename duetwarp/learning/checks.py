"""Checks of a training run before and while it trains: memory, whether a checkpoint can be resumed or continued by
this run, finite learner state (one-line errors)."""

from __future__ import annotations

import os
from typing import Any
import torch
from duetwarp.config import TrainConfig
from duetwarp.checkpoint import CheckpointError, require_kind
from duetwarp.learning.policy_io import model_config_from_checkpoint


ROLLOUT_FLOATS_PER_STEP = 450
"""float32 numbers the two learners store per env and step of a rollout: both actors' and critics' inputs (loco
56 + 80, arm 40 + 79 at most), actions, their means and stds (3 x 20), log-probs, values, returns, advantages and
rewards (~20), and the update's minibatch copies of about half of it."""


def check_train_memory(num_envs: int, steps_per_env: int, device: str, *, free: int | None = None) -> None:
    """ValueError (one line with the figures, naming --num-envs) when the env (evaluation.ENV_BYTES_PER_ENV per env)
    and the rollout storage (ROLLOUT_FLOATS_PER_STEP float32 per env and step) would need more than the free memory
    of the device (the host's MemAvailable on the CPU); free overrides the measured figure (tests). An estimate: no
    figure, no refusal."""
    from duetwarp.evaluation.protocol import ENV_BYTES_PER_ENV, available_memory

    need = num_envs * (ENV_BYTES_PER_ENV + 4 * ROLLOUT_FLOATS_PER_STEP * steps_per_env)
    free = available_memory(device) if free is None else free
    if free is not None and need > free:
        raise ValueError(f"--num-envs {num_envs} needs about {need / 1e9:,.1f} GB on {device} (the env "
                         f"~{ENV_BYTES_PER_ENV // 1000} kB and the rollout "
                         f"~{4 * ROLLOUT_FLOATS_PER_STEP * steps_per_env // 1000}"
                         f" kB per env), more than its {free / 1e9:,.1f} GB free; use fewer envs")


def nonfinite_entry(tree: Any, prefix: str = "") -> str | None:
    """Key path ("loco.optimizer.state.3.exp_avg") of the first floating tensor with a NaN or inf in a nested
    dict / list of tensors (a checkpoint's policies), or None if all are finite."""
    if isinstance(tree, torch.Tensor):
        return prefix if tree.is_floating_point() and not bool(torch.isfinite(tree).all()) else None
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, (list, tuple)) else ()
    for key, value in items:
        found = nonfinite_entry(value, f"{prefix}.{key}" if prefix else str(key))
        if found is not None:
            return found
    return None


def check_resumable(ck: dict[str, Any], cfg: TrainConfig, path: str | os.PathLike) -> None:
    """CheckpointError unless a loaded checkpoint is a full one matching cfg's robot, variant and env count."""
    require_kind(ck, path, ("full",), "--resume")
    _check_same_policy(ck, cfg, path)
    _check_fk_input(ck, cfg, path, resume=True)
    if cfg.num_envs is not None and ck["num_envs"] != cfg.num_envs:
        raise CheckpointError(f"checkpoint {path} was trained with {ck['num_envs']} envs; "
                              f"pass --num-envs {ck['num_envs']} (or leave it out) to resume it exactly")


def continuation_seed(seed: int, iteration: int) -> int:
    """Seed of a run continued with --init-from at `iteration`: a fresh env stream unlike the start's."""
    return int((seed * 1_000_003 + 7_919 * (iteration + 1)) % (2**31 - 1))


def _check_same_policy(ck: dict[str, Any], cfg: TrainConfig, path: str | os.PathLike) -> None:
    """CheckpointError unless the checkpoint's robot and variant are this run's."""
    for key in ("robot", "variant"):
        if ck[key] != getattr(cfg, key):
            raise CheckpointError(f"checkpoint {path} is for {key} '{ck[key]}', "
                                  f"but this run uses '{getattr(cfg, key)}'")


def _check_fk_input(ck: dict[str, Any], cfg: TrainConfig, path: str | os.PathLike, *, resume: bool = False) -> None:
    """CheckpointError if the checkpoint's arm actor reads the FK orientation (or orientation-error) input and this
    run's does not, or (for an exact --resume) the other way round; --init-from widens an actor without it instead."""
    ck_model = model_config_from_checkpoint(ck)
    for flag, ck_on, run_on, what in (
            ("--arm-fk-orientation", ck_model.arm_fk_orientation, cfg.model.arm_fk_orientation, "the FK orientation"),
            ("--arm-orientation-error", ck_model.arm_orientation_error, cfg.model.arm_orientation_error,
             "the orientation error"),
            ("--arm-fk-position", ck_model.arm_fk_position, cfg.model.arm_fk_position, "the FK EE position"),
            ("--arm-target-angles", ck_model.arm_target_angles, cfg.model.arm_target_angles,
             "the target's included angles"),
            ("--loco-ee-target", ck_model.loco_ee_target, cfg.model.loco_ee_target, "the EE target")):
        if ck_on and not run_on:
            who = "loco policy" if flag == "--loco-ee-target" else "arm actor"
            raise CheckpointError(f"checkpoint {path} feeds its {who} {what}: continue it with {flag}")
        if resume and run_on and not ck_on:
            raise CheckpointError(f"checkpoint {path} was trained without {flag}: resume it without the flag, or add "
                                  "the input with --init-from")


def divergence_message(iteration: int, learner: str, what: str, last: tuple[Any, int] | None) -> str:
    """The one line of a training run whose learner (loco, arm or unified) state `what` became non-finite at
    iteration; last: (path, iteration) of the run's last checkpoint, None if it has none."""
    kept = f"the last checkpoint is {last[0]} (iteration {last[1]})" if last else "no checkpoint was written"
    return (f"training diverged at iteration {iteration}: the {learner} learner's {what} are not finite (NaN or inf); "
            f"stopped without saving it, {kept}; a lower --lr or --max-grad-norm may help")
