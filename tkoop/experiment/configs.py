"""The schemas of the reproduction's and the datasets recipe's configs
(``recipes/reproduce/config/*.yaml``, ``recipes/datasets/config/*.yaml``), checked by
:func:`tkoop.experiment.schema.check_config` when a recipe starts: a misspelled choice, an
out-of-range count or a key no recipe reads is refused before any data is built or model
trained. Defaults are the Flat-Go2 CPU scale's; the YAML files hold every value."""

from __future__ import annotations

import importlib.util
import pathlib
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from omegaconf import DictConfig, OmegaConf

from tkoop.experiment.rows import ROWS
from tkoop.options import (
    QP_SCALINGS,
    SELECTION_SCORES,
    SHARD_BACKENDS,
    STATE_ORIENTATIONS,
    TRACKING_BOUNDS,
)

# the reproduction recipe's configs (recipes/reproduce/config in a checkout)
REPRODUCE_CONFIGS = pathlib.Path(__file__).resolve().parents[2] / "recipes" / "reproduce" / "config"


def load_reproduce_config(name: str, overrides: list[str] = (),
                          folder: pathlib.Path = REPRODUCE_CONFIGS) -> DictConfig:
    """The reproduction's config ``name`` (its ``defaults`` merged) with dotted overrides,
    read with OmegaConf outside hydra (for the diagnosis recipe and scripts)."""
    raw = OmegaConf.load(folder / f"{name}.yaml")
    parts = [load_reproduce_config(d, folder=folder) for d in raw.pop("defaults", [])
             if d != "_self_"]
    cfg = OmegaConf.merge(*parts, raw, OmegaConf.from_dotlist(list(overrides)))
    cfg.pop("hydra", None)
    return cfg


MODEL_ROWS = frozenset(r for r, spec in ROWS.items() if spec.chain is not None)
REFERENCE_ROWS = frozenset(r for r, spec in ROWS.items() if spec.chain is None)
POSITIVE, NON_NEGATIVE = {"ge": 1}, {"ge": 0}
FREE = {"free": True}  # a key that changes no number: a run resumes or adds rows with another


@dataclass
class DatasetsRef:
    config_name: str = "flat-go2"  # recipes/datasets/config/<name>.yaml
    out_dir: str = "data/flat-go2/cpu"
    overrides: list[str] = field(default_factory=list)  # the datasets recipe's, key=value


@dataclass
class AlgorithmSchema:
    latent_increment: int = field(default=100, metadata=NON_NEGATIVE)  # delta_n
    max_iterations: int = field(default=2, metadata=NON_NEGATIVE)
    min_improvement: float = field(default=0.0, metadata=NON_NEGATIVE)
    patience: int = field(default=1, metadata=POSITIVE)
    select_on: str = field(default="T_sur", metadata={"choices": SELECTION_SCORES})
    stop_at_convergence: bool = False


@dataclass
class ModelSchema:
    latent_dim: int = field(default=384, metadata=POSITIVE)
    hidden: int = field(default=256, metadata=POSITIVE)
    blocks: int = field(default=3, metadata=POSITIVE)
    nndm_hidden: int = field(default=256, metadata=POSITIVE)
    gamma: float = field(default=0.99, metadata={"gt": 0, "le": 1})
    alpha: float = field(default=0.1, metadata=NON_NEGATIVE)
    dkrl_clusters: int = field(default=5, metadata=POSITIVE)
    loss_variant: Literal["paper", "released"] = "paper"
    state_std_floor: float = field(default=1e-3, metadata={"gt": 0})


@dataclass
class TrainSchema:
    epochs: int | list[int] = field(default_factory=lambda: [50, 40, 30],
                                    metadata={**POSITIVE, "min_length": 1})
    replay_weighting: Literal["window", "trajectory"] = "window"
    batch_size: int = field(default=100, metadata=POSITIVE)
    lr: float = field(default=1e-3, metadata={"gt": 0})
    seed: int = field(default=0, metadata=NON_NEGATIVE)
    max_retries: int = field(default=3, metadata=NON_NEGATIVE)
    device: str = "cpu"  # cpu | cuda | cuda:<i> | auto

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        device = str(values["device"])
        if device in ("cpu", "cuda", "auto") or (device.startswith("cuda:")
                                                 and device[5:].isdigit()):
            return []
        # check_config names it train.device (the schema's path and this key)
        return [f"device = {device!r}: choose cpu, cuda, cuda:<index> or auto"]


