"""Evaluation protocol: end to end through evaluate.py, and a do-nothing policy vs real targets."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import run_main, script
from duetwarp.tables import metrics as M
from duetwarp.config import TrainConfig
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.evaluation.protocol import EvalProtocol, run_batch
from duetwarp.learning.runner import Runner

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """A checkpoint from a 1-iteration CPU training run."""
    d = tmp_path_factory.mktemp("ck")
    r = Runner(TrainConfig(num_envs=8, device="cpu", run_dir=str(d / "run"), tensorboard=False, stage1_iterations=0,
                           stage2_iterations=1, variant="cooperated", randomize=False), quiet=True)
    r.iterate()
    return r.save(d / "tiny.pt")


def test_evaluate_cli_end_to_end(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """`evaluate.py --samples 64 --device cpu` writes eval.json with every metric and the markdown table."""
    out = tmp_path / "ev"
    p = subprocess.run([sys.executable, str(REPO / "evaluate.py"), "--samples", "64", "--device", "cpu",
                        "--checkpoint", str(tiny_checkpoint), "--output", str(out)], capture_output=True, text=True,
                       cwd=REPO, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    data = json.loads((out / "eval.json").read_text())
    res = data["results"]["default"]
    assert len(data["checkpoint_sha256"]) == 64 and res["samples"] == 64
    for mode in ("still", "move"):
        m = res["modes"][mode]
        for key in ("vx", "vy", "wz", "l", "p", "y", "D", "alpha", "beta", "gamma", "zeta", "survival",
                    "workspace", "solvability"):
            assert key in m, key
        assert 0.0 <= m["survival"][0] <= 100.0
    table = (out / "table.md").read_text()
    assert "85.79" in table and "Cooperative (ours)" in table  # paper column beside ours


def test_per_sample_arrays_are_the_sampled_targets_and_average_to_the_table(tiny_checkpoint: Path,
                                                                           tmp_path: Path, monkeypatch) -> None:
    """--per-sample: the npz holds the targets metrics.sample_commands draws for the seed (re-drawn here), one error
    per sample whose mean over the samples without self-collision is the reported metric, success = D <= 3 cm &
    theta <= 5 deg, solvable = success without self-collision, and each sample's final EE and trunk pose as
    run_batch returned them, in sample order."""
    from duetwarp.evaluation import protocol as evaluation

    real, finals = evaluation.run_batch, []

    def recording(*a, **kw):
        res = real(*a, **kw)
        finals.append((res["final_lpy"], res["final_rot"], res["final_base_z"], res["final_base_rp"]))
        return res

    monkeypatch.setattr(evaluation, "run_batch", recording)
    out = tmp_path / "ev"
    rc = script("evaluate").main(["--samples", "6", "--num-envs", "3", "--device", "cpu", "--mode", "move",
                                  "--checkpoint", str(tiny_checkpoint), "--out", str(out), "--per-sample"])
    assert rc == 0
    res = json.loads((out / "eval.json").read_text())["results"]["default"]
    assert "per_sample" not in res
    z = np.load(out / "samples_go1_arx5_move.npz")
    ref = M.sample_commands(6, res["ranges"], np.random.default_rng(0), mode="move")
    for k in ("vx", "wz", "l", "p", "yaw", "quat"):
        np.testing.assert_array_equal(z[f"target_{k}"], ref[k])
    kept = ~z["self_collision"]  # the tables' tracking errors leave self-collided samples out
    for k in ("D", "zeta", "vx", "theta"):
        assert z[f"err_{k}"].shape == (6,)
        assert z[f"err_{k}"][kept].mean() == pytest.approx(res["modes"]["move"][k][0], rel=1e-6, abs=1e-9)
    want = (z["err_D"] <= 0.03) & (z["err_theta"] <= np.pi / 36)
    np.testing.assert_array_equal(z["success"], want)
    np.testing.assert_array_equal(z["solvable"], want & kept)
    assert len(finals) == 2  # 6 samples in batches of 3 envs
    np.testing.assert_array_equal(z["final_lpy"], np.concatenate([f[0] for f in finals]))
    np.testing.assert_array_equal(z["final_rot"], np.concatenate([f[1] for f in finals]))
    np.testing.assert_array_equal(z["final_base_z"], np.concatenate([f[2] for f in finals]))
    np.testing.assert_array_equal(z["final_base_rp"], np.concatenate([f[3] for f in finals]))
    assert z["final_base_rp"].shape == (6, 2) and np.all((z["final_base_z"] > 0.1) & (z["final_base_z"] < 0.6))
    np.testing.assert_allclose(z["final_rot"] @ z["final_rot"].transpose(0, 2, 1), np.tile(np.eye(3), (6, 1, 1)),
                               atol=1e-9)
    assert 100.0 * z["success"].mean() == pytest.approx(res["modes"]["move"]["success"][0])
    assert 100.0 * z["solvable"].mean() == pytest.approx(res["modes"]["move"]["solvability"][0])
    mv = res["modes"]["move"]  # at its own mean errors (the paper's FB+IK-comparison threshold)
    assert mv["thr_D"][0] == pytest.approx(mv["D"][0]) and mv["thr_zeta"][0] == pytest.approx(mv["zeta"][0])
    at = (z["err_D"] <= mv["D"][0]) & (z["err_zeta"] <= mv["zeta"][0]) & kept
    assert 100.0 * at.mean() == pytest.approx(mv["solvability_at_thr"][0])
    assert script("evaluate").main(["--scenario", "extreme_poses", "--per-sample", "--checkpoint",
                                    str(tiny_checkpoint), "--out", str(tmp_path / "x")]) == 2


def test_a_run_cut_short_keeps_its_finished_modes(tiny_checkpoint: Path, tmp_path: Path, monkeypatch,
                                                  capsys) -> None:
    """Interrupted in its move mode (Ctrl-C in the third batch), evaluate.py stops with one line and exit code 130
    and leaves eval.partial.json with the still mode equal to a complete run's still mode and no move mode; a
    complete run leaves eval.json and no partial file."""
    from duetwarp.evaluation import protocol as evaluation

    argv = ["--samples", "6", "--num-envs", "3", "--device", "cpu", "--checkpoint", str(tiny_checkpoint)]
    full = tmp_path / "full"
    assert script("evaluate").main([*argv, "--out", str(full)]) == 0
    assert not (full / "eval.partial.json").exists()
    want = json.loads((full / "eval.json").read_text())["results"]["default"]

    real, calls = evaluation.run_batch, []

    def cut(*a, **k):
        """run_batch that dies on its third call (the move mode's first batch: 2 batches of 3 per mode)."""
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt("cut")
        return real(*a, **k)

    monkeypatch.setattr(evaluation, "run_batch", cut)
    cut_dir = tmp_path / "cut"
    capsys.readouterr()
    assert script("evaluate").main([*argv, "--out", str(cut_dir)]) == 130
    err = capsys.readouterr().err
    assert [ln for ln in err.splitlines() if ln.startswith("interrupted")] == [
        f"interrupted: the finished modes (still) are kept in {cut_dir / 'eval.partial.json'}"]
    assert "Traceback" not in err
    assert not (cut_dir / "eval.json").exists()
    part = json.loads((cut_dir / "eval.partial.json").read_text())
    assert part["partial"] is True and part["checkpoint_sha256"] == json.loads(
        (full / "eval.json").read_text())["checkpoint_sha256"]
    got = part["results"]["default"]
    assert list(got["modes"]) == ["still"] and got["samples"] == 6
    for k in ("D", "zeta", "survival", "self_collision", "solvability"):
        assert got["modes"]["still"][k] == pytest.approx(want["modes"]["still"][k]), k
    assert got["workspace_points"]["still"] == want["workspace_points"]["still"]


@pytest.mark.parametrize("args,needle", [
    (["--checkpoint", "/nonexistent.pt"], "checkpoint not found"),
    ([], "the following arguments are required: --checkpoint"),
    (["--robot", "spot", "--checkpoint", "checkpoints/training/lean.pt"], "unknown robot 'spot'"),
    (["--ranges", '{"l": [0.8, 0.2]}', "--checkpoint", "checkpoints/training/lean.pt"],
     "invalid --ranges"),
    (["--ranges", '{"height": [0, 1]}', "--checkpoint", "checkpoints/training/lean.pt"],
     "unknown key 'height'"),
])
def test_evaluate_bad_input(args: list[str], needle: str, capsys, monkeypatch) -> None:
    """Missing checkpoint, no default checkpoint, unknown robot: one line, exit code 2 (evaluate.py's main)."""
    monkeypatch.chdir(REPO)
    evaluate = script("evaluate")
    monkeypatch.setattr(evaluate, "DEFAULT_CHECKPOINT", REPO / "no-such-dir" / "go1_arx5_roboduet.pt")  # none shipped
    rc, lines, err = run_main(evaluate.main, ["--samples", "4", "--device", "cpu", *args], capsys)
    assert rc == 2
    assert len(lines) == 1 and needle in lines[0], err[-2000:]


def test_zero_policy_tracks_its_own_pose_but_not_real_targets() -> None:
    """A do-nothing policy has ~zero error when the target is the EE's current pose, large error otherwise."""
    n = 8
    env = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig().replace(randomize=False, init_base_vel=0.0,
                                                                       init_joint_scale=(1.0, 1.0),
                                                                       motor_offset_range=(0.0, 0.0)))
    proto = EvalProtocol(reach_s=1.0, measure_s=0.5, push_s=0.5)

    def zero_policy(v) -> None:
        v.leg_actions.zero_()
        v.arm_actions.zero_()

    # measure the EE pose the zero policy settles at (same reset, same commands -> same pose)
    probe = M.sample_commands(n, M.EVAL_RANGES, rng=0, mode="still")
    res0 = run_batch(env, zero_policy, probe, proto, np.random.default_rng(0))
    lpy = res0["final_lpy"]
    from scipy.spatial.transform import Rotation

    yaw, pitch, roll = Rotation.from_matrix(res0["final_rot"]).as_euler("ZYX").T
    own = dict(probe, l=lpy[:, 0], p=lpy[:, 1], y=lpy[:, 2], roll=roll, pitch=pitch, yaw=yaw)
    own["quat"] = M.euler_zyx_to_quat(roll, pitch, yaw)
    res_own = run_batch(env, zero_policy, own, proto, np.random.default_rng(0))
    assert res_own["errors"]["D"].max() < 0.01 and res_own["errors"]["zeta"].max() < 0.03
    assert res0["errors"]["D"].mean() > 0.2
    assert np.all(res0["min_base_height"] > M.SURVIVAL_HEIGHT)  # a standing robot survives a 10-20 N push
    assert all(np.isfinite(e).all() for e in res0["errors"].values())
    # the trunk at the window's last step as the physics engine has it: the policy call after that step sees it
    last = int(round(proto.reach_s / env.dt)) + int(round(proto.measure_s / env.dt))
    seen, g = [], torch.Generator().manual_seed(4)

    def moving_policy(v) -> None:
        if len(seen) == last:
            seen.append(env.sim.state_0.body_q.numpy().reshape(n, -1, 7)[:, int(env.index.base_body)].copy())
        else:
            seen.append(None)
        v.leg_actions.copy_(0.5 * torch.randn(n, 12, generator=g))  # a trunk that rolls and pitches
        v.arm_actions.zero_()

    res_m = run_batch(env, moving_policy, probe, proto, np.random.default_rng(0))
    bq = seen[last]
    yaw_pitch_roll = Rotation.from_quat(bq[:, 3:7]).as_euler("ZYX")
    np.testing.assert_allclose(res_m["final_base_z"], bq[:, 2], atol=1e-5)
    np.testing.assert_allclose(res_m["final_base_rp"], yaw_pitch_roll[:, [2, 1]], atol=1e-4)
    assert np.abs(res_m["final_base_rp"]).max() > 0.02  # the poses really differ from level


