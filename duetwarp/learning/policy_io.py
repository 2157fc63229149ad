"""Policy I/O: building the learner of a variant, loading a checkpoint's weights into it, and wiring policy
actions into the env's action buffers (cooperative: loco -> leg actions, arm -> 6 arm + 2 guidance actions;
unified: one 18-action head, the guidance actions held at 0).

Every place that runs a policy in DuetEnv (the training rollout, evaluation, play/record, sim2sim, the
baselines' loco actor, export) goes through these functions.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch

from duetwarp.checkpoint import CheckpointError
from duetwarp.config import ModelConfig, TrainConfig, check_variant, flat_settings, is_cooperative
from duetwarp.tables import obs_layout as sizes
from duetwarp.tables.obs_layout import (ARM_JOINT_ACTIONS, ARM_OBS_LAYOUT, LOCO_OBS_LAYOUT, LOCO_TARGET_BLOCKS,
                                        PRIV_OBS_LAYOUT, layout_as_dict, loco_target_columns)
from duetwarp.ppo.algorithm import PPO, CooperativePPO
from duetwarp.ppo.arm_fk import ArmOrientationFK, feature_dim, widen_learner_state
from duetwarp.ppo.models import ActorCritic, UnifiedActorCritic



LOCO_TARGET_START, LOCO_TARGET_STOP = loco_target_columns()
LOCO_TARGET_DIM = LOCO_TARGET_STOP - LOCO_TARGET_START
"""Width of the EE-target input of a loco policy with ModelConfig.loco_ee_target (arm obs columns
LOCO_TARGET_START:LOCO_TARGET_STOP)."""


def loco_target_dim(model: ModelConfig) -> int:
    """Extra loco actor (and critic) inputs of a model config: LOCO_TARGET_DIM with loco_ee_target, else 0."""
    return LOCO_TARGET_DIM if model.loco_ee_target else 0


def loco_sees_target(loco: torch.nn.Module) -> bool:
    """Whether a loco ActorCritic was built with the EE-target input (from its actor input width)."""
    n = int(loco.num_actor_obs)
    if n not in (sizes.LOCO_OBS_DIM, sizes.LOCO_OBS_DIM + LOCO_TARGET_DIM):
        raise CheckpointError(f"loco policy has {n} inputs; this code knows {sizes.LOCO_OBS_DIM} or "
                              f"{sizes.LOCO_OBS_DIM + LOCO_TARGET_DIM} (with the EE target)")
    return n != sizes.LOCO_OBS_DIM


def loco_input(loco_obs: torch.Tensor, arm_obs: torch.Tensor, with_target: bool) -> torch.Tensor:
    """Actor input of a loco policy: the loco observation, with_target followed by the arm observation's EE-target
    columns (duetwarp.tables.obs_layout.LOCO_TARGET_BLOCKS)."""
    if not with_target:
        return loco_obs
    return torch.cat([loco_obs, arm_obs[:, LOCO_TARGET_START:LOCO_TARGET_STOP]], dim=1)


def widen_loco_state(state: dict[str, Any], loco: torch.nn.Module) -> dict[str, Any]:
    """A loco learner state ({"model", "optimizer", ...}, or weights-only {"model"}) of a policy without the
    EE-target input, made to fit ``loco`` (the loco ActorCritic built with it): the first actor and critic layers get
    LOCO_TARGET_DIM zero-weighted input columns at their ends, where the runner appends the target, so actions and
    values equal the original's until training moves them (ppo/arm_fk.widen_learner_state; Adam moments as there).
    CheckpointError for a policy with observation normalizers (no statistics for the new inputs)."""
    if getattr(loco, "normalize_obs", False):
        raise CheckpointError("--loco-ee-target cannot widen a loco policy trained with --normalize-obs (its "
                              "normalizer has no statistics for the new inputs)")
    weights_only = "optimizer" not in state
    if weights_only:
        state = {**state, "optimizer": {"state": {}, "param_groups": []}}
    for layer in ("actor.0.weight", "critic.0.weight"):
        state = widen_learner_state(state, loco, layer, columns=LOCO_TARGET_DIM)
    if weights_only:
        state = {k: v for k, v in state.items() if k != "optimizer"}
    return state


# ---------------------------------------------------------------------------------------------- learner
def build_policies(variant: str, device: torch.device, cfg: TrainConfig | None = None):
    """Create the learner for a variant: CooperativePPO (loco + arm) or a unified two-head PPO."""
    cfg = cfg or TrainConfig(variant=variant)
    ppo, model = cfg.ppo, cfg.model
    kw = dict(lr=ppo.lr, clip=ppo.clip, entropy_coef=ppo.entropy_coef, epochs=ppo.epochs,
              mini_batches=ppo.mini_batches, gamma=ppo.gamma, lam=ppo.lam, max_grad_norm=ppo.max_grad_norm,
              desired_kl=ppo.desired_kl, seed=cfg.seed, cuda_graph=cfg.cuda_graphs)
    P = sizes.PRIV_OBS_DIM
    if is_cooperative(variant):
        T = loco_target_dim(model)
        loco = ActorCritic(sizes.LOCO_OBS_DIM + T, sizes.LOCO_OBS_DIM + P + T, sizes.LEG_ACTION_DIM,
                           hidden=model.hidden, init_std=model.loco_init_std,
                           normalize_obs=model.normalize_obs).to(device)
        extra = feature_dim(fk=model.arm_fk_orientation, error=model.arm_orientation_error,
                            position=model.arm_fk_position, target_angles=model.arm_target_angles)
        fk = ArmOrientationFK(cfg.robot, with_error=model.arm_orientation_error, with_position=model.arm_fk_position,
                              with_target_angles=model.arm_target_angles) if extra else None
        arm = ActorCritic(sizes.ARM_OBS_DIM, sizes.ARM_OBS_DIM + P, sizes.ARM_ACTION_DIM,
                          hidden=model.hidden, init_std=model.arm_init_std, tanh_last=model.arm_tanh_outputs,
                          normalize_obs=model.normalize_obs, actor_features=fk, actor_feature_dim=extra).to(device)
        arm_entropy = ppo.entropy_coef if ppo.arm_entropy_coef is None else ppo.arm_entropy_coef
        arm_kw = {**kw, "seed": cfg.seed + ppo.arm_seed_offset, "entropy_coef": arm_entropy}
        return CooperativePPO(PPO(loco, **kw), PPO(arm, **arm_kw),
                              loco_active=True, arm_active=False)
    if model.arm_fk_orientation or model.loco_ee_target:
        raise ValueError("--arm-fk-orientation and --loco-ee-target apply to the cooperative variants "
                         "(roboduet, cooperated)")
    obs = sizes.LOCO_OBS_DIM + sizes.ARM_OBS_DIM
    unified = UnifiedActorCritic(obs, obs + P, num_leg_actions=sizes.LEG_ACTION_DIM,
                                 num_arm_actions=ARM_JOINT_ACTIONS, hidden=model.unified_hidden,
                                 init_std=model.unified_init_std, normalize_obs=model.normalize_obs).to(device)
    return PPO(unified, **kw)


def policy_meta(robot: str, variant: str) -> dict[str, Any]:
    """Observation/action layout of the policies (saved with every checkpoint and export)."""
    return {
        "robot": robot,
        "variant": variant,
        "loco_obs": layout_as_dict(LOCO_OBS_LAYOUT),
        "arm_obs": layout_as_dict(ARM_OBS_LAYOUT),
        "priv_obs": layout_as_dict(PRIV_OBS_LAYOUT),
        "loco_obs_dim": sizes.LOCO_OBS_DIM,
        "loco_target_blocks": list(LOCO_TARGET_BLOCKS),
        "arm_obs_dim": sizes.ARM_OBS_DIM,
        "priv_obs_dim": sizes.PRIV_OBS_DIM,
        "leg_action_dim": sizes.LEG_ACTION_DIM,
        "arm_action_dim": sizes.ARM_ACTION_DIM,
    }


def model_config_from_checkpoint(ck: dict[str, Any]) -> ModelConfig:
    """The ModelConfig a checkpoint was trained with: its stored settings (nested or, in older checkpoints, flat),
    the defaults for settings it predates."""
    stored = flat_settings(ck.get("config") or {})
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    return ModelConfig(**{k: v for k, v in stored.items() if k in names})


def load_policies(ck: dict[str, Any], device: torch.device | str = "cpu", robot: str | None = None):
    """Rebuild the learner of a loaded checkpoint on device (eval mode, no CUDA graphs) with its model weights;
    CheckpointError with one line if the layout or the weights do not fit. robot (default: the checkpoint's) is
    the robot the policy will drive: its arm chain feeds the forward-kinematics actor input, if the model has one."""
    variant = check_variant(str(ck.get("variant")))
    meta = ck.get("meta", {})
    for key, want in (("loco_obs_dim", sizes.LOCO_OBS_DIM), ("arm_obs_dim", sizes.ARM_OBS_DIM),
                      ("leg_action_dim", sizes.LEG_ACTION_DIM), ("arm_action_dim", sizes.ARM_ACTION_DIM)):
        if meta.get(key, want) != want:
            raise CheckpointError(f"checkpoint has {key}={meta.get(key)}, this code uses {want}")
    tcfg = TrainConfig(variant=variant, robot=str(robot or ck.get("robot", TrainConfig.robot)), cuda_graphs=False,
                       model=model_config_from_checkpoint(ck))  # inference only
    alg = build_policies(variant, torch.device(device), tcfg)
    pol = ck["policies"]
    try:  # models only (optimizer/generator states may come from another device)
        if is_cooperative(variant):
            alg.loco.actor_critic.load_state_dict(pol["loco"]["model"])
            alg.arm.actor_critic.load_state_dict(pol["arm"]["model"])
        else:
            alg.actor_critic.load_state_dict(pol["model"])
    except (RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint weights do not fit the {variant} policy ({type(exc).__name__})") from None
    alg.eval_mode()
    return alg


# ---------------------------------------------------------------------------------------------- action wiring
def write_cooperative_actions(views: Any, leg: torch.Tensor, arm: torch.Tensor | None) -> None:
    """Copy the loco policy's leg actions and (unless None: arm held, stage 1) the arm policy's 8 arm actions
    into the env's action views."""
    if arm is not None:
        views.arm_actions.copy_(arm)
    views.leg_actions.copy_(leg)


def write_unified_actions(views: Any, actions: torch.Tensor) -> None:
    """Copy a unified actor's actions (12 leg ++ 6 arm joints) into the env's action views; guidance stays 0."""
    L = sizes.LEG_ACTION_DIM
    views.leg_actions.copy_(actions[:, :L])
    views.arm_actions[:, :ARM_JOINT_ACTIONS].copy_(actions[:, L:])
    views.arm_actions[:, ARM_JOINT_ACTIONS:].zero_()


def unified_obs(views: Any) -> torch.Tensor:
    """Actor input of a unified policy: loco obs ++ arm obs."""
    return torch.cat([views.loco_obs, views.arm_obs], dim=1)


@torch.no_grad()
def act_deterministic(alg: Any, cooperative: bool, views: Any) -> None:
    """Write the deterministic (mean) actions of a learner for the env's current observations."""
    if cooperative:
        arm = alg.arm.act_inference(views.arm_obs)
        loco = alg.loco.act_inference(loco_input(views.loco_obs, views.arm_obs,
                                                 loco_sees_target(alg.loco.actor_critic)))
        write_cooperative_actions(views, loco, arm)
    else:
        write_unified_actions(views, alg.act_inference(unified_obs(views)))


class PolicyAdapter:
    """Deterministic policy from a checkpoint, mapping env observations to env action buffers."""

    def __init__(self, ck: dict[str, Any], device: torch.device, robot: str | None = None) -> None:
        """Rebuild the learner of the checkpoint's variant for robot (default: the checkpoint's) and load its
        weights (load_policies)."""
        self.variant = ck["variant"]
        self.alg = load_policies(ck, device, robot)
        self.cooperative = is_cooperative(self.variant)

    def __call__(self, v) -> None:
        """Write leg/arm actions for the current observations into the env's action views."""
        act_deterministic(self.alg, self.cooperative, v)


__all__ = ["ARM_JOINT_ACTIONS", "CheckpointError", "LOCO_TARGET_DIM", "PolicyAdapter", "act_deterministic",
           "build_policies", "load_policies", "loco_input", "loco_sees_target", "loco_target_dim", "widen_loco_state",
           "model_config_from_checkpoint", "policy_meta", "unified_obs", "write_cooperative_actions",
           "write_unified_actions"]
