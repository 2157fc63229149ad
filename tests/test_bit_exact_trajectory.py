"""Guard of behaviour-preserving refactors: the same seed gives the same env trajectory and the same trained
policies bit for bit on Warp's CPU device, before and after a change (recorded in tests/data/bit_exact_reference.json).

The reference holds one SHA-256 per env step over the float32 bytes of everything the learner sees (loco, arm and
privileged observations, both rewards, dones, time-outs, raw reward-term values) plus the internal base/EE state,
and one hash of the final policy parameters of a short two-stage training run, with a few raw values for
debugging. Re-record it only for an intended change of behaviour, and say so in the commit:

    DUETWARP_RECORD_BIT_EXACT=1 python -m pytest -q tests/test_bit_exact_trajectory.py

Bit-exactness holds on one machine and one set of library versions (LLVM / oneDNN pick code per CPU); where the
recorded fingerprint differs from this machine's, the test compares the raw values approximately instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from duetwarp.config import TrainConfig
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.learning.runner import Runner

REF_PATH = Path(__file__).parent / "data" / "bit_exact_reference.json"
RECORD = os.environ.get("DUETWARP_RECORD_BIT_EXACT") == "1"
N_ENVS, RANDOM_STEPS, STAGE1_STEPS = 8, 60, 10


def _fingerprint() -> dict:
    """Library versions and CPU model: bit-exact comparison only makes sense where these match."""
    import mujoco_warp
    import newton

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"torch": torch.__version__, "warp": wp.config.version, "newton": newton.__version__,
            "mujoco_warp": getattr(mujoco_warp, "__version__", "?"), "numpy": np.__version__,
            "machine": platform.machine(), "cpu": cpu}


def _bytes(*arrays) -> bytes:
    """Concatenated float32 bytes of Warp arrays."""
    return b"".join(np.ascontiguousarray(a.numpy(), dtype=np.float32).tobytes() for a in arrays)


def _env_arrays(env: DuetEnv) -> tuple:
    """The buffers hashed per step: learner-visible outputs, then internal state."""
    return (env.loco_obs, env.arm_obs, env.priv_obs, env.rew_loco, env.rew_arm, env.dones, env.time_outs,
            env.term_values, env.base_state, env.ee_state)


def env_trajectory() -> dict:
    """Stage-2 go1_arx5 env (8 envs, seed 5) under fixed random actions (falls, 1 s time-outs, random pushes),
    with a forced reset, a set push, frozen commands, then 10 stage-1 steps; per-step hashes and a few raw values."""
    cfg = EnvConfig().replace(seed=5, terminal_height=0.23, episode_length_s=0.8, push_interval_s=0.3)
    env = DuetEnv("go1_arx5", N_ENVS, device="cpu", stage=2, cfg=cfg)
    v = env.torch()
    g = torch.Generator().manual_seed(9)
    hashes, total = [], hashlib.sha256()
    dones = time_outs = 0
    for t in range(RANDOM_STEPS + STAGE1_STEPS):
        if t == 20:
            env.request_reset(np.arange(N_ENVS) < 2)
        if t == 30:
            force = np.zeros((N_ENVS, 3), np.float32)
            force[2:4] = (15.0, -10.0, 0.0)
            env.set_push(force, 0.1)
        if t == 45:
            lin = np.linspace(-1.0, 1.0, N_ENVS, dtype=np.float32)
            env.set_commands(np.stack([lin, 0.5 * lin, -lin], 1),
                             np.stack([0.5 + 0.1 * lin, 0.3 * lin, lin, 0.2 * lin, -0.3 * lin, 0.4 * lin], 1))
        if t == RANDOM_STEPS:
            env.set_commands(freeze=False)
            env.set_stage(1)
        v.leg_actions.copy_(torch.randn(N_ENVS, 12, generator=g))
        v.arm_actions.copy_(torch.randn(N_ENVS, 8, generator=g))
        env.step()
        dones += int(v.dones.sum())
        time_outs += int(v.time_outs.sum())
        b = _bytes(*_env_arrays(env))
        hashes.append(hashlib.sha256(b).hexdigest()[:16])
        total.update(b)
    return {
        "state_shapes": {k: list(a.shape) for k, a in env.get_state().items()},
        "step_hashes": hashes,
        "sha256": total.hexdigest(),
        "episodes_finished": int(env.finished_count.numpy()[0]),
        "dones": dones,
        "time_outs": time_outs,
        "raw_last": {"loco_obs_0": env.loco_obs.numpy()[0].tolist(), "arm_obs_0": env.arm_obs.numpy()[0].tolist(),
                     "priv_obs_0": env.priv_obs.numpy()[0].tolist(), "rew_loco": env.rew_loco.numpy().tolist(),
                     "rew_arm": env.rew_arm.numpy().tolist(), "term_values_0": env.term_values.numpy()[0].tolist()},
    }


def runner_run(tmp_path: Path) -> dict:
    """2 stage-1 + 2 stage-2 iterations of the roboduet variant with 16 envs (12 steps, 2 epochs x 2 minibatches,
    to keep CI fast); hash of the final policies."""
    cfg = TrainConfig.from_settings(num_envs=16, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False,
                      save_interval=10**6, seed=0, stage1_iterations=2, stage2_iterations=2, steps_per_env=12,
                      epochs=2, mini_batches=2)
    r = Runner(cfg, quiet=True)
    stats = [r.iterate() for _ in range(4)]
    h = hashlib.sha256()
    names = []
    for policy in ("loco", "arm"):
        for name, p in getattr(r.alg, policy).actor_critic.state_dict().items():
            h.update(p.detach().cpu().contiguous().numpy().tobytes())
            names.append(f"{policy}.{name}")
    w0, arm_w0 = (next(p for k, p in getattr(r.alg, policy).actor_critic.state_dict().items()
                       if k.endswith("weight")).flatten()[:6].tolist() for policy in ("loco", "arm"))
    return {"sha256": h.hexdigest(), "tensors": len(names), "loco_first_weights": w0, "arm_first_weights": arm_w0,
            "loco_reward": [s["loco_reward"] for s in stats], "stage": [s["stage"] for s in stats]}


def _reference() -> dict:
    """The recorded reference (fails with the record command when missing)."""
    if not REF_PATH.is_file():
        pytest.fail(f"{REF_PATH} missing: record it with DUETWARP_RECORD_BIT_EXACT=1")
    return json.loads(REF_PATH.read_text())


def _record(key: str, value: dict) -> None:
    """Write one section of the reference (record mode)."""
    data = json.loads(REF_PATH.read_text()) if REF_PATH.is_file() else {}
    data[key] = value
    data["fingerprint"] = _fingerprint()
    REF_PATH.write_text(json.dumps(data, indent=1) + "\n")


def _same_machine(ref: dict) -> bool:
    """Whether the reference was recorded with this machine's libraries and CPU."""
    return ref.get("fingerprint") == _fingerprint()


