"""The experiment layer above the library's parts, which the recipes call:

- what to run: the rows and chains (:mod:`~tkoop.experiment.rows`) and the recipes' config
  schemas, checked before any work (:mod:`~tkoop.experiment.schema`,
  :mod:`~tkoop.experiment.configs`, :mod:`~tkoop.experiment.recipe_configs`);
- running it: the reproduction's stages (:mod:`~tkoop.experiment.stages`), its chains
  (:mod:`~tkoop.experiment.chains`), the rows' tracking (:mod:`~tkoop.experiment.row_tracking`)
  and the settings its numbers depend on (:mod:`~tkoop.experiment.settings`);
- results: one file a row and a chain, and the tables as pure functions of them
  (:mod:`~tkoop.experiment.outputs`), the summary over seeds and suites
  (:mod:`~tkoop.experiment.summary`, :mod:`~tkoop.experiment.suite_readme`) and two runs
  compared (:mod:`~tkoop.experiment.compare`).

Only the schemas are imported here (light: no torch), so a recipe checks its config first."""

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