@dataclass
class TrackingSchema:
    steps: int = field(default=200, metadata=POSITIVE)
    start_index: int = field(default=20, metadata=NON_NEGATIVE)
    horizon: int = field(default=16, metadata=POSITIVE)
    push_interval_s: float = field(default=1.5, metadata={"gt": 0})
    failure_margin: int = field(default=10, metadata=NON_NEGATIVE)
    cut_at_fall: bool = False
    seed: int = field(default=0, metadata=NON_NEGATIVE)
    bounds: str = field(default="reference", metadata={"choices": TRACKING_BOUNDS})
    reference_key: Literal["state_noisy", "state"] = "state_noisy"


@dataclass
class ShardsSchema:
    references_per_shard: int | None = field(default=None, metadata=POSITIVE)
    workers: int = field(default=1, metadata=POSITIVE)
    backend: str = field(default="direct", metadata={"choices": SHARD_BACKENDS})
    threads: int = field(default=1, metadata=POSITIVE)
    devices: list[str] | None = None
    ray_init_config: dict[str, Any] = field(default_factory=dict)


@dataclass
class ControlSchema:
    Q: float | list[float] = field(default=1.0, metadata=NON_NEGATIVE)
    state_weights: dict[str, float] | None = field(default=None, metadata=NON_NEGATIVE)
    held_joint_weight: float | None = field(default=None, metadata=NON_NEGATIVE)
    R: float = field(default=1e-3, metadata=NON_NEGATIVE)
    S: float = field(default=0.0, metadata=NON_NEGATIVE)
    nndm_candidates: int = field(default=32, metadata=POSITIVE)
    nndm_horizon: int = field(default=8, metadata=POSITIVE)
    nndm_iterations: int = field(default=1, metadata=POSITIVE)
    qp_scaling: str = field(default="none", metadata={"choices": QP_SCALINGS})

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        blocks = {"joint_pos", "joint_vel", "base_height", "base_lin_vel", "base_quat",
                  "base_gravity", "base_ang_vel"}
        unknown = sorted(set(values["state_weights"] or {}) - blocks)
        return [f"state_weights names {unknown}: the state's blocks are "
                f"{sorted(blocks)}"] if unknown else []


@dataclass
class MPCLearningSchema:
    steps: int = field(default=300, metadata=POSITIVE)
    batch_size: int = field(default=256, metadata=POSITIVE)
    lr_cost: float = field(default=0.05, metadata={"gt": 0})
    lr_model: float = field(default=1e-4, metadata={"gt": 0})
    kstep_weight: float = field(default=1.0, metadata=NON_NEGATIVE)
    learn_encoder: bool = False
    demo_stride: int = field(default=4, metadata=POSITIVE)
    initial_S: float = field(default=1e-3, metadata={"gt": 0})
    dagger_rounds: int = field(default=2, metadata=NON_NEGATIVE)


@dataclass
class ClipSchema:
    enabled: bool = True
    rows: list[str] = field(default_factory=lambda: ["incremental", "best_baseline", "replay"])
    references: int = field(default=2, metadata=POSITIVE)
    width: int = field(default=320, metadata=POSITIVE)
    height: int = field(default=240, metadata=POSITIVE)
    stride: int = field(default=2, metadata=POSITIVE)


@dataclass
class WandbSchema:
    enabled: bool = False
    project: str = "tkoop"
    mode: Literal["offline", "online", "disabled"] = "offline"


