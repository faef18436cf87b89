"""Atomic checkpoints (:func:`tkoop.atomic.atomic_open`: a temporary file in the same folder,
fsync, then rename).

A run killed at any moment leaves either the previous checkpoint or the new one, never a
half-written file; a truncated or foreign file is refused with :class:`TkoopDataError`.
:func:`fault_point` lets the resume tests SIGKILL a run at a named moment.
"""

from __future__ import annotations

import os
import pathlib
import signal
from typing import Any

import torch

from tkoop.atomic import atomic_open
from tkoop.errors import TkoopDataError

_FORMAT = "tkoop-checkpoint-v1"


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> pathlib.Path:
    """Writes ``payload`` (anything ``torch.save`` takes) to ``path`` atomically."""
    path = pathlib.Path(path)
    with atomic_open(path, "wb") as handle:
        torch.save({"format": _FORMAT, "payload": payload}, handle)
    return path


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Reads a checkpoint written by :func:`save_checkpoint`."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise TkoopDataError(f"checkpoint {path} does not exist")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as exc:  # truncated zip, pickle garbage, ...
        raise TkoopDataError(f"checkpoint {path} is corrupt or truncated ({exc}); delete it "
                             f"to start over, or restore it from a copy") from exc
    if not isinstance(blob, dict) or blob.get("format") != _FORMAT:
        raise TkoopDataError(f"{path} is not a tkoop checkpoint")
    return blob["payload"]


def fault_point(stage: str, index: int) -> None:
    """SIGKILLs this process when the environment variable ``TKOOP_KILL_AT`` is
    ``<stage>:<index>`` (resume tests only; e.g. ``train:1`` right after T(1) was trained
    and before it was saved, ``epoch:2`` right after the checkpoint of training epoch 2)."""
    if os.environ.get("TKOOP_KILL_AT") == f"{stage}:{index}":
        os.kill(os.getpid(), signal.SIGKILL)
