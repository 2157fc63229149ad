"""Forward-kinematics input feature of the arm actor: its current EE orientation, from its own observation.

The original RoboDuet arm actor is fed an adaptation-module estimate of privileged quantities that include its own
EE pose (docs/CONVENTIONS.md, "Policy inputs"); the paper's observation list has only joint angles and base
roll/pitch, from which the actor must infer the EE orientation itself. ``ArmOrientationFK`` computes that
orientation exactly and deployably: the arm joint angles (``arm_q_minus_default`` + the default pose; encoders)
and the trunk's roll and pitch (``base_roll_pitch``; IMU) through the arm's fixed kinematic chain give the rotation
of the EE body (``ee_body``) in the yaw-only base frame, returned as its first two columns flattened column-major
(r11, r21, r31, r12, r22, r32) -- the encoding of the target's ``ee_target_6d`` block. Opt-in with
``ModelConfig.arm_fk_orientation`` (the actor's MLP input grows by 6). The chain constants are rebuilt from the
robot the policy runs on (non-persistent buffers), so a Go1-trained policy uses Go2's chain on Go2.

With ``with_error`` (``ModelConfig.arm_orientation_error``) it also returns the rotation still to make, from that
orientation R to the target's R* (``ee_target_6d``), in the yaw-only frame: E = R* R^T as (v, c) with
v = vee((E - E^T) / 2) = sin(theta) * axis and c = (trace(E) - 1) / 2 = cos(theta), theta the rotation angle (zeta
of the evaluation at this instant). Smooth everywhere (no log map), near zero error v is the rotation vector
theta * axis and c = 1; (v, c) together fix theta in [0, pi]. It adds no information (both rotations are in the
observation), only the representation a controller uses, so the MLP need not learn the rotation algebra.

With ``with_target_angles`` (``ModelConfig.arm_target_angles``) it also returns the target's three included angles
(alpha, beta, gamma) [rad] in the yaw-only frame, from ``ee_target_6d``: the coordinates the EE-tracking reward
compares (kernels/reward_terms.py, r_ee_tracking) and the form in which the original's arm observation carries the
target (``commands_arm_obs[:, 3:6]`` from ``quat_to_angle``, go1_gym/envs/automatic/legged_robot.py). From the 6D
the MLP would have to form beta and gamma itself (gamma = atan2(r13, r33) needs the third column, a cross product of
the two it gets). Last in the output, after the position.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import torch
from torch import nn

from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots
from duetwarp.tables.robot_spec import get_robot

FEATURE_DIM = 6
"""Width of the FK feature: two rotation-matrix columns [-]."""
ERROR_DIM = 4
"""Width of the orientation-error feature: sin(theta) * axis (3) and cos(theta) (1) [-]."""
POSITION_DIM = 3
"""Width of the FK position feature: the EE point relative to the trunk origin in the yaw-only frame [m]."""
TARGET_ANGLES_DIM = 3
"""Width of the target-angles feature: the target's included angles alpha, beta, gamma [rad]."""


BLOCK_DIMS: dict[str, int] = {"orientation": FEATURE_DIM, "error": ERROR_DIM, "position": POSITION_DIM,
                              "target_angles": TARGET_ANGLES_DIM}
"""Width of each FK feature block (feature_blocks' names), in input order."""


def feature_blocks(*, fk: bool, error: bool, position: bool = False, target_angles: bool = False) -> tuple[str, ...]:
    """Names of the arm actor's FK feature blocks, in input order (orientation, error, position, target_angles);
    ValueError if a block other than the orientation is asked for without it (they follow it in the input)."""
    if (error or position or target_angles) and not fk:
        raise ValueError("the orientation-error, FK position and target-angle inputs need the FK orientation input "
                         "(--arm-fk-orientation)")
    return tuple(n for n, on in (("orientation", fk), ("error", error), ("position", position),
                                 ("target_angles", target_angles)) if on)


