"""Metrics of the paper: E_pre(k) (Section 4.1) and the tracking metrics of Appendix E.4."""

from tkoop.metrics.prediction import PAPER_KS, kstep_prediction_error
from tkoop.metrics.tracking import METRICS, TrackingTrajectories, survival_steps, tracking_metrics

__all__ = ["METRICS", "PAPER_KS", "TrackingTrajectories", "kstep_prediction_error",
           "survival_steps", "tracking_metrics"]
