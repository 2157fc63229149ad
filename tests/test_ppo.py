"""Tests for duetwarp.ppo: GAE, normalizer, adaptive lr, learning, resume exactness, DDP, unified model."""

from __future__ import annotations

import copy
import os
import tempfile

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from duetwarp.ppo import (PPO, ActorCritic, CooperativePPO, EmpiricalNormalizer, RolloutStorage,
                          UnifiedActorCritic, adaptive_lr, gaussian_kl, gaussian_kl_per_sample,
                          mix_advantages)
from duetwarp.ppo.distributed import free_port, shutdown

torch.set_num_threads(1)  # tiny nets: threading only adds overhead


# --------------------------------------------------------------------------- helpers
def gae_reference(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, timeouts: np.ndarray,
                  last_values: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy GAE with time-out bootstrapping r += gamma * V(s_t); arrays [T, N]."""
    T, N = rewards.shape
    r = rewards + gamma * values * timeouts
    adv = np.zeros((T, N))
    for n in range(N):
        running = 0.0
        for t in reversed(range(T)):
            nv = last_values[n] if t == T - 1 else values[t + 1, n]
            nd = 1.0 - dones[t, n]
            delta = r[t, n] + gamma * nv * nd - values[t, n]
            running = delta + gamma * lam * nd * running
            adv[t, n] = running
    return adv, adv + values


class PointMass:
    """1-D point mass that must reach a random target: pos += 0.1*clip(a), reward = -|target - pos|."""

    def __init__(self, num_envs: int, episode_len: int = 20, seed: int = 0) -> None:
        """Allocate state and reset all envs."""
        self.n = num_envs
        self.episode_len = episode_len
        self.g = torch.Generator().manual_seed(seed)
        self.pos = torch.zeros(num_envs)
        self.target = torch.zeros(num_envs)
        self.t = torch.zeros(num_envs, dtype=torch.long)
        self._reset(torch.ones(num_envs, dtype=torch.bool))

    def _reset(self, mask: torch.Tensor) -> None:
        """Resample position and target of the masked envs."""
        k = int(mask.sum())
        self.pos[mask] = torch.rand(k, generator=self.g) * 2 - 1
        self.target[mask] = torch.rand(k, generator=self.g) * 2 - 1
        self.t[mask] = 0

    def obs(self) -> torch.Tensor:
        """Observation [N, 2] = (pos, target - pos)."""
        return torch.stack([self.pos, self.target - self.pos], dim=-1)

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Advance one step; returns obs, reward, done, timeout."""
        self.pos = self.pos + 0.1 * actions[:, 0].clamp(-1, 1)
        reward = -(self.target - self.pos).abs()
        self.t += 1
        terminal = self.pos.abs() > 2.0
        timeout = (self.t >= self.episode_len) & ~terminal
        done = terminal | timeout
        self._reset(done)
        return self.obs(), reward, done, timeout


def rollout(ppo: PPO, env: PointMass, num_steps: int) -> float:
    """Fill ppo's storage with num_steps transitions; returns the mean reward."""
    obs = env.obs()
    total = 0.0
    for _ in range(num_steps):
        a = ppo.act(obs, obs)
        obs, r, d, to = env.step(a)
        ppo.process_env_step(r, d, to)
        total += float(r.mean())
    ppo.compute_returns(obs)
    return total / num_steps


def fill_random(ppo: PPO, num_envs: int, num_steps: int, gen: torch.Generator) -> None:
    """Fill ppo's storage with random obs/rewards (actions sampled by the policy)."""
    ac = ppo.actor_critic
    K = ac.num_values
    for _ in range(num_steps):
        obs = torch.randn(num_envs, ac.num_actor_obs, generator=gen)
        cobs = torch.randn(num_envs, ac.num_critic_obs, generator=gen)
        ppo.act(obs, cobs)
        shape = (num_envs,) if K == 1 else (num_envs, K)
        r = torch.randn(*shape, generator=gen)
        d = torch.rand(num_envs, generator=gen) < 0.1
        to = d & (torch.rand(num_envs, generator=gen) < 0.5)
        ppo.process_env_step(r, d, to)
    ppo.compute_returns(torch.randn(num_envs, ac.num_critic_obs, generator=gen))


# --------------------------------------------------------------------------- GAE
def test_gae_matches_numpy_reference_with_dones_and_timeouts() -> None:
    """GAE/returns equal a numpy loop, including terminations and bootstrapped time-outs."""
    T, N, gamma, lam = 7, 5, 0.99, 0.95
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(T, N))
    values = rng.normal(size=(T, N))
    dones = (rng.random((T, N)) < 0.3).astype(np.float64)
    dones[2, 1] = 1.0
    dones[5, 3] = 1.0
    timeouts = dones * (rng.random((T, N)) < 0.5)
    timeouts[2, 1] = 1.0   # a guaranteed time-out
    timeouts[5, 3] = 0.0   # a guaranteed termination
    last_values = rng.normal(size=N)

    st = RolloutStorage(N, T, 3, 4, 2, "cpu", gamma=gamma, lam=lam)
    for t in range(T):
        f = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
        st.add(torch.zeros(N, 3), torch.zeros(N, 4), torch.zeros(N, 2), f(rewards[t]),
               f(dones[t]).bool(), f(values[t]), torch.zeros(N), torch.zeros(N, 2), torch.ones(N, 2),
               f(timeouts[t]).bool())
    st.compute_returns(torch.tensor(last_values, dtype=torch.float32))
    adv_ref, ret_ref = gae_reference(rewards, values, dones, timeouts, last_values, gamma, lam)
    np.testing.assert_allclose(st.advantages[..., 0].numpy(), adv_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(st.returns[..., 0].numpy(), ret_ref, rtol=1e-5, atol=1e-5)
    # time-out bootstrap really entered the stored reward
    assert st.rewards[2, 1, 0].item() == pytest.approx(rewards[2, 1] + gamma * values[2, 1], abs=1e-5)
    assert st.rewards[5, 3, 0].item() == pytest.approx(rewards[5, 3], abs=1e-6)


def test_minibatch_generator_is_reproducible_and_covers_batch() -> None:
    """Same generator seed gives the same minibatches; each epoch is a permutation of the batch."""
    T, N = 4, 6
    st = RolloutStorage(N, T, 1, 1, 1, "cpu")
    for t in range(T):
        ids = torch.arange(N, dtype=torch.float32) + N * t
        st.add(ids[:, None], ids[:, None], ids[:, None], ids, torch.zeros(N), ids, ids, ids[:, None],
               ids[:, None])
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    a = [mb.actor_obs[:, 0] for mb in st.mini_batch_generator(3, 2, g1)]
    b = [mb.actor_obs[:, 0] for mb in st.mini_batch_generator(3, 2, g2)]
    assert len(a) == 6 and all(torch.equal(x, y) for x, y in zip(a, b))
    for epoch in range(2):
        ids = torch.cat(a[3 * epoch:3 * epoch + 3]).sort().values
        assert torch.equal(ids, torch.arange(T * N, dtype=torch.float32))
    assert not torch.equal(torch.cat(a[:3]), torch.arange(T * N, dtype=torch.float32))


def test_storage_copies_obs_at_act_time() -> None:
    """Obs tensors overwritten in place by the env after act do not corrupt the stored transition."""
    torch.manual_seed(0)
    ppo = PPO(ActorCritic(3, 3, 1, hidden=(8,)))
    ppo.init_storage(4, 2)
    obs = torch.randn(4, 3)
    ref = obs.clone()
    ppo.act(obs, obs)
    obs.fill_(99.0)  # an env reusing its output buffer
    ppo.process_env_step(torch.zeros(4), torch.zeros(4, dtype=torch.bool))
    assert torch.equal(ppo.storage.actor_obs[0], ref) and torch.equal(ppo.storage.critic_obs[0], ref)
    with pytest.raises(RuntimeError):
        ppo.process_env_step(torch.zeros(4), torch.zeros(4, dtype=torch.bool))


# --------------------------------------------------------------------------- normalizer
def test_normalizer_matches_numpy_mean_var() -> None:
    """Chunked parallel updates give numpy's mean/var; normalize, clip and state_dict round trip."""
    rng = np.random.default_rng(1)
    norm = EmpiricalNormalizer(3, eps=0.0, clip=1e9)
    chunks = [rng.normal(loc=[1.0, -2.0, 5.0], scale=[0.5, 3.0, 0.01], size=(n, 3)) for n in (1, 7, 200, 33)]
    for c in chunks:
        norm.update(torch.tensor(c, dtype=torch.float32))
    allx = np.concatenate(chunks).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-4, atol=1e-9)
    assert norm.count.item() == allx.shape[0]
    x = torch.tensor(allx[:5], dtype=torch.float32)
    ref = (allx[:5] - allx.mean(0)) / allx.std(0)
    np.testing.assert_allclose(norm(x).numpy(), ref, rtol=1e-3, atol=1e-3)
    # clip and state_dict round trip
    norm2 = EmpiricalNormalizer(3, clip=2.0)
    norm2.load_state_dict(norm.state_dict())
    assert torch.equal(norm2.mean, norm.mean)
    assert norm2(torch.full((1, 3), 1e6)).max().item() == 2.0


