"""Is the trained (A, B) the best linear map for its own lift? E_pre(k) of a Koopman model
beside the same lift g with (A, B) refit by least squares on its training data.

    python lab/scripts/epre_least_squares.py \
        results/flat-go2/cpu/seed1/runs/incremental/models/T0.pt --seed 1

Refits (EDMD on the frozen lift, :mod:`tkoop.models.least_squares`): [A B] = argmin
sum_t ||g(x_{t+1}) - A g(x_t) - B u_t||^2 over ``--transitions`` transitions of D(0)'s
training split (``--seed``'s split, as the reproduction draws it), with a ridge ``--ridge``.
Then E_pre(k) on held-out D(0) trajectories in D(0)'s normalisation (the reproduction's
units) for: the trained model, the refit, the same fit on the state alone (DMDc: what the
lift adds), and persistence (x_t = x_0). If the refit predicts much better, (A, B) are
under-trained for the lift; if not, the lift itself limits the linear model.
Prints a markdown table and one JSON line last.
"""

from __future__ import annotations

import argparse
import json

import torch

from tkoop.data import TrajectoryDataset
from tkoop.methods import dataset_statistics, load_model
from tkoop.metrics.prediction import PAPER_KS, kstep_prediction_error
from tkoop.models.koopman import StateNormalizer
from tkoop.models.least_squares import (
    refit_linear_operators,
    ridge_regression,
    sample_transitions,
)
from tkoop.rl import load_checkpoint


class _LinearOnState(torch.nn.Module):
    """DMDc: x_bar+ = A x_bar + B u on the normalised state alone (no lift)."""

    def __init__(self, normalizer: StateNormalizer, weights: torch.Tensor) -> None:
        super().__init__()
        self.normalizer, self.weights = normalizer, weights  # (n', n' + m)

    def predict_states(self, x0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x, out = self.normalizer.normalize(x0).double(), []
        for h in range(actions.shape[1]):
            x = torch.cat([x, actions[:, h].double()], -1) @ self.weights.T
            out.append(x)
        return self.normalizer.denormalize(torch.stack(out, 1).float())


class _Persistence(torch.nn.Module):
    def __init__(self, normalizer: StateNormalizer) -> None:
        super().__init__()
        self.normalizer = normalizer

    def predict_states(self, x0: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return x0[:, None].expand(-1, actions.shape[1], -1)


@torch.no_grad()
def refit(model, data: TrajectoryDataset, ids: torch.Tensor, transitions: int, ridge: float,
          seed: int) -> tuple[torch.nn.Module, torch.nn.Module]:
    """``model`` with (A, B) refit on its own lift, and the same fit on the normalised state
    alone (DMDc), on about ``transitions`` transitions of the trajectories ``ids``."""
    x0, u0, x1 = sample_transitions(data, ids, transitions, seed)
    norm = model.normalizer
    dmdc = ridge_regression(torch.cat([norm.normalize(x0), u0], -1), norm.normalize(x1), ridge)
    return (refit_linear_operators(model, x0, u0, x1, ridge=ridge),
            _LinearOnState(norm, dmdc))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("--data", default="data/flat-go2/cpu/initial")
    parser.add_argument("--held-out", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0, help="the reproduction's seed (split)")
    parser.add_argument("--transitions", type=int, default=150_000)
    parser.add_argument("--ridge", type=float, default=1e-6, help="x mean diagonal of the Gram")
    parser.add_argument("--trajectories", type=int, default=200, help="held out, evaluated")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    data = TrajectoryDataset.load(args.data, verify=False)
    train_ids, held = data.split_ids(args.held_out, seed=args.seed)
    stats = dataset_statistics(data, train_ids)
    d0 = StateNormalizer(stats["state_mean"], stats["state_std"])
    model = load_model(load_checkpoint(args.model)).eval()
    fitted, dmdc = refit(model, data, train_ids, args.transitions, args.ridge, args.seed)
    trajs = data.trajectories(held[:args.trajectories])
    rows = {"trained (A, B)": model, "least-squares (A, B), same lift": fitted,
            "least-squares on the state alone (DMDc, no lift)": dmdc,
            "persistence": _Persistence(d0)}
    errors = {name: kstep_prediction_error(m, trajs, PAPER_KS, normalizer=d0)
              for name, m in rows.items()}
    print("| predictor | " + " | ".join(f"E_pre({k})" for k in PAPER_KS) + " |")
    print("|---|" + "---|" * len(PAPER_KS))
    for name, e in errors.items():
        print(f"| {name} | " + " | ".join(f"{e[k]:.4f}" for k in PAPER_KS) + " |")
    print(json.dumps({"model": args.model, "transitions": args.transitions,
                      **{name: {str(k): v for k, v in e.items()} for name, e in errors.items()}}))


if __name__ == "__main__":
    main()
