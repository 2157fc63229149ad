"""PPO (clipped surrogate, clipped value loss, KL-adaptive lr) and the cooperative two-policy wrapper.

Rollout protocol for one policy (all tensors on the model's device):

    actions = ppo.act(actor_obs, critic_obs)          # samples and records obs/actions/value/log-prob
    ... env.step(actions) ...
    ppo.process_env_step(rewards, dones, timeouts)     # writes the transition into the storage
    (repeat num_steps times)
    ppo.compute_returns(last_critic_obs)               # GAE + global advantage normalization
    stats = ppo.update()                               # epochs x minibatches, clears the storage

The minibatch loop does no host synchronization: the KL-adaptive learning rate lives in a device
tensor shared by the Adam param groups (fused Adam on CUDA reads it on device) and the loss sums
stay on device; `update` calls `.tolist()` once at the end for the returned statistics.
Under torch.distributed (process group initialized, world size > 1) the parameters are broadcast
from rank 0 at construction, gradients are averaged over ranks before clipping, the KL is averaged
before the lr decision, advantage normalization uses global statistics and the observation
normalizers merge all ranks' samples, so all ranks keep identical parameters.
With ``cuda_graph=True`` on CUDA, sampling and the whole update replay as CUDA graphs (``graphs.py``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from . import distributed as dist_utils
from .graphs import GraphCaptureError  # noqa: F401  (re-exported: importable from here as before)
from .graphs import LOSS_KEYS, GraphedSampler, GraphedUpdate
from .models import GaussianActorCriticBase
from .storage import MiniBatch, RolloutStorage


def adaptive_lr(lr: torch.Tensor, kl: torch.Tensor, desired_kl: float,
                lr_min: float = 1e-5, lr_max: float = 1e-2) -> torch.Tensor:
    """KL-adaptive lr rule (rsl_rl/original): /1.5 if kl > 2*desired, x1.5 if 0 < kl < desired/2, clamped.

    Works on device tensors without host syncs; returns the new lr (same shape as lr).
    """
    down = kl > 2.0 * desired_kl
    up = (kl < 0.5 * desired_kl) & (kl > 0.0)
    new = torch.where(down, torch.clamp(lr / 1.5, min=lr_min),
                      torch.where(up, torch.clamp(lr * 1.5, max=lr_max), lr))
    return new


def gaussian_kl_per_sample(mu_old: torch.Tensor, sigma_old: torch.Tensor, mu: torch.Tensor,
                           sigma: torch.Tensor) -> torch.Tensor:
    """KL(old || new) of each sample's diagonal Gaussians [B, A] -> [B] (summed over action dims) [nats]."""
    kl = (torch.log(sigma / sigma_old)
          + (sigma_old.square() + (mu_old - mu).square()) / (2.0 * sigma.square()) - 0.5)
    return kl.sum(-1)


def gaussian_kl(mu_old: torch.Tensor, sigma_old: torch.Tensor, mu: torch.Tensor,
                sigma: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of KL(old || new) for diagonal Gaussians [B, A] (summed over action dims)."""
    return gaussian_kl_per_sample(mu_old, sigma_old, mu, sigma).mean()


def clipped_surrogate(adv: torch.Tensor, ratio: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's clipped surrogate loss: mean over the batch of max(-A r, -A clip(r, 1 - clip, 1 + clip)), summed over
    heads / streams ([B, H] advantages and ratios)."""
    return torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - clip, 1.0 + clip)).mean(0).sum()


def mix_advantages(adv: torch.Tensor, beta: float) -> torch.Tensor:
    """Cross-stream advantage mixing of the unified baseline: [A_0 + beta*A_1, A_1 + beta*A_0] for adv [B, 2]."""
    if adv.shape[-1] != 2:
        raise ValueError("advantage mixing needs exactly two reward streams")
    return adv + beta * adv.flip(-1)


