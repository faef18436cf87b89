"""Training infrastructure shared by the recipes: atomic checkpoints, PPO helpers."""

from tkoop.rl.checkpoint import load_checkpoint, save_checkpoint

__all__ = ["load_checkpoint", "save_checkpoint"]
