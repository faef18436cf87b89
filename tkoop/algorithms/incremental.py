"""Algorithm 1: continual learning and lifting of Koopman dynamics (Section 3.3, App. B).

.. code-block:: text

    T(0) = TrainKoopman(n(0), D(0), J(0))
    for j = 0, 1, ...:
        n(j+1)      = n(j) + delta_n                       (dimension increment)
        D_incre(j+1) = MPC tracking of R-hat with T(j)      (failures included)
        D(j+1)      = D(j) U D_incre(j+1)                   (data increment)
        T(j+1)      = TrainKoopman(n(j+1), D(j+1), J(j+1))  (J halved while training collapses)
        stop when T_sur under T(j+1) does not improve on T(j)  (TrackConverge)

:class:`IncrementalLearner` runs that loop over three callables the caller supplies, so
the loop is independent of the robot, model and controller:

- ``train(n, D, traj_ids, iteration=j, checkpoint=path) -> (model, summary)``: TrainKoopman
  (a fresh model each time, as in Algorithm 1) on the step rows ``D`` (a
  :class:`tkoop.data.TrajectoryUnion`); ``iteration`` lets it follow a per-iteration
  schedule (the authors' epochs 50/40/30/30); ``checkpoint`` is a file it may keep its
  partial state in, to resume a stopped training epoch by epoch
  (:func:`tkoop.training.train_world_model`), deleted once ``models/T{j}.pt`` is saved;
- ``track(model) -> TrackingResult``: :func:`tkoop.tracking.track` of the *increment*
  references (its ``metrics``, ``data`` [N, T] and ``valid`` [N, T] are read): its data
  become D_incre, its T_sur decides TrackConverge;
- ``evaluate(model) -> dict``: any further per-iteration figures (E_pre(k) on held-out
  D(0), tracking of the held-out references; JSON-serialisable).

Each iteration leaves one :class:`IterationRecord` in ``records`` (and in ``state.json``).

The ablations of Sections 4.4-4.5 are switches: ``data_increment=False`` keeps D = D(0),
``dimension_increment=False`` keeps n = n(0). A baseline is ``max_iterations=0``.

The loop is here; its files are :class:`tkoop.storage.ChainStore`'s. Resumable, with
nothing lost or duplicated. Everything an iteration produces is written atomically before
the iteration's record: ``models/T{j}.pt``, ``tracking/T{j}.pt``, then
``state.json`` (the records). D_incre rows are appended in place to ``increments/`` (a
:class:`~tkoop.data.TrajectoryDataset`) and each record stores that dataset's row count;
a restarted run first truncates ``increments/`` to the last record's count, then re-does
the unfinished iteration from its saved files (the tracking of T(j) is never repeated once
saved, and training is seeded), so a run killed at any moment ends with the same models,
data and metrics as an uninterrupted one. The tests check this by SIGKILLing runs at the
worst moments: the environment variable ``TKOOP_KILL_AT=<stage>:<iteration>`` (stage
``train``, ``track`` or ``extend``) makes the process kill itself right after that stage's
work and before its result is saved (:func:`tkoop.rl.checkpoint.fault_point`);
``epoch:<e>`` kills a training after its epoch e, which resumes from ``models/T{j}.partial.pt``.
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from tkoop.data import TrajectoryDataset, TrajectoryUnion
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.options import SELECTION_SCORES
from tkoop.rl.checkpoint import fault_point
from tkoop.storage import ChainStore

if TYPE_CHECKING:
    from tkoop.tracking import TrackingResult


@dataclass
class IncrementalConfig:
    """Algorithm 1's switches. The ablations of Table 2 and a baseline:

    >>> IncrementalConfig(data_increment=False).dimension_increment   # "w/o Data.I."
    True
    >>> IncrementalConfig(dimension_increment=False).latent_dim       # "w/o Dim.I.": n stays
    384
    >>> IncrementalConfig(max_iterations=0).max_iterations            # a baseline: T(0) only
    0
    """

    latent_dim: int = 384  # n(0) (Table 5, Flat-Go2)
    latent_increment: int = 100  # delta_n (Appendix E.3)
    max_iterations: int = 3  # increments after T(0); the paper runs until TrackConverge
    data_increment: bool = True  # False: ablation "w/o Data.I." (Section 4.4)
    dimension_increment: bool = True  # False: ablation "w/o Dim.I." (Section 4.5)
    min_improvement: float = 0.0  # TrackConverge: T_sur(j) must exceed T_sur(j-1) by more
    patience: int = 1  # TrackConverge after this many iterations without improvement (paper: 1)
    # the increment references' survival TrackConverge reads: T_sur (the paper's joint
    # criterion) or T_sur_or_fall (a fall ends a robot's run too; not the paper's)
    select_on: str = "T_sur"

    def validate(self) -> None:
        if self.latent_dim < 1 or self.latent_increment < 0 or self.max_iterations < 0 \
                or self.patience < 1:
            raise TkoopConfigError("latent_dim >= 1, latent_increment >= 0 and "
                                   "max_iterations >= 0 and patience >= 1 are required")
        if self.select_on not in SELECTION_SCORES:
            raise TkoopConfigError(f"select_on must be one of {SELECTION_SCORES}, got "
                                   f"{self.select_on!r}")




@dataclass
class IterationRecord:
    """What iteration j of Algorithm 1 left behind (one entry of ``state.json``)."""

    iteration: int  # j
    latent_dim: int  # n(j)
    dataset_steps: int  # rows of D(j) that T(j) was trained on
    increment_steps: int  # rows of increments/ (D_incre(1..j)) when T(j) was trained
    train: dict[str, Any]  # the train callback's summary (epochs, final_loss, ...)
    evaluation: dict[str, Any] = field(default_factory=dict)  # the evaluate callback's output
    increment_T_sur: float | None = None  # T_sur of T(j) on the increment references
    increment_tracking: dict[str, Any] | None = None  # their tracking metrics
    seconds: float = 0.0  # wall time of the iteration (training, tracking, evaluation)
    model_sha256: str | None = None  # of models/T{j}.pt (None: a record from before the field)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    def score(self, select_on: str = "T_sur") -> float | None:
        """The increment references' ``select_on`` survival (None: not tracked there)."""
        if select_on == "T_sur" or self.increment_tracking is None:
            return self.increment_T_sur
        return float(self.increment_tracking[select_on])

    @classmethod
    def from_json(cls, payload: dict[str, Any]) -> IterationRecord:
        """Also reads the flat records of runs started before this class existed (the
        evaluation's keys beside the others)."""
        known = {f.name for f in fields(cls)}
        if "evaluation" not in payload:
            payload = {**{k: v for k, v in payload.items() if k in known},
                       "evaluation": {k: v for k, v in payload.items() if k not in known}}
        return cls(**payload)


