"""Reference tracking in LeggedEnv (Sections 4.1, 4.3; Appendix E.4).

All references are tracked in parallel, one robot each, for ``steps`` control steps (200,
the T_sur bound) starting at ``start_index`` (the authors start at 20). Each robot starts
on the noisy reference's state x_hat at the start index (quaternion renormalised; root x, y
and, for humanoids, the orientation taken from the reference's MuJoCo state), and at step t
the controller sees the window x_hat_{t+1..t+H}. Controllers:

- an MPC policy (:class:`tkoop.control.policy.KoopmanMPCPolicy`): ``mpc_controller``;
- ``replay``: the reference's own recorded actions, open loop;
- ``ppo``: the walking policy that made the references, given their commands (and, for a
  gait-clock policy, the clock it had at each reference index: :class:`ppo_controller`).

Push protocol: every ``push_interval_s`` the bases get a horizontal velocity kick drawn
from U(-k, k)^2 [m/s], seeded (IsaacLab's push event); k = 0 is the plain protocol.

Errors are measured against the clean reference R (the noisy R-hat is what is tracked;
``reference_key="state"`` tracks R itself, a diagnostic); env terminations are off, failure
is eps_fail on the joint error (Table 4). A robot whose simulation goes unstable (the env
restarts it on the standing pose and reports it terminated) has failed at that step: its
T_sur ends there and the jump never enters the data.

Action bounds (``bounds``): ``"reference"`` (default, the authors' clamp) boxes each robot's
MPC to the per-joint [min, max] of its own reference's actions, intersected with the joint
range; ``"joint"`` uses the joint range alone.

The tracking data come back as rows [N, steps + 1] (state index s = 0 is the start, s = k + 1
follows step k) with a validity mask that keeps each robot's states up to and including the
first failing one plus ``failure_margin`` more, and none from an unstable restart on:
D_incre, failures included. With ``cut_at_fall`` the mask also ends ``failure_margin``
states after the robot's first fall (:func:`tkoop.metrics.tracking.first_fall`), whichever
comes first: the road to the fall stays in the data, the robot lying on the ground does not
(the authors' episodes end at base contact; the joint criterion alone never fires there).

The state's orientation block follows the env (``state_orientation`` of
:func:`make_tracking_env`); a start state takes the reference's quaternion when the state
holds one, and the orientation of the reference's MuJoCo state otherwise (a gravity block
is a function of it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from tkoop.envs import LeggedEnv
from tkoop.envs.gait import GaitConfig, clock_observation, foot_phases
from tkoop.envs.kinematics import MjStateLayout, base_kinematics
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.metrics import TrackingTrajectories, tracking_metrics
from tkoop.metrics.tracking import bootstrap_ci, first_fall, wilson_interval
from tkoop.options import TRACKING_BOUNDS


@dataclass
class TrackingConfig:
    steps: int = 200
    start_index: int = 20
    horizon: int = 16
    push_velocity: float = 0.0  # [m/s]; 0: plain protocol
    push_interval_s: float = 1.5
    failure_margin: int = 10  # states kept in the data after a robot's first failing state
    cut_at_fall: bool = False  # True: the data also end failure_margin states after the first
    # fall (base below the fall height or tilted past 60 degrees), as the authors' episodes
    # end at base contact; False: the joint criterion alone ends them
    seed: int = 0
    bounds: str = "reference"  # reference: each reference's own action range (authors); joint
    reference_key: str = "state_noisy"  # what is tracked: R-hat (paper); "state": R itself

    def validate(self) -> None:
        if self.bounds not in BOUNDS:
            raise TkoopConfigError(f"tracking bounds must be one of {BOUNDS}, got "
                                   f"{self.bounds!r}")
        if self.reference_key not in ("state_noisy", "state"):
            raise TkoopConfigError(f"reference_key must be 'state_noisy' (R-hat) or 'state' "
                                   f"(R), got {self.reference_key!r}")
        if self.failure_margin < 0:
            raise TkoopConfigError("failure_margin must be >= 0")


BOUNDS = TRACKING_BOUNDS


@dataclass(frozen=True)
class TrackingResult:
    """What :func:`track` returns for N references tracked ``steps`` control steps.

    ``metrics`` is the summary (:mod:`tkoop.metrics.tracking`: T_sur and the errors of
    Appendix E.4 with 95 % intervals; the fall share, ``T_sur_or_fall``, ``unstable_share``
    and, under a QP, ``qp_unconverged_share``: :func:`run_extras`); ``per_robot`` the
    same per robot, (N,) each."""

    metrics: dict[str, Any]
    per_robot: dict[str, torch.Tensor]
    data: TensorDict  # [N, steps + 1]: state index s = 0 is the start, s = k + 1 follows step k
    valid: torch.Tensor  # [N, steps + 1] bool: the rows kept for D_incre
    unstable_at: torch.Tensor  # (N,) first step the simulation went unstable; steps: never
    fallen_at: torch.Tensor  # (N,) first step the robot had fallen; steps: never
    qp_counts: tuple[int, int] | None  # (QP solves, unconverged ones); None without a QP
    joint_pos: torch.Tensor  # [N, steps, J] measured joint positions [rad]
    ref_joint_pos: torch.Tensor  # [N, steps, J] the clean reference's
    reference_mj_state: torch.Tensor  # [N, steps + 1, nstate] the clean reference, as data
    scene: dict[str, Any]  # robot, terrain, terrain_seed, control_dt (what tkoop.render needs)

    @property
    def T_sur(self) -> float:
        """The paper's survival time [control steps], mean over the references."""
        return float(self.metrics["T_sur"])

    @property
    def num_references(self) -> int:
        return int(self.unstable_at.shape[0])


