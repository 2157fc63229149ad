"""The arm actor's estimate of its own EE pose: forward kinematics against the original's learned adaptation module.

The original RoboDuet arm actor gets an estimate of its EE pose (l, p, y and a quaternion in the yaw-aligned base
frame) regressed by an adaptation module (MLP 600 -> 256 -> 128 -> 9, ELU) from its 30-frame observation history,
trained by MSE beside PPO (go1_gym_learn/ppo_cse_automatic/arm_ac.py). Ours (``ModelConfig.arm_fk_orientation`` and
``arm_fk_position``, duetwarp/ppo/arm_fk.py) computes the same pose by forward kinematics of the arm chain from the
joint encoders and the IMU's roll and pitch, with nothing to learn. This measures both as estimators, on one data
set: a policy's *stochastic* rollouts (as in training) in a randomized stage-2 env with the env's own target
resampling, every frame's arm observation and the simulated EE pose (the EE point relative to the trunk origin in the
yaw-only frame [m], the EE rotation in that frame). The learned estimators (the original's shape on the 30-frame
history, zeros before the episode's first frame as the original's cleared history, and the same MLP on the current
frame alone) are fitted offline on the rollouts of 80 % of the envs (Adam 5e-4, MSE) and scored on the other 20 %;
FK is scored on the same frames. Offline fitting on one fixed policy is the easiest case for the learned module (in
training it chases a moving policy), so its errors here bound its errors there from below. Optional sensor noise
(Gaussian, on the joint-angle and roll/pitch observations, the same draw for every estimator) shows how each
degrades with imperfect encoders and IMU.

    python lab/analysis/ee_pose_estimators.py --checkpoint checkpoints/training/original_recipe_lean.pt \
        [--envs 96 --steps 600] [--noise 0.005,0.01] [--out benchmarks/results/ee_pose_estimators_<date>]

Reports, per estimator and noise level, on the held-out frames that are not an episode's first: the position error
|p_est - p| [m] and the orientation error, the angle of the rotation between estimated and true EE rotation [rad],
each as mean and 95th percentile.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

from duetwarp.deployment.sim2sim.protocol import rot6d_to_mat  # noqa: E402  (6D -> rotation, Gram-Schmidt)
from duetwarp.tables.metrics import matrix_geodesic_distance  # noqa: E402

HISTORY_FRAMES = 30
"""Frames of the learned estimator's input history, the current one included (the original's 30)."""
HIDDEN = (256, 128)
"""Hidden layers of the learned estimator (the original's adaptation module)."""


def collect(checkpoint: str, *, envs: int, steps: int, warmup: int, seed: int) -> dict[str, np.ndarray]:
    """Stochastic rollouts of the checkpoint's policies: arm_obs [T, N, 31], the true EE point relative to the trunk
    origin in the yaw-only frame pos [T, N, 3] (m), the true EE rotation in that frame rot [T, N, 3, 3] and
    first [T, N] (True where the frame is an episode's first)."""
    import torch
    from scipy.spatial.transform import Rotation

    from duetwarp.checkpoint import env_config_from_checkpoint, load_checkpoint
    from duetwarp.learning.policy_io import load_policies, loco_input, loco_sees_target, write_cooperative_actions
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.tables.obs_layout import BASE_COL, EE_ROT6D

    ck = load_checkpoint(checkpoint)
    alg = load_policies(ck, "cpu")
    cfg = env_config_from_checkpoint(ck, source=checkpoint).replace(seed=seed, randomize=True)
    env = DuetEnv(str(ck["robot"]), envs, device="cpu", stage=2, cfg=cfg)
    v = env.torch()
    torch.manual_seed(seed)
    loco_t = loco_sees_target(alg.loco.actor_critic)
    ee_body, ee_offset = int(env.index.ee_body), np.asarray(env.spec.ee_offset)
    obs, pos, rot, first = [], [], [], []
    new_episode = np.ones(envs, dtype=bool)
    with torch.no_grad():
        for t in range(warmup + steps):
            if t >= warmup:
                bq = env.sim.state_0.body_q.numpy().reshape(envs, -1, 7)[:, ee_body]
                bs = env.base_state.numpy()
                yaw = Rotation.from_euler("z", bs[:, BASE_COL["yaw"]][:, None])
                p_ee = bq[:, :3] + Rotation.from_quat(bq[:, 3:7]).apply(ee_offset)
                rel = p_ee - bs[:, [BASE_COL["x"], BASE_COL["y"], BASE_COL["z"]]]
                ee = env.ee_state.numpy()
                six = ee[:, EE_ROT6D]
                obs.append(v.arm_obs.numpy().copy())
                pos.append(yaw.inv().apply(rel))
                rot.append(rot6d_to_mat(six))
                first.append(new_episode.copy())
            arm = alg.arm.actor_critic.act(v.arm_obs)[0]
            legs = alg.loco.actor_critic.act(loco_input(v.loco_obs, v.arm_obs, loco_t))[0]
            write_cooperative_actions(v, legs, arm)
            env.step()
            new_episode = v.dones.numpy().astype(bool)  # auto-reset: the next frame starts an episode
    return {"arm_obs": np.stack(obs), "pos": np.stack(pos), "rot": np.stack(rot),
            "first": np.stack(first), "iteration": int(ck["iteration"]), "robot": str(ck["robot"])}


def histories(arm_obs: np.ndarray, first: np.ndarray, frames: int) -> np.ndarray:
    """[T, N, frames * D]: per frame the current observation then the previous ones, newest first; frames before
    the episode's first are zeros (the original clears its history at reset)."""
    T, N, D = arm_obs.shape
    out = np.zeros((T, N, frames, D), dtype=np.float32)
    age = np.zeros(N, dtype=np.int64)  # frames since the episode's first
    for t in range(T):
        age = np.where(first[t], 0, age + 1) if t else np.zeros(N, dtype=np.int64)
        for k in range(frames):
            if t - k < 0:
                break
            keep = (age >= k)[:, None]
            out[t, :, k] = np.where(keep, arm_obs[t - k], 0.0)
    return out.reshape(T, N, frames * D)


def noisy(arm_obs: np.ndarray, sigma_q: float, sigma_rp: float, rng: np.random.Generator) -> np.ndarray:
    """arm_obs with Gaussian noise on the joint-angle (sigma_q [rad]) and base roll/pitch (sigma_rp [rad]) blocks."""
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots

    s = block_slots(ARM_OBS_LAYOUT)
    out = arm_obs.copy()
    q, rp = s["arm_q_minus_default"], s["base_roll_pitch"]
    out[..., q.offset:q.offset + q.size] += sigma_q * rng.standard_normal(out[..., q.offset:q.offset + q.size].shape)
    out[..., rp.offset:rp.offset + rp.size] += sigma_rp * rng.standard_normal(out[..., rp.offset:rp.offset + 2].shape)
    return out


def fk_estimate(robot: str, arm_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position [..., 3] m, rotation [..., 3, 3]) of the EE by duetwarp.ppo.arm_fk from arm observations."""
    import torch

    from duetwarp.ppo.arm_fk import ArmOrientationFK

    shape = arm_obs.shape[:-1]
    with torch.no_grad():
        out = ArmOrientationFK(robot, with_position=True)(torch.as_tensor(arm_obs.reshape(-1, arm_obs.shape[-1]),
                                                                             dtype=torch.float32)).double().numpy()
    return out[:, 6:9].reshape(*shape, 3), rot6d_to_mat(out[:, :6]).reshape(*shape, 3, 3)


def fit_learned(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, *, epochs: int, seed: int,
                batch: int = 4096, lr: float = 5e-4) -> tuple[np.ndarray, list[float]]:
    """The original's adaptation-module shape (ELU MLP, HIDDEN) fitted by MSE with Adam: test predictions and the
    per-epoch training loss."""
    import torch

    from duetwarp.ppo.models import mlp

    torch.manual_seed(seed)
    net = mlp(x_train.shape[1], HIDDEN, y_train.shape[1], "elu")
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    xt, yt = torch.as_tensor(x_train, dtype=torch.float32), torch.as_tensor(y_train, dtype=torch.float32)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=g)
        total = 0.0
        for i in range(0, len(xt), batch):
            j = perm[i:i + batch]
            loss = (net(xt[j]) - yt[j]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(j)
        losses.append(total / len(xt))
    with torch.no_grad():
        return net(torch.as_tensor(x_test, dtype=torch.float32)).double().numpy(), losses


def errors(pos_est: np.ndarray, rot_est: np.ndarray, pos: np.ndarray, rot: np.ndarray,
           keep: np.ndarray) -> dict[str, float]:
    """Mean and 95th percentile of the position error [m] and the orientation error angle [rad] over the frames
    where keep is True."""
    dp = np.linalg.norm(pos_est - pos, axis=-1)[keep]
    da = matrix_geodesic_distance(rot_est, rot)[keep]
    return {"pos_mean_m": float(dp.mean()), "pos_p95_m": float(np.percentile(dp, 95)),
            "rot_mean_rad": float(da.mean()), "rot_p95_rad": float(np.percentile(da, 95))}


def measure(data: dict, *, noise: list[tuple[float, float]], epochs: int, seed: int) -> list[dict]:
    """One row per (noise level, estimator): fk, learned_history (30 frames), learned_current (1 frame)."""
    obs, pos, rot, first = data["arm_obs"], data["pos"], data["rot"], data["first"]
    T, N, _ = obs.shape
    n_train = int(round(0.8 * N))
    target = np.concatenate([pos, rot[..., :, 0], rot[..., :, 1]], axis=-1)  # [T, N, 9]: position, two columns
    # scored frames: not an episode's first (there the simulated body poses still hold the pre-reset kinematics,
    # which the observation no longer does: both would be the reset pose after the next physics step)
    keep = ~first[:, n_train:]
    rows = []
    for sigma_q, sigma_rp in noise:
        rng = np.random.default_rng(seed)
        o = noisy(obs, sigma_q, sigma_rp, rng) if (sigma_q or sigma_rp) else obs
        test = (slice(None), slice(n_train, None))
        p_fk, r_fk = fk_estimate(data["robot"], o[test])
        rows.append({"sigma_q_rad": sigma_q, "sigma_rp_rad": sigma_rp, "estimator": "fk",
                     **errors(p_fk, r_fk, pos[test], rot[test], keep),
                     "episode_first_frames": int((~keep).sum()),
                     "episode_first_frames_pos_mean_m": float(np.linalg.norm(p_fk - pos[test], axis=-1)[~keep].mean())
                     if (~keep).any() else None})
        for name, frames in (("learned_history", HISTORY_FRAMES), ("learned_current", 1)):
            h = histories(o, first, frames)
            x_tr, y_tr = h[:, :n_train].reshape(-1, h.shape[-1]), target[:, :n_train].reshape(-1, 9)
            x_te = h[:, n_train:].reshape(-1, h.shape[-1])
            t0 = time.time()
            y, losses = fit_learned(x_tr, y_tr, x_te, epochs=epochs, seed=seed)
            y = y.reshape(T, N - n_train, 9)
            r_est = rot6d_to_mat(np.concatenate([y[..., 3:6], y[..., 6:9]], axis=-1))
            rows.append({"sigma_q_rad": sigma_q, "sigma_rp_rad": sigma_rp, "estimator": name, "frames": frames,
                         **errors(y[..., :3], r_est, pos[test], rot[test], keep), "train_loss_last": losses[-1],
                         "train_loss_first": losses[0], "fit_s": round(time.time() - t0, 1)})
    return rows


def markdown(rows: list[dict], meta: dict) -> str:
    """The rows as a markdown table with the data set named."""
    lines = [f"EE-pose estimators on held-out rollouts ({meta['test_frames']:,} frames of {meta['test_envs']} envs; "
             f"learned ones fitted on {meta['train_frames']:,} frames of {meta['train_envs']} other envs, "
             f"{meta['epochs']} epochs): checkpoint `{meta['checkpoint']}` (iteration {meta['iteration']}), "
             f"stochastic actions, randomized stage-2 env, seed {meta['seed']}.", "",
             "| sensor noise σ_q / σ_rp [rad] | estimator | position error mean / p95 [m] | "
             "orientation error mean / p95 [rad] |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['sigma_q_rad']:g} / {r['sigma_rp_rad']:g} | {r['estimator']} | "
                     f"{r['pos_mean_m']:.4f} / {r['pos_p95_m']:.4f} | "
                     f"{r['rot_mean_rad']:.4f} / {r['rot_p95_rad']:.4f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=str(REPO / "checkpoints" / "training" / "original_recipe_lean.pt"))
    ap.add_argument("--envs", type=int, default=96, help="envs of the rollout (80 %% fit, 20 %% test)")
    ap.add_argument("--steps", type=int, default=600, help="recorded policy steps per env (0.02 s each)")
    ap.add_argument("--warmup", type=int, default=50, help="policy steps before recording")
    ap.add_argument("--epochs", type=int, default=30, help="passes of the learned estimators over their data")
    ap.add_argument("--noise", action="append", default=[],
                    help="sensor noise level 'SIGMA_Q,SIGMA_RP' [rad] besides the noiseless one (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="folder for estimators.json and estimators.md")
    args = ap.parse_args(argv)
    if not Path(args.checkpoint).is_file():
        print(f"error: checkpoint {args.checkpoint} not found", file=sys.stderr)
        return 2
    if args.envs < 5 or args.steps < HISTORY_FRAMES:
        print(f"error: need --envs >= 5 and --steps >= {HISTORY_FRAMES}", file=sys.stderr)
        return 2
    try:
        noise = [(0.0, 0.0)] + [tuple(float(x) for x in s.split(",")) for s in args.noise]
        if any(len(n) != 2 or min(n) < 0 for n in noise):
            raise ValueError
    except ValueError:
        print("error: --noise takes 'SIGMA_Q,SIGMA_RP' with two non-negative numbers [rad]", file=sys.stderr)
        return 2
    t0 = time.time()
    data = collect(args.checkpoint, envs=args.envs, steps=args.steps, warmup=args.warmup, seed=args.seed)
    print(f"rollouts: {args.envs} envs x {args.steps} steps in {time.time() - t0:.0f} s", flush=True)
    rows = measure(data, noise=noise, epochs=args.epochs, seed=args.seed)
    n_train = int(round(0.8 * args.envs))
    ck_path = Path(args.checkpoint).resolve()
    meta = {"checkpoint": str(ck_path.relative_to(REPO)) if ck_path.is_relative_to(REPO) else args.checkpoint,
            "iteration": data["iteration"], "robot": data["robot"], "seed": args.seed,
            "epochs": args.epochs, "train_envs": n_train, "test_envs": args.envs - n_train,
            "train_frames": n_train * args.steps, "test_frames": (args.envs - n_train) * args.steps,
            "episode_starts_recorded": int(data["first"].sum())}
    md = markdown(rows, meta)
    print(md)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "estimators.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
        (out / "estimators.md").write_text(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