# --------------------------------------------------------------------------- adaptive lr
def test_adaptive_lr_rule() -> None:
    """The KL rule divides/multiplies by 1.5 at the 2x/0.5x thresholds and respects the bounds."""
    d = 0.01
    cases = [  # (lr, kl, expected)
        (1e-3, 0.03, 1e-3 / 1.5), (1e-3, 0.021, 1e-3 / 1.5), (1e-3, 0.02, 1e-3),
        (1e-3, 0.01, 1e-3), (1e-3, 0.005, 1e-3), (1e-3, 0.004, 1.5e-3), (1e-3, 0.0, 1e-3),
        (1.2e-5, 1.0, 1e-5), (8e-3, 1e-4, 1e-2), (1e-2, 1e-4, 1e-2), (1e-5, 1.0, 1e-5),
    ]
    for lr, kl, exp in cases:
        out = adaptive_lr(torch.tensor(lr), torch.tensor(kl), d, 1e-5, 1e-2)
        assert out.item() == pytest.approx(exp, rel=1e-5), (lr, kl)


def test_gaussian_kl_closed_form() -> None:
    """Closed-form diagonal Gaussian KL equals torch.distributions."""
    torch.manual_seed(0)
    mu0, mu1 = torch.randn(4, 3), torch.randn(4, 3)
    s0, s1 = torch.rand(4, 3) + 0.5, torch.rand(4, 3) + 0.5
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mu0, s0),
                                            torch.distributions.Normal(mu1, s1)).sum(-1).mean()
    assert gaussian_kl(mu0, s0, mu1, s1).item() == pytest.approx(ref.item(), rel=1e-5)
    per = torch.distributions.kl_divergence(torch.distributions.Normal(mu0, s0),
                                            torch.distributions.Normal(mu1, s1)).sum(-1)
    torch.testing.assert_close(gaussian_kl_per_sample(mu0, s0, mu1, s1), per, rtol=1e-5, atol=1e-6)


