"""Reproduces one suite end to end: Tables 1-2, Figures 2-4 (Section 4), one command.

    python recipes/reproduce/reproduce.py                            # Flat-Go2, CPU scale (~1 h)
    python recipes/reproduce/reproduce.py --config-name flat-go2-small   # ~10 min
    python recipes/reproduce/reproduce.py --config-name flat-go2-paper   # the paper's counts
    python recipes/reproduce/reproduce.py seed=1 out_dir=results/flat-go2/cpu-seed1
    python recipes/reproduce/reproduce.py -m seed=0,1,2 hydra/launcher=joblib \
        hydra.launcher.n_jobs=2 threads=1                    # three seeds, one job a core
    python recipes/reproduce/reproduce.py +variant=algorithm1   # Algorithm 1 alone

Stages (each resumable: rerun the same command after an interruption):

1. datasets: D(0) and R-hat from the committed walking policy (``recipes/datasets``), kept
   when they exist;
2. world models, one chain each (:class:`tkoop.algorithms.IncrementalLearner`, one
   wandb/CSV run per chain and seed): Algorithm 1 (``incremental``) and its two ablations
   (``no_data_increment``, ``no_dim_increment``, sharing its T(0)), each run for all
   ``algorithm.max_iterations`` increments so that they compare at equal iteration counts;
   the baselines DKRL, DKAC, DKUC, NNDM trained once on the same D(0);
3. tracking: the model each row selects (:data:`ROWS`: ``incremental`` is Algorithm 1 with
   the paper's TrackConverge applied to its chain, ``incremental_t0`` its T(0),
   ``incremental_all`` its last iteration, an ablation its last iteration), plus the
   ``replay`` and ``ppo`` reference rows, on the held-out references under the plain
   protocol and the push sweep; with ``track_increment_refs: all`` also on the increment
   references (plain), which Algorithm 1 itself tracks only where it reads them;
4. outputs in ``out_dir``: ``metrics.json``, ``table.md`` / ``table.csv`` (with 95 %
   bootstrap intervals), ``iterations.md`` / ``iterations.csv`` (every chain's every
   iteration: Table 2 at equal iteration counts), ``kstep.md`` / ``kstep.csv`` /
   ``kstep.png``, ``tracking.png``.
"""

from __future__ import annotations

import pathlib

import hydra
from omegaconf import DictConfig

from tkoop.errors import TkoopConfigError
from tkoop.experiment import ReproduceConfig, check_config


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.ReproduceConfig`), an ``out_dir`` / ``runs_dir`` made with
    other settings, and the walking policy where the datasets still have to be built from
    it or the ppo row runs it."""
    check_config(cfg, ReproduceConfig)
    from tkoop.experiment.settings import check_settings, finished_rows

    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    runs = pathlib.Path(hydra.utils.to_absolute_path(cfg.runs_dir)) if cfg.get("runs_dir") \
        else out / "runs"
    finished_rows(out, cfg)  # results and models made with other settings: refused
    check_settings(cfg, runs, write=False)
    data = pathlib.Path(hydra.utils.to_absolute_path(cfg.datasets.out_dir))
    built = all((data / k / "metadata.json").is_file() for k in ("initial", "references"))
    policy = pathlib.Path(hydra.utils.to_absolute_path(cfg.policy))
    if not built or "ppo" in cfg.reference_rows:
        why = f"the datasets in {data} are built from it" if not built else "the ppo row runs it"
        if not policy.is_file():
            raise TkoopConfigError(f"policy = {cfg.policy}: no such walking-policy checkpoint "
                                   f"({why}); train one with recipes/ppo/train.py or point "
                                   f"policy at one")
        from tkoop.rl.checkpoint import load_checkpoint

        load_checkpoint(policy)  # a corrupt, truncated or unsafe file: refused now


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before anything heavy is imported, any data, model or process made
    from tkoop.experiment.stages import run

    run(cfg)


if __name__ == "__main__":
    main()
