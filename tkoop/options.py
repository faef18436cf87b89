"""The choices of the library's string options, in one module that imports nothing heavy,
so that a recipe's config is checked (:mod:`tkoop.experiment.configs`) before torch, TorchRL
or MuJoCo are loaded. The modules that use an option import its choices from here."""

from __future__ import annotations

QP_SCALINGS = ("none", "jacobi")  # tkoop.control.BoxQP: iterate on H, or on D H D
TRACKING_BOUNDS = ("reference", "joint")  # the MPC box: each reference's actions, the joints
SHARD_BACKENDS = ("direct", "process", "ray")  # where tracking / collection shards run
SELECTION_SCORES = ("T_sur", "T_sur_or_fall")  # what TrackConverge reads
STATE_ORIENTATIONS = ("quat", "gravity", "none")  # the state's orientation block
NORMALIZATIONS = ("current", "initial")  # each T(j) on D(j)'s statistics, or on D(0)'s
