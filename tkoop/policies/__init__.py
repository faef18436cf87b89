"""Policies: the PPO walking policy that collects the paper's data."""

from tkoop.policies.walking import (
    JointTargetGaussian,
    RunningNorm,
    controlled_joints,
    gaussian_kl,
    make_walking_actor_critic,
)

__all__ = ["JointTargetGaussian", "RunningNorm", "controlled_joints", "gaussian_kl",
           "make_walking_actor_critic"]
