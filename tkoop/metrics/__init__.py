"""Metrics of the paper: k-step prediction error E_pre(k) (Section 4.1)."""

from tkoop.metrics.prediction import PAPER_KS, kstep_prediction_error

__all__ = ["PAPER_KS", "kstep_prediction_error"]
