"""Linear MPC of Eq. 5: the condensed QP and its batched solver (work in progress: issue 5)."""

from tkoop.control.box_qp import BoxQP, BoxQPSolution
from tkoop.control.condensed import CondensedMPC, condense

__all__ = ["BoxQP", "BoxQPSolution", "CondensedMPC", "condense"]
