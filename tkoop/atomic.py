"""Atomic file writes: a temporary file in the target's folder, fsync, then ``os.replace``.

A run killed at any moment (a job's time limit, SIGKILL, a full disk) leaves either the
previous file or the new one at ``path``, never a half-written one; the temporary file
(``.<name>.<random>.tmp``) is removed when the write raises. Every file a long run rewrites
while it goes (checkpoints, ``metadata.json``, ``history.csv``, tables, learning curves)
goes through :func:`atomic_open`.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import tempfile
from collections.abc import Iterator
from typing import IO, Any

_UMASK = os.umask(0o022)  # read once (os.umask only reads by setting), then restored
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """``open(path, mode)`` whose content appears at ``path`` only when the block ends
    without an exception; ``mode`` is a write mode (``"w"``, ``"wb"``), ``open_kwargs`` go
    to :func:`open` (``newline=""`` for CSV)."""
    if not mode.startswith("w"):
        raise ValueError(f"atomic_open writes a whole file; mode must be 'w' or 'wb', "
                         f"got {mode!r}")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # the mode open() gives, not mkstemp's 0600
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """``pathlib.Path(path).write_text(text)``, atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)


def write_json_atomic(path: str | os.PathLike, payload: dict, indent: int | None = 1) -> None:
    """``payload`` as JSON at ``path``, atomically; ``indent`` None: one line (bulk numbers)."""
    with atomic_open(path, "w") as handle:
        json.dump(payload, handle, indent=indent)


def savefig_atomic(fig: Any, path: str | os.PathLike, **savefig_kwargs: Any) -> None:
    """``fig.savefig(path, **savefig_kwargs)`` (a matplotlib figure), atomically; the format
    is the suffix of ``path`` (``.png``)."""
    path = pathlib.Path(path)
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format=path.suffix.lstrip(".") or "png", **savefig_kwargs)
