"""Rendered clips of tracking runs: several rows' robots side by side, each with a ghost.

A :class:`TrackingClip` holds what a clip needs and nothing else, for K references of one
protocol: the simulated MuJoCo states of each row's robots (``mjSTATE_FULLPHYSICS`` rows,
as :func:`tkoop.tracking.track` returns them), the reference's own states, the per-step
joint error and each robot's T_sur. It is saved next to a run (``clip_states.pt``) so a
clip can be rendered again without re-simulating (``recipes/tracking/render.py``).

Each frame has one panel per row: the robot, a translucent ghost of the reference pose at
that step, a camera that follows the robot's base, and a caption with the row, the step,
the per-step joint error (1/J) ||j_t - j*_t||_1 against eps_fail, and, from the step a
robot fails on, a red mark with that step. Rendering is MuJoCo's offscreen renderer;
headless machines use EGL (``MUJOCO_GL=egl``, Mesa's software rasteriser is enough).
Shadows and reflections are off: they triple the software renderer's cost.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont
from tqdm import tqdm

from tkoop.errors import TkoopConfigError, TkoopDataError
from tkoop.rl.checkpoint import load_checkpoint, save_checkpoint

if TYPE_CHECKING:
    from tkoop.tracking import TrackingResult

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
GHOST_RGBA = (0.35, 0.75, 1.0, 0.35)  # the reference pose
FAIL_RGB = (220, 40, 40)


@dataclass
class RowStates:
    """One row's K robots (tensors on the CPU)."""

    label: str
    mj_state: torch.Tensor  # (K, T + 1, nstate) float64: state s follows step s - 1
    joint_error: torch.Tensor  # (K, T) (1/J) ||j_t - j*_t||_1 [rad] of steps 1..T
    T_sur: torch.Tensor  # (K,) steps before the first failure (T: never failed)


@dataclass
class TrackingClip:
    """K references of one protocol, several rows: see the module doc."""

    robot: str
    terrain: str
    terrain_seed: int
    eps_fail: float
    control_dt: float  # [s] between two states
    protocol: str  # shown in the caption, e.g. "plain" or "push 2.0 m/s"
    reference_mj_state: torch.Tensor  # (K, T + 1, nstate) the reference, aligned with rows
    rows: list[RowStates]

    def validate(self) -> None:
        shape = tuple(self.reference_mj_state.shape)
        for row in self.rows:
            k, t1 = shape[:2]
            if tuple(row.mj_state.shape) != shape or tuple(row.joint_error.shape) != (k, t1 - 1) \
                    or tuple(row.T_sur.shape) != (k,):
                raise TkoopDataError(
                    f"clip row {row.label!r}: states {tuple(row.mj_state.shape)}, errors "
                    f"{tuple(row.joint_error.shape)}, T_sur {tuple(row.T_sur.shape)} do not "
                    f"match the reference's {shape}")
            if not torch.isfinite(row.mj_state).all():
                raise TkoopDataError(f"clip row {row.label!r} holds non-finite MuJoCo states")

    @property
    def num_references(self) -> int:
        return int(self.reference_mj_state.shape[0])

    @property
    def steps(self) -> int:
        return int(self.reference_mj_state.shape[1]) - 1


def clip_row(label: str, tracked: TrackingResult, k: int) -> RowStates:
    """The first ``k`` robots of a :func:`tkoop.tracking.track` output."""
    error = (tracked.joint_pos[:k] - tracked.ref_joint_pos[:k]).abs().mean(-1)
    return RowStates(label, tracked.data["mj_state"][:k].double().cpu().clone(),
                     error.cpu().clone(), tracked.per_robot["T_sur"][:k].cpu().clone())


def clip_of(tracked: dict[str, TrackingResult], protocol: str, eps_fail: float, k: int
            ) -> TrackingClip:
    """A clip of the first ``k`` references from :func:`tkoop.tracking.track` outputs of the
    same references, one per row label (in display order)."""
    first = next(iter(tracked.values()))
    scene = first.scene
    return TrackingClip(robot=scene["robot"], terrain=scene["terrain"],
                        terrain_seed=int(scene["terrain_seed"]), eps_fail=float(eps_fail),
                        control_dt=float(scene["control_dt"]), protocol=protocol,
                        reference_mj_state=first.reference_mj_state[:k].double().clone(),
                        rows=[clip_row(label, out, k) for label, out in tracked.items()])