def test_window_errors_match_numpy_metrics() -> None:
    """The device-side window errors of run_batch equal metrics.sample_errors (numpy, quaternions via scipy)."""
    from scipy.spatial.transform import Rotation

    from duetwarp.evaluation.protocol import window_errors

    rng = np.random.default_rng(3)
    T, n = 7, 50
    win_vel = rng.normal(size=(T, n, 3))
    win_ee = np.concatenate([np.abs(rng.normal(size=(T, n, 1))) + 0.2, rng.uniform(-3, 3, size=(T, n, 2)),
                             np.zeros((T, n, 3)), rng.normal(size=(T, n, 6))], axis=-1)
    cmds = M.sample_commands(n, M.EVAL_RANGES, rng=4, mode="move")
    tv = np.stack([cmds["vx"], cmds["vy"], cmds["wz"]], 1)
    tl = np.stack([cmds["l"], cmds["p"], cmds["y"]], 1)
    a, b = win_ee[..., 6:9], win_ee[..., 9:12]  # Gram-Schmidt in numpy for the reference quaternions
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (x * b).sum(-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    aq = Rotation.from_matrix(np.stack([x, y, np.cross(x, y)], -1).reshape(-1, 3, 3)).as_quat().reshape(T, n, 4)
    ref = M.sample_errors(tv, win_vel, tl, win_ee[..., 0:3], cmds["quat"], aq, window_axis=0)
    t = lambda v: torch.as_tensor(v, dtype=torch.float32)  # noqa: E731  (the env's float32 buffers)
    got = window_errors(t(win_vel), t(win_ee), torch.as_tensor(tv), torch.as_tensor(tl),
                        torch.as_tensor(M.quat_to_matrix(cmds["quat"])))
    assert set(got) == set(ref)
    for k in ref:
        np.testing.assert_allclose(got[k].numpy(), ref[k], rtol=1e-4, atol=1e-5, err_msg=k)
    # the identity case: achieved = target gives zero orientation errors
    r6 = torch.as_tensor(M.quat_to_matrix(cmds["quat"]))[..., :, 0:2].transpose(-1, -2).reshape(n, 6)
    ee = torch.cat([torch.as_tensor(tl), torch.zeros(n, 3), r6], 1)[None]
    zero = window_errors(torch.as_tensor(tv)[None], ee, torch.as_tensor(tv), torch.as_tensor(tl),
                         torch.as_tensor(M.quat_to_matrix(cmds["quat"])))
    for k, v in zero.items():
        if k == "hit_share":  # every step within 3 cm and 5 deg
            assert float(v.min()) == 1.0
        else:
            assert float(v.abs().max()) < 1e-6, k


def test_hit_share_and_the_any_step_workspace() -> None:
    """hit_share is the share of window steps with D < 3 cm and zeta < 5 deg, in the device-side window errors and
    in metrics.sample_errors alike (hand-built windows: radial misses of known D, rotations about the EE z axis of
    known zeta that leave theta at 0); summarize_errors' any-step solvability and workspace count the samples with
    a hit and no self-collision (a hand-made tetrahedron of known volume)."""
    from scipy.spatial.transform import Rotation

    from duetwarp.evaluation.protocol import window_errors

    deg = np.pi / 180
    # per sample, per step: (radial miss [m], rotation about the EE z axis [rad])
    steps = [[(0.0, 0.0), (0.0, 0.0), (0.1, 0.0), (0.0, 0.2)],  # within at 2 of 4 steps
             [(0.02, 6 * deg)] * 4,  # D inside, zeta outside
             [(0.029, 4 * deg)] * 4,  # within at every step
             [(0.05, 1 * deg)] * 4]  # D outside
    want = [0.5, 0.0, 1.0, 0.0]
    n, T = len(steps), 4
    tl = np.array([[0.5, 0.3, -0.4], [0.6, -0.2, 0.1], [0.45, 0.0, 1.0], [0.7, 0.5, 0.2]])
    rt = Rotation.from_euler("ZYX", [[0.3, -0.2, 0.5], [1.0, 0.4, -0.6], [-0.5, 0.1, 0.2], [0.0, 0.7, 0.0]])
    win_ee = np.zeros((T, n, 12))
    aq = np.zeros((T, n, 4))
    for i in range(n):
        for t, (dl, phi) in enumerate(steps[i]):
            ra = rt[i] * Rotation.from_rotvec([0.0, 0.0, phi])  # about the EE z axis: theta stays 0
            m = ra.as_matrix()
            win_ee[t, i, 0:3] = tl[i] + [dl, 0.0, 0.0]
            win_ee[t, i, 6:12] = np.concatenate([m[:, 0], m[:, 1]])
            aq[t, i] = ra.as_quat()
    vel = np.zeros((T, n, 3))
    got = window_errors(torch.as_tensor(vel), torch.as_tensor(win_ee), torch.zeros(n, 3), torch.as_tensor(tl),
                        torch.as_tensor(rt.as_matrix()))
    np.testing.assert_allclose(got["hit_share"].numpy(), want)
    ref = M.sample_errors(np.zeros((n, 3)), vel, tl, win_ee[..., 0:3], rt.as_quat(), aq, window_axis=0)
    np.testing.assert_allclose(ref["hit_share"], want)
    # any-step solvability and workspace: four hits at the corners of a tetrahedron (volume 0.5^3 / 6), a
    # collided hit and a miss far outside it
    lpy = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, np.pi / 2], [0.5, np.pi / 2, 0.0],
                    [0.8, -np.pi / 2, 0.0], [0.8, 0.0, np.pi]])
    errs = {k: np.full(6, 0.5) for k in ("vx", "vy", "wz", "l", "p", "y", "D", "alpha", "beta", "gamma", "zeta",
                                         "theta")}
    errs["hit_share"] = np.array([0.1, 1.0, 0.5, 0.02, 1.0, 0.0])
    coll = np.array([False, False, False, False, True, False])
    out = M.summarize_errors(errs, lpy, coll)
    assert out["solvability_any_step"] == pytest.approx(100 * 4 / 6)
    assert out["workspace_any_step"] == pytest.approx(0.5 ** 3 / 6)
    assert out["workspace"] == 0.0  # window means of 0.5 m / 0.5 rad: nothing by our rule