def test_env_trajectory_is_bit_exact() -> None:
    """Every step of the seeded env trajectory hashes as recorded (approximately equal elsewhere)."""
    got = env_trajectory()
    if RECORD:
        _record("env", got)
        return
    ref = _reference()["env"]
    if _same_machine(_reference()):
        bad = [t for t, (a, b) in enumerate(zip(got["step_hashes"], ref["step_hashes"])) if a != b]
        assert not bad, f"trajectory differs from step {bad[0]} on (of {len(ref['step_hashes'])}); raw last " \
                        f"loco obs {got['raw_last']['loco_obs_0'][:8]} vs {ref['raw_last']['loco_obs_0'][:8]}"
        assert got["sha256"] == ref["sha256"]
    # checkpoints written before still resume: set_state needs every array the env has now in the saved state
    new = sorted(set(got["state_shapes"]) - set(ref["state_shapes"]))
    assert not new, f"env state arrays {new} are not in checkpoints written before (resume would fail)"
    assert all(ref["state_shapes"][k] == s for k, s in got["state_shapes"].items())
    for k, v in ref["raw_last"].items():
        np.testing.assert_allclose(got["raw_last"][k], v, rtol=1e-3, atol=1e-4, err_msg=k)
    for k in ("episodes_finished", "dones", "time_outs"):
        assert got[k] == ref[k], k


def test_short_training_run_is_bit_exact(tmp_path: Path) -> None:
    """The final policy parameters of a seeded 2 + 2 iteration run hash as recorded (approximately elsewhere)."""
    got = runner_run(tmp_path)
    if RECORD:
        _record("runner", got)
        return
    ref = _reference()["runner"]
    assert got["stage"] == ref["stage"] and got["tensors"] == ref["tensors"]
    if _same_machine(_reference()):
        assert got["sha256"] == ref["sha256"], (got["loco_first_weights"], ref["loco_first_weights"])
    np.testing.assert_allclose(got["loco_first_weights"], ref["loco_first_weights"], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(got["arm_first_weights"], ref["arm_first_weights"], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(got["loco_reward"], ref["loco_reward"], rtol=1e-3, atol=1e-6)
