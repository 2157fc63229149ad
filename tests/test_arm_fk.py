"""The arm actor's forward-kinematics input (duetwarp/ppo/arm_fk.py, ModelConfig.arm_fk_orientation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

from duetwarp.deployment import export as E
from duetwarp.config import ModelConfig, TrainConfig
from duetwarp.simulation.env import DuetEnv
from duetwarp.simulation.env_config import EnvConfig
from duetwarp.tables.obs_layout import EE_STATE_COLUMNS
from duetwarp.learning.policy_io import load_policies
from duetwarp.ppo.arm_fk import ArmOrientationFK, arm_chain
from duetwarp.learning.runner import Runner, load_checkpoint


def _ee_6d(env: DuetEnv) -> torch.Tensor:
    """The env's EE orientation in the yaw-only frame (from the physics engine's body pose), 6D column-major."""
    ee = wp.to_torch(env.ee_state)
    c = {n: i for i, n in enumerate(EE_STATE_COLUMNS)}
    return torch.stack([ee[:, c[k]] for k in ("r11", "r21", "r31", "r12", "r22", "r32")], dim=1)


@pytest.mark.parametrize("robot", ["go1_arx5", "a1_arx5"])
def test_fk_orientation_equals_the_simulated_ee_orientation(robot: str) -> None:
    """After random leg and arm actions on a randomized robot (tilted trunk, arm all over its range), the FK of
    the arm observation equals the EE body's orientation in the yaw frame from the physics engine."""
    env = DuetEnv(robot, 12, device="cpu", stage=2, cfg=EnvConfig().replace(seed=3, randomize=True))
    v = env.torch()
    g = torch.Generator().manual_seed(0)
    fk = ArmOrientationFK(robot)
    for _ in range(30):
        v.leg_actions.copy_(0.3 * torch.randn(12, 12, generator=g))
        v.arm_actions.copy_(3.0 * torch.randn(12, 8, generator=g))
        env.step()
    ref = _ee_6d(env)
    assert ref.std(0).min() > 0.1  # the poses really differ
    torch.testing.assert_close(fk(v.arm_obs.clone()), ref, atol=2e-5, rtol=0)
    fixed, axes, joint_at = arm_chain(robot)
    assert sorted(j for j in joint_at if j >= 0) == list(range(6)) and np.allclose(np.linalg.norm(axes, axis=1), 1)


@pytest.mark.parametrize("error", [False, True])
def test_the_option_changes_only_the_arm_actor_input(tmp_path: Path, error: bool) -> None:
    """With arm_fk_orientation the arm actor's MLP takes obs ++ FK(obs) (37 inputs; 41 with the orientation error
    too), a short CPU run saves and reloads it to the same actions, export/TorchScript/ONNX give those actions too,
    and unified refuses it (the error input without the FK one too)."""
    cfg = TrainConfig.from_settings(num_envs=8, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False, seed=0,
                      stage1_iterations=0, stage2_iterations=1, variant="cooperated", randomize=False,
                      model=ModelConfig(arm_fk_orientation=True, arm_orientation_error=error))
    r = Runner(cfg, quiet=True)
    arm = r.alg.arm.actor_critic
    assert arm.actor[0].in_features == DuetEnv.ARM_OBS_DIM + (10 if error else 6) and arm.critic[0].in_features == (
        DuetEnv.ARM_OBS_DIM + DuetEnv.PRIV_OBS_DIM)
    loco = r.alg.loco.actor_critic
    assert loco.actor[0].in_features == DuetEnv.LOCO_OBS_DIM
    r.iterate()
    path = r.save(tmp_path / "fk.pt")
    obs = r.views.arm_obs.clone()
    with torch.no_grad():
        x = torch.cat([obs, ArmOrientationFK("go1_arx5", with_error=error)(obs)], dim=1)
        y = arm.actor(x)
        manual = torch.cat([y[:, :6], torch.tanh(y[:, 6:])], dim=1)
        torch.testing.assert_close(arm.act_inference(obs), manual, atol=1e-6, rtol=0)
        again = load_policies(load_checkpoint(path)).arm.act_inference(obs)
        torch.testing.assert_close(again, manual, atol=1e-6, rtol=0)
        moved = obs.clone()
        moved[:, 3] += 0.5  # wrist pitch: the FK input (and so the action) must change
        assert not torch.allclose(arm.act_inference(moved), manual)
    paths = E.export(path, tmp_path / "exp", verify=True)
    deploy, _ = E.load_deploy_policy(path)
    lo = r.views.loco_obs.clone()
    with torch.no_grad():
        torch.testing.assert_close(deploy(lo, obs)[4], manual, atol=1e-5, rtol=0)
    for key in ("onnx", "torchscript"):
        (out,) = E.run_exported(paths[key], lo, obs).values()
        torch.testing.assert_close(out[4], manual, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="cooperative variants"):
        TrainConfig.from_settings(variant="unified", model=ModelConfig(arm_fk_orientation=True)).validate()
    with pytest.raises(ValueError, match="needs --arm-fk-orientation"):
        TrainConfig.from_settings(model=ModelConfig(arm_orientation_error=True)).validate()
    if error:
        from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots

        r11 = block_slots(ARM_OBS_LAYOUT)["ee_target_6d"].offset
        moved = obs.clone()
        moved[:, r11] = -moved[:, r11]  # another target orientation: only the error input sees it
        with torch.no_grad():
            f0, f1 = (ArmOrientationFK("go1_arx5", with_error=True)(o) for o in (obs, moved))
        assert torch.equal(f0[:, :6], f1[:, :6]) and not torch.allclose(f0[:, 6:], f1[:, 6:])


