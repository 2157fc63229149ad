"""Empirical running mean/std observation normalizer (optional per policy; the original used none)."""

from __future__ import annotations

import torch
from torch import nn

from . import distributed as dist_utils


class EmpiricalNormalizer(nn.Module):
    """Running mean/variance of observations, merged batch-wise with Chan's parallel algorithm.

    The statistics (count, mean, population variance) are float64 buffers, so they are part of
    `state_dict()` and stay accurate over billions of samples. `forward` returns
    `clamp((x - mean) / (std + eps), -clip, clip)` in the input dtype; it never updates the
    statistics (call `update` explicitly, e.g. once per PPO iteration on the whole rollout).
    With a fresh normalizer (count 0) mean is 0 and var is 1, so it is the identity up to clip/eps.
    When a torch.distributed process group with more than one rank is initialized, `update`
    merges the per-rank batch statistics so every rank holds the same numbers.
    """

    count: torch.Tensor
    mean: torch.Tensor
    var: torch.Tensor

    def __init__(self, dim: int, *, eps: float = 1e-2, clip: float = 10.0,
                 device: torch.device | str | None = None) -> None:
        """Create a normalizer for `dim`-dimensional inputs; eps is added to the std, clip bounds the output."""
        super().__init__()
        self.dim = int(dim)
        self.eps = float(eps)
        self.clip = float(clip)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64, device=device))
        self.register_buffer("mean", torch.zeros(self.dim, dtype=torch.float64, device=device))
        self.register_buffer("var", torch.ones(self.dim, dtype=torch.float64, device=device))

    @property
    def std(self) -> torch.Tensor:
        """Current standard deviation (float64, [dim])."""
        return self.var.sqrt()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalize x [..., dim] with the current statistics (no update)."""
        mean = self.mean.to(x.dtype)
        std = self.var.sqrt().to(x.dtype)
        return ((x - mean) / (std + self.eps)).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the samples x [..., dim] into the running statistics (all ranks if distributed)."""
        x = x.reshape(-1, self.dim)
        n_b = x.shape[0]
        if n_b == 0:
            return
        var_b, mean_b = torch.var_mean(x.float(), dim=0, correction=0)
        count_b = torch.full((), float(n_b), dtype=torch.float64, device=self.mean.device)
        mean_b = mean_b.double()
        m2_b = var_b.double() * n_b
        if dist_utils.is_distributed():
            count_b, mean_b, m2_b = _merge_across_ranks(count_b, mean_b, m2_b)
        self._merge(count_b, mean_b, m2_b)

    def _merge(self, count_b: torch.Tensor, mean_b: torch.Tensor, m2_b: torch.Tensor) -> None:
        """Chan et al. merge of a batch (count, mean, M2) into the running (count, mean, var)."""
        n_a = self.count
        n = n_a + count_b
        delta = mean_b - self.mean
        m2_a = self.var * n_a
        new_mean = self.mean + delta * (count_b / n)
        new_m2 = m2_a + m2_b + delta.square() * (n_a * count_b / n)
        self.mean.copy_(new_mean)
        self.var.copy_(new_m2 / n)
        self.count.copy_(n)


def _merge_across_ranks(count: torch.Tensor, mean: torch.Tensor, m2: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """All-gather per-rank (count, mean, M2) and combine them into the global batch statistics."""
    import torch.distributed as dist

    packed = torch.cat([count.reshape(1), mean, m2]).contiguous()
    gathered = [torch.empty_like(packed) for _ in range(dist.get_world_size())]
    dist.all_gather(gathered, packed)
    d = mean.numel()
    counts = torch.stack([g[0] for g in gathered])            # [R]
    means = torch.stack([g[1:1 + d] for g in gathered])       # [R, d]
    m2s = torch.stack([g[1 + d:] for g in gathered])          # [R, d]
    total = counts.sum()
    gmean = (means * counts[:, None]).sum(0) / total
    gm2 = m2s.sum(0) + ((means - gmean).square() * counts[:, None]).sum(0)
    return total, gmean, gm2
