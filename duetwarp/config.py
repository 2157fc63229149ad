"""Training configuration (a dataclass; duetwarp.cli builds the train.py flags from its fields and docstrings)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Optional

CUDA_DEFAULT_ENVS: int = 4096
"""Parallel envs of a run on CUDA when --num-envs is not given (the shipped policy's count)."""
CPU_DEFAULT_ENVS: int = 64
"""Parallel envs of a run on the CPU when --num-envs is not given (for trying things out)."""

VARIANTS: tuple[str, ...] = ("roboduet", "cooperated", "two_stage", "unified")
"""Training variants of the paper's ablation: cooperative (two policies) or unified (one actor with two
heads), with or without the two-stage schedule."""


COOPERATIVE_VARIANTS: tuple[str, ...] = ("roboduet", "cooperated")
"""Variants with two cooperative policies (loco + arm with 2 guidance outputs); the others are unified."""

TWO_STAGE_VARIANTS: tuple[str, ...] = ("roboduet", "two_stage")
"""Variants that start with stage 1 (loco only, arm held); the others train stage 2 from iteration 0."""

VARIANT_LABELS: dict[str, str] = {"roboduet": "RoboDuet", "cooperated": "Cooperative", "two_stage": "Two-Stage",
                                  "unified": "Unified"}
"""Column name of each variant in the paper's tables."""


def is_cooperative(variant: str) -> bool:
    """Whether a variant uses two cooperative policies (loco + arm) rather than one unified actor."""
    return variant in COOPERATIVE_VARIANTS


def is_two_stage(variant: str) -> bool:
    """Whether a variant starts with stage 1 (loco only) before stage 2."""
    return variant in TWO_STAGE_VARIANTS


class UnknownVariantError(ValueError):
    """Raised for a variant outside VARIANTS (one-line message listing the choices)."""


def check_variant(name: str) -> str:
    """Return name if it is a known variant, else raise UnknownVariantError listing the choices."""
    if name not in VARIANTS:
        raise UnknownVariantError(f"unknown variant '{name}'; choose one of: {', '.join(VARIANTS)}")
    return name


@dataclass
class PPOConfig:
    """PPO settings of a learner (both cooperative learners use the same ones)."""

    epochs: int = 5
    """PPO epochs per iteration."""
    mini_batches: int = 4
    """PPO mini-batches per epoch."""
    lr: float = 5e-4
    """Initial learning rate of both policies (KL-adaptive)."""
    desired_kl: float = 0.01
    """Target KL of the adaptive learning-rate schedule."""
    clip: float = 0.2
    """PPO clip range."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    entropy_coef: float = 0.01
    """Entropy bonus coefficient (both learners, unless arm_entropy_coef is given)."""
    arm_entropy_coef: float | None = None
    """Entropy bonus coefficient of the arm learner of the cooperative variants; None = entropy_coef. Under the
    shared 0.01 the arm's joint-action std was ~0.4 at iteration 20200, from its 0.1 start, held there by the bonus
    (lab/analysis/learner_gradients.py; BENCHMARKS.md, 2026-12-22)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    arm_seed_offset: int = 7
    """The arm learner's minibatch-shuffle generator is seeded with --seed plus this offset (the loco one with
    --seed)."""


@dataclass
class ModelConfig:
    """Actor-critic networks of the policies."""

    normalize_obs: bool = False
    """Running mean/std observation normalizers (the original uses fixed scales only)."""
    hidden: list[int] = field(default_factory=lambda: [512, 256, 128])
    """Hidden layer sizes of the cooperative loco and arm actors and critics."""
    unified_hidden: list[int] = field(default_factory=lambda: [1024, 512, 256])
    """Hidden layer sizes of the unified actor trunk and its critics (the paper doubles them)."""
    loco_init_std: float = 1.0
    """Initial action noise std of the loco policy."""
    arm_init_std: float = 0.1
    """Initial action noise std of the arm policy."""
    unified_init_std: float = 1.0
    """Initial action noise std of the unified policy."""
    arm_tanh_outputs: int = 2
    """Last outputs of the arm actor squashed by tanh (the 2 guidance actions)."""
    arm_fk_orientation: bool = False
    """Also feed the arm actor its current EE orientation (6D, yaw-only frame), computed by forward kinematics from
    its own joint-angle and base roll/pitch observations (duetwarp/ppo/arm_fk.py): the deployable form of the
    original's adaptation estimate of its EE pose. Off = the paper's observation list. Cooperative variants only."""
    arm_fk_position: bool = False
    """With arm_fk_orientation: also feed the arm actor its EE point's position relative to the trunk origin in the
    yaw-only frame [m] (3 inputs), by the same forward kinematics (duetwarp/ppo/arm_fk.py): the position part of the
    original's learned EE-pose estimate, which tells the actor where its mount puts the EE (e.g. A1's 3 cm forward
    mount). Appended after the orientation (and error) inputs."""
    loco_ee_target: bool = False
    """Also feed the loco actor and critic the EE target (the arm observation's ee_target_lpy and ee_target_6d
    blocks, 9 inputs, zeros in stage 1), as the original's dog observation does in stage 2; off = the paper's loco
    observation list. --init-from / --init-loco-from of a checkpoint without it widen the loco's first layers with
    zero-weighted columns (same actions at the start). Cooperative variants only (the unified actor sees the arm
    observation anyway)."""
    arm_orientation_error: bool = False
    """With arm_fk_orientation: also feed the arm actor the rotation still to make from that orientation to the
    target's, E = R* R^T in the yaw-only frame, as sin(theta) * axis and cos(theta) (4 inputs; duetwarp/ppo/arm_fk.py).
    A parameter-free function of the observation (no new information), in the form a controller uses."""
    arm_target_angles: bool = False
    """With arm_fk_orientation: also feed the arm actor the target orientation as its three included angles alpha,
    beta, gamma [rad] in the yaw-only frame (3 inputs, computed from the ee_target_6d block; duetwarp/ppo/arm_fk.py):
    the coordinates the EE-tracking reward compares, and the form of the original's arm observation
    (commands_arm_obs[:, 3:6]), beside our 6D. Appended after the other FK inputs."""


@dataclass
class TrainConfig:
    """RoboDuet training run: robot, variant, schedule, PPO settings, logging and checkpoints."""

    robot: str = "go1_arx5"
    """Robot name (go1_arx5, go2_arx5, a1_arx5)."""
    variant: str = "roboduet"
    """roboduet (cooperative + two-stage), cooperated (cooperative, stage 2 from iteration 0),
    two_stage (unified + two-stage), unified (unified, stage 2 from iteration 0)."""
    device: str = "auto"
    """'auto' (cuda if available, else cpu), 'cpu', 'cuda' or 'cuda:N'."""
    num_envs: Optional[int] = None
    """Parallel envs; default 4096 on CUDA and 64 on CPU."""
    seed: int = 0
    """Seed of torch, numpy and the env's per-env Warp RNG (offset by the rank under torchrun)."""
    run_dir: Optional[str] = None
    """Output folder (config, checkpoints, TensorBoard); default runs/<robot>_<variant>_<time>."""
    resume: Optional[str] = None
    """Checkpoint to continue from exactly (model, optimizers, normalizers, env state, RNG states)."""
    overwrite: bool = False
    """Start a new run in a --run-dir that holds an earlier run: its config.json, metrics.jsonl, checkpoints/, tb/
    and videos/ are deleted first (other files stay). Without it a new run refuses a non-empty run dir. Excludes
    --resume."""
    init_from: Optional[str] = None
    """Checkpoint (lean.pt or a full one) to continue training from on another machine or env count: policies,
    optimizers, normalizers, schedule position and RNG states are restored, the env restarts from fresh resets
    with a seed derived from --seed and the checkpoint's iteration. Not bit-exact, unlike --resume."""
    init_loco_from: Optional[str] = None
    """Checkpoint whose loco policy (weights, normalizers and, if present, optimizer state and lr) starts a new run
    at the stage switch: stage 1 is skipped (the run begins at iteration --stage1-iterations) and the arm policy
    starts fresh. For A/B tests of arm settings on one locomotion prior, or restarting stage 2 with a new arm.
    RoboDuet (cooperative two-stage) only; excludes --resume and --init-from. Env-step and time counters count
    this run only."""
    max_minutes: Optional[float] = None
    """Wall-clock budget of this invocation [min]: stop at the first iteration boundary after it, with a
    checkpoint (for machines that are held for a limited time)."""
    stage1_iterations: int = 10_000
    """PPO iterations of stage 1 (loco only, arm held) for the two-stage variants."""
    stage2_iterations: int = 40_000
    """PPO iterations of stage 2 (both policies)."""
    blend_iterations: int = 0
    """Iterations over which the reward weights blend linearly from stage 1 to stage 2 (0 = abrupt switch,
    as the original)."""
    steps_per_env: int = 24
    """Env steps per env per iteration."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig())
    """PPO settings of both learners (flags --epochs, --lr, --clip, ...)."""
    model: ModelConfig = field(default_factory=lambda: ModelConfig())
    """Actor-critic settings (flags --normalize-obs, --hidden, --loco-init-std, ...)."""
    save_interval: int = 200
    """Write a checkpoint every this many iterations (and at the end and on Ctrl-C)."""
    keep_checkpoints: int = 5
    """Keep only the newest this many checkpoints/model_<iteration>.pt of the run dir (a full checkpoint is about
    7 MB at the default sizes); latest.pt and lean.pt are always kept. 0 keeps every one."""
    log_interval: int = 1
    """Print one console line every this many iterations."""
    video_every: int = 0
    """Training videos: at the first checkpoint save at or after every this many iterations, write a short MP4 of
    the current policies (deterministic actions on one evaluation env of the training device, EE target drawn) to
    <run dir>/videos/iter_<iteration>.mp4 (duetwarp/learning/videos.py); 0 = off. Needs the viewer extra (pip install
    -e '.[viewer]'); training is the same with or without."""
    video_seconds: float = 4.0
    """Length of each training video (--video-every) in simulated time [s], at 25 frames per second."""
    video_size: str = "320x240"
    """Frame size of the training videos (--video-every), WIDTHxHEIGHT [px], both even."""
    tensorboard: bool = True
    """Write TensorBoard scalars to the run dir."""
    randomize: bool = True
    """Domain randomization (friction, added mass, motor strength, motor offset)."""
    stage2_reward_weights: list[str] = field(default_factory=list)
    """Stage-2 raw reward weights replacing the table's, as NAME=WEIGHT (e.g. arm_guidance=0, or
    orientation_heuristic=-2 for the original's shaping term: base pitch 0.4 rad nose down for EE targets more than
    0.1 m below the base, 0.3 nose up for targets more than 0.4 m above it; names: the reward table,
    duetwarp.tables.rewards.TERM_NAMES), for both policies that receive the term. The one form of reward-weight
    overrides: presets and recipes write the same entries (docs/CONVENTIONS.md)."""
    ee_tracking_w: Optional[float] = None
    """w of both EE-tracking reward rows, the weight of the normalised position error Delta(l, p, y) in their exponent
    (exp(-w Delta) ... ; dimensionless; None: the env's default, duetwarp.simulation.env_config.RewardConfig
    .ee_tracking_w, 3.0, the original's manip_weight_lpy). With --ee-rotation-k it sets how sharp the rotation row is:
    both scaled by one factor keep the balance of position and orientation and sharpen the peak."""
    ee_rotation_k: Optional[float] = None
    """k of the reward row ee_tracking_rotation, exp(-w Delta(l, p, y)) exp(-k theta) [1/rad] (None: the env's
    default, duetwarp.simulation.env_config.RewardConfig.ee_rotation_k, 0.6). Only matters where that row has a
    stage-2 weight (--stage2-reward-weights ee_tracking=0 ee_tracking_rotation=1)."""
    recipe: str = "paper"
    """Training recipe (duetwarp/recipes.py): 'paper' follows the paper's text, 'original' the released code that
    produced the paper's numbers (no L1 guidance penalty, the loco sees the EE target, orientation heuristic, reverse-
    pitch termination, the code's arm smoothness terms, v_xy weight 0.7, l up to 0.77 m, random episode phases, arm
    reset noise, the arm's EE-pose input), 'original_rotation' the original with the rotation-angle reward
    (ee_tracking_rotation) in r_chi's place, the main training line since 2026-12-25, 'original_rotation_wide' that
    with the EE target orientations drawn in the evaluation's +-pi/2 ranges (an A/B candidate). Flags given on the
    command line win over the recipe's settings."""
    recipe_without: list[str] = field(default_factory=list)
    """Switches of --recipe to leave out (names in duetwarp.recipes, e.g. loco_sees_target), for A/Bs of the recipe
    one element at a time."""
    preset: Optional[str] = None
    """Named preset of these settings (duetwarp/presets/NAME.json, e.g. shipped_roboduet, paper, original; python
    -m duetwarp.presets lists them): its settings replace the defaults, flags given on the command line win, and
    the recipe fills only what neither names (docs/CONVENTIONS.md, "Presets"). --config FILE does the same from a
    JSON file of that form. The run's config (and every checkpoint) stores the name and preset_version; a new run
    only: excludes --resume and --init-from, which keep the checkpoint's settings."""
    preset_version: Optional[int] = field(default=None, metadata={"cli": False})
    """Version of the preset the run started from (its file's preset_version), set by train.py; no flag."""
    cuda_graphs: bool = True
    """CUDA only (ignored on the CPU and, for the update, under torchrun): replay policy sampling and the whole
    PPO update (all minibatch steps, with a capturable fused Adam) as CUDA graphs instead of eager launches;
    same minibatch order and math as the eager path (--no-cuda-graphs)."""
    tf32: bool = False
    """CUDA only: allow TF32 tensor-core matmuls in the policies (faster learner, lower matmul precision)."""
    max_iterations: Optional[int] = None
    """Cap of this invocation: stop (with a checkpoint) once the run has trained this many iterations in all,
    earlier invocations included; default: the end of the schedule (stage1 + stage2). It belongs to one invocation
    only (a resume never takes it from the checkpoint) and never extends the schedule: to train longer, resume with
    a larger --stage2-iterations."""

    @property
    def two_stage(self) -> bool:
        """Whether the variant starts with stage 1."""
        return is_two_stage(self.variant)

    @property
    def cooperative(self) -> bool:
        """Whether the variant uses two cooperative policies."""
        return is_cooperative(self.variant)

    @property
    def switch_iteration(self) -> int:
        """Iteration at which stage 2 starts."""
        return self.stage1_iterations if self.two_stage else 0

    @property
    def total_iterations(self) -> int:
        """Iterations of the whole run."""
        total = self.switch_iteration + self.stage2_iterations
        return total if self.max_iterations is None else min(total, self.max_iterations)

    @classmethod
    def from_settings(cls, **settings: Any) -> "TrainConfig":
        """A TrainConfig from settings by leaf name, the way flags and presets name them: the fields of the nested
        sections given flat (``lr=1e-3``, ``arm_fk_orientation=True``) go into ``ppo`` / ``model``, the sections may
        also be given whole (``ppo=PPOConfig(...)``). ``TrainConfig(...)`` itself takes its own fields only."""
        return cls(**_route_flat_kwargs(cls, settings))

    def stage2_weight_overrides(self) -> dict[str, float]:
        """{term: stage-2 raw weight} from --stage2-reward-weights, later entries winning (ValueError with one line
        for an entry that is not NAME=WEIGHT, names no table term or gives a non-finite weight)."""
        from duetwarp.tables.rewards import parse_weight_overrides

        return parse_weight_overrides(self.stage2_reward_weights)

    def validate(self) -> None:
        """Raise ValueError with one clear line for an invalid setting."""
        check_variant(self.variant)
        from duetwarp.recipes import recipe_switches

        recipe_switches(self.recipe, self.recipe_without)
        self.stage2_weight_overrides()
        for name in ("stage1_iterations", "stage2_iterations", "blend_iterations"):
            if getattr(self, name) < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0")
        for owner, name in ((self, "steps_per_env"), (self.ppo, "epochs"), (self.ppo, "mini_batches"),
                            (self, "save_interval"), (self, "log_interval")):
            if getattr(owner, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
        if self.keep_checkpoints < 0:
            raise ValueError("--keep-checkpoints must be >= 0 (0 keeps every checkpoint)")
        if self.video_every < 0:
            raise ValueError("--video-every must be >= 0 (0 = no training videos)")
        from duetwarp.playback.video import DEFAULT_FPS, parse_size  # numpy only: no simulator

        if not (0 < self.video_seconds < math.inf and round(DEFAULT_FPS * self.video_seconds) >= 1):
            raise ValueError(f"--video-seconds must be finite and at least one frame ({1 / DEFAULT_FPS:g} s), got "
                             f"{self.video_seconds}")
        parse_size(self.video_size)
        if self.max_iterations is not None and self.max_iterations < 1:
            raise ValueError("--max-iterations must be >= 1")
        if self.switch_iteration + self.stage2_iterations < 1:
            raise ValueError("nothing to train: the schedule has 0 iterations "
                             "(--stage1-iterations / --stage2-iterations)")
        if self.num_envs is not None and self.num_envs < 1:
            raise ValueError("--num-envs must be >= 1")
        if self.num_envs is not None and self.ppo.mini_batches > self.num_envs * self.steps_per_env:
            raise ValueError("--mini-batches exceeds the number of samples per iteration")
        ppo = self.ppo
        for name, ok, rule in (("lr", 0 < ppo.lr < math.inf, "> 0 and finite"),
                               ("gamma", 0 < ppo.gamma <= 1, "in (0, 1]"), ("lam", 0 <= ppo.lam <= 1, "in [0, 1]"),
                               ("clip", 0 < ppo.clip < math.inf, "> 0 and finite"),
                               ("desired_kl", 0 < ppo.desired_kl < math.inf, "> 0 and finite"),
                               ("max_grad_norm", 0 < ppo.max_grad_norm < math.inf, "> 0 and finite"),
                               ("entropy_coef", 0 <= ppo.entropy_coef < math.inf, ">= 0 and finite"),
                               ("arm_entropy_coef", ppo.arm_entropy_coef is None
                                or 0 <= ppo.arm_entropy_coef < math.inf, ">= 0 and finite")):
            if not ok:  # NaN fails every comparison
                raise ValueError(f"--{name.replace('_', '-')} must be {rule} (got {getattr(ppo, name)})")
        if self.ee_tracking_w is not None and not 0 <= self.ee_tracking_w < math.inf:
            raise ValueError(f"--ee-tracking-w must be >= 0 and finite (got {self.ee_tracking_w})")
        if self.ee_rotation_k is not None and not 0 <= self.ee_rotation_k < math.inf:
            raise ValueError(f"--ee-rotation-k must be >= 0 and finite (got {self.ee_rotation_k})")
        for name in ("hidden", "unified_hidden"):
            sizes = list(getattr(self.model, name))
            if not sizes or any(int(h) != h or h < 1 for h in sizes):
                raise ValueError(f"--{name.replace('_', '-')} must be one or more layer sizes >= 1 (got "
                                 f"{' '.join(map(str, sizes)) or 'none'})")
        if self.resume and self.init_from:
            raise ValueError("--resume and --init-from exclude each other (exact resume vs continuation)")
        if self.resume and self.overwrite:
            raise ValueError("--overwrite starts a new run and --resume continues one: they exclude each other")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError("--max-minutes must be > 0")
        if self.init_loco_from and (self.resume or self.init_from):
            raise ValueError("--init-loco-from starts a new run; it excludes --resume and --init-from")
        if self.init_loco_from and not (self.cooperative and self.two_stage):
            raise ValueError("--init-loco-from needs the roboduet variant (cooperative and two-stage)")
        if self.model.arm_fk_orientation and not is_cooperative(self.variant):
            raise ValueError("--arm-fk-orientation applies to the cooperative variants (roboduet, cooperated)")
        if self.ppo.arm_entropy_coef is not None and not is_cooperative(self.variant):
            raise ValueError("--arm-entropy-coef applies to the cooperative variants (roboduet, cooperated); the "
                             "unified policy has one learner (--entropy-coef)")
        if self.model.loco_ee_target and not is_cooperative(self.variant):
            raise ValueError("--loco-ee-target applies to the cooperative variants (roboduet, cooperated); the unified "
                             "actor sees the arm observation, target included")
        if self.model.arm_fk_position and not self.model.arm_fk_orientation:
            raise ValueError("--arm-fk-position needs --arm-fk-orientation (its features follow the orientation's)")
        if self.model.arm_target_angles and not self.model.arm_fk_orientation:
            raise ValueError("--arm-target-angles needs --arm-fk-orientation (its features follow the orientation's)")
        if self.model.arm_orientation_error and not self.model.arm_fk_orientation:
            raise ValueError("--arm-orientation-error needs --arm-fk-orientation (it is computed from that "
                             "orientation)")


# ---------------------------------------------------------------------------------------------- nesting
def leaf_fields(cfg: Any) -> list[tuple[Any, dataclasses.Field]]:
    """(owner instance, field) of every setting of a dataclass instance, nested dataclass fields expanded in place
    (their own fields, not the nested object); leaf names are unique across the tree."""
    out: list[tuple[Any, dataclasses.Field]] = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out.extend(leaf_fields(value))
        else:
            out.append((cfg, f))
    return out


def flat_settings(stored: dict[str, Any]) -> dict[str, Any]:
    """{leaf name: value} of a saved config (dataclasses.asdict of a nested config, or a flat one of older code)."""
    out: dict[str, Any] = {}
    for key, value in stored.items():
        if isinstance(value, dict):
            out.update(flat_settings(value))
        else:
            out[key] = value
    return out


def _route_flat_kwargs(cls: type, kw: dict[str, Any]) -> dict[str, Any]:
    """Constructor kwargs of cls with settings of its nested configs given flat (lr=...) moved into them."""
    out = dict(kw)
    for f in dataclasses.fields(cls):
        sub = _NESTED.get(f.name)
        if sub is None:
            continue
        names = {g.name for g in dataclasses.fields(sub)}
        moved = {k: out.pop(k) for k in list(out) if k in names}
        if moved:
            base = out.get(f.name)
            out[f.name] = dataclasses.replace(base, **moved) if base is not None else sub(**moved)
    return out


_NESTED: dict[str, type] = {"ppo": PPOConfig, "model": ModelConfig}
"""Nested config sections of TrainConfig (field name -> dataclass)."""