def feature_dim(*, fk: bool, error: bool, position: bool = False, target_angles: bool = False) -> int:
    """Extra arm-actor inputs of a model: 6 with the FK orientation, + 4 with the orientation error, + 3 with the
    FK position, + 3 with the target's included angles (in that order)."""
    return sum(BLOCK_DIMS[b] for b in feature_blocks(fk=fk, error=error, position=position,
                                                      target_angles=target_angles))


def arm_chain_offsets(robot: str) -> tuple[np.ndarray, np.ndarray]:
    """(body_pos (K, 3) [m], ee_offset (3,) [m]) of the chain of arm_chain: body k's origin in its parent's frame, and
    the EE point in the EE body's frame (RobotSpec.ee_offset); the arm hinges sit at their bodies' origins."""
    spec = get_robot(robot)
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    base, b, chain = m.body(spec.base_body).id, m.body(spec.ee_body).id, []
    while b != base:
        chain.append(b)
        b = int(m.body_parentid[b])
    for c in chain:
        for j in range(m.body_jntadr[c], m.body_jntadr[c] + m.body_jntnum[c]):
            if m.body_jntnum[c] > 0 and np.abs(m.jnt_pos[j]).max() > 1e-9:
                raise ValueError(f"{robot}: joint of body {m.body(c).name} is not at the body origin")
    return np.stack([m.body_pos[c] for c in reversed(chain)]), np.asarray(spec.ee_offset, dtype=np.float64)


def arm_chain(robot: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fixed (K, 3, 3), axes (6, 3), joint_at (K,)) of the chain from the trunk to the EE body of a robot's MJCF:
    body k's rotation relative to its parent is fixed[k] then, if joint_at[k] >= 0, the rotation about
    axes[joint_at[k]] (body frame) by that arm joint's angle."""
    spec = get_robot(robot)
    m = mujoco.MjModel.from_xml_path(str(spec.mjcf_path))
    base = m.body(spec.base_body).id
    chain = []
    b = m.body(spec.ee_body).id
    while b != base:
        if b == 0:
            raise ValueError(f"{robot}: {spec.ee_body} is not below {spec.base_body}")
        chain.append(b)
        b = int(m.body_parentid[b])
    chain.reverse()
    arm_joint = {m.joint(n).id: i for i, n in enumerate(spec.arm_joint_names)}
    fixed, joint_at, axes = [], [], np.zeros((len(spec.arm_joint_names), 3))
    for b in chain:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_quat[b])
        fixed.append(R.reshape(3, 3))
        joints = [j for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]) if m.body_jntnum[b] > 0]
        arm = [arm_joint[j] for j in joints if j in arm_joint]
        if len(joints) != len(arm) or len(arm) > 1:
            raise ValueError(f"{robot}: body {m.body(b).name} between trunk and EE has joints other than one arm hinge")
        joint_at.append(arm[0] if arm else -1)
        if arm:
            axes[arm[0]] = m.jnt_axis[joints[0]]
    if sorted(j for j in joint_at if j >= 0) != list(range(len(spec.arm_joint_names))):
        raise ValueError(f"{robot}: the chain to {spec.ee_body} does not hold every arm joint once")
    return np.stack(fixed), axes, np.asarray(joint_at)


def _cross_matrices(axes: np.ndarray) -> np.ndarray:
    """Cross-product matrices K [J, 3, 3] of unit axes [J, 3] (K v = axis x v)."""
    K = np.zeros((len(axes), 3, 3))
    for j, (x, y, z) in enumerate(axes):
        K[j] = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    return K


