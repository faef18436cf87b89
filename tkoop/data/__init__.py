"""Datasets of the paper: D(0), the reference repository R (and R-hat), D_incre."""

from tkoop.data.dataset import (
    DatasetMeta,
    TrajectoryDataset,
    TrajectoryUnion,
    file_sha256,
    slice_replay_buffer,
)
from tkoop.data.sampler import WindowSampler, window_starts

__all__ = ["DatasetMeta", "TrajectoryDataset", "TrajectoryUnion", "file_sha256",
           "slice_replay_buffer", "WindowSampler", "window_starts"]
