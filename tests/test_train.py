"""Trainer on the CPU: learning happens, the stage switch works, variants run, resume is exact, gloo DDP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import run_main, script
from duetwarp.config import TrainConfig
from duetwarp.simulation.env import DuetEnv
from duetwarp.ppo.distributed import free_port
from duetwarp.simulation.env_config import CommandRanges, EnvConfig
from duetwarp.tables.rewards import stage_weights
from duetwarp.learning.runner import CheckpointError, Runner, load_checkpoint

REPO = Path(__file__).resolve().parents[1]
EASY = EnvConfig().replace(zero_command_share=0.1,
                 ranges=CommandRanges(vx=(-0.5, 0.5), vy=(-0.2, 0.2), wz=(-0.5, 0.5), pitch=(-0.1, 0.1),
                                      roll=(-0.1, 0.1)))


def _cfg(tmp_path: Path, **kw) -> TrainConfig:
    """Small CPU config (no TensorBoard, no periodic checkpoints)."""
    base = dict(num_envs=32, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False, save_interval=10**6,
                seed=0, randomize=False)
    base.update(kw)
    return TrainConfig.from_settings(**base)


def test_stage1_learning_increases_reward(tmp_path: Path) -> None:
    """64 envs, 30 stage-1 iterations: mean loco reward and v_xy tracking rise measurably."""
    r = Runner(_cfg(tmp_path, num_envs=64, stage1_iterations=30, stage2_iterations=0), env_cfg=EASY, quiet=True)
    rew, track = [], []
    for _ in range(30):
        s = r.iterate()
        rew.append(s["loco_reward"])
        track.append(s["term/tracking_lin_vel"])
    first_r, last_r = np.mean(rew[:5]), np.mean(rew[-5:])
    first_t, last_t = np.mean(track[:5]), np.mean(track[-5:])
    assert last_r > 1.15 * first_r, (rew[:5], rew[-5:])
    assert last_t > first_t + 0.03, (track[:5], track[-5:])


def test_two_stage_run_crosses_the_switch(tmp_path: Path) -> None:
    """At the switch the weights change, the arm starts moving and both policies update."""
    r = Runner(_cfg(tmp_path, stage1_iterations=2, stage2_iterations=2), quiet=True)
    arm_params0 = [p.detach().clone() for p in r.alg.arm.actor_critic.parameters()]
    loco_params0 = [p.detach().clone() for p in r.alg.loco.actor_critic.parameters()]
    for _ in range(2):
        s = r.iterate()
        assert s["stage"] == 1
    np.testing.assert_array_equal(r.env.weights.numpy(), stage_weights(1))
    arm_dev_stage1 = float(r.views.arm_obs[:, :6].abs().max())
    assert all(torch.equal(a, b) for a, b in zip(arm_params0, r.alg.arm.actor_critic.parameters()))
    s = r.iterate()
    assert s["stage"] == 2 and "arm/surrogate" in s and "loco/surrogate" in s
    np.testing.assert_array_equal(r.env.weights.numpy(), stage_weights(2))
    r.iterate()
    arm_dev_stage2 = float(r.views.arm_obs[:, :6].abs().max())
    assert arm_dev_stage1 < 0.1 < arm_dev_stage2, (arm_dev_stage1, arm_dev_stage2)
    assert any(not torch.equal(a, b) for a, b in zip(arm_params0, r.alg.arm.actor_critic.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(loco_params0, r.alg.loco.actor_critic.parameters()))
    # EE targets are live in stage 2
    assert float(r.views.arm_obs[:, 12].abs().min()) > 0.2


@pytest.mark.parametrize("variant", ["cooperated", "two_stage", "unified"])
def test_variants_run(tmp_path: Path, variant: str) -> None:
    """Every ablation variant runs a few iterations with finite losses and saves a checkpoint."""
    cfg = _cfg(tmp_path, variant=variant, stage1_iterations=1, stage2_iterations=1)
    r = Runner(cfg, quiet=True)
    path = r.learn()
    ck = load_checkpoint(path)
    assert ck["variant"] == variant and ck["iteration"] == cfg.total_iterations == (2 if variant == "two_stage" else 1)
    unified = variant in ("two_stage", "unified")
    s = r.iterate()
    keys = [k for k in s if k.endswith("surrogate")]
    assert keys and all(np.isfinite(s[k]) for k in keys)
    assert ("arm_reward" in s) == (unified or s["stage"] == 2)


def test_resume_is_exact(tmp_path: Path) -> None:
    """Train 3 iterations, save, resume in a new runner: iteration 4's losses equal the uninterrupted run's."""
    cfg = _cfg(tmp_path, stage1_iterations=2, stage2_iterations=3)
    a = Runner(cfg, quiet=True)
    for _ in range(3):
        a.iterate()
    path = a.save(tmp_path / "ck.pt")
    ref = a.iterate()
    b = Runner(_cfg(tmp_path, stage1_iterations=2, stage2_iterations=3, resume=str(path)), quiet=True)
    assert b.iteration == 3 and b.stage == 2
    got = b.iterate()
    for k in ("loco/surrogate", "loco/value", "arm/surrogate", "arm/value", "loco_reward", "arm_reward"):
        assert got[k] == pytest.approx(ref[k], rel=1e-6, abs=1e-9), k


def test_checkpoint_errors(tmp_path: Path) -> None:
    """Missing, corrupt and other-variant checkpoints fail with one clear line."""
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(bad)
    r = Runner(_cfg(tmp_path, stage1_iterations=1, stage2_iterations=0), quiet=True)
    r.iterate()
    path = r.save(tmp_path / "ok.pt")
    with pytest.raises(CheckpointError, match="variant 'roboduet'"):
        Runner(_cfg(tmp_path, variant="unified", resume=str(path)), quiet=True)
    with pytest.raises(CheckpointError, match="robot 'go1_arx5'"):
        Runner(_cfg(tmp_path, robot="a1_arx5", resume=str(path)), quiet=True)


@pytest.mark.parametrize("args,needle", [
    (["--variant", "bogus"], "unknown variant 'bogus'; choose one of: roboduet, cooperated, two_stage, unified"),
    (["--robot", "spot"], "unknown robot 'spot'; choose one of: go1_arx5, go2_arx5, a1_arx5"),
    (["--resume", "/nonexistent/ck.pt"], "checkpoint not found"),
    (["--device", "cuda"], "no CUDA device"),
])
def test_cli_bad_input_one_line(args: list[str], needle: str, capsys) -> None:
    """train.py's main exits with code 2 and one clear line for bad input."""
    if args[:2] == ["--device", "cuda"] and torch.cuda.is_available():
        pytest.skip("machine has CUDA")
    rc, err_lines, err = run_main(script("train").main, ["--num-envs", "4", *args], capsys)
    assert rc == 2, err[-2000:]
    assert len(err_lines) == 1 and needle in err_lines[0], err[-2000:]




