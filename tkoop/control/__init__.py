"""Linear MPC of Eq. 5: cvxpy definition, cvxpylayers and batched torch backends."""

from tkoop.control.box_qp import BoxQP, BoxQPSolution
from tkoop.control.condensed import CondensedMPC, condense
from tkoop.control.cvx import CvxpyMPC, build_cvxpy_mpc
from tkoop.control.diff import BoxQPFunction
from tkoop.control.mpc import BACKENDS, LinearMPC, released_closed_form, solve_mpc

__all__ = [
    "BACKENDS", "BoxQP", "BoxQPFunction", "BoxQPSolution", "CondensedMPC", "CvxpyMPC",
    "LinearMPC", "build_cvxpy_mpc", "condense", "released_closed_form", "solve_mpc",
]