def test_update_divides_lr_when_kl_large() -> None:
    """A policy far from the rollout policy makes every minibatch divide the lr by 1.5."""
    torch.manual_seed(0)
    ac = ActorCritic(4, 5, 2, hidden=(16,), init_std=0.3)
    ppo = PPO(ac, lr=5e-4, epochs=2, mini_batches=2)
    ppo.init_storage(32, 4)
    fill_random(ppo, 32, 4, torch.Generator().manual_seed(1))
    with torch.no_grad():  # move the policy far from the rollout policy: KL >> 0.02 on every minibatch
        ac.actor[-1].bias.add_(5.0)
    stats = ppo.update()
    # 4 steps; the first one never adapts (it is the rollout policy's step, see PPO.update)
    assert stats["lr"] == pytest.approx(5e-4 / 1.5 ** 3, rel=1e-5)
    assert stats["kl"] > 0.02


def test_first_step_kl_noise_does_not_raise_lr() -> None:
    """Float noise in the first step's KL (rollout by other kernels / TF32) leaves the update bit-identical.

    The original's rule multiplies the lr by 1.5 for any 0 < kl < desired/2, so a 1e-6 KL on the first step
    (where the policy is the rollout policy) used to raise the lr; the update now skips the rule there."""
    a, b = _twin_learners()
    with torch.no_grad():
        b.storage.mean.add_(1e-3)  # KL ~1e-6, the size TF32 gave; only the KL sees `mean` (surrogate: log-probs)
    stats_a, stats_b = a.update(), b.update()
    assert stats_b["kl"] != stats_a["kl"]  # the noise reached the KL ...
    assert stats_b["lr"] == stats_a["lr"]  # ... but not the lr schedule
    for pa, pb in zip(a.actor_critic.parameters(), b.actor_critic.parameters()):
        assert torch.equal(pa, pb)