class ArmOrientationFK(nn.Module):
    """Arm observation [B, 31] -> current EE orientation in the yaw-only frame, 6D [B, 6], with ``with_error`` the
    rotation to the target (v [B, 3], c [B, 1]) after it, with ``with_position`` the EE point relative to the
    trunk origin in the yaw-only frame [m] (B, 3), and with ``with_target_angles`` the target's included angles
    [rad] (B, 3) last (see the module doc)."""

    def __init__(self, robot: str, *, with_error: bool = False, with_position: bool = False,
                 with_target_angles: bool = False) -> None:
        """Chain constants of the robot's arm and the observation offsets of ARM_OBS_LAYOUT."""
        super().__init__()
        self.with_error = bool(with_error)
        self.with_position = bool(with_position)
        self.with_target_angles = bool(with_target_angles)
        fixed, axes, joint_at = arm_chain(robot)
        body_pos, ee_offset = arm_chain_offsets(robot)
        spec = get_robot(robot)
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        self.register_buffer("fixed", f32(fixed), persistent=False)
        K = _cross_matrices(axes)
        self.register_buffer("cross", f32(K), persistent=False)  # Rodrigues: R = I + sin(q) K + (1 - cos(q)) K^2
        self.register_buffer("cross_sq", f32(K @ K), persistent=False)
        self.register_buffer("eye", torch.eye(3), persistent=False)
        self.register_buffer("default_q", f32(spec.default_arm_q), persistent=False)
        self.register_buffer("body_pos", f32(body_pos), persistent=False)
        self.register_buffer("ee_offset", f32(ee_offset), persistent=False)
        self.joint_at = [int(j) for j in joint_at]
        slots = block_slots(ARM_OBS_LAYOUT)
        q, rp, tgt = slots["arm_q_minus_default"], slots["base_roll_pitch"], slots["ee_target_6d"]
        if set(q.scales) != {1.0} or set(rp.scales) != {1.0} or set(tgt.scales) != {1.0}:
            raise ValueError("ArmOrientationFK expects unscaled arm_q_minus_default, base_roll_pitch and ee_target_6d "
                             "blocks")
        self.q_offset, self.rp_offset, self.target_offset = q.offset, rp.offset, tgt.offset

    def forward(self, arm_obs: torch.Tensor) -> torch.Tensor:
        """(r11, r21, r31, r12, r22, r32) [B, 6] of R = R_yaw^T R_ee, from raw (unnormalized) arm observations; with
        the error, then (v, c) [B, 4] of E = R* R^T."""
        q = arm_obs[:, self.q_offset:self.q_offset + 6] + self.default_q
        roll, pitch = arm_obs[:, self.rp_offset], arm_obs[:, self.rp_offset + 1]
        sr, cr, sp, cp = torch.sin(roll), torch.cos(roll), torch.sin(pitch), torch.cos(pitch)
        zero, one = torch.zeros_like(roll), torch.ones_like(roll)
        Rx = torch.stack([one, zero, zero, zero, cr, -sr, zero, sr, cr], dim=1).view(-1, 3, 3)
        Ry = torch.stack([cp, zero, sp, zero, one, zero, -sp, zero, cp], dim=1).view(-1, 3, 3)
        R = Ry @ Rx  # trunk in the yaw-only frame: Z-Y-X Euler without the yaw
        p = torch.zeros_like(R[:, :, 0])  # body origin relative to the trunk origin, yaw-only frame [m]
        for k, j in enumerate(self.joint_at):
            p = p + R @ self.body_pos[k]
            R = R @ self.fixed[k]
            if j >= 0:
                s, c = torch.sin(q[:, j])[:, None, None], torch.cos(q[:, j])[:, None, None]
                R = R @ (self.eye + s * self.cross[j] + (1.0 - c) * self.cross_sq[j])
        out = [torch.cat([R[:, :, 0], R[:, :, 1]], dim=1)]
        T = target_rotation(arm_obs[:, self.target_offset:self.target_offset + 6]) if (
            self.with_error or self.with_target_angles) else R
        if self.with_error:
            E = T @ R.transpose(1, 2)
            v = 0.5 * torch.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], dim=1)
            c = 0.5 * (E[:, 0, 0] + E[:, 1, 1] + E[:, 2, 2] - 1.0)
            out += [v, c[:, None]]
        if self.with_position:
            out.append(p + R @ self.ee_offset)
        if self.with_target_angles:
            out.append(included_angles(T))
        return torch.cat(out, dim=1) if len(out) > 1 else out[0]


