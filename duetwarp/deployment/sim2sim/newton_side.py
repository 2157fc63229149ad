"""Newton side of sim-to-sim: the DuetEnv of the targets, its resets and frozen commands, the Newton ->
MuJoCo state transfer and the Newton run with the checkpoint's training-side policies."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import torch

from duetwarp.config import is_cooperative
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.deployment.export import policies_from_checkpoint
from duetwarp.tables.obs_layout import BASE_COL, BASE_VEL_COLS, CMD_BODY
from duetwarp.learning.policy_io import act_deterministic
from duetwarp.deployment.sim2sim.mujoco_side import MujocoReplay
from duetwarp.deployment.sim2sim.protocol import Sim2SimProtocol, record_steps, rot6d_to_mat, summarize_run


# ----------------------------------------------------------------------------------------------
# Newton <-> MuJoCo state transfer
# ----------------------------------------------------------------------------------------------
def newton_qpos(env: Any, world: int, replay: MujocoReplay) -> np.ndarray:
    """MuJoCo qpos of Newton world `world` (base pose with xyzw -> wxyz, joints matched by name)."""
    lay = env.sim.layout
    q = env.sim.state_0.joint_q.numpy().reshape(env.num_envs, lay.coord_count)[world].astype(np.float64)
    i = replay.idx
    out = replay.data.qpos.copy()
    out[i.root_qpos:i.root_qpos + 3] = q[0:3]
    out[i.root_qpos + 3:i.root_qpos + 7] = (q[6], q[3], q[4], q[5])
    out[i.leg_qpos] = q[lay.leg_coord]
    out[i.arm_qpos] = q[lay.arm_coord]
    out[i.grip_qpos] = q[lay.gripper_coord]
    return out


def copy_newton_state(env: Any, world: int, replay: MujocoReplay) -> None:
    """Copy Newton world `world` (pose, joint qd, commands, gait counter, last actions, EE target) into MuJoCo."""
    lay = env.sim.layout
    replay.data.qpos[:] = newton_qpos(env, world, replay)
    qd = env.sim.state_0.joint_qd.numpy().reshape(env.num_envs, lay.dof_count)[world].astype(np.float64)
    i = replay.idx
    replay.data.qvel[:] = 0.0
    replay.data.qvel[i.leg_dof] = qd[lay.leg_dof]
    replay.data.qvel[i.arm_dof] = qd[lay.arm_dof]
    mujoco.mj_forward(replay.model, replay.data)
    replay.commands = env.commands.numpy()[world].astype(np.float64)
    replay.gait_t = float(env.gait_phase.numpy()[world])
    replay.last_leg_actions = env.last_leg_actions.numpy()[world].astype(np.float64)
    replay.last_arm_actions = env.last_arm_actions.numpy()[world].astype(np.float64)
    tr = env.ee_target_rpy.numpy()[world].astype(np.float64)
    replay.set_commands(replay.commands[:3], np.concatenate([env.ee_target.numpy()[world, :3], tr]))

def make_newton_env(robot: str, n: int, cfg: EnvConfig | None = None) -> Any:
    """DuetEnv on the CPU for sim-to-sim: stage 2, no randomization, deterministic default-pose resets."""
    from duetwarp.simulation.env import DuetEnv

    cfg = cfg or sim2sim_env_config()
    return DuetEnv(robot, n, device="cpu", cfg=cfg, stage=2)


def sim2sim_env_config(trained: EnvConfig | None = None) -> EnvConfig:
    """The env config a checkpoint trained with (None: today's defaults) under env_config.EVALUATION_PROTOCOL, with
    every reset randomization off too (joints at default, zero base velocity and motor offset)."""
    from duetwarp.simulation.env_config import evaluation_env_config

    return evaluation_env_config(trained, seed=0, init_joint_scale=(1.0, 1.0), init_base_vel=0.0,
                                 motor_offset_range=(0.0, 0.0))


def reset_newton(env: Any, targets: list[tuple[str, np.ndarray]]) -> None:
    """reset_all, zero pitch/roll commands and set the frozen targets (one target per world)."""
    env.reset_all()
    c = env.commands.numpy()
    c[:, CMD_BODY] = 0.0
    env.commands.assign(c)
    tg = np.stack([t for _, t in targets])
    env.set_commands(velocity=tg[:, 0:3], ee_lpy_rpy=tg[:, 3:9], freeze=True)


def run_newton(env: Any, ck: dict[str, Any], targets: list[tuple[str, np.ndarray]],
               proto: Sim2SimProtocol) -> list[dict[str, Any]]:
    """Run all targets at once in DuetEnv (world k = target k) with the checkpoint's training-side policies."""
    import warp as wp

    if env.num_envs != len(targets):
        raise ValueError(f"env has {env.num_envs} worlds for {len(targets)} targets")
    alg = policies_from_checkpoint(ck)
    coop = is_cooperative(ck["variant"])
    v = env.torch()
    base, ee = wp.to_torch(env.base_state), wp.to_torch(env.ee_state)
    total, meas, settle = proto.steps(env.dt)
    hist: dict[str, list] = {"h": [], "vel": [], "ee": [], "done": []}
    with torch.no_grad():
        for _ in range(total):
            act_deterministic(alg, coop, v)
            env.step()
            hist["h"].append(base[:, BASE_COL["z"]].numpy().copy())
            hist["vel"].append(base[:, BASE_VEL_COLS].numpy().copy())
            hist["ee"].append(ee.numpy().copy())
            hist["done"].append(v.dones.numpy().copy())
    h, vel, eest, done = (np.asarray(hist[k], np.float64) for k in ("h", "vel", "ee", "done"))
    out = []
    for k, (name, tgt) in enumerate(targets):
        steps = iter(range(total))

        def step() -> tuple:
            """Replay the recorded step t of world k."""
            t = next(steps)
            return h[t, k], vel[t, k], eest[t, k, 0:3], rot6d_to_mat(eest[t, k, 6:12]), done[t, k] > 0

        out.append({"name": name, **summarize_run(tgt, record_steps(total, meas, settle, step), proto)})
    return out


def initial_obs_difference(env: Any, replay: MujocoReplay, targets: list[tuple[str, np.ndarray]]) -> float:
    """Max |MuJoCo obs - DuetEnv obs| over all worlds right after reset_newton (same state copied into MuJoCo)."""
    worst = 0.0
    lo_n, ao_n = env.loco_obs.numpy(), env.arm_obs.numpy()
    for k in range(len(targets)):
        replay.reset(newton_qpos(env, k, replay))
        replay.set_commands(targets[k][1][0:3], targets[k][1][3:9])
        lo, ao = replay.observe()
        worst = max(worst, float(np.abs(lo - lo_n[k]).max()), float(np.abs(ao - ao_n[k]).max()))
    return worst
