"""Random replay of fixed-length windows, uniform over windows rather than trajectories.

TorchRL's ``SliceSampler`` draws a trajectory uniformly, then a start inside it, so a
trajectory of 200 steps weighs as much as one of 100 and a set of long D_incre rows is
under-sampled next to many short D(0) rows: with 4096 D(0) trajectories of 101 steps and
384 D_incre windows of up to 201 steps, D_incre gets 8.6 % of the draws although it holds
17 % of the windows. :class:`WindowSampler` draws uniformly over every window

.. math::

    \\mathcal W = \\{(i, s) : 0 \\le s \\le L_i - \\ell\\}, \\qquad
    P(i, s) = 1 / |\\mathcal W|

(trajectory i of L_i rows, window length l), i.e. every transition has the same weight,
which is what the authors' loader amounts to: their D_incre is stored as 3e4 windows beside
6e4 D(0) trajectories, each drawn with equal weight (docs/references.md, "Training data and loss").
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from tkoop.errors import TkoopDataError


def window_starts(traj_ids: torch.Tensor, window: int) -> torch.Tensor:
    """Row indices s whose rows s..s+window-1 belong to one trajectory (rows of a trajectory
    are contiguous).

    >>> import torch
    >>> window_starts(torch.tensor([0, 0, 0, 1, 1, 2, 2, 2, 2]), 3).tolist()
    [0, 5, 6]
    """
    if traj_ids.numel() < window:
        return torch.empty(0, dtype=torch.long)
    same = traj_ids[window - 1:] == traj_ids[:traj_ids.numel() - window + 1]
    return same.nonzero().squeeze(-1)


class WindowSampler(Sampler):
    """Samples ``batch_size // window`` windows of ``window`` consecutive rows of one
    trajectory, uniformly over all such windows; returns a ``[num_windows, window]`` index,
    so the buffer yields ``[batch, time]`` TensorDicts like ``SliceSampler(output_layout=
    "batch_time")``. The storage is read once (it must not grow afterwards)."""

    def __init__(self, window: int, traj_key: str = "traj_id") -> None:
        if window < 1:
            raise TkoopDataError(f"the window length must be >= 1, got {window}")
        self.window, self.traj_key = window, traj_key
        self._starts: torch.Tensor | None = None
        self._storage_len = -1

    def _window_starts(self, storage: Storage) -> torch.Tensor:
        if self._starts is None or self._storage_len != len(storage):
            ids = storage[:len(storage)].get(self.traj_key)
            self._starts = window_starts(ids, self.window)
            self._storage_len = len(storage)
            if self._starts.numel() == 0:
                raise TkoopDataError(f"no trajectory has {self.window} consecutive rows: "
                                     f"nothing to replay")
        return self._starts

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if batch_size % self.window:
            raise TkoopDataError(f"batch_size {batch_size} is not a multiple of the window "
                                 f"length {self.window}")
        starts = self._window_starts(storage)
        pick = torch.randint(starts.numel(), (batch_size // self.window,), generator=self._rng)
        index = starts[pick][:, None] + torch.arange(self.window)[None]
        return index, {}

    def _empty(self) -> None:
        self._starts, self._storage_len = None, -1

    def dumps(self, path) -> None:  # stateless apart from the cache
        return None

    def loads(self, path) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None