def included_angles(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> the paper's included angles [alpha, beta, gamma] (..., 3) [rad]:
    atan2(r21, r11), atan2(r32, r22), atan2(r13, r33), as metrics.included_angles_of_matrix."""
    return torch.stack([torch.atan2(m[..., 1, 0], m[..., 0, 0]), torch.atan2(m[..., 2, 1], m[..., 1, 1]),
                        torch.atan2(m[..., 0, 2], m[..., 2, 2])], dim=-1)


def target_rotation(six: torch.Tensor) -> torch.Tensor:
    """Rotation matrices [B, 3, 3] from 6D [B, 6] (first two columns, column-major): Gram-Schmidt, third = cross."""
    a, b = six[:, 0:3], six[:, 3:6]
    x = a / torch.sqrt((a * a).sum(dim=1, keepdim=True)).clamp_min(1e-9)  # (TorchScript: no norm(dim=) overload)
    b = b - (x * b).sum(dim=1, keepdim=True) * x
    y = b / torch.sqrt((b * b).sum(dim=1, keepdim=True)).clamp_min(1e-9)
    return torch.stack([x, y, torch.cross(x, y, dim=1)], dim=2)


def widen_learner_state(state: dict, target: nn.Module, first_layer: str = "actor.0.weight", *,
                        columns: int = FEATURE_DIM, insert: Sequence[tuple[int, int]] | None = None) -> dict:
    """A PPO learner state (``{"model", "optimizer", ...}``) of an arm actor without the FK input (or without some
    of its blocks), made to fit ``target`` (the same ActorCritic built with them): the first actor layer gets zero
    input columns, ``columns`` of them at the end (where ArmOrientationFK's output is appended) or, with
    ``insert``, ``count`` of them before each trained column ``at`` of its ``(at, count)`` pairs (numbered in the
    trained layer; a block between two trained ones, e.g. the error between the FK orientation and position, goes
    in the middle), so the widened actor's actions equal the original's until training moves them. Adam's first
    moment of the new columns is 0 and its second moment the mean of its row's existing columns (per hidden unit),
    so their first updates are as large as the trained columns' rather than sign-like steps of ~3 learning rates.
    Everything else is returned unchanged."""
    params = dict(target.named_parameters())
    want = params[first_layer].shape
    old = state["model"][first_layer]
    blocks = sorted(insert) if insert is not None else [(old.shape[1], columns)]
    added = sum(n for _, n in blocks)
    if old.shape[0] != want[0] or old.shape[1] + added != want[1]:
        raise ValueError(f"{first_layer} is {tuple(old.shape)}; widening by {added} input columns does not "
                         f"give the target's {tuple(want)}")
    if any(not 0 <= at <= old.shape[1] or n < 1 for at, n in blocks):
        raise ValueError(f"{first_layer} has {old.shape[1]} input columns; cannot insert {blocks}")

    def widened(x: torch.Tensor, fill: torch.Tensor) -> torch.Tensor:
        """x [rows, old columns] with the column fill [rows, 1] repeated at each insertion."""
        parts, last = [], 0
        for at, n in blocks:
            parts += [x[:, last:at], fill.expand(-1, n)]
            last = at
        return torch.cat(parts + [x[:, last:]], dim=1)

    model = dict(state["model"])
    model[first_layer] = widened(old, old.new_zeros(old.shape[0], 1))
    opt = dict(state["optimizer"])
    opt_state = dict(opt["state"])
    k = list(params).index(first_layer)  # the optimizer numbers parameters in this order
    if k in opt_state:
        moments = dict(opt_state[k])
        m, v = moments["exp_avg"], moments["exp_avg_sq"]
        moments["exp_avg"] = widened(m, m.new_zeros(m.shape[0], 1))
        moments["exp_avg_sq"] = widened(v, v.mean(dim=1, keepdim=True))
        opt_state[k] = moments
    opt["state"] = opt_state
    return {**state, "model": model, "optimizer": opt}


__all__ = ["ArmOrientationFK", "BLOCK_DIMS", "ERROR_DIM", "FEATURE_DIM", "POSITION_DIM", "arm_chain",
           "arm_chain_offsets", "feature_blocks", "feature_dim", "target_rotation", "widen_learner_state"]
