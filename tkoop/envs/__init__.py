"""TorchRL environments: the batched MuJoCo legged env and its configuration."""

from tkoop.envs.config import (
    CommandConfig,
    LeggedEnvConfig,
    ResetConfig,
    RewardConfig,
    TerminationConfig,
)
from tkoop.envs.legged import LeggedEnv
from tkoop.envs.rewards import REWARD_TERMS, RewardInputs

__all__ = [
    "REWARD_TERMS", "CommandConfig", "LeggedEnv", "LeggedEnvConfig", "ResetConfig",
    "RewardConfig", "RewardInputs", "TerminationConfig",
]
