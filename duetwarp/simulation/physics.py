"""Newton model building: N replicated worlds of one robot + a ground plane on SolverMuJoCo (MJWarp).

Everything per world is located by name through :class:`RobotLayout`; nothing downstream types a
joint, body or shape index by hand.
"""

from __future__ import annotations

import re
import sys
import warnings
from dataclasses import dataclass, field

import numpy as np
import warp as wp

import newton
from mujoco_warp import OverflowType

from duetwarp.simulation.env_config import SimConfig
from duetwarp.tables.robot_spec import RobotSpec


_LINESEARCH_CAP_TOLD = False
"""Whether report_linesearch_cap has spoken in this process (it speaks once)."""


class DeviceUnavailableError(RuntimeError):
    """Raised when the requested Warp device does not exist on this machine."""


def resolve_device(device: str | None) -> str:
    """Return a Warp device name; 'cuda' when available if None; fail clearly if cuda is asked but absent."""
    if device is None or device == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        raise DeviceUnavailableError(f"unknown device '{device}'; choose auto, cpu, cuda or cuda:N")
    if device.startswith("cuda:") and 0 < wp.get_cuda_device_count() <= int(device[5:]):
        raise DeviceUnavailableError(f"--device {device} was asked but this machine has "
                                     f"{wp.get_cuda_device_count()} CUDA device(s) (cuda:0 ...)")
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise DeviceUnavailableError(f"--device {device} was asked but no CUDA device is available on this machine")
    return device


@dataclass
class RobotLayout:
    """Per-world index layout of one robot, derived from joint/body/shape labels.

    All indices are *local* to a world; add ``world * <count>_per_world`` for global ones.
    """

    coord_count: int
    """Joint coordinates per world (7 for the free joint + one per hinge/slide)."""
    dof_count: int
    """Degrees of freedom per world (6 for the free joint + one per hinge/slide)."""
    body_count: int
    """Bodies per world."""
    shape_count: int
    """Shapes per world (the ground plane is global and not counted)."""
    leg_coord: np.ndarray
    """Coordinate index of each leg joint, order FR, FL, RR, RL x hip, thigh, calf (12,)."""
    leg_dof: np.ndarray
    """DoF index of each leg joint (12,)."""
    arm_coord: np.ndarray
    """Coordinate index of arm joints j1..j6 (6,)."""
    arm_dof: np.ndarray
    """DoF index of arm joints j1..j6 (6,)."""
    gripper_coord: np.ndarray
    """Coordinate index of the two finger joints (2,)."""
    gripper_dof: np.ndarray
    """DoF index of the two finger joints (2,)."""
    base_body: int
    """Body index of the floating base (trunk)."""
    ee_body: int
    """Body index of the EE link (arm link6)."""
    foot_body: np.ndarray
    """Body index of the body carrying each foot sphere (the calves), FR, FL, RR, RL (4,)."""
    foot_shape: np.ndarray
    """Shape index of each foot sphere (4,)."""
    foot_offset: np.ndarray
    """Foot sphere centre in its body frame [m] (4, 3)."""
    foot_radius: np.ndarray
    """Foot sphere radius [m] (4,)."""
    arm_bodies: np.ndarray
    """Body indices of the arm (base, links, fingers)."""
    shape_category: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    """Per local shape: 0 foot sphere, 1 trunk/leg collider, 2 arm collider, -1 non-colliding (sites)."""
    body_names: list[str] = field(default_factory=list)
    """Local body names (label suffixes), index = local body index."""


def _suffix(label: str) -> str:
    """Return the last path component of a Newton label ('go1_arx5/FR_hip_joint' -> 'FR_hip_joint')."""
    return label.rsplit("/", 1)[-1]


def _index_by_suffix(labels: list[str], names, kind: str) -> np.ndarray:
    """Map names to indices in a label list, raising a clear error for a missing name."""
    table = {}
    for i, lab in enumerate(labels):
        table.setdefault(_suffix(lab), i)
    out = []
    for n in names:
        if n not in table:
            raise KeyError(f"{kind} '{n}' not found in the robot model; have: {sorted(table)}")
        out.append(table[n])
    return np.asarray(out, dtype=np.int64)