def references_tensor(trajectories: list[TensorDict]) -> TensorDict:
    """Stacks equal-length reference trajectories ([L] TensorDicts) into [N, L]."""
    lengths = {t.batch_size[0] for t in trajectories}
    if len(lengths) != 1:
        raise TkoopDataError(f"references must share one length, got {sorted(lengths)}")
    return torch.stack(trajectories, 0)


def _mj_layout(env: LeggedEnv) -> MjStateLayout:
    return MjStateLayout(env.robot.model.nq, env.robot.model.nv)


def start_state(env: LeggedEnv, refs: TensorDict, index: int, key: str = "state_noisy"
                ) -> tuple[torch.Tensor, ...]:
    """qpos, qvel of the (noisy, by default) reference state at ``index`` (module doc)."""
    sl = env.layout.slices()
    x = refs[key][:, index].double()
    qpos, qvel = (t.clone() for t in _mj_layout(env).split(refs["mj_state"][:, index].double()))
    qpos[:, env.robot.qpos_adr] = x[:, sl["joint_pos"]]
    qvel[:, env.robot.dof_adr] = x[:, sl["joint_vel"]]
    qpos[:, 2] = x[:, sl["base_height"]].squeeze(-1)
    if env.layout.orientation == "quat":
        quat = x[:, sl["base_quat"]]
        qpos[:, 3:7] = quat / quat.norm(dim=-1, keepdim=True)
    qvel[:, 0:3] = x[:, sl["base_lin_vel"]]
    rot = torch.from_numpy(base_kinematics(qpos.numpy(), qvel.numpy()).rot)
    qvel[:, 3:6] = (rot.transpose(-1, -2) @ x[:, sl["base_ang_vel"]].unsqueeze(-1)).squeeze(-1)
    return qpos, qvel


def _trajectories(env: LeggedEnv, states: torch.Tensor, mj_states: torch.Tensor
                  ) -> TrackingTrajectories:
    sl = env.layout.slices()
    qpos, qvel = _mj_layout(env).split(mj_states.double())
    lead = qpos.shape[:-1]
    kin = base_kinematics(qpos.reshape(-1, qpos.shape[-1]).numpy(),
                          qvel.reshape(-1, qvel.shape[-1]).numpy())
    as_tensor = lambda a: torch.from_numpy(np.ascontiguousarray(a)).reshape(*lead, -1)
    return TrackingTrajectories(states[..., sl["joint_pos"]].double(),
                                states[..., sl["joint_vel"]].double(), qpos[..., 0:3],
                                as_tensor(kin.quat), qvel[..., 0:3], as_tensor(kin.ang_vel_w))


class TrackingController(Protocol):
    """What :func:`track` drives: the action [N, m] for the tracking TensorDict (``state``,
    ``reference`` window, ``ref_action``, ``episode_step``, and the per-robot action box
    ``action_low`` / ``action_high`` when the tracking sets one); ``reset`` before a run;
    ``qp_counts``: (QP solves, unconverged ones) so far, None without a QP. Every controller
    here implements it (:class:`mpc_controller`, :class:`ppo_controller`,
    :data:`replay_controller`); a plain function becomes one through
    :class:`function_controller`."""

    def __call__(self, td: TensorDict) -> torch.Tensor: ...

    def reset(self) -> None: ...

    def qp_counts(self) -> tuple[int, int] | None: ...