def _rot(six: torch.Tensor) -> np.ndarray:
    """Rotation matrices [B, 3, 3] (numpy) from exact 6D rotation columns [B, 6]: third column = cross."""
    a, b = six[:, :3].double().numpy(), six[:, 3:].double().numpy()
    return np.stack([a, b, np.cross(a, b)], axis=2)


def test_orientation_error_is_the_rotation_from_the_ee_to_the_target() -> None:
    """On a stepped randomized robot with random targets, the error input (v, c) equals scipy's rotation from the
    simulated EE orientation to the target's (yaw frame): v = sin(theta) * axis, c = cos(theta), and theta is the
    evaluation's zeta (metrics.quat_geodesic_distance) between the two; a target at the EE's own orientation gives
    v = 0, c = 1."""
    from scipy.spatial.transform import Rotation

    from duetwarp.tables import metrics as M
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots

    env = DuetEnv("go1_arx5", 16, device="cpu", stage=2, cfg=EnvConfig().replace(seed=5, randomize=True))
    v = env.torch()
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        v.leg_actions.copy_(0.3 * torch.randn(16, 12, generator=g))
        v.arm_actions.copy_(3.0 * torch.randn(16, 8, generator=g))
        env.step()
    obs = v.arm_obs.clone()
    f = ArmOrientationFK("go1_arx5", with_error=True)(obs)
    t = block_slots(ARM_OBS_LAYOUT)["ee_target_6d"].offset
    R_tgt, R_ee = _rot(obs[:, t:t + 6]), _rot(_ee_6d(env))
    E = Rotation.from_matrix(R_tgt @ np.transpose(R_ee, (0, 2, 1)))
    theta = E.magnitude()
    assert theta.min() < 1.0 < theta.max() and theta.max() < np.pi - 0.05  # a spread of errors, axis well defined
    axis = E.as_rotvec() / theta[:, None]
    np.testing.assert_allclose(f[:, 6:9].numpy(), np.sin(theta)[:, None] * axis, atol=5e-5)
    np.testing.assert_allclose(f[:, 9].numpy(), np.cos(theta), atol=5e-5)
    zeta = M.quat_geodesic_distance(Rotation.from_matrix(R_tgt).as_quat(), Rotation.from_matrix(R_ee).as_quat())
    np.testing.assert_allclose(np.arccos(np.clip(f[:, 9].double().numpy(), -1, 1)), zeta, atol=2e-3)
    own = obs.clone()
    own[:, t:t + 6] = f[:, :6]  # the target is where the EE points now
    f_own = ArmOrientationFK("go1_arx5", with_error=True)(own)
    assert f_own[:, 6:9].abs().max() < 1e-5 and (f_own[:, 9] - 1.0).abs().max() < 1e-5


