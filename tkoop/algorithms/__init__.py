"""The paper's algorithms as loops over callables: Algorithm 1 (continual learning and
lifting of Koopman dynamics, :class:`IncrementalLearner`, its files in
:class:`tkoop.storage.ChainStore`) and DAgger through the MPC (:func:`dagger_through_mpc`)."""

from tkoop.algorithms.dagger import dagger_through_mpc
from tkoop.algorithms.incremental import (
    IncrementalConfig,
    IncrementalLearner,
    IterationRecord,
    track_converge_selection,
    track_converge_stop,
)

__all__ = ["IncrementalConfig", "IncrementalLearner", "IterationRecord",
           "dagger_through_mpc", "track_converge_selection", "track_converge_stop"]
