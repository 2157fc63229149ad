"""Training runner: rollout of the two cooperative policies (or the unified one) in DuetEnv, the two-stage
schedule, logging (through duetwarp.learning.logger), atomic checkpoints and exact resume; optional
torch.distributed (one env per rank)."""

from __future__ import annotations

import dataclasses
import math
import os
import random
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import warp as wp

from duetwarp.learning import resume as resume_io
from duetwarp.learning.command_stats import CommandMonitor
from duetwarp.config import CPU_DEFAULT_ENVS, CUDA_DEFAULT_ENVS, TrainConfig, check_variant, is_cooperative
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.learning.logger import TrainLogger
from duetwarp.checkpoint import (CHECKPOINT_FORMAT, CheckpointError, encode_checkpoint, env_config_to_dict,
                                 load_checkpoint, require_kind, write_atomic)
from duetwarp.learning.policy_io import (LOCO_TARGET_START, LOCO_TARGET_STOP, build_policies, loco_target_dim,
                                         model_config_from_checkpoint, policy_meta, widen_loco_state,
                                         write_cooperative_actions, write_unified_actions)
from duetwarp.ppo import distributed as dist_utils
from duetwarp.ppo.arm_fk import BLOCK_DIMS, feature_blocks, widen_learner_state
from duetwarp.recipes import apply_env_overrides, env_overrides
from duetwarp.tables.rewards import TERM_NAMES, blended_weights
from duetwarp.tables.robot_spec import get_robot
from duetwarp.simulation.physics import resolve_device
from duetwarp.learning.checks import (_check_fk_input, _check_same_policy, check_resumable, check_train_memory,
                                      continuation_seed, divergence_message, nonfinite_entry)
from duetwarp.learning.videos import TrainingVideos
from duetwarp.learning.host_rng import host_rng_states, restore_host_rng


class StopAtBoundary(KeyboardInterrupt):
    """Raised by learn() at an iteration boundary after Ctrl-C / SIGTERM: the checkpoint it writes is exact."""


class DivergenceError(RuntimeError):
    """Training produced non-finite (NaN / inf) losses or parameters; one-line message naming the iteration and the
    learner (loco, arm or unified). Raised by Runner.iterate after such an update and by Runner.save instead of
    writing such a checkpoint."""


