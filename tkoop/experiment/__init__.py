"""The experiment layer above the library's parts: the reproduction's rows and chains
(:mod:`tkoop.experiment.rows`) and the recipes' config schemas, checked before any work
(:mod:`tkoop.experiment.schema`, :mod:`tkoop.experiment.configs`)."""

from tkoop.experiment.configs import DatasetsConfig, ReproduceConfig
from tkoop.experiment.schema import check_config

__all__ = ["DatasetsConfig", "ReproduceConfig", "check_config"]
