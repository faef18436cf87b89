"""DKRL's local operators in closed loop: one controller-side change, the same trained model.

    python lab/scripts/dkrl_clusters.py results/flat-go2/cpu/seed0 --pushes 0 1 --threads 1

DKRL predicts as well as Ours' T(0) (same lift, loss, data and epochs; K = 5 GMM operators
instead of one) yet tracks worse. This tracks the held-out references with the DKRL row's
model twice per protocol, one change between the two:

(a) ``per step`` (the reproduction's rule): every MPC solve uses the operator (A_k, B_k) of
    the measured state's cluster, k = argmax_k p(k | x_bar_t);
(b) ``held``: each robot keeps the cluster of its first state for the whole run. This
    removes the switching and also makes most solves use an operator fitted on another part
    of the gait, so it tests the first-state operator, not the cost of switching alone.

Reports T_sur [95 % interval], E_JrAE, the share of MPC solves per cluster and of D(0)'s
training states per cluster, the mean number of cluster switches per robot under (a), and
the T_sur of robots that never switch against those that do (correlational only); solves
and switches count the steps before each robot's failure only. Writes
``<run>/dkrl_clusters.md`` (``--out``) and prints it.
"""

from __future__ import annotations

import pathlib

import torch

ROOT = pathlib.Path(__file__).resolve().parents[2]
from tkoop.experiment.chains import finished_run_parser, load_finished_run  # noqa: E402
from tkoop.experiment.row_tracking import row_tracker  # noqa: E402


class RecordedClusters:
    """Stands in for ``model.cluster``: records each call's assignment (one call per MPC
    step, all robots at once) and, with ``hold``, returns the first call's for every call."""

    def __init__(self, assign, hold: bool) -> None:
        self.assign, self.hold = assign, hold
        self.steps: list[torch.Tensor] = []

    def __call__(self, x_bar: torch.Tensor) -> torch.Tensor:
        if self.hold and self.steps:
            if x_bar.shape[0] != self.steps[0].shape[0]:
                raise ValueError(f"held clusters of {self.steps[0].shape[0]} robots asked for "
                                 f"{x_bar.shape[0]}: one recorder per tracking run")
            k = self.steps[0]
        else:
            k = self.assign(x_bar)
        self.steps.append(k)
        return k

    def clusters(self) -> torch.Tensor:
        """(N, steps) the cluster each robot's MPC used at each step."""
        return torch.stack(self.steps, 1).cpu()

    def switches(self, t_sur: torch.Tensor | None = None) -> torch.Tensor:
        """(N,) how often each robot's cluster changes between consecutive MPC steps; with
        ``t_sur`` (N,), only among the steps k < T_sur_i before the robot failed."""
        k = self.clusters()
        change = k[:, 1:] != k[:, :-1]  # between steps k - 1 and k, k = 1..
        if t_sur is not None:
            change &= torch.arange(1, k.shape[1])[None] < t_sur.cpu()[:, None]
        return change.sum(1)


def _interval(m: dict, key: str = "T_sur") -> str:
    lo, hi = m[f"{key}_ci"]
    return f"{m[key]:.1f} [{lo:.1f}, {hi:.1f}]"


def main() -> None:
    parser = finished_run_parser(__doc__, pushes=[0.0, 1.0], out="dkrl_clusters.md")
    args = parser.parse_intermixed_args()
    torch.set_num_threads(args.threads)
    run = pathlib.Path(args.run).resolve()
    cfg, suite, learners, runs = load_finished_run(
        run, args.config, [*args.overrides, "rows=[dkrl]", "reference_rows=[]"],
        threads=args.threads)
    runner, model, _ = row_tracker(cfg, suite, learners, "dkrl", 0, runs)
    K = model.num_clusters
    train = suite.initial.rows[torch.isin(suite.initial.rows.get("traj_id"), suite.train_ids)]
    data_k = model.gmm.assign(model.normalizer.normalize(train.get("state")))
    share = lambda k: "/".join(f"{(k == c).double().mean():.2f}" for c in range(K))
    # over the steps before each robot failed (the states after it are off D(0)'s support)
    lines = [f"D(0) training states per cluster 0..{K - 1}: {share(data_k)}", "",
             "| protocol | rule | T_sur | E_JrAE | MPC solves per cluster | switches per robot "
             "| T_sur, robots that never switch | T_sur, robots that switch |",
             # solves, switches: the steps before each robot's failure only
             "|---|---|---|---|---|---|---|---|"]
    original = model.cluster  # the class's method, bound; restored by deleting the patch
    try:
        for push in args.pushes:
            for rule in ("per step", "held"):
                recorder = RecordedClusters(original, hold=rule == "held")
                model.cluster = recorder
                out = runner.track(model, suite.eval_refs, push, one_batch=True)
                m, t_sur = out.metrics, out.per_robot["T_sur"].double().cpu()
                used = recorder.clusters()
                solves = used[torch.arange(used.shape[1])[None] < t_sur[:, None]]
                cells = ["-", "-", "-"]
                if rule == "per step":
                    sw = recorder.switches(t_sur)
                    never, some = t_sur[sw == 0], t_sur[sw > 0]
                    cells = [f"{sw.double().mean():.1f}",
                             f"{never.mean():.1f} ({never.numel()} robots)" if never.numel()
                             else "-",
                             f"{some.mean():.1f} ({some.numel()} robots)" if some.numel()
                             else "-"]
                protocol = "plain" if push == 0 else f"push {push:g} m/s"
                lines.append(f"| {protocol} | {rule} | {_interval(m)} | {m['E_JrAE']:.1f} | "
                             f"{share(solves)} | " + " | ".join(cells) + " |")
                print(lines[-1], flush=True)
    finally:
        del model.cluster
    text = (f"DKRL's cluster rule in closed loop on {suite.eval_refs.shape[0]} held-out "
            f"references of {args.run} (`python lab/scripts/dkrl_clusters.py {args.run}`); the "
            f"model is the reproduction's DKRL T(0), only the rule that picks its operator "
            f"changes. Solves and switches: the steps before each robot's failure.\n\n"
            + "\n".join(lines) + "\n")
    (run / args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