TrainFn = Callable[..., tuple[nn.Module, dict]]  # (n, D, traj_ids, iteration=j, checkpoint=p)
TrackFn = Callable[[nn.Module], "TrackingResult"]  # tkoop.tracking.TrackingResult
EvaluateFn = Callable[[nn.Module], dict]


class IncrementalLearner:
    """Algorithm 1 for one method and seed, its files in ``run_dir``
    (:class:`tkoop.storage.ChainStore`; see the module doc).

    ``initial`` is D(0) and ``initial_train_ids`` the trajectories of it to train on (the
    rest stay held out for E_pre). ``save_model(model, summary) -> payload`` and
    ``load_model(payload) -> model`` (de)serialise models, e.g.
    :func:`tkoop.methods.model_payload` / :func:`tkoop.methods.load_model`.
    """

    def __init__(self, run_dir: str | pathlib.Path, initial: TrajectoryDataset,
                 initial_train_ids: torch.Tensor, cfg: IncrementalConfig, *, train: TrainFn,
                 track: TrackFn, evaluate: EvaluateFn,
                 save_model: Callable[[nn.Module, dict], dict],
                 load_model: Callable[[dict], nn.Module], loggers: tuple = (),
                 name: str = "incremental", track_last: bool = True) -> None:
        cfg.validate()
        # False: the last iteration (j = max_iterations) is not tracked on the increment
        # references; only right where nothing reads its T_sur (TrackConverge cannot fire
        # there and no D_incre follows), e.g. an ablation reported at its last iteration
        self.track_last = track_last
        self.store = ChainStore(run_dir)
        self.initial, self.train_ids, self.cfg = initial, torch.as_tensor(initial_train_ids), cfg
        self._train, self._track, self._evaluate = train, track, evaluate
        self._save_model, self._load_model = save_model, load_model
        self.loggers, self.name = loggers, name
        self.records: list[IterationRecord] = []
        saved = self.store.read_state()
        if saved is not None:
            # fields added after a run was started take their defaults (the old behaviour)
            saved_cfg = {**asdict(IncrementalConfig()), **saved["config"]}
            if saved_cfg != asdict(cfg) or saved["initial_steps"] != len(initial):
                raise TkoopConfigError(
                    f"{self.dir} holds a run with another configuration ({saved['config']}, "
                    f"D(0) of {saved['initial_steps']} rows): pick a new run directory, or "
                    f"delete this one to start over")
            self.records = [IterationRecord.from_json(r) for r in saved["records"]]

    @property
    def dir(self) -> pathlib.Path:
        return self.store.dir

    # ------------------------------------------------------------------ public
    @property
    def converged(self) -> bool:
        """TrackConverge fired (none of the last ``patience`` iterations improved T_sur on
        the best before them), or the iteration budget is spent."""
        if not self.records:
            return False
        if len(self.records) > self.cfg.max_iterations:
            return True
        scores = [r.score(self.cfg.select_on) for r in self.records]
        return track_converge_stop(scores, self.cfg.patience,
                                   self.cfg.min_improvement) is not None

    @property
    def best(self) -> IterationRecord:
        """The record with the highest survival (``cfg.select_on``) on the increment
        references (the earliest on a tie): the model Algorithm 1 returns (T(j) when T(j+1)
        stopped improving)."""
        if not self.records:
            raise TkoopConfigError("no iteration has finished yet: call run() first")
        scores = {r.iteration: r.score(self.cfg.select_on) for r in self.records}
        return max(self.records, key=lambda r: (
            -math.inf if scores[r.iteration] is None else scores[r.iteration], -r.iteration))

    def model(self, iteration: int) -> nn.Module:
        """T(iteration), its file checked against the SHA-256 its record holds."""
        return self._load_model(self.store.load_model(
            iteration, self.records[iteration].model_sha256))

    def bootstrap(self, other: IncrementalLearner, iterations: int = 1) -> None:
        """Starts from ``other``'s first ``iterations`` iterations (models, tracking data,
        D_incre, records): the ablations share T(0) (same n(0), D(0), seed); a run with
        another stopping rule shares every iteration the two have in common."""
        if self.records or not other.records:
            return
        copied = other.records[:iterations]
        self.store.copy_from(other.store, [r.iteration for r in copied],
                             copied[-1].increment_steps)
        keep_data = self.cfg.data_increment and other.cfg.data_increment
        self.records = [r if keep_data else replace(r, increment_steps=0) for r in copied]
        self._commit()
        for record in self.records:
            self._log(record)

    def run(self, progress: bool = True, iterations: int | None = None
            ) -> list[IterationRecord]:
        """Runs (or resumes) Algorithm 1 until TrackConverge or ``max_iterations``, or
        until ``iterations`` records exist (e.g. 1: T(0) alone, which a later call
        continues)."""
        increments = self.store.increments()
        if increments is not None:
            increments.truncate(self.records[-1].increment_steps if self.records else 0)
        elif self.records and self.records[-1].increment_steps:
            increments = self._rebuild_increments()
        while not self.converged and (iterations is None or len(self.records) < iterations):
            j = len(self.records)
            start = time.perf_counter()
            n = self.cfg.latent_dim
            if self.cfg.dimension_increment:
                n += j * self.cfg.latent_increment
            if j > 0 and self.cfg.data_increment:
                increments = self._append_increment(j, increments)
                fault_point("extend", j)
            record = self._iteration(j, n, increments)
            record.seconds = time.perf_counter() - start
            self.records.append(record)
            self._commit()
            self._log(record)
            if progress:
                score = record.increment_T_sur
                print(f"[{self.name}] T({j}): n {n}, |D| {record.dataset_steps}, T_sur "
                      f"increment refs {math.nan if score is None else score:.1f} "
                      f"({record.seconds:.0f} s)")
        return self.records

    # ------------------------------------------------------------------ steps
    def training_data(self, iteration: int) -> tuple[TrajectoryUnion, torch.Tensor]:
        """(D(j), trajectory ids trained on) of a finished iteration j: D(0)'s training split
        and the D_incre rows that existed when T(j) was trained."""
        return self._union(self.store.increments(), self.records[iteration].increment_steps)

    def _union(self, increments: TrajectoryDataset | None, steps: int
               ) -> tuple[TrajectoryUnion, torch.Tensor]:
        data = TrajectoryUnion([(self.initial, len(self.initial)),
                                *([(increments, steps)] if increments is not None else [])])
        inc_ids = torch.unique(data.rows.get("traj_id")[len(self.initial):])
        return data, torch.cat([self.train_ids, inc_ids])

    def _iteration(self, j: int, n: int, increments: TrajectoryDataset | None
                   ) -> IterationRecord:
        inc_steps = len(increments) if increments is not None else 0
        data, ids = self._union(increments, inc_steps)
        if self.store.has_model(j):  # saved by a process stopped before its commit: no
            payload = self.store.load_model(j)  # record holds its hash yet
            model, summary = self._load_model(payload), payload["summary"]
        else:
            model, summary = self._train(n, data, ids, iteration=j,
                                         checkpoint=self.store.partial_model_path(j))
            fault_point("train", j)
            self.store.save_model(j, {**self._save_model(model, summary), "summary": summary})
        model.eval()
        record = IterationRecord(
            iteration=j, latent_dim=n, increment_steps=inc_steps,
            dataset_steps=int(data.rows[torch.isin(data.rows.get("traj_id"), ids)].shape[0]),
            train={k: v for k, v in summary.items() if k != "history"},
            model_sha256=self.store.model_sha256(j))
        if self.cfg.max_iterations > 0 and (self.track_last or j < self.cfg.max_iterations):
            metrics = self._tracking(j, model)["metrics"]
            record.increment_T_sur, record.increment_tracking = float(metrics["T_sur"]), metrics
        record.evaluation = self._evaluate(model)
        return record

    def _tracking(self, j: int, model: nn.Module) -> dict[str, Any]:
        """T(j)'s tracking of the increment references (``metrics``, ``data``, ``valid``):
        saved once, never tracked again."""
        cached = self.store.load_tracking(j)
        if cached is not None:
            return cached
        result = self._track(model)
        fault_point("track", j)
        self.store.save_tracking(j, result.metrics, result.data, result.valid)
        return {"metrics": result.metrics, "data": result.data, "valid": result.valid}

    def _append_increment(self, j: int, increments: TrajectoryDataset | None
                          ) -> TrajectoryDataset:
        """D(j) = D(j-1) U D_incre(j), D_incre(j) = the tracking data of T(j-1)."""
        tracked = self._tracking(j - 1, self.model(j - 1))
        data, valid = tracked["data"], tracked["valid"]
        if increments is None:
            keys = [k for k in self.initial.rows.keys() if k not in ("traj_id", "step")
                    and k in data.keys()]
            increments = self.store.create_increments(
                self.initial, data[0, 0].select(*keys),
                capacity=max(1, self.cfg.max_iterations) * data.numel())
        increments.extend(data.select(*[k for k in increments.rows.keys()
                                        if k not in ("traj_id", "step")]), valid)
        return increments

    def _rebuild_increments(self) -> TrajectoryDataset:
        """D_incre(1..j) of the finished iterations again, when ``increments/`` is gone (a
        run moved to another machine without it): D_incre(i) is T(i-1)'s tracking of the
        increment references, read from ``tracking/T{i-1}.pt`` or, where that is gone too,
        tracked again from ``models/T{i-1}.pt`` (seeded: the same data on one machine,
        equal to rounding on another). Refused when the rows rebuilt differ in number from
        the records'."""
        increments = None
        for j in range(1, len(self.records)):
            increments = self._append_increment(j, increments)
            want = self.records[j].increment_steps
            if len(increments) != want:
                raise TkoopDataError(
                    f"{self.dir}: rebuilding increments/ gave {len(increments)} rows for "
                    f"T({j}), its record says {want}: the models or tracking files are not "
                    f"the ones this chain's state.json was written with; restore the "
                    f"chain's increments/ folder, or delete the chain to retrain it")
        return increments

    def _commit(self) -> None:
        self.store.commit(self.name, asdict(self.cfg), len(self.initial),
                          [r.to_json() for r in self.records])

    def _log(self, record: IterationRecord) -> None:
        as_json = record.to_json()
        flat = {}
        for key, value in [*as_json.pop("evaluation").items(), *as_json.items()]:
            if isinstance(value, dict):
                flat.update({f"{key}/{k}": v for k, v in value.items()
                             if isinstance(v, (int, float))})
            elif isinstance(value, (int, float)):
                flat[key] = value
        for logger in self.loggers:
            logger.log_metrics(flat, step=record.iteration)