_DDP_SCRIPT = r"""
import sys, torch
from duetwarp.config import TrainConfig
from duetwarp.learning.runner import Runner
out = sys.argv[1]
cfg = TrainConfig.from_settings(num_envs=8, device="cpu", run_dir=out + "/run", tensorboard=False, save_interval=10**6,
                  stage1_iterations=1, stage2_iterations=1, randomize=False)
r = Runner(cfg, quiet=True)
r.iterate(); r.iterate()
import torch.distributed as dist
flat = torch.cat([p.detach().reshape(-1) for p in r.alg.loco.actor_critic.parameters()] +
                 [p.detach().reshape(-1) for p in r.alg.arm.actor_critic.parameters()])
torch.save({"params": flat, "obs": r.views.loco_obs.clone()}, f"{out}/rank{dist.get_rank()}.pt")
from duetwarp.ppo.distributed import shutdown
shutdown()
"""


def test_two_process_gloo_identical_parameters(tmp_path: Path) -> None:
    """2 ranks (gloo) with different env seeds hold identical parameters after two updates."""
    script = tmp_path / "ddp.py"
    script.write_text(_DDP_SCRIPT)
    env = dict(os.environ, MASTER_ADDR="127.0.0.1", MASTER_PORT=str(free_port()), WORLD_SIZE="2")
    procs = []
    for rank in range(2):
        e = dict(env, RANK=str(rank), LOCAL_RANK=str(rank))
        procs.append(subprocess.Popen([sys.executable, str(script), str(tmp_path)], env=e, cwd=REPO,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    for p in procs:
        out, _ = p.communicate(timeout=900)
        assert p.returncode == 0, out[-3000:]
    r0, r1 = (torch.load(tmp_path / f"rank{i}.pt") for i in range(2))
    assert torch.equal(r0["params"], r1["params"])
    assert not torch.equal(r0["obs"], r1["obs"]), "ranks must simulate different envs (per-rank seeds)"


def test_ctrl_c_writes_a_checkpoint(tmp_path: Path) -> None:
    """SIGINT during training writes an atomic checkpoint that resumes; exit code 130."""
    import signal
    import time

    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, str(REPO / "train.py"), "--device", "cpu", "--num-envs", "8",
                          "--run-dir", str(run), "--no-tensorboard", "--stage1-iterations", "1000"],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 600
    while time.time() < deadline and not (run / "metrics.jsonl").exists():
        time.sleep(0.5)
    assert (run / "metrics.jsonl").exists(), "training did not start"
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 130, out[-2000:]
    ck = load_checkpoint(run / "checkpoints" / "latest.pt")
    assert ck["iteration"] >= 1 and not list((run / "checkpoints").glob(".*tmp*"))


def _blend_weights_seen(tmp_path: Path, **kw) -> list[np.ndarray]:
    """A 1 + 3 iteration run with --blend-iterations 2 (and kw): checks stage 1's weights, returns the env's
    weights after each stage-2 iteration."""
    r = Runner(_cfg(tmp_path, num_envs=8, stage1_iterations=1, stage2_iterations=3, blend_iterations=2, **kw),
               quiet=True)
    r.iterate()
    np.testing.assert_allclose(r.env.weights.numpy(), stage_weights(1))
    seen = []
    for _ in range(3):
        r.iterate()
        seen.append(r.env.weights.numpy().copy())
    return seen


def test_reward_blend_over_k_iterations(tmp_path: Path) -> None:
    """--blend-iterations 2: weights go stage-1 -> halfway -> stage-2 over the first stage-2 iterations."""
    from duetwarp.tables.rewards import blended_weights

    seen = _blend_weights_seen(tmp_path)
    np.testing.assert_allclose(seen[0], blended_weights(0.0), rtol=1e-6)
    np.testing.assert_allclose(seen[1], blended_weights(0.5), rtol=1e-6)
    np.testing.assert_allclose(seen[2], stage_weights(2), rtol=1e-6)


def test_lean_checkpoint_continues_on_a_fresh_env(tmp_path: Path) -> None:
    """lean.pt holds no env state (and fits the 16 MiB a GPU call returns per file); --init-from restores the
    learner bit for bit (weights, optimizer moments, lr, iteration, stage, counters), builds a fresh env with
    another seed, keeps training, and accepts another env count; --resume refuses a lean file."""
    cfg = _cfg(tmp_path, stage1_iterations=2, stage2_iterations=2, max_iterations=3)
    r = Runner(cfg, quiet=True)
    path = r.learn()
    lean_path = path.parent / "lean.pt"
    lean = load_checkpoint(lean_path)
    assert lean["lean"] and "env_state" not in lean and lean["iteration"] == 3 and lean["stage"] == 2
    assert lean["env_steps"] == 3 * 32 * cfg.steps_per_env and lean["train_seconds"] > 0
    assert lean_path.stat().st_size < min(path.stat().st_size, 16 * 2**20)  # fits one file back from a GPU call
    cont = Runner(_cfg(tmp_path, num_envs=16, run_dir=str(tmp_path / "cont"), stage1_iterations=2,
                       stage2_iterations=2, init_from=str(lean_path)), quiet=True)
    assert cont.iteration == 3 and cont.stage == 2 and cont.env.stage == 2
    assert cont.env_steps == lean["env_steps"]
    for name in ("loco", "arm"):
        a, b = getattr(r.alg, name), getattr(cont.alg, name)
        for p, q in zip(a.actor_critic.parameters(), b.actor_critic.parameters()):
            assert torch.equal(p, q)
        assert float(a.lr) == float(b.lr)
        sa, sb = a.optimizer.state_dict()["state"], b.optimizer.state_dict()["state"]
        assert all(torch.equal(sa[k]["exp_avg_sq"], sb[k]["exp_avg_sq"]) for k in sa)
    # fresh env from a seed of its own (a continuation does not replay the first run's env draws)
    assert cont.env.cfg.seed not in (cfg.seed, r.env.cfg.seed)
    out = cont.learn()
    ck = load_checkpoint(out)
    assert ck["iteration"] == 4 and ck["num_envs"] == 16
    assert ck["env_steps"] == lean["env_steps"] + 16 * cfg.steps_per_env
    with pytest.raises(CheckpointError, match="lean"):
        Runner(_cfg(tmp_path, stage1_iterations=2, stage2_iterations=2, resume=str(lean_path)), quiet=True)
    with pytest.raises(CheckpointError, match="variant"):
        Runner(_cfg(tmp_path, variant="unified", init_from=str(lean_path)), quiet=True)


def test_max_minutes_stops_at_an_iteration_boundary_with_a_checkpoint(tmp_path: Path) -> None:
    """A tiny wall-clock budget ends training after the first iteration, and the stopping point is saved."""
    cfg = _cfg(tmp_path, stage1_iterations=50, stage2_iterations=0, max_minutes=1e-4)
    path = Runner(cfg, quiet=True).learn()
    assert load_checkpoint(path)["iteration"] == 1
    assert load_checkpoint(path.parent / "lean.pt")["iteration"] == 1
    with pytest.raises(ValueError, match="max-minutes"):
        _cfg(tmp_path, max_minutes=0.0).validate()
    with pytest.raises(ValueError, match="exclude"):
        _cfg(tmp_path, resume="a.pt", init_from="b.pt").validate()


def test_training_log_shows_the_command_distribution(tmp_path: Path) -> None:
    """Every iteration logs the EE re-draw rate and the largest cross-env |correlation| of the command components
    (near 0 for independent draws; 1 for the old one-draw sampler, whose targets also never changed on hold
    expiry)."""
    r = Runner(_cfg(tmp_path, num_envs=32, steps_per_env=300, stage1_iterations=1, stage2_iterations=1, epochs=1),
               quiet=True)
    s1 = r.iterate()
    assert s1["stage"] == 1 and "cmd/ee_redraws_per_s" not in s1 and s1["cmd/max_abs_corr"] < 0.6
    s2 = r.iterate()
    # 6 s of stage 2: the switch re-draws every target, then holds of U(2, 3) s add two more re-draws per env
    # (about 3 / 6 s in all; only the switch's 1 / 6 s if holds never re-drew)
    assert 0.4 < s2["cmd/ee_redraws_per_s"] < 0.65, s2["cmd/ee_redraws_per_s"]
    assert s2["cmd/max_abs_corr"] < 0.6  # ~29 moving envs (measured 0.36); 1.0 for the one-draw sampler


def test_init_from_on_the_command_line_keeps_the_runs_settings(tmp_path: Path) -> None:
    """train.py --init-from lean.pt with no schedule flags continues the run's schedule and env count (from the
    checkpoint) into a new run dir; a finished schedule is one error line."""
    import train

    src = tmp_path / "src"
    assert train.main(["--device", "cpu", "--num-envs", "16", "--stage1-iterations", "1", "--stage2-iterations", "2",
                       "--steps-per-env", "8", "--max-iterations", "2", "--no-tensorboard", "--no-randomize",
                       "--run-dir", str(src)]) == 0
    lean = src / "checkpoints" / "lean.pt"
    dst = tmp_path / "dst"
    assert train.main(["--device", "cpu", "--init-from", str(lean), "--max-iterations", "3", "--no-tensorboard",
                       "--run-dir", str(dst)]) == 0
    ck = load_checkpoint(dst / "checkpoints" / "latest.pt")
    assert ck["iteration"] == 3 and ck["num_envs"] == 16 and ck["stage"] == 2
    assert ck["config"]["stage1_iterations"] == 1 and ck["config"]["steps_per_env"] == 8
    assert ck["env_steps"] == 3 * 16 * 8
    assert train.main(["--device", "cpu", "--init-from", str(dst / "checkpoints" / "lean.pt"),
                       "--no-tensorboard", "--run-dir", str(tmp_path / "x")]) == 2


def test_init_loco_from_starts_stage_two_with_that_loco_policy_and_a_fresh_arm(tmp_path: Path) -> None:
    """--init-loco-from: the run begins at the stage switch in stage 2, the loco learner is the checkpoint's (its
    weights from a shipped policy; weights, optimizer and lr from a lean one), the arm is a fresh init (here with
    the FK input, which the checkpoint's arm lacks); bad combinations are one-line errors."""
    shipped = REPO / "checkpoints" / "go1_arx5_roboduet.pt"
    lean = REPO / "checkpoints" / "training" / "lean.pt"
    src = torch.load(lean, map_location="cpu", weights_only=False)
    cfg = _cfg(tmp_path, num_envs=8, stage1_iterations=5, stage2_iterations=2, init_loco_from=str(shipped))
    cfg.model.arm_fk_orientation = True
    r = Runner(cfg, quiet=True)
    assert (r.iteration, r.stage) == (5, 2) and r.alg.arm_active
    mine = r.alg.loco.actor_critic.state_dict()
    assert all(torch.equal(mine[k], v) for k, v in src["policies"]["loco"]["model"].items())
    assert r.alg.arm.actor_critic.actor[0].in_features == DuetEnv.ARM_OBS_DIM + 6
    stats = r.iterate()
    assert r.iteration == 6 and np.isfinite(stats["loco/kl"])
    r2 = Runner(_cfg(tmp_path / "b", num_envs=8, stage1_iterations=5, stage2_iterations=2, init_loco_from=str(lean)),
                quiet=True)
    sa, sb = r2.alg.loco.optimizer.state_dict()["state"], src["policies"]["loco"]["optimizer"]["state"]
    assert all(torch.equal(sa[k]["exp_avg"], sb[k]["exp_avg"]) for k in sa)
    assert float(r2.alg.loco.lr) == pytest.approx(float(src["policies"]["loco"]["lr"]))
    arm_src = src["policies"]["arm"]["model"]
    assert not all(torch.equal(r2.alg.arm.actor_critic.state_dict()[k], v) for k, v in arm_src.items())
    with pytest.raises(ValueError, match="excludes --resume"):
        _cfg(tmp_path, init_loco_from=str(lean), init_from=str(lean)).validate()
    with pytest.raises(ValueError, match="roboduet variant"):
        _cfg(tmp_path, init_loco_from=str(lean), variant="cooperated").validate()
    with pytest.raises(CheckpointError, match="for go1_arx5"):
        Runner(_cfg(tmp_path / "c", robot="a1_arx5", init_loco_from=str(lean)), quiet=True)


def test_orientation_heuristic_weight_sets_the_stage2_weight_through_the_blend(tmp_path: Path) -> None:
    """--stage2-reward-weights orientation_heuristic=-2: stage 1 unchanged, the blend reaches -1.0 halfway and the
    original's -2.0 in stage 2 (both policies), every other weight as without it; without it the term's weight
    stays 0."""
    from duetwarp.tables.rewards import ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT, TERM_INDEX, blended_weights

    col = TERM_INDEX["orientation_heuristic"]
    seen = _blend_weights_seen(tmp_path,
                               stage2_reward_weights=[f"orientation_heuristic={ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT}"])
    assert ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT == -2.0
    np.testing.assert_allclose(seen[1][:, col], [-1.0, -1.0], rtol=1e-6)
    np.testing.assert_allclose(seen[2][:, col], [-2.0, -2.0], rtol=1e-6)
    np.testing.assert_allclose(np.delete(seen[1], col, 1), np.delete(blended_weights(0.5), col, 1), rtol=1e-6)
    np.testing.assert_allclose(np.delete(seen[2], col, 1), np.delete(stage_weights(2), col, 1), rtol=1e-6)
    assert stage_weights(2)[:, col].tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="unknown reward term"):
        stage_weights(2, stage2_overrides={"no_such_term": 1.0})