def test_init_from_a_checkpoint_without_the_fk_input_widens_its_arm_actor(tmp_path: Path) -> None:
    """--init-from a lean checkpoint trained without the FK input, into a run with it: the arm actor's first layer
    gets 6 zero input columns (so its actions equal the checkpoint's at the start, whatever the FK feature says),
    every other weight and the optimizer moments of the old columns carry over unchanged, the new columns' second
    moments are their row's mean, training then moves the new columns, the saved run reloads as an FK policy, and
    continuing an FK checkpoint without the flag is a one-line CheckpointError."""
    from duetwarp.checkpoint import CheckpointError

    base = dict(device="cpu", tensorboard=False, seed=0, stage1_iterations=0, randomize=False,
                variant="cooperated")
    src = Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "src"), stage2_iterations=2, **base),
                 quiet=True)
    lean_path = src.learn().parent / "lean.pt"
    lean = load_checkpoint(lean_path)
    fk_cfg = dict(num_envs=8, stage2_iterations=4, init_from=str(lean_path), model=ModelConfig(arm_fk_orientation=True),
                  **base)
    cont = Runner(TrainConfig.from_settings(run_dir=str(tmp_path / "fk"), **fk_cfg), quiet=True)
    old_arm, new_arm = src.alg.arm.actor_critic, cont.alg.arm.actor_critic
    W_old, W_new = old_arm.actor[0].weight, new_arm.actor[0].weight
    A = DuetEnv.ARM_OBS_DIM
    assert W_new.shape == (W_old.shape[0], A + 6)
    assert torch.equal(W_new[:, :A], W_old) and torch.count_nonzero(W_new[:, A:]) == 0
    old_p, new_p = dict(old_arm.named_parameters()), dict(new_arm.named_parameters())
    assert all(torch.equal(old_p[n], new_p[n]) for n in old_p if n != "actor.0.weight")
    k = [n for n, _ in new_arm.named_parameters()].index("actor.0.weight")
    so, sn = src.alg.arm.optimizer.state_dict()["state"][k], cont.alg.arm.optimizer.state_dict()["state"][k]
    assert torch.equal(sn["exp_avg"][:, :A], so["exp_avg"]) and torch.count_nonzero(sn["exp_avg"][:, A:]) == 0
    assert torch.equal(sn["exp_avg_sq"][:, :A], so["exp_avg_sq"])
    row_mean = so["exp_avg_sq"].mean(dim=1, keepdim=True)
    torch.testing.assert_close(sn["exp_avg_sq"][:, A:], row_mean.expand(-1, 6), rtol=1e-6, atol=0)
    obs = cont.views.arm_obs.clone()
    assert ArmOrientationFK("go1_arx5")(obs).abs().max() > 0.1  # the new input is not zero: its weights must be
    with torch.no_grad():
        torch.testing.assert_close(new_arm.act_inference(obs), old_arm.act_inference(obs), atol=1e-6, rtol=0)
    out = cont.learn()
    assert torch.count_nonzero(new_arm.actor[0].weight[:, A:]) > 0  # training uses the new input
    ck = load_checkpoint(out)
    assert ck["iteration"] == lean["iteration"] + 2 and ck["config"]["model"]["arm_fk_orientation"] is True
    again = load_policies(ck).arm.actor_critic
    assert again.actor[0].in_features == A + 6
    with pytest.raises(CheckpointError, match="--arm-fk-orientation"):
        Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "back"), stage2_iterations=8,
                           init_from=str(out.parent / "lean.pt"), **base), quiet=True)
    # an exact --resume needs the same actor: both mismatches are one-line errors before the env is built
    with pytest.raises(CheckpointError, match="feeds its arm actor the FK orientation"):
        Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "back"), stage2_iterations=8,
                                         resume=str(out), **base), quiet=True)
    with pytest.raises(CheckpointError, match="trained without --arm-fk-orientation"):
        Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "back"), stage2_iterations=8,
                           resume=str(lean_path.parent / "latest.pt"), model=ModelConfig(arm_fk_orientation=True),
                           **base), quiet=True)


