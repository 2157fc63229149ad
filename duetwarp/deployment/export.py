"""Export a trained checkpoint as a deployable module: both policies + action/guidance wiring.

``python -m duetwarp.deployment.export CHECKPOINT [--out DIR]`` writes, into DIR (default: ``<checkpoint>_export``):

* ``policy.ts`` - TorchScript of :class:`DeployPolicy` (``torch.jit.script``),
* ``policy.onnx`` - ONNX (opset 17, dynamic batch) of the same module,
* ``policy.json`` - sidecar: robot, variant, joints (names, order, defaults, PD gains, effort and position
  limits), action scales and clips, guidance wiring, observation layouts with units, policy dt,
  checkpoint SHA-256 and the SHA-256 of the two model files.

:class:`DeployPolicy` maps raw observations ``loco_obs [B, 47]`` and ``arm_obs [B, 31]`` (layouts in
:mod:`duetwarp.tables.obs_layout`) to ``(leg_q_target [B, 12] rad, arm_q_target [B, 6] rad,
guidance [B, 2] rad (pitch, roll command), leg_actions [B, 12], arm_actions [B, 8])`` exactly as
``kernels/env_actions.py::apply_actions_kernel`` does in stage 2 with zero motor offset.

Guidance timing (the env's semantic, kept by every deployment): at policy step t both policies act on the
observations of step t; the arm's guidance output of step t becomes the loco policy's pitch/roll command,
i.e. entries 29 (pitch) and 30 (roll) of ``loco_obs`` at step t + 1. The loco observation at step t
therefore carries the guidance produced by the arm at step t - 1 (0 at the first step after a reset).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from duetwarp.config import COOPERATIVE_VARIANTS, is_cooperative
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.tables.obs_layout import (ARM_OBS_DIM, ARM_OBS_LAYOUT, LOCO_OBS_DIM, LOCO_OBS_LAYOUT, layout_as_dict,
                                        layout_size)
from duetwarp.ppo.models import ActorCritic, UnifiedActorCritic
from duetwarp.tables.robot_spec import RobotSpec, get_robot
from duetwarp.learning.policy_io import (LOCO_TARGET_START, LOCO_TARGET_STOP, CheckpointError, load_policies,
                                         loco_sees_target, model_config_from_checkpoint)
from duetwarp.checkpoint import (env_config_from_checkpoint, env_config_source, env_config_to_dict, file_sha256,
                                 load_checkpoint)

INPUT_NAMES: tuple[str, ...] = ("loco_obs", "arm_obs")
"""Names of the exported module's inputs (ONNX input names, sidecar keys)."""

OUTPUT_NAMES: tuple[str, ...] = ("leg_q_target", "arm_q_target", "guidance", "leg_actions", "arm_actions")
"""Names of the exported module's outputs, in return order."""

POLICY_DT: float = EnvConfig().policy_dt
"""Policy period [s] (EnvConfig.policy_dt: SimConfig dt 0.005 s x decimation 4)."""

GUIDANCE_NOTE: str = (
    "At policy step t both policies act on the step-t observations. The arm's guidance output "
    "(pitch, roll) of step t is the loco policy's pitch/roll command of step t+1: write guidance[:, 0] "
    "into loco_obs[:, 29] and guidance[:, 1] into loco_obs[:, 30] of the NEXT observation (the loco "
    "observation at step t carries the guidance set by the arm at step t-1; 0 after a reset). "
    "Unified variants have no guidance head: their guidance output is always 0, which is what the env "
    "writes into the pitch/roll command in stage 2."
)
"""Sidecar text describing the one-step delay of the guidance wiring."""


class ExportError(RuntimeError):
    """The checkpoint cannot be exported (one-line message)."""