def test_stage2_reward_weights_replace_table_weights_and_bad_entries_fail_in_one_line(tmp_path: Path) -> None:
    """--stage2-reward-weights arm_guidance=0 orientation_heuristic=-1: those two stage-2 columns change (for both
    policies), every other weight is the table's, stage 1 is untouched; a later entry for a term wins over an earlier
    one; malformed, unknown or non-finite entries are one ValueError line each."""
    from duetwarp.tables.rewards import TERM_INDEX

    cfg = _cfg(tmp_path, num_envs=4, stage1_iterations=1, stage2_iterations=1,
               stage2_reward_weights=["orientation_heuristic=-2", "arm_guidance=0", "orientation_heuristic=-1"])
    assert cfg.stage2_weight_overrides() == {"arm_guidance": 0.0, "orientation_heuristic": -1.0}
    r = Runner(cfg, quiet=True)
    np.testing.assert_allclose(r.env.weights.numpy(), stage_weights(1))
    r.iterate()
    r.iterate()
    w, ref = r.env.weights.numpy(), stage_weights(2)
    cols = [TERM_INDEX["arm_guidance"], TERM_INDEX["orientation_heuristic"]]
    np.testing.assert_allclose(w[:, cols], [[0.0, -1.0], [0.0, -1.0]])
    assert ref[:, TERM_INDEX["arm_guidance"]].tolist() == [-10.0, -10.0]
    np.testing.assert_allclose(np.delete(w, cols, 1), np.delete(ref, cols, 1))
    for bad, msg in (("arm_guidance", "NAME=WEIGHT"), ("arm_guidance=x", "NAME=WEIGHT"),
                     ("arm_guidance=nan", "NAME=WEIGHT"), ("no_term=1", "no reward term")):
        with pytest.raises(ValueError, match=msg) as exc:
            _cfg(tmp_path, stage2_reward_weights=[bad]).validate()
        assert "\n" not in str(exc.value)