# --------------------------------------------------------------------------- models
def test_actor_critic_shapes_logprob_and_tanh() -> None:
    """ActorCritic shapes, tanh on the last outputs, log-prob/entropy against torch.distributions."""
    torch.manual_seed(0)
    ac = ActorCritic(10, 14, 8, hidden=(32, 16), init_std=0.5, tanh_last=2)
    obs, cobs = torch.randn(6, 10) * 50, torch.randn(6, 14)
    a, lp, mean, std = ac.act(obs)
    assert a.shape == (6, 8) and lp.shape == (6,) and mean.shape == (6, 8) and std.shape == (6, 8)
    assert mean[:, -2:].abs().max() <= 1.0 and mean[:, :-2].abs().max() > 1.0
    ref = torch.distributions.Normal(mean, std).log_prob(a).sum(-1)
    torch.testing.assert_close(lp, ref)
    lp2, ent, v = ac.evaluate(obs, cobs, a)
    torch.testing.assert_close(lp2, ref)
    torch.testing.assert_close(ent, torch.distributions.Normal(mean, std).entropy().sum(-1))
    assert v.shape == (6,)
    torch.testing.assert_close(ac.act_inference(obs), mean)


def test_unified_model_shapes_and_update() -> None:
    """UnifiedActorCritic shapes, per-head log-probs, advantage mixing, and an update touching all parts."""
    torch.manual_seed(0)
    ac = UnifiedActorCritic(20, 24, hidden=(64, 32, 16))
    assert ac.num_actions == 18 and ac.num_heads == 2 and ac.num_values == 2
    obs, cobs = torch.randn(5, 20), torch.randn(5, 24)
    a, lp, mean, std = ac.act(obs)
    assert a.shape == (5, 18) and lp.shape == (5, 2)
    per_dim = torch.distributions.Normal(mean, std).log_prob(a)
    torch.testing.assert_close(lp, torch.stack([per_dim[:, :12].sum(-1), per_dim[:, 12:].sum(-1)], -1))
    assert ac.value(cobs).shape == (5, 2)
    # default-size model has the paper's doubled trunk
    big = UnifiedActorCritic(63, 72)
    assert [m.out_features for m in big.actor_trunk if isinstance(m, torch.nn.Linear)] == [1024, 512, 256]
    # mixing math
    adv = torch.tensor([[1.0, 10.0], [-2.0, 4.0]])
    torch.testing.assert_close(mix_advantages(adv, 0.5), torch.tensor([[6.0, 10.5], [0.0, 3.0]]))
    # update with two reward streams and beta after the switch
    ppo = PPO(ac, beta=0.5, epochs=2, mini_batches=2)
    ppo.init_storage(16, 6)
    before = {k: v.clone() for k, v in ac.state_dict().items()}
    fill_random(ppo, 16, 6, torch.Generator().manual_seed(2))
    stats = ppo.update()
    assert set(stats) == {"surrogate", "value", "entropy", "kl", "lr", "std_leg", "std_arm"}
    assert all(np.isfinite(v) for v in stats.values())
    after = ac.state_dict()
    std = np.exp(after["log_std"].numpy().astype(np.float64))  # the updated std, per head
    assert stats["std_leg"] == pytest.approx(std[:12].mean(), rel=1e-6)
    assert stats["std_arm"] == pytest.approx(std[12:].mean(), rel=1e-6)
    for name in ("leg_head.weight", "arm_head.weight", "leg_critic.0.weight", "arm_critic.0.weight",
                 "actor_trunk.0.weight", "log_std"):
        assert not torch.equal(before[name], after[name]), name


# --------------------------------------------------------------------------- learning
def test_ppo_learns_point_mass_reaching() -> None:
    """PPO clearly improves the mean reward of the point-mass reaching task within 30 iterations."""
    torch.manual_seed(0)
    env = PointMass(64, seed=0)
    ac = ActorCritic(2, 2, 1, hidden=(32, 32), init_std=1.0)
    ppo = PPO(ac, lr=1e-3, seed=0)
    ppo.init_storage(64, 24)
    rewards = []
    for _ in range(30):
        rewards.append(rollout(ppo, env, 24))
        ppo.update()
    first, last = np.mean(rewards[:3]), np.mean(rewards[-5:])
    # random policy ~ -0.7; a good controller reaches the target in a few steps (~ -0.15)
    assert last > first + 0.3, (first, last)
    assert last > -0.3, rewards


# --------------------------------------------------------------------------- resume exactness
def _make_ppo(seed: int) -> PPO:
    """Small PPO with normalizers for the resume test."""
    torch.manual_seed(seed)
    ac = ActorCritic(2, 2, 1, hidden=(16, 16), normalize_obs=True)
    ppo = PPO(ac, lr=1e-3, seed=seed)
    ppo.init_storage(32, 16)
    return ppo


