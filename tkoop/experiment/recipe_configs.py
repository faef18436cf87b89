"""The schemas of the other recipes' configs, checked by
:func:`tkoop.experiment.schema.check_config` when a recipe starts, before torch, TorchRL or
MuJoCo are imported: ``recipes/ppo`` (:class:`PPOConfig`, and :class:`EvaluateArgs` for
``evaluate.py``'s command line), ``recipes/koopman`` (:class:`KoopmanConfig`),
``recipes/tracking`` (:class:`TrackConfig`, :class:`RenderConfig`), ``recipes/diagnose``
(:class:`DiagnoseConfig`) and ``recipes/theorem`` (:class:`TheoremConfig`).

Every key of every YAML in those recipes' config folders has a field here (and so do the
keys the code reads that the YAMLs leave at their default); a key no recipe reads, a
misspelled choice or an out-of-range count is refused. Cross-field rules (``cross_check``)
catch what the code would only find late: a minibatch count above the batch, a clip row
that is not run, a sweep's E_pre that is printed but not measured. Defaults are the
Flat-Go2 configs'; the YAML files hold every value. :func:`missing_input` words the error
of an input file a recipe needs and does not find."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from dataclasses import dataclass, field
from typing import Any

from tkoop.errors import TkoopConfigError
from tkoop.experiment.configs import NON_NEGATIVE, POSITIVE, ModelSchema, TrackingSchema
from tkoop.experiment.rows import CHAINS
from tkoop.options import (
    GAIT_TERM_NAMES,
    LOGGER_BACKENDS,
    METHODS,
    REPLAY_WEIGHTINGS,
    REWARD_TERM_NAMES,
    ROBOT_NAMES,
    STATE_ORIENTATIONS,
    TERRAINS,
)

PROBABILITY = {"ge": 0, "le": 1}
RATE = {"gt": 0}  # learning rates, weights that must not vanish
SHARE = {"gt": 0, "lt": 1}
PANEL = {"ge": 16}  # tkoop.render.ClipRenderer: panels of at least 16 x 16 pixels


def _fields(value: Any) -> dict:
    """A nested config as a dict: cross checks see a dict from a YAML, or the schema's default
    instance where the YAML left the block out."""
    return vars(value) if dataclasses.is_dataclass(value) else dict(value or {})


def device_problems(key: str, device: Any) -> list[str]:
    """``cpu``, ``cuda``, ``cuda:<index>`` or ``auto`` (tkoop.training.resolve_device)."""
    device = str(device)
    if device in ("cpu", "cuda", "auto") or (device.startswith("cuda:")
                                             and device[5:].isdigit()):
        return []
    return [f"{key} = {device!r}: choose cpu, cuda, cuda:<index> or auto"]


def missing_input(key: str, value: Any, path: Any, what: str, hint: str) -> TkoopConfigError:
    """The error of an input a recipe needs and does not find, naming the key, its value as
    given and where it was looked for."""
    return TkoopConfigError(f"{key} = {value}: no {what} at {path}; {hint}")


def require_initial_dataset(key: str, value: Any, path: pathlib.Path) -> dict:
    """The metadata of the D(0) folder ``path`` that config ``key`` names (its value as
    given), or the error of :func:`missing_input` where it holds none."""
    if not (path / "metadata.json").is_file():
        raise missing_input(key, value, path, "dataset (metadata.json)",
                            "build D(0) with recipes/datasets/build.py or point "
                            f"{key} at its initial/ folder")
    return json.loads((path / "metadata.json").read_text())


# ---- recipes/ppo/train.py --------------------------------------------------------------


@dataclass
class CommandSchema:
    """``env.command``: tkoop.envs.CommandConfig (ranges as [low, high])."""

    lin_vel_x: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    lin_vel_y: list[float] = field(default_factory=lambda: [-0.5, 0.5])
    heading: list[float] = field(default_factory=lambda: [-math.pi, math.pi])
    ang_vel_z: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    heading_command: bool = True
    heading_stiffness: float = field(default=0.5, metadata=NON_NEGATIVE)
    standing_fraction: float = field(default=0.05, metadata=PROBABILITY)
    resample_interval_s: float | None = field(default=10.0, metadata=RATE)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        problems = []
        for name in ("lin_vel_x", "lin_vel_y", "heading", "ang_vel_z"):
            pair = list(values[name])
            if len(pair) != 2 or pair[0] > pair[1]:
                problems.append(f"{name} = {pair}: give [low, high] with low <= high")
        return problems


@dataclass
class CurriculumSchema:
    """``env.command_curriculum``: tkoop.rl.curriculum.CommandCurriculum."""

    start: float = field(default=0.3, metadata={"gt": 0, "le": 1})
    step: float = field(default=0.1, metadata={"gt": 0, "le": 1})
    threshold: float = field(default=0.8, metadata=SHARE)


@dataclass
class ResetSchema:
    """``env.reset``: tkoop.envs.ResetConfig, a fresh episode's noise around the standing
    state."""

    joint_pos_noise: float = field(default=0.0, metadata=NON_NEGATIVE)  # U(+-) [rad], every joint
    base_height_noise: float = field(default=0.0, metadata=NON_NEGATIVE)  # U(+-) [m], root z
    base_yaw_range: float = field(default=math.pi, metadata=NON_NEGATIVE)  # U(+-) [rad]
    base_lin_vel_noise: float = field(default=0.0, metadata=NON_NEGATIVE)  # U(+-) [m/s]


@dataclass
class RewardSchema:
    """``env.reward``: term weights (tkoop.envs.rewards) and legged_gym's clip at zero."""

    weights: dict[str, float] = field(default_factory=lambda: {
        "track_lin_vel_xy_exp": 1.0, "track_ang_vel_z_exp": 0.5, "lin_vel_z_l2": -2.0,
        "ang_vel_xy_l2": -0.05, "flat_orientation_l2": -2.5, "dof_torques_l2": -2.0e-4,
        "dof_acc_l2": -2.5e-7, "action_rate_l2": -0.16, "pose_deviation_l2": -0.1})
    clip_nonnegative: bool = True

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        unknown = sorted(set(values["weights"] or {}) - set(REWARD_TERM_NAMES))
        return [f"weights names {unknown}: the reward terms are {sorted(REWARD_TERM_NAMES)}"
                ] if unknown else []


