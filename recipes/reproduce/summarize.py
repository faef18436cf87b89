"""Summary over seeds of a suite's reproduction, beside the paper's numbers
(:mod:`tkoop.experiment.summary`).

    python recipes/reproduce/summarize.py results/flat-go2/cpu     # reads seed*/metrics.json,
                                                                   # writes summary.md, README.md
    python recipes/reproduce/summarize.py results                  # Table 1 over the suites
"""

from __future__ import annotations

import pathlib
import sys

from tkoop.experiment.suite_readme import write_suite_readme
from tkoop.experiment.summary import summarize, summarize_suites

if __name__ == "__main__":
    target = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/flat-go2/cpu")
    if any(target.glob("seed*/metrics.json")):
        print(summarize(target))
        print(f"wrote {write_suite_readme(target)}")
    else:  # a results root: Table 1 over its suites
        print(summarize_suites(target))
