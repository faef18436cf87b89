"""Device-agnostic control: every tensor the MPC creates follows its inputs' device.

Without a GPU, the check runs under ``torch.device("meta")`` as the default device: a
tensor created without an explicit device would land on "meta" and break the computation
or its result; the answers must equal those computed outside it. With CUDA, the same
policy runs its model on the GPU and must give the CPU's actions on the env's device."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tkoop.control import solve_mpc
from tkoop.control.learning import LearnedMPCCost, MPCImitationLoss
from tkoop.control.policy import KoopmanMPCPolicy
from tkoop.control.sampling import SamplingMPCPolicy
from tkoop.models import DeltaDynamicsModel, KoopmanModel


def _inputs() -> dict:
    """Everything the calls take, made on the CPU (as an env and a config hand them over)."""
    torch.manual_seed(0)
    model = KoopmanModel(4, 2, 8, hidden=8, blocks=1)
    torch.manual_seed(1)
    nndm = DeltaDynamicsModel(4, 2, hidden=8, blocks=1)
    ones = torch.ones(2)
    cost = LearnedMPCCost(4, 2, S=0.01)  # modules are made where they live, then moved
    loss = MPCImitationLoss(model, cost, 3, ones, -ones, ones)
    return dict(model=model, nndm=nndm, cost=cost, loss=loss, x=torch.randn(5, 4),
                ref=torch.randn(5, 3, 4),
                low=-0.5 * torch.ones(5, 2), high=0.5 * torch.ones(5, 2), u_min=-ones,
                u_max=ones, u_min64=-ones.double(), u_max64=ones.double(),
                demo=0.1 * torch.ones(5, 2), prev=torch.zeros(5, 2))


def _run_all(c: dict) -> list[torch.Tensor]:
    model, x, ref, box = c["model"], c["x"], c["ref"], (c["low"], c["high"])
    policy = KoopmanMPCPolicy(model, 3, c["u_min"], c["u_max"], S=0.1)
    first = policy(x, ref, *box)
    second = policy(x, ref, *box)  # warm start and u_prev from the first call
    A, B = (w.detach().double() for w in model.operators())
    z0 = model.encode(x).detach().double()
    U = solve_mpc(A, B, z0, model.normalizer.normalize(ref).double(), 1.0, 1e-3, 1.0,
                  c["u_min64"], c["u_max64"])
    cost, loss = c["cost"], c["loss"]
    td = TensorDict(state=x, reference=ref, action=c["demo"], action_prev=c["prev"],
                    action_low=box[0], action_high=box[1], batch_size=[5])
    value = loss(td)["loss_imitation"]
    (grad,) = torch.autograd.grad(value, [cost.log_q])
    sampled = SamplingMPCPolicy(c["nndm"], 3, c["u_min"], c["u_max"], num_candidates=8)(
        x, ref, *box)
    return [first, second, U, value.detach(), grad, sampled]


def test_the_mpc_creates_nothing_on_the_default_device() -> None:
    want = _run_all(_inputs())
    inputs = _inputs()
    with torch.device("meta"):
        got = _run_all(inputs)
    for g, w in zip(got, want):
        assert g.device.type == "cpu"
        torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_gpu_model_acts_for_a_cpu_env() -> None:
    c = _inputs()
    box = (c["low"], c["high"])
    want = KoopmanMPCPolicy(c["model"], 3, c["u_min"], c["u_max"])(c["x"], c["ref"], *box)
    policy = KoopmanMPCPolicy(c["model"].cuda(), 3, c["u_min"], c["u_max"])
    got = policy(c["x"], c["ref"], *box)
    assert got.device.type == "cpu"
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