class function_controller:  # lower case: used like the function it wraps
    """A stateless function of the tracking TensorDict as a :class:`TrackingController`."""

    def __init__(self, fn: Callable[[TensorDict], torch.Tensor]) -> None:
        self.fn = fn

    def __call__(self, td: TensorDict) -> torch.Tensor:
        return self.fn(td)

    def reset(self) -> None:
        pass

    def qp_counts(self) -> None:
        return None


class mpc_controller:  # lower case: used like the function it was
    """An MPC policy (:class:`tkoop.control.policy.KoopmanMPCPolicy` or
    :class:`tkoop.control.sampling.SamplingMPCPolicy`) as a tracking controller: reads the
    per-robot action box (``action_low``/``action_high``) when the tracking sets one;
    picklable."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def __call__(self, td: TensorDict) -> torch.Tensor:
        return self.policy(td["state"], td["reference"], td.get("action_low", None),
                           td.get("action_high", None))

    def reset(self) -> None:
        self.policy.reset()

    def qp_counts(self) -> tuple[int, int] | None:
        """(QP solves, unconverged ones) so far; None for a controller without a QP."""
        return self.policy.qp_counts()


def model_controller(method: str, model: torch.nn.Module, u_min: torch.Tensor,
                     u_max: torch.Tensor, horizon: int, Q: float, R: float,
                     nndm: dict | None = None, seed: int = 0, S: float = 0.0,
                     qp_scaling: str = "none") -> Callable:
    """The MPC of a trained model: Eq. 5 for the Koopman models (DKAC through its virtual
    input, DKRL per cluster), sampling MPC for NNDM (``nndm``: num_candidates, horizon,
    iterations). ``qp_scaling``: the box-QP solver's (:class:`tkoop.control.BoxQP`)."""
    from tkoop.control.policy import KoopmanMPCPolicy
    from tkoop.control.sampling import SamplingMPCPolicy
    from tkoop.methods import method_spec

    if method_spec(method).controller == "sampling":
        nndm = dict(nndm or {})
        policy = SamplingMPCPolicy(model, int(nndm.pop("horizon", 8)), u_min, u_max, Q=Q, R=R,
                                   seed=seed, **nndm)
    else:
        policy = KoopmanMPCPolicy(model, horizon, u_min, u_max, Q=Q, R=R, S=S,
                                  solver_options={"scaling": qp_scaling})
    return mpc_controller(policy)


def _recorded_action(td: TensorDict) -> torch.Tensor:
    return td["ref_action"]


replay_controller = function_controller(_recorded_action)  # the reference's own actions


class ppo_controller:  # lower case: used like the function it was
    """The walking policy as a tracking controller (its deterministic action); picklable, so
    that sharded tracking can send it to worker processes.

    A policy trained with a gait clock (``gait``, :mod:`tkoop.envs.gait`: the bipeds)
    observes (sin, cos) of its clock after the tracking env's observation. The clock is the
    one the policy had when it recorded the reference: datasets record each trajectory from
    its episode's reset, so at reference index t (``td["episode_step"]``, which
    :func:`track` sets) the policy's clock read phi = (t * control_dt / period) mod 1.
    :meth:`from_checkpoint` reads both from the policy's own env config."""

    def __init__(self, actor, gait: GaitConfig | None = None,
                 control_dt: float | None = None) -> None:
        if gait is not None and control_dt is None:
            raise TkoopConfigError("a gait clock needs the policy's control_dt [s]")
        self.actor, self.gait, self.control_dt = actor, gait, control_dt

    @classmethod
    def from_checkpoint(cls, path: str) -> ppo_controller:
        """The controller of a deployable walking policy (``policy.pt``) with its clock."""
        from tkoop.rl.ppo import load_walking_policy, make_env

        actor, blob = load_walking_policy(path)
        env_cfg = blob["config"]["env"]
        if not env_cfg.get("gait"):
            return cls(actor)
        env = make_env(env_cfg, num_envs=1)  # the policy's own env: its clock and control_dt
        try:
            return cls(actor, env.cfg.gait, env.control_dt)
        finally:
            env.close()

    def observation(self, td: TensorDict) -> torch.Tensor:
        if self.gait is None:
            return td["observation"]
        if "episode_step" not in td.keys():
            raise TkoopDataError("a gait-clock policy needs td['episode_step'] (the reference "
                                 "index; tkoop.tracking.track sets it)")
        phases = foot_phases(td["episode_step"], self.control_dt, self.gait)
        return torch.cat([td["observation"], clock_observation(phases)], -1)

    def __call__(self, td: TensorDict) -> torch.Tensor:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(TensorDict(observation=self.observation(td),
                                         batch_size=td.batch_size))["action"]

    def reset(self) -> None:
        pass  # a feed-forward actor: nothing to forget between runs

    def qp_counts(self) -> None:
        return None


