"""Native MuJoCo side of sim-to-sim: the MuJoCo model of a robot with DuetEnv's control settings, the
numpy observation/action replay of a policy (MujocoReplay), exported policy files, and the MuJoCo run of
the targets."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import mujoco
import numpy as np
import torch

from duetwarp.simulation.env_config import EnvConfig
from duetwarp.deployment.export import OUTPUT_NAMES
from duetwarp.tables.robot_spec import RobotSpec
from duetwarp.checkpoint import CheckpointError, file_sha256
from duetwarp.deployment.sim2sim.protocol import (GAIT_FREQUENCY, PolicyFn, Sim2SimProtocol, euler_zyx_to_mat,
                                                  gait_clock, lpy_of_point, quat_wxyz_to_rpy, record_steps, rot_6d,
                                                  rot_z, summarize_run)


# ----------------------------------------------------------------------------------------------
# native MuJoCo replay
# ----------------------------------------------------------------------------------------------
@dataclass
class MjIndex:
    """Address tables of the native MuJoCo model, found by name."""

    leg_qpos: np.ndarray
    leg_dof: np.ndarray
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    grip_qpos: np.ndarray
    leg_act: np.ndarray
    arm_act: np.ndarray
    grip_act: np.ndarray
    root_qpos: int
    root_dof: int
    base_body: int
    ee_body: int


def _joint_id(m: mujoco.MjModel, name: str) -> int:
    """Joint id by name (KeyError with the name if missing)."""
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
    if j < 0:
        raise KeyError(f"joint '{name}' not in the MuJoCo model")
    return j


def _actuator_for_joint(m: mujoco.MjModel, joint: int) -> int:
    """Id of the single actuator whose transmission is this joint."""
    ids = [a for a in range(m.nu)
           if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == joint]
    if len(ids) != 1:
        raise ValueError(f"expected one actuator on joint {joint}, found {len(ids)}")
    return ids[0]


def build_mujoco_model(spec: RobotSpec, cfg: EnvConfig | None = None) -> tuple[mujoco.MjModel, MjIndex]:
    """Load spec.scene_path and apply DuetEnv's physics/control settings; returns (model, index)."""
    cfg = cfg or EnvConfig()
    m = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    m.opt.timestep = cfg.sim.dt
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    m.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL if cfg.sim.cone == "pyramidal" else mujoco.mjtCone.mjCONE_ELLIPTIC
    m.opt.impratio = cfg.sim.impratio
    m.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    m.opt.iterations = cfg.sim.iterations
    m.opt.ls_iterations = cfg.sim.ls_iterations
    m.geom_friction[:, 0] = cfg.sim.ground_friction
    groups = ((spec.leg_joint_names, spec.leg_kp, spec.leg_kd, spec.leg_effort_limit, spec.leg_armature),
              (spec.arm_joint_names, spec.arm_kp, spec.arm_kd, spec.arm_effort_limit, spec.arm_armature),
              (spec.gripper_joint_names, spec.gripper_kp, spec.gripper_kd, spec.gripper_effort_limit,
               spec.gripper_armature))
    acts: list[np.ndarray] = []
    for names, kp, kd, effort, arm in groups:
        n = len(names)
        kp, kd, effort, arm = (np.broadcast_to(np.asarray(v, float), (n,)) for v in (kp, kd, effort, arm))
        ids = []
        for k, name in enumerate(names):
            j = _joint_id(m, name)
            a = _actuator_for_joint(m, j)
            m.actuator_gainprm[a, :] = 0.0
            m.actuator_biasprm[a, :] = 0.0
            m.actuator_gainprm[a, 0] = kp[k]
            m.actuator_biasprm[a, 1] = -kp[k]
            m.actuator_biasprm[a, 2] = -kd[k]
            m.actuator_forcerange[a] = (-effort[k], effort[k])
            m.actuator_forcelimited[a] = 1
            m.actuator_ctrllimited[a] = 0
            m.jnt_actfrcrange[j] = (-effort[k], effort[k])
            m.dof_armature[m.jnt_dofadr[j]] = arm[k]
            ids.append(a)
        acts.append(np.asarray(ids))
    qadr = lambda names: np.array([m.jnt_qposadr[_joint_id(m, n)] for n in names])  # noqa: E731
    dadr = lambda names: np.array([m.jnt_dofadr[_joint_id(m, n)] for n in names])  # noqa: E731
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.base_body)
    root = int(m.body_jntadr[base])
    if root < 0 or m.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"{spec.name}: body {spec.base_body} has no free joint")
    idx = MjIndex(leg_qpos=qadr(spec.leg_joint_names), leg_dof=dadr(spec.leg_joint_names),
                  arm_qpos=qadr(spec.arm_joint_names), arm_dof=dadr(spec.arm_joint_names),
                  grip_qpos=qadr(spec.gripper_joint_names), leg_act=acts[0], arm_act=acts[1], grip_act=acts[2],
                  root_qpos=int(m.jnt_qposadr[root]), root_dof=int(m.jnt_dofadr[root]), base_body=base,
                  ee_body=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.ee_body))
    return m, idx


