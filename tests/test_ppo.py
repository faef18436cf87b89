"""The PPO recipe at tiny scale: it learns, it resumes exactly after SIGKILL, and its parts."""

from __future__ import annotations

import csv
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
from recipe_modules import recipe_module
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tkoop import TkoopConfigError
from tkoop.policies import RunningNorm, gaussian_kl
from tkoop.rl import load_checkpoint
from tkoop.rl.ppo import adapt_learning_rate, evaluate_walking, load_walking_policy, make_env

ROOT = pathlib.Path(__file__).resolve().parents[1]
TRAIN = ROOT / "recipes" / "ppo" / "train.py"
# every reward term off but the posture one: a return that tiny runs can improve (the
# velocity-tracking return of the full task plateaus for millions of steps first)
POSTURE_ONLY = [f"env.reward.weights.{k}=0" for k in (
    "track_lin_vel_xy_exp", "track_ang_vel_z_exp", "lin_vel_z_l2", "ang_vel_xy_l2",
    "flat_orientation_l2", "dof_torques_l2", "dof_acc_l2", "action_rate_l2")] + [
    "env.reward.weights.pose_deviation_l2=-1.0", "env.reward.clip_nonnegative=false"]


def _command(run_dir: pathlib.Path, num_envs: int, iterations: int, *extra: str) -> list[str]:
    return [sys.executable, str(TRAIN), f"env.num_envs={num_envs}",
            f"collector.total_frames={num_envs * 24 * iterations}",
            f"checkpoint.dir={run_dir}", "logger.backend=", "threads=1",
            f"hydra.run.dir={run_dir}/hydra", *extra]


def _history(run_dir: pathlib.Path) -> list[dict]:
    with open(run_dir / "history.csv") as handle:
        return list(csv.DictReader(handle))


def test_tiny_run_improves_the_return(tmp_path: pathlib.Path) -> None:
    run_dir = tmp_path / "ppo"
    subprocess.run(_command(run_dir, 32, 10, "loss.entropy_coeff=0", "checkpoint.interval=5",
                            *POSTURE_ONLY), check=True, capture_output=True)
    rewards = [float(r["reward_per_step"]) for r in _history(run_dir)]
    assert len(rewards) == 10
    first, last = rewards[0], sum(rewards[-3:]) / 3
    assert last > first + 0.1 * abs(first), rewards  # posture penalty down by > 10 %
    for name in ("policy.pt", "last.pt", "learning_curve.png", "history.csv"):
        assert (run_dir / name).is_file()
    actor, blob = load_walking_policy(str(run_dir / "policy.pt"))
    assert blob["iterations"] == 10
    env = make_env(blob["config"]["env"], num_envs=4, resample_interval_s=None)
    result = evaluate_walking(actor, env, steps=20)
    env.close()
    assert result["robots"] == 4
    # a hand-rolled rollout of the same seed: |v_x error| pooled over the robot-steps
    # before each robot's fall
    twin = make_env(blob["config"]["env"], num_envs=4, resample_interval_s=None)
    twin.set_seed(12345)
    td, alive, error, steps = twin.reset(), torch.ones(4, dtype=torch.bool), 0.0, 0
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(20):
            td = twin.step(actor(td))["next"]
            alive &= ~td["terminated"].squeeze(-1)
            error += float((td["command"][alive, 0] - td["observation"][alive, 0]).abs().sum())
            steps += int(alive.sum())
            td = TensorDict(observation=td["observation"], batch_size=td.batch_size)
    twin.close()
    assert result["vx_mae"] == pytest.approx(error / steps, rel=1e-5)
    assert result["survival_rate"] == float(alive.float().mean())
    for name in ("survival_rate", "vx_mae", "vy_mae", "yaw_rate_mae"):
        low, high = result[f"{name}_ci"]
        assert low <= result[name] <= high, name
    # the bins of the commanded v_x partition the robots and pool back to vx_mae
    bins = result["vx_by_command"]
    assert sum(b["robots"] for b in bins) == 4
    assert sum(b["survivors"] for b in bins) == int(alive.sum())
    assert sum(b["robot_steps"] for b in bins) == steps
    assert sum(b["vx_mae"] * b["robot_steps"] for b in bins) == pytest.approx(error, rel=1e-5)
    for b in bins:
        assert b["bin"][0] <= b["command_vx"] <= b["bin"][1]
        assert b["bin"][1] - b["bin"][0] == pytest.approx(0.4)


