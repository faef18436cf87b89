"""World models: the Koopman model of the incremental method and the baselines."""

from tensordict.nn import TensorDictModule

from tkoop.models.encoder import ResidualBlock, ResidualNetwork
from tkoop.models.gmm import DiagonalGMM
from tkoop.models.koopman import (
    ControlAffineKoopmanModel,
    KoopmanModel,
    LocalKoopmanModel,
    StateNormalizer,
)
from tkoop.models.nndm import DeltaDynamicsModel


def as_tensordict_module(model: KoopmanModel | DeltaDynamicsModel) -> TensorDictModule:
    """The model as a TensorDictModule: reads ``"state"``, ``"action"``, writes
    ``"next_state_pred"`` (one-step prediction in physical units)."""
    return TensorDictModule(model, in_keys=list(model.in_keys), out_keys=list(model.out_keys))


__all__ = [
    "ControlAffineKoopmanModel", "DeltaDynamicsModel", "DiagonalGMM", "KoopmanModel",
    "LocalKoopmanModel", "ResidualBlock", "ResidualNetwork", "StateNormalizer",
    "as_tensordict_module",
]
