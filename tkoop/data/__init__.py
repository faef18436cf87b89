"""Datasets of the paper: D(0), the reference repository R (and R-hat), D_incre."""

from tkoop.data.dataset import DatasetMeta, TrajectoryDataset, file_sha256

__all__ = ["DatasetMeta", "TrajectoryDataset", "file_sha256"]