def test_sigkill_then_resume_ends_like_an_uninterrupted_run(tmp_path: pathlib.Path) -> None:
    """Resumed in its own dir, or from its last.pt alone in a fresh dir (the next sitting's
    checkout, ``checkpoint.resume_from``): both end like the uninterrupted run."""
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    # a command curriculum that widens after every iteration: its state must resume too
    args = ("checkpoint.interval=2",
            "env.command_curriculum={start:0.3,step:0.1,threshold:0.001}")
    subprocess.run(_command(straight, 16, 6, *args), check=True, capture_output=True)
    shares = [float(row["command_share"]) for row in _history(straight)]
    assert shares == pytest.approx([0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    process = subprocess.Popen(_command(killed, 16, 6, *args), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:  # kill it once the iteration-2 checkpoint exists
        if (killed / "last.pt").is_file() and load_checkpoint(killed / "last.pt")["iteration"] >= 2:
            break
        time.sleep(0.2)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert load_checkpoint(killed / "last.pt")["iteration"] < 6  # it really stopped early
    carried = tmp_path / "committed" / "last.pt"  # what a sitting keeps: last.pt alone
    carried.parent.mkdir()
    shutil.copyfile(killed / "last.pt", carried)
    subprocess.run(_command(killed, 16, 6, *args), check=True, capture_output=True)
    fresh = tmp_path / "fresh-checkout"  # the next sitting: checkpoint.resume_from
    subprocess.run(_command(fresh, 16, 6, *args, f"checkpoint.resume_from={carried}"),
                   check=True, capture_output=True)
    a = load_checkpoint(straight / "policy.pt")["actor"]
    for resumed in (killed, fresh):
        b = load_checkpoint(resumed / "policy.pt")["actor"]
        for key in a.keys():
            assert torch.equal(a[key], b[key]), (resumed.name, key)
        assert _history(straight) == _history(resumed)
    missing = subprocess.run(_command(tmp_path / "other", 16, 6, *args,
                                      f"checkpoint.resume_from={tmp_path}/none.pt"),
                             check=False, capture_output=True, text=True)
    assert missing.returncode != 0 and "does not exist" in missing.stderr


def test_running_norm_matches_the_batch_statistics() -> None:
    norm = RunningNorm(3)
    data = torch.randn(1000, 3) * torch.tensor([1.0, 10.0, 0.1]) + torch.tensor([5.0, -2, 0])
    for chunk in data.split(137):
        norm.update(chunk)
    torch.testing.assert_close(norm.mean, data.mean(0), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False), rtol=1e-4, atol=1e-6)
    assert norm(torch.full((1, 3), 1e6)).max() == 5.0  # clipped


def test_gaussian_kl_against_torch_distributions() -> None:
    loc0, loc1 = torch.randn(64, 12), torch.randn(64, 12)
    s0, s1 = torch.rand(64, 12) + 0.1, torch.rand(64, 12) + 0.1
    expected = torch.distributions.kl_divergence(torch.distributions.Normal(loc0, s0),
                                                 torch.distributions.Normal(loc1, s1))
    torch.testing.assert_close(gaussian_kl(loc0, s0, loc1, s1), expected.sum(-1).mean())


def test_update_kl_leaves_out_the_mirror_images() -> None:
    """The adaptive lr's KL over an augmented minibatch: over the collected rows only, so an
    actor that has not moved gives 0, while the KL over the whole batch measures the random
    actor's asymmetry on the mirror images (above the 2 desired_kl = 0.02 that lowers the
    rate); once the actor moves, the KL of the collected rows by torch.distributions."""
    from tkoop.envs.gait import GaitConfig
    from tkoop.policies import make_walking_actor_critic
    from tkoop.rl.ppo import update_kl
    from tkoop.rl.symmetry import RobotMirror
    from tkoop.tracking import make_tracking_env

    env = make_tracking_env("h1", 1, steps=5)
    env.cfg.gait = GaitConfig()
    mirror, q0 = RobotMirror.of(env), env.spec.default_pose
    env.close()
    obs_dim = 12 + 3 * 19 + 2
    torch.manual_seed(0)
    actor, _, _ = make_walking_actor_critic(obs_dim, q0, init_std=0.08)
    with torch.no_grad():
        batch = actor(TensorDict(observation=torch.randn(128, obs_dim), batch_size=[128]))
    augmented = torch.cat([batch, mirror.batch(batch)])
    assert update_kl(actor, augmented, 128) == pytest.approx(0.0, abs=1e-6)
    with torch.no_grad():
        new = actor.get_dist(augmented.select("observation")).base_dist
    whole = float(gaussian_kl(augmented["loc"], augmented["scale"], new.loc, new.scale))
    assert whole > 0.02, whole  # measured: 14.9
    with torch.no_grad():
        for parameter in actor.parameters():
            parameter.add_(1e-3 * torch.randn_like(parameter))
        moved = actor.get_dist(batch.select("observation")).base_dist
    expected = torch.distributions.kl_divergence(
        torch.distributions.Normal(batch["loc"], batch["scale"]), moved).sum(-1).mean()
    assert float(expected) > 1e-4
    assert update_kl(actor, augmented, 128) == pytest.approx(float(expected), rel=1e-4)  # float32


@pytest.mark.parametrize("kl,expected", [(0.05, 1e-3 / 1.5), (0.001, 1.5e-3), (0.01, 1e-3)])
def test_adaptive_learning_rate(kl: float, expected: float) -> None:
    assert adapt_learning_rate(1e-3, kl, 0.01, 1e-5, 1e-2) == pytest.approx(expected)
    assert adapt_learning_rate(1e-2, 0.0001, 0.01, 1e-5, 1e-2) == 1e-2  # capped


def test_legs_only_actor_holds_the_other_joints_at_q0() -> None:
    """H1 with the actor on the legs: the held joints' targets are q0, and their terms of
    the log probability do not depend on the parameters (they cancel in PPO's ratio)."""
    from tkoop.policies import controlled_joints, make_walking_actor_critic
    from tkoop.robots import get_robot_spec

    spec = get_robot_spec("h1")
    legs = controlled_joints(spec.joints, ["hip", "knee", "ankle"])
    assert len(legs) == 10 and len(spec.joints) == 19  # unitree_rl_gym's 10 H1 actions
    held = [i for i in range(19) if i not in legs]
    q0 = torch.tensor(spec.default_pose)
    torch.manual_seed(0)
    a, _, _ = make_walking_actor_critic(40, spec.default_pose, controlled=legs)
    b, _, _ = make_walking_actor_critic(40, spec.default_pose, controlled=legs)
    assert a.module[0].module.body[-1].out_features == 10
    from tensordict import TensorDict

    obs = torch.randn(64, 40)
    out = a(TensorDict(observation=obs, batch_size=[64]))
    assert out["action"].shape == (64, 19)
    torch.testing.assert_close(out["loc"][:, held], q0[held].expand(64, -1))
    assert (out["action"][:, held] - q0[held]).abs().max() < 1e-4  # 1e-6 rad spread
    # log pi_a(u) - log pi_b(u) equals the same difference over the legs alone
    u = out["action"].detach()

    def log_prob(actor, joints) -> torch.Tensor:
        td = actor.module[0](TensorDict(observation=obs, batch_size=[64]))
        return torch.distributions.Normal(td["loc"][:, joints], td["scale"][:, joints]).log_prob(
            u[:, joints]).sum(-1)

    full = a.get_dist(TensorDict(observation=obs, batch_size=[64])).log_prob(u) - \
        b.get_dist(TensorDict(observation=obs, batch_size=[64])).log_prob(u)
    torch.testing.assert_close(full, log_prob(a, legs) - log_prob(b, legs), rtol=1e-5, atol=1e-4)
    with pytest.raises(TkoopConfigError, match="no joint matches"):
        controlled_joints(spec.joints, ["wing"])


def test_legs_only_policy_trains_and_reloads(tmp_path: pathlib.Path) -> None:
    """The flat-h1 config (legs-only actor, gait clock and its rewards, symmetry) for two
    iterations."""
    run_dir = tmp_path / "ppo-h1"
    command = _command(run_dir, 8, 2, "checkpoint.interval=1")
    subprocess.run([*command[:2], "--config-name", "flat-h1", *command[2:]], check=True,
                   capture_output=True)
    actor, blob = load_walking_policy(str(run_dir / "policy.pt"))
    env = make_env(blob["config"]["env"], num_envs=4, resample_interval_s=None)
    td = actor(env.reset())
    assert td["observation"].shape[-1] == 12 + 3 * 19 + 2  # the clock's sin and cos
    history = _history(run_dir)
    assert any("gait_contact" in column for column in history[0])  # logged reward term
    # the config's symmetry: augmented minibatches and a finite, positive mirror loss
    assert all(0 < float(row["loss_mirror"]) < 1 for row in history)
    # its curriculum: start 0.3, +0.1 by an iteration whose tracking term beats 0.8
    share = 0.3
    for row in history:
        if float(row["reward/track_lin_vel_xy_exp"]) > 0.8:
            share = min(1.0, share + 0.1)
        assert float(row["command_share"]) == pytest.approx(share)
    q0 = torch.tensor(env.spec.default_pose)
    arms = [i for i, n in enumerate(env.spec.joints) if "shoulder" in n or "elbow" in n]
    torch.testing.assert_close(td["loc"][:, arms], q0[arms].expand(4, -1))
    env.close()


def test_loss_state_of_an_older_checkpoint_resumes() -> None:
    """A training checkpoint written before the actor had its ``controlled`` buffer (the
    Flat-A1 run) loads into today's loss with every parameter equal; a checkpoint that lacks
    a real parameter is refused with the fix named."""
    from torchrl.objectives import ClipPPOLoss

    from tkoop.errors import TkoopDataError
    from tkoop.policies import make_walking_actor_critic
    from tkoop.rl.ppo import load_loss_state

    def loss(seed: int) -> ClipPPOLoss:
        torch.manual_seed(seed)
        actor, critic, _ = make_walking_actor_critic(12, [0.1] * 4, hidden=(8,))
        return ClipPPOLoss(actor, critic)

    old = {k: v for k, v in loss(0).state_dict().items() if not k.endswith(".controlled")}
    assert len(old) < len(loss(0).state_dict())  # the buffer is in today's loss state
    resumed = loss(1)
    load_loss_state(resumed, old)
    for key, value in resumed.state_dict().items():
        expected = torch.arange(4) if key.endswith(".controlled") else old[key]
        torch.testing.assert_close(value, expected)
    weight = next(k for k in old if k.endswith("weight"))
    with pytest.raises(TkoopDataError, match="resume with the config"):
        load_loss_state(loss(1), {k: v for k, v in old.items() if k != weight})


def test_critic_warm_up_leaves_the_fine_tuned_actor_in_place(tmp_path: pathlib.Path) -> None:
    """Fine-tuning the committed Go2 policy with two warm-up iterations out of two: every
    actor parameter equals the source's (its observation statistics still update) and the
    learning rate stays at its start (without the warm-up the first update moved the actor
    by KL 1.14 on rough ground)."""
    run_dir = tmp_path / "ppo-warm"
    source = ROOT / "checkpoints" / "ppo" / "flat-go2" / "policy.pt"
    subprocess.run(_command(run_dir, 8, 2, f"init_from={source}",
                            "loss.critic_warmup_iterations=2"), check=True, capture_output=True)
    tuned, _ = load_walking_policy(str(run_dir / "policy.pt"))
    original, _ = load_walking_policy(str(source))
    for (name, a), (_, b) in zip(tuned.named_parameters(), original.named_parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    history = _history(run_dir)
    assert [float(r["lr"]) for r in history] == [1e-3, 1e-3]


def test_a_warm_up_with_the_mirror_loss_keeps_every_history_column(
        tmp_path: pathlib.Path) -> None:
    """Critic warm-up beside a mirror loss (Rough-G1's fine-tune): the warm-up rows have no
    loss_mirror, the later ones do; history.csv holds all rows with the column (empty while
    warming up). Once it was named from the first row only and the run died at its first
    checkpoint after the warm-up."""
    run_dir = tmp_path / "ppo-warm-mirror"
    source = ROOT / "checkpoints" / "ppo" / "flat-go2" / "policy.pt"
    subprocess.run(_command(run_dir, 8, 3, f"init_from={source}", "checkpoint.interval=3",
                            "loss.critic_warmup_iterations=1", "loss.symmetry.mirror_loss=0.1"),
                   check=True, capture_output=True)
    history = _history(run_dir)
    assert [r["iteration"] for r in history] == ["1", "2", "3"]
    assert history[0]["loss_mirror"] == ""
    assert all(0 < float(r["loss_mirror"]) < 1 for r in history[1:])
    assert float(history[0]["lr"]) == 1e-3  # the warm-up does not adapt the rate


@pytest.mark.parametrize("suite", ["flat-go2", "flat-h1", "flat-g1", "rough-g1"])
def test_the_committed_policy_stands_still_under_a_zero_command(suite: str) -> None:
    """``evaluate.py --standing``: every command zero, no heading controller; the committed
    policy keeps every robot up and drifts by less than 0.1 m/s. For the humanoids this is
    the standing check (balance comes from the walking policy, not the PD alone;
    Rough-G1's on its rough ground). The figures name the file by its SHA-256."""
    evaluate = recipe_module("ppo/evaluate.py").main

    from tkoop.data.dataset import file_sha256

    policy = ROOT / "checkpoints" / "ppo" / suite / "policy.pt"
    walking = evaluate(["--checkpoint", str(policy), "--num-envs", "8", "--steps", "5"])
    assert walking["standing"] is False and walking["command_speed"] > 0.2, walking
    assert walking["checkpoint_sha256"] == file_sha256(policy)
    result = evaluate(["--checkpoint", str(policy), "--standing", "--num-envs", "8",
                       "--steps", "100"])
    assert result["standing"] is True and result["robots"] == 8
    assert result["command_speed"] == 0.0
    assert result["survival_rate"] == 1.0
    # a standing humanoid sways sideways with its steps in place (measured at 8 robots, 100
    # steps: v_y MAE H1 0.056, G1 0.098, Rough-G1 0.069; Go2 below 0.1)
    vy_bound = 0.1 if suite == "flat-go2" else 0.15
    assert result["vx_mae"] < 0.1 and result["vy_mae"] < vy_bound, result
    assert result["yaw_rate_mae"] < 0.1, result


def test_evaluate_starts_from_the_standing_pose_without_the_training_resets_noise(
        tmp_path) -> None:
    """``evaluate.py --start standing`` drops the policy's ``env.reset`` noise: the G1
    policy with R-hat's start noise written into its config evaluates, from standing starts,
    exactly as the same weights without it; from its own resets (the default) it starts
    elsewhere, and each result names the reset it used."""
    from tkoop.rl.checkpoint import save_checkpoint

    evaluate = recipe_module("ppo/evaluate.py").main
    clean = ROOT / "checkpoints" / "ppo" / "flat-g1" / "policy.pt"
    blob = load_checkpoint(clean)
    noisy = tmp_path / "noisy.pt"
    config = {**blob["config"], "env": {**blob["config"]["env"], "reset": {
        "joint_pos_noise": 0.05, "base_height_noise": 0.05}}}
    save_checkpoint(noisy, {**blob, "config": config})
    args = ["--num-envs", "6", "--steps", "30"]
    base = evaluate(["--checkpoint", str(clean), *args])
    standing = evaluate(["--checkpoint", str(noisy), "--start", "standing", *args])
    own = evaluate(["--checkpoint", str(noisy), *args])
    assert standing["reset"] == {} and own["reset"] == {"joint_pos_noise": 0.05,
                                                        "base_height_noise": 0.05}
    figures = ("survival_rate", "vx_mae", "vy_mae", "yaw_rate_mae")
    assert [standing[k] for k in figures] == [base[k] for k in figures]
    assert own["vx_mae"] != base["vx_mae"]


def test_env_reset_block_puts_the_start_noise_on_every_joint() -> None:
    """``env.reset.joint_pos_noise`` reaches the env: fresh episodes start within +-0.05 rad
    of the standing pose on every joint (held ones included), and not at it."""
    env_cfg = {"robot": "g1_isaaclab", "num_envs": 64, "seed": 3,
               "reset": {"joint_pos_noise": 0.05, "base_yaw_range": 0.0}}
    noisy, clean = make_env(env_cfg), make_env({**env_cfg, "reset": None})
    noisy.reset(), clean.reset()
    adr = noisy.robot.qpos_adr
    offset = noisy._phys[:, noisy._qpos][:, adr] - clean._phys[:, clean._qpos][:, adr]
    assert offset.shape == (64, 23)
    assert abs(offset).max() <= 0.05 + 1e-9
    assert (abs(offset) > 0.01).mean() > 0.7  # U(-0.05, 0.05): 80 % beyond 0.01


def test_env_reset_block_puts_the_height_noise_on_the_root_alone() -> None:
    """``env.reset.base_height_noise`` moves the root height by U(-0.05, 0.05) m and nothing
    else of the start state; without it the start is the standing state, bit for bit."""
    env_cfg = {"robot": "g1_isaaclab", "num_envs": 64, "seed": 3,
               "reset": {"base_height_noise": 0.05, "base_yaw_range": 0.0}}
    noisy, clean = make_env(env_cfg), make_env({**env_cfg, "reset": {"base_yaw_range": 0.0}})
    noisy.reset(), clean.reset()
    delta = noisy._phys - clean._phys
    z = 1 + 2  # mj_state = [time, qpos, qvel]: qpos[2] is the root height
    assert abs(delta[:, z]).max() <= 0.05 + 1e-12
    assert (abs(delta[:, z]) > 0.01).mean() > 0.7  # U(-0.05, 0.05): 80 % beyond 0.01
    assert (delta[:, z] < 0).any() and (delta[:, z] > 0).any()
    others = [i for i in range(delta.shape[1]) if i != z]
    assert abs(delta[:, others]).max() == 0.0
