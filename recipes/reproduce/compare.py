"""Two reproductions side by side, row by row and seed by seed (:mod:`tkoop.experiment.compare`).

    python recipes/reproduce/compare.py lab/results/flat-go2/archive/cpu-epochs-24-19-14 \\
        results/flat-go2/cpu
"""

from __future__ import annotations

from tkoop.experiment.compare import main

if __name__ == "__main__":
    main()