def increment_mask(t_sur: torch.Tensor, fallen_at: torch.Tensor, unstable_at: torch.Tensor,
                   steps: int, failure_margin: int, cut_at_fall: bool = False) -> torch.Tensor:
    """(N, steps + 1) bool: the tracked states that enter D_incre. State s = k + 1 follows
    step k, so robot i first fails at state T_sur_i + 1 and first lies fallen at state
    fallen_at_i + 1; kept are the states up to the first failing one plus
    ``failure_margin`` (and, with ``cut_at_fall``, up to the first fallen one plus the
    margin, whichever is earlier), none from an unstable restart on (state unstable_at + 1).

    >>> increment_mask(torch.tensor([5]), torch.tensor([1]), torch.tensor([8]), 8, 2,
    ...                cut_at_fall=True).int().tolist()    # fell at step 1: states 0..4
    [[1, 1, 1, 1, 1, 0, 0, 0, 0]]
    """
    index = torch.arange(steps + 1)[None]
    last_kept = t_sur.long() + 1 + failure_margin
    if cut_at_fall:
        last_kept = torch.minimum(last_kept, fallen_at.long() + 1 + failure_margin)
    return (index <= last_kept[:, None]) & (index <= unstable_at.long()[:, None])


def run_extras(t_sur: torch.Tensor, unstable_at: torch.Tensor, fallen_at: torch.Tensor,
               steps: int, qp_counts: tuple[int, int] | None = None) -> dict:
    """The metrics beside the paper's: the share of robots whose simulation went unstable;
    the share that fell (``fall_share``, with its 95 % Wilson interval ``fall_share_ci``);
    falls that the joint criterion misses (the base down or tipped while the joints still
    follow their targets) and survival counting them too (``T_sur_or_fall``, not the paper's
    T_sur); the share of unconverged QP solves from ``qp_counts`` = (solves, unconverged)."""
    t_sur = t_sur.long()
    with_falls = torch.minimum(t_sur, fallen_at).double()
    fell = int((fallen_at < steps).sum())
    out = {"unstable_share": float((unstable_at < steps).double().mean()),
           "fall_share": fell / max(len(fallen_at), 1),
           "fall_share_ci": wilson_interval(fell, len(fallen_at)) if len(fallen_at)
           else [float("nan"), float("nan")],
           "missed_fall_share": float((fallen_at < t_sur).double().mean()),
           "T_sur_or_fall": float(with_falls.mean()), "T_sur_or_fall_ci": bootstrap_ci(with_falls)}
    if qp_counts is not None:
        solves, unconverged = qp_counts
        out["qp_unconverged_share"] = unconverged / max(solves, 1)
    return out


