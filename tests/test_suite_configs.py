"""Every suite's configs (PPO, datasets, reproduction) load, agree with each other, and carry
the paper's per-suite values (Tables 3-5), checked against numbers typed from the paper."""

from __future__ import annotations

import pathlib

import pytest
from hydra import compose, initialize_config_dir

from tkoop.robots import get_robot_spec, load_robot
from tkoop.suite import ControlConfig

ROOT = pathlib.Path(__file__).resolve().parents[1]

# suite: (robot, terrain, eps_fail [Table 4], n(0), NNDM hidden, l_D(0), n', m', H [Table 5])
PAPER = {
    "flat-go2": ("go2", "flat", 0.16, 384, 256, 100, 35, 12, 16),
    "flat-a1": ("a1", "flat", 0.16, 384, 256, 100, 35, 12, 16),
    "flat-anymal-d": ("anymal_d", "flat", 0.18, 512, 512, 100, 35, 12, 16),
    "rough-go2": ("go2", "rough", 0.12, 535, 512, 200, 35, 12, 16),
    "flat-h1": ("h1", "flat", 0.15, 214, 256, 100, 45, 19, 24),
    "flat-g1": ("g1", "flat", 0.10, 222, 256, 100, 53, 23, 16),
    "rough-g1": ("g1", "rough", 0.08, 453, 512, 200, 53, 23, 16),
}


def _compose(recipe: str, name: str):
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / recipe / "config"),
                               version_base="1.3"):
        return compose(config_name=name)


@pytest.mark.parametrize("suite", list(PAPER))
def test_suite_configs_carry_the_papers_values(suite: str) -> None:
    robot, terrain, eps_fail, n0, nndm_hidden, length, state_dim, action_dim, horizon = \
        PAPER[suite]
    data = _compose("datasets", suite)
    cfg = _compose("reproduce", suite)
    # one policy per suite, trained on the suite's robot and ground, feeds both recipes
    policy = f"checkpoints/ppo/{suite}/policy.pt"
    assert cfg.policy == data.policy == policy and cfg.suite == data.suite == suite
    ppo = _compose("ppo", suite)
    assert ppo.checkpoint.dir == f"runs/ppo/{suite}"
    # the paper's robot, or the same robot under IsaacLab's gains where the gains pilots
    # chose them (docs/recipes/ppo.md, "Which PD gains")
    assert ppo.env.robot in (robot, f"{robot}_isaaclab") and ppo.env.terrain == terrain
    trained = get_robot_spec(ppo.env.robot)  # the datasets and tracking take its robot
    assert trained.failure_threshold(terrain) == eps_fail and trained.horizon == horizon
    assert trained.state_layout.dim == state_dim
    humanoid = robot in ("h1", "g1")
    # the humanoids' fall-aware settings (the Flat-H1 balance pilot): the gravity block in
    # the state (3 dims more than the paper's), D_incre cut at the fall, selection on falls
    orientation = "gravity" if humanoid else None
    assert cfg.state_orientation == orientation and cfg.tracking.cut_at_fall == humanoid
    assert cfg.algorithm.select_on == ("T_sur_or_fall" if humanoid else "T_sur")
    assert trained.layout(orientation).dim == state_dim + 3 * humanoid
    if humanoid:  # legs-only actor with a gait clock (tkoop.envs.gait)
        assert ppo.env.gait.period_s == 0.8 and ppo.policy.controlled_joints is not None
    # the humanoids' PD-held joints: the normaliser's floor is R-hat's noise std, and the
    # QP solver is Jacobi-scaled (docs/diagnosis/humanoid-mpc.md); the quadrupeds' as before
    floor, scaling = (0.05 / 3 ** 0.5, "jacobi") if humanoid else (1e-3, "none")
    assert cfg.model.state_std_floor == pytest.approx(floor, rel=1e-3)
    assert cfg.control.qp_scaling == scaling
    ControlConfig(**cfg.control)  # builds, as the chains do
    assert cfg.datasets.config_name == suite
    assert data.initial.length == length and data.references.length == 500
    # the reproduction's eps_fail (null: the spec's Table 4 value), n(0), H, NNDM width
    assert cfg.eps_fail is None and get_robot_spec(robot).failure_threshold(terrain) == eps_fail
    assert cfg.model.latent_dim == n0 and cfg.model.nndm_hidden == nndm_hidden
    assert cfg.tracking.horizon == horizon == get_robot_spec(robot).horizon
    assert cfg.algorithm.latent_increment == 100
    assert cfg.model.hidden == 256 and cfg.model.blocks == 3
    # D(0) at Flat-Go2's CPU size in rows (4096 x 100)
    assert data.initial.num_trajectories * data.initial.length == 4096 * 100
    model = load_robot(robot, terrain)
    spec = get_robot_spec(robot)
    assert spec.state_layout.dim == state_dim and model.model.nu == action_dim


def test_the_g1_follow_up_run_changes_only_the_command_range_and_budget() -> None:
    """flat-g1-wide (planned before it ran): flat-g1's run continued with one change, the whole
    command range, for 15M more steps; everything else as flat-g1 (its own run folder)."""
    base, wide = _compose("ppo", "flat-g1"), _compose("ppo", "flat-g1-wide")
    assert base.env.command_curriculum.start == 0.3 and wide.env.command_curriculum is None
    assert (base.collector.total_frames, wide.collector.total_frames) == (50_000_000,
                                                                          65_000_000)
    assert wide.checkpoint.dir == "runs/ppo/flat-g1-wide" != base.checkpoint.dir
    for cfg in (base, wide):
        cfg.env.command_curriculum, cfg.collector.total_frames = None, 0
        cfg.checkpoint.dir, cfg.logger.exp_name = "", ""
    assert base == wide
