"""Training-log statistics of the commands the env draws: EE-target re-draw rate and cross-env correlations.

They make the command distribution visible in every training run's metrics (a sampler whose components are
one draw shows |correlation| 1; one that never re-draws on hold expiry shows a re-draw rate near the reset
rate only). Kept on the device; one host sync per iteration, in `summary()`.
"""

from __future__ import annotations

import torch
import warp as wp

from duetwarp.simulation.env import DuetEnv

EE_COLUMNS: tuple[str, ...] = ("l", "p", "y", "roll", "pitch", "yaw")
"""EE target components tracked: spherical position (ee_target[:, :3]; m, rad, rad) and the sampled Z-Y-X Euler
angles (ee_target_rpy; rad)."""
VEL_COLUMNS: tuple[str, ...] = ("vx", "vy", "wz")
"""Velocity command components (commands[:, :3]; m/s, m/s, rad/s)."""


class CommandMonitor:
    """Counts EE-target re-draws step by step and reports, per iteration, the re-draw rate and the largest
    |Pearson correlation| between command components across envs."""

    def __init__(self, env: DuetEnv) -> None:
        """Zero-copy views of the env's command buffers and a device copy of the last EE target."""
        self.env = env
        self.target = wp.to_torch(env.ee_target)
        self.rpy = wp.to_torch(env.ee_target_rpy)
        self.commands = wp.to_torch(env.commands)
        self.prev = self.target.clone()
        self.redraws = torch.zeros((), dtype=torch.float64, device=self.target.device)
        self.steps = 0

    def after_step(self) -> None:
        """Call after every env step: counts envs whose EE target changed (a re-draw or a reset)."""
        self.redraws += (self.target != self.prev).any(dim=1).sum()
        self.prev.copy_(self.target)
        self.steps += 1

    def summary(self, stage: int) -> dict[str, float]:
        """cmd/ee_redraws_per_s (per env, stage 2 only; ~1 / mean hold time plus the reset rate) and
        cmd/max_abs_corr (largest |correlation| between any two of the EE and velocity components across envs,
        envs with an all-zero velocity command left out); resets the counter."""
        out: dict[str, float] = {}
        n = self.env.num_envs
        if stage == 2 and self.steps > 0:
            out["cmd/ee_redraws_per_s"] = float(self.redraws) / (n * self.steps * self.env.dt)
        moving = self.commands[:, :3].abs().sum(dim=1) > 0
        cols = [self.commands[moving, :3]]
        if stage == 2:
            cols += [self.target[moving, :3], self.rpy[moving]]
        x = torch.cat(cols, dim=1).double()
        if x.shape[0] > 2:
            x = x - x.mean(0)
            sd = x.std(0)
            keep = sd > 0
            x = x[:, keep] / sd[keep]
            c = (x.T @ x) / (x.shape[0] - 1)
            c.fill_diagonal_(0.0)
            out["cmd/max_abs_corr"] = float(c.abs().max()) if c.numel() > 1 else 0.0
        self.redraws.zero_()
        self.steps = 0
        return out
