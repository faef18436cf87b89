"""Datasets of the paper: D(0), the reference repository R (and R-hat), D_incre."""

from tkoop.data.dataset import (
    DatasetMeta,
    TrajectoryDataset,
    TrajectoryUnion,
    file_sha256,
    slice_replay_buffer,
)

__all__ = ["DatasetMeta", "TrajectoryDataset", "TrajectoryUnion", "file_sha256",
           "slice_replay_buffer"]