@dataclass
class ReproduceConfig:
    """``recipes/reproduce/reproduce.py``'s config; its cross-field rules in
    :meth:`cross_check` (rows, reference counts and shard sizes, clip rows)."""

    suite: str = "flat-go2"
    scale: str = "cpu"
    seed: int = field(default=0, metadata=NON_NEGATIVE)
    policy: str = "checkpoints/ppo/flat-go2/policy.pt"
    out_dir: str = field(default="results/flat-go2/cpu/seed0", metadata=FREE)
    runs_dir: str | None = field(default=None, metadata=FREE)
    datasets: DatasetsRef = field(default_factory=DatasetsRef)
    rows: list[str] = field(default_factory=list, metadata={"choices": MODEL_ROWS, **FREE})
    reference_rows: list[str] = field(default_factory=list,
                                      metadata={"choices": REFERENCE_ROWS, **FREE})
    protocols: list[float] = field(default_factory=lambda: [0.0],
                                   metadata={**NON_NEGATIVE, "min_length": 1})
    held_out: float = field(default=0.1, metadata={"gt": 0, "lt": 1})
    ks: list[int] = field(default_factory=lambda: [1, 3, 6, 9, 12, 15],
                          metadata={**POSITIVE, "min_length": 1})
    eval_references: int = field(default=512, metadata=POSITIVE)
    increment_references: int | None = field(default=None, metadata=POSITIVE)
    increment_offsets: list[int] = field(default_factory=lambda: [0],
                                         metadata={**NON_NEGATIVE, "min_length": 1})
    track_increment_refs: Literal["needed", "all"] = field(default="needed", metadata=FREE)
    eps_fail: float | None = field(default=None, metadata={"gt": 0})
    state_orientation: str | None = field(default=None, metadata={"choices": STATE_ORIENTATIONS})
    normalization: Literal["current", "initial"] = "current"
    algorithm: AlgorithmSchema = field(default_factory=AlgorithmSchema)
    model: ModelSchema = field(default_factory=ModelSchema)
    train: TrainSchema = field(default_factory=TrainSchema)
    tracking: TrackingSchema = field(default_factory=TrackingSchema)
    tracking_shards: ShardsSchema = field(default_factory=ShardsSchema)
    control: ControlSchema = field(default_factory=ControlSchema)
    mpc_learning: MPCLearningSchema = field(default_factory=MPCLearningSchema,
                                            metadata=FREE)  # checked per row
    clip: ClipSchema = field(default_factory=ClipSchema, metadata=FREE)
    wandb: WandbSchema = field(default_factory=WandbSchema, metadata=FREE)
    progress: bool = field(default=True, metadata=FREE)
    threads: int = field(default=2, metadata={**POSITIVE, **FREE})
    hydra: dict[str, Any] = field(default_factory=dict, metadata=FREE)

    @staticmethod
    def cross_check(values: dict) -> list[str]:
        problems = []
        if not values["rows"] and not values["reference_rows"]:
            problems.append("rows and reference_rows are both empty: nothing to track")
        shards = values["tracking_shards"]
        shards = shards if isinstance(shards, dict) else vars(shards)  # a default instance
        shard = shards.get("references_per_shard")
        if shard is not None and shard > values["eval_references"]:
            problems.append(f"tracking_shards.references_per_shard = {shard} is larger than "
                            f"eval_references = {values['eval_references']}: a shard cannot "
                            f"hold more references than are tracked; lower it or set null")
        run = set(values["rows"]) | set(values["reference_rows"])
        clip = values["clip"] if isinstance(values["clip"], dict) else vars(values["clip"])
        if shards.get("backend") == "ray" and importlib.util.find_spec("ray") is None:
            problems.append("tracking_shards.backend = 'ray' needs ray: pip install -e "
                            "'.[distributed]'")
        if clip.get("enabled", True):
            missing = sorted(r for r in clip.get("rows", []) if r != "best_baseline"
                             and r not in run)
            if missing:
                problems.append(f"clip.rows {missing} are not among the rows run "
                                f"({sorted(run)}): add them to rows / reference_rows, set "
                                f"clip.rows, or clip.enabled=false")
        if len(set(values["increment_offsets"])) != len(values["increment_offsets"]):
            problems.append(f"increment_offsets = {values['increment_offsets']}: each start "
                            f"offset once")
        return problems


@dataclass
class PartSchema:
    """One dataset of the datasets recipe (``initial`` is D(0), ``references`` is R)."""

    num_trajectories: int = field(default=4096, metadata=POSITIVE)
    length: int = field(default=100, metadata={"ge": 2})
    num_envs: int = field(default=512, metadata=POSITIVE)
    exploration: Literal["random", "deterministic"] = "random"
    capacity_factor: int = field(default=1, metadata=POSITIVE)
    noise: float = field(default=0.0, metadata=NON_NEGATIVE)  # R-hat's U(-noise, noise)
    noise_seed: int = field(default=0, metadata=NON_NEGATIVE)


@dataclass
class CollectionSchema:
    backend: Literal["rollout", "direct", "process", "ray"] = "rollout"
    workers: int = field(default=2, metadata=POSITIVE)
    ray_init_config: dict[str, Any] = field(default_factory=dict)


@dataclass
class DatasetsConfig:
    """``recipes/datasets/build.py``'s config."""

    suite: str = "flat-go2"
    scale: str = "cpu"
    policy: str = "checkpoints/ppo/flat-go2/policy.pt"
    out_dir: str = "data/flat-go2/cpu"
    seed: int = field(default=1, metadata=NON_NEGATIVE)
    terrain: Literal["flat", "rough"] | None = None
    state_orientation: str | None = field(default=None, metadata={"choices": STATE_ORIENTATIONS})
    collection: CollectionSchema = field(default_factory=CollectionSchema)
    initial: PartSchema = field(default_factory=PartSchema)
    references: PartSchema = field(default_factory=PartSchema)
    hydra: dict[str, Any] = field(default_factory=dict)


def free_keys(schema: type | None = None) -> tuple[str, ...]:
    """The top-level keys of the reproduction's config that change no number (``FREE``
    in their field's metadata): a run may be resumed, or rows added to it, with other
    values of these only."""
    return tuple(f.name for f in fields(schema or ReproduceConfig) if f.metadata.get("free"))

