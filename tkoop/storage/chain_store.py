"""A chain's files: what :class:`tkoop.algorithms.IncrementalLearner` keeps of Algorithm 1
between iterations and processes, in one run directory.

.. code-block:: text

    <run_dir>/
      state.json           the configuration and one record per finished iteration (last)
      models/T{j}.pt       T(j) and its training summary (its SHA-256 in T(j)'s record,
                           checked whenever the chain loads it)
      models/T{j}.partial.pt   a training of T(j) stopped between epochs (then deleted)
      tracking/T{j}.pt     T(j)'s tracking of the increment references: metrics, data [N, T]
                           and the validity mask; D_incre(j+1) is made from it
      increments/          D_incre(1..j): a TrajectoryDataset appended in place

Every file is written atomically (temp file, then rename); ``state.json`` is written last
in an iteration, so it names only iterations whose files all exist. Every ``.pt`` file is
read with the weights-only unpickler (:func:`tkoop.rl.checkpoint.load_checkpoint`):
tensors and plain values only, nothing run on load.
"""

from __future__ import annotations

import json
import pathlib
import re
import shutil
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from tkoop.atomic import write_json_atomic
from tkoop.data import DatasetMeta, TrajectoryDataset
from tkoop.data.dataset import file_sha256
from tkoop.errors import TkoopDataError
from tkoop.rl.checkpoint import (
    load_checkpoint,
    save_checkpoint,
    tensordict_from_plain,
    tensordict_to_plain,
)


class ChainStore:
    """The files of one chain in ``run_dir`` (see the module doc)."""

    def __init__(self, run_dir: str | pathlib.Path) -> None:
        self.dir = pathlib.Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ state
    def read_state(self) -> dict[str, Any] | None:
        """``state.json`` (name, config, initial_steps, records), or None before the first
        iteration finished."""
        path = self.dir / "state.json"
        return json.loads(path.read_text()) if path.is_file() else None

    def commit(self, name: str, config: dict[str, Any], initial_steps: int,
               records: list[dict[str, Any]]) -> None:
        write_json_atomic(self.dir / "state.json", {
            "name": name, "config": config, "initial_steps": initial_steps,
            "records": records})

    # ------------------------------------------------------------------ models
    def model_path(self, j: int) -> pathlib.Path:
        return self.dir / "models" / f"T{j}.pt"

    def partial_model_path(self, j: int) -> pathlib.Path:
        """Where a training of T(j) keeps its state between epochs."""
        return self.model_path(j).with_name(f"T{j}.partial.pt")

    def has_model(self, j: int) -> bool:
        return self.model_path(j).is_file()

    def load_model(self, j: int, sha256: str | None = None) -> dict[str, Any]:
        """T(j)'s payload; with ``sha256`` (the record's), the file is checked against it
        first, so a model changed or carried in from another run is refused, not used (a
        missing file: :func:`load_checkpoint`'s error)."""
        path = self.model_path(j)
        if sha256 is not None and path.is_file() and (found := file_sha256(path)) != sha256:
            raise TkoopDataError(
                f"{path} is corrupt or was changed: its SHA-256 {found[:16]}... is not the "
                f"{sha256[:16]}... state.json recorded when T({j}) was saved (a truncated "
                f"copy, or a model of another run). Carry a run folder whole (state.json "
                f"with its models), or delete {self.dir} to train the chain again")
        return load_checkpoint(path)

    @classmethod
    def load_model_file(cls, path: str | pathlib.Path) -> dict[str, Any]:
        """A model file named by its path (``<run_dir>/models/T{j}.pt``, e.g. a diagnosis
        row's), checked against the SHA-256 its chain's ``state.json`` recorded for T(j),
        where the chain recorded one; any other file is read as it is."""
        path = pathlib.Path(path)
        match = re.fullmatch(r"T(\d+)\.pt", path.name)
        run_dir = path.parent.parent
        if path.parent.name != "models" or match is None or not (run_dir / "state.json").is_file():
            return load_checkpoint(path)
        store, j = cls(run_dir), int(match[1])
        records = store.read_state()["records"]
        return store.load_model(j, records[j].get("model_sha256") if j < len(records) else None)

    def save_model(self, j: int, payload: dict[str, Any]) -> None:
        """T(j)'s payload, then the partial training state goes."""
        save_checkpoint(self.model_path(j), payload)
        self.partial_model_path(j).unlink(missing_ok=True)

    def model_sha256(self, j: int) -> str:
        return file_sha256(self.model_path(j))

    # ------------------------------------------------------------------ tracking
    def load_tracking(self, j: int) -> dict[str, Any] | None:
        """T(j)'s saved tracking of the increment references (``metrics``, ``data``,
        ``valid``), or None if it was not saved."""
        path = self.dir / "tracking" / f"T{j}.pt"
        if not path.is_file():
            return None
        cached = load_checkpoint(path)
        data = cached["data"]  # stored as plain tensors (no pickled class); an older cache
        return {**cached, "data": data if isinstance(data, TensorDictBase)  # the TensorDict
                else tensordict_from_plain(data)}

    def save_tracking(self, j: int, metrics: dict[str, Any], data: TensorDict,
                      valid: torch.Tensor) -> None:
        save_checkpoint(self.dir / "tracking" / f"T{j}.pt",
                        {"metrics": metrics, "data": tensordict_to_plain(data), "valid": valid})

    # ------------------------------------------------------------------ D_incre
    def increments(self) -> TrajectoryDataset | None:
        """``increments/`` (D_incre so far), or None if none was committed (a folder left
        by a process killed inside :meth:`TrajectoryDataset.create` is removed)."""
        path = self.dir / "increments"
        if (path / "metadata.json").is_file():
            return TrajectoryDataset.load(path)
        if path.exists():
            shutil.rmtree(path)
        return None

    def create_increments(self, initial: TrajectoryDataset, example: TensorDict,
                          capacity: int) -> TrajectoryDataset:
        """An empty ``increments/`` with D(0)'s robot, layout and provenance and the keys
        of ``example`` (one step)."""
        m = initial.meta
        meta = DatasetMeta(kind="increment", robot=m.robot, terrain=m.terrain,
                           state_layout=m.state_layout, action_dim=m.action_dim,
                           scale=m.scale, seed=m.seed, policy_sha256=m.policy_sha256,
                           extra={"source": str(initial.path)})
        return TrajectoryDataset.create(self.dir / "increments", meta, example,
                                        capacity=capacity)

    # ------------------------------------------------------------------ sharing
    def copy_from(self, other: ChainStore, iterations: list[int],
                  increment_steps: int) -> None:
        """Copies ``other``'s models and tracking files of ``iterations`` and its first
        ``increment_steps`` D_incre rows (a chain that shares another's first iterations).
        A copy killed before the caller's commit is simply redone."""
        for j in iterations:
            for kind in ("models", "tracking"):
                source = other.dir / kind / f"T{j}.pt"
                if source.is_file():
                    (self.dir / kind).mkdir(exist_ok=True)
                    shutil.copyfile(source, self.dir / kind / source.name)
        if increment_steps > 0:
            shutil.copytree(other.dir / "increments", self.dir / "increments",
                            dirs_exist_ok=True)
            TrajectoryDataset.load(self.dir / "increments").truncate(increment_steps)