class Runner:
    """Owns the env and the learner(s); ``learn()`` runs the two-stage schedule."""

    def __init__(self, cfg: TrainConfig, *, env_cfg: EnvConfig | None = None, quiet: bool = False,
                 checkpoint: dict[str, Any] | None = None) -> None:
        """Validate the config, pick the device, build env and policies, and resume if asked. checkpoint: cfg.resume's
        or cfg.init_from's file already read with load_checkpoint (train.py reads it once for the settings it
        inherits), so it is not read again."""
        cfg.validate()
        check_variant(cfg.variant)
        get_robot(cfg.robot)  # clean error for an unknown robot before anything heavy
        given_ck = checkpoint
        if cfg.resume:  # read and checked before the env is built
            self._resume_ck = given_ck if given_ck is not None else load_checkpoint(cfg.resume)
        else:
            self._resume_ck = None
        if self._resume_ck is not None:
            if cfg.num_envs is None:
                cfg.num_envs = int(self._resume_ck["num_envs"])
            check_resumable(self._resume_ck, cfg, cfg.resume)
        self._resumed: dict[str, Any] | None = None
        self._last_saved: tuple[Path, int] | None = None
        """(latest.pt, its iteration) of this runner's last save, for the divergence message."""
        self.cfg = cfg
        self.quiet = quiet
        if int(os.environ.get("WORLD_SIZE", "1")) > 1:
            os.environ.setdefault("NCCL_NVLS_ENABLE", "0")  # NVLink multicast off (device notes)
        self.dist = dist_utils.init_distributed(device=None if cfg.device == "auto" else cfg.device)
        self.rank, self.world = dist_utils.rank(), dist_utils.world_size()
        device = resolve_device(None if cfg.device == "auto" else cfg.device)
        if device.startswith("cuda") and self.world > 1:
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
        self.device = device
        self.torch_device = torch.device(device)
        if self.torch_device.type == "cuda":
            torch.backends.cuda.matmul.allow_tf32 = bool(cfg.tf32)
            torch.backends.cudnn.allow_tf32 = bool(cfg.tf32)
        elif cfg.tf32 and not quiet and dist_utils.rank() == 0:
            print("warning: --tf32 only applies on CUDA; ignored on the CPU", file=sys.stderr)
        if cfg.num_envs is None:
            cfg.num_envs = CUDA_DEFAULT_ENVS if device.startswith("cuda") else CPU_DEFAULT_ENVS
            if device == "cpu" and self.rank == 0 and not quiet:
                print("warning: no CUDA device; training on the CPU with 64 envs (slow, for trying things out)",
                      file=sys.stderr)
        check_train_memory(cfg.num_envs, cfg.steps_per_env, device)  # before anything large is allocated
        seed = cfg.seed + 1000 * self.rank
        init_ck = None
        if cfg.init_from:  # read and check before the env is built (fail fast)
            init_ck = given_ck if given_ck is not None else load_checkpoint(cfg.init_from)
            require_kind(init_ck, cfg.init_from, ("full", "lean"), "--init-from")
            _check_same_policy(init_ck, cfg, cfg.init_from)
            _check_fk_input(init_ck, cfg, cfg.init_from)
            seed = continuation_seed(seed, int(init_ck["iteration"]))
        loco_ck = None
        if cfg.init_loco_from:  # read and check before the env is built (fail fast)
            loco_ck = load_checkpoint(cfg.init_loco_from)
            if loco_ck["robot"] != cfg.robot or not is_cooperative(str(loco_ck["variant"])):
                raise CheckpointError(f"checkpoint {cfg.init_loco_from} is a {loco_ck['variant']} policy for "
                                      f"{loco_ck['robot']}; --init-loco-from needs a cooperative one for {cfg.robot}")
        self.run_dir = Path(cfg.run_dir) if cfg.run_dir else Path("runs") / (
            f"{cfg.robot}_{cfg.variant}_{time.strftime('%Y%m%d-%H%M%S')}")
        if self._resume_ck is not None and not cfg.run_dir:  # a resume continues in the checkpoint's run dir
            self.run_dir = resume_io.checkpoint_run_dir(cfg.resume, self._resume_ck) or self.run_dir
        if self.rank == 0:  # fail fast, before the env: another live trainer's run dir, an earlier run's files
            resume_io.RunLock.check(self.run_dir)
            if self._resume_ck is None:  # a new run: never into an earlier run's files
                resume_io.check_new_run_dir(self.run_dir, overwrite=cfg.overwrite)
        self.videos = TrainingVideos(every=cfg.video_every, seconds=cfg.video_seconds, size=cfg.video_size,
                                     quiet=quiet) if cfg.video_every and self.rank == 0 else None  # before the env
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)
        ecfg = env_cfg or EnvConfig()
        ecfg = ecfg.replace(seed=seed, randomize=cfg.randomize)
        ecfg = apply_env_overrides(ecfg, env_overrides(cfg.recipe, cfg.recipe_without))  # --recipe (recipes.py)
        overrides = cfg.stage2_weight_overrides()  # --stage2-reward-weights (presets and recipes included)
        if overrides:
            ecfg = ecfg.replace(stage2_reward_weights=tuple(sorted(overrides.items())))
        if cfg.ee_tracking_w is not None:  # --ee-tracking-w
            ecfg = ecfg.replace(ee_tracking_w=cfg.ee_tracking_w)
        if cfg.ee_rotation_k is not None:  # --ee-rotation-k
            ecfg = ecfg.replace(ee_rotation_k=cfg.ee_rotation_k)
        self.env_cfg = ecfg
        self.iteration = 0
        self.env_steps = 0
        """Env steps trained so far over all ranks and earlier runs of this schedule."""
        self.train_seconds = 0.0
        """Wall time spent in learn() so far, earlier runs included [s]."""
        self.stage = 1 if cfg.two_stage else 2
        self.env = DuetEnv(cfg.robot, cfg.num_envs, device=device, cfg=ecfg, stage=self.stage)
        self.views = self.env.torch()
        self.term_values_t = wp.to_torch(self.env.term_values)
        self.term_acc = torch.zeros(self.term_values_t.shape[1], device=self.term_values_t.device)
        self.command_monitor = CommandMonitor(self.env)
        self.alg = build_policies(cfg.variant, self.torch_device, cfg)
        self.cooperative = cfg.cooperative
        self._alloc_buffers()
        self.alg_init_storage()
        if self.stage == 2:
            self._enter_stage2(blend_done=True)
        self.logger: TrainLogger | None = None
        """Console / metrics.jsonl / TensorBoard output of learn() (rank 0; None before learn())."""
        if cfg.resume:
            self.load(cfg.resume, self._resume_ck)
            self._resume_ck = None
        elif init_ck is not None:
            self._continue_from(init_ck)
        elif loco_ck is not None:
            self._start_from_loco(loco_ck)
        cfg.run_dir = str(self.run_dir)  # checkpoints and config.json name their run dir (resumes continue there)
        self._interrupted = False
        self._final_save = False
        self._overwrite_pending = bool(cfg.overwrite) and self._resumed is None
        """--overwrite: learn() deletes the earlier run's files of the run dir before it writes its own."""
        self._lock: resume_io.RunLock | None = None
        """The run dir's lock while learn() runs (rank 0)."""

    # ------------------------------------------------------------------ buffers
    def _alloc_buffers(self) -> None:
        """Preallocated critic-input buffers (actor obs ++ privileged obs [++ the loco's EE target]), the loco actor
        input with the EE target (ModelConfig.loco_ee_target) and the unified obs buffer."""
        n, dev = self.cfg.num_envs, self.torch_device
        P = DuetEnv.PRIV_OBS_DIM
        T = loco_target_dim(self.cfg.model) if self.cooperative else 0
        self.loco_target = T > 0
        self.loco_actor_obs = torch.zeros(n, DuetEnv.LOCO_OBS_DIM + T, device=dev) if T else None
        self.loco_critic_obs = torch.zeros(n, DuetEnv.LOCO_OBS_DIM + P + T, device=dev)
        self.arm_critic_obs = torch.zeros(n, DuetEnv.ARM_OBS_DIM + P, device=dev)
        U = DuetEnv.LOCO_OBS_DIM + DuetEnv.ARM_OBS_DIM
        self.unified_obs = torch.zeros(n, U, device=dev)
        self.unified_critic_obs = torch.zeros(n, U + P, device=dev)
        self.unified_rewards = torch.zeros(n, 2, device=dev)

    def alg_init_storage(self) -> None:
        """Allocate the rollout storages."""
        self.alg.init_storage(self.cfg.num_envs, self.cfg.steps_per_env)

    def _fill_obs(self) -> None:
        """Copy the env's zero-copy obs views into the critic (and unified) input buffers."""
        v = self.views
        L, A = DuetEnv.LOCO_OBS_DIM, DuetEnv.ARM_OBS_DIM
        if self.cooperative:
            P = DuetEnv.PRIV_OBS_DIM
            self.loco_critic_obs[:, :L].copy_(v.loco_obs)
            self.loco_critic_obs[:, L:L + P].copy_(v.priv_obs)
            if self.loco_target:
                target = v.arm_obs[:, LOCO_TARGET_START:LOCO_TARGET_STOP]
                self.loco_critic_obs[:, L + P:].copy_(target)
                self.loco_actor_obs[:, :L].copy_(v.loco_obs)
                self.loco_actor_obs[:, L:].copy_(target)
            self.arm_critic_obs[:, :A].copy_(v.arm_obs)
            self.arm_critic_obs[:, A:].copy_(v.priv_obs)
        else:
            self.unified_obs[:, :L].copy_(v.loco_obs)
            self.unified_obs[:, L:].copy_(v.arm_obs)
            self.unified_critic_obs[:, : L + A].copy_(self.unified_obs)
            self.unified_critic_obs[:, L + A:].copy_(v.priv_obs)

    # ------------------------------------------------------------------ stages
    def _enter_stage2(self, *, blend_done: bool = False) -> None:
        """Switch env and learner to stage 2 (arm active, guidance wired, stage-2 reward weights)."""
        self.stage = 2
        self.env.set_stage(2)
        if self.cfg.blend_iterations > 0 and not blend_done:
            self.env.set_reward_weights(blended_weights(0.0, stage2_overrides=self.env.stage2_weight_overrides))
        if self.cooperative:
            self.alg.set_active(loco=True, arm=True)
        else:
            self.alg.beta = 0.5

    def _update_schedule(self) -> None:
        """Apply the stage switch and the optional reward blend for the current iteration."""
        it, cfg = self.iteration, self.cfg
        if self.stage == 1 and it >= cfg.switch_iteration:
            self._enter_stage2()
        if self.stage == 2 and cfg.blend_iterations > 0 and cfg.two_stage:
            k = it - cfg.switch_iteration
            if 0 <= k <= cfg.blend_iterations:
                self.env.set_reward_weights(blended_weights(k / cfg.blend_iterations,
                                                            stage2_overrides=self.env.stage2_weight_overrides))

    # ------------------------------------------------------------------ rollout + update
    def collect(self) -> None:
        """One rollout of steps_per_env steps for every env, recorded into the storages."""
        v = self.views
        with torch.no_grad():
            for _ in range(self.cfg.steps_per_env):
                self._fill_obs()
                if self.cooperative:
                    arm = self.alg.act_arm(v.arm_obs, self.arm_critic_obs) if self.stage == 2 else None
                    loco_in = self.loco_actor_obs if self.loco_target else v.loco_obs
                    write_cooperative_actions(v, self.alg.act_loco(loco_in, self.loco_critic_obs), arm)
                else:
                    write_unified_actions(v, self.alg.act(self.unified_obs, self.unified_critic_obs))
                self.env.step()
                self.term_acc += self.term_values_t.mean(0)
                self.command_monitor.after_step()
                if self.cooperative:
                    self.alg.process_env_step(v.rew_loco, v.rew_arm if self.stage == 2 else None, v.dones,
                                              v.time_outs)
                else:
                    self.unified_rewards[:, 0].copy_(v.rew_loco)
                    self.unified_rewards[:, 1].copy_(v.rew_arm)
                    self.alg.process_env_step(self.unified_rewards, v.dones, v.time_outs)
            self._fill_obs()
            if self.cooperative:
                self.alg.compute_returns(self.loco_critic_obs, self.arm_critic_obs if self.stage == 2 else None)
            else:
                self.alg.compute_returns(self.unified_critic_obs)

    def iterate(self) -> dict[str, float]:
        """Collect + update once; returns logging stats (host sync here only)."""
        self._update_schedule()
        sync = torch.cuda.synchronize if self.torch_device.type == "cuda" else (lambda: None)
        t0 = time.perf_counter()
        self.collect()
        sync()
        t1 = time.perf_counter()
        stats = self.alg.update()
        probes = self._finite_probes()  # on device; read with the reward terms below (no extra host sync)
        sync()
        t2 = time.perf_counter()
        self._check_losses(stats, self.iteration + 1)
        mean_rew = self._mean_rewards()
        self.iteration += 1
        samples = self.cfg.num_envs * self.cfg.steps_per_env * self.world
        self.env_steps += samples
        stats.update({
            "iteration": self.iteration, "stage": self.stage,
            "collect_s": t1 - t0, "learn_s": t2 - t1,
            "env_steps_per_s": samples / max(t2 - t0, 1e-9),
            **mean_rew,
        })
        stats.update(self.env.pop_episode_stats())
        stats.update(self.command_monitor.summary(self.stage))
        n_terms = self.term_acc.shape[0]
        values = torch.cat([self.term_acc / self.cfg.steps_per_env, probes.to(self.term_acc)]).tolist()
        terms = values[:n_terms]
        self.term_acc.zero_()
        for (name, _), amax in zip(self._learners(), values[n_terms:]):
            if not math.isfinite(amax):
                self._diverged(self.iteration, name, "parameters")
        stats.update({f"term/{n}": v for n, v in zip(TERM_NAMES, terms)})
        return stats

    def _learners(self) -> list[tuple[str, Any]]:
        """(name, PPO learner) pairs: loco and arm of the cooperative variants, the unified one otherwise."""
        return [("loco", self.alg.loco), ("arm", self.alg.arm)] if self.cooperative else [("unified", self.alg)]

    def _finite_probes(self) -> torch.Tensor:
        """Per learner, the largest |value| of its network's floating tensors (weights, std, normalizers): finite
        exactly when all of them are (NaN propagates through amax). Device tensor [learners], no host sync."""
        return torch.stack([torch.stack([t.detach().abs().amax() for t in ppo.actor_critic.state_dict().values()
                                         if t.is_floating_point()]).amax() for _, ppo in self._learners()])

    def _check_losses(self, stats: dict[str, float], iteration: int) -> None:
        """DivergenceError if an update statistic (losses, kl, lr, std) of a learner is not finite."""
        for key, value in stats.items():
            if isinstance(value, float) and not math.isfinite(value):
                name = key.split("/", 1)[0] if self.cooperative else "unified"
                self._diverged(iteration, name, f"update statistics ({key} = {value})")

    def _diverged(self, iteration: int, learner: str, what: str) -> None:
        """Raise the one-line DivergenceError of a non-finite learner state at iteration."""
        last = self._last_saved or (self._resumed and (self._resumed["path"], self._resumed["iteration"]))
        raise DivergenceError(divergence_message(iteration, learner, what, last))

    def _mean_rewards(self) -> dict[str, float]:
        """Mean per-step reward of each stream over the last rollout (from the storages)."""
        out = {}
        if self.cooperative:
            out["loco_reward"] = float(self.alg.loco.storage.rewards.mean())
            if self.stage == 2:
                out["arm_reward"] = float(self.alg.arm.storage.rewards.mean())
        else:
            r = self.alg.storage.rewards
            out["loco_reward"] = float(r[..., 0].mean())
            out["arm_reward"] = float(r[..., 1].mean())
        return out

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_payload(self) -> dict[str, Any]:
        """Everything needed to continue exactly: the lean payload plus the env state."""
        payload = self.lean_payload()
        payload["env_state"] = self.env.get_state()
        return payload

    def lean_payload(self) -> dict[str, Any]:
        """Checkpoint without the env state (a few MB): policies, optimizers, normalizers, lr, schedule position,
        RNG states, env steps and training time. Continue from it with --init-from (fresh env, not bit-exact);
        evaluate.py, export and sim2sim read it like a full checkpoint."""
        return {
            "format": CHECKPOINT_FORMAT,
            "robot": self.cfg.robot,
            "variant": self.cfg.variant,
            "num_envs": self.cfg.num_envs,
            "world_size": self.world,
            "iteration": self.iteration,
            "stage": self.stage,
            "config": dataclasses.asdict(self.cfg),
            "env_config": env_config_to_dict(self.env_cfg),
            "meta": policy_meta(self.cfg.robot, self.cfg.variant),
            "policies": self.alg.state_dict(),
            "rng": host_rng_states(),
            "env_steps": self.env_steps,
            "train_seconds": self.train_seconds,
        }

    def save(self, path: str | os.PathLike | None = None) -> Path | None:
        """Write an atomic checkpoint (rank 0 only); returns its path."""
        if self.rank != 0:
            return None
        path = Path(path) if path else self.run_dir / "checkpoints" / f"model_{self.iteration:06d}.pt"
        payload = self.checkpoint_payload()
        bad = nonfinite_entry(payload["policies"])
        if bad is not None:  # never a NaN checkpoint (periodic, final or Ctrl-C save alike)
            learner = bad.split(".", 1)[0] if self.cooperative else "unified"
            raise DivergenceError(f"refusing to write checkpoint {path} of iteration {self.iteration}: the {learner} "
                                  f"learner's state is not finite (NaN or inf in {bad})")
        encoded = encode_checkpoint(payload, "full")  # once for both copies (load_checkpoint checks its hash)
        write_atomic(path, encoded)
        if path.name != "latest.pt":
            write_atomic(path.parent / "latest.pt", encoded)
        write_atomic(path.parent / "lean.pt", encode_checkpoint(self.lean_payload(), "lean"))
        self._last_saved = (path.parent / "latest.pt", self.iteration)
        if self.videos is not None and not self._interrupted:  # --video-every; none on Ctrl-C / SIGTERM
            self.videos.at_save(self)
        if resume_io.MODEL_PATTERN.match(path.name):  # --keep-checkpoints: the newest model_*.pt only
            resume_io.prune_checkpoints(path.parent, self.cfg.keep_checkpoints, self.iteration)
        return path

    def load(self, path: str | os.PathLike, ck: dict[str, Any] | None = None) -> None:
        """Resume from a checkpoint (ck: it, already loaded) of the same robot, variant and env count (else
        CheckpointError); without a --run-dir the run continues in the checkpoint's own run dir."""
        if ck is None:  # a checkpoint handed in was checked by __init__ already
            ck = load_checkpoint(path)
            check_resumable(ck, self.cfg, path)
        self._restore_learner(ck)
        if ck.get("world_size", 1) == self.world:
            self.env.set_state(ck["env_state"])
        restore_host_rng(ck["rng"])
        if not self.cfg.run_dir:
            self.run_dir = resume_io.checkpoint_run_dir(path, ck) or self.run_dir
        self._resumed = {"path": str(path), "iteration": self.iteration, "stage": int(ck["stage"])}

    def _restore_learner(self, ck: dict[str, Any]) -> None:
        """Schedule position, stage, learner state, env-step and time counters from a checkpoint."""
        self.iteration = int(ck["iteration"])
        if int(ck["stage"]) == 2 and self.stage == 1:
            self._enter_stage2(blend_done=True)
        self.alg.load_state_dict(ck["policies"])
        self.env_steps = int(ck.get("env_steps", 0))
        self.train_seconds = float(ck.get("train_seconds", 0.0))

    def _continue_from(self, ck: dict[str, Any]) -> None:
        """--init-from: the learner and RNGs from a (lean or full) checkpoint, the env left at its fresh reset; a run
        with more FK inputs than the checkpoint's arm actor (--arm-fk-orientation, --arm-orientation-error,
        --arm-fk-position, --arm-target-angles: each block where it sits in the input, the error between a trained
        orientation and position too) continues it through a zero-widened arm actor (same actions at the start;
        ppo/arm_fk.widen_learner_state)."""
        ck_model, model = model_config_from_checkpoint(ck), self.cfg.model
        have = feature_blocks(fk=ck_model.arm_fk_orientation, error=ck_model.arm_orientation_error,
                              position=ck_model.arm_fk_position, target_angles=ck_model.arm_target_angles)
        want = feature_blocks(fk=model.arm_fk_orientation, error=model.arm_orientation_error,
                              position=model.arm_fk_position, target_angles=model.arm_target_angles)
        if self.cooperative and want != have:
            if not set(have) <= set(want):  # _check_fk_input refused this already, naming the flag
                raise CheckpointError(f"checkpoint {self.cfg.init_from}: its arm actor reads the FK inputs "
                                      f"{'+'.join(have)}; this run's {'+'.join(want) or 'none'} leave some out")
            # each new block's zero columns go where the block sits in this run's input (observation, then the
            # blocks in feature_blocks' order), numbered in the checkpoint's layer
            insert, col = [], self.alg.arm.actor_critic.num_actor_obs
            for b in want:
                if b not in have:
                    insert.append((col, BLOCK_DIMS[b]))
                else:
                    col += BLOCK_DIMS[b]
            policies = dict(ck["policies"])
            policies["arm"] = widen_learner_state(policies["arm"], self.alg.arm.actor_critic, insert=insert)
            ck = {**ck, "policies": policies}
            if not self.quiet and self.rank == 0:
                added = ", ".join(f"FK {b}" for b in want if b not in have)
                print(f"init-from: the checkpoint's arm actor gets the inputs {added}, zero-weighted (same actions "
                      "at the start)", file=sys.stderr)
        if self.cooperative and model.loco_ee_target and not ck_model.loco_ee_target:
            policies = dict(ck["policies"])
            policies["loco"] = self._widen_loco(policies["loco"])
            ck = {**ck, "policies": policies}
        self._restore_learner(ck)
        restore_host_rng(ck["rng"])
        if self.stage == 2 and self.cfg.blend_iterations > 0 and self.cfg.two_stage:
            self._update_schedule()

    def _widen_loco(self, state: dict[str, Any]) -> dict[str, Any]:
        """A loco learner state (or a weights-only {"model": ...}) of a policy without the EE-target input, made to
        fit this run's loco with it: actor and critic first layers get the target's columns at their ends, zero-
        weighted (same actions and values at the start; ppo/arm_fk.widen_learner_state)."""
        state = widen_loco_state(state, self.alg.loco.actor_critic)
        T = LOCO_TARGET_STOP - LOCO_TARGET_START
        if not self.quiet and self.rank == 0:
            print(f"the checkpoint's loco policy gets the EE-target input ({T} columns), zero-weighted (same actions "
                  "at the start)", file=sys.stderr)
        return state

    def _start_from_loco(self, ck: dict[str, Any]) -> None:
        """--init-loco-from: the checkpoint's loco learner (its whole state, or the weights of a shipped policy),
        a fresh arm, and the schedule placed at the stage switch."""
        state = ck["policies"]["loco"]
        if self.cfg.model.loco_ee_target and not model_config_from_checkpoint(ck).loco_ee_target:
            state = self._widen_loco(state)
        try:
            if set(state) == {"model"}:  # weights-only (shipped) file: fresh optimizer
                self.alg.loco.actor_critic.load_state_dict(state["model"])
            else:
                self.alg.loco.load_state_dict(state)
        except (RuntimeError, KeyError, TypeError) as exc:
            raise CheckpointError(f"checkpoint {self.cfg.init_loco_from}: its loco policy does not fit this run "
                                  f"({type(exc).__name__})") from None
        self.iteration = self.cfg.switch_iteration
        if self.stage == 1:
            self._enter_stage2()

    # ------------------------------------------------------------------ main loop
    def _log(self, stats: dict[str, float]) -> None:
        """Console line, metrics.jsonl row and TensorBoard scalars of this iteration
        (rank 0: duetwarp.learning.logger)."""
        if self.logger is not None:
            self.logger.log(stats, self.iteration, self.stage)
            if self.iteration % self.cfg.log_interval == 0:  # a sample of the last substep, at the console's pace
                self.env.sim.report_linesearch_cap(f"iteration {self.iteration}")

    def _budget_spent(self, spent: bool) -> bool:
        """Whether the wall-clock budget is spent; under torchrun rank 0 decides for all (no rank stops alone)."""
        if self.world == 1:
            return spent
        flag = torch.tensor([1.0 if spent else 0.0], device=self.torch_device)
        torch.distributed.broadcast(flag, src=0)
        return bool(flag.item() > 0.5)

    def learn(self) -> Path | None:
        """Train until total_iterations; checkpoint every save_interval, at the end and on Ctrl-C / SIGTERM."""
        cfg = self.cfg
        if self.rank == 0:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._lock = resume_io.RunLock.acquire(self.run_dir)  # one trainer per run dir (RunDirBusyError)
            try:
                self._prepare_run_dir()
                self.logger = TrainLogger(self.run_dir, total_iterations=cfg.total_iterations,
                                          log_interval=cfg.log_interval, quiet=self.quiet)
                if cfg.tensorboard:
                    self.logger.open_tensorboard(self.iteration)
            except BaseException:
                self._release_lock()
                raise
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        self._interrupted = False
        for s in old:
            signal.signal(s, self._on_stop_signal)
        if self.logger is not None:
            self.logger.start(self.iteration)
        if self.videos is not None:
            self.videos.previous = self.iteration
        last = None
        start = time.perf_counter()
        budget_s = None if cfg.max_minutes is None else 60.0 * cfg.max_minutes
        try:
            while self.iteration < cfg.total_iterations:
                if self._stop_requested():
                    raise StopAtBoundary()
                t0 = time.perf_counter()
                stats = self.iterate()
                self.train_seconds += time.perf_counter() - t0
                self._log(stats)
                if self.iteration % cfg.save_interval == 0:
                    last = self.save()
                if budget_s is not None and self._budget_spent(time.perf_counter() - start >= budget_s):
                    if self.rank == 0 and not self.quiet:
                        print(f"--max-minutes {cfg.max_minutes:g} reached at iteration {self.iteration}",
                              file=sys.stderr)
                    break
            # the final save runs under the stop-signal handler too: a SIGTERM now (a timeout's, after the
            # --max-minutes break) lets it finish instead of killing the process mid-write
            if self.iteration % cfg.save_interval != 0 or last is None:
                self._final_save = True
                last = self.save()
        except KeyboardInterrupt as exc:
            if isinstance(exc, StopAtBoundary):  # state is at an iteration boundary: the checkpoint is exact
                last = self.save()
                if self.rank == 0 and not self.quiet:
                    print(f"interrupted: checkpoint of iteration {self.iteration} written to {last}", file=sys.stderr)
            elif self.rank == 0 and not self.quiet:
                print(f"interrupted mid-iteration: nothing saved; the last checkpoint is "
                      f"{self.run_dir / 'checkpoints' / 'latest.pt'}", file=sys.stderr)
            raise
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
            self._final_save = False
            if self.logger is not None:
                self.logger.flush()
            self._release_lock()
        return last

    def _release_lock(self) -> None:
        """Release the run dir's lock taken by learn() (if held)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _on_stop_signal(self, signum: int, frame: Any) -> None:
        """SIGINT / SIGTERM during learn(): the first asks to stop at the next iteration boundary (then an exact
        checkpoint is written), a second stops at once without saving."""
        if self._interrupted:
            raise KeyboardInterrupt
        self._interrupted = True
        if self.rank == 0 and not self.quiet and self._final_save:
            print(f"{signal.Signals(signum).name}: finishing the final checkpoint of iteration {self.iteration} "
                  f"(send it again to stop at once, without it)", file=sys.stderr, flush=True)
        elif self.rank == 0 and not self.quiet:
            print(f"{signal.Signals(signum).name}: stopping after iteration {self.iteration + 1} to save an exact "
                  f"checkpoint (send it again to stop at once, without saving)", file=sys.stderr, flush=True)

    def _stop_requested(self) -> bool:
        """Whether a stop signal arrived (on any rank under torchrun, so that all ranks stop together)."""
        if self.world == 1:
            return self._interrupted
        flag = torch.tensor([1.0 if self._interrupted else 0.0], device=self.torch_device)
        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        return bool(flag.item() > 0)

    def _prepare_run_dir(self) -> None:
        """Rank 0 at the start of learn(): name the run dir, write config.json (a resume keeps the run's and adds
        a record), delete stale checkpoint temp files, cut metrics.jsonl to the starting iteration; --overwrite
        deletes the earlier run's files first."""
        cfg = self.cfg
        cleared = resume_io.clear_run(self.run_dir) if self._overwrite_pending else []
        self._overwrite_pending = False  # once: a second learn() of this runner continues its own run
        train = dataclasses.asdict(cfg)
        payload = {"train": train, "env": resume_io.jsonable(dataclasses.asdict(self.env_cfg)),
                   "meta": policy_meta(cfg.robot, cfg.variant), "device": self.device, "world_size": self.world}
        record = None if self._resumed is None else resume_io.resume_record(self._resumed, train, self.device,
                                                                             self.world)
        resume_io.write_run_config(self.run_dir, payload, record)
        stale = resume_io.clean_stale_tmp(self.run_dir / "checkpoints")
        cut = resume_io.truncate_metrics(self.run_dir / "metrics.jsonl", self.iteration)
        if not self.quiet:
            start = (f"resuming {self._resumed['path']} at iteration {self.iteration}" if self._resumed
                     else "new run")
            print(f"run dir: {self.run_dir} ({start}, {cfg.total_iterations} iterations in all)", flush=True)
            if cleared:
                print(f"--overwrite: deleted the earlier run's {', '.join(p.name for p in cleared)}", file=sys.stderr)
            if stale:
                print(f"removed {len(stale)} stale checkpoint temp file(s) of a killed run", file=sys.stderr)
            if cut:
                print(f"metrics.jsonl: dropped {cut} row(s) after iteration {self.iteration}", file=sys.stderr)
