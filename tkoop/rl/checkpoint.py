"""Atomic checkpoints (:func:`tkoop.atomic.atomic_open`: a temporary file in the same folder,
fsync, then rename) that hold plain data only, so that reading one runs no code.

A run killed at any moment leaves either the previous checkpoint or the new one, never a
half-written file; a truncated or foreign file is refused with :class:`TkoopDataError`.

A pickle can make its reader call any function, so a ``.pt`` file from elsewhere read by
torch's unrestricted unpickler runs whatever its author wrote. Checkpoints are therefore
read with ``weights_only=True`` (torch's restricted unpickler, no extra allowed globals) and
written from plain data only (:data:`PLAIN_TYPES`: tensors, state dicts, numbers, strings,
bools, None, lists, tuples, dicts); :func:`save_checkpoint` refuses anything else before
it writes, so that every file it leaves can be read back. A TensorDict travels as
:func:`tensordict_to_plain` and is rebuilt by :func:`tensordict_from_plain`.
:func:`fault_point` lets the resume tests SIGKILL a run at a named moment.
"""

from __future__ import annotations

import collections
import os
import pathlib
import pickle
import re
import signal
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_non_tensor, is_tensor_collection

from tkoop.atomic import atomic_open
from tkoop.errors import TkoopDataError

_FORMAT = "tkoop-checkpoint-v1"

# what torch's weights-only unpickler rebuilds without extra allowed globals (exact types:
# a subclass, e.g. numpy.float64 of float or a named tuple, pickles as its own class)
PLAIN_TYPES: tuple[type, ...] = (bool, int, float, complex, str, bytes, type(None),
                                 torch.Size, torch.dtype, torch.device)
_TENSORS = (torch.Tensor, torch.nn.Parameter)
_MAPPINGS = (dict, collections.OrderedDict)  # OrderedDict: what state_dict() returns
_SEQUENCES = (list, tuple, set)


def plain_violation(value: Any, where: str = "payload") -> str | None:
    """Where ``value`` holds something other than tensors and plain values (``"payload/
    carrier: tensordict._td.TensorDict"``), or None when it holds nothing else."""
    kind = type(value)
    if kind in _TENSORS or kind in PLAIN_TYPES:
        return None
    if kind in _MAPPINGS:
        for key, item in value.items():
            if plain_violation(key):
                return f"{where}: key {key!r} of type {_name(type(key))}"
            found = plain_violation(item, f"{where}/{key}")
            if found:
                return found
        return None
    if kind in _SEQUENCES:
        for index, item in enumerate(value):
            found = plain_violation(item, f"{where}/{index}")
            if found:
                return found
        return None
    return f"{where}: {_name(kind)}"


def _name(kind: type) -> str:
    return f"{kind.__module__}.{kind.__qualname__}"


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> pathlib.Path:
    """Writes ``payload`` (tensors, state dicts and plain values only, see
    :data:`PLAIN_TYPES`) to ``path`` atomically; anything else is refused before a byte is
    written, since :func:`load_checkpoint` could not read it back."""
    path = pathlib.Path(path)
    found = plain_violation(payload)
    if found:
        raise TkoopDataError(f"checkpoint {path} would hold a non-plain object ({found}): "
                             f"store tensors, state dicts, numbers, strings, bools, None, "
                             f"lists, tuples and dicts only (a dataclass as "
                             f"dataclasses.asdict, a numpy array as a tensor, a TensorDict "
                             f"as tkoop.rl.checkpoint.tensordict_to_plain)")
    with atomic_open(path, "wb") as handle:
        torch.save({"format": _FORMAT, "payload": payload}, handle)
    return path


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Reads a checkpoint written by :func:`save_checkpoint` with torch's weights-only
    unpickler: a file that needs any other object is refused, with nothing in it run."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise TkoopDataError(f"checkpoint {path} does not exist")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:  # a global it does not allow, or pickle garbage
        named = re.search(r"GLOBAL (\S+) was not an allowed global", str(exc)) \
            or re.search(r"whose module (\S+) is blocked", str(exc))
        what = f"a {named.group(1)} object" if named else "something"
        raise TkoopDataError(
            f"checkpoint {path} holds {what} beyond tensors and plain values, so it was "
            f"refused unread (nothing in it ran). Re-save it from plain data (tensors, state "
            f"dicts, numbers, strings, lists, dicts) with tkoop.rl.save_checkpoint; reading "
            f"it for that with torch.load and weights_only off is safe only for a file you "
            f"wrote yourself: never load a file from elsewhere that way, it runs the code "
            f"its pickle names") from None
    except Exception as exc:  # truncated zip, empty file, ...
        raise TkoopDataError(f"checkpoint {path} is corrupt or truncated ({exc}); delete it "
                             f"to start over, or restore it from a copy") from exc
    if not isinstance(blob, dict) or blob.get("format") != _FORMAT:
        raise TkoopDataError(f"{path} is not a tkoop checkpoint")
    return blob["payload"]


def tensordict_to_plain(td: TensorDictBase) -> dict[str, Any]:
    """A TensorDict as plain data for a checkpoint: ``{"batch_size", "device", "fields"}``,
    each field a tensor or a nested TensorDict in the same form (each level keeps its own
    batch size). Non-tensor entries are refused: reading them would need their class."""
    fields: dict[str, Any] = {}
    for key, value in td.items():
        if is_non_tensor(value) or not isinstance(value, torch.Tensor) \
                and not is_tensor_collection(value):
            raise TkoopDataError(f"TensorDict entry {key!r} is a {_name(type(value))}, not a "
                                 f"tensor: a checkpoint stores tensors only")
        fields[key] = tensordict_to_plain(value) if is_tensor_collection(value) else value
    return {"batch_size": list(td.batch_size),
            "device": None if td.device is None else str(td.device), "fields": fields}


def tensordict_from_plain(plain: dict[str, Any]) -> TensorDict:
    """The TensorDict that :func:`tensordict_to_plain` stored."""
    fields = {key: tensordict_from_plain(value) if isinstance(value, dict) else value
              for key, value in plain["fields"].items()}
    return TensorDict(fields, batch_size=list(plain["batch_size"]), device=plain["device"])


def fault_point(stage: str, index: int) -> None:
    """SIGKILLs this process when the environment variable ``TKOOP_KILL_AT`` is
    ``<stage>:<index>`` (resume tests only; e.g. ``train:1`` right after T(1) was trained
    and before it was saved, ``epoch:2`` right after the checkpoint of training epoch 2)."""
    if os.environ.get("TKOOP_KILL_AT") == f"{stage}:{index}":
        os.kill(os.getpid(), signal.SIGKILL)