def test_state_dict_round_trip_gives_identical_next_update() -> None:
    """A fresh learner loaded from a checkpoint reproduces the next update bit for bit."""
    ppo = _make_ppo(0)
    env = PointMass(32, seed=0)
    for _ in range(2):
        rollout(ppo, env, 16)
        ppo.update()
    saved = copy.deepcopy(ppo.state_dict())
    env_state = (env.pos.clone(), env.target.clone(), env.t.clone(), env.g.get_state())

    torch.manual_seed(123)
    rollout(ppo, env, 16)
    stats_a = ppo.update()
    params_a = torch.cat([p.detach().reshape(-1) for p in ppo.actor_critic.parameters()])

    ppo2 = _make_ppo(7)  # different init, different RNG seed: everything must come from the checkpoint
    ppo2.load_state_dict(saved)
    env.pos, env.target, env.t = (x.clone() for x in env_state[:3])
    env.g.set_state(env_state[3])
    torch.manual_seed(123)
    rollout(ppo2, env, 16)
    stats_b = ppo2.update()
    params_b = torch.cat([p.detach().reshape(-1) for p in ppo2.actor_critic.parameters()])
    assert stats_a == stats_b
    assert torch.equal(params_a, params_b)
    assert ppo2.actor_critic.actor_obs_normalizer.count.item() == 3 * 32 * 16


def test_checkpoint_from_another_adam_mode_resumes_with_this_learners_flags() -> None:
    """A checkpoint written by a graphed (capturable) CUDA learner loads into an eager CPU learner keeping the
    CPU flags and host step counters, and the next update gives the same result as from an eager checkpoint."""
    ppo = _make_ppo(0)
    env = PointMass(32, seed=0)
    rollout(ppo, env, 16)
    ppo.update()
    saved = copy.deepcopy(ppo.state_dict())
    foreign = copy.deepcopy(saved)
    for g in foreign["optimizer"]["param_groups"]:
        g["capturable"], g["fused"] = True, True
    results = []
    for st in (saved, foreign):
        p2 = _make_ppo(3)
        p2.load_state_dict(st)
        group = p2.optimizer.param_groups[0]
        assert group["capturable"] is False and not group["fused"]
        assert all(s["step"].device.type == "cpu" for s in p2.optimizer.state.values())
        e = PointMass(32, seed=1)
        torch.manual_seed(5)
        rollout(p2, e, 16)
        results.append((p2.update(), torch.cat([p.detach().reshape(-1) for p in p2.actor_critic.parameters()])))
    assert results[0][0] == results[1][0] and torch.equal(results[0][1], results[1][1])


# --------------------------------------------------------------------------- cooperative wrapper
def test_cooperative_stage1_updates_only_loco() -> None:
    """Stage 1 trains only the loco learner; activating the arm trains both."""
    torch.manual_seed(0)
    loco = PPO(ActorCritic(6, 7, 12, hidden=(16,)), epochs=1, mini_batches=2)
    arm = PPO(ActorCritic(5, 6, 8, hidden=(16,), init_std=0.1, tanh_last=2), epochs=1, mini_batches=2)
    coop = CooperativePPO(loco, arm, loco_active=True, arm_active=False)
    coop.init_storage(8, 4)
    g = torch.Generator().manual_seed(0)

    def run_iter() -> dict:
        """One rollout+update of the cooperative learner on random data."""
        for _ in range(4):
            aa = coop.act_arm(torch.randn(8, 5, generator=g), torch.randn(8, 6, generator=g))
            la = coop.act_loco(torch.randn(8, 6, generator=g), torch.randn(8, 7, generator=g))
            assert aa.shape == (8, 8) and la.shape == (8, 12)
            coop.process_env_step(torch.randn(8, generator=g), torch.randn(8, generator=g),
                                  torch.zeros(8, dtype=torch.bool))
        coop.compute_returns(torch.randn(8, 7, generator=g), torch.randn(8, 6, generator=g))
        return coop.update()

    arm0 = copy.deepcopy(arm.actor_critic.state_dict())
    loco0 = copy.deepcopy(loco.actor_critic.state_dict())
    stats = run_iter()
    assert set(stats) == {f"loco/{k}" for k in ("surrogate", "value", "entropy", "kl", "lr", "std")}
    assert all(torch.equal(arm0[k], v) for k, v in arm.actor_critic.state_dict().items())
    assert not torch.equal(loco0["actor.0.weight"], loco.actor_critic.state_dict()["actor.0.weight"])
    coop.set_active(arm=True)
    with torch.no_grad():  # distinct joint and guidance noise, so the two std groups must come apart
        arm.actor_critic.log_std[:6] = torch.linspace(-1.2, -0.7, 6)
    stats = run_iter()
    assert "arm/kl" in stats and "loco/kl" in stats
    arm_std = np.exp(arm.actor_critic.log_std.detach().numpy().astype(np.float64))
    assert stats["arm/std"] == pytest.approx(arm_std[:6].mean(), rel=1e-6)  # the 6 joint actions
    assert stats["arm/std_tanh"] == pytest.approx(arm_std[6:].mean(), rel=1e-6)  # the 2 tanh guidance actions
    loco_std = np.exp(loco.actor_critic.log_std.detach().numpy().astype(np.float64))
    assert stats["loco/std"] == pytest.approx(loco_std.mean(), rel=1e-6)
    assert not torch.equal(arm0["actor.0.weight"], arm.actor_critic.state_dict()["actor.0.weight"])


