"""DAgger (Ross, Gordon and Bagnell 2011) through the MPC: the MPC's cost and/or model are
fitted so that its first action imitates an expert's, on states the MPC itself visits.

.. code-block:: text

    D = demonstrations of the references (the recorded actions)
    for r = 0 .. rounds:
        if r > 0:
            D = D U { (x, pi_expert(x)) : x visited by the MPC learned so far }
        fit the MPC on D (fit_through_mpc: Adam through the QP, a fresh optimiser each round)

The loop is independent of the robot and the tracking: ``collect(r)`` runs the MPC as
learned so far and returns the expert-labelled states it visited
(:class:`tkoop.control.learning.DemonstrationRecorder`) and what to log of that run;
:meth:`tkoop.suite.SuiteRunner.learn_through_mpc` supplies it for a suite.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

from tkoop.control.learning import (
    Demonstrations,
    ImitationConfig,
    MPCImitationLoss,
    fit_through_mpc,
)
from tkoop.errors import TkoopConfigError

CollectFn = Callable[[int], tuple[Demonstrations, dict[str, Any]]]


def dagger_through_mpc(loss: MPCImitationLoss, demos: Demonstrations, cfg: ImitationConfig,
                       *, rounds: int = 0, collect: CollectFn | None = None,
                       kstep_loss=None, kstep_batches: Callable[[], Iterator] | None = None,
                       progress: bool = False) -> list[dict[str, Any]]:
    """Fits ``loss``'s cost and/or model on ``demos``, then ``rounds`` DAgger rounds, each
    on the union with ``collect(r)``'s demonstrations (round r fits with seed
    ``cfg.seed + r``; ``kstep_loss`` / ``kstep_batches``: Eq. 6 beside the imitation loss
    while the model learns). Returns the history: :func:`fit_through_mpc`'s rows, each with
    its ``round``, the size of the demonstration set it fitted on and the figures
    ``collect`` returned for that round."""
    if rounds < 0 or (rounds and collect is None):
        raise TkoopConfigError(f"DAgger rounds must be >= 0, and > 0 needs a collect "
                               f"function that labels the visited states (got {rounds}, "
                               f"collect {collect!r})")
    history, collected = [], {}
    for r in range(rounds + 1):
        if r > 0:
            visited, collected = collect(r)
            demos = demos.cat(visited)
        rows = fit_through_mpc(loss, demos, replace(cfg, seed=cfg.seed + r),
                               kstep_loss=kstep_loss, kstep_batches=kstep_batches,
                               progress=progress)
        history += [{**row, "round": r, "demonstrations": len(demos), **collected}
                    for row in rows]
    return history