@torch.no_grad()
def track(env: LeggedEnv, controller: TrackingController, refs: TensorDict,
          cfg: TrackingConfig, eps_fail: float, progress: bool = True) -> TrackingResult:
    """Tracks ``refs`` [N, L] (keys state, state_noisy, action, command, mj_state) with
    ``controller``, one robot a reference (:class:`TrackingResult`)."""
    cfg.validate()
    n, length = refs.batch_size
    if n != env.num_envs:
        raise TkoopDataError(f"{n} references for {env.num_envs} robots: build the env with "
                             f"num_envs={n}")
    if length < cfg.start_index + cfg.steps + 1:
        raise TkoopDataError(f"references of {length} steps are too short for start "
                             f"{cfg.start_index} + {cfg.steps} steps")
    last = length - 1
    window_index = lambda t: torch.clamp(torch.arange(t + 1, t + 1 + cfg.horizon), max=last)
    qpos, qvel = start_state(env, refs, cfg.start_index, cfg.reference_key)
    td = env.reset(TensorDict(qpos=qpos, qvel=qvel, command=refs["command"][:, cfg.start_index],
                              batch_size=[n]), set_state=True)
    controller.reset()
    counts0 = controller.qp_counts()
    box = {}
    if cfg.bounds == "reference":  # the authors' clamp: each reference's own action range
        box = {"action_low": refs["action"].amin(1), "action_high": refs["action"].amax(1)}
    generator = torch.Generator().manual_seed(cfg.seed)
    push_every = max(1, round(cfg.push_interval_s / env.control_dt))
    unstable_at = torch.full((n,), cfg.steps, dtype=torch.long)  # first unstable step
    states, mj_states, actions = [td["state"]], [td["mj_state"]], []
    for k in tqdm(range(cfg.steps), desc="track", unit="step", disable=not progress):
        t = cfg.start_index + k
        td.set("reference", refs[cfg.reference_key][:, window_index(t)])
        td.set("ref_action", refs["action"][:, t])
        td.set("episode_step", torch.full((n,), t, dtype=torch.long))  # the reference's index
        td.update(box)
        action = controller(td)
        actions.append(action)
        td = env.step(td.set("action", action))["next"]
        # tracking envs terminate only on an unstable simulation (restarted on the pose)
        broke = td["terminated"].reshape(n) & (unstable_at == cfg.steps)
        unstable_at[broke] = k
        if cfg.push_velocity > 0 and (k + 1) % push_every == 0:
            kick = (torch.rand(n, 3, generator=generator, dtype=torch.float64) * 2 - 1
                    ) * cfg.push_velocity
            kick[:, 2] = 0.0
            td.update(env.push(kick))
        states.append(td["state"])
        mj_states.append(td["mj_state"])
    states, mj_states = torch.stack(states, 1), torch.stack(mj_states, 1)
    span = slice(cfg.start_index + 1, cfg.start_index + cfg.steps + 1)
    measured = _trajectories(env, states[:, 1:], mj_states[:, 1:])
    reference = _trajectories(env, refs["state"][:, span], refs["mj_state"][:, span])
    result = tracking_metrics(measured, reference, eps_fail, dt=env.control_dt,
                              failed_at=unstable_at)
    fallen_at = first_fall(measured.root_pos, measured.root_quat, env.spec.fall_height)
    qp_counts = None
    if counts0 is not None:
        qp_counts = tuple(b - a for a, b in zip(counts0, controller.qp_counts()))
    metrics = {**result.summary, **run_extras(result.per_robot["T_sur"], unstable_at,
                                              fallen_at, cfg.steps, qp_counts)}
    keep = increment_mask(result.per_robot["T_sur"], fallen_at, unstable_at, cfg.steps,
                          cfg.failure_margin, cfg.cut_at_fall)
    actions.append(actions[-1])
    data = TensorDict(state=states, action=torch.stack(actions, 1), mj_state=mj_states,
                      command=refs["command"][:, cfg.start_index:cfg.start_index + 1].expand(
                          n, cfg.steps + 1, -1), batch_size=[n, cfg.steps + 1])
    return TrackingResult(
        metrics=metrics, per_robot=result.per_robot, data=data, valid=keep,
        unstable_at=unstable_at, fallen_at=fallen_at, qp_counts=qp_counts,
        joint_pos=measured.joint_pos, ref_joint_pos=reference.joint_pos,
        reference_mj_state=refs["mj_state"][:, span.start - 1:span.stop],
        scene={"robot": env.robot.spec.name, "terrain": env.terrain,
               "terrain_seed": env.cfg.terrain_seed, "control_dt": env.control_dt})


def make_tracking_env(robot: str, num_envs: int, terrain: str = "flat", steps: int = 200,
                      seed: int = 0, state_orientation: str | None = None) -> LeggedEnv:
    """A LeggedEnv for tracking: no env terminations (eps_fail decides failure), no time-out
    inside the run, commands held (the ppo row is given the references' commands)."""
    from tkoop.envs import CommandConfig, LeggedEnvConfig, TerminationConfig

    cfg = LeggedEnvConfig(max_episode_steps=steps + 10,
                          commands=CommandConfig(resample_interval_s=None),
                          termination=TerminationConfig(base_contact=False, max_tilt_deg=None,
                                                        min_base_height=-np.inf),
                          state_orientation=state_orientation)
    return LeggedEnv(robot, num_envs=num_envs, terrain=terrain, seed=seed, config=cfg)