def track_converge_stop(scores: list[float], patience: int = 1,
                        min_improvement: float = 0.0) -> int | None:
    """The iteration at which TrackConverge stops a chain with T_sur ``scores`` (per
    iteration), or None if it never fires: the first j such that none of iterations
    j - patience + 1..j beat the best before them by more than ``min_improvement``.

    >>> track_converge_stop([130.0, 80.0, 165.0])        # the paper's rule: stops at T(1)
    1
    >>> track_converge_stop([130.0, 80.0, 165.0], patience=2) is None
    True
    """
    for j in range(patience, len(scores)):
        before = max(scores[:j - patience + 1])
        if not any(s > before + min_improvement for s in scores[j - patience + 1:j + 1]):
            return j
    return None


def track_converge_selection(scores: list[float], patience: int = 1,
                             min_improvement: float = 0.0) -> int:
    """The iteration Algorithm 1 returns for a chain with T_sur ``scores``: the best (the
    earliest on a tie) among the iterations run until TrackConverge stops it.

    >>> track_converge_selection([130.0, 80.0, 165.0])   # stops at T(1), returns T(0)
    0
    >>> track_converge_selection([130.0, 150.0, 165.0])  # never stops: the best, T(2)
    2
    """
    stop = track_converge_stop(scores, patience, min_improvement)
    seen = scores if stop is None else scores[:stop + 1]
    return max(range(len(seen)), key=lambda j: (seen[j], -j))
