"""The choices of the library's string options, in one module that imports nothing heavy,
so that a recipe's config is checked (:mod:`tkoop.experiment.configs`) before torch, TorchRL
or MuJoCo are loaded. The modules that use an option import its choices from here."""

from __future__ import annotations

QP_SCALINGS = ("none", "jacobi")  # tkoop.control.BoxQP: iterate on H, or on D H D
TRACKING_BOUNDS = ("reference", "joint")  # the MPC box: each reference's actions, the joints
SHARD_BACKENDS = ("direct", "process", "ray")  # where tracking / collection shards run
SELECTION_SCORES = ("T_sur", "T_sur_or_fall")  # what TrackConverge reads
STATE_ORIENTATIONS = ("quat", "gravity", "none")  # the state's orientation block
NORMALIZATIONS = ("current", "initial")  # each T(j) on D(j)'s statistics, or on D(0)'s
METHODS = ("incremental", "dkrl", "dkac", "dkuc", "nndm")  # tkoop.methods: the five methods
REPLAY_WEIGHTINGS = ("window", "trajectory")  # tkoop.data.dataset: uniform over windows, or
# TorchRL's SliceSampler (uniform over trajectories)
LOGGER_BACKENDS = ("", "csv", "wandb", "tensorboard", "mlflow")  # torchrl's get_logger; "": off

# Mirrors of choices whose home modules load MuJoCo or torch and are not changed here
# (tkoop.robots, tkoop.envs): tests/test_bad_inputs.py keeps each equal to its source.
# tkoop.robots.ROBOTS (a recipe config names one; register_robot adds others in code only)
ROBOT_NAMES = ("go2", "a1", "anymal_d", "h1", "g1", "h1_isaaclab", "g1_isaaclab")
TERRAINS = ("flat", "rough")  # tkoop.robots.terrain.TERRAINS
REWARD_TERM_NAMES = ("track_lin_vel_xy_exp", "track_ang_vel_z_exp", "lin_vel_z_l2",
                     "ang_vel_xy_l2", "flat_orientation_l2", "dof_torques_l2", "dof_acc_l2",
                     "action_rate_l2", "pose_deviation_l2", "gait_contact",
                     "feet_swing_height_l2")  # tkoop.envs.rewards.REWARD_TERMS
GAIT_TERM_NAMES = ("gait_contact", "feet_swing_height_l2")  # tkoop.envs.rewards.GAIT_TERMS
