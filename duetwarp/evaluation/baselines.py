"""Model-based baselines of the paper, as policies for duetwarp.evaluation.protocol.run_batch (same protocol as RoboDuet).

* **FB+IK** (``fb_ik``): a floating-base loco policy (the checkpoint's loco actor, or ``pd_stand`` = zero leg
  actions, the PD holding the default stance) that only holds the body (pitch/roll commands 0, no
  whole-body coordination), plus batched IK of the arm (:class:`duetwarp.evaluation.ik.ArmIK`, all envs at once)
  whose joint solution is tracked by the arm's own PD.
* **AFB+ID** (``afb_id``): the same IK targets with inverse-dynamics feed-forward torques
  ``g(q) + C(q, qd) qd`` from Newton's ``eval_inverse_dynamics_passive`` on the full robot (gravity and
  Coriolis compensation on top of the PD), and a base that adapts only its roll: the loco policy's roll
  command is ``k_roll * M_roll``, with M_roll the arm's quasi-static moment on the trunk about the trunk x
  axis (low-pass filtered).  A simulated stand-in for the Go1 / ARX5 built-in controllers.

FB+IK's arm is a position-controlled arm: the RoboDuet PD plus static gravity compensation g(q) (also from
Newton's inverse dynamics).  Without it (``gravity_comp=False``) the PD gains the learned arm was trained
with sag ~4 cm at the EE under the arm's own weight (measured on CPU: mean D 4.4 cm on reachable targets),
which would measure the PD's stiffness rather than IK.  AFB+ID differs by the velocity-dependent
Coriolis/centrifugal feed-forward and, above all, by the roll-adapting base.

Design choices (ours; the paper gives none of these numbers):

* IK acceptance: a target is solved when the limit-clamped solution's EE point error is <= D_thr (m) and its
  orientation geodesic error <= zeta_thr (rad), where D_thr / zeta_thr are RoboDuet's own mean D and zeta
  (the paper's rule; from a RoboDuet eval.json or the command line; default the paper's still-mode values
  0.1108 m / 0.4714 rad).  A failed target keeps the arm at its current pose (no solution, no motion).
* The first solve of a target runs 16 seeds (the current arm pose = the default pose after reset, plus
  Gaussian perturbations, sigma 0.8 rad) x 48 LM iterations; every policy step then re-solves from the
  current trunk pose (warm start, 6 iterations) and moves the goal only where the re-solve still passes.
* The PD reference moves toward the goal at the arm's joint speed limit (spec.arm_velocity_limit, 3 rad/s):
  no collision-aware planning, so self-collisions along the straight joint-space path are counted.
* Joint limits of the IK = robot-file limits intersected with what the arm action can command
  (default +- clip_actions * arm_action_scale = +- 2.5 rad).
* AFB+ID: feed-forward torques are clipped to the arm's effort limits and held for the 4 physics substeps
  of a policy step; k_roll = 0.04 rad/(N m) (a 10 N m moment, the arm stretched sideways, asks for the
  full 0.4 rad roll clip), yielding to the moment (the body rolls toward the side the arm pulls, which
  lowers the arm there), filter factor 0.2 per 20 ms step (time constant ~0.1 s).  The inertial part of
  the arm's wrench is neglected (the rate-limited arm moves slowly).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import warp as wp

import newton

from duetwarp.tables import metrics as M
from duetwarp.config import is_cooperative
from duetwarp.evaluation.ik import ArmIK, IKConfig, ik_joint_limits
from duetwarp.kernels import ik_kernels as IK
from duetwarp.tables.paper_results import paper_ablation_si

BASELINES: tuple[str, ...] = ("fb_ik", "afb_id")
"""Names accepted by --baseline."""
LOCO_SOURCES: tuple[str, ...] = ("checkpoint", "pd_stand")
"""Where the floating base's leg actions come from: the checkpoint's loco actor, or zero actions (PD stance)."""
LABELS: dict[str, str] = {"fb_ik": "FB+IK", "afb_id": "AFB+ID"}


class BaselineError(ValueError):
    """Bad baseline input (one-line message)."""


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of a model-based baseline (SI units)."""

    kind: str = "fb_ik"
    """'fb_ik' or 'afb_id'."""
    loco: str = "checkpoint"
    """'checkpoint' (the checkpoint's loco actor) or 'pd_stand' (zero leg actions: PD standing, no balance)."""
    ik_max_distance: float = paper_ablation_si("still", "RoboDuet", "D")[0]
    """IK acceptance threshold on the EE point error [m] (RoboDuet's mean D)."""
    ik_max_angle: float = paper_ablation_si("still", "RoboDuet", "zeta")[0]
    """IK acceptance threshold on the orientation geodesic error [rad] (RoboDuet's mean zeta)."""
    threshold_source: str = "paper (RoboDuet still-mode mean D and zeta)"
    """Where the thresholds came from (recorded in the results)."""
    ik: IKConfig = field(default_factory=IKConfig)
    """IK solver settings."""
    gravity_comp: bool = True
    """FB+IK: the arm's position controller compensates gravity (PD + g(q) from Newton's inverse dynamics).
    Off: the bare RoboDuet PD, which sags ~4 cm at the EE under the arm's weight (measured)."""
    ff_gain: float = 1.0
    """AFB+ID: share of the inverse-dynamics feed-forward g(q) + C(q, qd) qd applied [-]."""
    roll_gain: float = 0.04
    """AFB+ID: roll command per unit arm roll moment [rad / (N m)]."""
    roll_filter: float = 0.2
    """AFB+ID: low-pass factor of the roll moment per policy step [-]."""

    def validate(self) -> None:
        """One-line BaselineError for bad settings."""
        if self.kind not in BASELINES:
            raise BaselineError(f"unknown baseline {self.kind!r}; choose one of: {', '.join(BASELINES)}")
        if self.loco not in LOCO_SOURCES:
            raise BaselineError(f"unknown loco source {self.loco!r}; choose one of: {', '.join(LOCO_SOURCES)}")
        for name in ("ik_max_distance", "ik_max_angle"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise BaselineError(f"--{name.replace('_', '-')} must be a positive finite number, got {v}")


def thresholds_from_results(path: str | Path, mode: str = "still") -> tuple[float, float]:
    """RoboDuet's mean D [m] and zeta [rad] from an evaluate.py eval.json (first robot, given mode)."""
    p = Path(path)
    if not p.is_file():
        raise BaselineError(f"IK threshold file not found: {p}")
    try:
        data = json.loads(p.read_text())
        res = next(iter(data["results"].values()))
        if res.get("baseline"):
            raise BaselineError(f"{p} holds {res['baseline']['name']} results, not a RoboDuet policy's")
        m = res["modes"][mode]
        d, z = float(m["D"][0]), float(m["zeta"][0])
    except (KeyError, StopIteration, TypeError, ValueError, json.JSONDecodeError) as exc:
        if isinstance(exc, BaselineError):
            raise
        raise BaselineError(f"{p} is not an evaluate.py eval.json with mode {mode!r} ({exc.__class__.__name__})") \
            from None
    if not (math.isfinite(d) and math.isfinite(z) and d > 0 and z > 0):
        raise BaselineError(f"{p}: RoboDuet's mean D / zeta ({d}, {z}) are not positive numbers")
    return d, z


class ModelBasedPolicy:
    """FB+IK / AFB+ID acting on a DuetEnv (stage 2) through its action buffers, all envs at once.

    run_batch calls ``begin_batch(env, cmds)`` after setting a batch's targets (first IK solve from the reset
    pose), then ``policy(views)`` before every step; ``batch_flags()`` returns per-sample flags for the batch.
    """

    def __init__(self, env, cfg: BaselineConfig, loco_actor: Callable[[torch.Tensor], torch.Tensor] | None) -> None:
        """Build the IK for env.num_envs problems and the device buffers; loco_actor maps loco obs -> leg actions
        (None: zero leg actions)."""
        cfg.validate()
        if cfg.loco == "checkpoint" and loco_actor is None:
            raise BaselineError("loco source 'checkpoint' needs a loco actor")
        self.cfg, self.env, self.loco_actor = cfg, env, loco_actor
        spec, n, ec = env.spec, env.num_envs, env.cfg
        self.n, self.device = n, env.device
        lo, hi = ik_joint_limits(spec, ec.actions.clip_actions, ec.actions.arm_action_scale)
        self.ik = ArmIK(spec, n, device=env.device, lower=lo, upper=hi, cfg=cfg.ik,
                        max_distance=cfg.ik_max_distance, max_angle=cfg.ik_max_angle)
        lay = env.sim.layout
        self.lay = lay
        with wp.ScopedDevice(env.device):
            f32 = wp.float32
            self.target_xyz = wp.zeros(n, dtype=wp.vec3)
            self.target_quat = wp.zeros(n, dtype=wp.vec4)
            self.current = wp.zeros((n, 6), dtype=f32)
            self.goal = wp.zeros((n, 6), dtype=f32)
            self.ref = wp.zeros((n, 6), dtype=f32)
            self.solved = wp.zeros(n, dtype=wp.int32)
            self.roll_cmd = wp.zeros(n, dtype=f32)
            self.moment = wp.zeros(n, dtype=f32)
            self.max_step = wp.array((np.asarray(spec.arm_velocity_limit) * env.dt).astype(np.float32))
            self.default_q = wp.array(np.asarray(spec.default_arm_q, np.float32))
            self.effort = wp.array(np.asarray(spec.arm_effort_limit, np.float32))
            self.arm_dof = wp.array(lay.arm_dof.astype(np.int32))
            self.arm_bodies = wp.array(lay.arm_bodies.astype(np.int32))
            nd = env.sim.model.joint_dof_count
            self.gravity_force = wp.zeros(nd, dtype=f32)
            self.coriolis_force = wp.zeros(nd, dtype=f32)
        self.mount = wp.vec3(*[float(v) for v in spec.arm_mount_pos_in_trunk])
        self.afb = cfg.kind == "afb_id"

    # ------------------------------------------------------------------ batch start
    def begin_batch(self, env, cmds: dict[str, np.ndarray]) -> None:
        """New targets (cmds as metrics.sample_commands, yaw frame): first multi-seed IK solve from the reset pose."""
        lpy = np.stack([cmds["l"], cmds["p"], cmds["y"]], axis=1)
        self.set_targets(M.lpy_to_xyz(lpy), np.asarray(cmds["quat"]))
        self.reset_arm()
        self.solve_first()

    def set_targets(self, xyz: np.ndarray, quat: np.ndarray) -> None:
        """EE point (n, 3) m and orientation (n, 4) xyzw targets in the yaw frame (host arrays)."""
        with wp.ScopedDevice(self.device):
            self.target_xyz.assign(np.asarray(xyz, np.float32).reshape(self.n, 3))
            self.target_quat.assign(np.asarray(quat, np.float32).reshape(self.n, 4))

    def reset_arm(self) -> None:
        """Reference and goal = the current arm pose; filters and feed-forward cleared."""
        env, lay = self.env, self.lay
        with wp.ScopedDevice(self.device):
            wp.launch(IK.gather_arm_q_kernel, dim=self.n, inputs=[
                env.sim.state_0.joint_q, lay.coord_count, env.arm_coord, self.current])
            wp.copy(self.ref, self.current)
            wp.copy(self.goal, self.current)
            self.moment.zero_()
            self.roll_cmd.zero_()
            self._zero_arm_ff()

    def solve_first(self) -> None:
        """Multi-seed IK of the current targets from the current trunk pose; failures hold the current pose."""
        env = self.env
        with wp.ScopedDevice(self.device):
            wp.launch(IK.gather_arm_q_kernel, dim=self.n, inputs=[
                env.sim.state_0.joint_q, self.lay.coord_count, env.arm_coord, self.current])
            self._yaw_targets()
            self.ik.solve(self.current, first=True)
            wp.launch(IK.accept_initial_kernel, dim=self.n, inputs=[self.ik.q, self.ik.ok, self.current, self.goal,
                                                                   self.solved])

    def _yaw_targets(self) -> None:
        """Yaw-frame targets -> arm frame from the current trunk poses."""
        env = self.env
        self.ik.set_yaw_targets(env.sim.state_0.body_q, self.lay.body_count, self.lay.base_body,
                                env.cfg.commands.ee_frame_height, self.target_xyz, self.target_quat)

    def _zero_arm_ff(self) -> None:
        """Zero the arm slots of control.joint_f (the base push slots are the env's)."""
        self.gravity_force.zero_()
        self.coriolis_force.zero_()
        wp.launch(IK.feedforward_kernel, dim=self.n, inputs=[
            self.gravity_force, self.coriolis_force, self.lay.dof_count, self.arm_dof, self.effort, 0.0, 0.0,
            self.env.sim.control.joint_f])

    # ------------------------------------------------------------------ per step
    @torch.no_grad()
    def __call__(self, v) -> None:
        """Write leg and arm actions (and AFB+ID's feed-forward torques) for the current state."""
        env, lay, n = self.env, self.lay, self.n
        with wp.ScopedDevice(self.device):
            self._yaw_targets()
            self.ik.solve(self.goal, first=False)
            wp.launch(IK.accept_tracking_kernel, dim=n, inputs=[self.ik.q, self.ik.ok, self.solved, self.goal])
            s, model = env.sim.state_0, env.sim.model
            if self.afb:
                wp.launch(IK.arm_roll_moment_kernel, dim=n, inputs=[
                    s.body_q, model.body_com, model.body_mass, lay.body_count, lay.base_body, self.arm_bodies,
                    self.mount, 9.81, self.cfg.roll_gain, env.cfg.actions.guidance_roll_clip[1], self.cfg.roll_filter,
                    self.moment, self.roll_cmd])
                newton.eval_inverse_dynamics_passive(model, s, gravity_force=self.gravity_force,
                                                     coriolis_force=self.coriolis_force)
                gains = (self.cfg.ff_gain, self.cfg.ff_gain)
            elif self.cfg.gravity_comp:
                newton.eval_inverse_dynamics_passive(model, s, gravity_force=self.gravity_force)
                gains = (1.0, 0.0)
            else:
                gains = None
            if gains is not None:
                wp.launch(IK.feedforward_kernel, dim=n, inputs=[
                    self.gravity_force, self.coriolis_force, lay.dof_count, self.arm_dof, self.effort, *gains,
                    env.sim.control.joint_f])
            wp.launch(IK.slew_to_actions_kernel, dim=n, inputs=[
                self.goal, self.ref, self.max_step, self.default_q, env.cfg.actions.arm_action_scale, self.roll_cmd,
                env.cfg.actions.guidance_scale, env.arm_actions])
        if self.loco_actor is None:
            v.leg_actions.zero_()
        else:
            v.leg_actions.copy_(self.loco_actor(v.loco_obs, v.arm_obs))

    def batch_flags(self) -> dict[str, np.ndarray]:
        """Per-sample flags of the current batch: ik_failure (n,) bool = no accepted IK solution for the target."""
        return {"ik_failure": self.solved.numpy() == 0}

    def describe(self) -> dict[str, Any]:
        """Settings recorded with the results."""
        d = asdict(self.cfg)
        d["name"] = LABELS[self.cfg.kind]
        d["ik_joint_lower"], d["ik_joint_upper"] = (a.numpy().tolist() for a in (self.ik.lower, self.ik.upper))
        return d


def loco_actor_from_checkpoint(ck: dict, device: torch.device) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The deterministic loco actor ((loco obs, arm obs) -> 12 leg actions; the arm obs gives the EE target to a
    loco policy trained with it) of a roboduet/cooperated checkpoint."""
    from duetwarp.learning.policy_io import load_policies, loco_input, loco_sees_target

    if not is_cooperative(ck["variant"]):
        raise BaselineError(f"the baselines need a checkpoint with a separate loco policy (roboduet or cooperated); "
                            f"this one is {ck['variant']!r} (or use --loco pd_stand)")
    loco = load_policies(ck, device).loco
    with_target = loco_sees_target(loco.actor_critic)
    return lambda loco_obs, arm_obs: loco.act_inference(loco_input(loco_obs, arm_obs, with_target))


__all__ = ["BASELINES", "LABELS", "LOCO_SOURCES", "BaselineConfig", "BaselineError", "ModelBasedPolicy",
           "loco_actor_from_checkpoint", "thresholds_from_results"]