@dataclass
class GaitSchema:
    """``env.gait``: tkoop.envs.gait.GaitConfig (the bipeds' clock)."""

    period_s: float = field(default=0.8, metadata=RATE)
    offset: float = field(default=0.5, metadata={"ge": 0, "lt": 1})
    stance_share: float = field(default=0.55, metadata=SHARE)
    swing_height: float = field(default=0.08, metadata=NON_NEGATIVE)


@dataclass
class EnvSchema:
    """``env``: what tkoop.rl.ppo.make_env reads."""

    robot: str = field(default="go2", metadata={"choices": ROBOT_NAMES})
    terrain: str = field(default="flat", metadata={"choices": TERRAINS})
    num_envs: int = field(default=512, metadata=POSITIVE)
    seed: int = field(default=0, metadata=NON_NEGATIVE)
    max_episode_steps: int = field(default=1000, metadata=POSITIVE)
    command: CommandSchema = field(default_factory=CommandSchema)
    command_curriculum: CurriculumSchema | None = None
    reward: RewardSchema = field(default_factory=RewardSchema)
    reset: ResetSchema | None = None
    gait: GaitSchema | None = None
    state_orientation: str | None = field(default=None, metadata={"choices": STATE_ORIENTATIONS})

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        clocked = sorted(set(_fields(values["reward"]).get("weights") or {})
                         & set(GAIT_TERM_NAMES))
        if clocked and not values["gait"]:
            return [f"reward.weights {clocked} need the gait clock: set env.gait "
                    f"(period_s, offset, stance_share, swing_height) or drop them"]
        return []


@dataclass
class CollectorSchema:
    steps_per_env: int = field(default=24, metadata=POSITIVE)  # a batch: num_envs x this
    total_frames: int = field(default=12_000_000, metadata=POSITIVE)