@pytest.mark.parametrize("added,position", [("error", False), ("error", True), ("target_angles", True)])
def test_init_from_an_fk_checkpoint_adds_a_derived_input_zero_weighted(tmp_path: Path, added: str,
                                                                       position: bool) -> None:
    """--init-from a checkpoint with the FK input (and with position=True the FK position too, the original
    recipe's arm) into a run with one more derived input: the orientation error gets 4 zero columns right after the
    6 FK orientation ones, before the 3 position ones; the target's included angles 3 zero columns at the end (where
    ArmOrientationFK puts each; same actions at the start, old columns unchanged); training moves them; and leaving
    the input out when continuing such a checkpoint, or adding it on an exact --resume, is a one-line
    CheckpointError."""
    from duetwarp.checkpoint import CheckpointError

    flag, field = {"error": ("--arm-orientation-error", "arm_orientation_error"),
                   "target_angles": ("--arm-target-angles", "arm_target_angles")}[added]
    base = dict(device="cpu", tensorboard=False, seed=0, stage1_iterations=0, randomize=False, variant="cooperated")
    fk = ModelConfig(arm_fk_orientation=True, arm_fk_position=position)
    src = Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "src"), stage2_iterations=2,
                                           model=fk, **base),
                 quiet=True)
    lean_path = src.learn().parent / "lean.pt"
    both = ModelConfig(arm_fk_orientation=True, arm_fk_position=position, **{field: True})
    cont = Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "err"), stage2_iterations=4,
                              init_from=str(lean_path), model=both, **base), quiet=True)
    W_old, W_new = src.alg.arm.actor_critic.actor[0].weight, cont.alg.arm.actor_critic.actor[0].weight
    width = {"error": 4, "target_angles": 3}[added]
    A = DuetEnv.ARM_OBS_DIM + 6 + (3 * position if added == "target_angles" else 0)  # the new block's first column
    assert W_new.shape == (W_old.shape[0], W_old.shape[1] + width)
    assert torch.equal(W_new[:, :A], W_old[:, :A]) and torch.equal(W_new[:, A + width:], W_old[:, A:])
    assert torch.count_nonzero(W_new[:, A:A + width]) == 0
    obs = cont.views.arm_obs.clone()
    feats = ArmOrientationFK("go1_arx5", with_error=added == "error", with_position=position,
                             with_target_angles=added == "target_angles")(obs)
    assert feats[:, A - DuetEnv.ARM_OBS_DIM:].abs().max() > 0.1
    with torch.no_grad():
        torch.testing.assert_close(cont.alg.arm.act_inference(obs), src.alg.arm.act_inference(obs), atol=1e-6,
                                   rtol=0)
    out = cont.learn()
    assert torch.count_nonzero(cont.alg.arm.actor_critic.actor[0].weight[:, A:A + width]) > 0
    assert load_checkpoint(out)["config"]["model"][field] is True
    with pytest.raises(CheckpointError, match=f"continue it with {flag}"):
        Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "back"), stage2_iterations=8,
                           init_from=str(out.parent / "lean.pt"), model=fk, **base), quiet=True)
    with pytest.raises(CheckpointError, match=f"trained without {flag}"):
        Runner(TrainConfig.from_settings(num_envs=8, run_dir=str(tmp_path / "back"), stage2_iterations=8,
                           resume=str(lean_path.parent / "latest.pt"), model=both, **base), quiet=True)


