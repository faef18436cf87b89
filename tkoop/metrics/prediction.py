"""k-step prediction error (Section 4.1):

.. math::

    E_{pre}(k) = \\frac{1}{k\\,n'} \\sum_{t=1}^{k} \\| x_t - x^*_t \\|_1, \\qquad x_0 = x^*_0

where x_t is the model's open-loop prediction from the true x*_0 under the recorded
actions. States are compared normalised (the paper normalises every quantity to N(0, 1));
the value is averaged over every window of k + 1 steps of the held-out trajectories,
starting every ``stride`` steps.
"""

from __future__ import annotations

import torch

from tkoop.errors import TkoopDataError

PAPER_KS = (1, 3, 6, 9, 12, 15)


@torch.no_grad()
def kstep_prediction_error(model: torch.nn.Module, trajectories: list, ks=PAPER_KS,
                           stride: int = 5, batch: int = 4096, normalizer=None
                           ) -> dict[int, float]:
    """{k: E_pre(k)} of ``model`` (anything with ``predict_states(x0, u)`` and a
    ``normalizer``) on ``trajectories`` (TensorDicts [T] with "state" and "action").

    Errors are measured in ``normalizer``'s units (default: the model's own). Models
    normalised on different datasets (T(j) on D(j)) are compared with one fixed normalizer,
    e.g. D(0)'s :class:`tkoop.models.koopman.StateNormalizer`."""
    k_max = max(ks)
    starts_x, windows_x, windows_u = [], [], []
    for traj in trajectories:
        x, u = traj["state"], traj["action"]
        for t in range(0, x.shape[0] - k_max, stride):
            starts_x.append(x[t])
            windows_x.append(x[t + 1:t + 1 + k_max])
            windows_u.append(u[t:t + k_max])
    if not starts_x:
        raise TkoopDataError(f"no held-out trajectory is longer than k = {k_max} steps")
    x0, x_true, u = torch.stack(starts_x), torch.stack(windows_x), torch.stack(windows_u)
    norm = model.normalizer if normalizer is None else normalizer
    device = next((t.device for t in (*model.parameters(), *model.buffers())), x0.device)
    at = next((t.device for t in norm.buffers()), x0.device)  # the normalizer's device
    abs_err = []
    for i in range(0, x0.shape[0], batch):  # batches go to the model's device, errors back
        pred = model.predict_states(x0[i:i + batch].to(device), u[i:i + batch].to(device))
        truth = x_true[i:i + batch].to(at)
        abs_err.append((norm.normalize(pred.to(at, truth.dtype)) - norm.normalize(truth))
                       .abs().cpu())
    err = torch.cat(abs_err).mean(0).sum(-1)  # (k_max,): sum over dims, mean over windows
    n_state = x0.shape[-1]
    return {k: float(err[:k].sum() / (k * n_state)) for k in ks}
