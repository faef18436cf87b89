# @package _global_
# Algorithm 1 alone (Section 3.3): the reproduction restricted to the ``incremental`` row,
# without the reference rows and the push sweep. It writes to the suite's out_dir and
# resumes like the reproduction, so a later full reproduction reuses these iterations.
#   python recipes/reproduce/reproduce.py +variant=algorithm1
#   python recipes/reproduce/reproduce.py --config-name flat-go2-small +variant=algorithm1 \
#       algorithm.max_iterations=3
rows: [incremental]
reference_rows: []
protocols: [0.0]
clip:
  rows: [incremental]
