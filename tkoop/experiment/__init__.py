"""The experiment layer above the library's parts: the reproduction's rows and chains
(:mod:`tkoop.experiment.rows`) and the recipes' config schemas, checked before any work
(:mod:`tkoop.experiment.schema`, :mod:`tkoop.experiment.configs` for the reproduction and the
datasets recipe, :mod:`tkoop.experiment.recipe_configs` for the others)."""

from tkoop.experiment.configs import DatasetsConfig, ReproduceConfig
from tkoop.experiment.recipe_configs import (
    DiagnoseConfig,
    EvaluateArgs,
    KoopmanConfig,
    PPOConfig,
    RenderConfig,
    TheoremConfig,
    TrackConfig,
)
from tkoop.experiment.schema import check_config

__all__ = ["DatasetsConfig", "DiagnoseConfig", "EvaluateArgs", "KoopmanConfig", "PPOConfig",
           "RenderConfig", "ReproduceConfig", "TheoremConfig", "TrackConfig", "check_config"]
