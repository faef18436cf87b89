"""Humanoid data with joints the PD holds still: normalisation, training and the MPC stay
finite and sane (H1, 45-dim state, and G1, 53-dim: the walking policies drive the legs
only). G1 runs with Menagerie's stiff gains (spec ``g1``), which stand on the PD alone; the
suites' ``g1_isaaclab`` gains do not (robots fall within these 60 steps, measured), and
both specs have the same joints, state layout and held-joint targets."""

from __future__ import annotations

import pathlib

import pytest
import torch
from tensordict import TensorDict

from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.data.dataset import STD_FLOOR
from tkoop.envs import LeggedEnv
from tkoop.methods import MethodConfig, build_loss, build_model, dataset_statistics
from tkoop.tracking import model_controller
from tkoop.training import TrainConfig, train_world_model

ROBOTS, STEPS = 8, 60
HUMANOIDS = {"h1": (45, 19), "g1": (53, 23)}  # state dim (2 J + 7), joints
HELD = ("shoulder", "elbow", "wrist", "torso", "waist")  # joints the policies leave to the PD


def _standing_data(path: pathlib.Path, robot: str
                   ) -> tuple[TrajectoryDataset, LeggedEnv, list[int]]:
    """A humanoid on the PD: leg targets jittered around the pose, arms, waist or torso held
    at q0."""
    env = LeggedEnv(robot, num_envs=ROBOTS, seed=0)
    spec = env.spec
    held = [i for i, name in enumerate(spec.joints) if any(part in name for part in HELD)]
    legs = [i for i in range(len(spec.joints)) if i not in held]
    q0 = torch.tensor(spec.default_pose, dtype=torch.float32)
    generator = torch.Generator().manual_seed(0)
    td = env.reset()
    states, actions = [], []
    for _ in range(STEPS):
        action = q0.expand(ROBOTS, -1).clone()
        action[:, legs] += 0.05 * torch.randn(ROBOTS, len(legs), generator=generator)
        states.append(td["state"])
        actions.append(action)
        td = env.step(td.set("action", action))["next"]
    rows = TensorDict(state=torch.stack(states, 1), action=torch.stack(actions, 1),
                      command=torch.zeros(ROBOTS, STEPS, 4), batch_size=[ROBOTS, STEPS])
    assert not td["done"].any(), f"a {robot} fell on the PD: the data would not be standing"
    meta = DatasetMeta(kind="initial", robot=robot, terrain="flat",
                       state_layout=env.layout.to_dict(), action_dim=len(spec.joints), seed=0)
    dataset = TrajectoryDataset.create(path, meta, rows[0, 0], capacity=rows.numel())
    dataset.extend(rows)
    return dataset, env, held


@pytest.mark.parametrize("robot", sorted(HUMANOIDS))
def test_held_joints_get_the_floor_not_a_blow_up(tmp_path: pathlib.Path, robot: str) -> None:
    dataset, env, held = _standing_data(tmp_path / robot, robot)
    assert (env.layout.dim, len(env.spec.joints)) == HUMANOIDS[robot]  # no orientation in x
    state = dataset.rows.get("state").double()
    raw = state.std(0)
    # what the PD does (measured): the held joints move a fraction of a milliradian to a few
    # (reaction to the legs), far less than the legs; their targets never change
    joint_pos = slice(0, len(env.spec.joints))
    legs = [i for i in range(len(env.spec.joints)) if i not in held]
    assert raw[joint_pos][held].median() < 0.1 * raw[joint_pos][legs].median()
    assert raw[joint_pos][held].min() < STD_FLOOR
    assert torch.equal(dataset.rows.get("action")[:, held].double().std(0),
                       torch.zeros(len(held), dtype=torch.float64))
    stats = dataset_statistics(dataset)
    # the floor binds only where a dimension varies less than it; the rest are untouched
    torch.testing.assert_close(stats["state_std"], raw.clamp_min(STD_FLOOR).float())
    assert (raw > STD_FLOOR).sum() > 30
    # constant targets: their std is the floor (was 1e-6: a sampled arm target 0.1 rad off
    # its default entered NNDM as 1e5 normalised units)
    torch.testing.assert_close(stats["action_std"][held], torch.full((len(held),), STD_FLOOR))
    # a 1 mrad error on any joint is at most one normalised unit
    assert (1e-3 / stats["state_std"][joint_pos]).max() <= 1.0 + 1e-6
    _, stored_std = dataset.update_statistics()  # the statistics stored with the dataset
    torch.testing.assert_close(stored_std, stats["state_std"])
    # the humanoid suites' floor, R-hat's noise std: a reference perturbed by its
    # U(-0.05, 0.05) noise stays within sqrt(3) normalised units of it on every dimension
    noise_std = 0.05 / 3 ** 0.5
    raised = dataset_statistics(dataset, state_std_floor=noise_std)["state_std"]
    torch.testing.assert_close(raised, raw.clamp_min(noise_std).float())
    assert (0.05 / raised).max() <= 3 ** 0.5 + 1e-5
    assert (raised[joint_pos][held] == torch.tensor(noise_std, dtype=torch.float32)).any()
    env.close()


@pytest.mark.parametrize("robot", sorted(HUMANOIDS))
def test_training_and_the_mpc_stay_finite_on_held_joints(tmp_path: pathlib.Path,
                                                         robot: str) -> None:
    dataset, env, held = _standing_data(tmp_path / robot, robot)
    cfg = MethodConfig(latent_dim=60, hidden=32, blocks=1)
    stats = dataset_statistics(dataset)
    horizon = env.spec.horizon  # Table 5: 24 for H1, 16 for G1
    assert horizon == {"h1": 24, "g1": 16}[robot]
    result = train_world_model(
        lambda: build_model("incremental", *HUMANOIDS[robot], cfg, stats),
        lambda model: build_loss("incremental", model, cfg), dataset, horizon,
        TrainConfig(epochs=2, batch_size=16, minibatches_per_epoch=10), progress=False)
    losses = [h["loss"] for h in result.history]
    assert all(torch.isfinite(torch.tensor(losses))) and losses[-1] < losses[0]
    model = result.model.eval()
    u_min, u_max = torch.as_tensor(env.robot.u_min), torch.as_tensor(env.robot.u_max)
    controller = model_controller("incremental", model, u_min, u_max, horizon, Q=1.0, R=1e-3)
    rows = dataset.rows
    start = rows.get("state")[rows.get("step") == 0]
    window = torch.stack([rows.get("state")[rows.get("traj_id") == i][1:horizon + 1]
                          for i in range(ROBOTS)])
    actions = rows.get("action").reshape(ROBOTS, STEPS, -1)
    # the authors' box: each reference's own action range, a point for the held joints
    td = TensorDict(state=start, reference=window, action_low=actions.amin(1),
                    action_high=actions.amax(1), batch_size=[ROBOTS])
    action = controller(td)
    assert torch.isfinite(action).all()
    q0 = torch.tensor(env.spec.default_pose)
    torch.testing.assert_close(action[:, held], q0[held].expand(ROBOTS, -1), atol=1e-5, rtol=0)
    assert (action >= td["action_low"] - 1e-5).all() and (action <= td["action_high"] + 1e-5).all()
    # the joint-range box leaves the held joints free: still finite and inside the range
    action = controller(TensorDict(state=start, reference=window, batch_size=[ROBOTS]))
    assert torch.isfinite(action).all()
    assert (action >= u_min - 1e-5).all() and (action <= u_max + 1e-5).all()
    env.close()
