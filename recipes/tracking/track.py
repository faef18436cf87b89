"""Tracks the noisy references R-hat with each method's controller; Table 8 / Figure 3.

    python recipes/tracking/track.py                         # Flat-Go2, CPU scale
    python recipes/tracking/track.py methods=[incremental] protocols=[0.0] num_references=16

Writes ``table.md``, ``table.csv``, ``tracking.png`` and ``metrics.json`` to ``out_dir``:
for every row (methods, then the reference rows ``replay`` and ``ppo``) and every push size,
the seven tracking errors of Appendix E.4 and T_sur; and, unless ``clip.enabled=false``,
``tracking.mp4`` (``tracking_frame.png``, ``clip_states.pt``): the first references' robots
of ``clip.rows`` side by side, plain and under the strongest push (tkoop.render).
"""

from __future__ import annotations

import json
import pathlib
import time

import hydra
from omegaconf import DictConfig

from tkoop.errors import TkoopConfigError
from tkoop.experiment import TrackConfig, check_config
from tkoop.experiment.recipe_configs import missing_input

LABELS = {"incremental": "Ours T(0)", "dkrl": "DKRL", "dkac": "DKAC", "dkuc": "DKUC",
          "nndm": "NNDM", "replay": "replay (reference actions)", "ppo": "ppo (reference policy)"}


def check_inputs(cfg: DictConfig) -> None:
    """Everything about ``cfg`` that can be checked before any work: its schema
    (:class:`tkoop.experiment.TrackConfig`), the references (their length against
    ``tracking.start_index`` + ``tracking.steps``, read from their metadata), a model file
    per method and the walking policy of the ``ppo`` row, each checkpoint then read
    (``weights_only=True``) so that a corrupt one stops the call before the first row."""
    check_config(cfg, TrackConfig)
    absolute = lambda value: pathlib.Path(hydra.utils.to_absolute_path(value))
    refs = absolute(cfg.references)
    if not (refs / "metadata.json").is_file():
        raise missing_input("references", cfg.references, refs,
                            "reference dataset (metadata.json)", "build R with "
                            "recipes/datasets/build.py or point references at its references/ "
                            "folder")
    meta = json.loads((refs / "metadata.json").read_text())
    steps, trajectories = int(meta.get("num_steps", 0)), int(meta.get("num_trajectories", 0))
    need = int(cfg.tracking.start_index) + int(cfg.tracking.steps) + 1
    if trajectories and steps % trajectories == 0 and steps // trajectories < need:
        raise TkoopConfigError(f"tracking.start_index = {cfg.tracking.start_index} + "
                               f"tracking.steps = {cfg.tracking.steps}: the references in "
                               f"{refs} have {steps // trajectories} states each, {need} are "
                               f"needed; lower them or build longer references")
    files = [("models", cfg.models, absolute(cfg.models) / f"{method}.pt",
              f"{method} model", "train it with recipes/koopman/train.py or drop it from "
              "methods") for method in cfg.methods]
    if "ppo" in cfg.reference_rows:
        files.append(("policy", cfg.policy, absolute(cfg.policy), "walking-policy checkpoint",
                      "train one with recipes/ppo/train.py or drop ppo from reference_rows"))
    for key, value, path, what, hint in files:
        if not path.is_file():
            raise missing_input(key, value, path, what, hint)
    from tkoop.rl.checkpoint import load_checkpoint

    for _, _, path, _, _ in files:
        load_checkpoint(path)  # a corrupt, truncated or unsafe file: refused now


def controller_for(row: str, cfg: DictConfig, env, models_dir: pathlib.Path):
    import torch

    from tkoop.methods import load_model
    from tkoop.rl import load_checkpoint
    from tkoop.tracking import model_controller, ppo_controller, replay_controller

    if row == "replay":
        return replay_controller
    if row == "ppo":
        return ppo_controller.from_checkpoint(hydra.utils.to_absolute_path(cfg.policy))
    model = load_model(load_checkpoint(models_dir / f"{row}.pt"))
    return model_controller(row, model, torch.as_tensor(env.robot.u_min),
                            torch.as_tensor(env.robot.u_max), int(cfg.tracking.horizon),
                            Q=cfg.mpc.Q, R=cfg.mpc.R, S=float(cfg.mpc.get("S", 0.0)),
                            nndm=dict(cfg.nndm), seed=int(cfg.tracking.seed))