class PPO:
    """Proximal Policy Optimization for one actor-critic (single- or two-head, one or two critics).

    For a `UnifiedActorCritic` (2 heads, 2 reward streams) rewards are passed as [N, 2]
    (leg stream, arm stream); each head's surrogate uses its own ratio with the mixed advantage
    A_head + beta * A_other (`beta` attribute, 0 before the stage switch and 0.5 after, as the
    original). Advantages are normalized globally per stream before mixing; the surrogate and
    value losses are summed over heads/streams.
    """

    def __init__(self, actor_critic: GaussianActorCriticBase, *, lr: float = 5e-4, clip: float = 0.2,
                 value_clip: bool = True, value_coef: float = 1.0, entropy_coef: float = 0.01,
                 epochs: int = 5, mini_batches: int = 4, gamma: float = 0.99, lam: float = 0.95,
                 max_grad_norm: float = 1.0, desired_kl: float = 0.01, schedule: str = "adaptive",
                 lr_bounds: tuple[float, float] = (1e-5, 1e-2), beta: float = 0.0,
                 normalize_advantages: bool = True, seed: int = 0, cuda_graph: bool = False) -> None:
        """Wrap actor_critic (already on its device); builds Adam and the minibatch RNG."""
        if schedule not in ("adaptive", "fixed"):
            raise ValueError(f"schedule must be 'adaptive' or 'fixed', got {schedule!r}")
        self.actor_critic = actor_critic
        self.device = next(actor_critic.parameters()).device
        self.clip = float(clip)
        self.value_clip = bool(value_clip)
        self.value_coef = float(value_coef)
        self.entropy_coef = float(entropy_coef)
        self.epochs = int(epochs)
        self.mini_batches = int(mini_batches)
        self.gamma = float(gamma)
        self.lam = float(lam)
        self.max_grad_norm = float(max_grad_norm)
        self.desired_kl = float(desired_kl)
        self.schedule = schedule
        self.lr_bounds = (float(lr_bounds[0]), float(lr_bounds[1]))
        self.beta = float(beta)
        self.normalize_advantages = bool(normalize_advantages)
        self.storage: RolloutStorage | None = None
        self._acted = False
        if dist_utils.is_distributed():
            dist_utils.broadcast_module(self.actor_critic, src=0)
        self._lr = torch.tensor(float(lr), dtype=torch.float32, device=self.device)
        self.cuda_graph = bool(cuda_graph)
        self.sample_graph = GraphedSampler()
        """Graphed sampling (cuda_graph on CUDA; duetwarp.ppo.graphs)."""
        self.update_graph = GraphedUpdate(self)
        """Graphed update (cuda_graph on CUDA, not under torch.distributed)."""
        on_cuda = self.device.type == "cuda"
        # fused Adam on CUDA in both modes (same kernel, so graphed and eager updates round alike); capturable
        # (step counter on device, checked by torch during capture) only for the graphed update
        self.optimizer = torch.optim.Adam(self.actor_critic.parameters(), lr=self._lr, fused=on_cuda,
                                          capturable=self.cuda_graph and on_cuda)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(seed) + 1_000_003 * dist_utils.rank())

    # ----------------------------------------------------------------- rollout
    def init_storage(self, num_envs: int, num_steps: int, num_actor_obs: int | None = None,
                     num_critic_obs: int | None = None) -> RolloutStorage:
        """Allocate the rollout storage (obs dims default to the model's input sizes)."""
        ac = self.actor_critic
        self.storage = RolloutStorage(
            num_envs, num_steps, num_actor_obs or ac.num_actor_obs, num_critic_obs or ac.num_critic_obs,
            ac.num_actions, self.device, num_values=ac.num_values, num_heads=ac.num_heads,
            gamma=self.gamma, lam=self.lam)
        return self.storage

    def train_mode(self) -> None:
        """Put the actor-critic in training mode."""
        self.actor_critic.train()

    def eval_mode(self) -> None:
        """Put the actor-critic in evaluation mode."""
        self.actor_critic.eval()

    @torch.no_grad()
    def act(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        """Sample actions [N, A] and copy obs/actions/value/log-prob into the current storage slot."""
        if self.storage is None:
            raise RuntimeError("call init_storage before the rollout (or use act_inference)")
        if self.cuda_graph and self.device.type == "cuda":
            actions, log_prob, mean, std, values = self.sample_graph(self.actor_critic, actor_obs, critic_obs,
                                                                     self.device)
        else:
            actions, log_prob, mean, std = self.actor_critic.act(actor_obs)
            values = self.actor_critic.value(critic_obs)
        self.storage.record_policy(actor_obs, critic_obs, actions, values, log_prob, mean, std)
        self._acted = True
        return actions

    @torch.no_grad()
    def act_inference(self, actor_obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions (nothing recorded)."""
        return self.actor_critic.act_inference(actor_obs)

    @torch.no_grad()
    def process_env_step(self, rewards: torch.Tensor, dones: torch.Tensor,
                         timeouts: torch.Tensor | None = None) -> None:
        """Complete the transition begun by `act` (dones: any episode end; timeouts: the truncated subset)."""
        if self.storage is None or not self._acted:
            raise RuntimeError("process_env_step called without a preceding act")
        self.storage.record_env(rewards, dones, timeouts)
        self._acted = False

    @torch.no_grad()
    def compute_returns(self, last_critic_obs: torch.Tensor) -> None:
        """GAE with bootstrap V(last_critic_obs), then global per-stream advantage normalization."""
        assert self.storage is not None
        last_values = self.actor_critic.value(last_critic_obs)
        self.storage.compute_returns(last_values)
        if self.normalize_advantages:
            adv = self.storage.advantages
            flat = adv.reshape(-1, adv.shape[-1])
            stats = torch.cat([flat.mean(0), flat.square().mean(0)])
            dist_utils.all_reduce_mean_(stats)
            k = flat.shape[-1]
            mean, sq = stats[:k], stats[k:]
            std = (sq - mean.square()).clamp_min(0.0).sqrt()
            adv.sub_(mean).div_(std + 1e-8)

    # ------------------------------------------------------------------ update
    @property
    def lr(self) -> float:
        """Current learning rate (host sync; use for logging only)."""
        return float(self._lr.item())

    @lr.setter
    def lr(self, value: float) -> None:
        """Set the learning rate (all param groups share the device tensor)."""
        self._lr.fill_(float(value))

    @torch.no_grad()
    def adapt_lr(self, kl: torch.Tensor) -> None:
        """Apply the KL-adaptive rule in place on the device lr; kl (0-d) is first averaged over ranks."""
        dist_utils.all_reduce_mean_(kl)
        lo, hi = self.lr_bounds
        self._lr.copy_(adaptive_lr(self._lr, kl, self.desired_kl, lo, hi))

    def _mb_step(self, mb: MiniBatch, params: list[torch.Tensor], dist_on: bool, *,
                 adapt: bool = True) -> tuple[torch.Tensor, ...]:
        """One PPO minibatch step (forward, losses, backward, clip, Adam); returns 0-d loss tensors, no host sync.

        adapt=False skips the KL-adaptive lr rule: the update's first step, where the policy still is the
        rollout policy and the KL is zero up to float rounding (see update)."""
        ac = self.actor_critic
        out = ac.evaluate_full(mb.actor_obs, mb.critic_obs, mb.actions)
        B = mb.actions.shape[0]
        log_prob = out.log_prob.reshape(B, -1)
        value = out.value.reshape(B, -1)
        with torch.no_grad():
            kl = gaussian_kl(mb.mean, mb.std, out.mean, out.std)
            if self.schedule == "adaptive" and adapt:
                self.adapt_lr(kl)
        mixing = ac.num_heads == 2 and ac.num_values == 2
        adv = mix_advantages(mb.advantages, self.beta) if mixing else mb.advantages
        ratio = torch.exp(log_prob - mb.log_probs)
        surrogate_loss = clipped_surrogate(adv, ratio, self.clip)
        if self.value_clip:
            v_clipped = mb.values + (value - mb.values).clamp(-self.clip, self.clip)
            value_loss = torch.max((value - mb.returns).square(),
                                   (v_clipped - mb.returns).square()).mean(0).sum()
        else:
            value_loss = (mb.returns - value).square().mean(0).sum()
        entropy = out.entropy.mean()
        loss = surrogate_loss + self.value_coef * value_loss - self.entropy_coef * entropy
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if dist_on:
            dist_utils.all_reduce_grads(params)
        nn.utils.clip_grad_norm_(params, self.max_grad_norm)
        self.optimizer.step()
        return surrogate_loss.detach(), value_loss.detach(), entropy.detach(), kl

    def update(self) -> dict[str, float]:
        """Run epochs x mini_batches PPO steps on the full storage; returns mean losses, kl, final lr and the
        updated action std (mean per actor_critic.std_groups group: "std", "std_tanh", "std_leg", ...).

        The KL-adaptive lr rule runs before every step but the first: there the policy is the rollout
        policy, so the KL is exactly 0 or float noise (~1e-6 when the rollout ran other kernels, TF32 or
        another batch shape), and the original's rule (x1.5 for 0 < kl < desired/2) would raise the lr on
        that noise only. Skipping it keeps the exact-zero behaviour of the original for every path."""
        st = self.storage
        if st is None or not st.full:
            raise RuntimeError("update needs a full rollout storage (num_steps transitions)")
        ac = self.actor_critic
        dist_on = dist_utils.is_distributed()
        params = [p for p in ac.parameters() if p.requires_grad]
        if self.cuda_graph and self.device.type == "cuda" and not dist_on:
            sums, n = self.update_graph.run(st, params)
        else:
            zero = torch.zeros((), device=self.device)
            sums = [zero.clone() for _ in LOSS_KEYS]
            n = 0
            for k, mb in enumerate(st.mini_batch_generator(self.mini_batches, self.epochs, self.generator)):
                for acc, val in zip(sums, self._mb_step(mb, params, dist_on, adapt=k > 0)):
                    acc += val
                n += 1
        # normalizer statistics change only between iterations, so rollout and update see the same inputs
        ac.update_normalizers(st.actor_obs, st.critic_obs)
        st.clear()
        groups = ac.std_groups
        with torch.no_grad():  # the updated action std, mean per group; read in the same host copy as the losses
            std = [part.mean() for part in ac.std.detach().split([size for _, size in groups])]
        vals = torch.stack([s / max(n, 1) for s in sums] + [self._lr.reshape(())] + std).tolist()
        stats = dict(zip(LOSS_KEYS, vals[:len(LOSS_KEYS)]))
        stats["lr"] = vals[len(LOSS_KEYS)]
        stats.update({name: v for (name, _), v in zip(groups, vals[len(LOSS_KEYS) + 1:])})
        return stats

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        """Model (incl. normalizers), optimizer, lr, beta and minibatch-RNG state (tensors are references)."""
        opt = self.optimizer.state_dict()
        lr = self.lr
        for g in opt["param_groups"]:
            g["lr"] = lr
        return {"model": self.actor_critic.state_dict(), "optimizer": opt, "lr": lr,
                "beta": self.beta, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore everything saved by state_dict (the lr tensor stays shared with the optimizer)."""
        self.actor_critic.load_state_dict(state["model"])
        # keep this learner's Adam implementation flags (a checkpoint from an eager/CPU run resumes graphed/on
        # CUDA and vice versa); torch places the step counters by these flags while loading
        mine = {k: self.optimizer.param_groups[0][k] for k in ("fused", "capturable")}
        opt = dict(state["optimizer"])
        opt["param_groups"] = [{**g, **mine} for g in opt["param_groups"]]
        self.optimizer.load_state_dict(opt)
        self._lr.fill_(float(state["lr"]))
        for g in self.optimizer.param_groups:
            g["lr"] = self._lr
        self.beta = float(state.get("beta", self.beta))
        if "generator" in state:
            try:
                self.generator.set_state(state["generator"].cpu())
            except RuntimeError:  # saved on another device type (CUDA <-> CPU): keep this run's seeded stream
                pass


class CooperativePPO:
    """RoboDuet's cooperative learner: a loco PPO and an arm PPO, fully separate (storage, optimizer, lr).

    Each policy is `active` (stochastic actions, recorded and updated) or inactive (deterministic
    mean actions, nothing recorded, never updated). Stage 1: loco active, arm inactive (the runner
    then usually does not query the arm at all and holds the arm at its default joints).
    Stage 2: both active. Rollout order (as the original): `act_arm` first (its guidance actions
    become the loco pitch/roll commands), then build the loco obs and `act_loco`.
    """

    def __init__(self, loco: PPO, arm: PPO, *, loco_active: bool = True, arm_active: bool = False) -> None:
        """Hold the two learners and their activity flags."""
        self.loco = loco
        self.arm = arm
        self.loco_active = bool(loco_active)
        self.arm_active = bool(arm_active)

    def set_active(self, *, loco: bool | None = None, arm: bool | None = None) -> None:
        """Switch policies between active (trained) and inactive (deterministic, not trained)."""
        if loco is not None:
            self.loco_active = bool(loco)
        if arm is not None:
            self.arm_active = bool(arm)

    def init_storage(self, num_envs: int, num_steps: int) -> None:
        """Allocate both storages (the arm storage is allocated even while inactive)."""
        self.loco.init_storage(num_envs, num_steps)
        self.arm.init_storage(num_envs, num_steps)

    def _policies(self) -> list[tuple[str, PPO]]:
        """Active (name, learner) pairs."""
        out = []
        if self.loco_active:
            out.append(("loco", self.loco))
        if self.arm_active:
            out.append(("arm", self.arm))
        return out

    def act_arm(self, obs: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        """Arm actions [N, 8] (6 joint offsets + 2 tanh guidance); sampled+recorded only when active."""
        return self.arm.act(obs, critic_obs) if self.arm_active else self.arm.act_inference(obs)

    def act_loco(self, obs: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        """Leg actions [N, 12]; sampled+recorded only when active."""
        return self.loco.act(obs, critic_obs) if self.loco_active else self.loco.act_inference(obs)

    def process_env_step(self, loco_rewards: torch.Tensor, arm_rewards: torch.Tensor | None,
                         dones: torch.Tensor, timeouts: torch.Tensor | None = None) -> None:
        """Record the step for each active policy with its own reward stream."""
        if self.loco_active:
            self.loco.process_env_step(loco_rewards, dones, timeouts)
        if self.arm_active:
            if arm_rewards is None:
                raise ValueError("arm policy is active but arm_rewards is None")
            self.arm.process_env_step(arm_rewards, dones, timeouts)

    def compute_returns(self, loco_critic_obs: torch.Tensor, arm_critic_obs: torch.Tensor | None) -> None:
        """GAE for each active policy from its own bootstrap critic obs."""
        if self.loco_active:
            self.loco.compute_returns(loco_critic_obs)
        if self.arm_active:
            assert arm_critic_obs is not None
            self.arm.compute_returns(arm_critic_obs)

    def update(self) -> dict[str, float]:
        """Update each active policy; returns its stats prefixed 'loco/' and 'arm/'."""
        stats: dict[str, float] = {}
        for name, ppo in self._policies():
            stats.update({f"{name}/{k}": v for k, v in ppo.update().items()})
        return stats

    def train_mode(self) -> None:
        """Both actor-critics to training mode."""
        self.loco.train_mode()
        self.arm.train_mode()

    def eval_mode(self) -> None:
        """Both actor-critics to evaluation mode."""
        self.loco.eval_mode()
        self.arm.eval_mode()

    def state_dict(self) -> dict[str, Any]:
        """Both learners' states and the activity flags."""
        return {"loco": self.loco.state_dict(), "arm": self.arm.state_dict(),
                "loco_active": self.loco_active, "arm_active": self.arm_active}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore both learners and the activity flags."""
        self.loco.load_state_dict(state["loco"])
        self.arm.load_state_dict(state["arm"])
        self.loco_active = bool(state.get("loco_active", self.loco_active))
        self.arm_active = bool(state.get("arm_active", self.arm_active))
