"""CUDA-only checks of the --cuda-graphs learner path against the eager path (skipped without CUDA)."""

from __future__ import annotations

import pytest
import torch

from duetwarp.ppo import PPO, ActorCritic, UnifiedActorCritic

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a CUDA device")


def _make(graph: bool, model: str = "loco", seed: int = 0) -> PPO:
    """A PPO on cuda with a real model's sizes (loco, arm or unified), identical initial weights for a given seed."""
    torch.manual_seed(seed)
    if model == "unified":
        ac = UnifiedActorCritic(78, 102, normalize_obs=True)
    elif model == "arm":  # std 0.1 and 2 tanh guidance outputs, as duetwarp.learning.runner builds it
        ac = ActorCritic(31, 55, 8, init_std=0.1, tanh_last=2, normalize_obs=True)
    else:
        ac = ActorCritic(47, 71, 12, normalize_obs=True)
    ppo = PPO(ac.cuda(), seed=seed, cuda_graph=graph)
    ppo.init_storage(256, 24)
    return ppo


def _fill(ppo: PPO, data: dict[str, torch.Tensor]) -> None:
    """Write the same rollout into the storage (no policy sampling, so both paths see identical data)."""
    st = ppo.storage
    for k, v in data.items():
        getattr(st, k).copy_(v)
    st.step = st.num_steps
    ppo.compute_returns(data["critic_obs"][-1])


def _data(ppo: PPO, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """A random rollout whose actions/mean/std/log-probs are consistent with the current policy."""
    st = ppo.storage
    T, N = st.num_steps, st.num_envs
    ac = ppo.actor_critic
    a_obs = torch.randn(T, N, ac.num_actor_obs, generator=gen, device="cuda")
    c_obs = torch.randn(T, N, ac.num_critic_obs, generator=gen, device="cuda")
    with torch.no_grad():
        out = ac.evaluate_full(a_obs.reshape(T * N, -1), c_obs.reshape(T * N, -1),
                               torch.zeros(T * N, ac.num_actions, device="cuda"))
        mean = out.mean.reshape(T, N, -1)
        std = out.std.expand_as(out.mean).reshape(T, N, -1)
        actions = mean + std * torch.randn(mean.shape, generator=gen, device="cuda")
        lp = ac.evaluate_full(a_obs.reshape(T * N, -1), c_obs.reshape(T * N, -1),
                              actions.reshape(T * N, -1)).log_prob.reshape(T, N, -1)
        values = out.value.reshape(T, N, -1)
    K = ac.num_values
    return {"actor_obs": a_obs, "critic_obs": c_obs, "actions": actions, "mean": mean, "std": std,
            "log_probs": lp, "values": values, "rewards": torch.randn(T, N, K, generator=gen, device="cuda"),
            "dones": (torch.rand(T, N, 1, generator=gen, device="cuda") < 0.05).float()}


def test_graphed_and_eager_learners_use_the_same_adam_kernel() -> None:
    """Both paths run fused Adam (only the graphed one capturable): foreach vs fused Adam round differently, and
    the KL-adaptive lr's thresholds amplify that into percent-level loss differences (seen for the unified model)."""
    e, g = _make(False).optimizer.param_groups[0], _make(True).optimizer.param_groups[0]
    assert e["fused"] and g["fused"] and g["capturable"] and not e["capturable"]


@pytest.mark.parametrize("model", ["loco", "arm", "unified"])
def test_graphed_update_matches_eager(model: str) -> None:
    """Three updates replayed as one CUDA graph each give the eager path's parameters, lr and losses."""
    eager, graphed = _make(False, model), _make(True, model)
    if model == "unified":
        eager.beta = graphed.beta = 0.5
    gen = torch.Generator(device="cuda").manual_seed(1)
    for it in range(3):
        data = _data(eager, gen)
        _fill(eager, data)
        _fill(graphed, data)
        se, sg = eager.update(), graphed.update()
        for k in se:
            assert sg[k] == pytest.approx(se[k], rel=2e-3, abs=1e-5), (it, k, se[k], sg[k])
        for pe, pg in zip(eager.actor_critic.parameters(), graphed.actor_critic.parameters()):
            torch.testing.assert_close(pg, pe, rtol=1e-3, atol=1e-5)
    # the parameters really moved (the comparison above is not between two untouched models)
    fresh = _make(False, model)
    moved = sum(float((p - q).abs().max()) for p, q in zip(fresh.actor_critic.parameters(),
                                                              eager.actor_critic.parameters()))
    assert moved > 1e-3


def test_graphed_act_matches_eager_mean_and_value() -> None:
    """Graph-replayed sampling returns the eager mean/value and samples with the policy's std."""
    ppo = _make(True)
    ref = _make(False)
    obs = torch.randn(256, 47, device="cuda")
    cobs = torch.randn(256, 71, device="cuda")
    a = ppo.act(obs, cobs)
    st, sr = ppo.storage, ref.storage
    ref.act(obs, cobs)
    torch.testing.assert_close(st.mean[0], sr.mean[0])
    torch.testing.assert_close(st.values[0], sr.values[0])
    z = (a - st.mean[0]) / st.std[0]
    assert abs(float(z.std()) - 1.0) < 0.05 and abs(float(z.mean())) < 0.05
    # new inputs on the same static buffers give new outputs (the graph reads its input buffer)
    ppo.storage.clear()
    ref.storage.clear()
    ppo.act(obs * 0.5, cobs)
    ref.act(obs * 0.5, cobs)
    torch.testing.assert_close(st.mean[0], sr.mean[0])


def test_graphed_act_capture_leaves_the_cuda_rng_where_it_was() -> None:
    """Capturing the sampling graph (warm-up included) does not advance the default CUDA generator, so a run
    that captures after --resume replays the noise of a run that captured at the start."""
    obs, cobs = torch.randn(64, 47, device="cuda"), torch.randn(64, 71, device="cuda")
    torch.cuda.manual_seed(123)
    a = _make(True)
    torch.cuda.manual_seed(123)
    before = torch.cuda.get_rng_state()
    a.act(obs, cobs)  # captures, then replays once
    a.storage.clear()
    # a learner that captured long ago, replaying from the same generator state, draws the same actions
    b = _make(True)
    b.act(obs, cobs)  # capture (restores the state) + one replay
    b.storage.clear()
    torch.cuda.set_rng_state(before)
    x = a.act(obs, cobs).clone()
    torch.cuda.set_rng_state(before)
    y = b.act(obs, cobs).clone()
    torch.testing.assert_close(x, y)
    # and the capture itself left the generator as it found it: the first replay equals a replay from `before`
    c = _make(True)
    torch.cuda.set_rng_state(before)
    z = c.act(obs, cobs).clone()  # capture + first replay, starting at `before`
    torch.testing.assert_close(z, x)
