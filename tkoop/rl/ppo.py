"""Pieces of the PPO walking recipe that other code reuses: building the env from a
recipe config, the adaptive learning rate, loading a trained policy, and evaluating it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor

from tkoop.envs import CommandConfig, LeggedEnv, LeggedEnvConfig, ResetConfig
from tkoop.envs.gait import GaitConfig
from tkoop.errors import TkoopDataError
from tkoop.metrics import ratio_bootstrap_ci, wilson_interval
from tkoop.policies import controlled_joints, gaussian_kl, make_walking_actor_critic
from tkoop.rl.checkpoint import load_checkpoint
from tkoop.robots import get_robot_spec


def make_env(env_cfg: Mapping[str, Any], *, num_envs: int | None = None, seed: int | None = None,
             resample_interval_s: float | None | str = "config") -> LeggedEnv:
    """A :class:`LeggedEnv` from the ``env`` block of a recipe config."""
    command = dict(env_cfg.get("command", {}))
    for key in ("lin_vel_x", "lin_vel_y", "heading", "ang_vel_z"):
        if key in command:
            command[key] = tuple(command[key])
    if resample_interval_s != "config":
        command["resample_interval_s"] = resample_interval_s
    cfg = LeggedEnvConfig(max_episode_steps=int(env_cfg.get("max_episode_steps", 1000)),
                          commands=CommandConfig(**command))
    reward = env_cfg.get("reward", {})
    if "weights" in reward:
        cfg.reward.weights = {k: float(v) for k, v in dict(reward["weights"]).items()}
    cfg.reward.clip_nonnegative = bool(reward.get("clip_nonnegative", True))
    if env_cfg.get("reset"):  # noise on a fresh episode's start (legged_gym's reset ranges)
        cfg.reset = ResetConfig(**{k: float(v) for k, v in dict(env_cfg["reset"]).items()})
    if env_cfg.get("gait"):  # a gait clock in the observation (biped policies)
        cfg.gait = GaitConfig(**dict(env_cfg["gait"]))
    cfg.state_orientation = env_cfg.get("state_orientation")  # the state x_t, not the policy's
    return LeggedEnv(env_cfg["robot"], num_envs=num_envs or int(env_cfg["num_envs"]),
                     terrain=env_cfg.get("terrain", "flat"),
                     seed=int(env_cfg.get("seed", 0) if seed is None else seed), config=cfg)


def adapt_learning_rate(lr: float, kl: float, desired_kl: float, lr_min: float,
                        lr_max: float) -> float:
    """rsl_rl's schedule: /1.5 when KL > 2 desired, x1.5 when KL < desired / 2."""
    if kl > 2.0 * desired_kl:
        lr /= 1.5
    elif 0.0 < kl < 0.5 * desired_kl:
        lr *= 1.5
    return min(max(lr, lr_min), lr_max)


def update_kl(actor: ProbabilisticActor, batch: TensorDictBase, collected: int) -> float:
    """The KL the adaptive learning rate follows: KL(pi_old || pi_new) over the first
    ``collected`` rows of the minibatch only, the transitions the policy collected.

    With symmetry augmentation the minibatch also holds their mirror images, whose ``loc`` is
    M mu_old(o) while the new policy is evaluated at M o; on those rows the KL measures the
    policy's asymmetry, mu(M o) - M mu(o), which no learning rate shrinks (measured: 0.0250
    for the 65M Flat-G1 policy with no update, above the 2 desired_kl that lowers the rate,
    which sat at lr_min for 79 % of that run).
    rsl_rl's PPO likewise takes the KL over the original part of an augmented batch.
    """
    head = batch[:collected]
    with torch.no_grad():
        new = actor.get_dist(head.select("observation")).base_dist
        return float(gaussian_kl(head["loc"], head["scale"], new.loc, new.scale))


def policy_joints(cfg: Mapping[str, Any]) -> list[int] | None:
    """The joints a PPO config's actor drives (``policy.controlled_joints``: name patterns;
    null or absent: all)."""
    patterns = cfg["policy"].get("controlled_joints")
    if patterns is None:
        return None
    return controlled_joints(get_robot_spec(cfg["env"]["robot"]).joints, list(patterns))


CONFIG_BUFFERS = ("controlled",)  # buffers rebuilt from the config, absent in older checkpoints


def load_loss_state(loss_module: torch.nn.Module, state: Mapping[str, Any]) -> None:
    """``loss_module.load_state_dict(state)`` for a PPO training checkpoint.

    TorchRL's losses hold the actor's buffers as parameters, non-persistent ones included,
    so a checkpoint written before a config-derived buffer (``CONFIG_BUFFERS``) existed lacks
    it: such keys keep the value the config gave. Any other missing or unexpected key raises.
    """
    missing, unexpected = loss_module.load_state_dict(dict(state), strict=False)
    missing = [k for k in missing if k.rsplit(".", 1)[-1] not in CONFIG_BUFFERS]
    if missing or unexpected:
        raise TkoopDataError(
            f"the checkpoint's PPO loss state does not fit this config (missing {missing}, "
            f"unexpected {unexpected}): resume with the config it was trained with, or start "
            "a new run directory")


