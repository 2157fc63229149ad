"""DuetEnv: the RoboDuet loco-manipulation environment on Newton state, as one captured step.

Per step (``step()``): actions -> PD targets (+ guidance -> pitch/roll commands) -> base pushes ->
``decimation`` physics substeps -> contact sensing -> state, rewards and terminations -> masked
reset (``solver.reset`` + joint state + masked FK) -> command timers/resampling -> observations.
On CUDA and on CPU the whole sequence is one Warp graph replayed by ``step()``; torch reads
observations, rewards and dones as zero-copy views and writes actions in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

import newton
from newton.sensors import SensorContact

from duetwarp.simulation.env_config import EnvConfig
from duetwarp.simulation.launch_params import action_params, command_params, reset_params, reward_params
from duetwarp.kernels import env_kernels as K
from duetwarp.tables.obs_layout import (ARM_OBS_LAYOUT, BASE_STATE_COLUMNS, CMD_BODY, CMD_VELOCITY, COMMAND_COLUMNS,
                                        EE_STATE_COLUMNS, EE_TARGET_COLUMNS, LOCO_OBS_LAYOUT, PRIV_OBS_LAYOUT)
from duetwarp.tables.rewards import TERM_COUNT, TERM_NAMES, stage_weights
from duetwarp.tables.robot_spec import RobotSpec, get_robot
from duetwarp.simulation.physics import DuetSim


@dataclass
class EnvTorchViews:
    """Zero-copy torch views of the env's Warp buffers (same device, no copies)."""

    loco_obs: "object"
    arm_obs: "object"
    priv_obs: "object"
    rew_loco: "object"
    rew_arm: "object"
    dones: "object"
    time_outs: "object"
    leg_actions: "object"
    arm_actions: "object"