def resolve_clip_rows(wanted: list[str], plain_T_sur: dict[str, float],
                      baselines: tuple[str, ...] = ("dkrl", "dkac", "dkuc", "nndm")
                      ) -> list[str]:
    """The rows of a clip: ``wanted`` with ``best_baseline`` replaced by the baseline with
    the highest plain-protocol T_sur among those run (``plain_T_sur``: row -> T_sur).

    >>> resolve_clip_rows(["incremental", "best_baseline", "replay"],
    ...                   {"incremental": 190.0, "dkuc": 150.0, "nndm": 160.0, "replay": 180.0})
    ['incremental', 'nndm', 'replay']
    """
    rows = []
    for name in wanted:
        if name == "best_baseline":
            ran = [b for b in baselines if b in plain_T_sur]
            if not ran:
                continue
            name = max(ran, key=lambda b: plain_T_sur[b])
        if name not in plain_T_sur:
            raise TkoopConfigError(f"clip row {name!r} is not among the rows run "
                                   f"({sorted(plain_T_sur)}): add it to the rows or drop it "
                                   f"from clip.rows")
        if name not in rows:
            rows.append(name)
    return rows


def save_clips(path: str | os.PathLike, clips: list[TrackingClip]) -> None:
    for clip in clips:
        clip.validate()
    save_checkpoint(pathlib.Path(path), {"clips": [
        {**asdict(c), "rows": [asdict(r) for r in c.rows]} for c in clips]})


def load_clips(path: str | os.PathLike) -> list[TrackingClip]:
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / "clip_states.pt"
    if not path.is_file():
        raise TkoopDataError(f"no saved clip at {path}: run the reproduction or the tracking "
                             f"recipe with clip.enabled=true first")
    clips = []
    for raw in load_checkpoint(path)["clips"]:
        clip = TrackingClip(**{**raw, "rows": [RowStates(**r) for r in raw["rows"]]})
        clip.validate()
        clips.append(clip)
    return clips


def _egl_when_headless() -> None:
    """Points MuJoCo's offscreen renderer at EGL when ``MUJOCO_GL=egl`` was set after MuJoCo
    had read it (empty, at its first import). ``tkoop/__init__`` sets it on a machine without
    a display, but a script that imports TorchRL (which imports MuJoCo) before tkoop would
    otherwise get GLFW, which needs a display."""
    from mujoco.rendering.classic import gl_context

    chosen = os.environ.get("MUJOCO_GL", "").lower().strip()
    if gl_context._MUJOCO_GL == "" and chosen == "egl" and gl_context._SYSTEM == "Linux":
        try:
            from mujoco.egl import GLContext
        except (ImportError, OSError, AttributeError):  # no libEGL: keep MuJoCo's choice
            return
        gl_context.GLContext = GLContext


