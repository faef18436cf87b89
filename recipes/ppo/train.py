"""PPO walking policy (the paper's initial data collector, Section 3.1), TorchRL all the way.

    python recipes/ppo/train.py                          # Flat-Go2, config/flat-go2.yaml
    python recipes/ppo/train.py collector.total_frames=2_000_000 logger.backend=wandb

Every ``checkpoint.interval`` iterations the whole run (networks, optimiser, learning rate,
observation statistics, collector counters, the env's physics and RNG, torch's RNG) is
written atomically to ``<checkpoint.dir>/last.pt``; a killed run started again with the
same command resumes exactly where the checkpoint left it. At the end ``policy.pt``,
``learning_curve.png`` and ``history.csv`` are written next to it.
"""

from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING

import hydra
from omegaconf import DictConfig, OmegaConf

from tkoop.errors import TkoopConfigError
from tkoop.experiment import PPOConfig, check_config
from tkoop.experiment.recipe_configs import missing_input

if TYPE_CHECKING:
    import torch

# what a training checkpoint (last.pt) and a deployable policy (policy.pt) hold
RESUME_KEYS = ("loss_module", "obs_norm", "optimizer", "collector", "env", "carrier",
               "torch_rng", "lr", "iteration", "history")
POLICY_KEYS = ("actor", "obs_dim", "default_pose", "config")


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.PPOConfig`), and the checkpoint the run starts from where it
    is not its own ``last.pt``: ``checkpoint.resume_from`` (a training state) or
    ``init_from`` (a policy to fine-tune), each read (``weights_only=True``) before the run
    folder is made or the file copied into it."""
    check_config(cfg, PPOConfig)
    run_dir = pathlib.Path(hydra.utils.to_absolute_path(cfg.checkpoint.dir))
    resuming = bool(cfg.checkpoint.resume) and (run_dir / "last.pt").is_file()
    carried = cfg.checkpoint.get("resume_from")
    to_read = []
    if cfg.checkpoint.resume and not resuming and carried:
        path = pathlib.Path(hydra.utils.to_absolute_path(carried))
        if not path.is_file():
            raise TkoopConfigError(f"checkpoint.resume_from = {carried}: {path} does not "
                                   f"exist; give the last.pt a run saved, or drop the option")
        to_read.append(("checkpoint.resume_from", path, "PPO training state (last.pt)",
                        RESUME_KEYS))
        resuming = True
    if not resuming and cfg.get("init_from"):
        path = pathlib.Path(hydra.utils.to_absolute_path(cfg.init_from))
        if not path.is_file():
            raise missing_input("init_from", cfg.init_from, path, "walking policy to fine-tune "
                                "from", "train one with recipes/ppo/train.py, or set "
                                "init_from=null")
        to_read.append(("init_from", path, "walking policy (policy.pt)", POLICY_KEYS))
    if to_read:
        from tkoop.rl.checkpoint import load_checkpoint

        for key, path, what, needed in to_read:
            blob = load_checkpoint(path)  # a corrupt, truncated or unsafe file: refused now
            lacking = [k for k in needed if k not in blob]
            if lacking:
                raise TkoopConfigError(f"{key} = {path} holds no {what}: it lacks {lacking}")


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before anything heavy is imported or the run folder made
    train(cfg)


def train(cfg: DictConfig) -> None:
    """The PPO run of ``cfg`` (checked by :func:`check_inputs`)."""
    import shutil
    import time

    import torch
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE
    from torchrl.record.loggers import get_logger
    from tqdm import tqdm

    from tkoop.policies import make_walking_actor_critic
    from tkoop.rl import (
        load_checkpoint,
        save_checkpoint,
        tensordict_from_plain,
        tensordict_to_plain,
    )
    from tkoop.rl.curriculum import CommandCurriculum
    from tkoop.rl.ppo import (
        adapt_learning_rate,
        load_loss_state,
        load_walking_policy,
        make_env,
        nan_guard,
        policy_joints,
        update_kl,
    )
    from tkoop.rl.symmetry import RobotMirror, mirror_loss

    torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(int(cfg.env.seed))
    run_dir = pathlib.Path(hydra.utils.to_absolute_path(cfg.checkpoint.dir))
    config = OmegaConf.to_container(cfg, resolve=True)

    # ---- env, policy, collector --------------------------------------------------------
    env = make_env(cfg.env)
    curriculum = None  # narrow velocity commands first (tkoop.rl.curriculum), before any reset
    if cfg.env.get("command_curriculum"):
        curriculum = CommandCurriculum(env.cfg.commands, **cfg.env.command_curriculum)
        curriculum.apply(env)
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor, critic, obs_norm = make_walking_actor_critic(
        obs_dim, env.spec.default_pose, action_scale=cfg.policy.action_scale,
        hidden=cfg.policy.hidden, init_std=cfg.policy.init_std,
        controlled=policy_joints(OmegaConf.to_container(cfg, resolve=True)))
    frames_per_batch = env.num_envs * int(cfg.collector.steps_per_env)
    collector = Collector(env, actor, frames_per_batch=frames_per_batch,
                          total_frames=int(cfg.collector.total_frames),
                          auto_register_policy_transforms=False)
    # ---- PPO -----------------------------------------------------------------------------
    advantage = GAE(gamma=cfg.loss.gamma, lmbda=cfg.loss.lmbda, value_network=critic,
                    average_gae=False)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=cfg.loss.clip_epsilon,
                              entropy_coeff=cfg.loss.entropy_coeff,
                              critic_coeff=cfg.loss.critic_coeff, loss_critic_type="l2",
                              normalize_advantage=True)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)
    minibatch = frames_per_batch // int(cfg.loss.minibatches)
    # symmetry (tkoop.rl.symmetry): each minibatch with its mirror image, and/or a mirror loss
    symmetry = cfg.loss.get("symmetry") or {}
    augment, mirror_coeff = bool(symmetry.get("augment")), float(symmetry.get("mirror_loss", 0))
    mirror = RobotMirror.of(env) if augment or mirror_coeff > 0 else None
    lr, iteration, history = float(cfg.optim.lr), 0, []

    # ---- resume --------------------------------------------------------------------------
    run_dir.mkdir(parents=True, exist_ok=True)  # once the env and the networks are built
    last = run_dir / "last.pt"
    carried = cfg.checkpoint.get("resume_from")  # a run's last.pt kept elsewhere (committed)
    if cfg.checkpoint.resume and not last.is_file() and carried:
        carried = pathlib.Path(hydra.utils.to_absolute_path(carried))
        if not carried.is_file():
            raise TkoopConfigError(f"checkpoint.resume_from={carried} does not exist; give "
                                   f"the last.pt a run saved, or drop the option")
        shutil.copyfile(carried, last)  # from here on the run saves to its own dir
    if cfg.checkpoint.resume and last.is_file():
        ckpt = load_checkpoint(last)
        load_loss_state(loss_module, ckpt["loss_module"])
        obs_norm.load_state_dict(ckpt["obs_norm"])
        optimizer.load_state_dict(ckpt["optimizer"])
        collector.load_state_dict(ckpt["collector"])
        env.load_simulation_state(simulation_state_from_plain(ckpt["env"]))
        # the observation the next batch continues from
        collector._carrier = tensordict_from_plain(ckpt["carrier"])
        torch.set_rng_state(ckpt["torch_rng"])
        lr, iteration, history = ckpt["lr"], ckpt["iteration"], ckpt["history"]
        if curriculum is not None:
            curriculum.load_state_dict(ckpt["curriculum"])
            curriculum.apply(env)
        print(f"resumed {last} at iteration {iteration}")
    elif cfg.get("init_from"):  # fine-tuning: the actor (and its observation statistics)
        # of a trained policy; critic, optimiser and learning rate start fresh
        source, _ = load_walking_policy(hydra.utils.to_absolute_path(cfg.init_from))
        actor.load_state_dict(source.state_dict())
        print(f"actor initialised from {cfg.init_from}")

    logger = None
    if cfg.logger.backend:
        logger = get_logger(cfg.logger.backend, logger_name=str(run_dir / "logs"),
                            experiment_name=cfg.logger.exp_name,
                            wandb_kwargs={"project": cfg.logger.project,
                                          "group": cfg.logger.group, "config": config,
                                          "mode": "offline"})
        logger.log_hparams(config)

    total_iters = int(cfg.collector.total_frames) // frames_per_batch
    progress = tqdm(total=total_iters, initial=iteration, desc="PPO", unit="it")
    start = time.perf_counter()
    for data in collector:
        # ---- ALGO LOGIC: advantages under the statistics the batch was collected with ----
        with torch.no_grad():
            data = advantage(data)
        # a fresh buffer per batch: no sampler state crosses iterations (exact resume)
        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                                        sampler=SamplerWithoutReplacement(),
                                        batch_size=minibatch)
        buffer.extend(data.reshape(-1))
        # critic warm-up (fine-tuning): the first iterations fit only the fresh critic, so the
        # trained actor is not moved by advantages of an untrained value function
        warm_up = iteration < int(cfg.loss.get("critic_warmup_iterations", 0))
        for _ in range(int(cfg.loss.epochs)):
            for batch in buffer:
                observed = batch["observation"]
                if augment:  # the batch and its mirror image (rsl_rl's data augmentation)
                    batch = torch.cat([batch, mirror.batch(batch)])
                losses = loss_module(batch)
                total = losses["loss_critic"] if warm_up else (
                    losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"])
                if mirror_coeff > 0 and not warm_up:
                    losses["loss_mirror"] = mirror_loss(actor, mirror, observed)
                    total = total + mirror_coeff * losses["loss_mirror"]
                nan_guard({"total": total.detach()}, iteration)
                optimizer.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.loss.max_grad_norm)
                optimizer.step()
                # adaptive lr on the analytic Gaussian KL of the collected rows (not their
                # mirror images: there it measures the policy's asymmetry; tkoop.rl.ppo)
                kl = update_kl(actor, batch, len(observed))
                if not warm_up:  # the actor does not move: no KL to adapt to
                    lr = adapt_learning_rate(lr, kl, cfg.optim.desired_kl, cfg.optim.lr_min,
                                             cfg.optim.lr_max)
                for group in optimizer.param_groups:
                    group["lr"] = lr
        obs_norm.update(data["observation"])  # statistics move only between updates
        collector.update_policy_weights_()
        iteration += 1
        # ---- logging ----------------------------------------------------------------------
        terms = data["next", "reward_terms"]
        losses, scale = losses.detach(), batch["scale"].detach()  # the last minibatch's
        row = {"iteration": iteration, "frames": iteration * frames_per_batch,
               "reward_per_step": float(data["next", "reward"].mean()),
               "fall_rate": float(data["next", "terminated"].float().mean()),
               "loss_objective": float(losses["loss_objective"]),
               "loss_critic": float(losses["loss_critic"]), "kl": kl, "lr": lr,
               "action_std": float(scale.mean()),
               **({"loss_mirror": float(losses["loss_mirror"])} if "loss_mirror" in losses.keys()
                  else {}),
               **{f"reward/{k}": float(terms[k].mean()) for k in terms.keys()}}
        if curriculum is not None:  # widen after an iteration that tracked well
            if curriculum.update(row["reward/track_lin_vel_xy_exp"]):
                curriculum.apply(env)
            row["command_share"] = curriculum.share
        history.append(row)
        if logger is not None:
            logger.log_metrics(row, step=row["frames"])
        progress.update(1)
        progress.set_postfix(reward=f"{row['reward_per_step']:.4f}",
                             track=f"{row['reward/track_lin_vel_xy_exp']:.2f}",
                             falls=f"{row['fall_rate']:.4f}")
        if iteration % int(cfg.checkpoint.interval) == 0 or iteration >= total_iters:
            save_checkpoint(last, {
                "loss_module": loss_module.state_dict(), "obs_norm": obs_norm.state_dict(),
                "optimizer": optimizer.state_dict(), "collector": collector.state_dict(),
                "env": simulation_state_to_plain(env.simulation_state()),
                "carrier": tensordict_to_plain(collector._carrier.clone()),
                "torch_rng": torch.get_rng_state(), "lr": lr, "iteration": iteration,
                "history": history, "config": config,
                "curriculum": curriculum.state_dict() if curriculum else None})
            save_policy(run_dir / "policy.pt", actor, obs_dim, env.spec.default_pose, config,
                        iteration, frames_per_batch)
            write_history(history, run_dir)
    progress.close()
    collector.shutdown()
    wall = time.perf_counter() - start
    save_policy(run_dir / "policy.pt", actor, obs_dim, env.spec.default_pose, config, iteration,
                frames_per_batch)
    write_history(history, run_dir)
    print(f"done: {iteration} iterations, {iteration * frames_per_batch} frames, "
          f"{wall / 60:.1f} min this call; policy at {run_dir / 'policy.pt'}")


def simulation_state_to_plain(state: dict) -> dict:
    """The env's simulation state for a checkpoint: its MuJoCo physics (a numpy array) as a
    tensor of the same dtype and bits, so that the file holds no numpy object."""
    import torch

    return {**state, "phys": torch.from_numpy(state["phys"])}


def simulation_state_from_plain(state: dict) -> dict:
    """What :meth:`LeggedEnv.load_simulation_state` takes, from
    :func:`simulation_state_to_plain`'s form."""
    return {**state, "phys": state["phys"].numpy()}


def save_policy(path: pathlib.Path, actor: torch.nn.Module, obs_dim: int, default_pose: tuple,
                config: dict, iteration: int, frames_per_batch: int) -> None:
    """The deployable policy: actor weights (with its observation statistics) and config."""
    from tkoop.rl import save_checkpoint

    save_checkpoint(path, {"actor": actor.state_dict(), "obs_dim": obs_dim,
                           "default_pose": default_pose, "config": config,
                           "iterations": iteration, "frames": iteration * frames_per_batch})


def write_history(history: list[dict], run_dir: pathlib.Path) -> None:
    """history.csv and learning_curve.png (reward per step and velocity tracking), each
    written atomically (a stop right after a checkpoint once left a truncated history.csv)."""
    if not history:
        return
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tkoop.atomic import atomic_open, savefig_atomic

    # every column any row has, in order of first appearance: a fine-tune's critic warm-up
    # rows have no loss_mirror (not computed while only the critic learns); their cells stay empty
    columns = list(dict.fromkeys(key for row in history for key in row))
    with atomic_open(run_dir / "history.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        writer.writerows(history)
    frames = [r["frames"] / 1e6 for r in history]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.5))
    axes[0].plot(frames, [r["reward_per_step"] for r in history])
    axes[0].set_ylabel("reward per step")
    axes[1].plot(frames, [r["reward/track_lin_vel_xy_exp"] for r in history], label="lin vel")
    axes[1].plot(frames, [r["reward/track_ang_vel_z_exp"] for r in history], label="yaw rate")
    axes[1].set_ylabel("tracking term exp(-err^2/0.25)")
    axes[1].legend()
    axes[2].semilogy(frames, [max(r["fall_rate"], 1e-6) for r in history])
    axes[2].set_ylabel("falls per robot-step")
    for ax in axes:
        ax.set_xlabel("environment steps [M]")
        ax.grid(alpha=0.3)
    fig.suptitle(f"PPO {run_dir.name}")
    fig.tight_layout()
    savefig_atomic(fig, run_dir / "learning_curve.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
