"""PPO learners for duetwarp: actor-critic models, rollout storage, PPO/cooperative PPO, CUDA-graph replay,
distributed helpers."""

from .algorithm import PPO, CooperativePPO, adaptive_lr, gaussian_kl, gaussian_kl_per_sample, mix_advantages
from .distributed import (DistInfo, all_reduce_grads, all_reduce_mean_, broadcast_module,
                          init_distributed, is_distributed, is_main, rank, world_size)
from .graphs import GraphCaptureError, GraphedSampler, GraphedUpdate
from .models import ActorCritic, EvalOutput, GaussianActorCriticBase, UnifiedActorCritic, mlp
from .normalizer import EmpiricalNormalizer
from .storage import MiniBatch, RolloutStorage

__all__ = [
    "PPO", "CooperativePPO", "adaptive_lr", "gaussian_kl", "gaussian_kl_per_sample", "mix_advantages",
    "GraphCaptureError", "GraphedSampler", "GraphedUpdate",
    "DistInfo", "all_reduce_grads", "all_reduce_mean_", "broadcast_module", "init_distributed",
    "is_distributed", "is_main", "rank", "world_size",
    "ActorCritic", "EvalOutput", "GaussianActorCriticBase", "UnifiedActorCritic", "mlp",
    "EmpiricalNormalizer", "MiniBatch", "RolloutStorage",
]