def test_target_angles_are_the_targets_included_angles() -> None:
    """The target-angles feature of ArmOrientationFK is the target's included angles (metrics.included_angles of
    its quaternion, the reward's coordinates) for random targets written into the ee_target_6d block, after the
    other features (which it leaves unchanged); it needs the FK orientation input."""
    from scipy.spatial.transform import Rotation

    from duetwarp.tables import metrics as M
    from duetwarp.tables.obs_layout import ARM_OBS_LAYOUT, block_slots

    n = 64
    rot = Rotation.random(n, random_state=7)
    m = rot.as_matrix()
    obs = torch.randn(n, DuetEnv.ARM_OBS_DIM, generator=torch.Generator().manual_seed(2)) * 0.3
    t = block_slots(ARM_OBS_LAYOUT)["ee_target_6d"].offset
    obs[:, t:t + 6] = torch.as_tensor(np.concatenate([m[:, :, 0], m[:, :, 1]], axis=1), dtype=torch.float32)
    out = ArmOrientationFK("go1_arx5", with_error=True, with_position=True, with_target_angles=True)(obs)
    assert out.shape == (n, 6 + 4 + 3 + 3)
    np.testing.assert_allclose(out[:, 13:].numpy(), M.included_angles(rot.as_quat()), atol=2e-5)
    torch.testing.assert_close(out[:, :13], ArmOrientationFK("go1_arx5", with_error=True, with_position=True)(obs))
    with pytest.raises(ValueError, match="--arm-target-angles needs --arm-fk-orientation"):
        TrainConfig.from_settings(model=ModelConfig(arm_target_angles=True)).validate()


@pytest.mark.parametrize("robot", ["go1_arx5", "a1_arx5"])
def test_fk_position_equals_the_simulated_ee_point(robot: str) -> None:
    """With the position part, the FK of the arm observation gives the EE point (the EE body's origin + ee_offset in
    its frame) relative to the trunk origin in the yaw-only frame [m], as the physics engine has it, after random
    actions on a randomized robot; A1's 3 cm forward arm mount shows in it."""
    from scipy.spatial.transform import Rotation

    from duetwarp.tables.obs_layout import BASE_STATE_COLUMNS

    n = 12
    env = DuetEnv(robot, n, device="cpu", stage=2, cfg=EnvConfig().replace(seed=5, randomize=True))
    v = env.torch()
    g = torch.Generator().manual_seed(1)
    for _ in range(30):
        v.leg_actions.copy_(0.3 * torch.randn(n, 12, generator=g))
        v.arm_actions.copy_(3.0 * torch.randn(n, 8, generator=g))
        env.step()
    fk = ArmOrientationFK(robot, with_error=True, with_position=True)
    out = fk(v.arm_obs.clone())
    assert out.shape == (n, 13)
    bq = env.sim.state_0.body_q.numpy().reshape(n, -1, 7)
    idx = env.index
    ee = bq[:, int(idx.ee_body)]
    spec = env.spec
    p_ee = ee[:, :3] + Rotation.from_quat(ee[:, 3:7]).apply(np.asarray(spec.ee_offset))
    bs = env.base_state.numpy()
    c = {k: i for i, k in enumerate(BASE_STATE_COLUMNS)}
    rel = p_ee - bs[:, [c["x"], c["y"], c["z"]]]
    want = Rotation.from_euler("z", bs[:, c["yaw"]][:, None]).inv().apply(rel)
    assert np.std(want, axis=0).min() > 0.02  # the poses really differ
    np.testing.assert_allclose(out[:, 10:].numpy(), want, atol=5e-5)
    # the orientation part is unchanged by the position option
    torch.testing.assert_close(out[:, :10], ArmOrientationFK(robot, with_error=True)(v.arm_obs.clone()))


