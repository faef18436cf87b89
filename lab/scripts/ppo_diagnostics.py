"""Two diagnostics of a symmetry-augmented walking policy, on states it visits itself.

    python lab/scripts/ppo_diagnostics.py lab/checkpoints/ppo/flat-g1/wide-resume/policy.pt

1. The KL the adaptive learning rate saw before session 21's fix, for an actor that has not
   moved: over the whole augmented batch (collected rows and their mirror images: the
   policy's asymmetry alone) against over the collected rows (``tkoop.rl.ppo.update_kl``,
   0). Stochastic actions, 64 robots, steps 50-99 of a rollout.
2. Per 0.4 m/s bin of the commanded v_x: the share of robot-steps whose reward the
   only-positive clip (``env.reward.clip_nonnegative``) sets to 0, and the mean unclipped
   reward a step. Stochastic actions (as PPO collects), 128 robots, steps 50-249.

Prints one JSON line last.
"""

from __future__ import annotations

import argparse
import json

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tkoop.policies import gaussian_kl
from tkoop.rl.ppo import load_walking_policy, make_env, update_kl
from tkoop.rl.symmetry import RobotMirror


def rollout(actor, env, steps: int, keep_from: int) -> list[tuple[TensorDict, TensorDict]]:
    """(policy output, next step) pairs of steps keep_from..steps-1, stochastic actions."""
    td, kept = env.reset(), []
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        for t in range(steps):
            out = actor(td)
            nxt = env.step(out)["next"]
            if t >= keep_from:
                kept.append((out.select("observation", "loc", "scale", "action").clone(), nxt))
            td = TensorDict(observation=nxt["observation"], batch_size=nxt.batch_size)
    return kept


def kl_floor(actor, env_cfg: dict) -> dict:
    env = make_env(env_cfg, num_envs=64, seed=3, resample_interval_s=None)
    mirror = RobotMirror.of(env)
    batch = torch.cat([out for out, _ in rollout(actor, env, 100, 50)])
    env.close()
    augmented = torch.cat([batch, mirror.batch(batch)])
    with torch.no_grad():
        new = actor.get_dist(augmented.select("observation")).base_dist
    return {"rows": batch.shape[0], "action_std": float(batch["scale"].mean()),
            "kl_whole_augmented_batch": float(gaussian_kl(augmented["loc"], augmented["scale"],
                                                          new.loc, new.scale)),
            "kl_collected_rows": update_kl(actor, augmented, batch.shape[0])}


def clip_share(actor, env_cfg: dict, width: float = 0.4) -> list[dict]:
    env = make_env({**env_cfg, "max_episode_steps": 10_000}, num_envs=128, seed=7,
                   resample_interval_s=None)
    weights, dt = env.cfg.reward.weights, env.control_dt
    kept = rollout(actor, env, 250, 0)
    env.close()
    commanded = kept[0][1]["command"][:, 0]
    zero, raw = torch.zeros(128), torch.zeros(128)
    for _, nxt in kept[50:]:
        terms = nxt["reward_terms"]
        raw += sum(weights[k] * terms[k].squeeze(-1) for k in terms.keys()) * dt
        zero += (nxt["reward"].squeeze(-1) == 0).float()
    steps = len(kept) - 50
    index = torch.round(commanded / width).long()
    return [{"bin": [round((k - 0.5) * width, 6), round((k + 0.5) * width, 6)],
             "robots": int((index == k).sum()),
             "clipped_share": float(zero[index == k].mean()) / steps,
             "unclipped_reward_per_step": float(raw[index == k].mean()) / steps}
            for k in sorted(set(index.tolist()))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)  # the stochastic actions
    actor, blob = load_walking_policy(args.checkpoint)
    env_cfg = dict(blob["config"]["env"])
    print(json.dumps({"checkpoint": args.checkpoint, "kl_floor": kl_floor(actor, env_cfg),
                      "reward_clip_by_command": clip_share(actor, env_cfg)}))


if __name__ == "__main__":
    main()
