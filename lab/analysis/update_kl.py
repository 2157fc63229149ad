"""Where a PPO update's KL comes from: resume a checkpoint for a few iterations and record every minibatch step.

    python lab/analysis/update_kl.py --checkpoint checkpoints/training/original_recipe_lean.pt \
        --recipe original_rotation [--recipe-without clipped_action_history] --iterations 40 --num-envs 256 \
        --out kl_out [--device cpu]

Runs `train.py --init-from CHECKPOINT` (its settings; ``--recipe`` if given) for ``--iterations`` iterations in
``OUT/run`` and, at every PPO minibatch step of each learner (eager path: on the CPU or with --no-cuda-graphs), the
per-sample KL(rollout policy || current policy) over the minibatch [nats, summed over action dims]: its mean (the
number the adaptive lr reads and the logs average), median, 99th / 99.9th percentiles and maximum, the largest
change of an action mean, the largest rollout action mean |mu_old| [raw action units] and, for the minibatch with
the largest |mu_old| of each update, that sample's actor observation. Writes ``OUT/steps.jsonl`` (one row per step:
policy, iteration, step, the statistics), ``OUT/worst_obs.json`` (per policy and iteration, the observation of the
sample with the largest |mu_old|) and ``OUT/summary.md`` (per policy and iteration: the update's mean KL, the
largest per-sample KL, the largest |mu_old|).

The first step of every update runs on the rollout policy itself, so its KL is zero up to float rounding: a large
first-step KL would mean the stored means do not match the network on the stored observations (a rollout / storage
mismatch), a large later one a sensitive update. Found with it (BENCHMARKS.md, 2026-12-25, thirteenth session): the
raw actions fed back into the observations let one loco action mean reach 2,160.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

QUANTILES = (0.5, 0.99, 0.999)
"""Per-sample KL quantiles recorded per step."""


class Recorder:
    """Wraps duetwarp.ppo.algorithm's gaussian_kl and PPO._mb_step to record each step's per-sample KL (the
    library's own gaussian_kl_per_sample, so the numbers are the ones the adaptive lr reads)."""

    def __init__(self, policies: dict[int, str], steps_per_update: int) -> None:
        """policies: {action dim: policy name} (the learners are told apart by their action count);
        steps_per_update: minibatch steps of one update (epochs x mini_batches)."""
        self.policies = policies
        self.steps_per_update = steps_per_update
        self.steps: list[dict[str, Any]] = []
        self.worst: dict[tuple[str, int], dict[str, Any]] = {}
        """(policy, update) -> the observation of the update's sample with the largest |mu_old|."""
        self._mb: Any = None
        self._count: dict[str, int] = {}

    def install(self) -> None:
        """Patch the PPO module (eager update path only)."""
        import torch

        import duetwarp.ppo.algorithm as A

        original_step = A.PPO._mb_step
        rec = self

        def step(ppo: Any, mb: Any, *args: Any, **kwargs: Any) -> Any:
            rec._mb = mb
            return original_step(ppo, mb, *args, **kwargs)

        def kl(mu_old: torch.Tensor, sigma_old: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
            per = A.gaussian_kl_per_sample(mu_old, sigma_old, mu, sigma)
            with torch.no_grad():
                rec.record(per, mu_old, mu)
            return per.mean()

        A.gaussian_kl, A.PPO._mb_step = kl, step

    def record(self, per: Any, mu_old: Any, mu: Any) -> None:
        """One step's statistics (policy from the action dim; steps counted per policy)."""
        import torch

        name = self.policies.get(int(mu.shape[-1]), f"dim{int(mu.shape[-1])}")
        k = self._count.get(name, 0)
        self._count[name] = k + 1
        q = torch.quantile(per.float().cpu(), torch.tensor(QUANTILES))
        big = mu_old.abs().amax(-1)
        row = {"policy": name, "step": k, "mean": float(per.mean()), "max": float(per.max()),
               **{f"q{round(p * 1000)}": float(v) for p, v in zip(QUANTILES, q)},
               "dmu_max": float((mu_old - mu).abs().max()), "mu_old_absmax": float(big.max())}
        self.steps.append(row)
        key = (name, k // self.steps_per_update)
        if self._mb is not None and (key not in self.worst or row["mu_old_absmax"] > self.worst[key]["mu_old_absmax"]):
            j = int(big.argmax())
            self.worst[key] = {"policy": name, "step": k, "mu_old_absmax": row["mu_old_absmax"],
                               "mu_old": mu_old[j].tolist(), "obs": self._mb.actor_obs[j].tolist()}


def _per_iteration(steps: list[dict[str, Any]], steps_per_update: int) -> dict[str, list[dict[str, float]]]:
    """Per policy, per update: the mean of the steps' mean KL, the largest per-sample KL and |mu_old|."""
    out: dict[str, list[dict[str, float]]] = {}
    for name in sorted({s["policy"] for s in steps}):
        own = [s for s in steps if s["policy"] == name]
        ups = [own[i:i + steps_per_update] for i in range(0, len(own), steps_per_update)]
        out[name] = [{"mean_kl": sum(s["mean"] for s in u) / len(u), "max_kl": max(s["max"] for s in u),
                      "first_kl": u[0]["mean"], "mu_old_absmax": max(s["mu_old_absmax"] for s in u)} for u in ups]
    return out


def summary_markdown(per: dict[str, list[dict[str, float]]], first_iteration: int) -> str:
    """Per policy and update: the update's mean KL (as logged), its first step's KL, the largest per-sample KL and
    the largest rollout action mean."""
    lines = ["| policy | iteration | mean KL (logged) | first step's KL | largest per-sample KL | largest |mu_old| |",
             "|---|---|---|---|---|---|"]
    for name, ups in per.items():
        for i, u in enumerate(ups):
            lines.append(f"| {name} | {first_iteration + i} | {u['mean_kl']:.4g} | {u['first_kl']:.2g} | "
                         f"{u['max_kl']:.4g} | {u['mu_old_absmax']:.4g} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI; returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="training checkpoint to resume (train.py --init-from)")
    ap.add_argument("--iterations", type=int, default=40, help="iterations to train and record")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--recipe", default=None, help="train.py --recipe (default: the checkpoint's)")
    ap.add_argument("--recipe-without", nargs="+", default=None, help="train.py --recipe-without SWITCH ...")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", required=True, help="output folder (refused if it exists)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if not Path(a.checkpoint).is_file():
        print(f"error: --checkpoint {a.checkpoint}: no such file", file=sys.stderr)
        return 2
    if out.exists():
        print(f"error: --out {out} exists (nothing overwritten)", file=sys.stderr)
        return 2
    if a.iterations < 1:
        print(f"error: --iterations must be >= 1 (got {a.iterations})", file=sys.stderr)
        return 2
    from duetwarp.checkpoint import load_checkpoint
    from duetwarp.tables.obs_layout import ARM_ACTION_DIM, LEG_ACTION_DIM

    ck = load_checkpoint(a.checkpoint)
    start = int(ck["iteration"])
    cfg = ck.get("config") or {}
    ppo = cfg.get("ppo") or cfg
    steps_per_update = int(ppo.get("epochs", 5)) * int(ppo.get("mini_batches", 4))
    rec = Recorder({LEG_ACTION_DIM: "loco", ARM_ACTION_DIM: "arm"}, steps_per_update)
    rec.install()
    import train

    out.mkdir(parents=True)
    argv_train = ["--init-from", a.checkpoint, "--device", a.device, "--num-envs", str(a.num_envs),
                  "--max-iterations", str(start + a.iterations), "--run-dir", str(out / "run"), "--no-tensorboard",
                  "--no-cuda-graphs"]
    if a.recipe:
        argv_train += ["--recipe", a.recipe]
    if a.recipe_without:
        argv_train += ["--recipe-without", *a.recipe_without]
    rc = train.main(argv_train)
    if rc != 0:
        print(f"error: train.py exited with {rc}", file=sys.stderr)
        return rc
    with (out / "steps.jsonl").open("w") as f:
        for s in rec.steps:
            f.write(json.dumps(s) + "\n")
    worst = [{**w, "iteration": start + 1 + update} for (_, update), w in rec.worst.items()]
    (out / "worst_obs.json").write_text(json.dumps(worst))
    per = _per_iteration(rec.steps, steps_per_update)
    (out / "summary.md").write_text(summary_markdown(per, start + 1))
    print(f"wrote {out}/ (steps.jsonl, worst_obs.json, summary.md)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
