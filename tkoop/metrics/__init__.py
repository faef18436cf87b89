"""Metrics of the paper: E_pre(k) (Section 4.1) and the tracking metrics of Appendix E.4."""

from tkoop.metrics.prediction import PAPER_KS, kstep_prediction_error
from tkoop.metrics.tracking import (
    METRICS,
    TrackingMetrics,
    TrackingTrajectories,
    bootstrap_ci,
    ratio_bootstrap_ci,
    summarize,
    survival_steps,
    tracking_metrics,
    wilson_interval,
)

__all__ = ["METRICS", "PAPER_KS", "TrackingMetrics", "TrackingTrajectories", "bootstrap_ci",
           "kstep_prediction_error", "ratio_bootstrap_ci", "summarize", "survival_steps",
           "tracking_metrics", "wilson_interval"]