# ----------------------------------------------------------------------------------------------
# deploy-time modules (scriptable, traceable)
# ----------------------------------------------------------------------------------------------
class _NormalizedActor(nn.Module):
    """Base of the exported actors: frozen observation normalization shared by both."""

    def _normalized(self, x: torch.Tensor) -> torch.Tensor:
        """Frozen running-mean/std normalization of raw observations (identity when the model had none)."""
        if self.normalize:
            return ((x - self.obs_mean) / (self.obs_std + self.obs_eps)).clamp(-self.obs_norm_clip, self.obs_norm_clip)
        return x


class MeanActor(_NormalizedActor):
    """Deterministic actor of one ActorCritic: fixed observation normalization, MLP, tanh on the last k outputs."""

    def __init__(self, model: ActorCritic) -> None:
        """Copy the actor MLP and freeze the normalizer statistics of a trained ActorCritic."""
        super().__init__()
        self.mlp = copy.deepcopy(model.actor).float().eval()
        self.num_actions = int(model.num_actions)
        self.tanh_last = int(model.tanh_last)
        self.normalize = bool(model.normalize_obs)
        feats = getattr(model, "actor_features", None)
        self.has_features = feats is not None
        self.features = copy.deepcopy(feats).float().eval() if feats is not None else nn.Identity()
        _register_normalizer(self, model)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean [B, A] (unitless raw actions) from raw observations [B, D] (plus the model's actor
        features of the raw observations, e.g. the arm's forward-kinematics EE orientation)."""
        x = self._normalized(obs)
        if self.has_features:
            x = torch.cat([x, self.features(obs)], dim=1)
        y = self.mlp(x)
        if self.tanh_last > 0:
            k = self.num_actions - self.tanh_last
            y = torch.cat([y[:, :k], torch.tanh(y[:, k:])], dim=1)
        return y


class UnifiedMeanActor(_NormalizedActor):
    """Deterministic actor of a UnifiedActorCritic: normalization, shared trunk, leg head and arm head."""

    def __init__(self, model: UnifiedActorCritic) -> None:
        """Copy trunk and heads and freeze the normalizer statistics of a trained UnifiedActorCritic."""
        super().__init__()
        self.trunk = copy.deepcopy(model.actor_trunk).float().eval()
        self.leg_head = copy.deepcopy(model.leg_head).float().eval()
        self.arm_head = copy.deepcopy(model.arm_head).float().eval()
        self.normalize = bool(model.normalize_obs)
        _register_normalizer(self, model)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean [B, 12 + 6] from the concatenated raw observation [loco | arm] [B, 78]."""
        f = self.trunk(self._normalized(obs))
        return torch.cat([self.leg_head(f), self.arm_head(f)], dim=1)


def _register_normalizer(mod: nn.Module, model: nn.Module) -> None:
    """Register float32 mean/std buffers and eps/clip of model's actor normalizer (identity values if none)."""
    n = int(model.num_actor_obs)
    if model.normalize_obs:
        norm = model.actor_obs_normalizer
        mean = norm.mean.detach().to(torch.float32).clone()
        std = norm.var.detach().sqrt().to(torch.float32).clone()  # same op order as EmpiricalNormalizer.forward
        eps, clip = float(norm.eps), float(norm.clip)
    else:
        mean, std, eps, clip = torch.zeros(n), torch.ones(n), 0.0, 1.0e9
    mod.register_buffer("obs_mean", mean)
    mod.register_buffer("obs_std", std)
    mod.obs_eps = eps
    mod.obs_norm_clip = clip


class CooperativeActors(nn.Module):
    """RoboDuet's two policies: loco on loco_obs (12 actions), arm on arm_obs (6 joints + 2 tanh guidance)."""

    def __init__(self, loco: ActorCritic, arm: ActorCritic) -> None:
        """Wrap the deterministic actors of both trained policies (a loco actor trained with the EE target reads it
        from arm_obs, duetwarp.tables.obs_layout.LOCO_TARGET_BLOCKS)."""
        super().__init__()
        self.loco = MeanActor(loco)
        self.arm = MeanActor(arm)
        self.loco_target = bool(loco_sees_target(loco))
        self.target_start, self.target_stop = int(LOCO_TARGET_START), int(LOCO_TARGET_STOP)

    def forward(self, loco_obs: torch.Tensor, arm_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(leg_actions [B, 12], arm_actions [B, 8]) raw actions."""
        if self.loco_target:
            loco_obs = torch.cat([loco_obs, arm_obs[:, self.target_start:self.target_stop]], dim=1)
        return self.loco(loco_obs), self.arm(arm_obs)


class UnifiedActors(nn.Module):
    """Unified baseline: one actor on [loco_obs | arm_obs]; the 2 guidance slots of arm_actions are 0."""

    def __init__(self, model: UnifiedActorCritic) -> None:
        """Wrap the deterministic two-head actor."""
        super().__init__()
        self.actor = UnifiedMeanActor(model)

    def forward(self, loco_obs: torch.Tensor, arm_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(leg_actions [B, 12], arm_actions [B, 8] with [:, 6:] = 0) raw actions."""
        a = self.actor(torch.cat([loco_obs, arm_obs], dim=1))
        leg = a[:, :12]
        arm = torch.cat([a[:, 12:18], torch.zeros_like(a[:, :2])], dim=1)
        return leg, arm


class DeployPolicy(nn.Module):
    """Raw observations -> joint position targets [rad], guidance commands [rad] and raw actions.

    Inputs: ``loco_obs [B, 47]``, ``arm_obs [B, 31]`` (duetwarp.tables.obs_layout; clipped to +-obs_clip as the env
    does). Outputs, as ``apply_actions_kernel`` in stage 2 with zero motor offset:
    ``leg_q_target = clip(default_leg + leg_scale * clip(a_leg, +-c), q_lower, q_upper)`` (hip scale 0.125,
    thigh/calf 0.25), ``arm_q_target = clip(default_arm + 0.25 * clip(a_arm[:6], +-c), arm limits)``,
    ``guidance = (clip(0.4 a_arm[6], -0.3, 0.4), clip(0.4 a_arm[7], -0.4, 0.4))`` (pitch, roll command for the
    NEXT loco observation), then the raw ``leg_actions [B, 12]`` and ``arm_actions [B, 8]`` (clipped to +-c where
    the env config's ``actions.store_clipped_actions`` is set: the actions the next observation carries).
    """

    def __init__(self, actors: nn.Module, spec: RobotSpec, env_cfg: EnvConfig | None = None) -> None:
        """Store the actors and the action constants of spec/env_cfg as float32 buffers."""
        super().__init__()
        cfg = env_cfg or EnvConfig()
        self.actors = actors
        leg_scale = torch.full((12,), float(cfg.actions.leg_action_scale))
        leg_scale[0::3] *= float(cfg.actions.hip_scale_reduction)
        f32 = lambda v: torch.tensor(list(v), dtype=torch.float32)  # noqa: E731
        self.register_buffer("default_leg_q", f32(spec.default_leg_q))
        self.register_buffer("default_arm_q", f32(spec.default_arm_q))
        self.register_buffer("leg_scale", leg_scale)
        self.register_buffer("leg_q_lower", f32(spec.leg_q_lower))
        self.register_buffer("leg_q_upper", f32(spec.leg_q_upper))
        self.register_buffer("arm_q_lower", f32(spec.arm_q_lower))
        self.register_buffer("arm_q_upper", f32(spec.arm_q_upper))
        self.register_buffer("guidance_lower",
                             f32((cfg.actions.guidance_pitch_clip[0], cfg.actions.guidance_roll_clip[0])))
        self.register_buffer("guidance_upper",
                             f32((cfg.actions.guidance_pitch_clip[1], cfg.actions.guidance_roll_clip[1])))
        self.arm_scale = float(cfg.actions.arm_action_scale)
        self.clip_actions = float(cfg.actions.clip_actions)
        self.guidance_scale = float(cfg.actions.guidance_scale)
        self.obs_clip = float(cfg.obs_clip)
        self.store_clipped = bool(cfg.actions.store_clipped_actions)

    def forward(self, loco_obs: torch.Tensor, arm_obs: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(leg_q_target [B,12] rad, arm_q_target [B,6] rad, guidance [B,2] rad, leg_actions [B,12], arm_actions [B,8])
        (raw actions unitless)."""
        lo = loco_obs.clamp(-self.obs_clip, self.obs_clip)
        ao = arm_obs.clamp(-self.obs_clip, self.obs_clip)
        leg_a, arm_a = self.actors(lo, ao)
        c = self.clip_actions
        leg_t = self.default_leg_q + self.leg_scale * leg_a.clamp(-c, c)
        leg_t = torch.maximum(torch.minimum(leg_t, self.leg_q_upper), self.leg_q_lower)
        arm_t = self.default_arm_q + self.arm_scale * arm_a[:, :6].clamp(-c, c)
        arm_t = torch.maximum(torch.minimum(arm_t, self.arm_q_upper), self.arm_q_lower)
        if self.store_clipped:  # the actions the next observation carries (EnvConfig.actions.store_clipped_actions)
            leg_a, arm_a = leg_a.clamp(-c, c), arm_a.clamp(-c, c)
        g = self.guidance_scale * arm_a[:, 6:8]
        g = torch.maximum(torch.minimum(g, self.guidance_upper), self.guidance_lower)
        return leg_t, arm_t, g, leg_a, arm_a


# ----------------------------------------------------------------------------------------------
# checkpoint -> module
# ----------------------------------------------------------------------------------------------
def policies_from_checkpoint(ck: dict[str, Any]) -> Any:
    """Rebuild the learner of a loaded checkpoint (CPU, eval mode): policy_io.load_policies on the CPU."""
    return load_policies(ck, "cpu")


def deploy_policy_from_checkpoint(ck: dict[str, Any], env_cfg: EnvConfig | None = None) -> DeployPolicy:
    """DeployPolicy (float32, CPU, eval) of a loaded checkpoint dict; its action constants from env_cfg, else from
    the env config the checkpoint trained with (checkpoint.env_config_from_checkpoint)."""
    if env_cfg is None:
        env_cfg = env_config_from_checkpoint(ck)
    alg = policies_from_checkpoint(ck)
    spec = get_robot(str(ck["robot"]))
    if is_cooperative(ck["variant"]):
        actors: nn.Module = CooperativeActors(alg.loco.actor_critic, alg.arm.actor_critic)
    else:
        actors = UnifiedActors(alg.actor_critic)
    return DeployPolicy(actors, spec, env_cfg).eval()


def load_deploy_policy(path: str | Path, env_cfg: EnvConfig | None = None) -> tuple[DeployPolicy, dict[str, Any]]:
    """(DeployPolicy, checkpoint dict) from a checkpoint file; CheckpointError with one line if unusable."""
    ck = load_checkpoint(path)
    return deploy_policy_from_checkpoint(ck, env_cfg), ck


# ----------------------------------------------------------------------------------------------
# sidecar + files
# ----------------------------------------------------------------------------------------------
def sidecar(ck: dict[str, Any], spec: RobotSpec, checkpoint_sha256: str, env_cfg: EnvConfig | None = None, *,
            env_defaults: bool = False) -> dict[str, Any]:
    """JSON-ready description of the exported module (joints, gains, limits, scales, layouts, wiring); the env
    settings from env_cfg, else from the env config the checkpoint trained with (env_defaults: today's defaults)."""
    source = "given" if env_cfg is not None else env_config_source(ck, env_defaults)
    cfg = env_cfg if env_cfg is not None else env_config_from_checkpoint(ck, env_defaults=env_defaults, quiet=True)
    leg_scale = [cfg.actions.leg_action_scale * (cfg.actions.hip_scale_reduction if j % 3 == 0 else 1.0)
                 for j in range(12)]
    cooperative = is_cooperative(ck["variant"])
    kept = "clipped to +-clip_actions" if cfg.actions.store_clipped_actions else "raw"
    return {
        "format": "duetwarp-deploy-1",
        "robot": spec.name,
        "variant": ck["variant"],
        "model": dataclasses.asdict(model_config_from_checkpoint(ck)),
        "cooperative": cooperative,
        "iteration": int(ck.get("iteration", -1)),
        "stage": int(ck.get("stage", -1)),
        "checkpoint_sha256": checkpoint_sha256,
        "policy_dt_s": cfg.policy_dt,
        "sim": {"dt_s": cfg.sim.dt, "decimation": cfg.sim.decimation, "integrator": "implicitfast",
                "cone": cfg.sim.cone, "friction": cfg.sim.ground_friction},
        "inputs": {
            "loco_obs": {"shape": ["batch", layout_size(LOCO_OBS_LAYOUT)], "layout": layout_as_dict(LOCO_OBS_LAYOUT)},
            "arm_obs": {"shape": ["batch", layout_size(ARM_OBS_LAYOUT)], "layout": layout_as_dict(ARM_OBS_LAYOUT)},
            "obs_clip": cfg.obs_clip,
            "loco_reads_ee_target_from_arm_obs": (
                [LOCO_TARGET_START, LOCO_TARGET_STOP] if model_config_from_checkpoint(ck).loco_ee_target else None),
            "notes": ("raw observations as DuetEnv builds them (no normalization needed: the module applies "
                      "the checkpoint's own normalizer, if any, and clips to +-obs_clip). Gait clock: 3 Hz, "
                      "theta = [0.5, 0, 0], phases FR, FL, RR, RL = [t, t+0.5, t+0.5, t], clock = sin(2 pi phase), "
                      "all 1 when |(vx, vy, wz) command| < 0.1; t advances by 0.06 per policy step from 0 at "
                      "reset. EE frame: yaw-only base frame, origin at the base xy and "
                      f"{cfg.commands.ee_frame_height} m above the ground; EE point = {spec.ee_body} origin + "
                      f"{list(spec.ee_offset)} m in the {spec.ee_body} frame."),
        },
        "outputs": {
            "leg_q_target": {"shape": ["batch", 12], "unit": "rad", "joints": list(spec.leg_joint_names)},
            "arm_q_target": {"shape": ["batch", 6], "unit": "rad", "joints": list(spec.arm_joint_names)},
            "guidance": {"shape": ["batch", 2], "unit": "rad", "entries": ["pitch_command", "roll_command"],
                         "into_next_loco_obs_index": [29, 30]},
            "leg_actions": {"shape": ["batch", 12], "unit": "-",
                            "notes": f"{kept}; next loco_obs[35:47]"},
            "arm_actions": {"shape": ["batch", 8], "unit": "-",
                            "notes": f"{kept} 6 joint + 2 guidance (0 for unified); next arm_obs[23:31]"},
        },
        "guidance_wiring": GUIDANCE_NOTE,
        "actions": {
            "leg_target": "clip(default_leg_q + leg_scale * clip(a, -clip_actions, clip_actions), leg_q_lower, "
                          "leg_q_upper); motor offset 0",
            "arm_target": "clip(default_arm_q + arm_scale * clip(a[:6], -clip_actions, clip_actions), arm_q_lower, "
                          "arm_q_upper)",
            "guidance": "(clip(guidance_scale * a[6], pitch_clip), clip(guidance_scale * a[7], roll_clip))",
            "leg_scale": leg_scale,
            "arm_scale": cfg.actions.arm_action_scale,
            "clip_actions": cfg.actions.clip_actions,
            "store_clipped_actions": cfg.actions.store_clipped_actions,
            "guidance_scale": cfg.actions.guidance_scale,
            "guidance_pitch_clip": list(cfg.actions.guidance_pitch_clip),
            "guidance_roll_clip": list(cfg.actions.guidance_roll_clip),
            "gripper_target": list(spec.default_gripper_q),
        },
        "joints": {
            "order": list(spec.joint_names),
            "leg": list(spec.leg_joint_names),
            "arm": list(spec.arm_joint_names),
            "gripper": list(spec.gripper_joint_names),
            "default_q": list(spec.default_joint_q),
            "kp": list(spec.joint_kp),
            "kd": list(spec.joint_kd),
            "effort_limit": list(spec.joint_effort_limit),
            "q_lower": list(spec.joint_q_lower),
            "q_upper": list(spec.joint_q_upper),
            "armature": list(spec.joint_armature),
            "units": "rad, N*m, N*m/rad, N*m*s/rad (fingers: m, N, N/m, N*s/m)",
            "pd_law": "tau = kp * (q_target - q) - kd * qd, clipped to +-effort_limit",
        },
        "ee": {"body": spec.ee_body, "offset_m": list(spec.ee_offset), "frame_height_m": cfg.commands.ee_frame_height},
        "env_config_source": source,
        "env_config": env_config_to_dict(cfg),
    }


def export(checkpoint: str | Path, out_dir: str | Path | None = None, *, verify: bool = True,
           env_cfg: EnvConfig | None = None, env_defaults: bool = False) -> dict[str, Path]:
    """Write policy.ts, policy.onnx and policy.json for a checkpoint; returns {'torchscript','onnx','sidecar'} paths.
    The action constants come from env_cfg, else the checkpoint's trained env config (env_defaults: this version's
    EnvConfig defaults and the run's recipe)."""
    checkpoint = Path(checkpoint)
    require_onnx()
    ck = load_checkpoint(checkpoint)
    policy = deploy_policy_from_checkpoint(
        ck, env_cfg if env_cfg is not None else env_config_from_checkpoint(ck, source=checkpoint,
                                                                          env_defaults=env_defaults))
    spec = get_robot(str(ck["robot"]))
    out = Path(out_dir) if out_dir is not None else checkpoint.with_name(checkpoint.stem + "_export")
    out.mkdir(parents=True, exist_ok=True)
    paths = {"torchscript": out / "policy.ts", "onnx": out / "policy.onnx", "sidecar": out / "policy.json"}
    example = (torch.zeros(2, LOCO_OBS_DIM), torch.zeros(2, ARM_OBS_DIM))
    axes = {n: {0: "batch"} for n in INPUT_NAMES + OUTPUT_NAMES}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit and the TorchScript-based ONNX exporter
        torch.jit.script(policy).save(str(paths["torchscript"]))
        torch.onnx.export(policy, example, str(paths["onnx"]), dynamo=False, opset_version=17,
                          input_names=list(INPUT_NAMES), output_names=list(OUTPUT_NAMES), dynamic_axes=axes)
    meta = sidecar(ck, spec, file_sha256(checkpoint), env_cfg, env_defaults=env_defaults)
    meta["files"] = {k: {"name": p.name, "sha256": file_sha256(p)} for k, p in paths.items() if k != "sidecar"}
    if verify:
        meta["verification"] = verify_export(policy, paths["torchscript"], paths["onnx"])
    from duetwarp.evaluation.report import write_text_atomic

    write_text_atomic(paths["sidecar"], json.dumps(meta, indent=1))  # a reader never sees half a sidecar
    return paths


def run_exported(path: Path, loco_obs: torch.Tensor, arm_obs: torch.Tensor) -> dict[str, list[torch.Tensor]]:
    """Outputs of an exported file (.ts via torch.jit.load, .onnx via onnxruntime) as {'torchscript'|'onnx': [...]}."""
    if path.suffix == ".onnx":
        import onnxruntime as ort

        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        res = sess.run(list(OUTPUT_NAMES), {"loco_obs": loco_obs.numpy(), "arm_obs": arm_obs.numpy()})
        return {"onnx": [torch.from_numpy(r) for r in res]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        mod = torch.jit.load(str(path))
    with torch.no_grad():
        return {"torchscript": list(mod(loco_obs, arm_obs))}


def verify_export(policy: DeployPolicy, ts_path: Path, onnx_path: Path, batch: int = 64, seed: int = 0
                  ) -> dict[str, float]:
    """Max |difference| of every output between the torch module and each exported file on random observations."""
    g = torch.Generator().manual_seed(seed)
    lo = torch.randn(batch, LOCO_OBS_DIM, generator=g)
    ao = torch.randn(batch, ARM_OBS_DIM, generator=g)
    with torch.no_grad():
        ref = policy(lo, ao)
    out: dict[str, float] = {"batch": float(batch)}
    for path in (ts_path, onnx_path):
        try:
            res = run_exported(path, lo, ao)
        except ImportError:  # onnxruntime is an optional dependency ([export] extra)
            continue
        for name, vals in res.items():
            out[f"max_abs_diff_{name}"] = max(float((a - b).abs().max()) for a, b in zip(ref, vals))
    return out


def require_onnx() -> None:
    """ExportError naming the [export] extra unless the onnx package (needed by torch.onnx.export) imports."""
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise ExportError("ONNX export needs the 'onnx' package: install the [export] extra "
                          "(pip install -e '.[export]', or pip install onnx onnxruntime)") from None


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: export CHECKPOINT into --out; one-line error and exit code 2 on bad input (checkpoint,
    output folder, a non-empty one without --overwrite, missing [export] extra), all checked before the export
    starts."""
    from duetwarp.cli import CliError, Parser, add_verbose, check_output_dir, configure_output, print_error

    ap = Parser(prog="python -m duetwarp.deployment.export", description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="duetwarp checkpoint (.pt)")
    ap.add_argument("--out", default=None, help="output folder (default: <checkpoint>_export next to it)")
    ap.add_argument("--no-verify", action="store_true", help="skip the TorchScript/ONNX output comparison")
    ap.add_argument("--overwrite", action="store_true",
                    help="write into a non-empty --out folder, replacing its policy.ts, policy.onnx and policy.json "
                         "(refused without it, so an earlier export is never replaced silently)")
    ap.add_argument("--env-defaults", action="store_true",
                    help="take the action scales and clips from this version's EnvConfig defaults, not from the env "
                         "config stored in the checkpoint")
    add_verbose(ap)
    args = ap.parse_args(argv)
    configure_output(args.verbose)
    try:
        ck = Path(args.checkpoint)
        if not ck.is_file():
            raise CheckpointError(f"checkpoint not found: {ck}")
        check_output_dir(args.out if args.out is not None else ck.with_name(ck.stem + "_export"), "--out",
                         overwrite=args.overwrite)
        require_onnx()
        paths = export(args.checkpoint, args.out, verify=not args.no_verify, env_defaults=args.env_defaults)
    except (CheckpointError, ExportError, CliError, ValueError) as exc:
        return print_error(exc)
    meta = json.loads(paths["sidecar"].read_text())
    for k, p in paths.items():
        print(f"{k:12s} {p}")
    if "verification" in meta:
        print("verification " + ", ".join(f"{k}={v:.3g}" for k, v in meta["verification"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["DeployPolicy", "CooperativeActors", "UnifiedActors", "MeanActor", "UnifiedMeanActor", "ExportError",
           "deploy_policy_from_checkpoint", "load_deploy_policy", "policies_from_checkpoint", "sidecar", "export",
           "verify_export", "run_exported", "require_onnx", "main", "INPUT_NAMES", "OUTPUT_NAMES", "POLICY_DT",
           "GUIDANCE_NOTE", "COOPERATIVE_VARIANTS"]
