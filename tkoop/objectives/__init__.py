"""TorchRL LossModules of the world models."""

from tkoop.objectives.koopman import DeltaMSELoss, KoopmanKStepLoss, ShiMengKStepLoss

__all__ = ["DeltaMSELoss", "KoopmanKStepLoss", "ShiMengKStepLoss"]
