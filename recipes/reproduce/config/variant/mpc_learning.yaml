# @package _global_
# Learning through the MPC (docs/recipes/mpc_learning.md): Ours' model with a learned MPC
# cost, or fine-tuned through the MPC (control-aware), evaluated like every row of the
# reproduction, beside Ours. It reads and extends the seed's reproduction runs (trained
# chains and caches, reused when the reproduction ran first, else trained) and writes its
# tables to <seed folder>/mpc_learning/, leaving the reproduction's own tables alone.
#   python recipes/reproduce/reproduce.py +variant=mpc_learning
#   python recipes/reproduce/reproduce.py +variant=mpc_learning seed=1 mpc_learning.steps=600
rows: [incremental, incremental_learned_cost, incremental_control_aware]
reference_rows: []
runs_dir: results/${suite}/${scale}/seed${seed}/runs
out_dir: results/${suite}/${scale}/seed${seed}/mpc_learning
clip:
  rows: [incremental, incremental_learned_cost, incremental_control_aware]
