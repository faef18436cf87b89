"""Falls that the paper's T_sur does not count, per row, on a reproduction's held-out refs.

    python lab/scripts/falls.py results/flat-go2/cpu/seed0 --pushes 0 2

T_sur ends at the first step whose mean joint error exceeds eps_fail; a robot lying on its
back whose joints still follow their PD targets keeps "surviving". This tracks the
held-out references again with Ours' selected model, its T(0), DKUC and the open-loop
replay (same seed and protocols as the reproduction) and reports, beside T_sur, the share
of robots that fell (base below the spec's fall height or tilted past 60 degrees), the
share that fell before their joint failure, and survival counting falls too. Writes
``<run>/falls.md`` (``--out``) and prints it.
"""

from __future__ import annotations

import pathlib

import torch

ROOT = pathlib.Path(__file__).resolve().parents[2]
from tkoop.experiment.chains import (  # noqa: E402
    finished_run_parser,
    load_finished_run,
    selected_iteration,
)
from tkoop.experiment.row_tracking import row_tracker  # noqa: E402
from tkoop.experiment.rows import LABELS, ROWS  # noqa: E402


def main() -> None:
    parser = finished_run_parser(__doc__, pushes=[0.0, 2.0], out="falls.md")
    parser.add_argument("--rows", nargs="+", default=["incremental", "incremental_t0", "dkuc",
                                                      "replay"])
    args = parser.parse_intermixed_args()
    torch.set_num_threads(args.threads)
    run = pathlib.Path(args.run).resolve()
    cfg, suite, learners, runs = load_finished_run(run, args.config, args.overrides,
                                              threads=args.threads)
    lines = ["| row | protocol | T_sur | fell | fell before the joint failure | "
             "T_sur counting falls |", "|---|---|---|---|---|---|"]
    for name in args.rows:
        row = ROWS[name]
        j = selected_iteration(row, learners[row.chain], cfg) if row.chain else None
        runner, model, controller = row_tracker(cfg, suite, learners, name, j, runs)
        for push in args.pushes:
            m = runner.track(model, suite.eval_refs, push, controller).metrics
            ci, fci = m["T_sur_ci"], m["T_sur_or_fall_ci"]
            lines.append(f"| {LABELS[name]} | {'plain' if push == 0 else f'push {push:g} m/s'}"
                         f" | {m['T_sur']:.1f} [{ci[0]:.1f}, {ci[1]:.1f}] | "
                         f"{m['fall_share']:.3f} | {m['missed_fall_share']:.3f} | "
                         f"{m['T_sur_or_fall']:.1f} [{fci[0]:.1f}, {fci[1]:.1f}] |")
            print(lines[-1], flush=True)
    text = (f"Falls on {suite.eval_refs.shape[0]} held-out references of {run} "
            f"(`python lab/scripts/falls.py {args.run}`). Fell: base below "
            f"{suite.robot} fall height or tilted > 60 deg at some step of the 200.\n\n"
            + "\n".join(lines) + "\n")
    (run / args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