def test_zero_shot_transfer_and_size_mismatch(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """A Go1-trained checkpoint evaluates on Go2 (transfer table row); a checkpoint of other sizes fails clearly."""
    from duetwarp.evaluation.protocol import evaluate
    from duetwarp.evaluation.report import transfer_table_markdown
    from duetwarp.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

    proto = EvalProtocol(reach_s=0.4, measure_s=0.2, push_s=0.2)
    res = evaluate(str(tiny_checkpoint), robot="go2_arx5", samples=8, modes=("still",), device="cpu", num_envs=8,
                   proto=proto, progress=None)
    assert res["robot"] == "go2_arx5" and res["trained_robot"] == "go1_arx5"
    md = transfer_table_markdown({"Go2": {"still": res["modes"]["still"]}})
    assert "Go2" in md and "0.8552" in md  # the paper's Go2 still workspace beside ours
    ck = load_checkpoint(tiny_checkpoint)
    ck["meta"]["loco_obs_dim"] = 59
    bad = save_checkpoint(tmp_path / "bad_dims.pt", ck, ck["kind"])
    with pytest.raises(CheckpointError, match="loco_obs_dim=59"):
        evaluate(str(bad), samples=4, modes=("still",), device="cpu", num_envs=4, proto=proto, progress=None)