def test_original_recipe_inputs_export_and_reload(tmp_path: Path) -> None:
    """A policy with the original recipe's inputs (arm: FK orientation + position; loco: the EE target), and the
    target's included angles, saves, reloads and exports (DeployPolicy, TorchScript, ONNX) to the in-process
    policies' leg and arm actions."""
    from duetwarp.learning.policy_io import loco_input

    cfg = TrainConfig.from_settings(num_envs=8, device="cpu", run_dir=str(tmp_path / "run"), tensorboard=False, seed=0,
                      stage1_iterations=0, stage2_iterations=1, variant="cooperated", randomize=False,
                      model=ModelConfig(arm_fk_orientation=True, arm_fk_position=True, loco_ee_target=True,
                                        arm_target_angles=True))
    r = Runner(cfg, quiet=True)
    assert r.alg.arm.actor_critic.actor[0].in_features == DuetEnv.ARM_OBS_DIM + 12
    assert r.alg.loco.actor_critic.actor[0].in_features == DuetEnv.LOCO_OBS_DIM + 9
    r.iterate()
    path = r.save(tmp_path / "orig.pt")
    lo, ao = r.views.loco_obs.clone(), r.views.arm_obs.clone()
    with torch.no_grad():
        legs = r.alg.loco.act_inference(loco_input(lo, ao, True))
        arm = r.alg.arm.act_inference(ao)
        back = load_policies(load_checkpoint(path))
        torch.testing.assert_close(back.loco.act_inference(loco_input(lo, ao, True)), legs)
        torch.testing.assert_close(back.arm.act_inference(ao), arm)
        deploy, _ = E.load_deploy_policy(path)
        out = deploy(lo, ao)
        torch.testing.assert_close(out[3], legs, atol=1e-5, rtol=0)
        torch.testing.assert_close(out[4], arm, atol=1e-5, rtol=0)
    paths = E.export(path, tmp_path / "exp", verify=True)
    for key in ("onnx", "torchscript"):
        (res,) = E.run_exported(paths[key], lo, ao).values()
        torch.testing.assert_close(res[3], legs, atol=1e-4, rtol=0)
        torch.testing.assert_close(res[4], arm, atol=1e-4, rtol=0)


def test_widen_learner_state_inserts_zero_columns_between_trained_ones() -> None:
    """widen_learner_state with insert=[(at, count), ...]: the trained columns keep their weights and Adam moments in
    order, each inserted block is zero-weighted with a zero first moment and its row's mean second moment, in the
    place asked (numbered in the trained layer), and a width that does not add up is a ValueError."""
    from duetwarp.ppo.arm_fk import widen_learner_state
    from duetwarp.ppo.models import ActorCritic

    old = ActorCritic(5, 5, 2, hidden=(4,))
    new = ActorCritic(5 + 3, 5, 2, hidden=(4,))
    opt = torch.optim.Adam(old.parameters(), lr=1e-3)
    x = torch.randn(16, 5)
    old.act_inference(x).square().sum().backward()
    opt.step()
    W = old.actor[0].weight.detach().clone()
    k = [n for n, _ in old.named_parameters()].index("actor.0.weight")
    state = {"model": old.state_dict(), "optimizer": opt.state_dict()}
    out = widen_learner_state(state, new, insert=[(4, 1), (2, 2)])  # two blocks, given out of order
    W2 = out["model"]["actor.0.weight"]
    assert W2.shape == (4, 8)
    trained, fresh = [0, 1, 4, 5, 7], [2, 3, 6]  # old columns 0 1 | new new | 2 3 | new | 4
    assert torch.equal(W2[:, trained], W) and torch.count_nonzero(W2[:, fresh]) == 0
    m, v = opt.state_dict()["state"][k]["exp_avg"], opt.state_dict()["state"][k]["exp_avg_sq"]
    m2, v2 = out["optimizer"]["state"][k]["exp_avg"], out["optimizer"]["state"][k]["exp_avg_sq"]
    assert torch.equal(m2[:, trained], m) and torch.count_nonzero(m2[:, fresh]) == 0
    assert torch.equal(v2[:, trained], v)
    torch.testing.assert_close(v2[:, fresh], v.mean(dim=1, keepdim=True).expand(-1, 3))
    new.load_state_dict(out["model"])
    xn = torch.cat([x[:, :2], torch.randn(16, 2), x[:, 2:4], torch.randn(16, 1), x[:, 4:]], dim=1)
    with torch.no_grad():
        torch.testing.assert_close(new.act_inference(xn), old.act_inference(x))
    with pytest.raises(ValueError, match="does not give the target's"):
        widen_learner_state(state, new, insert=[(2, 2)])
    with pytest.raises(ValueError, match="cannot insert"):
        widen_learner_state(state, new, insert=[(6, 3)])