@dataclass
class PolicySchema:
    hidden: list[int] = field(default_factory=lambda: [128, 128, 128],
                              metadata={**POSITIVE, "min_length": 1})
    action_scale: float = field(default=0.25, metadata=RATE)
    init_std: float = field(default=1.0, metadata=RATE)
    controlled_joints: list[str] | None = field(default=None, metadata={"min_length": 1})


@dataclass
class SymmetrySchema:
    augment: bool = False
    mirror_loss: float = field(default=0.0, metadata=NON_NEGATIVE)


@dataclass
class PPOLossSchema:
    gamma: float = field(default=0.99, metadata={"gt": 0, "le": 1})
    lmbda: float = field(default=0.95, metadata=PROBABILITY)
    clip_epsilon: float = field(default=0.2, metadata=RATE)
    entropy_coeff: float = field(default=0.01, metadata=NON_NEGATIVE)
    critic_coeff: float = field(default=1.0, metadata=NON_NEGATIVE)
    epochs: int = field(default=5, metadata=POSITIVE)
    minibatches: int = field(default=4, metadata=POSITIVE)
    max_grad_norm: float = field(default=1.0, metadata=RATE)
    critic_warmup_iterations: int = field(default=0, metadata=NON_NEGATIVE)
    symmetry: SymmetrySchema = field(default_factory=SymmetrySchema)


@dataclass
class OptimSchema:
    lr: float = field(default=1e-3, metadata=RATE)
    desired_kl: float = field(default=0.01, metadata=RATE)
    lr_min: float = field(default=1e-5, metadata=RATE)
    lr_max: float = field(default=1e-2, metadata=RATE)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        if values["lr_min"] <= values["lr"] <= values["lr_max"]:
            return []
        return [f"lr = {values['lr']} must lie in [lr_min, lr_max] = [{values['lr_min']}, "
                f"{values['lr_max']}] (the adaptive schedule clamps it there)"]


@dataclass
class PPOLoggerSchema:
    backend: str | None = field(default="csv", metadata={"choices": LOGGER_BACKENDS})
    project: str = "tkoop"
    group: str = "ppo-flat-go2"
    exp_name: str = "ppo-flat-go2"


@dataclass
class PPOCheckpointSchema:
    dir: str = "runs/ppo/flat-go2"
    interval: int = field(default=10, metadata=POSITIVE)  # iterations
    resume: bool = True
    resume_from: str | None = None  # a last.pt kept elsewhere, used when dir has none


@dataclass
class PPOConfig:
    """``recipes/ppo/train.py``'s config."""

    env: EnvSchema = field(default_factory=EnvSchema)
    collector: CollectorSchema = field(default_factory=CollectorSchema)
    policy: PolicySchema = field(default_factory=PolicySchema)
    loss: PPOLossSchema = field(default_factory=PPOLossSchema)
    optim: OptimSchema = field(default_factory=OptimSchema)
    logger: PPOLoggerSchema = field(default_factory=PPOLoggerSchema)
    checkpoint: PPOCheckpointSchema = field(default_factory=PPOCheckpointSchema)
    init_from: str | None = None  # a policy.pt to fine-tune from
    threads: int = field(default=2, metadata=POSITIVE)
    hydra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        env, collector = _fields(values["env"]), _fields(values["collector"])
        loss = _fields(values["loss"])
        batch = int(env.get("num_envs", 512)) * int(collector.get("steps_per_env", 24))
        problems = []
        if int(loss.get("minibatches", 4)) > batch:
            problems.append(f"loss.minibatches = {loss['minibatches']} is larger than the batch "
                            f"(env.num_envs x collector.steps_per_env = {batch} frames): a "
                            f"minibatch would be empty")
        total = int(collector.get("total_frames", 12_000_000))
        if total < batch:
            problems.append(f"collector.total_frames = {total} is less than one batch "
                            f"(env.num_envs x collector.steps_per_env = {batch} frames): no "
                            f"iteration would run")
        return problems