def check_rendering() -> None:
    """Raises :class:`~tkoop.errors.TkoopConfigError` now if offscreen rendering cannot work
    here, so that a recipe stops before its work rather than at its clip."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/>"
                                           "</worldbody></mujoco>")
    ClipRenderer(model, 16, 16).close()


class ClipRenderer:
    """Renders panels of ``model`` (one MjData per panel and one for the ghost)."""

    def __init__(self, model: mujoco.MjModel, width: int = 320, height: int = 240,
                 distance: float | None = None) -> None:
        if width < 16 or height < 16:
            raise TkoopConfigError(f"clip panels must be at least 16 x 16 pixels, got "
                                   f"{width} x {height}")
        self.model, self.width, self.height = model, width, height
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        _egl_when_headless()
        try:
            self.renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:  # mujoco.FatalError: no GL context
            raise TkoopConfigError(
                f"offscreen rendering failed ({exc}); on a machine without a display set "
                f"MUJOCO_GL=egl before mujoco is imported (tkoop does so when it is imported "
                f"first and no DISPLAY is set), or turn clips off (clip.enabled=false)") from exc
        self.data, self.ghost = mujoco.MjData(model), mujoco.MjData(model)
        self.option, self.perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.azimuth, self.camera.elevation = 135.0, -20.0
        self.distance = distance
        try:
            self.font = ImageFont.load_default(size=max(10, height // 18))
        except TypeError:  # Pillow < 10.1
            self.font = ImageFont.load_default()

    def close(self) -> None:
        self.renderer.close()

    def _set(self, data: mujoco.MjData, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, data, np.ascontiguousarray(state, dtype=np.float64),
                           _STATE_SPEC)
        mujoco.mj_forward(self.model, data)

    def panel(self, state: np.ndarray, reference: np.ndarray, caption: list[str],
              failed: bool) -> np.ndarray:
        """(height, width, 3) uint8: the robot at ``state``, the ghost at ``reference``."""
        self._set(self.data, state)
        self._set(self.ghost, reference)
        if self.distance is None:  # about four standing heights away
            self.distance = max(1.2, 4.5 * float(self.data.qpos[2]))
        self.camera.lookat[:] = self.data.qpos[:3]
        self.camera.distance = self.distance
        self.renderer.update_scene(self.data, self.camera)
        scene = self.renderer.scene
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):
            scene.flags[flag] = 0
        first = scene.ngeom
        mujoco.mjv_addGeoms(self.model, self.ghost, self.option, self.perturb,
                            mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
        for i in range(first, scene.ngeom):
            scene.geoms[i].rgba[:] = GHOST_RGBA
            scene.geoms[i].matid = -1
        image = Image.fromarray(self.renderer.render())
        draw = ImageDraw.Draw(image)
        for i, line in enumerate(caption):
            colour = FAIL_RGB if failed and i == len(caption) - 1 else (255, 255, 255)
            draw.text((6, 4 + i * (self.font.size + 3)), line, fill=colour, font=self.font,
                      stroke_width=2, stroke_fill=(0, 0, 0))
        if failed:
            draw.rectangle([0, 0, self.width - 1, self.height - 1], outline=FAIL_RGB, width=4)
        return np.asarray(image)


def clip_frames(clip: TrackingClip, renderer: ClipRenderer, stride: int = 2,
                references: int | None = None) -> Iterator[np.ndarray]:
    """Frames (height, width x rows, 3) of ``clip``: every ``stride``-th state of each of
    its first ``references`` references, the rows side by side."""
    clip.validate()
    if stride < 1:
        raise TkoopConfigError(f"stride must be >= 1, got {stride}")
    for k in range(min(references or clip.num_references, clip.num_references)):
        renderer.distance = None  # re-framed for each reference
        for s in range(0, clip.steps + 1, stride):
            panels = []
            for row in clip.rows:
                t_sur = int(row.T_sur[k])
                failed = s >= t_sur + 1 and t_sur < clip.steps  # state T_sur + 1 fails
                error = float(row.joint_error[k, s - 1]) if s > 0 else 0.0
                caption = [row.label, f"{clip.protocol}, ref {k + 1}, step {s}/{clip.steps}",
                           f"joint err {error:.3f} / eps {clip.eps_fail:.2f} rad",
                           f"FAILED at step {t_sur + 1}" if failed else ""]
                panels.append(renderer.panel(row.mj_state[k, s].numpy(),
                                             clip.reference_mj_state[k, s].numpy(),
                                             caption, failed))
            yield np.concatenate(panels, axis=1)


def render_clips(clips: list[TrackingClip], path: str | os.PathLike, *, width: int = 320,
                 height: int = 240, stride: int = 2, references: int | None = None,
                 progress: bool = True) -> tuple[pathlib.Path, np.ndarray]:
    """Renders ``clips`` one after another into a video at ``path`` (played in real time:
    ``1 / (stride * control_dt)`` frames per second). Returns the written path (``.gif``
    instead of ``.mp4`` where imageio's ffmpeg plugin is missing) and a telling frame
    (:func:`telling_frame`)."""
    from tkoop.robots import load_robot

    if not clips:
        raise TkoopDataError("no clip to render")
    first = clips[0]
    robot = load_robot(first.robot, first.terrain, terrain_seed=first.terrain_seed)
    renderer = ClipRenderer(robot.model, width, height)
    fps = 1.0 / (stride * first.control_dt)
    total = sum(min(references or c.num_references, c.num_references) * (c.steps // stride + 1)
                for c in clips)
    frames = []
    try:
        bar = tqdm(total=total, desc="render", unit="frame", disable=not progress)
        for clip in clips:
            for frame in clip_frames(clip, renderer, stride, references):
                frames.append(frame)
                bar.update(1)
        bar.close()
    finally:
        renderer.close()
    pick = telling_frame(clips, stride, references)
    return write_video(frames, pathlib.Path(path), fps), frames[pick]


def telling_frame(clips: list[TrackingClip], stride: int = 2,
                  references: int | None = None) -> int:
    """The index of a frame that shows a difference between the rows: the middle of the
    longest run of states during which some rows have failed and others not (on a tie the
    later clip, the strongest push being shown last); without one, 80 % into the first
    reference."""
    best, start = None, 0  # (run length, clip order, frame index)
    for c, clip in enumerate(clips):
        per_ref = clip.steps // stride + 1
        for k in range(min(references or clip.num_references, clip.num_references)):
            states = torch.arange(clip.steps + 1)
            failed = torch.zeros(clip.steps + 1, dtype=torch.long)
            for row in clip.rows:
                t_sur = int(row.T_sur[k])
                if t_sur < clip.steps:
                    failed += (states >= t_sur + 1).long()
            split = ((failed > 0) & (failed < len(clip.rows))).tolist() + [False]
            run = 0
            for s, on in enumerate(split):
                if on:
                    run += 1
                    continue
                if run and (best is None or (run, c) >= best[:2]):
                    middle = s - 1 - run // 2
                    best = (run, c, start + k * per_ref + middle // stride)
                run = 0
        start += min(references or clip.num_references, clip.num_references) * per_ref
    return best[2] if best else int(0.8 * (clips[0].steps // stride))


def write_video(frames: list[np.ndarray], path: pathlib.Path, fps: float) -> pathlib.Path:
    """An H.264 MP4 through imageio-ffmpeg (a PyPI wheel with its own ffmpeg), else a GIF
    through Pillow; written to a temporary name, then renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the plugin imageio needs for .mp4)
    except ImportError:
        path = path.with_suffix(".gif")
        tmp = path.with_name(path.name + ".tmp.gif")
        images = [Image.fromarray(f) for f in frames]
        images[0].save(tmp, save_all=True, append_images=images[1:],
                       duration=round(1000 / fps), loop=0)
    else:
        tmp = path.with_name(path.stem + ".tmp" + path.suffix)
        even = [f[: f.shape[0] // 2 * 2, : f.shape[1] // 2 * 2] for f in frames]  # yuv420p
        imageio.mimwrite(tmp, even, fps=fps, codec="libx264", quality=7,
                         macro_block_size=1, ffmpeg_log_level="error")
    os.replace(tmp, path)
    return path


def write_clip(clips: list[TrackingClip], out_dir: str | os.PathLike, *, width: int = 320,
               height: int = 240, stride: int = 2, loggers: tuple = (),
               progress: bool = True) -> dict:
    """Saves ``clips`` (``clip_states.pt``), renders them to ``tracking.mp4`` (or ``.gif``)
    with one frame as ``tracking_frame.png``, and logs the video to the wandb loggers
    among ``loggers``. Returns the paths and the seconds spent rendering."""
    import time

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_clips(out / "clip_states.pt", clips)
    start = time.perf_counter()
    video, frame = render_clips(clips, out / "tracking.mp4", width=width, height=height,
                                stride=stride, progress=progress)
    Image.fromarray(frame).save(out / "tracking_frame.png")
    seconds = time.perf_counter() - start
    for logger in loggers:
        if type(logger).__name__ == "WandbLogger":  # a file path needs no moviepy
            import wandb

            logger.experiment.log({"tracking/clip": wandb.Video(str(video))})
    return {"video": str(video), "frame": str(out / "tracking_frame.png"),
            "states": str(out / "clip_states.pt"), "render_seconds": seconds}
