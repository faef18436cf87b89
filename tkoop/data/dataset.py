"""Trajectory datasets on disk: D(0), D_incre, the reference repository R.

A dataset is a folder with

- ``storage/``: a memory-mapped TensorDict of ``capacity`` step rows (TorchRL's
  memmap storage format), of which the first ``num_steps`` are filled. Each row is one
  time step of one trajectory: ``"state"`` x_t (n'), ``"action"`` u_t (m) applied at
  x_t, ``"traj_id"``, ``"step"`` (t within the trajectory), plus optional extras
  (``"command"``, ``"mj_state"``, ``"state_noisy"``, ...). A trajectory of L + 1
  states x_0..x_L is L + 1 consecutive rows; its last action is the policy's action at
  x_L (unused by the k-step losses).
- ``metadata.json``: robot, terrain, scale, seeds, the policy checkpoint's hash, the
  state layout, normalisation statistics (per-dimension mean and std of ``"state"``,
  Section 4.1), and a SHA-256 per appended chunk.

:meth:`TrajectoryDataset.extend` appends in place (``D(k+1) = D(k) U D_incre`` writes
only the new rows) and commits by rewriting ``metadata.json`` atomically after the
rows are flushed: a run killed mid-append leaves the dataset as it was before.
:meth:`TrajectoryDataset.load` refuses, with :class:`TkoopDataError`, a dataset of
another robot or state layout, a truncated storage file, or a chunk whose bytes no
longer match its hash.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import SliceSampler

from tkoop.atomic import write_json_atomic
from tkoop.data.sampler import WindowSampler
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.options import REPLAY_WEIGHTINGS

FORMAT = "tkoop-trajectories-v1"


@dataclass
class DatasetMeta:
    """What a dataset is; stored in ``metadata.json``."""

    kind: str  # "initial" (D(0)), "references" (R), "tracking" (D_incre), ...
    robot: str
    terrain: str
    state_layout: dict  # StateLayout.to_dict()
    action_dim: int
    scale: str = "cpu"
    seed: int = 0
    policy_sha256: str | None = None
    extra: dict = field(default_factory=dict)  # e.g. the noise seed of R-hat
    format: str = FORMAT
    capacity: int = 0
    num_steps: int = 0
    num_trajectories: int = 0
    chunks: list = field(default_factory=list)  # [{"start", "stop", "sha256"}]
    state_mean: list | None = None
    state_std: list | None = None
    keys: dict = field(default_factory=dict)  # key -> [shape, dtype]


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file (used to tie a dataset to the policy checkpoint that made it)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _chunk_sha256(rows: TensorDict) -> str:
    digest = hashlib.sha256()
    for key in sorted(rows.keys(True, True), key=str):
        digest.update(str(key).encode())
        digest.update(rows.get(key).contiguous().numpy().tobytes())
    return digest.hexdigest()


STD_FLOOR = 1e-3  # in the data's own units (rad, rad/s, m, m/s; normalised deltas)


def floored_std(x: torch.Tensor, floor: float = STD_FLOOR) -> torch.Tensor:
    """Per-dimension standard deviation over dim 0, at least ``floor``.

    A joint that the PD holds at its default target in the data (a humanoid's arms when the
    walking policy drives the legs only) has a std near 1e-7 rad; dividing by it would make
    the normalised state, the Koopman loss and the MPC cost (Q on the normalised state)
    weigh a micro-radian like a gait's whole swing. The floor (1 mrad, 1 mm, ...) binds only
    for such dimensions: every Flat-Go2 dimension varies 17x more (tests/test_humanoid_data.py).
    """
    return x.std(0).clamp_min(floor)


class TrajectoryDataset:
    """Step rows of trajectories in a memory-mapped TensorDict plus metadata (see module doc)."""

    def __init__(self, path: pathlib.Path, rows: TensorDict, meta: DatasetMeta) -> None:
        self.path, self._rows, self.meta = path, rows, meta

    # ------------------------------------------------------------------ creation
    @classmethod
    def create(cls, path: str | os.PathLike, meta: DatasetMeta, example: TensorDict,
               capacity: int) -> TrajectoryDataset:
        """An empty dataset at ``path`` whose rows look like ``example`` (one row, batch [])."""
        path = pathlib.Path(path)
        if (path / "metadata.json").exists():
            raise TkoopConfigError(f"a dataset already exists at {path}; load it, or delete "
                                   f"the folder to rebuild it")
        for key in ("state", "action"):
            if key not in example.keys():
                raise TkoopConfigError(f"dataset rows need a {key!r} entry")
        example = example.clone()
        example.set("traj_id", torch.zeros((), dtype=torch.long))
        example.set("step", torch.zeros((), dtype=torch.long))
        path.mkdir(parents=True, exist_ok=True)
        rows = example.expand(capacity).memmap_like(prefix=path / "storage")
        meta.capacity = capacity
        meta.keys = {str(k): [list(v.shape[1:]), str(v.dtype)]
                     for k, v in rows.items(True, True)}
        dataset = cls(path, rows, meta)
        dataset._commit()
        return dataset

    @classmethod
    def load(cls, path: str | os.PathLike, *, robot: str | None = None,
             state_layout: dict | None = None, verify: bool = True) -> TrajectoryDataset:
        """Opens the dataset at ``path``; checks robot, layout, file sizes and chunk hashes."""
        path = pathlib.Path(path)
        meta_file = path / "metadata.json"
        if not meta_file.is_file():
            raise TkoopDataError(f"no dataset at {path} (metadata.json missing); build it with "
                                 f"the datasets recipe")
        try:
            raw = json.loads(meta_file.read_text())
            meta = DatasetMeta(**raw)
        except (json.JSONDecodeError, TypeError) as exc:
            raise TkoopDataError(f"{meta_file} is corrupt ({exc}); rebuild the dataset") from exc
        if meta.format != FORMAT:
            raise TkoopDataError(f"{path} has format {meta.format!r}, expected {FORMAT!r}")
        if robot is not None and meta.robot != robot:
            raise TkoopDataError(f"dataset {path} is for robot {meta.robot!r}, not {robot!r}; "
                                 f"point the recipe at a {robot} dataset")
        if state_layout is not None and meta.state_layout != state_layout:
            raise TkoopDataError(f"dataset {path} has state layout {meta.state_layout}, expected "
                                 f"{state_layout}; it was collected with another state "
                                 f"definition: rebuild it")
        cls._check_files(path, meta)
        try:
            rows = TensorDict.load_memmap(path / "storage")
        except Exception as exc:
            raise TkoopDataError(f"cannot open the storage of {path} ({exc}); the dataset is "
                                 f"corrupt: rebuild it") from exc
        dataset = cls(path, rows, meta)
        if verify:
            dataset.verify()
        return dataset

    @staticmethod
    def _check_files(path: pathlib.Path, meta: DatasetMeta) -> None:
        for key, (shape, dtype) in meta.keys.items():
            file = path / "storage" / (key.strip("()'").replace("', '", "/") + ".memmap")
            itemsize = torch.empty((), dtype=getattr(torch, dtype.split(".")[-1])).element_size()
            expected = meta.capacity * int(np.prod(shape, dtype=np.int64)) * itemsize
            if not file.is_file() or file.stat().st_size < expected:
                size = file.stat().st_size if file.is_file() else 0
                raise TkoopDataError(
                    f"storage file {file} is truncated ({size} of {expected} bytes); the dataset "
                    f"at {path} is incomplete: rebuild it")

    def verify(self) -> None:
        """Recomputes each chunk's SHA-256 and checks that its states and actions are finite;
        raises :class:`TkoopDataError` on a mismatch or a NaN / inf (a file written by other
        code can carry matching hashes over broken numbers)."""
        for chunk in self.meta.chunks:
            rows = self._rows[chunk["start"]:chunk["stop"]]
            if _chunk_sha256(rows) != chunk["sha256"]:
                raise TkoopDataError(
                    f"rows {chunk['start']}:{chunk['stop']} of {self.path} do not match their "
                    f"hash: the storage was modified or corrupted; rebuild the dataset")
            for key in ("state", "state_noisy", "action"):
                if key in rows.keys() and not torch.isfinite(rows.get(key)).all():
                    bad = int((~torch.isfinite(rows.get(key))).any(-1).sum())
                    raise TkoopDataError(
                        f"{self.path}: {bad} rows of {key!r} in rows {chunk['start']}:"
                        f"{chunk['stop']} hold NaN or inf; the dataset is broken: rebuild it")

    # ------------------------------------------------------------------ growth
    def extend(self, trajectories: TensorDict, valid: torch.Tensor | None = None) -> None:
        """Appends trajectories ([B, T] TensorDict; optional ``valid`` [B, T] mask of the rows
        to keep, for trajectories shorter than T), in place, without copying the old rows."""
        if trajectories.ndim != 2:
            raise TkoopDataError(f"extend takes a [num_trajectories, time] TensorDict, got batch "
                                 f"{tuple(trajectories.batch_size)}")
        num, length = trajectories.batch_size
        if valid is None:
            valid = torch.ones(num, length, dtype=torch.bool)
        state = trajectories.get("state")
        if state.shape[-1] != self.meta.state_layout["dim"]:
            raise TkoopDataError(f"states have {state.shape[-1]} dims, the dataset "
                                 f"{self.meta.state_layout['dim']}")
        if not torch.isfinite(state[valid]).all():
            raise TkoopDataError("the trajectories hold NaN or inf states; they were not added")
        keep = valid.sum(-1) > 0
        trajectories, valid = trajectories[keep], valid[keep]
        num = trajectories.batch_size[0]
        ids = torch.arange(self.meta.num_trajectories, self.meta.num_trajectories + num)
        steps = torch.arange(length).expand(num, length)
        rows = trajectories.select(*[k for k in self._rows.keys() if k not in ("traj_id", "step")])
        rows = rows.clone()
        rows.set("traj_id", ids[:, None].expand(num, length).clone())
        rows.set("step", steps.clone())
        rows = rows[valid]
        start, stop = self.meta.num_steps, self.meta.num_steps + rows.shape[0]
        if stop > self.meta.capacity:
            raise TkoopDataError(f"dataset {self.path} is full ({self.meta.capacity} rows); "
                                 f"create it with a larger capacity")
        self._rows[start:stop] = rows.to(self._rows.device)
        self.meta.chunks.append({"start": start, "stop": stop, "sha256": _chunk_sha256(rows)})
        self.meta.num_steps, self.meta.num_trajectories = stop, self.meta.num_trajectories + num
        self.meta.state_mean = self.meta.state_std = None  # stale; see update_statistics
        self._commit()

    def truncate(self, num_steps: int) -> None:
        """Drops the chunks appended after the first ``num_steps`` rows (a chunk boundary):
        the roll-back that lets an interrupted Algorithm 1 iteration append its D_incre again
        without duplicating it."""
        if num_steps == self.meta.num_steps:
            return
        starts = [c["start"] for c in self.meta.chunks] + [self.meta.num_steps]
        if num_steps not in starts or num_steps > self.meta.num_steps:
            raise TkoopDataError(f"cannot truncate {self.path} to {num_steps} rows: not a chunk "
                                 f"boundary of its {self.meta.num_steps} rows")
        self.meta.chunks = [c for c in self.meta.chunks if c["stop"] <= num_steps]
        self.meta.num_steps = num_steps
        ids = self._rows[:num_steps].get("traj_id")
        self.meta.num_trajectories = int(torch.unique(ids).numel()) if num_steps else 0
        self.meta.state_mean = self.meta.state_std = None
        self._commit()

    def update_statistics(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-dimension mean and std of ``"state"`` over all rows (Section 4.1)."""
        state = self.rows.get("state").double()
        mean, std = state.mean(0), floored_std(state)
        self.meta.state_mean, self.meta.state_std = mean.tolist(), std.tolist()
        self._commit()
        return mean.float(), std.float()

    def _commit(self) -> None:
        write_json_atomic(self.path / "metadata.json", asdict(self.meta))

    # ------------------------------------------------------------------ access
    @property
    def rows(self) -> TensorDict:
        """The filled rows (a view of the memory map, no copy)."""
        return self._rows[: self.meta.num_steps]

    def __len__(self) -> int:
        return self.meta.num_steps

    @property
    def num_trajectories(self) -> int:
        return self.meta.num_trajectories

    def trajectories(self, ids: torch.Tensor | None = None) -> list[TensorDict]:
        """The trajectories (each a [T] TensorDict) with the given ids (all by default)."""
        rows = self.rows
        traj = rows.get("traj_id")
        wanted = torch.unique(traj) if ids is None else torch.as_tensor(ids)
        return [rows[traj == i] for i in wanted.tolist()]

    def replay_buffer(self, slice_len: int, batch_size: int,
                      generator: torch.Generator | None = None,
                      traj_ids: torch.Tensor | None = None,
                      weighting: str = "window") -> TensorDictReplayBuffer:
        """Random replay over slices of ``slice_len`` consecutive steps of one trajectory:
        samples are ``[batch_size, slice_len]``; trajectories shorter than a slice are skipped
        and no slice spans two trajectories. ``weighting``: ``"window"`` draws uniformly over
        all windows (:class:`~tkoop.data.sampler.WindowSampler`), ``"trajectory"`` draws a
        trajectory uniformly, then a window in it (TorchRL's ``SliceSampler``).

        ``traj_ids`` restricts the replay to those trajectories (a copy of their rows, e.g.
        the training split); by default the buffer reads the memory map itself."""
        return slice_replay_buffer(self.rows, slice_len, batch_size, generator, traj_ids,
                                   name=str(self.path), weighting=weighting)

    def split_ids(self, held_out: float, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
        """(train ids, held-out ids): a seeded random split of the trajectory ids."""
        ids = torch.unique(self.rows.get("traj_id"))
        order = ids[torch.randperm(len(ids), generator=torch.Generator().manual_seed(seed))]
        cut = max(1, int(round(held_out * len(ids))))
        return order[cut:].sort().values, order[:cut].sort().values

    def describe(self) -> dict[str, Any]:
        return {"path": str(self.path), "kind": self.meta.kind, "robot": self.meta.robot,
                "steps": len(self), "trajectories": self.num_trajectories}


def slice_replay_buffer(rows: TensorDict, slice_len: int, batch_size: int,
                        generator: torch.Generator | None = None,
                        traj_ids: torch.Tensor | None = None,
                        name: str = "the rows", weighting: str = "window"
                        ) -> TensorDictReplayBuffer:
    """:meth:`TrajectoryDataset.replay_buffer` over any step rows with ``"traj_id"``."""
    if weighting not in REPLAY_WEIGHTINGS:
        raise TkoopConfigError(f"replay weighting must be one of {REPLAY_WEIGHTINGS}, got "
                               f"{weighting!r}")
    if traj_ids is not None:
        rows = rows[torch.isin(rows.get("traj_id"), torch.as_tensor(traj_ids))]
    if rows.shape[0] == 0:
        raise TkoopDataError(f"no rows to replay in {name}")
    if weighting == "window":
        sampler = WindowSampler(slice_len)
    else:
        sampler = SliceSampler(slice_len=slice_len, traj_key="traj_id", strict_length=True,
                               output_layout="batch_time", cache_values=True)
    return TensorDictReplayBuffer(storage=TensorStorage(rows, max_size=rows.shape[0]),
                                  sampler=sampler, batch_size=batch_size * slice_len,
                                  generator=generator)


class TrajectoryUnion:
    """D(j) = D(0) U D_incre(1) U ... as one read-only dataset, without copying files.

    ``parts`` are (dataset, number of leading rows to use) pairs; trajectory ids of part k
    are offset by the trajectories of parts 0..k-1, so they stay unique. Only ``keys`` are
    read (the training losses need ``"state"`` and ``"action"``). Offers what training
    needs of a :class:`TrajectoryDataset`: ``rows``, ``len``, ``replay_buffer``.
    """

    def __init__(self, parts: list[tuple[TrajectoryDataset, int]],
                 keys: tuple[str, ...] = ("state", "action")) -> None:
        chunks, offset = [], 0
        self.offsets: list[int] = []
        for dataset, num_steps in parts:
            if num_steps == 0:
                self.offsets.append(offset)
                continue
            rows = dataset.rows[:num_steps].select(*keys, "traj_id").clone()
            ids = rows.get("traj_id")
            self.offsets.append(offset)
            rows.set("traj_id", ids + offset)
            offset += int(ids.max()) + 1
            chunks.append(rows)
        self._rows = torch.cat(chunks, 0)
        self.path = " U ".join(str(d.path) for d, n in parts if n)

    @property
    def rows(self) -> TensorDict:
        return self._rows

    def __len__(self) -> int:
        return self._rows.shape[0]

    def replay_buffer(self, slice_len: int, batch_size: int,
                      generator: torch.Generator | None = None,
                      traj_ids: torch.Tensor | None = None,
                      weighting: str = "window") -> TensorDictReplayBuffer:
        return slice_replay_buffer(self._rows, slice_len, batch_size, generator, traj_ids,
                                   name=self.path, weighting=weighting)