@dataclass
class EvaluateArgs:
    """``recipes/ppo/evaluate.py``'s command line (argparse's names: ``num_envs`` is
    ``--num-envs``)."""

    checkpoint: str = "checkpoints/ppo/flat-go2/policy.pt"
    num_envs: int = field(default=256, metadata=POSITIVE)
    steps: int = field(default=500, metadata=POSITIVE)
    seed: int = field(default=12345, metadata=NON_NEGATIVE)
    terrain: str | None = field(default=None, metadata={"choices": TERRAINS})
    standing: bool = False
    start: str = field(default="policy", metadata={"choices": ("policy", "standing")})


# ---- recipes/koopman/train.py and recipes/theorem/theorem.py ------------------------------


@dataclass
class WorldModelTrainSchema:
    """``train``: tkoop.training.TrainConfig (one epoch count: a single model per method or
    point)."""

    epochs: int = field(default=20, metadata=POSITIVE)
    batch_size: int = field(default=100, metadata=POSITIVE)
    lr: float = field(default=1e-3, metadata=RATE)
    seed: int = field(default=0, metadata=NON_NEGATIVE)
    max_retries: int = field(default=3, metadata=NON_NEGATIVE)
    explode_factor: float = field(default=1e3, metadata={"gt": 1})
    minibatches_per_epoch: int | None = field(default=None, metadata=POSITIVE)
    replay_weighting: str = field(default="window", metadata={"choices": REPLAY_WEIGHTINGS})
    device: str = "cpu"  # cpu | cuda | cuda:<i> | auto

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        return device_problems("device", values["device"])


@dataclass
class KoopmanLoggerSchema:
    backend: str | None = field(default="csv", metadata={"choices": LOGGER_BACKENDS})
    project: str = "tkoop"


def _unique(key: str, values: list) -> list[str]:
    return [f"{key} = {list(values)}: each entry once"] if len(set(values)) != len(values) \
        else []


@dataclass
class KoopmanConfig:
    """``recipes/koopman/train.py``'s config."""

    suite: str = "flat-go2"
    scale: str = "cpu"
    dataset: str = "data/flat-go2/cpu/initial"
    out_dir: str = "results/koopman/flat-go2/cpu"
    methods: list[str] = field(default_factory=lambda: list(METHODS),
                               metadata={"choices": METHODS, "min_length": 1})
    horizon: int = field(default=16, metadata=POSITIVE)
    held_out: float = field(default=0.1, metadata=SHARE)
    ks: list[int] = field(default_factory=lambda: [1, 3, 6, 9, 12, 15],
                          metadata={**POSITIVE, "min_length": 1})
    model: ModelSchema = field(default_factory=ModelSchema)
    train: WorldModelTrainSchema = field(default_factory=WorldModelTrainSchema)
    logger: KoopmanLoggerSchema = field(default_factory=KoopmanLoggerSchema)
    threads: int = field(default=2, metadata=POSITIVE)
    hydra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        return _unique("methods", values["methods"]) + _unique("ks", values["ks"])


@dataclass
class TheoremConfig:
    """``recipes/theorem/theorem.py``'s config."""

    suite: str = "flat-g1"
    scale: str = "cpu"
    seed: int = field(default=0, metadata=NON_NEGATIVE)  # the training trajectories' order
    dataset: str = "data/flat-g1/cpu/initial"
    out_dir: str = "results/flat-g1/cpu/theorem"
    held_out: float = field(default=0.1, metadata=SHARE)
    ks: list[int] = field(default_factory=lambda: [1, 3, 6, 9, 12, 15],
                          metadata={**POSITIVE, "min_length": 1})
    horizon: int = field(default=16, metadata=POSITIVE)
    fixed_n: int = field(default=500, metadata=POSITIVE)
    ms: list[int] = field(default_factory=lambda: [11250, 22500, 45000, 90000, 180000, 300000],
                          metadata=POSITIVE)
    fixed_m: int | None = field(default=180000, metadata=POSITIVE)  # None: every transition
    ns: list[int] = field(default_factory=lambda: [100, 200, 300, 400, 500],
                          metadata=POSITIVE)
    model: ModelSchema = field(default_factory=ModelSchema)
    train: WorldModelTrainSchema = field(default_factory=WorldModelTrainSchema)
    progress: bool = True
    threads: int = field(default=2, metadata=POSITIVE)
    hydra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        problems = _unique("ks", values["ks"])
        missing = [k for k in (1, 15) if k not in values["ks"]]
        if missing:  # each point prints E_pre(1) and E_pre(15)
            problems.append(f"ks = {list(values['ks'])} lacks {missing}: every point reports "
                            f"E_pre(1) and E_pre(15)")
        if not values["ms"] and not values["ns"]:
            problems.append("ms and ns are both empty: no point to measure")
        return problems