def test_arm_entropy_coef_reaches_only_the_arm_learner() -> None:
    """--arm-entropy-coef sets the arm learner's entropy bonus (the loco one keeps --entropy-coef); with zero
    rewards and a zero-initialised critic the advantages vanish, so the bonus alone moves the arm's log-std: up
    under a positive coefficient (by Adam's step, whatever its size), not at all at coefficient 0."""
    from duetwarp.config import TrainConfig
    from duetwarp.learning.policy_io import build_policies

    def arm_log_std_step(arm_coef: float | None) -> tuple[CooperativePPO, torch.Tensor]:
        """(learner, change of the arm log-std) after one arm update on zero rewards."""
        torch.manual_seed(0)
        cfg = TrainConfig.from_settings(variant="roboduet", num_envs=8, device="cpu", entropy_coef=0.01,
                          arm_entropy_coef=arm_coef, cuda_graphs=False)
        cfg.validate()
        coop = build_policies("roboduet", torch.device("cpu"), cfg)
        arm = coop.arm
        with torch.no_grad():  # V = 0 everywhere: with zero rewards every advantage and return is 0
            for p_ in arm.actor_critic.critic.parameters():
                p_.zero_()
        arm.init_storage(8, 4)
        g = torch.Generator().manual_seed(1)
        ac = arm.actor_critic
        for _ in range(4):
            arm.act(torch.randn(8, ac.num_actor_obs, generator=g), torch.randn(8, ac.num_critic_obs, generator=g))
            arm.process_env_step(torch.zeros(8), torch.zeros(8, dtype=torch.bool), torch.zeros(8, dtype=torch.bool))
        arm.compute_returns(torch.randn(8, ac.num_critic_obs, generator=g))
        before = ac.log_std.detach().clone()
        arm.update()
        return coop, ac.log_std.detach() - before

    shared, d_shared = arm_log_std_step(None)
    off, d_off = arm_log_std_step(0.0)
    big, d_big = arm_log_std_step(0.5)
    assert shared.arm.entropy_coef == pytest.approx(0.01) and shared.loco.entropy_coef == pytest.approx(0.01)
    assert off.arm.entropy_coef == 0.0 and off.loco.entropy_coef == pytest.approx(0.01)
    assert big.arm.entropy_coef == 0.5 and big.loco.entropy_coef == pytest.approx(0.01)
    assert torch.count_nonzero(d_off) == 0  # no advantage and no bonus: the std does not move
    assert bool((d_shared > 0).all()) and bool((d_big > 0).all())  # the bonus alone widens it


def test_arm_entropy_coef_is_checked() -> None:
    """A negative coefficient, or one given for the unified variant (one learner), is one clear error."""
    from duetwarp.config import TrainConfig

    with pytest.raises(ValueError, match="--arm-entropy-coef must be >= 0"):
        TrainConfig.from_settings(variant="roboduet", arm_entropy_coef=-0.1).validate()
    with pytest.raises(ValueError, match="cooperative variants"):
        TrainConfig.from_settings(variant="unified", arm_entropy_coef=0.0).validate()


# --------------------------------------------------------------------------- distributed (gloo)


