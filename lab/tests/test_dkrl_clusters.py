"""lab/scripts/dkrl_clusters.py: the cluster recorder sees one call per MPC step, its switch
count matches a hand count, the held rule makes the MPC use the first state's operator, and on
a finished run the reproduction's rule gives its DKRL row."""

from __future__ import annotations

import importlib.util
import json
import pathlib
import subprocess
import sys

import pytest
import torch

from tkoop.control.policy import KoopmanMPCPolicy
from tkoop.errors import TkoopConfigError
from tkoop.models import LocalKoopmanModel

ROOT = pathlib.Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("dkrl_clusters",
                                               ROOT / "lab" / "scripts" / "dkrl_clusters.py")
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


# a reproduction at tiny scale (tests/test_reproduce.py's counts) with the DKRL row alone
TINY = ['datasets.overrides=["initial.num_trajectories=64","initial.num_envs=64",'
        '"initial.length=40","references.num_trajectories=12","references.num_envs=12",'
        '"references.length=120"]',
        "eval_references=4", "increment_offsets=[0,20]", "algorithm.max_iterations=2",
        "algorithm.latent_increment=10", "train.epochs=1", "model.latent_dim=40",
        "model.hidden=32", "model.nndm_hidden=32", "tracking.steps=60", "progress=false",
        "threads=1", "clip.enabled=false", "protocols=[0.0,1.0]"]


def test_on_a_finished_run_the_reproductions_rule_gives_its_dkrl_row(tmp_path) -> None:
    """The script on a finished reproduction: its unchanged cluster rule (the reproduction's)
    gives the table's DKRL T_sur, and the held rule is a second, full-length row; nothing is
    trained, so other settings, or a missing model, are refused first."""
    data, out_dir = tmp_path / "data", tmp_path / "run"
    run = subprocess.run(
        [sys.executable, str(ROOT / "recipes/reproduce/reproduce.py"), f"out_dir={out_dir}",
         f"datasets.out_dir={data}", f"hydra.run.dir={out_dir}/hydra", *TINY, "rows=[dkrl]",
         "reference_rows=[]"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads((out_dir / "metrics.json").read_text())["rows"]
    probe = lambda *extra: subprocess.run(
        [sys.executable, str(ROOT / "lab" / "scripts" / "dkrl_clusters.py"), str(out_dir),
         f"datasets.out_dir={data}", *TINY, *extra, "--pushes", "0", "--threads", "1"],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    out = probe()
    assert out.returncode == 0, out.stderr[-3000:]
    probe_rows = [line.split(" | ") for line in
                  (out_dir / "dkrl_clusters.md").read_text().splitlines()
                  if line.startswith("| plain |")]
    assert [r[1] for r in probe_rows] == ["per step", "held"]
    dkrl = rows["dkrl"]["tracking"]["0.0"]
    ci = dkrl["T_sur_ci"]
    assert probe_rows[0][2] == f"{dkrl['T_sur']:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"
    assert probe_rows[0][3] == f"{dkrl['E_JrAE']:.1f}"
    assert float(probe_rows[0][5]) >= 0  # switches per robot under the reproduction's rule
    assert probe_rows[1][5:] == ["-", "-", "- |"]  # none under the held rule
    out = probe("train.epochs=2")
    assert out.returncode != 0 and "other settings (train.epochs" in out.stderr
    (out_dir / "runs" / "dkrl" / "models" / "T0.pt").unlink()
    out = probe()
    assert out.returncode != 0 and "lacks trained models (T0.pt)" in out.stderr