@hydra.main(config_path="config", config_name="flat-go2", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before anything heavy is imported or out_dir made
    import torch

    from tkoop.atomic import write_json_atomic
    from tkoop.data import TrajectoryDataset
    from tkoop.render import check_rendering, clip_of, resolve_clip_rows, write_clip
    from tkoop.robots import get_robot_spec
    from tkoop.tracking import TrackingConfig, make_tracking_env, references_tensor, track

    torch.set_num_threads(int(cfg.threads))
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out_dir))
    if cfg.get("clip") and cfg.clip.enabled:
        check_rendering()  # before the work, not after it
    out.mkdir(parents=True, exist_ok=True)
    refs_ds = TrajectoryDataset.load(hydra.utils.to_absolute_path(cfg.references))
    spec = get_robot_spec(refs_ds.meta.robot)
    eps_fail = cfg.eps_fail or spec.failure_threshold(refs_ds.meta.terrain)
    ids = torch.arange(min(int(cfg.num_references), refs_ds.num_trajectories))
    refs = references_tensor(refs_ds.trajectories(ids))
    models_dir = pathlib.Path(hydra.utils.to_absolute_path(cfg.models))
    results: dict = {}
    example: dict = {}
    clip_protocols = sorted({0.0, max(float(p) for p in cfg.protocols)})
    clip_k = min(int(cfg.clip.references), len(ids)) if cfg.clip.enabled else 0
    clip_tracks: dict = {p: {} for p in clip_protocols}  # push -> row -> first robots
    for row in list(cfg.methods) + list(cfg.reference_rows):
        for push in cfg.protocols:
            start = time.perf_counter()
            env = make_tracking_env(spec.name, len(ids), refs_ds.meta.terrain,
                                    steps=int(cfg.tracking.steps), seed=int(cfg.tracking.seed))
            controller = controller_for(row, cfg, env, models_dir)
            track_cfg = TrackingConfig(**cfg.tracking, push_velocity=float(push))
            out_row = track(env, controller, refs, track_cfg, eps_fail, progress=False)
            env.close()
            metrics = dict(out_row.metrics)
            metrics["seconds"] = time.perf_counter() - start
            results.setdefault(row, {})[str(push)] = metrics
            if float(push) == 0.0:
                example[row] = (out_row.joint_pos[0], out_row.ref_joint_pos[0])
            if clip_k and float(push) in clip_tracks:  # the clip shows these very robots
                clip_tracks[float(push)][row] = out_row
            print(f"{row:12s} push {push}: T_sur {metrics['T_sur']:.1f}, E_JrPE "
                  f"{metrics['E_JrPE']:.4f} ({metrics['seconds']:.0f} s)")
    write_outputs(results, example, out, f"{cfg.suite} ({cfg.scale} scale, {len(ids)} refs)",
                  eps_fail)
    clip = {}
    if clip_k:
        rows = resolve_clip_rows(list(cfg.clip.rows),
                                 {r: v["0.0"]["T_sur"] for r, v in results.items() if "0.0" in v})
        clips = [clip_of({LABELS[r]: clip_tracks[p][r] for r in rows},
                         "plain" if p == 0 else f"push {p:g} m/s", eps_fail, clip_k)
                 for p in clip_protocols]
        clip = write_clip(clips, out, width=int(cfg.clip.width), height=int(cfg.clip.height),
                          stride=int(cfg.clip.stride))
        print(f"clip: {clip['video']} ({clip['render_seconds']:.0f} s rendering)")
    write_json_atomic(out / "metrics.json", {"suite": cfg.suite, "scale": cfg.scale,
                                             "eps_fail": eps_fail, "references": len(ids),
                                             "rows": results, "clip": clip})
    print(json.dumps({"out_dir": str(out), **{r: v["0.0"]["T_sur"] for r, v in results.items()
                                               if "0.0" in v}}))


def write_outputs(results: dict, example: dict, out: pathlib.Path, title: str,
                  eps_fail: float) -> None:
    from tkoop.reporting import plot_joint_tracking, write_tracking_table

    write_tracking_table(results, out / "table", f"Tracking of R-hat, {title}, eps_fail "
                         f"{eps_fail}", LABELS)
    plot_joint_tracking(example, out / "tracking.png", title, labels=LABELS)


if __name__ == "__main__":
    main()
