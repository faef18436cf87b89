"""Training infrastructure shared by the recipes: atomic checkpoints, PPO helpers."""

from tkoop.rl.checkpoint import (
    load_checkpoint,
    save_checkpoint,
    tensordict_from_plain,
    tensordict_to_plain,
)

__all__ = ["load_checkpoint", "save_checkpoint", "tensordict_from_plain", "tensordict_to_plain"]
