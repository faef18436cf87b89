"""scripts/dkrl_clusters.py: the cluster recorder sees one call per MPC step, its switch count
matches a hand count, and the held rule makes the MPC use the first state's operator."""

from __future__ import annotations

import importlib.util
import pathlib

import pytest
import torch

from tkoop.control.policy import KoopmanMPCPolicy
from tkoop.errors import TkoopConfigError
from tkoop.models import LocalKoopmanModel

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("dkrl_clusters",
                                               ROOT / "scripts" / "dkrl_clusters.py")
dkrl_clusters = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dkrl_clusters)

N_STATE, N_ACT, H = 4, 2, 3


def _model() -> LocalKoopmanModel:
    torch.manual_seed(0)
    model = LocalKoopmanModel(N_STATE, N_ACT, 6, num_clusters=2, hidden=8, blocks=1)
    g = torch.Generator().manual_seed(0)
    blobs = torch.cat([torch.randn(64, N_STATE, generator=g) * 0.1 - 3.0,
                       torch.randn(64, N_STATE, generator=g) * 0.1 + 3.0])
    model.gmm.fit(blobs)
    with torch.no_grad():  # two clearly different operators
        model.B_k[1].mul_(-2.0)
    return model


def _policy(model: LocalKoopmanModel) -> KoopmanMPCPolicy:
    return KoopmanMPCPolicy(model, H, -torch.ones(N_ACT), torch.ones(N_ACT), warm_start=False)


def test_recorder_counts_switches_and_holds_the_first_cluster() -> None:
    model = _model()
    low, high = torch.full((1, N_STATE), -3.0), torch.full((1, N_STATE), 3.0)
    states = [low, high, high, low]  # robot 0: clusters a, b, b, a -> 2 switches
    cluster_of = [model.cluster(model.normalizer.normalize(s)).item() for s in (low, high)]
    assert cluster_of[0] != cluster_of[1]
    ref = torch.zeros(1, H, N_STATE)

    per_step = dkrl_clusters.RecordedClusters(model.cluster, hold=False)
    held = dkrl_clusters.RecordedClusters(model.cluster, hold=True)
    actions = {}
    for name, recorder in (("per step", per_step), ("held", held)):
        model.cluster = recorder
        policy = _policy(model)
        actions[name] = [policy(x, ref) for x in states]
        del model.cluster  # back to the class's method
    assert [k.item() for k in per_step.steps] == [cluster_of[0], cluster_of[1],
                                                  cluster_of[1], cluster_of[0]]
    assert per_step.switches().tolist() == [2]
    # only the steps before the failure: T_sur 2 keeps the change 0 -> 1, T_sur 0 none
    assert per_step.switches(torch.tensor([2])).tolist() == [1]
    assert per_step.switches(torch.tensor([4])).tolist() == [2]
    assert per_step.switches(torch.tensor([0])).tolist() == [0]
    assert [k.item() for k in held.steps] == [cluster_of[0]] * 4
    assert held.switches().tolist() == [0]
    # held: the high states are solved with the low state's operator, so the actions differ
    # from the per-step rule's there and agree where both pick the same operator
    torch.testing.assert_close(actions["held"][0], actions["per step"][0])
    torch.testing.assert_close(actions["held"][3], actions["per step"][3])
    assert not torch.allclose(actions["held"][1], actions["per step"][1])
    # and they are what the low cluster's own MPC gives at the high state
    x_bar = model.normalizer.normalize(states[1])
    z0 = model.encode_normalized(x_bar).double()
    direct = _policy(model).mpcs[cluster_of[0]].solve(
        z0, model.normalizer.normalize(ref).double(), None, None, None, None)[:, 0]
    torch.testing.assert_close(actions["held"][1].double(), direct.to(actions["held"][1].device),
                               rtol=1e-6, atol=1e-6)


def test_a_folder_without_a_finished_run_is_refused(tmp_path) -> None:
    with pytest.raises(TkoopConfigError, match="no metrics.json: pass a reproduction's"):
        dkrl_clusters.load_finished_run(tmp_path, "flat-go2")
