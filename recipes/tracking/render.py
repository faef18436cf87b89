"""Renders a saved tracking clip again, without re-simulating: the saved MuJoCo states are
replayed (``clip_states.pt``, written by the reproduction and the tracking recipe).

    python recipes/tracking/render.py run=results/flat-go2/cpu/seed0
    python recipes/tracking/render.py run=results/flat-go2/cpu/seed0 width=640 height=480 \\
        out=/tmp/big.mp4 references=1

Writes ``out`` (default: ``<run>/tracking.mp4``, or ``.gif`` without imageio-ffmpeg) and a
middle frame beside it as ``<stem>_frame.png``; prints one JSON line.
"""

from __future__ import annotations

import json
import pathlib
import time

import hydra
from omegaconf import DictConfig

from tkoop.errors import TkoopConfigError
from tkoop.experiment import RenderConfig, check_config
from tkoop.experiment.recipe_configs import missing_input


def check_inputs(cfg: DictConfig) -> pathlib.Path:
    """The schema (:class:`tkoop.experiment.RenderConfig`) and the saved clip ``run`` names
    (a run folder holding ``clip_states.pt``, or the file), before MuJoCo is loaded; the
    clip file's path."""
    check_config(cfg, RenderConfig)
    if not cfg.run:
        raise TkoopConfigError("run = None: give the run folder (or its clip_states.pt): "
                               "run=<path>")
    run = pathlib.Path(hydra.utils.to_absolute_path(cfg.run))
    clips = run / "clip_states.pt" if run.is_dir() else run
    if not clips.is_file():
        raise missing_input("run", cfg.run, clips, "saved clip (clip_states.pt)",
                            "run the reproduction or the tracking recipe with "
                            "clip.enabled=true first")
    return clips


@hydra.main(config_path="config", config_name="render", version_base="1.3")
def main(cfg: DictConfig) -> None:
    check_inputs(cfg)  # before MuJoCo is imported or a frame rendered
    from PIL import Image

    from tkoop.render import load_clips, render_clips

    run = pathlib.Path(hydra.utils.to_absolute_path(cfg.run))
    clips = load_clips(run)
    folder = run if run.is_dir() else run.parent
    out = pathlib.Path(hydra.utils.to_absolute_path(cfg.out)) if cfg.out else \
        folder / "tracking.mp4"
    start = time.perf_counter()
    video, frame = render_clips(clips, out, width=int(cfg.width), height=int(cfg.height),
                                stride=int(cfg.stride), references=cfg.references,
                                progress=bool(cfg.progress))
    Image.fromarray(frame).save(video.with_name(video.stem + "_frame.png"))
    print(json.dumps({"video": str(video), "clips": len(clips),
                      "rows": [r.label for r in clips[0].rows],
                      "seconds": round(time.perf_counter() - start, 1)}))


if __name__ == "__main__":
    main()
