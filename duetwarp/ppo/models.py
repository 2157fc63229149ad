"""Actor-critic networks: per-policy asymmetric ActorCritic and the two-head UnifiedActorCritic baseline.

Both are diagonal Gaussian policies with a state-independent learned log-std. Log-probabilities
and entropies are computed in closed form (no torch.distributions, so no argument validation and
no host syncs). Initialization defaults to PyTorch's default Linear init, as the original code;
`init="orthogonal"` gives orthogonal weights (gain sqrt(2) hidden, 0.01 actor output, 1 critic
output) and zero biases.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch
from torch import nn

from .normalizer import EmpiricalNormalizer

_LOG_2PI = math.log(2.0 * math.pi)

_ACTIVATIONS: dict[str, type[nn.Module]] = {
    "elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "selu": nn.SELU, "lrelu": nn.LeakyReLU,
    "gelu": nn.GELU, "silu": nn.SiLU,
}


def make_activation(name: str) -> nn.Module:
    """Activation module from its name (elu, relu, tanh, selu, lrelu, gelu, silu)."""
    try:
        return _ACTIVATIONS[name.lower()]()
    except KeyError as e:
        raise ValueError(f"unknown activation {name!r}; choose from {sorted(_ACTIVATIONS)}") from e


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int | None, activation: str) -> nn.Sequential:
    """MLP in_dim -> hidden... -> out_dim with the activation after every hidden layer (none at the output).

    With out_dim None the network ends with the last hidden layer's activation (a feature trunk).
    """
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), make_activation(activation)]
        d = h
    if out_dim is not None:
        layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def _init_orthogonal(seq: nn.Module, out_gain: float | None) -> None:
    """Orthogonal init of every Linear in seq (gain sqrt 2), last Linear with out_gain; zero biases."""
    linears = [m for m in seq.modules() if isinstance(m, nn.Linear)]
    for i, lin in enumerate(linears):
        gain = out_gain if (i == len(linears) - 1 and out_gain is not None) else math.sqrt(2.0)
        nn.init.orthogonal_(lin.weight, gain=gain)
        nn.init.zeros_(lin.bias)


class EvalOutput(NamedTuple):
    """Result of a training-time forward pass over stored transitions."""

    log_prob: torch.Tensor   # [B] (one head) or [B, H] (per head)
    entropy: torch.Tensor    # [B], summed over all action dims
    value: torch.Tensor      # [B] (one critic) or [B, K] (per reward stream)
    mean: torch.Tensor       # [B, A] action mean
    std: torch.Tensor        # [B, A] action std (expanded view)


class GaussianActorCriticBase(nn.Module):
    """Shared machinery: obs normalizers, learned log-std, sampling, log-prob/entropy per head.

    Subclasses set `head_sizes` (action dims per head, summing to num_actions), `num_values`
    and implement `actor_mean(obs_n)` -> [B, A] and `critic_values(critic_obs_n)` -> [B, K]
    on normalized inputs.
    """

    head_sizes: tuple[int, ...]
    num_values: int

    def __init__(self, num_actor_obs: int, num_critic_obs: int, num_actions: int, *,
                 init_std: float, normalize_obs: bool) -> None:
        """Create the log-std parameter and (optionally) the actor/critic observation normalizers."""
        super().__init__()
        self.num_actor_obs = int(num_actor_obs)
        self.num_critic_obs = int(num_critic_obs)
        self.num_actions = int(num_actions)
        self.log_std = nn.Parameter(torch.full((self.num_actions,), math.log(init_std)))
        self.normalize_obs = bool(normalize_obs)
        if self.normalize_obs:
            self.actor_obs_normalizer: nn.Module = EmpiricalNormalizer(self.num_actor_obs)
            self.critic_obs_normalizer: nn.Module = EmpiricalNormalizer(self.num_critic_obs)
        else:
            self.actor_obs_normalizer = nn.Identity()
            self.critic_obs_normalizer = nn.Identity()

    @property
    def num_heads(self) -> int:
        """Number of action heads (each gets its own PPO ratio)."""
        return len(self.head_sizes)

    @property
    def std(self) -> torch.Tensor:
        """Current action std [A] (state independent)."""
        return self.log_std.exp()

    @property
    def std_groups(self) -> tuple[tuple[str, int], ...]:
        """(stats name, action count) of consecutive action groups whose mean std the learner reports per update;
        here one group of all actions (subclasses split theirs)."""
        return (("std", self.num_actions),)

    def actor_mean(self, obs_n: torch.Tensor) -> torch.Tensor:
        """Action mean [B, A] from normalized actor observations."""
        raise NotImplementedError

    def critic_values(self, critic_obs_n: torch.Tensor) -> torch.Tensor:
        """Values [B, K] from normalized critic observations."""
        raise NotImplementedError

    def _mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean [B, A] from raw actor observations."""
        return self.actor_mean(self.actor_obs_normalizer(obs))

    def _head_log_prob(self, actions: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Gaussian log-prob summed within each head: [B, H]."""
        log_std = self.log_std
        per_dim = -0.5 * ((actions - mean) * torch.exp(-log_std)).square() - log_std - 0.5 * _LOG_2PI
        if self.num_heads == 1:
            return per_dim.sum(-1, keepdim=True)
        return torch.stack([p.sum(-1) for p in per_dim.split(self.head_sizes, dim=-1)], dim=-1)

    def _entropy(self, batch: int) -> torch.Tensor:
        """Entropy of the diagonal Gaussian summed over action dims, expanded to [B]."""
        ent = (0.5 + 0.5 * _LOG_2PI + self.log_std).sum()
        return ent.expand(batch)

    def _out_lp(self, lp: torch.Tensor) -> torch.Tensor:
        """Squeeze the head dim for single-head models ([B, 1] -> [B])."""
        return lp.squeeze(-1) if self.num_heads == 1 else lp

    def _out_v(self, v: torch.Tensor) -> torch.Tensor:
        """Squeeze the stream dim for single-critic models ([B, 1] -> [B])."""
        return v.squeeze(-1) if self.num_values == 1 else v

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions from raw actor obs [B, Da]: (actions [B, A], log_prob [B] or [B, H], mean [B, A],
        std [B, A])."""
        mean = self._mean(obs)
        std = self.std.expand_as(mean)
        actions = mean + std * torch.randn_like(mean)
        return actions, self._out_lp(self._head_log_prob(actions, mean)), mean, std

    def act_inference(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action (the mean, tanh-squashed where configured) from raw actor obs."""
        return self._mean(obs)

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Value estimate(s) from raw critic obs: [B] (one critic) or [B, K]."""
        return self._out_v(self.critic_values(self.critic_obs_normalizer(critic_obs)))

    def evaluate_full(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor,
                      actions: torch.Tensor) -> EvalOutput:
        """Log-prob, entropy, value, mean and std of stored actions under the current parameters."""
        mean = self._mean(actor_obs)
        std = self.std.expand_as(mean)
        lp = self._head_log_prob(actions, mean)
        value = self.critic_values(self.critic_obs_normalizer(critic_obs))
        return EvalOutput(self._out_lp(lp), self._entropy(mean.shape[0]), self._out_v(value), mean, std)

    def evaluate(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor,
                 actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log_prob, entropy, value) of stored actions under the current parameters."""
        out = self.evaluate_full(actor_obs, critic_obs, actions)
        return out.log_prob, out.entropy, out.value

    @torch.no_grad()
    def update_normalizers(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        """Merge raw observation samples into the normalizer statistics (no-op when disabled)."""
        if self.normalize_obs:
            self.actor_obs_normalizer.update(actor_obs)
            self.critic_obs_normalizer.update(critic_obs)


class ActorCritic(GaussianActorCriticBase):
    """Asymmetric actor-critic: MLP actor on policy obs -> Gaussian mean; MLP critic on privileged obs -> value.

    `tanh_last=k` squashes the mean of the last k action outputs with tanh before sampling (the arm
    policy's 2 guidance outputs, as the original `arm_ac.py`). `normalize_obs` (default False, as the
    original which used only fixed scales) enables running mean/std normalizers on both inputs.
    """

    def __init__(self, num_actor_obs: int, num_critic_obs: int, num_actions: int, *,
                 hidden: Sequence[int] = (512, 256, 128), critic_hidden: Sequence[int] | None = None,
                 activation: str = "elu", init_std: float = 1.0, tanh_last: int = 0,
                 normalize_obs: bool = False, init: str = "default", actor_features: nn.Module | None = None,
                 actor_feature_dim: int = 0) -> None:
        """Build the actor (hidden) and critic (critic_hidden, defaults to hidden) MLPs. actor_features (optional,
        parameter-free) maps raw actor obs [B, num_actor_obs] to actor_feature_dim extra actor inputs (e.g. the
        arm's forward-kinematics EE orientation); they are appended after the (normalized) observation."""
        super().__init__(num_actor_obs, num_critic_obs, num_actions, init_std=init_std,
                         normalize_obs=normalize_obs)
        if (actor_features is None) != (actor_feature_dim == 0):
            raise ValueError("actor_features and actor_feature_dim > 0 go together")
        self.actor_features = actor_features
        self.actor_feature_dim = int(actor_feature_dim)
        if not 0 <= tanh_last <= num_actions:
            raise ValueError(f"tanh_last={tanh_last} must be in [0, {num_actions}]")
        self.head_sizes = (self.num_actions,)
        self.num_values = 1
        self.tanh_last = int(tanh_last)
        critic_hidden = tuple(hidden) if critic_hidden is None else tuple(critic_hidden)
        self.actor = mlp(self.num_actor_obs + self.actor_feature_dim, tuple(hidden), self.num_actions, activation)
        self.critic = mlp(self.num_critic_obs, critic_hidden, 1, activation)
        if init == "orthogonal":
            _init_orthogonal(self.actor, 0.01)
            _init_orthogonal(self.critic, 1.0)
        elif init != "default":
            raise ValueError(f"init must be 'default' or 'orthogonal', got {init!r}")

    def _mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean [B, A] from raw actor observations (plus the actor features of the raw obs, if any)."""
        x = self.actor_obs_normalizer(obs)
        if self.actor_features is not None:
            x = torch.cat([x, self.actor_features(obs)], dim=-1)
        return self.actor_mean(x)

    def actor_mean(self, obs_n: torch.Tensor) -> torch.Tensor:
        """Action mean [B, A] from the actor input (normalized obs ++ features); the last tanh_last entries are
        tanh-squashed."""
        mean = self.actor(obs_n)
        k = self.tanh_last
        if k:
            mean = torch.cat([mean[..., :-k], torch.tanh(mean[..., -k:])], dim=-1)
        return mean

    @property
    def std_groups(self) -> tuple[tuple[str, int], ...]:
        """("std", the plain actions) and, with tanh_last, ("std_tanh", the squashed ones): the arm's joint and
        guidance noise apart."""
        if not self.tanh_last:
            return super().std_groups
        if self.tanh_last == self.num_actions:
            return (("std_tanh", self.num_actions),)
        return (("std", self.num_actions - self.tanh_last), ("std_tanh", self.tanh_last))

    def critic_values(self, critic_obs_n: torch.Tensor) -> torch.Tensor:
        """Value [B, 1]."""
        return self.critic(critic_obs_n)


class UnifiedActorCritic(GaussianActorCriticBase):
    """Unified baseline: one actor trunk with a leg head and an arm head, and one critic per reward stream.

    Actions are [leg (num_leg_actions) | arm (num_arm_actions)]; the arm head has no guidance
    outputs. `evaluate` returns log-probs per head [B, 2] and values per stream [B, 2]
    (stream 0 = leg/dog reward, stream 1 = arm reward). Hidden sizes default to the doubled
    (1024, 512, 256) of the paper's unified policy.
    """

    def __init__(self, num_actor_obs: int, num_critic_obs: int, *, num_leg_actions: int = 12,
                 num_arm_actions: int = 6, hidden: Sequence[int] = (1024, 512, 256),
                 critic_hidden: Sequence[int] | None = None, activation: str = "elu",
                 init_std: float = 1.0, normalize_obs: bool = False, init: str = "default") -> None:
        """Build the shared actor trunk, the two linear heads and the two critic MLPs."""
        super().__init__(num_actor_obs, num_critic_obs, num_leg_actions + num_arm_actions,
                         init_std=init_std, normalize_obs=normalize_obs)
        self.head_sizes = (int(num_leg_actions), int(num_arm_actions))
        self.num_values = 2
        hidden = tuple(hidden)
        critic_hidden = hidden if critic_hidden is None else tuple(critic_hidden)
        self.actor_trunk = mlp(self.num_actor_obs, hidden, None, activation)
        self.leg_head = nn.Linear(hidden[-1], num_leg_actions)
        self.arm_head = nn.Linear(hidden[-1], num_arm_actions)
        self.leg_critic = mlp(self.num_critic_obs, critic_hidden, 1, activation)
        self.arm_critic = mlp(self.num_critic_obs, critic_hidden, 1, activation)
        if init == "orthogonal":
            _init_orthogonal(self.actor_trunk, None)
            for head in (self.leg_head, self.arm_head):
                nn.init.orthogonal_(head.weight, gain=0.01)
                nn.init.zeros_(head.bias)
            _init_orthogonal(self.leg_critic, 1.0)
            _init_orthogonal(self.arm_critic, 1.0)
        elif init != "default":
            raise ValueError(f"init must be 'default' or 'orthogonal', got {init!r}")

    @property
    def std_groups(self) -> tuple[tuple[str, int], ...]:
        """("std_leg", the leg head's actions), ("std_arm", the arm head's)."""
        return (("std_leg", self.head_sizes[0]), ("std_arm", self.head_sizes[1]))

    def actor_mean(self, obs_n: torch.Tensor) -> torch.Tensor:
        """Action mean [B, 12 + 6] = [leg head | arm head]."""
        feat = self.actor_trunk(obs_n)
        return torch.cat([self.leg_head(feat), self.arm_head(feat)], dim=-1)

    def critic_values(self, critic_obs_n: torch.Tensor) -> torch.Tensor:
        """Values [B, 2] = [leg-stream critic, arm-stream critic]."""
        return torch.cat([self.leg_critic(critic_obs_n), self.arm_critic(critic_obs_n)], dim=-1)
