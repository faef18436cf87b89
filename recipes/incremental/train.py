"""Algorithm 1 alone (Section 3.3): continual learning and lifting of Koopman dynamics.

    python recipes/incremental/train.py                               # Flat-Go2, CPU scale
    python recipes/incremental/train.py rows=[incremental,no_data_increment,no_dim_increment]
    python recipes/incremental/train.py --config-name flat-go2-small algorithm.max_iterations=3

The reproduction recipe (``recipes/reproduce/reproduce.py``, same configs) restricted to
the ``incremental`` row, without the reference rows and the push sweep: T(0) on D(0), then
MPC tracking -> D_incre -> D(j+1), n(j+1) = n(j) + delta_n -> T(j+1) until TrackConverge.
It writes to the same ``out_dir`` as the reproduction and resumes like it, so a later
``reproduce.py`` run reuses these iterations. See docs/recipes/reproduce.md.
"""

from __future__ import annotations

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "reproduce"))
from with_defaults import run_reproduction  # noqa: E402

DEFAULTS = {"rows": "rows=[incremental]", "reference_rows": "reference_rows=[]",
            "protocols": "protocols=[0.0]", "clip.rows": "clip.rows=[incremental]"}

if __name__ == "__main__":
    run_reproduction(DEFAULTS)
