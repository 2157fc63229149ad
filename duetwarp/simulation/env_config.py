"""DuetEnv configuration: control, command ranges, resampling, terminations, domain randomization."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from duetwarp.tables.metrics import TRAIN_RANGES


@dataclass(frozen=True)
class SimConfig:
    """Physics settings shared by every world."""

    dt: float = 0.005
    """Physics time step [s] (200 Hz)."""
    decimation: int = 4
    """Physics substeps per policy step (policy at 1 / (dt * decimation) = 50 Hz). Keep it even."""
    njmax: int = 96
    """Constraint rows per world reserved by MJWarp (contacts x 3 for the elliptic cone, x 4 pyramidal, + limits)."""
    nconmax: int = 24
    """Contacts per world reserved by MJWarp (the total budget is nconmax x world count)."""
    iterations: int = 20
    """Newton-solver iterations cap (the solver exits early once every world converged)."""
    ls_iterations: int = 20
    """Line-search iterations cap."""
    cone: str = "elliptic"
    """Friction cone: 'elliptic' or 'pyramidal'. Not pyramidal by default: MuJoCo regularizes each pyramid edge
    with 2 mu^2 (1 + mu^2) / impratio times the normal row's, so the normal contact softens with friction; at the
    training friction mu = 2 the foot spheres sank ~20 mm and the calf capsules touched the ground while
    standing (docs/CONVENTIONS.md, "Friction cone")."""
    impratio: float = 1.0
    """MuJoCo impratio (frictional-to-normal constraint impedance ratio; MuJoCo's default 1)."""
    ground_friction: float = 1.0
    """Default Coulomb friction coefficient of every shape [-] (per-world values set by the env)."""
    rigid_gap: float = 0.0
    """Contact detection gap [m]. Newton's default of 0.1 m creates many inactive contacts."""
    limit_ke: float = 1.0e3
    """Joint-limit stiffness [N m/rad], mapped by SolverMuJoCo to solreflimit."""
    limit_kd: float = 10.0
    """Joint-limit damping [N m s/rad]."""
    self_collisions: bool = True
    """Let the arm collide with the trunk and legs (parents and children never collide)."""


@dataclass(frozen=True)
class CommandRanges:
    """Uniform sampling ranges of the commands (the paper's range table, training column, from
    duetwarp.tables.metrics.TRAIN_RANGES) plus the stage-1 body-orientation command ranges."""

    vx: tuple[float, float] = TRAIN_RANGES["vx"]
    """Forward velocity command in the base yaw frame [m/s]."""
    vy: tuple[float, float] = TRAIN_RANGES["vy"]
    """Lateral velocity command [m/s] (not in the paper's table; the original's range)."""
    wz: tuple[float, float] = TRAIN_RANGES["wz"]
    """Yaw-rate command [rad/s]."""
    pitch: tuple[float, float] = (-0.4, 0.4)
    """Stage-1 base pitch command [rad] (the original's body-orientation range)."""
    roll: tuple[float, float] = (-0.4, 0.4)
    """Stage-1 base roll command [rad]."""
    l: tuple[float, float] = TRAIN_RANGES["l"]
    """EE target radius about the yaw frame origin [m]."""
    p: tuple[float, float] = TRAIN_RANGES["p"]
    """EE target latitude [rad]."""
    y: tuple[float, float] = TRAIN_RANGES["y"]
    """EE target longitude [rad]."""
    alpha: tuple[float, float] = TRAIN_RANGES["alpha"]
    """Range of the sampled EE roll (Z-Y-X Euler) [rad]; the table's alpha row (docs/CONVENTIONS.md)."""
    beta: tuple[float, float] = TRAIN_RANGES["beta"]
    """Range of the sampled EE pitch [rad]; the table's beta row."""
    gamma: tuple[float, float] = TRAIN_RANGES["gamma"]
    """Range of the sampled EE yaw [rad]; the table's gamma row."""

    def validate(self) -> None:
        """Raise ValueError with one line if any range is empty, inverted or non-finite."""
        for name in ("vx", "vy", "wz", "pitch", "roll", "l", "p", "y", "alpha", "beta", "gamma"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"invalid command range {name}=({lo}, {hi}): need finite low <= high")
        if self.l[0] < 0.0:
            raise ValueError(f"invalid command range l={self.l}: radius must be >= 0")


def orientation_reward_k(ranges: CommandRanges) -> tuple[float, float, float]:
    """k of r_chi's orientation part for the included angles (alpha, beta, gamma) of duetwarp.kernels.math [1/rad].

    The included angles are alpha = atan2(r21, r11) (yaw-like), beta = atan2(r32, r22) (roll-like) and
    gamma = atan2(r13, r33) (pitch-like), while the range table's alpha, beta, gamma rows are the sampled Z-Y-X
    roll, pitch and yaw. Each angle gets 1 / width of the sampling range of its own physical axis, as the original
    pairs them (``legged_robot.py``, the scales of ``_reward_ee_tracking``): alpha <- yaw (the gamma row), beta <- roll
    (the alpha row), gamma <- pitch (the beta row). Before 2026-12-24 the rows were applied in table order, which
    weighted pitch 0.79x, roll 1.36x and yaw 0.93x the original's (docs/CONVENTIONS.md)."""
    width = lambda rng: max(rng[1] - rng[0], 1e-6)  # noqa: E731
    return 1.0 / width(ranges.gamma), 1.0 / width(ranges.alpha), 1.0 / width(ranges.beta)


@dataclass(frozen=True)
class ActionConfig:
    """Action scaling, clipping and the guidance command (the Warp struct ``ActionParams``)."""

    leg_action_scale: float = 0.25
    """Leg target = default + scale * action [rad per unit action]."""
    hip_scale_reduction: float = 0.5
    """Hip action scale factor (hips get 0.25 * 0.5 = 0.125)."""
    arm_action_scale: float = 0.25
    """Arm target = default + scale * action [rad per unit action]."""
    clip_actions: float = 10.0
    """Actions are clipped to +-clip_actions before scaling."""
    store_clipped_actions: bool = False
    """True: the clipped actions replace the raw ones in the env's action buffers, so the observations' previous
    actions and the action-rate / smoothness / hip rewards read them, as the released code's step() does
    (go1_gym/envs/automatic/legged_robot.py: self.actions = torch.clip(actions, -clip_actions, clip_actions)). False
    (the paper recipe, the shipped policy): they read the raw policy actions (the observation clipped at obs_clip).
    The original recipe's switch clipped_action_history sets it (docs/CONVENTIONS.md)."""
    guidance_scale: float = 0.4
    """Guidance command = clip(scale * a_G) [rad per unit action]."""
    guidance_pitch_clip: tuple[float, float] = (-0.3, 0.4)
    """Clip of the guidance pitch command [rad], in the measured Z-Y-X pitch sign (positive = nose down): the
    original's plan() clips its command to (-0.4, 0.3), but its orientation_control target is quat(y, -command),
    so its base may pitch 0.4 rad nose down and 0.3 nose up (docs/CONVENTIONS.md)."""
    guidance_roll_clip: tuple[float, float] = (-0.4, 0.4)
    """Clip of the guidance roll command [rad]."""


@dataclass(frozen=True)
class CommandConfig:
    """Command sampling and resampling (``CommandParams``) and the EE target frame."""

    ranges: CommandRanges = field(default_factory=CommandRanges)
    """Command sampling ranges."""
    vel_resample_s: float = 10.0
    """Velocity command resampling period [s]."""
    ee_resample_s: tuple[float, float] = (2.0, 3.0)
    """EE target hold time, uniform in this range [s]."""
    zero_command_share: float = 0.1
    """Share of velocity resamples that are exactly zero."""
    ee_frame_height: float = 0.38
    """Height of the EE target frame origin above the ground [m]."""


@dataclass(frozen=True)
class RewardConfig:
    """Constants of the reward terms (``RewardParams``) and the stage-2 weight overrides."""

    ee_tracking_w: float = 3.0
    """Weight w of the position part of r_chi (the original: 3)."""
    ee_rotation_k: float = 0.6
    """k of the reward row ee_tracking_rotation, exp(-w Delta(l, p, y)) exp(-k theta), theta the rotation angle from
    the EE's rotation to the target's [rad] (the evaluation's zeta) [1/rad]. 0.6 makes its mean orientation factor
    match r_chi's on the policies of 2026-12-24 (k 0.59-0.60 on the 1,024 still samples of each in
    benchmarks/results/axis_gains_cpu_2026-12-24/; their mean included-angle cost per radian of zeta is 0.61-0.63), so the row moves the pay between axes, not its size. The
    row is off (weight 0) unless given a stage-2 weight (``--stage2-reward-weights ee_tracking=0
    ee_tracking_rotation=1`` puts it in r_chi's place)."""
    stage2_reward_weights: tuple[tuple[str, float], ...] = ()
    """Stage-2 raw weights replacing the reward table's, ((term, weight), ...), for both policies that receive the
    term (``train.py --stage2-reward-weights``, resolved from its NAME=WEIGHT entries by the runner)."""
    orientation_heuristic_dz: tuple[float, float] = (-0.1, 0.4)
    """orientation_heuristic: the EE target counts as below / above the base when its height minus the base's
    is under the first / over the second value [m] (the original's headupdown_thres 0.1, and 0.1 + 0.3)."""
    orientation_heuristic_pitch: tuple[float, float] = (0.4, -0.3)
    """orientation_heuristic: base pitch it asks for below / above those bounds [rad] (positive = nose down)."""
    gait_frequency: float = 3.0
    """Trot stepping frequency [Hz] (the paper's f; the timing offsets [0.5, 0, 0], stance share 0.5 and
    smoothing kappa 0.07 are the constants of duetwarp.kernels.gait)."""
    foot_clearance: float = 0.06
    """Commanded swing-foot apex height above the ground contact [m]."""
    stance_length: float = 0.45
    """Raibert nominal stance length s_x [m]."""
    stance_width: float = 0.30
    """Raibert nominal stance width s_y [m]."""
    lin_vel_sigma: float = 0.25
    """sigma of the linear-velocity tracking kernel exp(-|v_xy - v_cmd|^2 / sigma) [m^2/s^2]."""
    ang_vel_sigma: float = 0.25
    """sigma of the yaw-rate tracking kernel exp(-(w_z - w_cmd)^2 / sigma) [rad^2/s^2]."""
    contact_force_sigma: float = 100.0
    """sigma of the swing-foot contact-force shaping term 1 - exp(-|F|^2 / sigma) [N^2] (WTW)."""
    contact_vel_sigma: float = 10.0
    """sigma of the stance-foot velocity shaping term 1 - exp(-|v|^2 / sigma) [m^2/s^2] (WTW)."""
    soft_dof_pos_limit: float = 0.9
    """Share of each joint range (about its middle) inside which dof_pos_limits is zero [-]."""
    foot_contact_force: float = 1.0
    """A foot is in contact when its vertical contact force exceeds this [N] (feet_slip, foot_contact obs)."""
    collision_force: float = 0.1
    """A non-foot collider counts as colliding when its contact force norm exceeds this [N]."""
    reward_sigma_neg: float = 0.02
    """Negative-part scale of the original's combined reward r = r_pos * exp(r_neg / sigma)."""


@dataclass(frozen=True)
class ResetConfig:
    """Episode length, terminations and the initial state of a reset (``ResetParams``)."""

    episode_length_s: float = 20.0
    """Episode timeout [s]."""
    terminal_height: float = 0.20
    """Terminate when the trunk origin is lower than this above the ground [m] (knees near the ground).
    The original uses 0.28 m, but our Go1 + ARX5 sags to ~0.277 m under Kp 35 at zero action and dips
    below 0.25 m while settling from a randomized reset, so 0.28 ends almost every early episode."""
    init_joint_scale: tuple[float, float] = (0.5, 1.5)
    """Reset leg joints to default * U(range) (multiplicative, as the original)."""
    init_arm_joint_scale: tuple[float, float] = (1.0, 1.0)
    """Reset arm joints to default * U(range), clamped to the joint limits [-]; (1, 1) = exactly the default (the
    paper recipe). The original draws U(0.5, 1.5) for every dof, arm included (recipe switch arm_reset_noise)."""
    init_base_vel: float = 0.5
    """Reset base linear/angular velocity components uniformly in +-init_base_vel [m/s, rad/s]."""
    motor_offset_range: tuple[float, float] = (-0.02, 0.02)
    """Per-env leg joint target offset resampled at reset [rad]."""
    random_initial_episode_step: bool = False
    """After the env's first full reset, start each env's episode counter at a uniform step in [0, episode length)
    (the original's init_at_random_ep_len), so timeouts and command re-draws do not stay synchronised across envs
    (recipe switch random_episode_phase). Off: every env starts at step 0."""
    reverse_pitch_termination: bool = False
    """Stage 2: end an episode whose body pitches away from the EE target (the original's use_terminal_pitch,
    ``legged_robot.py`` check_termination): base pitch < -reverse_pitch [rad] (nose up) while the target is more than
    reverse_pitch_dz below the base, or > +reverse_pitch (nose down) while it is more than reverse_pitch_dz above it,
    once reverse_pitch_hold_share of the target's hold time has passed (recipe switch reverse_pitch_termination)."""
    reverse_pitch: float = 0.2
    """Pitch bound of reverse_pitch_termination [rad] (Z-Y-X pitch, positive = nose down)."""
    reverse_pitch_dz: float = 0.1
    """Target-minus-base height beyond which reverse_pitch_termination applies [m]; the height is
    l sin(p) + ee_frame_height - base z, as orientation_heuristic's."""
    reverse_pitch_hold_share: float = 0.6
    """Share of the current EE target's hold time after which reverse_pitch_termination applies [-]."""


@dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomization drawn at start (``WorldParams``) and random pushes."""

    randomize: bool = True
    """Apply the domain randomization above (off: nominal values)."""
    friction_range: tuple[float, float] = (0.5, 2.0)
    """Per-world friction coefficient of the robot's shapes sampled at start [-] (the ground is set to the
    range's low end; MuJoCo takes the max of a pair). The original samples U(0.1, 3.0) per body against a
    ground of 1.0 with PhysX's *average* combine, i.e. an effective pair friction in (0.55, 2.0)."""
    added_mass_range: tuple[float, float] = (-1.0, 2.0)
    """Per-world mass added to the trunk at start [kg]."""
    motor_strength_range: tuple[float, float] = (0.9, 1.1)
    """Per-world factor on the PD gains sampled at start [-]."""
    gravity_offset_range: tuple[float, float] = (0.0, 0.0)
    """Per-world offset added to each gravity component at start [m/s^2] (off by default; the original
    redraws a global offset in U(-1, 1) every 8 s — here it is per world and fixed per run)."""
    push_interval_s: float = 0.0
    """Random base push every this many seconds per env (0 = off) during training."""
    push_force_range: tuple[float, float] = (10.0, 20.0)
    """Magnitude of a push force on the base [N] (horizontal, random direction)."""
    push_duration_s: float = 2.0
    """Duration of a push [s]."""


@dataclass(frozen=True)
class EnvConfig:
    """Everything DuetEnv needs besides the robot, in sections that mirror the Warp structs DuetEnv fills from them.
    Change settings by leaf name with ``replace`` (``EnvConfig().replace(randomize=False, seed=3)``): every leaf name
    is unique across the sections (SETTING_SECTION)."""

    sim: SimConfig = field(default_factory=SimConfig)
    """Physics settings (dt 5 ms, decimation 4 -> 50 Hz control)."""
    actions: ActionConfig = field(default_factory=ActionConfig)
    """Action scaling, clipping and the guidance command (the Warp struct ``ActionParams``)."""
    commands: CommandConfig = field(default_factory=CommandConfig)
    """Command sampling and resampling (``CommandParams``) and the EE target frame."""
    rewards: RewardConfig = field(default_factory=RewardConfig)
    """Constants of the reward terms (``RewardParams``) and the stage-2 weight overrides."""
    resets: ResetConfig = field(default_factory=ResetConfig)
    """Episode length, terminations and the initial state of a reset (``ResetParams``)."""
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    """Domain randomization drawn at start (``WorldParams``) and random pushes."""
    obs_clip: float = 100.0
    """Observations are clipped to +-obs_clip."""
    seed: int = 0
    """Seed of the per-env Warp RNG and of the start-time randomization."""
    conditional_reset: bool = True
    """Run the masked reset (solver.reset + reset kernel + masked FK) as a conditional graph node only on
    steps where some env resets (wp.capture_if); False runs it every step (masks make it a no-op)."""
    kernel_block_dim: int = 64
    """CUDA threads per block of the env's own one-thread-per-env kernels (small blocks spread a few thousand
    heavy threads over all SMs; Newton's kernels keep their own launch settings)."""

    @property
    def policy_dt(self) -> float:
        """Policy period [s] = physics dt x decimation (0.005 s x 4 = 0.02 s by default)."""
        return self.sim.dt * self.sim.decimation

    def replace(self, **settings: Any) -> EnvConfig:
        """A copy with settings changed by leaf name (``leg_action_scale=0.3``, ``randomize=False``,
        ``ranges=CommandRanges(...)``: SETTING_SECTION says which section holds each), or a whole section by its
        name (``resets=ResetConfig(...)``); an unknown name raises TypeError naming it."""
        sections: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        for name, value in settings.items():
            section = SETTING_SECTION.get(name)
            if section is None:
                raise TypeError(f"EnvConfig has no setting {name!r}")
            if section == "":
                top[name] = value
            else:
                sections.setdefault(section, {})[name] = value
        for section, values in sections.items():
            top[section] = dataclasses.replace(top.get(section, getattr(self, section)), **values)
        return dataclasses.replace(self, **top)

    def settings(self) -> dict[str, Any]:
        """Every leaf setting by name (the sections flattened; sim and ranges stay objects), as replace takes them."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in SECTION_NAMES:
                out.update({g.name: getattr(value, g.name) for g in dataclasses.fields(value)})
            else:
                out[f.name] = value
        return out

    def validate(self) -> None:
        """Raise ValueError with one line for inconsistent settings."""
        c, rw, rs, dr = self.commands, self.rewards, self.resets, self.randomization
        c.ranges.validate()
        for section, name in (("commands", "ee_resample_s"), ("randomization", "friction_range"),
                              ("randomization", "added_mass_range"), ("randomization", "motor_strength_range"),
                              ("randomization", "gravity_offset_range"), ("resets", "motor_offset_range"),
                              ("resets", "init_joint_scale"), ("resets", "init_arm_joint_scale"),
                              ("randomization", "push_force_range")):
            lo, hi = getattr(getattr(self, section), name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"invalid range {name}=({lo}, {hi}): need finite low <= high")
        from duetwarp.tables.rewards import parse_weight_overrides

        parse_weight_overrides(rw.stage2_reward_weights)  # the one reader of the overrides (one-line ValueError)
        if not (math.isfinite(rw.ee_rotation_k) and rw.ee_rotation_k >= 0.0):
            raise ValueError(f"invalid ee_rotation_k={rw.ee_rotation_k}: need a finite value >= 0 [1/rad]")
        lo, hi = rw.orientation_heuristic_dz
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"invalid orientation_heuristic_dz=({lo}, {hi}): need finite low <= high")
        if self.kernel_block_dim < 1 or self.kernel_block_dim > 1024:
            raise ValueError("kernel_block_dim must be in [1, 1024]")
        if rs.episode_length_s <= 0:
            raise ValueError("episode_length_s must be > 0")
        if not 0.0 <= c.zero_command_share <= 1.0:
            raise ValueError("zero_command_share must be in [0, 1]")
        if not (math.isfinite(rs.reverse_pitch) and math.isfinite(rs.reverse_pitch_dz)
                and 0.0 <= rs.reverse_pitch_hold_share <= 1.0):
            raise ValueError("reverse_pitch and reverse_pitch_dz must be finite, reverse_pitch_hold_share in [0, 1]")


SECTION_NAMES: tuple[str, ...] = ("actions", "commands", "rewards", "resets", "randomization")
"""EnvConfig's sections (sim is the physics' own config, kept whole)."""


def _setting_sections() -> dict[str, str]:
    """Leaf setting name -> its EnvConfig section ("" for EnvConfig's own fields); leaf names must be unique."""
    out: dict[str, str] = {}
    for f in dataclasses.fields(EnvConfig):
        if f.name in SECTION_NAMES:
            for g in dataclasses.fields(f.default_factory()):  # type: ignore[misc]
                if g.name in out:
                    raise RuntimeError(f"EnvConfig setting {g.name} appears in two sections")
                out[g.name] = f.name
    for f in dataclasses.fields(EnvConfig):
        out.setdefault(f.name, "")  # a section's own name replaces it whole
    return out


SETTING_SECTION: dict[str, str] = _setting_sections()
"""Section of every EnvConfig setting by leaf name ("" for top-level fields and the sections themselves)."""


EVALUATION_PROTOCOL: dict[str, Any] = {
    "randomize": False,
    "push_interval_s": 0.0,
    "reverse_pitch_termination": False,
    "random_initial_episode_step": False,
    "init_arm_joint_scale": (1.0, 1.0),
    "stage2_reward_weights": (),
}
"""Settings that evaluation, the scenarios, play and sim2sim set over the env config a checkpoint trained with
(checkpoint.env_config_from_checkpoint): nominal dynamics (no domain randomization, no pushes), no training-only
episode endings or phases, the arm reset at its default pose, the reward table's own weights. Everything else —
actions and their scales and clips, observations, control and physics, the terminal height — stays what the policy
trained with. The evaluation's targets and velocity commands come from its own protocol (duetwarp.tables.metrics)."""


def evaluation_env_config(trained: EnvConfig | None = None, *, seed: int = 0, **extra: Any) -> EnvConfig:
    """The env config of an evaluation, scenario or replay: a checkpoint's trained config (None: today's defaults)
    with EVALUATION_PROTOCOL, the seed and any extra settings (e.g. episode_length_s) over it."""
    return (trained if trained is not None else EnvConfig()).replace(**{**EVALUATION_PROTOCOL, "seed": seed, **extra})
