"""Learning through the MPC: Ours' model with a learned MPC cost, or fine-tuned through the
MPC (control-aware), or both, evaluated like every row of the reproduction.

    python recipes/mpc_learning/learn.py                        # Flat-Go2, CPU scale, seed 0
    python recipes/mpc_learning/learn.py seed=1 mpc_learning.steps=600
    python recipes/mpc_learning/learn.py rows=[incremental,incremental_cost_and_model]

The reproduction recipe (``recipes/reproduce/reproduce.py``, same configs) restricted to the
rows ``incremental`` (Ours, for comparison), ``incremental_learned_cost`` and
``incremental_control_aware``, without the reference rows. It reads and extends the seed's
reproduction runs (``runs_dir``: trained chains and caches, reused when the reproduction ran
first, else trained) and writes its tables to ``<seed folder>/mpc_learning/``, so the
reproduction's own tables are left alone. What is learned
(``tkoop.control.learning``): diagonal Q, R and the smoothing weight S, positive, so that
the MPC's first action u_0(x*_i, x*_{i+1..i+H}) matches the recorded action u*_i of the
increment references (training references only); or A and B (optionally the lifting
network) on the same loss plus Eq. 6 (``mpc_learning.kstep_weight``). Settings: the
``mpc_learning`` block of the reproduction config. See docs/recipes/mpc_learning.md.
"""

from __future__ import annotations

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "reproduce"))
from with_defaults import run_reproduction  # noqa: E402

DEFAULTS = {"rows": "rows=[incremental,incremental_learned_cost,incremental_control_aware]",
            "reference_rows": "reference_rows=[]",
            # the seed's own reproduction runs (trained chains, caches); tables apart
            "runs_dir": "runs_dir=results/${suite}/${scale}/seed${seed}/runs",
            "out_dir": "out_dir=results/${suite}/${scale}/seed${seed}/mpc_learning",
            # the clip shows Ours beside its two learned variants
            "clip.rows": "clip.rows=[incremental,incremental_learned_cost,"
                         "incremental_control_aware]"}

if __name__ == "__main__":
    run_reproduction(DEFAULTS)