def load_walking_policy(path: str, device: str | torch.device = "cpu"
                        ) -> tuple[ProbabilisticActor, dict]:
    """The actor of a deployable policy (``policy.pt``, see ``recipes/ppo/train.py``) and its
    config; a training checkpoint (``last.pt``) is refused: its run writes ``policy.pt``."""
    blob = load_checkpoint(path, map_location=device)
    if "actor" not in blob or "config" not in blob:
        raise TkoopDataError(f"{path} holds no walking policy (keys {sorted(blob)})")
    cfg = blob["config"]
    actor, _, _ = make_walking_actor_critic(
        blob["obs_dim"], blob["default_pose"], action_scale=cfg["policy"]["action_scale"],
        hidden=cfg["policy"]["hidden"], init_std=cfg["policy"]["init_std"], device=device,
        controlled=policy_joints(cfg))
    actor.load_state_dict(blob["actor"])
    return actor.eval(), blob


@torch.no_grad()
def evaluate_walking(actor: ProbabilisticActor, env: LeggedEnv, steps: int = 500,
                     seed: int = 12345) -> dict[str, Any]:
    """Deterministic rollout from fresh random commands held for ``steps`` control steps.

    Returns the survival rate (share of robots that never fall) and, over the robot-steps
    before any fall, the mean absolute errors between commanded and measured base-frame
    x- and y-velocity [m/s] and yaw rate [rad/s], and the mean commanded planar speed
    ``command_speed`` = mean ||(v_x, v_y)|| [m/s] (0 when every robot is asked to stand).
    Each figure comes with its 95 % interval (``<name>_ci``): Wilson's for the survival
    rate, a bootstrap over robots for the errors (:func:`tkoop.metrics.ratio_bootstrap_ci`:
    a robot that fell early contributes fewer steps). ``vx_by_command``: the v_x figures per
    0.4 m/s bin of the commanded v_x (:func:`_vx_by_command`).
    """
    env.set_seed(seed)
    td = env.reset()
    alive = torch.ones(env.num_envs, dtype=torch.bool)
    # per robot: summed |error| over its steps before any fall, and the number of those steps
    sums = {name: torch.zeros(env.num_envs, dtype=torch.float64)
            for name in ("vx_mae", "vy_mae", "yaw_rate_mae", "command_speed")}
    counts = torch.zeros(env.num_envs, dtype=torch.float64)
    measured_vx = torch.zeros(env.num_envs, dtype=torch.float64)  # summed like the errors
    commanded_vx = None
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            td = env.step(actor(td))["next"]
            alive &= ~td["terminated"].squeeze(-1)
            obs, cmd = td["observation"], td["command"]
            if commanded_vx is None:  # held for the run
                commanded_vx = cmd[:, 0].double().clone()
            measured_vx += torch.where(alive, obs[:, 0].double(), 0.0)
            step = {"vx_mae": (cmd[:, 0] - obs[:, 0]).abs(),
                    "vy_mae": (cmd[:, 1] - obs[:, 1]).abs(),
                    "yaw_rate_mae": (cmd[:, 2] - obs[:, 5]).abs(),
                    "command_speed": cmd[:, :2].norm(dim=-1)}
            for name, value in step.items():  # where, not * alive: a fallen robot's NaN stays out
                sums[name] += torch.where(alive, value.double(), 0.0)
            counts += alive.double()
            td = TensorDict(observation=td["observation"], batch_size=td.batch_size)
    survivors = int(alive.sum())
    result: dict[str, Any] = {"survival_rate": survivors / env.num_envs,
                              "survival_rate_ci": wilson_interval(survivors, env.num_envs)}
    total = max(float(counts.sum()), 1.0)
    for name, per_robot in sums.items():
        result[name] = float(per_robot.sum()) / total
        result[f"{name}_ci"] = ratio_bootstrap_ci(per_robot, counts, seed=seed)
    result["vx_by_command"] = _vx_by_command(commanded_vx, alive, sums["vx_mae"], measured_vx,
                                             counts)
    return {**result, "robots": env.num_envs, "steps": steps}


def _vx_by_command(commanded: torch.Tensor, alive: torch.Tensor, error: torch.Tensor,
                   measured: torch.Tensor, counts: torch.Tensor, width: float = 0.4
                   ) -> list[dict[str, Any]]:
    """The v_x figures per bin of the commanded v_x: bins ``width`` [m/s] wide with one
    centred on 0 (edges +-0.2, +-0.6, ... at the default), each with its robots, survivors,
    robot-steps before a fall, mean command, mean measured v_x and v_x MAE (pooled over those
    robot-steps, like ``vx_mae``). Shows where a policy misses: a robot that stands when
    asked to walk backward has mean measured v_x near 0 in the negative bins."""
    index = torch.round(commanded / width).long()
    rows = []
    for k in sorted(set(index.tolist())):
        m = index == k
        steps = max(float(counts[m].sum()), 1.0)
        rows.append({"bin": [round((k - 0.5) * width, 6), round((k + 0.5) * width, 6)],
                     "robots": int(m.sum()), "survivors": int((alive & m).sum()),
                     "robot_steps": int(counts[m].sum()),
                     "command_vx": float(commanded[m].mean()),
                     "measured_vx": float(measured[m].sum()) / steps,
                     "vx_mae": float(error[m].sum()) / steps})
    return rows


def nan_guard(values: Mapping[str, torch.Tensor], iteration: int) -> None:
    """Raises when a loss term is not finite: a diverging run stops before wasting hours."""
    bad = [k for k, v in values.items() if not math.isfinite(float(v))]
    if bad:
        raise TkoopDataError(f"PPO diverged at iteration {iteration}: {bad} not finite; lower "
                             f"optim.lr or resume from the last checkpoint")
