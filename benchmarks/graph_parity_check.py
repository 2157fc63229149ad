"""Graphed vs eager PPO update, with and without TF32, for the real loco and arm models (torch only).

Separates the two sources of a learning-curve difference between `--cuda-graphs --tf32` and eager runs:
identical synthetic rollouts are fed to four learners per model (eager/graphed x FP32/TF32 matmuls) for a
few updates, and the per-update KL, lr and surrogate loss plus the parameter drift from the eager FP32
learner are written as JSON, with the update's reported action std per group against exp(log_std) read back
(``std_stats_err``; on the graphed path those stats come out of the replayed graph). On the CPU (`--device cpu`)
there are no graphs and no TF32: the check runs eager FP32 against eager with *emulated* TF32 (every nn.Linear
rounds its matmul operands to TF32's 10 mantissa bits, accumulating in FP32), in the forward pass, the backward
pass or both (`--tf32-part`).

Usage: python benchmarks/graph_parity_check.py [--device cuda|cpu] [--tf32-part both|fwd|bwd] [--updates 4]
       [--num-envs 4096] [--out check.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from duetwarp.ppo import PPO, ActorCritic  # noqa: E402

# (actor obs, critic obs, actions, init std, tanh outputs) as duetwarp.learning.runner.build_learner makes them
MODELS = {"loco": (47, 71, 12, 1.0, 0), "arm": (31, 55, 8, 0.1, 2)}
DEVICE = "cuda"
_EMULATE = {"fwd": False, "bwd": False}  # CPU: which passes of nn.Linear round their operands to TF32


def tf32_round(x: torch.Tensor) -> torch.Tensor:
    """FP32 values rounded to nearest (ties away from zero) at TF32's 10 explicit mantissa bits."""
    bits = x.contiguous().view(torch.int32)
    return ((bits + 0x1000) & ~0x1FFF).view(torch.float32)


class _EmulatedTF32Linear(torch.autograd.Function):
    """y = x W^T + b with TF32-rounded operands in the passes _EMULATE selects (FP32 accumulation)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x, w)
        f = tf32_round if _EMULATE["fwd"] else (lambda t: t)
        return f(x) @ f(w).t() + b

    @staticmethod
    def backward(ctx, g: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x, w = ctx.saved_tensors
        f = tf32_round if _EMULATE["bwd"] else (lambda t: t)
        return f(g) @ f(w), f(g).t() @ f(x), g.sum(0)


def _linear_forward(self: torch.nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """nn.Linear.forward for the CPU emulation (plain F.linear while no pass is emulated)."""
    if not (_EMULATE["fwd"] or _EMULATE["bwd"]):
        return torch.nn.functional.linear(x, self.weight, self.bias)
    y = _EmulatedTF32Linear.apply(x.reshape(-1, x.shape[-1]), self.weight, self.bias)
    return y.reshape(*x.shape[:-1], -1)


def set_tf32(on: bool, part: str = "both") -> None:
    """TF32 matmuls on or off: torch's flag on CUDA, the emulation (forward/backward/both) on the CPU."""
    if DEVICE == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = on
    else:
        _EMULATE.update(fwd=on and part in ("fwd", "both"), bwd=on and part in ("bwd", "both"))


def make(model: str, graph: bool, envs: int, steps: int) -> PPO:
    """A learner with the model's real sizes; identical initial weights for every call."""
    a, c, n, std, tanh = MODELS[model]
    torch.manual_seed(0)
    ppo = PPO(ActorCritic(a, c, n, init_std=std, tanh_last=tanh).to(DEVICE), seed=0, cuda_graph=graph)
    ppo.init_storage(envs, steps)
    return ppo


