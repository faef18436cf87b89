"""One test suite (robot x terrain) wired for Algorithm 1 and its comparison (Section 4).

:func:`load_suite` reads D(0) and R-hat and makes the two splits the runs need:

- D(0) trajectories: a held-out share for E_pre(k) (Section 4.2), the rest for training;
- references: ``eval_references`` held out for evaluation only, the rest feed D_incre.
  The paper tracks the same repository it evaluates on; here the increments never see the
  evaluation references. Each increment reference is tracked from several start indices
  (``increment_offsets``), so one reference yields several 200-step windows of D_incre.

:class:`SuiteRunner` turns a method's configuration into the ``train`` / ``track`` /
``evaluate`` callables of :class:`tkoop.algorithms.IncrementalLearner`; what ``evaluate``
stores in each :class:`~tkoop.algorithms.IterationRecord` reads back as a
:class:`HeldOutEvaluation`.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, replace
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn

from tkoop.algorithms.dagger import dagger_through_mpc
from tkoop.control.box_qp import check_scaling
from tkoop.control.learning import (
    DemonstrationRecorder,
    ImitationConfig,
    LearnedMPCCost,
    MPCImitationLoss,
    demonstrations,
)
from tkoop.data import TrajectoryDataset, TrajectoryUnion
from tkoop.data.dataset import STD_FLOOR, floored_std
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.methods import MethodConfig, build_loss, build_model, dataset_statistics
from tkoop.metrics import kstep_prediction_error
from tkoop.models.koopman import StateNormalizer
from tkoop.options import NORMALIZATIONS
from tkoop.robots import get_robot_spec, load_robot
from tkoop.robots.spec import StateLayout
from tkoop.sharded_tracking import ControllerSpec, ShardConfig, track_sharded
from tkoop.tracking import (
    TrackingConfig,
    TrackingResult,
    make_tracking_env,
    model_controller,
    references_tensor,
    track,
)
from tkoop.training import TrainConfig, train_world_model


@dataclass(frozen=True)
class HeldOutEvaluation:
    """One model on the suite's held-out data: E_pre(k) on held-out D(0) and the tracking
    of the held-out references (plain protocol). Stored as JSON in
    :attr:`IterationRecord.evaluation <tkoop.algorithms.IterationRecord.evaluation>`."""

    E_pre: dict[str, float]  # str(k) -> E_pre(k), in D(0)'s units
    tracking: dict[str, Any]  # tracking metrics (T_sur, E_JrPE, ..., *_ci)
    example: tuple[list, list]  # the first reference: (joint_pos, ref_joint_pos) [T, m]

    @property
    def T_sur(self) -> float:
        return float(self.tracking["T_sur"])

    def to_json(self) -> dict[str, Any]:
        return {"E_pre": self.E_pre, "eval_T_sur": self.T_sur, "eval_tracking": self.tracking,
                "eval_example": list(self.example)}

    @classmethod
    def from_json(cls, payload: dict[str, Any]) -> HeldOutEvaluation:
        return cls(E_pre=payload["E_pre"], tracking=payload["eval_tracking"],
                   example=tuple(payload["eval_example"]))

    @classmethod
    def of(cls, record) -> HeldOutEvaluation:
        """The evaluation stored in an :class:`~tkoop.algorithms.IterationRecord`."""
        return cls.from_json(record.evaluation)


@dataclass
class Suite:
    initial: TrajectoryDataset  # D(0)
    train_ids: torch.Tensor  # D(0) trajectories trained on
    held_out: list[TensorDict]  # D(0) trajectories for E_pre(k)
    normalizer: StateNormalizer  # D(0)'s training split: one unit for every model's E_pre
    eval_refs: TensorDict  # [N_eval, L] held-out references (R and R-hat)
    increment_refs: TensorDict  # [N_inc * offsets, L'] windows of the other references
    eps_fail: float  # Table 4
    robot: str
    terrain: str
    layout: StateLayout | None = None  # D(0)'s state (None: the robot's paper layout)

    @property
    def state_orientation(self) -> str | None:
        return None if self.layout is None else self.layout.orientation

    def held_joints(self, tolerance: float = 1e-4) -> list[int]:
        """The joints D(0)'s policy never moved: their recorded targets vary by less than
        ``tolerance`` [rad] (a legs-only humanoid policy holds the others at q0, with
        1e-6 rad of exploration noise)."""
        std = self.initial.rows.get("action").double().std(0)
        return [int(i) for i in torch.nonzero(std < tolerance).flatten()]


def load_suite(initial_path: str, references_path: str, *, held_out: float = 0.1,
               eval_references: int = 64, increment_references: int | None = None,
               increment_offsets: tuple[int, ...] = (0,), seed: int = 0,
               eps_fail: float | None = None, state_std_floor: float = STD_FLOOR) -> Suite:
    initial = TrajectoryDataset.load(initial_path)
    refs = TrajectoryDataset.load(references_path, robot=initial.meta.robot)
    train_ids, held_ids = initial.split_ids(held_out, seed=seed)
    stats = dataset_statistics(initial, train_ids, state_std_floor)
    order = torch.randperm(refs.num_trajectories, generator=torch.Generator().manual_seed(seed))
    if eval_references >= refs.num_trajectories:
        raise TkoopDataError(f"{eval_references} evaluation references leave none of the "
                             f"{refs.num_trajectories} in {references_path} for D_incre")
    eval_ids = order[:eval_references].sort().values
    inc_ids = order[eval_references:][:increment_references].sort().values
    increment = references_tensor(refs.trajectories(inc_ids))
    longest = max(increment_offsets)
    windows = [increment[:, o:increment.shape[1] - longest + o] for o in increment_offsets]
    spec = get_robot_spec(initial.meta.robot)
    return Suite(initial=initial, train_ids=train_ids,
                 held_out=initial.trajectories(held_ids),
                 normalizer=StateNormalizer(stats["state_mean"], stats["state_std"]),
                 eval_refs=references_tensor(refs.trajectories(eval_ids)),
                 increment_refs=torch.cat(windows, 0),
                 eps_fail=eps_fail or spec.failure_threshold(initial.meta.terrain),
                 robot=spec.name, terrain=initial.meta.terrain,
                 layout=StateLayout.from_dict(initial.meta.state_layout))


@dataclass
class ControlConfig:
    """The MPC's weights. Eq. 5 with Q = F = I on the normalised state is the paper's
    (``Q: 1.0``, no ``state_weights``); ``state_weights`` (block name -> weight, see
    :meth:`tkoop.robots.StateLayout.weights`) and ``held_joint_weight`` (on the position and
    velocity of the joints D(0)'s policy never moved, :meth:`Suite.held_joints`) make Q a
    diagonal over the state blocks instead, times the scalar ``Q`` (not the paper's)."""

    Q: float | list[float] = 1.0  # on the normalised state (a list: diagonal over n'); F = Q
    state_weights: dict[str, float] | None = None  # block -> weight (None: 1 everywhere)
    held_joint_weight: float | None = None  # on the PD-held joints (None: as the others)
    R: float = 1e-3
    S: float = 0.0  # action smoothing sum_j ||u_j - u_{j-1}||^2 (0: the paper's Eq. 5)
    nndm_candidates: int = 32
    nndm_horizon: int = 8
    nndm_iterations: int = 1
    qp_scaling: str = "none"  # the box-QP solver's (tkoop.control.box_qp): none | jacobi

    def __post_init__(self) -> None:  # at config time, before any model is trained
        check_scaling(self.qp_scaling, "control.qp_scaling")
        if self.state_weights is not None:
            self.state_weights = {str(k): float(v) for k, v in dict(self.state_weights).items()}
        if (self.state_weights or self.held_joint_weight is not None) and not isinstance(
                self.Q, (int, float)):
            raise TkoopConfigError("control.Q must be a scalar when state_weights or "
                                   "held_joint_weight are set (they make the diagonal)")

    def state_cost(self, suite: Suite) -> float | list[float]:
        """Q of Eq. 5 on ``suite``'s state: the scalar ``Q``, or ``Q`` times the per-block
        weights (a diagonal over n')."""
        if not self.state_weights and self.held_joint_weight is None:
            return self.Q
        layout = suite.layout or get_robot_spec(suite.robot).state_layout
        joints = ({} if self.held_joint_weight is None else
                  dict.fromkeys(suite.held_joints(), float(self.held_joint_weight)))
        return [float(self.Q) * w for w in layout.weights(self.state_weights or {}, joints)]




class SuiteRunner:
    """The callables of :class:`~tkoop.algorithms.IncrementalLearner` for one method.

    ``normalization``: ``"current"`` normalises each T(j) with the state statistics of its
    own D(j) (the authors' code recomputes them every iteration); ``"initial"`` keeps D(0)'s
    for every T(j), so that the MPC's Q = I on the normalised state weighs the same physical
    errors in every iteration.
    """

    def __init__(self, suite: Suite, method: str, model_cfg: MethodConfig,
                 train_cfg: TrainConfig, tracking: TrackingConfig, control: ControlConfig,
                 ks: tuple[int, ...] = (1, 3, 6, 9, 12, 15), progress: bool = False,
                 normalization: str = "current",
                 epoch_schedule: tuple[int, ...] | None = None,
                 shards: ShardConfig | None = None) -> None:
        if normalization not in NORMALIZATIONS:
            raise TkoopConfigError(f"normalization must be one of {NORMALIZATIONS}, got "
                                   f"{normalization!r}")
        self.normalization = normalization
        self.suite, self.method, self.model_cfg = suite, method, model_cfg
        self.train_cfg, self.tracking, self.control = train_cfg, tracking, control
        self.ks, self.progress = ks, progress
        self.shards = shards  # tracking over workers (tkoop.sharded_tracking); None: one batch
        # J(j) of iteration j (the last entry repeats); None: train_cfg.epochs throughout
        self.epoch_schedule = tuple(epoch_schedule or (train_cfg.epochs,))
        meta = suite.initial.meta
        self.state_dim, self.action_dim = meta.state_layout["dim"], meta.action_dim

    def train(self, latent_dim: int, data: TrajectoryUnion, traj_ids: torch.Tensor,
              iteration: int = 0, checkpoint: str | os.PathLike | None = None
              ) -> tuple[nn.Module, dict]:
        epochs = self.epoch_schedule[min(iteration, len(self.epoch_schedule) - 1)]
        train_cfg = replace(self.train_cfg, epochs=int(epochs))
        stats = dataset_statistics(data, traj_ids, self.model_cfg.state_std_floor)
        if self.normalization == "initial":
            stats.update(state_mean=self.suite.normalizer.mean.clone(),
                         state_std=self.suite.normalizer.std.clone())
        cfg = replace(self.model_cfg, latent_dim=latent_dim)
        result = train_world_model(
            lambda: build_model(self.method, self.state_dim, self.action_dim, cfg, stats,
                                seed=self.train_cfg.seed),
            lambda model: build_loss(self.method, model, cfg), data, self.tracking.horizon,
            train_cfg, traj_ids=traj_ids, log_prefix=f"{self.method} n={latent_dim}",
            progress=self.progress, checkpoint=checkpoint)
        return result.model, {"epochs": result.epochs, "collapses": result.collapses,
                              "train_seconds": result.seconds,
                              "final_loss": result.history[-1]["loss"]}

    def controller_spec(self, model: nn.Module | None, controller=None) -> ControllerSpec:
        """The MPC of ``model`` with this runner's weights, or the fixed ``controller``."""
        c = self.control
        return ControllerSpec(method=self.method, model=model, horizon=self.tracking.horizon,
                              Q=c.state_cost(self.suite), R=c.R, S=c.S,
                              qp_scaling=c.qp_scaling, fixed=controller,
                              nndm={"num_candidates": c.nndm_candidates,
                                    "horizon": c.nndm_horizon,
                                    "iterations": c.nndm_iterations})

    def controller(self, model: nn.Module, env):
        return self.controller_spec(model).build(env, self.tracking.seed)

    def track(self, model: nn.Module | None, refs: TensorDict, push: float = 0.0,
              controller=None, one_batch: bool = False) -> TrackingResult:
        """Tracks ``refs`` with the MPC of ``model`` (or with ``controller``), in one batch
        or, with ``shards`` (unless ``one_batch``: a controller that records what it sees
        must stay in this process), over workers (:mod:`tkoop.sharded_tracking`)."""
        cfg = replace(self.tracking, push_velocity=push)
        if self.shards is not None and not one_batch:
            return track_sharded(self.suite.robot, self.suite.terrain, self.tracking.seed,
                                 self.controller_spec(model, controller), refs, cfg,
                                 self.suite.eps_fail, self.shards, progress=self.progress,
                                 state_orientation=self.suite.state_orientation)
        env = make_tracking_env(self.suite.robot, refs.batch_size[0], self.suite.terrain,
                                steps=self.tracking.steps, seed=self.tracking.seed,
                                state_orientation=self.suite.state_orientation)
        try:
            act = controller or self.controller(model, env)
            return track(env, act, refs, cfg, self.suite.eps_fail, progress=self.progress)
        finally:
            env.close()

    def with_control(self, control: ControlConfig) -> SuiteRunner:
        """The same runner with other MPC weights (e.g. learned ones)."""
        other = copy.copy(self)
        other.control = control
        return other

    def learn_through_mpc(self, model: nn.Module, cfg: ImitationConfig, *,
                          demo_stride: int = 4, initial_S: float = 1e-3,
                          training_data: tuple[TrajectoryUnion, torch.Tensor] | None = None,
                          expert=None, dagger_rounds: int = 0
                          ) -> tuple[nn.Module, ControlConfig, list[dict]]:
        """Fits the MPC cost and/or the model (a copy) so that the MPC's first action
        imitates the recorded actions of the increment references (training references
        only: the held-out ones never enter), :func:`tkoop.control.learning.fit_through_mpc`;
        ``training_data`` = (D(j), ids) feeds Eq. 6 while the model learns.

        DAgger (``dagger_rounds`` > 0, with the ``expert`` controller that made the
        references, e.g. :class:`tkoop.tracking.ppo_controller`;
        :func:`tkoop.algorithms.dagger_through_mpc`): after each fit, the MPC as learned so
        far tracks the increment references (plain protocol), the states it visits before
        each robot fails are labelled with the expert's actions (every ``demo_stride``-th
        step) and added to the demonstrations, and the fit continues on the union
        (``cfg.steps`` more, a fresh Adam). Returns the model, the control config with the
        (learned) weights and the history (its rows name their ``round``, the size of the
        demonstration set, and from round 1 on the increment references' T_sur under the
        MPC that collected them)."""
        if dagger_rounds < 0 or (dagger_rounds and expert is None):
            raise TkoopConfigError(f"dagger_rounds must be >= 0, and > 0 needs the expert "
                                   f"that labels the visited states (got {dagger_rounds}, "
                                   f"expert {expert!r})")
        if self.method not in ("incremental", "dkuc"):
            raise TkoopConfigError(f"learning through the MPC needs one linear operator "
                                   f"(incremental, dkuc), not {self.method!r}")
        model = copy.deepcopy(model)
        demos = demonstrations(self.suite.increment_refs, self.tracking.horizon,
                               stride=demo_stride)
        c = self.control
        start_S = initial_S if cfg.learn_cost else c.S
        cost = LearnedMPCCost(self.state_dim, self.action_dim, Q=float(c.Q), R=c.R, S=start_S)
        robot = load_robot(self.suite.robot, self.suite.terrain)
        loss = MPCImitationLoss(model, cost, self.tracking.horizon, floored_std(demos.action),
                                torch.as_tensor(robot.u_min), torch.as_tensor(robot.u_max),
                                qp_scaling=c.qp_scaling)
        kstep, batches = None, None
        if cfg.learn_model and training_data is not None:
            data, ids = training_data
            buffer = data.replay_buffer(
                self.tracking.horizon + 1, self.train_cfg.batch_size, traj_ids=ids,
                generator=torch.Generator().manual_seed(cfg.seed),
                weighting=self.train_cfg.replay_weighting)
            kstep, batches = build_loss(self.method, model, self.model_cfg), buffer.sample

        def collect(r: int) -> tuple:
            """The MPC as learned so far tracks the increment references; the states it
            visits before each robot fails, labelled by the expert."""
            control = self._learned_control(cost, cfg)
            recorder = DemonstrationRecorder(model_controller(
                self.method, model.eval(), loss.u_min, loss.u_max, self.tracking.horizon,
                Q=control.Q, R=control.R, S=control.S, qp_scaling=control.qp_scaling),
                expert, self.action_dim)
            out = self.track(None, self.suite.increment_refs, controller=recorder,
                             one_batch=True)
            return (recorder.demonstrations(out.per_robot["T_sur"], stride=demo_stride),
                    {"collected_T_sur": out.T_sur})

        history = dagger_through_mpc(loss, demos, cfg, rounds=dagger_rounds,
                                     collect=collect if dagger_rounds else None,
                                     kstep_loss=kstep, kstep_batches=batches,
                                     progress=self.progress)
        return model.eval(), self._learned_control(cost, cfg), history

    def _learned_control(self, cost: LearnedMPCCost, cfg: ImitationConfig) -> ControlConfig:
        """This runner's control config with ``cost``'s weights where the cost is learned."""
        if not cfg.learn_cost:
            return self.control
        learned = cost.as_config()
        return replace(self.control, Q=learned["Q"], R=learned["R"], S=learned["S"])

    def track_increment_refs(self, model: nn.Module) -> TrackingResult:
        return self.track(model, self.suite.increment_refs)

    def evaluate(self, model: nn.Module) -> dict:
        """E_pre(k) on held-out D(0) (D(0)'s units) and the held-out references, plain: a
        :class:`HeldOutEvaluation` as JSON (the learner stores it in the record)."""
        epre = kstep_prediction_error(model, self.suite.held_out, ks=self.ks,
                                      normalizer=self.suite.normalizer)
        out = self.track(model, self.suite.eval_refs)
        metrics = out.metrics
        # one reference's joint trajectories (Figure 3), so a later report needs no rerun
        example = (out.joint_pos[0].tolist(), out.ref_joint_pos[0].tolist())
        return HeldOutEvaluation({str(k): v for k, v in epre.items()}, metrics,
                                 example).to_json()