def build_robot_builder(spec: RobotSpec, cfg: SimConfig) -> tuple[newton.ModelBuilder, RobotLayout]:
    """Import the robot MJCF into a template builder, configure drives, and derive the layout."""
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.rigid_gap = cfg.rigid_gap
    b.default_shape_cfg.mu = cfg.ground_friction
    b.default_joint_cfg = newton.ModelBuilder.JointDofConfig(limit_ke=cfg.limit_ke, limit_kd=cfg.limit_kd)
    b.add_mjcf(
        str(spec.mjcf_path),
        floating=True,
        enable_self_collisions=cfg.self_collisions,
        parse_visuals=False,
        parse_mujoco_options=False,
        collapse_fixed_joints=False,
    )

    leg_j = _index_by_suffix(b.joint_label, spec.leg_joint_names, "joint")
    arm_j = _index_by_suffix(b.joint_label, spec.arm_joint_names, "joint")
    grip_j = _index_by_suffix(b.joint_label, spec.gripper_joint_names, "joint")
    q_start = np.asarray(b.joint_q_start)
    qd_start = np.asarray(b.joint_qd_start)

    # Position-target PD drives on every actuated DoF, gains and limits from the spec.
    drive = [
        (leg_j, spec.leg_kp, spec.leg_kd, spec.leg_effort_limit, spec.leg_armature, spec.default_leg_q),
        (arm_j, spec.arm_kp, spec.arm_kd, spec.arm_effort_limit, spec.arm_armature, spec.default_arm_q),
        (grip_j, spec.gripper_kp, spec.gripper_kd, spec.gripper_effort_limit, spec.gripper_armature,
         spec.default_gripper_q),
    ]
    for joints, kp, kd, effort, armature, q0 in drive:
        n = len(joints)
        kp = np.broadcast_to(np.asarray(kp, dtype=float), (n,))
        kd = np.broadcast_to(np.asarray(kd, dtype=float), (n,))
        effort = np.broadcast_to(np.asarray(effort, dtype=float), (n,))
        armature = np.broadcast_to(np.asarray(armature, dtype=float), (n,))
        for k, j in enumerate(joints):
            d = int(qd_start[j])
            c = int(q_start[j])
            b.joint_target_mode[d] = int(newton.JointTargetMode.POSITION)
            b.joint_target_ke[d] = float(kp[k])
            b.joint_target_kd[d] = float(kd[k])
            b.joint_effort_limit[d] = float(effort[k])
            b.joint_armature[d] = float(armature[k])
            b.joint_q[c] = float(q0[k])
            b.joint_target_q[c] = float(q0[k])

    # Initial base pose: standing height, identity orientation.
    free = [j for j, t in enumerate(b.joint_type) if int(t) == int(newton.JointType.FREE)]
    if len(free) != 1:
        raise ValueError(f"{spec.name}: expected exactly one free (floating-base) joint, found {len(free)}")
    root = int(q_start[free[0]])
    if root != 0 or int(qd_start[free[0]]) != 0:
        raise ValueError(f"{spec.name}: the floating-base joint must come first in the MJCF")
    b.joint_q[root : root + 7] = [0.0, 0.0, float(spec.init_base_height), 0.0, 0.0, 0.0, 1.0]

    base = int(_index_by_suffix(b.body_label, [spec.base_body], "body")[0])
    ee = int(_index_by_suffix(b.body_label, [spec.ee_body], "body")[0])
    foot_body = _index_by_suffix(b.body_label, spec.foot_body_names, "body")
    foot_shape = _index_by_suffix(b.shape_label, spec.foot_geom_names, "shape")
    foot_offset = np.array([np.asarray(b.shape_transform[s])[:3] for s in foot_shape], dtype=np.float32)
    foot_radius = np.array([float(b.shape_scale[s][0]) for s in foot_shape], dtype=np.float32)
    arm_names = [n for n in (_suffix(l) for l in b.body_label) if n.startswith("arm_")]
    arm_bodies = _index_by_suffix(b.body_label, arm_names, "body")
    collide_bit = int(newton.ShapeFlags.COLLIDE_SHAPES)
    arm_set = set(int(i) for i in arm_bodies)
    foot_set = set(int(i) for i in foot_shape)
    shape_category = np.full(b.shape_count, -1, dtype=np.int32)
    for s_idx in range(b.shape_count):
        if not (int(b.shape_flags[s_idx]) & collide_bit):
            continue  # sites and visuals
        if s_idx in foot_set:
            shape_category[s_idx] = 0
        elif int(b.shape_body[s_idx]) in arm_set:
            shape_category[s_idx] = 2
        else:
            shape_category[s_idx] = 1

    layout = RobotLayout(
        coord_count=b.joint_coord_count,
        dof_count=b.joint_dof_count,
        body_count=b.body_count,
        shape_count=b.shape_count,
        leg_coord=q_start[leg_j],
        leg_dof=qd_start[leg_j],
        arm_coord=q_start[arm_j],
        arm_dof=qd_start[arm_j],
        gripper_coord=q_start[grip_j],
        gripper_dof=qd_start[grip_j],
        base_body=base,
        ee_body=ee,
        foot_body=foot_body,
        foot_shape=foot_shape,
        foot_offset=foot_offset,
        foot_radius=foot_radius,
        arm_bodies=arm_bodies,
        shape_category=shape_category,
        body_names=[_suffix(l) for l in b.body_label],
    )
    return b, layout