def rollout(ppo: PPO, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """A synthetic rollout sampled from `ppo`'s current policy in FP32 (actions, mean, std, log-probs)."""
    st, ac = ppo.storage, ppo.actor_critic
    T, N = st.num_steps, st.num_envs
    set_tf32(False)
    a_obs = torch.randn(T, N, ac.num_actor_obs, generator=gen, device=DEVICE)
    c_obs = torch.randn(T, N, ac.num_critic_obs, generator=gen, device=DEVICE)
    with torch.no_grad():
        out = ac.evaluate_full(a_obs.reshape(T * N, -1), c_obs.reshape(T * N, -1),
                               torch.zeros(T * N, ac.num_actions, device=DEVICE))
        mean = out.mean.reshape(T, N, -1)
        std = out.std.expand_as(out.mean).reshape(T, N, -1)
        actions = mean + std * torch.randn(mean.shape, generator=gen, device=DEVICE)
        lp = ac.evaluate_full(a_obs.reshape(T * N, -1), c_obs.reshape(T * N, -1),
                              actions.reshape(T * N, -1)).log_prob.reshape(T, N, -1)
    return {"actor_obs": a_obs, "critic_obs": c_obs, "actions": actions, "mean": mean, "std": std,
            "log_probs": lp, "values": out.value.reshape(T, N, -1),
            "rewards": torch.randn(T, N, 1, generator=gen, device=DEVICE),
            "dones": (torch.rand(T, N, 1, generator=gen, device=DEVICE) < 0.02).float()}


def fill(ppo: PPO, data: dict[str, torch.Tensor]) -> None:
    """Write the rollout into the learner's storage and compute returns (FP32)."""
    st = ppo.storage
    for k, v in data.items():
        getattr(st, k).copy_(v)
    st.step = st.num_steps
    set_tf32(False)
    ppo.compute_returns(data["critic_obs"][-1])


def std_stats(ppo: PPO, stats: dict[str, float]) -> dict:
    """The update's reported action std per group ("std", "std_tanh") and its largest difference from the group means
    of exp(log_std) read back after the update: on the graphed path the stats come out of the replayed graph."""
    ac = ppo.actor_critic
    with torch.no_grad():
        actual = [float(part.mean()) for part in ac.std.split([size for _, size in ac.std_groups])]
    reported = {name: stats[name] for name, _ in ac.std_groups}
    return {"std_stats": reported,
            "std_stats_err": max(abs(reported[name] - a) for (name, _), a in zip(ac.std_groups, actual))}


def check(model: str, updates: int, envs: int, steps: int, part: str = "both") -> dict:
    """Per-update stats of the learners (four on CUDA, the two eager ones on the CPU); rollouts always come
    from the eager FP32 learner's policy."""
    names = [("eager", False, False), ("eager_tf32", False, True), ("graphs", True, False),
             ("graphs_tf32", True, True)][:4 if DEVICE == "cuda" else 2]
    learners = {n: make(model, g, envs, steps) for n, g, _ in names}
    gen = torch.Generator(device=DEVICE).manual_seed(1)
    out: dict = {n: [] for n, _, _ in names}
    for _ in range(updates):
        data = rollout(learners["eager"], gen)
        for n, _, tf32 in names:
            fill(learners[n], data)
            set_tf32(tf32, part)
            s = learners[n].update()
            with torch.no_grad():
                ref = learners["eager"].actor_critic.parameters()
                drift = max(float((p - q).abs().max()) for p, q in zip(learners[n].actor_critic.parameters(), ref))
            out[n].append({"kl": s["kl"], "lr": s["lr"], "surrogate": s["surrogate"], "max_param_diff": drift,
                           **std_stats(learners[n], s)})
    set_tf32(False)
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the check for both models and write/print the JSON (argv: the flags, default sys.argv[1:])."""
    global DEVICE
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", choices=["cuda", "cpu"], default="cuda")
    ap.add_argument("--tf32-part", choices=["both", "fwd", "bwd"], default="both",
                    help="CPU emulation only: round the operands of the forward, backward or both passes")
    ap.add_argument("--updates", type=int, default=4)
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=24)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    DEVICE = a.device
    if DEVICE == "cuda" and not torch.cuda.is_available():
        print("error: graph_parity_check needs a CUDA device (or --device cpu for the TF32 emulation)",
              file=sys.stderr)
        return 2
    if DEVICE == "cpu":
        torch.nn.Linear.forward = _linear_forward  # type: ignore[method-assign]  # this process only
    res = {"device": torch.cuda.get_device_name() if DEVICE == "cuda" else "cpu (TF32 emulated)",
           "torch": torch.__version__, "num_envs": a.num_envs, "tf32_part": a.tf32_part if DEVICE == "cpu" else "both",
           "models": {m: check(m, a.updates, a.num_envs, a.steps, a.tf32_part) for m in MODELS}}
    text = json.dumps(res, indent=1)
    if a.out:
        Path(a.out).write_text(text)
    for m, runs in res["models"].items():
        for n, rows in runs.items():
            print(m, n, " ".join(f"kl {r['kl']:.4f} lr {r['lr']:.5f} d {r['max_param_diff']:.1e} "
                                 f"std err {r['std_stats_err']:.1e}" for r in rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