def _ddp_worker(rank: int, world: int, out_dir: str) -> None:
    """One rank: different init seed and data; after one update saves its parameters. The ranks meet through a
    file store in out_dir (no port picked in advance, which another process could take first)."""
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{os.path.join(out_dir, 'rendezvous')}", rank=rank,
                            world_size=world)
    try:
        torch.manual_seed(100 + rank)
        ac = ActorCritic(4, 5, 2, hidden=(16, 16), normalize_obs=True)
        ppo = PPO(ac, epochs=2, mini_batches=2, seed=rank)
        init = torch.cat([p.detach().reshape(-1) for p in ac.parameters()]).clone()
        ppo.init_storage(16, 4)
        fill_random(ppo, 16, 4, torch.Generator().manual_seed(rank))
        stats = ppo.update()
        final = torch.cat([p.detach().reshape(-1) for p in ac.parameters()])
        # the lr decision uses the rank-averaged KL: 0.001 (up) and 0.05 (down) average to 0.0255 (down)
        ppo.lr = 1e-3
        ppo.adapt_lr(torch.tensor(0.001 if rank == 0 else 0.05))
        torch.save({"init": init, "final": final, "lr": stats["lr"], "lr_shared": ppo.lr,
                    "norm_mean": ac.actor_obs_normalizer.mean.clone()},
                   os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        shutdown()


def test_two_rank_gloo_update_keeps_parameters_identical() -> None:
    """Two gloo ranks with different init and data hold identical parameters after an update."""
    world = 2
    with tempfile.TemporaryDirectory() as d:
        mp.spawn(_ddp_worker, args=(world, d), nprocs=world, join=True)
        r0, r1 = (torch.load(os.path.join(d, f"rank{r}.pt")) for r in range(world))
    assert torch.equal(r0["init"], r1["init"])          # broadcast from rank 0
    assert not torch.equal(r0["init"], r0["final"])     # the update did something
    assert torch.equal(r0["final"], r1["final"])        # averaged grads + shared lr decision
    assert r0["lr"] == r1["lr"]
    assert r0["lr_shared"] == r1["lr_shared"] == pytest.approx(1e-3 / 1.5)
    assert torch.equal(r0["norm_mean"], r1["norm_mean"])  # normalizer merged over ranks


def _shutdown_order_worker(rank: int, world: int, port: int, out_dir: str) -> None:
    """One rank: times its destroy_process_group (slowed on ranks > 0) inside shutdown() and saves the times."""
    import time

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    real_destroy = dist.destroy_process_group
    times = {}

    def timed_destroy(*args, **kwargs) -> None:
        """Record entry and exit [s, CLOCK_MONOTONIC, shared by the host's processes]; ranks > 0 are slow."""
        times["enter"] = time.monotonic()
        if rank > 0:
            time.sleep(0.5)
        real_destroy(*args, **kwargs)
        times["exit"] = time.monotonic()

    dist.destroy_process_group = timed_destroy
    try:
        shutdown()
    finally:
        dist.destroy_process_group = real_destroy
    assert not dist.is_initialized()
    torch.save(times, os.path.join(out_dir, f"rank{rank}.pt"))


def test_shutdown_destroys_rank_zero_last() -> None:
    """shutdown(): rank 0 (the store's host) starts tearing down only after every other rank has finished."""
    world = 3
    with tempfile.TemporaryDirectory() as d:
        mp.spawn(_shutdown_order_worker, args=(world, free_port(), d), nprocs=world, join=True)
        t = [torch.load(os.path.join(d, f"rank{r}.pt")) for r in range(world)]
    for r in range(1, world):
        assert t[r]["exit"] - t[r]["enter"] >= 0.5          # the slowed teardown ran
        assert t[0]["enter"] >= t[r]["exit"]                 # rank 0 waited for it


# --------------------------------------------------------------------------- graph-path logic (runs eagerly on CPU)
def _copy_storage(src: PPO, dst: PPO) -> None:
    """Make dst's (full) rollout storage an exact copy of src's."""
    for name in ("actor_obs", "critic_obs", "actions", "mean", "std", "log_probs", "values", "rewards",
                 "returns", "advantages", "dones"):
        getattr(dst.storage, name).copy_(getattr(src.storage, name))
    dst.storage.step = src.storage.step


def _twin_learners() -> tuple[PPO, PPO]:
    """Two identical small learners whose storages hold the same full random rollout."""
    torch.manual_seed(0)
    a = PPO(ActorCritic(5, 7, 3, hidden=(16, 16)), seed=3)
    b = copy.deepcopy(a)
    for p in (a, b):
        p.init_storage(16, 8)
    fill_random(a, 16, 8, torch.Generator().manual_seed(5))
    _copy_storage(a, b)
    return a, b


def test_index_buffer_update_body_equals_eager_update() -> None:
    """The sequence the CUDA graph captures (index buffer + in-body gathers) is the eager update, bit for bit."""
    a, b = _twin_learners()
    stats_a = a.update()
    params = [p for p in b.actor_critic.parameters() if p.requires_grad]
    b.update_graph.fill_perm(b.storage.batch_size)
    sums = b.update_graph.body(b.storage, params)
    n = b.epochs * b.mini_batches
    for key, val in zip(("surrogate", "value", "entropy", "kl"), sums):
        assert float(val) / n == pytest.approx(stats_a[key], rel=1e-6, abs=1e-9)
    for pa, pb in zip(a.actor_critic.parameters(), b.actor_critic.parameters()):
        assert torch.equal(pa, pb)
    assert a.lr == b.lr


def test_snapshot_restore_undoes_warm_up_steps() -> None:
    """Warm-up steps before a capture leave no trace: parameters, Adam moments/step and lr are restored."""
    torch.manual_seed(0)
    ppo = PPO(ActorCritic(5, 7, 3, hidden=(16, 16)), seed=3)
    ppo.init_storage(16, 8)
    gen = torch.Generator().manual_seed(5)
    fill_random(ppo, 16, 8, gen)
    ppo.update()  # Adam state exists now
    params = [p for p in ppo.actor_critic.parameters() if p.requires_grad]
    before = [p.detach().clone() for p in params]
    adam_before = [{k: v.clone() for k, v in ppo.optimizer.state[p].items()} for p in params]
    lr_before = ppo.lr
    fill_random(ppo, 16, 8, gen)
    saved = ppo.update_graph.snapshot(params)
    mb = next(ppo.storage.mini_batch_generator(ppo.mini_batches, 1, ppo.generator))
    for _ in range(3):
        ppo._mb_step(mb, params, False)
    assert any(not torch.equal(p, q) for p, q in zip(params, before))
    ppo.update_graph.restore(params, saved)
    for p, q in zip(params, before):
        assert torch.equal(p, q)
    for p, st in zip(params, adam_before):
        for k, v in st.items():
            assert torch.equal(ppo.optimizer.state[p][k], v), k
    assert ppo.lr == lr_before


def test_restore_before_first_update_matches_a_fresh_learner() -> None:
    """Undoing warm-up on a learner with no Adam state yet (the first capture) leaves it equal to a fresh one."""
    ppo, fresh = _twin_learners()
    params = [p for p in ppo.actor_critic.parameters() if p.requires_grad]
    saved = ppo.update_graph.snapshot(params)
    mb = next(ppo.storage.mini_batch_generator(ppo.mini_batches, 1, torch.Generator().manual_seed(9)))
    for _ in range(2):
        ppo._mb_step(mb, params, False)
    ppo.update_graph.restore(params, saved)
    ppo.update()
    fresh.update()
    for pa, pb in zip(ppo.actor_critic.parameters(), fresh.actor_critic.parameters()):
        assert torch.equal(pa, pb)


def test_failed_graph_capture_is_one_clear_error_and_restores_the_collector(monkeypatch) -> None:
    """A capture that fails inside `graphs.capturing` surfaces as GraphCaptureError naming the way out, the garbage
    collector is paused during the capture and enabled again afterwards (checked without a GPU)."""
    import contextlib
    import gc

    from duetwarp.ppo import GraphCaptureError
    from duetwarp.ppo.graphs import capturing as _capturing

    seen = {}

    @contextlib.contextmanager
    def fake_graph(graph):
        seen["gc_during"] = gc.isenabled()
        yield
        raise RuntimeError("CUDA error: operation failed due to a previous error during capture\nmore lines")

    monkeypatch.setattr(torch.cuda, "graph", fake_graph)
    monkeypatch.setattr(torch.cuda, "synchronize", lambda: None)
    assert gc.isenabled()
    with pytest.raises(GraphCaptureError, match="capture of the PPO update failed .*run with --no-cuda-graphs"):
        with _capturing(object(), "the PPO update"):
            pass
    assert seen["gc_during"] is False and gc.isenabled()

    @contextlib.contextmanager
    def ok_graph(graph):
        seen["gc_ok"] = gc.isenabled()
        yield

    monkeypatch.setattr(torch.cuda, "graph", ok_graph)
    with _capturing(object(), "policy sampling"):
        pass
    assert seen["gc_ok"] is False and gc.isenabled()