class MujocoReplay:
    """One robot in native MuJoCo driven by a deploy policy at 50 Hz, observations from numpy."""

    def __init__(self, spec: RobotSpec, policy: PolicyFn, cfg: EnvConfig | None = None) -> None:
        """Build the configured model and data; call reset() before stepping."""
        self.spec = spec
        self.cfg = cfg or EnvConfig()
        self.policy = policy
        self.model, self.idx = build_mujoco_model(spec, self.cfg)
        self.data = mujoco.MjData(self.model)
        self.decimation = self.cfg.sim.decimation
        self.dt = self.cfg.sim.dt * self.decimation
        self.reset()

    def reset(self, qpos: np.ndarray | None = None) -> None:
        """Default pose at init_base_height, identity orientation, zero velocity (or the given qpos); zero history."""
        m, d, i, s = self.model, self.data, self.idx, self.spec
        mujoco.mj_resetData(m, d)
        if qpos is None:
            d.qpos[i.root_qpos:i.root_qpos + 7] = (0.0, 0.0, s.init_base_height, 1.0, 0.0, 0.0, 0.0)
            d.qpos[i.leg_qpos] = s.default_leg_q
            d.qpos[i.arm_qpos] = s.default_arm_q
            d.qpos[i.grip_qpos] = s.default_gripper_q
        else:
            d.qpos[:] = qpos
        d.qvel[:] = 0.0
        d.ctrl[i.leg_act] = s.default_leg_q
        d.ctrl[i.arm_act] = s.default_arm_q
        d.ctrl[i.grip_act] = s.default_gripper_q
        mujoco.mj_forward(m, d)
        self.commands = np.zeros(5)
        self.gait_t = 0.0
        self.last_leg_actions = np.zeros(12)
        self.last_arm_actions = np.zeros(8)
        self.ee_lpy = np.zeros(3)
        self.ee_6d = np.zeros(6)

    def set_commands(self, velocity: Sequence[float], ee_lpy_rpy: Sequence[float]) -> None:
        """Velocity command (vx, vy m/s, wz rad/s) and EE target (l m, p, y, roll, pitch, yaw rad); keeps pitch/roll."""
        self.commands[:3] = velocity
        t = np.asarray(ee_lpy_rpy, float)
        self.ee_lpy = t[:3].copy()
        self.ee_6d = rot_6d(euler_zyx_to_mat(*t[3:6]))

    # ---------------------------------------------------------------- measurements
    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Trunk origin [m] and rotation matrix (world)."""
        b = self.idx.base_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def ee_in_yaw_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(l, p, y) of the EE point and the EE rotation, both in the yaw-only frame 0.38 m above the ground."""
        d, e = self.data, self.idx.ee_body
        p_base, R_base = self.base_pose()
        R_ee = d.xmat[e].reshape(3, 3)
        p_ee = d.xpos[e] + R_ee @ np.asarray(self.spec.ee_offset)
        R_yaw = rot_z(math.atan2(R_base[1, 0], R_base[0, 0]))  # heading of the trunk x axis
        rel = np.array([p_ee[0] - p_base[0], p_ee[1] - p_base[1], p_ee[2] - self.cfg.commands.ee_frame_height])
        return lpy_of_point(R_yaw.T @ rel), R_yaw.T @ R_ee

    def base_velocity(self) -> np.ndarray:
        """(vx, vy [m/s] of the trunk origin, wz [rad/s]) in the trunk frame."""
        d, r = self.data, self.idx.root_dof
        _, R = self.base_pose()
        v_body = R.T @ d.qvel[r:r + 3]  # free joint: world-frame linear velocity of the body origin
        w_body = d.qvel[r + 3:r + 6]  # free joint: angular velocity in the body frame
        return np.array([v_body[0], v_body[1], w_body[2]])

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """(loco_obs [47], arm_obs [31]) float64, the layouts of duetwarp.tables.obs_layout, clipped to +-obs_clip."""
        d, i, s = self.data, self.idx, self.spec
        rpy = quat_wxyz_to_rpy(d.xquat[i.base_body])
        c = self.commands
        loco = np.concatenate([
            d.qpos[i.leg_qpos] - np.asarray(s.default_leg_q),
            0.05 * d.qvel[i.leg_dof],
            rpy[:2],
            [2.0 * c[0], 2.0 * c[1], 0.25 * c[2], c[3], c[4]],
            gait_clock(self.gait_t, c),
            self.last_leg_actions,
        ])
        arm = np.concatenate([
            d.qpos[i.arm_qpos] - np.asarray(s.default_arm_q),
            0.05 * d.qvel[i.arm_dof],
            self.ee_lpy,
            self.ee_6d,
            rpy[:2],
            self.last_arm_actions,
        ])
        clip = self.cfg.obs_clip
        return np.clip(loco, -clip, clip), np.clip(arm, -clip, clip)

    # ---------------------------------------------------------------- control
    @torch.no_grad()
    def step(self) -> None:
        """One 0.02 s policy step: observe, act, guidance -> next pitch/roll command, 4 physics substeps."""
        loco, arm = self.observe()
        f32 = lambda x: torch.from_numpy(x[None].astype(np.float32))  # noqa: E731
        out = self.policy(f32(loco), f32(arm))
        leg_t, arm_t, guid, leg_a, arm_a = (np.asarray(o, dtype=np.float64).reshape(-1) for o in out)
        d, i = self.data, self.idx
        d.ctrl[i.leg_act] = leg_t
        d.ctrl[i.arm_act] = arm_t
        d.ctrl[i.grip_act] = self.spec.default_gripper_q
        self.commands[3:5] = guid  # read by the NEXT observation (the env's one-step delay)
        for _ in range(self.decimation):
            mujoco.mj_step(self.model, d)
        # mj_step leaves xpos/xquat/xmat at the pre-integration state of its last substep; recompute the
        # kinematics of the new qpos so observations and measurements match it (no effect on the dynamics)
        mujoco.mj_kinematics(self.model, d)
        self.last_leg_actions = leg_a
        self.last_arm_actions = arm_a
        self.gait_t = (self.gait_t + self.dt * GAIT_FREQUENCY) % 1.0


