"""LeggedEnv: N legged robots in MuJoCo as one batched TorchRL environment.

Timing (Section 4.1): physics at 5 ms (200 Hz), the action held for
``decimation = 4`` physics steps, so one ``env.step`` is 20 ms (50 Hz). The
action is the joint position target :math:`u_t` (absolute, rad); MuJoCo's
position actuators run the PD :math:`\\tau = k_p (u_t - j) - k_d \\dot j` inside
every physics step. All N robots advance in one ``mujoco.rollout`` call per
control step (C++ threads over a persistent pool), so no Python runs per
substep or per robot.

Keys written at reset and at every step (batch ``[N]``):

- ``"state"`` (N, n'): the paper's x_t, see :class:`tkoop.robots.StateLayout`
- ``"observation"`` (N, 12 + 3 J): base-frame linear and angular velocity,
  projected gravity, command (v_x, v_y, w_z), joint positions minus the default
  pose, joint velocities, last action minus the default pose (unscaled)
- ``"command"`` (N, 4): (v_x, v_y, w_z, heading) [m/s, m/s, rad/s, rad]
- ``"mj_state"`` (N, nstate) float64: MuJoCo's full physics state; resetting onto
  it and applying the same actions replays a run exactly
- ``("reward_terms", name)`` (N, 1): each unweighted reward term
- ``"reward"``, ``"done"``, ``"terminated"`` (fell), ``"truncated"`` (step limit)

The solver warm start is not carried across control steps, so ``mj_state`` is
the whole state: the same state and actions give the same trajectory.

Reset onto a given state: ``env.reset(td, set_state=True)`` with ``"mj_state"``
(N, nstate), or ``"qpos"`` (N, nq) and ``"qvel"`` (N, nv), optionally
``"command"`` (N, 3 or 4), in ``td``; only rows selected by ``"_reset"`` (all when
absent) are used.

A robot whose simulation diverges (non-finite state, or speeds above
``termination.max_joint_speed``) is put back on a fresh standing state, marked
terminated and counted in :attr:`LeggedEnv.unstable_resets`; the others go on.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch
from mujoco import rollout
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from tkoop.envs import rotations
from tkoop.envs.config import LeggedEnvConfig
from tkoop.envs.gait import clock_observation, foot_phases
from tkoop.envs.kinematics import BaseKinematics, MjStateLayout, base_kinematics
from tkoop.envs.rewards import REWARD_TERMS, RewardInputs
from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.robots import RobotModel, RobotSpec, get_robot_spec, load_robot

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class LeggedEnv(EnvBase):
    """Batched MuJoCo legged robot, ``batch_size == [num_envs]``.

    ``env.reset(td, set_state=True)`` honours ``"mj_state"`` / ``"qpos"`` + ``"qvel"``
    and ``"command"`` in ``td``; without ``set_state`` (TorchRL's auto-reset) a fresh
    standing state and a random command are drawn.

    Args:
        robot: a registered robot name (``go2``, ``a1``, ``anymal_d``, ``h1``, ``g1``)
            or a :class:`RobotSpec`.
        num_envs: N, robots simulated side by side (each in its own world).
        terrain: ``"flat"`` or ``"rough"``.
        device: where the tensors live; physics always runs on the CPU.
        seed: seeds commands, reset noise and spawn positions.
        config: :class:`LeggedEnvConfig`.
        model_path: a model file (Menagerie robots) or URDF path/URL (ANYmal D)
            to use instead of the default source.
        num_threads: physics threads (default: ``torch.get_num_threads()``, which is all
            cores unless a recipe's ``threads`` lowers it; at most N).

    Example:
        >>> env = LeggedEnv("go2", num_envs=2)
        >>> td = env.reset()
        >>> td["state"].shape
        torch.Size([2, 35])
        >>> env.close()
    """

    _supports_set_state = True

    def __init__(self, robot: str | RobotSpec = "go2", num_envs: int = 1, terrain: str = "flat",
                 *, device: str | torch.device = "cpu", seed: int = 0,
                 config: LeggedEnvConfig | None = None, model_path: str | None = None,
                 num_threads: int | None = None) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise TkoopConfigError(f"num_envs must be a positive int, got {num_envs!r}")
        self.cfg = config or LeggedEnvConfig()
        self.cfg.validate()
        spec = robot if isinstance(robot, RobotSpec) else get_robot_spec(robot)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.robot: RobotModel = load_robot(spec, terrain, terrain_seed=self.cfg.terrain_seed,
                                            model_path=model_path)
        self.spec = spec
        if self.cfg.gait is not None and len(spec.feet) < 2:
            raise TkoopConfigError(f"the gait clock needs the feet of {spec.name}: set "
                                   f"RobotSpec.feet (left first), or gait=None")
        self.terrain = terrain
        self.num_envs = num_envs
        self.layout = spec.layout(self.cfg.state_orientation)
        self.control_dt = self.robot.model.opt.timestep * self.cfg.decimation  # [s]
        self.unstable_resets = 0

        model = self.robot.model
        self._nq, self._nv = model.nq, model.nv
        self._nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
        self._mj = MjStateLayout(self._nq, self._nv)  # offsets inside the full physics state
        self._qpos, self._qvel = self._mj.qpos, self._mj.qvel
        self._height_column = self.layout.slices()["base_height"].start
        threads = num_threads or min(num_envs, torch.get_num_threads())
        self._pool = rollout.Rollout(nthread=threads)
        self._datas = [mujoco.MjData(model) for _ in range(threads)]
        self._models = [model] * num_envs  # skip_checks needs one model per robot
        self._phys = np.zeros((num_envs, self._nstate))  # current full physics state
        self._state_buf = np.zeros((num_envs, self.cfg.decimation, self._nstate))
        self._sens_buf = np.zeros((num_envs, self.cfg.decimation, model.nsensordata))
        self._template = self._fresh_state()  # (nstate,) standing at the origin

        f32 = dict(dtype=torch.float32, device=self.device)
        self._q0 = torch.as_tensor(spec.default_pose, **f32)
        self._u_min = torch.as_tensor(self.robot.u_min, **f32)
        self._u_max = torch.as_tensor(self.robot.u_max, **f32)
        self._force_adr = self.robot.actuator_force_adr
        self._command = torch.zeros(num_envs, 4, **f32)
        self._steps_to_resample = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._step_count = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._last_action = self._q0.expand(num_envs, -1).clone()
        self._last_joint_vel = torch.zeros(num_envs, spec.num_joints, **f32)
        self._rng = torch.Generator().manual_seed(seed)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        n, j = self.num_envs, self.spec.num_joints
        self._reward_names = tuple(self.cfg.reward.weights)
        terms = Composite({k: Unbounded((n, 1), device=self.device) for k in self._reward_names},
                          shape=(n,), device=self.device)
        self.observation_spec = Composite(
            state=Unbounded((n, self.layout.dim), device=self.device),
            observation=Unbounded((n, 12 + 3 * j + (2 if self.cfg.gait else 0)),
                                  device=self.device),
            command=Unbounded((n, 4), device=self.device),
            mj_state=Unbounded((n, self._nstate), dtype=torch.float64, device=self.device),
            reward_terms=terms,
            shape=(n,), device=self.device)
        self.action_spec = Bounded(low=self._u_min.expand(n, j), high=self._u_max.expand(n, j),
                                   shape=(n, j), device=self.device)
        self.reward_spec = Unbounded((n, 1), device=self.device)
        done = Binary(1, shape=(n, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = Composite(done=done.clone(), terminated=done.clone(),
                                        truncated=done.clone(), shape=(n,), device=self.device)

    # ---------------------------------------------------------------- helpers
    def _fresh_state(self) -> np.ndarray:
        data = mujoco.MjData(self.robot.model)
        data.qpos[:] = self.robot.standing_qpos
        if self.robot.spawn_half_extent > 0:  # rough ground: clear its highest cell
            data.qpos[2] += self.cfg.reset.rough_spawn_clearance
        state = np.empty(self._nstate)
        mujoco.mj_getState(self.robot.model, data, state, _STATE_SPEC)
        return state

    def _uniform(self, shape: tuple[int, ...], half_width: float) -> torch.Tensor:
        return (torch.rand(shape, generator=self._rng, dtype=torch.float64) * 2 - 1) * half_width

    def _sample_commands(self, ids: torch.Tensor) -> None:
        c, k = self.cfg.commands, len(ids)

        def draw(low_high: tuple[float, float]) -> torch.Tensor:
            low, high = low_high
            return low + (high - low) * torch.rand(k, generator=self._rng)

        cmd = torch.stack([draw(c.lin_vel_x), draw(c.lin_vel_y), draw(c.ang_vel_z),
                           draw(c.heading)], -1)
        standing = torch.rand(k, generator=self._rng) < c.standing_fraction
        cmd[standing, :3] = 0.0
        self._command[ids] = cmd.to(self.device)
        self._reset_resample_clock(ids)

    def _reset_resample_clock(self, ids: torch.Tensor) -> None:
        interval = self.cfg.commands.resample_interval_s
        steps = -1 if interval is None else max(1, round(interval / self.control_dt))
        self._steps_to_resample[ids] = steps

    def set_command(self, command: torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
        """Sets (v_x, v_y, heading) or (v_x, v_y, w_z, heading) for ``env_ids``; it holds
        until the next resample (``resample_interval_s=None`` keeps it for good)."""
        ids = torch.arange(self.num_envs) if env_ids is None else torch.as_tensor(env_ids)
        command = torch.as_tensor(command, dtype=torch.float32, device=self.device)
        if command.shape not in ((len(ids), 3), (len(ids), 4)):
            raise TkoopConfigError(f"command must have shape ({len(ids)}, 3) = (v_x, v_y, "
                                   f"heading) or ({len(ids)}, 4), got {tuple(command.shape)}")
        if not torch.isfinite(command).all():
            raise TkoopDataError("command holds NaN or inf values")
        if command.shape[1] == 3:
            command = torch.cat([command[:, :2], torch.zeros_like(command[:, :1]),
                                 command[:, 2:]], -1)
        self._command[ids.to(self.device)] = command
        self._reset_resample_clock(ids.to(self.device))

    def _yaw_rate_command(self, yaw: np.ndarray) -> torch.Tensor:
        c = self.cfg.commands
        if not c.heading_command:
            return self._command[:, 2]
        err = rotations.wrap_angle(self._command[:, 3] - torch.from_numpy(yaw).float().to(
            self.device))
        low, high = c.ang_vel_z
        return (c.heading_stiffness * err).clamp(low, high)

    # ----------------------------------------------------------- observations
    def _observe(self, sensordata: np.ndarray | None) -> TensorDict:
        """Every output key from ``self._phys`` (and the last substep's sensors): the base
        kinematics, the heading controller's yaw-rate command, then the outputs.

        Kinematics run in NumPy on the CPU-side physics state (tens of small
        ops; torch's per-op overhead would cost a tenth of the physics time).
        """
        qpos, qvel = self._mj.split(self._phys)
        kin = base_kinematics(qpos, qvel)
        self._command[:, 2] = self._yaw_rate_command(kin.yaw)
        return self._assemble(qpos, qvel, kin, sensordata)

    def _assemble(self, qpos: np.ndarray, qvel: np.ndarray, kin: BaseKinematics,
                  sensordata: np.ndarray | None) -> TensorDict:
        """The paper's state, the policy observation and the reward inputs (``_cache``)."""
        joint_pos, joint_vel = qpos[:, self.robot.qpos_adr], qvel[:, self.robot.dof_adr]
        blocks = [joint_pos, joint_vel, qpos[:, 2:3], kin.lin_vel_w]  # StateLayout order
        if self.layout.orientation == "quat":
            blocks.append(qpos[:, 3:7])
        elif self.layout.orientation == "gravity":
            blocks.append(kin.gravity_b)
        blocks.append(kin.ang_vel_w)
        state = np.concatenate(blocks, -1, dtype=np.float32)
        f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(
            self.device)
        joint_pos_t, joint_vel_t = f32(joint_pos), f32(joint_vel)
        lin_vel_b, ang_vel_b, gravity_b = f32(kin.lin_vel_b), f32(kin.ang_vel_b), f32(
            kin.gravity_b)
        blocks = [lin_vel_b, ang_vel_b, gravity_b, self._command[:, :3], joint_pos_t - self._q0,
                  joint_vel_t, self._last_action - self._q0]
        if self.cfg.gait is not None:  # the clock of the step this observation starts
            phases = foot_phases(self._step_count, self.control_dt, self.cfg.gait,
                                 len(self.spec.feet))
            blocks.append(clock_observation(phases))
        observation = torch.cat(blocks, -1)
        self._cache = dict(lin_vel_b=lin_vel_b, ang_vel_b=ang_vel_b, gravity_b=gravity_b,
                           joint_pos=joint_pos_t, joint_vel=joint_vel_t,
                           base_z=state[:, self._height_column], up_z=kin.up_z)
        if sensordata is not None:
            self._cache["torque"] = torch.from_numpy(
                sensordata[:, -1, self._force_adr].astype(np.float32)).to(self.device)
            self._cache["base_contact"] = (sensordata[:, :, self.robot.base_contact_adr] > 0).any(1)
            if self.cfg.gait is not None:
                self._cache.update(
                    foot_contact=torch.from_numpy(
                        sensordata[:, -1, self.robot.foot_contact_adr] > 0).to(self.device),
                    foot_height=f32(sensordata[:, -1, self.robot.foot_height_adr]))
        return TensorDict(state=torch.from_numpy(state).to(self.device), observation=observation,
                          command=self._command.clone(),
                          mj_state=torch.from_numpy(self._phys.copy()).to(self.device),
                          batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ reset
    def _reset_ids(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        if tensordict is not None and "_reset" in tensordict.keys():
            return tensordict.get("_reset").reshape(self.num_envs).nonzero().squeeze(-1)
        return torch.arange(self.num_envs, device=self.device)

    def _given_states(self, tensordict: TensorDictBase, ids: torch.Tensor) -> np.ndarray | None:
        """Physics states requested in the reset tensordict, rows ``ids``, or None."""
        keys = tensordict.keys()
        if "mj_state" in keys:
            given = tensordict.get("mj_state")[ids].detach().cpu().double().numpy()
            if given.shape[-1] != self._nstate:
                raise TkoopDataError(f"mj_state must have {self._nstate} columns for "
                                     f"{self.spec.name}, got {given.shape[-1]}")
        elif "qpos" in keys or "qvel" in keys:
            if not ("qpos" in keys and "qvel" in keys):
                raise TkoopDataError("reset onto a state needs both 'qpos' and 'qvel'")
            qpos = tensordict.get("qpos")[ids].detach().cpu().double().numpy()
            qvel = tensordict.get("qvel")[ids].detach().cpu().double().numpy()
            if qpos.shape[-1] != self._nq or qvel.shape[-1] != self._nv:
                raise TkoopDataError(f"qpos/qvel must have {self._nq}/{self._nv} columns for "
                                     f"{self.spec.name}, got {qpos.shape[-1]}/{qvel.shape[-1]}")
            given = np.repeat(self._template[None], len(ids), 0)
            given[:, 0] = 0.0
            given[:, self._qpos], given[:, self._qvel] = qpos, qvel
            quat = given[:, self._qpos][:, 3:7]
            given[:, 1 + 3:1 + 7] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        else:
            return None
        if not np.isfinite(given).all():
            raise TkoopDataError("the reset state holds NaN or inf values; pass a finite state")
        return given

    def _default_states(self, ids: torch.Tensor) -> np.ndarray:
        k, r = len(ids), self.cfg.reset
        states = np.repeat(self._template[None], k, 0)
        qpos = states[:, self._qpos]
        half = self.robot.spawn_half_extent
        if half > 0:
            qpos[:, 0:2] = self._uniform((k, 2), half).numpy()
        # yaw the settled (slightly pitched) standing orientation about world z
        qpos[:, 3:7] = rotations.yaw_times(self._uniform((k,), r.base_yaw_range).numpy(),
                                           qpos[:, 3:7])
        if r.joint_pos_noise > 0:
            qpos[:, self.robot.qpos_adr] += self._uniform((k, self.spec.num_joints),
                                                         r.joint_pos_noise).numpy()
        if r.base_height_noise > 0:  # below the standing height the feet start in the floor
            qpos[:, 2] += self._uniform((k,), r.base_height_noise).numpy()
        states[:, self._qpos] = qpos
        if r.base_lin_vel_noise > 0:
            states[:, self._qvel.start:self._qvel.start + 3] = self._uniform(
                (k, 3), r.base_lin_vel_noise).numpy()
        return states

    def _reset(self, tensordict: TensorDictBase | None = None, *, set_state: bool = False,
               **kwargs) -> TensorDictBase:
        ids = self._reset_ids(tensordict)
        honour = set_state and tensordict is not None  # TorchRL's deterministic-reset switch
        given = self._given_states(tensordict, ids) if honour else None
        self._phys[ids.cpu().numpy()] = given if given is not None else self._default_states(ids)
        self._sample_commands(ids)
        if honour and "command" in tensordict.keys():
            self.set_command(tensordict.get("command")[ids], ids)
        self._step_count[ids] = 0
        joint_pos = self._phys[ids.cpu().numpy()][:, self._qpos][:, self.robot.qpos_adr]
        self._last_action[ids] = torch.from_numpy(joint_pos).float().to(self.device)  # hold pose
        self._last_joint_vel[ids] = 0.0
        out = self._observe(None)
        zeros = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        out.set("reward_terms", TensorDict(
            {k: torch.zeros(self.num_envs, 1, device=self.device) for k in self._reward_names},
            batch_size=self.batch_size, device=self.device))
        out.update(dict(done=zeros, terminated=zeros.clone(), truncated=zeros.clone()))
        return out

    # ------------------------------------------------------------------- step
    def _check_action(self, action: torch.Tensor) -> torch.Tensor:
        expected = (self.num_envs, self.spec.num_joints)
        if tuple(action.shape) != expected:
            raise TkoopConfigError(
                f"action must have shape {expected} (num_envs, joints of {self.spec.name}), got "
                f"{tuple(action.shape)}; the action is the absolute joint target in radians")
        if not torch.isfinite(action).all():
            raise TkoopDataError("the action holds NaN or inf values; check the policy")
        return torch.maximum(torch.minimum(action.to(self.device, torch.float32), self._u_max),
                             self._u_min)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action"))
        control = np.ascontiguousarray(
            action.detach().cpu().double().numpy()[:, None, :].repeat(self.cfg.decimation, 1))
        self._pool.rollout(self._models, self._datas, self._phys, control,
                           nstep=self.cfg.decimation, state=self._state_buf,
                           sensordata=self._sens_buf, skip_checks=True)
        expected_time = self._phys[:, 0] + self.cfg.decimation * self.robot.model.opt.timestep
        self._phys[:] = self._state_buf[:, -1]
        unstable = self._find_unstable(expected_time)
        if unstable.any():  # restart diverged robots on a fresh state; the others go on
            ids = torch.from_numpy(np.flatnonzero(unstable))
            self._phys[ids.numpy()] = self._default_states(ids)
            self.unstable_resets += len(ids)
        phases = None if self.cfg.gait is None else foot_phases(  # the clock of this step
            self._step_count, self.control_dt, self.cfg.gait, len(self.spec.feet))
        self._step_count += 1  # before observing: the observation starts the next step
        out = self._observe(self._sens_buf)
        c = self._cache
        joint_acc = (c["joint_vel"] - self._last_joint_vel) / self.control_dt
        inputs = RewardInputs(
            lin_vel_b=c["lin_vel_b"], ang_vel_b=c["ang_vel_b"], projected_gravity=c["gravity_b"],
            command_b=self._command[:, :3], joint_pos=c["joint_pos"], joint_vel=c["joint_vel"],
            joint_acc=joint_acc, torque=c["torque"], action=action, last_action=self._last_action,
            default_pose=self._q0, sigma_sq=self.cfg.reward.tracking_sigma_sq,
            foot_contact=c.get("foot_contact"), foot_height=c.get("foot_height"),
            foot_phase=phases, gait=self.cfg.gait)
        terms = {k: REWARD_TERMS[k](inputs) for k in self._reward_names}
        total = sum(self.cfg.reward.weights[k] * v for k, v in terms.items()) * self.control_dt
        if self.cfg.reward.clip_nonnegative:
            total = total.clamp_min(0.0)
        terminated = torch.from_numpy(self._fallen() | unstable).to(self.device)
        if unstable.any():  # a diverged robot earns nothing on its last step (its sensors
            # and velocities are not finite, and its state is already the fresh one)
            broken = torch.from_numpy(unstable).to(self.device)
            terms = {k: torch.where(broken, torch.zeros_like(v), v) for k, v in terms.items()}
            total = torch.where(broken, torch.zeros_like(total), total)
        truncated = self._step_count >= self.cfg.max_episode_steps
        self._last_action = action
        self._last_joint_vel = self._cache["joint_vel"]
        self._advance_commands()
        out.set("reward", total.unsqueeze(-1))
        out.set("reward_terms", TensorDict({k: v.unsqueeze(-1) for k, v in terms.items()},
                                           batch_size=self.batch_size, device=self.device))
        out.set("terminated", terminated.unsqueeze(-1))
        out.set("truncated", truncated.unsqueeze(-1))
        out.set("done", (terminated | truncated).unsqueeze(-1))
        return out

    def _find_unstable(self, expected_time: np.ndarray) -> np.ndarray:
        """Diverged robots: non-finite state, huge speeds, or a clock that MuJoCo's own
        bad-acceleration handler (mj_resetData on a huge qacc) has set back."""
        bad = ~np.isfinite(self._phys).all(-1)
        bad |= np.abs(self._phys[:, 0] - expected_time) > 1e-6
        bad |= (np.abs(self._phys[:, self._qvel]) > self.cfg.termination.max_joint_speed).any(-1)
        return bad

    def _fallen(self) -> np.ndarray:
        t, c = self.cfg.termination, self._cache
        min_height = self.spec.fall_height if t.min_base_height is None else t.min_base_height
        fallen = c["base_z"] < min_height
        if t.max_tilt_deg is not None:
            fallen |= c["up_z"] < math.cos(math.radians(t.max_tilt_deg))
        if t.base_contact:
            fallen |= c["base_contact"]
        return fallen

    def _advance_commands(self) -> None:
        self._steps_to_resample -= 1
        due = (self._steps_to_resample == 0).nonzero().squeeze(-1)
        if len(due):
            self._sample_commands(due)

    # ------------------------------------------------------------------ misc
    def push(self, delta_lin_vel: torch.Tensor) -> TensorDict:
        """Adds (N, 3) world-frame velocity kicks [m/s] to the bases (IsaacLab's
        push_by_setting_velocity) and returns the observation keys of the kicked state."""
        delta = torch.as_tensor(delta_lin_vel, dtype=torch.float64).cpu().numpy()
        if delta.shape != (self.num_envs, 3):
            raise TkoopConfigError(f"push takes ({self.num_envs}, 3) velocities, got "
                                   f"{delta.shape}")
        self._phys[:, self._qvel.start:self._qvel.start + 3] += delta
        return self._observe(None)

    def simulation_state(self) -> dict:
        """Everything that evolves while the env runs (physics, commands, counters, RNG),
        so that a checkpointed run resumes exactly; see :meth:`load_simulation_state`."""
        return {"phys": self._phys.copy(), "command": self._command.clone(),
                "steps_to_resample": self._steps_to_resample.clone(),
                "step_count": self._step_count.clone(), "last_action": self._last_action.clone(),
                "last_joint_vel": self._last_joint_vel.clone(), "rng": self._rng.get_state(),
                "unstable_resets": self.unstable_resets}

    def load_simulation_state(self, state: dict) -> None:
        if state["phys"].shape != self._phys.shape:
            raise TkoopDataError(f"simulation state of shape {state['phys'].shape} does not fit "
                                 f"this env {self._phys.shape}: same robot and num_envs needed")
        self._phys[:] = state["phys"]
        for key in ("command", "steps_to_resample", "step_count", "last_action",
                    "last_joint_vel"):
            getattr(self, f"_{key}").copy_(state[key])
        self._rng.set_state(state["rng"])
        self.unstable_resets = state["unstable_resets"]

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator().manual_seed(0 if seed is None else int(seed))

    def close(self, *, raise_if_closed: bool = True) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.close()
            self._pool = None
        super().close(raise_if_closed=raise_if_closed)