class DuetSim:
    """N worlds of one robot on a shared ground plane, stepped by SolverMuJoCo.

    ``step_physics`` runs ``decimation`` substeps; ``capture`` records it as one graph (CUDA graph on
    GPU, Warp's CPU graph on CPU) that ``launch`` replays.
    """

    def __init__(self, spec: RobotSpec, num_envs: int, *, device: str | None = None,
                 cfg: SimConfig | None = None) -> None:
        """Build the replicated model, the solver, states and control."""
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.spec = spec
        self.cfg = cfg or SimConfig()
        if self.cfg.decimation % 2:
            raise ValueError("SimConfig.decimation must be even (ping-pong states under graph capture)")
        self.device = resolve_device(device)
        self.num_envs = num_envs
        robot, self.layout = build_robot_builder(spec, self.cfg)
        scene = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(scene)
        scene.rigid_gap = self.cfg.rigid_gap
        scene.replicate(robot, num_envs)
        ground_cfg = newton.ModelBuilder.ShapeConfig(mu=self.cfg.ground_friction, gap=self.cfg.rigid_gap)
        scene.add_ground_plane(cfg=ground_cfg)
        with wp.ScopedDevice(self.device):
            self.model = scene.finalize(device=self.device)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                self.solver = newton.solvers.SolverMuJoCo(
                    self.model,
                    njmax=self.cfg.njmax,
                    nconmax=self.cfg.nconmax,
                    iterations=self.cfg.iterations,
                    ls_iterations=self.cfg.ls_iterations,
                    cone=self.cfg.cone,
                    impratio=self.cfg.impratio,
                    integrator="implicitfast",
                    solver="newton",
                    disable_sensors=True,
                )
            self.state_0 = self.model.state()
            self.state_1 = self.model.state()
            self.control = self.model.control()
            newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0)
            self.overflow_obs = self.solver.observables({self.solver.ObservableKind.OVERFLOW})
            # MJWarp prints a line from inside its kernel each time a world's line search stops at its cap; that
            # is said once, in words, by report_linesearch_cap instead (compile-time switch, before any kernel runs)
            opt = self.solver.mjw_model.opt
            opt.warn_overflow = int(opt.warn_overflow) & ~int(OverflowType.LS_ITERATIONS)
        self.graph = None

    # ------------------------------------------------------------------ stepping
    def step_physics(self) -> None:
        """Advance every world by ``decimation`` substeps of ``dt`` (no host sync)."""
        for _ in range(self.cfg.decimation):
            self.state_0.clear_forces()
            self.solver.step(self.state_0, self.state_1, self.control, None, self.cfg.dt,
                             observables=self.overflow_obs)
            self.state_0, self.state_1 = self.state_1, self.state_0

    def capture(self, fn=None):
        """Warm up and capture ``fn`` (default: ``step_physics``) into a Warp graph; return the graph."""
        fn = fn or self.step_physics
        with wp.ScopedDevice(self.device):
            fn()  # warm-up: JIT, module loads and lazy solver buffers before capture
            wp.synchronize_device(self.device)
            with wp.ScopedCapture(force_module_load=False) as cap:
                fn()
            wp.synchronize_device(self.device)
        return cap.graph

    def linesearch_cap_worlds(self) -> int:
        """Worlds whose line search stopped at its ls_iterations cap in the last physics substep (host sync)."""
        return int(np.count_nonzero(self.overflow_obs.overflow.numpy() & int(OverflowType.LS_ITERATIONS)))

    def report_linesearch_cap(self, where: str) -> bool:
        """Say once per process, in words, that the line search reached its cap (if it did in the last substep);
        where names the moment ("iteration 50"). Returns whether it printed."""
        global _LINESEARCH_CAP_TOLD
        if _LINESEARCH_CAP_TOLD:
            return False
        worlds = self.linesearch_cap_worlds()
        if not worlds:
            return False
        _LINESEARCH_CAP_TOLD = True
        print(f"note: MuJoCo-Warp's line search stopped at its {self.cfg.ls_iterations}-iteration cap in {worlds} of "
              f"{self.num_envs} worlds ({where}); the step uses its best point so far. Measured harmless: with the cap "
              "at 50 the shipped policy's trajectories are identical (lab/analysis/linesearch_cap.py; "
              "SimConfig.ls_iterations). Said once.", file=sys.stderr)
        return True

    def overflow_count(self) -> int:
        """Number of worlds whose MJWarp constraint/contact buffers overflowed in the last step (host sync)."""
        ov = self.overflow_obs.overflow.numpy()
        return int(np.count_nonzero(ov))

    # ------------------------------------------------------------------ views
    def torch_views(self):
        """Zero-copy torch views of joint_q (N, C), joint_qd (N, D), body_q (N, B, 7), targets (N, C)."""
        import torch  # noqa: F401  (imported lazily so the sim works without torch)

        n = self.num_envs
        lay = self.layout
        return {
            "joint_q": wp.to_torch(self.state_0.joint_q).view(n, lay.coord_count),
            "joint_qd": wp.to_torch(self.state_0.joint_qd).view(n, lay.dof_count),
            "body_q": wp.to_torch(self.state_0.body_q).view(n, lay.body_count, 7),
            "joint_target_q": wp.to_torch(self.control.joint_target_q).view(n, lay.coord_count),
        }