class DuetEnv:
    """Vectorised Go1/Go2/A1 + ARX5 environment with both RoboDuet policies' observations and rewards."""

    LOCO_OBS_DIM = K.LOCO_OBS_DIM
    ARM_OBS_DIM = K.ARM_OBS_DIM
    PRIV_OBS_DIM = K.PRIV_OBS_DIM
    LEG_ACTION_DIM = K.LEG_ACTION_DIM
    ARM_ACTION_DIM = K.ARM_ACTION_DIM
    BASE_STATE = BASE_STATE_COLUMNS
    """Columns of ``base_state`` (duetwarp.tables.obs_layout.BASE_STATE_COLUMNS)."""

    def __init__(self, robot: str | RobotSpec = "go1_arx5", num_envs: int = 16, *, device: str | None = None,
                 cfg: EnvConfig | None = None, stage: int = 1, capture: bool = True) -> None:
        """Build the simulation, allocate every buffer once, reset all envs and capture the step graph."""
        self.cfg = cfg or EnvConfig()
        self.cfg.validate()
        self.spec = robot if isinstance(robot, RobotSpec) else get_robot(robot)
        self.sim = DuetSim(self.spec, num_envs, device=device, cfg=self.cfg.sim)
        self.device = self.sim.device
        self.num_envs = num_envs
        self.dt = self.cfg.policy_dt
        self.max_episode_steps = int(round(self.cfg.resets.episode_length_s / self.dt))
        self._rng_np = np.random.default_rng(self.cfg.seed)
        with wp.ScopedDevice(self.device):
            self._allocate()
            self._setup_contacts()
            self._randomize_start()
            self.set_stage(stage)
            self.reset_all()
            self.graph = None
            if capture:
                self.graph = self.sim.capture(self._step_impl)
                # the capture ran two real steps; start from a fresh reset
                self.reset_all()

    # ------------------------------------------------------------------ setup
    def _allocate(self) -> None:
        """Allocate all per-env buffers (nothing is allocated after this)."""
        n, spec, lay = self.num_envs, self.spec, self.sim.layout
        f32, i32 = wp.float32, wp.int32
        z = lambda *shape, dtype=f32: wp.zeros(shape, dtype=dtype)  # noqa: E731
        self.leg_actions = z(n, K.LEG_ACTION_DIM)
        self.arm_actions = z(n, K.ARM_ACTION_DIM)
        self.last_leg_actions = z(n, K.LEG_ACTION_DIM)
        self.last_last_leg_actions = z(n, K.LEG_ACTION_DIM)
        self.last_arm_actions = z(n, K.ARM_ACTION_DIM)
        self.last_last_arm_actions = z(n, K.ARM_ACTION_DIM)
        self.arm_target = z(n, K.ARM_JOINT_COUNT)
        self.last_arm_target = z(n, K.ARM_JOINT_COUNT)
        self.last_last_arm_target = z(n, K.ARM_JOINT_COUNT)
        self.leg_target = z(n, K.LEG_JOINT_COUNT)
        self.last_leg_target = z(n, K.LEG_JOINT_COUNT)
        self.last_last_leg_target = z(n, K.LEG_JOINT_COUNT)
        nj = K.JOINT_COUNT
        self.jq, self.jqd, self.tau = z(n * nj), z(n * nj), z(n * nj)
        self.foot_pos = z(n * K.FOOT_COUNT, dtype=wp.vec3)
        self.foot_vel = z(n * K.FOOT_COUNT, dtype=wp.vec3)
        self.foot_force = z(n * K.FOOT_COUNT, dtype=wp.vec3)
        self.motor_offset = z(n, K.LEG_JOINT_COUNT)
        self.last_dof_vel = z(n, K.JOINT_COUNT)
        self.last_contacts = z(n, K.FOOT_COUNT, dtype=i32)
        self.foot_contact = z(n, K.FOOT_COUNT, dtype=i32)
        self.collision_flag = z(n, dtype=i32)
        self.commands = z(n, len(COMMAND_COLUMNS))
        self.ee_target = z(n, len(EE_TARGET_COLUMNS))
        self.ee_target_6d = z(n, 6)
        self.ee_target_rpy = z(n, 3)
        self.gait_phase = z(n)
        self.vel_timer = z(n, dtype=i32)
        self.ee_timer = z(n, dtype=i32)
        self.ee_hold = z(n, dtype=i32)
        self.episode_step = z(n, dtype=i32)
        self.base_state = z(n, len(self.BASE_STATE))
        self.ee_state = z(n, len(EE_STATE_COLUMNS))
        self.term_values = z(n, TERM_COUNT)
        self.episode_sums = z(n, TERM_COUNT)
        self.finished_sums = z(TERM_COUNT)
        self.finished_count = z(1, dtype=i32)
        self.finished_length = z(1)
        self.nan_count = z(1, dtype=i32)
        self.any_reset = z(1, dtype=i32)
        self.rew_loco = z(n)
        self.rew_arm = z(n)
        self.dones = z(n)
        self.time_outs = z(n)
        self.reset_env = z(n, dtype=i32)
        self.force_reset = z(n, dtype=i32)
        self.world_mask = z(n + 1, dtype=wp.bool)
        self.art_mask = z(n, dtype=wp.bool)
        self.loco_obs = z(n, K.LOCO_OBS_DIM)
        self.arm_obs = z(n, K.ARM_OBS_DIM)
        self.priv_obs = z(n, K.PRIV_OBS_DIM)
        self.push_force = z(n, 3)
        self.push_steps = z(n, dtype=i32)
        self.stage_arr = wp.array([1], dtype=i32)
        self.freeze_commands = wp.array([0], dtype=i32)
        self.weights = wp.array(stage_weights(1), dtype=f32)
        seeds = self._rng_np.integers(0, 2**31 - 1, size=n, dtype=np.int64)
        self.rng = wp.array(self._seed_states(seeds), dtype=wp.uint32)

        self.default_leg_q = wp.array(np.asarray(spec.default_leg_q, np.float32))
        self.default_arm_q = wp.array(np.asarray(spec.default_arm_q, np.float32))
        self.default_grip_q = wp.array(np.asarray(spec.default_gripper_q, np.float32))
        leg_scale = np.full(K.LEG_JOINT_COUNT, self.cfg.actions.leg_action_scale, np.float32)
        leg_scale[0::3] *= self.cfg.actions.hip_scale_reduction
        self.leg_scale = wp.array(leg_scale)
        lo = np.concatenate([spec.leg_q_lower, spec.arm_q_lower]).astype(np.float32)
        hi = np.concatenate([spec.leg_q_upper, spec.arm_q_upper]).astype(np.float32)
        self.q_lower, self.q_upper = wp.array(lo), wp.array(hi)
        self.leg_coord = wp.array(lay.leg_coord.astype(np.int32))
        self.arm_coord = wp.array(lay.arm_coord.astype(np.int32))
        self.grip_coord = wp.array(lay.gripper_coord.astype(np.int32))

        # per-world randomized physical parameters (set in _randomize_start)
        self.friction = z(n)
        self.added_mass = z(n)
        self.motor_strength = wp.array(np.ones(n, np.float32))
        self._group_buffers()

        self.reward_params = reward_params(self.cfg, self.dt)
        self.command_params = command_params(self.cfg, self.dt)

    def _group_buffers(self) -> None:
        """The launch structs of the kernels: references to (views of) the buffers above, grouped by role (no new
        arrays, so the saved env state keeps its names)."""
        n, cfg = self.num_envs, self.cfg
        nj = K.JOINT_COUNT
        hist = K.Histories()
        for name in ("leg_actions", "last_leg_actions", "last_last_leg_actions", "leg_target", "last_leg_target",
                     "last_last_leg_target", "arm_actions", "last_arm_actions", "last_last_arm_actions", "arm_target",
                     "last_arm_target", "last_last_arm_target", "last_dof_vel", "last_contacts"):
            setattr(hist, name, getattr(self, name))
        self.histories = hist
        st = K.StepState()
        st.jq, st.jqd, st.tau = (a.reshape((n, nj)) for a in (self.jq, self.jqd, self.tau))
        st.foot_pos, st.foot_vel, st.foot_force = (a.reshape((n, K.FOOT_COUNT))
                                                   for a in (self.foot_pos, self.foot_vel, self.foot_force))
        for name in ("base_state", "ee_state", "foot_contact", "collision_flag"):
            setattr(st, name, getattr(self, name))
        self.step_state = st
        joints = K.JointDefaults()
        joints.leg_q, joints.arm_q, joints.grip_q = self.default_leg_q, self.default_arm_q, self.default_grip_q
        joints.q_lower, joints.q_upper = self.q_lower, self.q_upper
        self.joint_defaults = joints
        world = K.WorldParams()
        world.friction, world.added_mass, world.motor_strength = self.friction, self.added_mass, self.motor_strength
        self.world_params = world
        log = K.EpisodeLog()
        log.episode_sums, log.finished_sums = self.episode_sums, self.finished_sums
        log.finished_count, log.finished_length = self.finished_count, self.finished_length
        self.episode_log = log
        self.action_params = action_params(cfg, self.leg_scale)
        self.reset_params = reset_params(cfg, self.spec.init_base_height)

    def _sim_arrays(self, state) -> "K.SimArrays":
        """The Newton arrays of ``state`` (state_0 and state_1 swap every substep), model and control as a struct."""
        sim, model = self.sim, self.sim.model
        a = K.SimArrays()
        a.joint_q, a.joint_qd, a.body_q, a.body_qd = state.joint_q, state.joint_qd, state.body_q, state.body_qd
        a.body_com, a.joint_target_ke, a.joint_target_kd = model.body_com, model.joint_target_ke, model.joint_target_kd
        a.joint_effort_limit, a.joint_target_q = model.joint_effort_limit, sim.control.joint_target_q
        a.shape_force = self.contact_sensor.total_force
        return a

    @staticmethod
    def _seed_states(seeds: np.ndarray) -> np.ndarray:
        """Per-env uint32 RNG states (distinct seeds; Warp's PCG advances them in the kernels)."""
        return (seeds.astype(np.uint64) * np.uint64(2654435761) % np.uint64(2**32)).astype(np.uint32)

    def _setup_contacts(self) -> None:
        """Contact sensing on every colliding robot shape (feet, trunk/legs, arm) via CONTACT_F observables."""
        lay, n = self.sim.layout, self.num_envs
        sensed = np.nonzero(lay.shape_category >= 0)[0]
        self.sensed_local = sensed
        global_idx = (np.arange(n)[:, None] * lay.shape_count + sensed[None, :]).reshape(-1).tolist()
        self.collision_pipeline = newton.CollisionPipeline(
            self.sim.model, rigid_contact_max=self.sim.solver.get_max_contact_count(), soft_contact_max=0)
        self.contacts = self.collision_pipeline.contacts()
        self.contact_sensor = SensorContact(self.sim.model, sensing_shapes=global_idx,
                                            request_contact_attributes=False)
        kinds = set(self.contact_sensor.solver_observable_kinds) | {self.sim.solver.ObservableKind.OVERFLOW}
        self.observables = self.sim.solver.observables(kinds, contacts=self.contacts)
        pos = {int(s): k for k, s in enumerate(sensed)}
        idx = K.EnvIndex()
        idx.coord_count = lay.coord_count
        idx.dof_count = lay.dof_count
        idx.body_count = lay.body_count
        idx.shape_count = len(sensed)
        idx.base_body = lay.base_body
        idx.ee_body = lay.ee_body
        idx.leg_coord = self.leg_coord
        idx.leg_dof = wp.array(lay.leg_dof.astype(np.int32))
        idx.arm_coord = self.arm_coord
        idx.arm_dof = wp.array(lay.arm_dof.astype(np.int32))
        idx.grip_coord = self.grip_coord
        idx.foot_body = wp.array(lay.foot_body.astype(np.int32))
        idx.foot_shape = wp.array(np.array([pos[int(s)] for s in lay.foot_shape], np.int32))
        idx.foot_offset = wp.array(lay.foot_offset.astype(np.float32), dtype=wp.vec3)
        idx.foot_radius = wp.array(lay.foot_radius.astype(np.float32))
        idx.shape_category = wp.array(lay.shape_category[sensed].astype(np.int32))
        idx.ee_offset = wp.vec3(*self.spec.ee_offset)
        self.index = idx

    def _randomize_start(self) -> None:
        """Sample per-world friction, added trunk mass and motor strength once, and notify the solver."""
        n, lay, model, cfg = self.num_envs, self.sim.layout, self.sim.model, self.cfg
        rng = self._rng_np
        if cfg.randomization.randomize:
            mu = rng.uniform(*cfg.randomization.friction_range, size=n)
            dm = rng.uniform(*cfg.randomization.added_mass_range, size=n)
            ks = rng.uniform(*cfg.randomization.motor_strength_range, size=n)
        else:
            mu = np.full(n, cfg.sim.ground_friction)
            dm = np.zeros(n)
            ks = np.ones(n)
        self.friction.assign(mu.astype(np.float32))
        self.added_mass.assign(dm.astype(np.float32))
        self.motor_strength.assign(ks.astype(np.float32))
        # friction: every robot shape of world w (the ground keeps its own; MuJoCo takes the max)
        shape_mu = model.shape_material_mu.numpy()
        shape_world = model.shape_world.numpy()
        robot_shapes = shape_world >= 0
        shape_mu[robot_shapes] = mu[shape_world[robot_shapes]]
        ground = shape_world < 0
        shape_mu[ground] = min(cfg.randomization.friction_range[0], cfg.sim.ground_friction) if cfg.randomization.randomize else shape_mu[ground]
        model.shape_material_mu.assign(shape_mu.astype(np.float32))
        # added mass on the trunk (inertia scaled with it to keep the radius of gyration)
        mass = model.body_mass.numpy()
        inertia = model.body_inertia.numpy()
        trunk = np.arange(n) * lay.body_count + lay.base_body
        m0 = mass[trunk].copy()
        m1 = np.maximum(m0 + dm, 0.2 * m0)
        mass[trunk] = m1
        inertia[trunk] *= (m1 / m0)[:, None, None]
        model.body_mass.assign(mass)
        model.body_inertia.assign(inertia)
        inv_mass = model.body_inv_mass.numpy()
        inv_mass[trunk] = 1.0 / m1
        model.body_inv_mass.assign(inv_mass)
        inv_inertia = model.body_inv_inertia.numpy()
        inv_inertia[trunk] = np.linalg.inv(inertia[trunk])
        model.body_inv_inertia.assign(inv_inertia)
        # motor strength: scale every actuated joint's PD gains of world w
        ke = model.joint_target_ke.numpy().reshape(n, lay.dof_count)
        kd = model.joint_target_kd.numpy().reshape(n, lay.dof_count)
        act = np.concatenate([lay.leg_dof, lay.arm_dof])
        ke[:, act] *= ks[:, None]
        kd[:, act] *= ks[:, None]
        model.joint_target_ke.assign(ke.reshape(-1))
        model.joint_target_kd.assign(kd.reshape(-1))
        flags = newton.ModelFlags
        changed = flags.SHAPE_PROPERTIES | flags.BODY_INERTIAL_PROPERTIES | flags.JOINT_DOF_FORCE_PROPERTIES
        g_lo, g_hi = cfg.randomization.gravity_offset_range
        if cfg.randomization.randomize and (g_lo != 0.0 or g_hi != 0.0):
            g = np.array([0.0, 0.0, -9.81]) + rng.uniform(g_lo, g_hi, size=(n, 3))
            model.set_gravity(g.astype(np.float32))
            changed |= flags.MODEL_PROPERTIES
        self.sim.solver.notify_model_changed(changed)

    # ------------------------------------------------------------------ stage / weights
    def set_stage(self, stage: int) -> None:
        """Switch stage (1: loco only, arm held; 2: arm active + guidance) by writing device arrays."""
        if stage not in (1, 2):
            raise ValueError(f"stage must be 1 or 2, got {stage}")
        self.stage = stage
        self.stage_arr.assign(np.array([stage], np.int32))
        self.set_reward_weights(stage_weights(stage, stage2_overrides=self.stage2_weight_overrides))
        # force command resampling at the next step so targets match the stage
        self.vel_timer.zero_()
        self.ee_timer.zero_()

    @property
    def stage2_weight_overrides(self) -> dict[str, float]:
        """Stage-2 reward weights that EnvConfig sets instead of the table's (rewards.stage_weights)."""
        return {str(name): float(weight) for name, weight in self.cfg.rewards.stage2_reward_weights}

    def set_reward_weights(self, weights: np.ndarray) -> None:
        """Overwrite the (2, TERM_COUNT) raw reward weights in place (no recapture)."""
        w = np.asarray(weights, np.float32)
        if w.shape != (2, TERM_COUNT):
            raise ValueError(f"weights must have shape (2, {TERM_COUNT}), got {w.shape}")
        self.weights.assign(w)

    # ------------------------------------------------------------------ the step
    def _physics(self) -> None:
        """Decimation substeps; contact forces are exported on the last one."""
        sim = self.sim
        for i in range(sim.cfg.decimation):
            last = i == sim.cfg.decimation - 1
            sim.state_0.clear_forces()
            sim.solver.step(sim.state_0, sim.state_1, sim.control, self.contacts if last else None, sim.cfg.dt,
                            observables=self.observables if last else None)
            sim.state_0, sim.state_1 = sim.state_1, sim.state_0

    def _apply_actions(self) -> None:
        """Launch the action and push kernels."""
        cfg, n, lay = self.cfg, self.num_envs, self.sim.layout
        wp.launch(K.apply_actions_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.index, self.joint_defaults, self.action_params, self.stage_arr, self.histories,
                          self.motor_offset],
                  outputs=[self.commands, self.sim.control.joint_target_q])
        push_period = int(round(cfg.randomization.push_interval_s / self.dt)) if cfg.randomization.push_interval_s > 0 else 0
        wp.launch(K.random_push_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[push_period, int(round(cfg.randomization.push_duration_s / self.dt)), cfg.randomization.push_force_range[0],
                          cfg.randomization.push_force_range[1], self.episode_step],
                  outputs=[self.rng, self.push_force, self.push_steps])
        wp.launch(K.push_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.push_force, self.push_steps, lay.dof_count], outputs=[self.sim.control.joint_f])

    def _post_physics(self) -> None:
        """Rewards and terminations on the new state, then masked resets, commands and observations."""
        sim, n, lay, cfg = self.sim, self.num_envs, self.sim.layout, self.cfg
        self.contact_sensor.update(None, self.contacts, observables=self.observables)
        s = sim.state_0
        self._launch_post(self.weights, self.episode_sums, self.rew_loco, self.rew_arm)
        wp.launch(K.advance_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.dt, cfg.rewards.gait_frequency, self.step_state], outputs=[self.histories, self.gait_phase])
        self.any_reset.zero_()
        if cfg.resets.reverse_pitch_termination:
            wp.launch(K.reverse_pitch_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                      inputs=[self.stage_arr, self.base_state, self.ee_target, self.ee_timer, self.ee_hold,
                              cfg.commands.ee_frame_height, cfg.resets.reverse_pitch, cfg.resets.reverse_pitch_dz,
                              cfg.resets.reverse_pitch_hold_share],
                      outputs=[self.force_reset])
        wp.launch(K.termination_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[lay.coord_count, lay.dof_count, s.joint_q, s.joint_qd, self.base_state, cfg.resets.terminal_height,
                          self.max_episode_steps],
                  outputs=[self.rew_loco, self.rew_arm, self.episode_step, self.force_reset, self.dones,
                           self.time_outs, self.reset_env, self.world_mask, self.art_mask, self.nan_count,
                           self.any_reset])
        # solver.reset + reset kernel + masked FK only run on steps where some env resets (a conditional
        # node in the captured graph; evaluated on the device, no host sync)
        if cfg.conditional_reset:
            wp.capture_if(self.any_reset, on_true=self._masked_reset)
        else:
            self._masked_reset()
        self._commands_and_obs()

    def _masked_reset(self) -> None:
        """solver.reset on flagged worlds, new joint state, masked FK (flags already in reset_env/masks)."""
        sim, n = self.sim, self.num_envs
        s = sim.state_0
        sim.solver.reset(s, world_mask=self.world_mask, flags=newton.StateFlags.NONE)
        wp.launch(K.reset_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.index, self.joint_defaults, self.reset_params, self.reset_env],
                  outputs=[self.rng, s.joint_q, s.joint_qd, self.histories, self.motor_offset, self.episode_step,
                           self.gait_phase, self.push_steps, self.episode_log])
        newton.eval_fk(sim.model, s.joint_q, s.joint_qd, s, mask=self.art_mask)

    def _commands_and_obs(self) -> None:
        """Command timers/resampling, then all observations."""
        n = self.num_envs
        s = self.sim.state_0
        wp.launch(K.command_kernel, dim=n, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.command_params, self.stage_arr, self.reset_env, self.freeze_commands],
                  outputs=[self.vel_timer, self.ee_timer, self.ee_hold, self.rng, self.commands, self.ee_target,
                           self.ee_target_6d, self.ee_target_rpy])
        self._observe(s)

    def _observe(self, s) -> None:
        """Launch the observation kernel on state s."""
        wp.launch(K.observation_kernel, dim=self.num_envs, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.index, self.joint_defaults, s.joint_q, s.joint_qd, self.step_state, self.commands,
                          self.ee_target, self.ee_target_6d, self.gait_phase, self.histories, self.world_params,
                          self.cfg.obs_clip],
                  outputs=[self.loco_obs, self.arm_obs, self.priv_obs])

    def _step_impl(self) -> None:
        """The whole env step (captured as one graph)."""
        self._apply_actions()
        self._physics()
        self._post_physics()

    def step_phases(self) -> dict:
        """The phases of one step in order, as callables launching their kernels (for profiling; the captured
        step runs the masked reset conditionally)."""
        return {
            "actions": self._apply_actions,
            "physics": self._physics,
            "contacts": lambda: self.contact_sensor.update(None, self.contacts, observables=self.observables),
            "state_rewards": lambda: self._launch_post(self.weights, self.episode_sums, self.rew_loco, self.rew_arm),
            "masked_reset": self._masked_reset,
            "commands_obs": self._commands_and_obs,
        }

    def profile_step(self, steps: int = 20) -> dict[str, float]:
        """Mean wall time [ms] of each phase of an *uncaptured* step, synchronizing between phases (profiling
        only: eager launches add overhead the captured graph does not have)."""
        import time

        phases = self.step_phases()
        acc = {k: 0.0 for k in phases}
        with wp.ScopedDevice(self.device):
            for _ in range(steps):
                for name, fn in phases.items():
                    wp.synchronize_device(self.device)
                    t0 = time.perf_counter()
                    fn()
                    wp.synchronize_device(self.device)
                    acc[name] += time.perf_counter() - t0
        return {k: 1e3 * v / steps for k, v in acc.items()}

    def step(self) -> None:
        """Advance every env by one policy step using the actions currently in ``leg_actions``/``arm_actions``."""
        with wp.ScopedDevice(self.device):
            if self.graph is not None:
                wp.capture_launch(self.graph)
            else:
                self._step_impl()

    # ------------------------------------------------------------------ resets
    def reset_all(self) -> None:
        """Reset every env (eager, outside the graph): new initial state, commands and observations."""
        with wp.ScopedDevice(self.device):
            self.reset_env.fill_(1)
            self.world_mask.fill_(True)
            self.art_mask.fill_(True)
            self._masked_reset()
            # state quantities for the first observation (no physics step yet)
            self.refresh_state()
            self._commands_and_obs()
            self.reset_env.zero_()
            self.world_mask.zero_()
            self.art_mask.zero_()
            self.finished_sums.zero_()
            self.finished_count.zero_()
            self.finished_length.zero_()
            self.dones.zero_()
            self.time_outs.zero_()
            if self.cfg.resets.random_initial_episode_step:
                self.randomize_episode_steps()

    def randomize_episode_steps(self) -> None:
        """Set every env's episode counter to a uniform integer in [0, max_episode_steps) (numpy, seeded by
        EnvConfig.seed): the original's init_at_random_ep_len, so timeouts stay spread over the episode length."""
        rng = np.random.default_rng([int(self.cfg.seed), 0x5EED])
        self.episode_step.assign(rng.integers(0, self.max_episode_steps, self.num_envs, dtype=np.int32))

    def _launch_post(self, weights, sums, rew_loco, rew_arm) -> None:
        """Launch the state/reward kernel with the given weight, episode-sum and reward buffers."""
        wp.launch(K.post_physics_kernel, dim=self.num_envs, block_dim=self.cfg.kernel_block_dim,
                  inputs=[self.index, self.reward_params, self.joint_defaults, self._sim_arrays(self.sim.state_0),
                          self.commands, self.ee_target, self.ee_target_rpy, self.gait_phase, self.histories, weights],
                  outputs=[self.step_state, self.term_values, sums, rew_loco, rew_arm])

    def refresh_state(self) -> None:
        """Recompute base/EE state buffers from the current (reset) state without rewarding anything."""
        n = self.num_envs
        self._launch_post(wp.zeros((2, TERM_COUNT), dtype=wp.float32), wp.zeros((n, TERM_COUNT), dtype=wp.float32),
                          wp.zeros(n, dtype=wp.float32), wp.zeros(n, dtype=wp.float32))
        self.last_dof_vel.zero_()

    # ------------------------------------------------------------------ evaluation helpers
    def set_commands(self, velocity: np.ndarray | None = None, ee_lpy_rpy: np.ndarray | None = None,
                     *, freeze: bool = True) -> None:
        """Set velocity commands (N, 3: vx [m/s], vy [m/s], wz [rad/s]; the pitch/roll commands are zeroed, i.e.
        level body / no guidance yet) and/or EE targets (N, 6: l [m], p, y, roll, pitch, yaw [rad]); with freeze
        the env stops resampling them."""
        with wp.ScopedDevice(self.device):
            if velocity is not None:
                c = self.commands.numpy()
                c[:, CMD_VELOCITY] = np.asarray(velocity, np.float32).reshape(self.num_envs, 3)
                c[:, CMD_BODY] = 0.0
                self.commands.assign(c)
            if ee_lpy_rpy is not None:
                arr = wp.array(np.asarray(ee_lpy_rpy, np.float32).reshape(self.num_envs, 6), dtype=wp.float32)
                wp.launch(K.set_ee_target_kernel, dim=self.num_envs, block_dim=self.cfg.kernel_block_dim,
                          inputs=[arr], outputs=[self.ee_target, self.ee_target_6d, self.ee_target_rpy])
            self.freeze_commands.assign(np.array([1 if freeze else 0], np.int32))
            self._observe(self.sim.state_0)

    def request_reset(self, mask: np.ndarray) -> None:
        """Reset the envs where mask (N,) is true at the end of the next step (dones = 1, not a timeout)."""
        with wp.ScopedDevice(self.device):
            self.force_reset.assign(np.asarray(mask, dtype=bool).astype(np.int32))

    def set_push(self, force: np.ndarray, duration_s: float) -> None:
        """Apply a world-frame force (N, 3) [N] on each base COM for duration_s seconds."""
        with wp.ScopedDevice(self.device):
            self.push_force.assign(np.asarray(force, np.float32).reshape(self.num_envs, 3))
            self.push_steps.fill_(int(round(duration_s / self.dt)))

    # ------------------------------------------------------------------ exact save / restore
    _MJW_CARRIED = ("qacc_warmstart", "qacc", "act", "ctrl", "qfrc_applied", "xfrc_applied", "time")
    _MODEL_RANDOMIZED = ("shape_material_mu", "body_mass", "body_inertia", "body_inv_mass", "body_inv_inertia",
                         "joint_target_ke", "joint_target_kd", "gravity")

    def _state_arrays(self) -> dict[str, wp.array]:
        """Every Warp array that carries env state between steps, by a stable name."""
        out = {f"env.{k}": v for k, v in vars(self).items() if isinstance(v, wp.array)}
        sim = self.sim
        for sname, st in (("state_0", sim.state_0), ("state_1", sim.state_1)):
            for k in ("joint_q", "joint_qd", "body_q", "body_qd"):
                out[f"{sname}.{k}"] = getattr(st, k)
        for k in ("joint_target_q", "joint_f"):
            out[f"control.{k}"] = getattr(sim.control, k)
        for k in self._MJW_CARRIED:
            arr = getattr(sim.solver.mjw_data, k, None)
            if isinstance(arr, wp.array):
                out[f"mjw.{k}"] = arr
        for k in self._MODEL_RANDOMIZED:
            out[f"model.{k}"] = getattr(sim.model, k)
        return out

    def get_state(self) -> dict[str, np.ndarray]:
        """Host copy of the complete env state (for exact checkpoint/resume)."""
        return {k: v.numpy().copy() for k, v in self._state_arrays().items()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a state saved by get_state on an env of the same robot and size (in place, graph-safe)."""
        arrays = self._state_arrays()
        missing = sorted(set(arrays) - set(state))
        if missing:
            raise ValueError(f"env state is missing {len(missing)} arrays (e.g. {missing[0]}); saved by another version?")
        for k, arr in arrays.items():
            v = np.asarray(state[k])
            if tuple(v.shape) != tuple(arr.numpy().shape):
                raise ValueError(f"env state '{k}' has shape {v.shape}, expected {arr.shape} "
                                 f"(checkpoint from another robot, env count or reward-term table?)")
            arr.assign(v)
        flags = newton.ModelFlags
        self.sim.solver.notify_model_changed(
            flags.SHAPE_PROPERTIES | flags.BODY_INERTIAL_PROPERTIES | flags.JOINT_DOF_FORCE_PROPERTIES
            | flags.MODEL_PROPERTIES)
        self.stage = int(self.stage_arr.numpy()[0])

    # ------------------------------------------------------------------ torch + logging
    def torch(self) -> EnvTorchViews:
        """Zero-copy torch views of observations, rewards, dones and action buffers."""
        t = wp.to_torch
        return EnvTorchViews(t(self.loco_obs), t(self.arm_obs), t(self.priv_obs), t(self.rew_loco), t(self.rew_arm),
                             t(self.dones), t(self.time_outs), t(self.leg_actions), t(self.arm_actions))

    def pop_episode_stats(self) -> dict[str, float]:
        """Mean per-term episode sums and length of episodes finished since the last call (one host sync)."""
        count = int(self.finished_count.numpy()[0])
        out: dict[str, float] = {"episodes": float(count), "nan_resets": float(self.nan_count.numpy()[0])}
        if count > 0:
            sums = self.finished_sums.numpy() / count
            out.update({f"rew_{n}": float(v) for n, v in zip(TERM_NAMES, sums)})
            out["episode_length_s"] = float(self.finished_length.numpy()[0]) / count * self.dt
        self.finished_sums.zero_()
        self.finished_count.zero_()
        self.finished_length.zero_()
        return out

    @property
    def layouts(self) -> dict:
        """Observation layouts (name, size, scale, unit per block) of the three observation vectors."""
        return {"loco": LOCO_OBS_LAYOUT, "arm": ARM_OBS_LAYOUT, "priv": PRIV_OBS_LAYOUT}


__all__ = ["DuetEnv", "EnvTorchViews"]