# ---- recipes/tracking/track.py and render.py ---------------------------------------------

REFERENCE_CONTROLLERS = ("replay", "ppo")  # track.py's reference rows (no model)


@dataclass
class MPCSchema:
    """``mpc``: the linear MPC's weights (tkoop.tracking.model_controller)."""

    Q: float | list[float] = field(default=1.0, metadata=NON_NEGATIVE)
    R: float = field(default=1e-3, metadata=RATE)  # > 0: the Hessian stays positive definite
    S: float = field(default=0.0, metadata=NON_NEGATIVE)


@dataclass
class NNDMSchema:
    """``nndm``: the sampling MPC's settings (tkoop.control.sampling.SamplingMPCPolicy)."""

    num_candidates: int = field(default=32, metadata=POSITIVE)
    horizon: int = field(default=8, metadata=POSITIVE)
    iterations: int = field(default=1, metadata=POSITIVE)
    elites: int = field(default=16, metadata=POSITIVE)


@dataclass
class TrackClipSchema:
    enabled: bool = True
    rows: list[str] = field(default_factory=lambda: ["incremental", "best_baseline", "replay"],
                            metadata={"choices": (*METHODS, *REFERENCE_CONTROLLERS,
                                                  "best_baseline")})
    references: int = field(default=2, metadata=POSITIVE)
    width: int = field(default=320, metadata=PANEL)
    height: int = field(default=240, metadata=PANEL)
    stride: int = field(default=2, metadata=POSITIVE)


@dataclass
class TrackConfig:
    """``recipes/tracking/track.py``'s config."""

    suite: str = "flat-go2"
    scale: str = "cpu"
    references: str = "data/flat-go2/cpu/references"
    models: str = "results/koopman/flat-go2/cpu/models"
    policy: str = "checkpoints/ppo/flat-go2/policy.pt"
    out_dir: str = "results/tracking/flat-go2/cpu"
    methods: list[str] = field(default_factory=lambda: list(METHODS),
                               metadata={"choices": METHODS})
    reference_rows: list[str] = field(default_factory=lambda: list(REFERENCE_CONTROLLERS),
                                      metadata={"choices": REFERENCE_CONTROLLERS})
    num_references: int = field(default=64, metadata=POSITIVE)
    protocols: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0, 2.0],
                                   metadata={**NON_NEGATIVE, "min_length": 1})
    tracking: TrackingSchema = field(default_factory=TrackingSchema)
    mpc: MPCSchema = field(default_factory=MPCSchema)
    nndm: NNDMSchema = field(default_factory=NNDMSchema)
    eps_fail: float | None = field(default=None, metadata=RATE)
    clip: TrackClipSchema = field(default_factory=TrackClipSchema)
    threads: int = field(default=2, metadata=POSITIVE)
    hydra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        methods, references = list(values["methods"]), list(values["reference_rows"])
        problems = _unique("methods", methods) + _unique("reference_rows", references)
        if not methods and not references:
            problems.append("methods and reference_rows are both empty: nothing to track")
        if 0.0 not in [float(p) for p in values["protocols"]]:
            problems.append(f"protocols = {list(values['protocols'])} lacks 0.0: the plain "
                            f"protocol gives the tracking plot, the summary and the clip")
        clip = _fields(values["clip"])
        if clip.get("enabled", True):
            missing = sorted(r for r in clip.get("rows", []) if r != "best_baseline"
                             and r not in methods + references)
            if missing:
                problems.append(f"clip.rows {missing} are not among the rows run "
                                f"({methods + references}): add them to methods / "
                                f"reference_rows, set clip.rows, or clip.enabled=false")
        return problems


