"""Evaluation protocol: end to end through evaluate.py, and a do-nothing policy vs real targets."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from duetwarp import metrics as M
from duetwarp.config import TrainConfig
from duetwarp.env import DuetEnv
from duetwarp.env_config import EnvConfig
from duetwarp.evaluation import EvalProtocol, run_batch
from duetwarp.runner import Runner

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


@pytest.mark.parametrize("args,needle", [
    (["--checkpoint", "/nonexistent.pt"], "checkpoint not found"),
    ([], "no pretrained checkpoint ships yet"),
    (["--robot", "spot", "--checkpoint", "checkpoints/go1_arx5_roboduet_short_h100.pt"], "unknown robot 'spot'"),
    (["--ranges", '{"l": [0.8, 0.2]}', "--checkpoint", "checkpoints/go1_arx5_roboduet_short_h100.pt"],
     "invalid --ranges"),
    (["--ranges", '{"height": [0, 1]}', "--checkpoint", "checkpoints/go1_arx5_roboduet_short_h100.pt"],
     "unknown key 'height'"),
])
def test_evaluate_bad_input(args: list[str], needle: str) -> None:
    """Missing checkpoint, no default checkpoint, unknown robot: one line, exit code 2."""
    p = subprocess.run([sys.executable, str(REPO / "evaluate.py"), "--samples", "4", "--device", "cpu", *args],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0], p.stderr[-2000:]


def test_zero_policy_tracks_its_own_pose_but_not_real_targets() -> None:
    """A do-nothing policy has ~zero error when the target is the EE's current pose, large error otherwise."""
    n = 8
    env = DuetEnv("go1_arx5", n, device="cpu", stage=2, cfg=EnvConfig(randomize=False, init_base_vel=0.0,
                                                                       init_joint_scale=(1.0, 1.0)))
    proto = EvalProtocol(reach_s=1.0, measure_s=0.5, push_s=0.5)

    def zero_policy(v) -> None:
        v.leg_actions.zero_()
        v.arm_actions.zero_()

    # measure the EE pose the zero policy settles at (same reset, same commands -> same pose)
    probe = M.sample_commands(n, M.EVAL_RANGES, rng=0, mode="still")
    res0 = run_batch(env, zero_policy, probe, proto, np.random.default_rng(0))
    lpy = res0["achieved_lpy"][-1]
    q = res0["achieved_quat"][-1]
    from scipy.spatial.transform import Rotation

    yaw, pitch, roll = Rotation.from_quat(q).as_euler("ZYX").T
    own = dict(probe, l=lpy[:, 0], p=lpy[:, 1], y=lpy[:, 2], roll=roll, pitch=pitch, yaw=yaw)
    own["quat"] = M.euler_zyx_to_quat(roll, pitch, yaw)
    res_own = run_batch(env, zero_policy, own, proto, np.random.default_rng(0))
    pos_own = M.position_errors(np.stack([own["l"], own["p"], own["y"]], 1), res_own["achieved_lpy"], window_axis=0)
    ori_own = M.orientation_errors(own["quat"], res_own["achieved_quat"], window_axis=0)
    assert pos_own["D"].max() < 0.01 and ori_own["zeta"].max() < 0.03
    pos_real = M.position_errors(np.stack([probe["l"], probe["p"], probe["y"]], 1), res0["achieved_lpy"],
                                 window_axis=0)
    assert pos_real["D"].mean() > 0.2
    assert np.all(res0["min_base_height"] > M.SURVIVAL_HEIGHT)  # a standing robot survives a 10-20 N push
    assert torch.isfinite(torch.as_tensor(res0["achieved_vel"])).all()


def test_zero_shot_transfer_and_size_mismatch(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """A Go1-trained checkpoint evaluates on Go2 (transfer table row); a checkpoint of other sizes fails clearly."""
    from duetwarp.evaluation import evaluate
    from duetwarp.report import transfer_table_markdown
    from duetwarp.runner import CheckpointError, load_checkpoint, save_checkpoint_atomic

    proto = EvalProtocol(reach_s=0.4, measure_s=0.2, push_s=0.2)
    res = evaluate(str(tiny_checkpoint), robot="go2_arx5", samples=8, modes=("still",), device="cpu", num_envs=8,
                   proto=proto, progress=None)
    assert res["robot"] == "go2_arx5" and res["trained_robot"] == "go1_arx5"
    md = transfer_table_markdown({"Go2": {"still": res["modes"]["still"]}})
    assert "Go2" in md and "0.8552" in md  # the paper's Go2 still workspace beside ours
    ck = load_checkpoint(tiny_checkpoint)
    ck["meta"]["loco_obs_dim"] = 59
    bad = save_checkpoint_atomic(tmp_path / "bad_dims.pt", ck)
    with pytest.raises(CheckpointError, match="loco_obs_dim=59"):
        evaluate(str(bad), samples=4, modes=("still",), device="cpu", num_envs=4, proto=proto, progress=None)