def check_policy_file(policy_file: str | Path, checkpoint: str | Path) -> dict[str, Any]:
    """Check that an exported policy file belongs to checkpoint; returns its sidecar (CheckpointError if not).

    The sidecar ``policy.json`` next to the file (written by duetwarp.deployment.export) must name the checkpoint's
    SHA-256 and list the file's own SHA-256 (so a file exported from another checkpoint, or changed since, is
    refused instead of showing up as sim-to-sim gaps).
    """
    path, checkpoint = Path(policy_file), Path(checkpoint)
    if not path.is_file():
        raise CheckpointError(f"exported policy not found: {path}")
    side = path.with_name("policy.json")
    if not side.is_file():
        raise CheckpointError(f"--policy-file {path}: no policy.json sidecar next to it, so it cannot be checked "
                              f"against {checkpoint}; export the checkpoint "
                              f"(python -m duetwarp.deployment.export CK --out DIR)")
    try:
        meta = json.loads(side.read_text())
    except json.JSONDecodeError:
        raise CheckpointError(f"--policy-file {path}: {side} is not valid JSON") from None
    want = file_sha256(checkpoint)
    got = str(meta.get("checkpoint_sha256", ""))
    if got != want:
        raise CheckpointError(f"--policy-file {path} was exported from another checkpoint (sidecar checkpoint "
                              f"sha256 {got[:12] or 'missing'}..., {checkpoint} has {want[:12]}...); "
                              f"export {checkpoint} or pass the checkpoint it came from")
    own = file_sha256(path)
    if own not in {str(f.get("sha256")) for f in (meta.get("files") or {}).values() if isinstance(f, dict)}:
        raise CheckpointError(f"--policy-file {path} is not one of the files its sidecar {side} lists (changed "
                              f"after export?); export the checkpoint again")
    return meta


def policy_from_file(path: str | Path) -> PolicyFn:
    """Callable of an exported policy file (.ts TorchScript or .onnx via onnxruntime)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"exported policy not found: {path}")
    if path.suffix == ".onnx":
        import onnxruntime as ort

        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

        def run(lo: torch.Tensor, ao: torch.Tensor) -> list[torch.Tensor]:
            """ONNX forward."""
            res = sess.run(list(OUTPUT_NAMES), {"loco_obs": lo.numpy(), "arm_obs": ao.numpy()})
            return [torch.from_numpy(r) for r in res]

        return run
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.load(str(path))

def run_mujoco(spec: RobotSpec, policy: PolicyFn, targets: list[tuple[str, np.ndarray]],
               proto: Sim2SimProtocol, cfg: EnvConfig | None = None,
               start_qpos: Sequence[np.ndarray] | None = None) -> list[dict[str, Any]]:
    """Replay every target in native MuJoCo (one robot, sequentially); returns per-target summaries."""
    rep = MujocoReplay(spec, policy, cfg)
    total, meas, settle = proto.steps(rep.dt)
    out = []
    for k, (name, tgt) in enumerate(targets):
        rep.reset(None if start_qpos is None else start_qpos[k])
        rep.set_commands(tgt[0:3], tgt[3:9])

        def step() -> tuple:
            """One policy step + measurement."""
            rep.step()
            lpy, R = rep.ee_in_yaw_frame()
            return float(rep.data.xpos[rep.idx.base_body][2]), rep.base_velocity(), lpy, R, False

        out.append({"name": name, **summarize_run(tgt, record_steps(total, meas, settle, step), proto)})
    return out
