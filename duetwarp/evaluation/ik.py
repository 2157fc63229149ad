"""Batched inverse kinematics of the ARX5 arm with Newton's ``newton.ik`` (Levenberg-Marquardt), all envs at once.

The IK runs on a separate Newton model of the arm chain alone (``robots/arx5.xml``: arm_base fixed at the
origin, joints j1..j6; the two fingers are left out since they do not move link6).  Its joint limits are
those of the robot file, intersected with what the env's arm action can command (default +- clip * scale).

Frames and units: IK targets are in the **arm frame** (arm_base body frame, m / xyzw quaternion); the EE
point is arm_link6 + ``spec.ee_offset`` (0.1 m along link6 x), the orientation is link6's.  Use
:meth:`ArmIK.set_yaw_targets` to convert the env's yaw-frame targets from the current trunk poses.

A solve is *accepted* when the (limit-clamped) solution's EE point error is <= ``max_distance`` (m) and its
orientation error (geodesic angle, rad) is <= ``max_angle``; otherwise it is an IK failure.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

import newton
import newton.ik as ik

from duetwarp.kernels import ik_kernels as IK
from duetwarp.tables.metrics import axis_angle_matrix
from duetwarp.tables.robot_spec import RobotSpec

ARM_MJCF = "arx5.xml"
"""Arm-only robot file next to the robot files (same arm chain and joint limits as every <quadruped>_arx5.xml)."""


@dataclass(frozen=True)
class IKConfig:
    """Solver settings of :class:`ArmIK` (defaults chosen on CPU tests: reachable targets converge to < 1 mm)."""

    seeds: int = 16
    """Candidate seeds per target for the first solve: the current arm pose plus Gaussian perturbations."""
    seed_noise: float = 0.8
    """Standard deviation of the seed perturbations [rad]."""
    iterations: int = 48
    """LM iterations of the first (multi-seed) solve."""
    track_iterations: int = 6
    """LM iterations of the per-step warm-started re-solve (the base moves a little between steps)."""
    pos_weight: float = 1.0
    """Residual weight of the EE point error [1/m]."""
    rot_weight: float = 0.3
    """Residual weight of the orientation error [1/rad] (0.3: 1 rad weighs like 0.3 m)."""
    limit_weight: float = 10.0
    """Residual weight of joint-limit violations [1/rad]."""
    rng_seed: int = 12345
    """Seed of the Gaussian seed sampler."""


def arm_mjcf_path(spec: RobotSpec) -> Path:
    """Path of the arm-only MJCF shipped beside the robot file."""
    return spec.mjcf_path.parent / ARM_MJCF


def ik_joint_limits(spec: RobotSpec, clip_actions: float, action_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """IK joint limits j1..j6 [rad]: robot-file limits intersected with default +- clip_actions * action_scale."""
    lo = np.asarray(spec.arm_q_lower, np.float64)
    hi = np.asarray(spec.arm_q_upper, np.float64)
    d = np.asarray(spec.default_arm_q, np.float64)
    reach = clip_actions * action_scale
    return np.maximum(lo, d - reach), np.minimum(hi, d + reach)


def _arm_chain_xml(path: Path) -> str:
    """The arm MJCF without the finger bodies/actuators/keyframes (IK needs the j1..j6 chain only)."""
    root = ET.parse(path).getroot()
    for parent in root.iter():
        for child in list(parent):
            if child.tag == "body" and child.get("name", "").startswith("arm_finger"):
                parent.remove(child)
    for tag in ("actuator", "keyframe"):
        for el in root.findall(tag):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


class ArmIK:
    """Batched 6D IK of ``n`` arm problems (one per env) on the device of ``device``."""

    def __init__(self, spec: RobotSpec, n: int, *, device: str, lower: np.ndarray, upper: np.ndarray,
                 cfg: IKConfig | None = None, max_distance: float = 0.03, max_angle: float = math.pi / 36) -> None:
        """Build the arm model, two LM solvers (multi-seed first solve, single-seed tracking) and all buffers."""
        self.cfg = cfg = cfg or IKConfig()
        self.spec, self.n, self.device = spec, n, device
        self.max_distance, self.max_angle = float(max_distance), float(max_angle)
        b = newton.ModelBuilder()
        b.add_mjcf(_arm_chain_xml(arm_mjcf_path(spec)), floating=False, parse_visuals=False,
                   parse_mujoco_options=False, collapse_fixed_joints=False)
        names = [lab.rsplit("/", 1)[-1] for lab in b.joint_label]
        order = [names.index(j) for j in spec.arm_joint_names]
        q_start = np.asarray(b.joint_q_start)
        self.coords = q_start[order]
        if b.joint_coord_count != 6 or sorted(self.coords.tolist()) != list(range(6)):
            raise ValueError(f"arm IK model: expected 6 hinge coordinates, got {b.joint_coord_count}")
        for k, c in enumerate(self.coords):
            b.joint_limit_lower[int(c)] = float(lower[k])
            b.joint_limit_upper[int(c)] = float(upper[k])
            b.joint_q[int(c)] = float(spec.default_arm_q[k])
        self.ee_body = [lab.rsplit("/", 1)[-1] for lab in b.body_label].index(spec.ee_body)
        with wp.ScopedDevice(device):
            self.model = b.finalize(device=device)
            perm = np.argsort(self.coords)  # model coordinate c holds joint perm[c]
            self.lower = wp.array(np.asarray(lower, np.float32)[perm], dtype=wp.float32)
            self.upper = wp.array(np.asarray(upper, np.float32)[perm], dtype=wp.float32)
            self.target_pos = wp.zeros(n, dtype=wp.vec3)
            self.target_quat = wp.array(np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1)), dtype=wp.vec4)
            self.q = wp.zeros((n, 6), dtype=wp.float32)  # solution buffer (model coordinate order)
            self.dist = wp.zeros(n, dtype=wp.float32)
            self.angle = wp.zeros(n, dtype=wp.float32)
            self.ok = wp.zeros(n, dtype=wp.int32)
            self._first = self._solver(cfg.seeds, "gauss" if cfg.seeds > 1 else "none")
            self._track = self._solver(1, "none")
        if not np.array_equal(self.coords, np.arange(6)):
            raise ValueError("arm IK model: joint coordinates are not in j1..j6 order")  # kernels assume it

    def _objectives(self) -> list:
        """Position, rotation and joint-limit objectives sharing this object's target arrays."""
        off = wp.vec3(*[float(v) for v in self.spec.ee_offset])
        c = self.cfg
        return [ik.IKObjectivePosition(self.ee_body, off, self.target_pos, weight=c.pos_weight),
                ik.IKObjectiveRotation(self.ee_body, wp.quat_identity(), self.target_quat, weight=c.rot_weight),
                ik.IKObjectiveJointLimit(self.model.joint_limit_lower, self.model.joint_limit_upper,
                                         weight=c.limit_weight)]

    def _solver(self, seeds: int, sampler: str) -> ik.IKSolver:
        """One LM IKSolver over n problems."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return ik.IKSolver(self.model, self.n, self._objectives(), optimizer=ik.IKOptimizer.LM,
                               jacobian_mode=ik.IKJacobianType.ANALYTIC, sampler=sampler, n_seeds=seeds,
                               noise_std=self.cfg.seed_noise, rng_seed=self.cfg.rng_seed)

    # ------------------------------------------------------------------ targets
    def set_targets(self, pos: wp.array, quat: wp.array) -> None:
        """Copy arm-frame targets: EE point (n,) vec3 [m] and link6 orientation (n,) vec4 xyzw."""
        wp.copy(self.target_pos, pos)
        wp.copy(self.target_quat, quat)

    def set_yaw_targets(self, body_q: wp.array, body_count: int, base_body: int, frame_height: float,
                        xyz: wp.array, quat: wp.array) -> None:
        """Targets given in each env's yaw frame (xyz (n,) vec3 m, quat (n,) vec4 xyzw) -> arm frame, from the
        current trunk poses in body_q (world)."""
        wp.launch(IK.yaw_target_to_arm_frame_kernel, dim=self.n, device=self.device, inputs=[
            body_q, body_count, base_body, wp.vec3(*[float(v) for v in self.spec.arm_mount_pos_in_trunk]),
            float(frame_height), xyz, quat, self.target_pos, self.target_quat])

    # ------------------------------------------------------------------ solving
    def solve(self, q_seed: wp.array, *, first: bool = True) -> None:
        """Solve from q_seed (n, 6) rad (j1..j6): into ``q`` (clamped to the limits), with the errors in ``dist``
        [m], ``angle`` [rad] and acceptance in ``ok``.  ``first``: multi-seed solve; else a short warm start."""
        s = self._first if first else self._track
        it = self.cfg.iterations if first else self.cfg.track_iterations
        s.reset()
        s.step(q_seed, self.q, iterations=it)
        self.evaluate(self.q)

    def evaluate(self, q: wp.array) -> None:
        """Clamp q (n, 6) rad to the joint limits in place and write its errors/acceptance (dist, angle, ok)."""
        wp.launch(IK.clamp_rows_kernel, dim=self.n, inputs=[q, self.lower, self.upper], device=self.device)
        t = self._track
        t.compute_costs(q)
        wp.launch(IK.ik_residual_kernel, dim=self.n, device=self.device, inputs=[
            t.residuals, self.cfg.pos_weight, self.cfg.rot_weight, self.max_distance, self.max_angle,
            self.dist, self.angle, self.ok])


# ---------------------------------------------------------------------------------------------------
# Independent numpy forward kinematics of the arm (reference for tests)
# ---------------------------------------------------------------------------------------------------


def _quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """MJCF quaternion (w, x, y, z) -> rotation matrix."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def numpy_arm_fk(mjcf: Path, q: np.ndarray, ee_offset=(0.1, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """EE point [m] and link6 rotation matrix in the arm_base frame for joint angles q (6,) rad, read from the
    MJCF body tree (pos/quat/hinge axis), independent of Newton."""
    root = ET.parse(mjcf).getroot()
    body = root.find("worldbody/body")
    R, p = np.eye(3), np.zeros(3)
    k = 0
    while True:
        child = None
        for b in body.findall("body"):
            if b.get("name", "").startswith("arm_link"):
                child = b
        if child is None:
            break
        pos = np.array([float(v) for v in child.get("pos", "0 0 0").split()])
        quat = np.array([float(v) for v in child.get("quat", "1 0 0 0").split()])
        p = p + R @ pos
        R = R @ _quat_wxyz_to_matrix(quat)
        j = child.find("joint")
        axis = np.array([float(v) for v in j.get("axis").split()])
        R = R @ axis_angle_matrix(axis, float(q[k]))
        k += 1
        body = child
    return p + R @ np.asarray(ee_offset, np.float64), R


__all__ = ["ARM_MJCF", "ArmIK", "IKConfig", "arm_mjcf_path", "ik_joint_limits", "numpy_arm_fk"]