@dataclass
class RenderConfig:
    """``recipes/tracking/render.py``'s config."""

    run: str | None = None  # a run folder or its clip_states.pt; given on the command line
    out: str | None = None  # None: <run>/tracking.mp4
    width: int = field(default=320, metadata=PANEL)
    height: int = field(default=240, metadata=PANEL)
    stride: int = field(default=2, metadata=POSITIVE)
    references: int | None = field(default=None, metadata=POSITIVE)  # None: every one saved
    progress: bool = True
    hydra: dict[str, Any] = field(default_factory=dict)


# ---- recipes/diagnose/diagnose.py ----------------------------------------------------------

DIAGNOSE_CONTROLLERS = ("replay", "box_center", "ppo")  # fixed controllers instead of a model


@dataclass
class RetrainSchema:
    """A row's ``retrain``: iteration ``iteration`` of chain ``chain`` trained again."""

    chain: str = field(default="incremental", metadata={"choices": tuple(CHAINS)})
    iteration: int = field(default=0, metadata=NON_NEGATIVE)


@dataclass
class RefitSchema:
    """A row's ``refit``: (A, B) by least squares (tkoop.models.least_squares)."""

    transitions: int = field(default=150000, metadata=POSITIVE)
    ridge: float = field(default=1e-6, metadata=NON_NEGATIVE)


@dataclass
class DiagnoseRowSchema:
    """One row: a model of the reproduction's run folder (``model``), a fixed
    ``controller``, or a chain's iteration trained again (``retrain``); ``overrides`` are
    dotted keys of the reproduction's config (checked against its schema)."""

    model: str | None = None  # relative to the run's runs/ folder
    method: str = field(default="incremental", metadata={"choices": METHODS})
    controller: str | None = field(default=None, metadata={"choices": DIAGNOSE_CONTROLLERS})
    overrides: dict[str, Any] = field(default_factory=dict)
    retrain: RetrainSchema | None = None
    refit: RefitSchema | None = None

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        given = [k for k in ("model", "controller", "retrain") if values[k] is not None]
        problems = []
        if len(given) != 1:
            problems.append(f"give exactly one of model, controller, retrain (given: "
                            f"{given or 'none'})")
        if values["refit"] is not None and values["controller"] is not None:
            problems.append("refit needs a model: a controller row has none")
        return problems


@dataclass
class DiagnoseConfig:
    """``recipes/diagnose/diagnose.py``'s config."""

    reproduce_config: str = "flat-go2"  # recipes/reproduce/config/<name>.yaml
    reproduce_overrides: list[str] = field(default_factory=list)  # key=value
    out_dir: str = "results/diagnosis/flat-go2/cpu"
    protocols: list[float] = field(default_factory=lambda: [0.0, 2.0],
                                   metadata={**NON_NEGATIVE, "min_length": 1})
    increment_windows: int = field(default=512, metadata=POSITIVE)
    only: list[str] | None = None  # row names to (re)compute; None: every missing row
    threads: int = field(default=2, metadata=POSITIVE)
    rows: dict[str, DiagnoseRowSchema] = field(default_factory=dict)
    hydra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        problems = []
        if not values["rows"]:
            problems.append("rows is empty: nothing to diagnose")
        unknown = sorted(set(values["only"] or []) - set(values["rows"]))
        if unknown:
            problems.append(f"only names {unknown}, not rows of this config "
                            f"({sorted(values['rows'])})")
        if 0.0 not in [float(p) for p in values["protocols"]]:
            problems.append(f"protocols = {list(values['protocols'])} lacks 0.0: the table's "
                            f"E_JrPE and E_JrAE columns read the plain protocol")
        return problems
