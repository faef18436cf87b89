"""tkoop.render: clips of a real Go2 tracking run, saved, replayed and rendered small."""

from __future__ import annotations

import dataclasses

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest
import torch
from _gait import gait_references

from tkoop import TkoopDataError
from tkoop.envs.legged import _STATE_SPEC
from tkoop.render import (
    FAIL_RGB,
    ClipRenderer,
    clip_frames,
    clip_of,
    load_clips,
    save_clips,
    write_video,
)
from tkoop.robots import load_robot
from tkoop.tracking import TrackingConfig, make_tracking_env, replay_controller, track

STEPS = 12


@pytest.fixture(scope="module")
def tracked() -> dict:
    refs = gait_references(0.0, n=2, length=STEPS + 30)
    env = make_tracking_env("go2", 2, steps=STEPS)
    try:
        return track(env, replay_controller, refs, TrackingConfig(steps=STEPS, start_index=5),
                     eps_fail=0.16, progress=False)
    finally:
        env.close()


def test_saved_states_replay_the_simulation_exactly(tracked, tmp_path) -> None:
    clip = clip_of({"replay": tracked}, "plain", 0.16, k=2)
    save_clips(tmp_path / "clip_states.pt", [clip])
    (loaded,) = load_clips(tmp_path)
    assert torch.equal(loaded.rows[0].mj_state, clip.rows[0].mj_state)
    assert loaded.protocol == "plain" and loaded.steps == STEPS and loaded.control_dt == 0.02
    # from saved state s and the applied action, mj_step reaches saved state s + 1 (up to the
    # last bits: the env steps through mujoco.rollout)
    robot = load_robot("go2")
    model, data = robot.model, mujoco.MjData(robot.model)
    states, actions = loaded.rows[0].mj_state.numpy(), tracked.data["action"].numpy()
    decimation = round(loaded.control_dt / model.opt.timestep)
    for s in (0, 5, STEPS - 1):
        mujoco.mj_setState(model, data, states[1, s], _STATE_SPEC)
        data.ctrl[:] = actions[1, s]
        for _ in range(decimation):
            mujoco.mj_step(model, data)
        after = np.empty_like(states[1, s])
        mujoco.mj_getState(model, data, after, _STATE_SPEC)
        np.testing.assert_allclose(after, states[1, s + 1], rtol=1e-12, atol=1e-12)
    # and the replayed joint angles are the env's own measured state (float32 there)
    mujoco.mj_setState(model, data, states[0, 7], _STATE_SPEC)
    np.testing.assert_allclose(data.qpos[robot.qpos_adr], tracked.data["state"][0, 7, :12],
                               atol=1e-6)
    # the per-step joint error is the tracking metric's (1/J) ||j - j*||_1
    want = (tracked.joint_pos[0, 3] - tracked.ref_joint_pos[0, 3]).abs().mean()
    assert float(loaded.rows[0].joint_error[0, 3]) == pytest.approx(float(want))


def test_frames_have_the_panel_size_and_follow_the_robot(tracked, tmp_path) -> None:
    clip = clip_of({"replay": tracked}, "plain", 0.16, k=1)
    clip = dataclasses.replace(clip, rows=[clip.rows[0], clip.rows[0]])
    renderer = ClipRenderer(load_robot("go2").model, width=64, height=48)
    try:
        frames = list(clip_frames(clip, renderer, stride=STEPS // 2))
        assert len(frames) == 3  # states 0, 6, 12 of one reference
        assert all(f.shape == (48, 128, 3) and f.dtype == np.uint8 for f in frames)
        # two identical rows give identical panels; the robot moving changes the pixels
        np.testing.assert_array_equal(frames[0][:, :64], frames[0][:, 64:])
        moved = np.abs(frames[2].astype(int) - frames[0].astype(int)).mean()
        again = list(clip_frames(clip, renderer, stride=STEPS // 2))
        np.testing.assert_array_equal(again[2], frames[2])  # rendering is deterministic
        assert moved > 0.5
        # a robot that failed at step 3 is marked (red border) from state 4 on, not before
        failed = dataclasses.replace(clip.rows[1], T_sur=torch.tensor([3]))
        marked = dataclasses.replace(clip, rows=[clip.rows[0], failed])
        frames = list(clip_frames(marked, renderer, stride=2))
        assert tuple(frames[2][0, 64 + 32]) == FAIL_RGB  # state 4
        assert tuple(frames[1][0, 64 + 32]) != FAIL_RGB  # state 2
        assert tuple(frames[2][0, 32]) != FAIL_RGB  # the row that did not fail
    finally:
        renderer.close()
    path = write_video(frames, tmp_path / "clip.mp4", fps=25.0)
    video = imageio.mimread(path)
    assert len(video) == len(frames) and video[0].shape == (48, 128, 3)


def test_a_clip_with_mismatched_rows_is_refused(tracked, tmp_path) -> None:
    clip = clip_of({"replay": tracked}, "plain", 0.16, k=2)
    short = dataclasses.replace(clip.rows[0], mj_state=clip.rows[0].mj_state[:, :5])
    with pytest.raises(TkoopDataError, match="do not match"):
        save_clips(tmp_path / "bad.pt", [dataclasses.replace(clip, rows=[short])])
    with pytest.raises(TkoopDataError, match="no saved clip"):
        load_clips(tmp_path / "missing")


def test_the_telling_frame_shows_a_failure_beside_a_survivor(tracked) -> None:
    from tkoop.render import telling_frame

    clip = clip_of({"replay": tracked}, "plain", 0.16, k=2)
    assert telling_frame([clip], stride=2) == int(0.8 * (STEPS // 2))  # nobody fails
    failed = dataclasses.replace(clip.rows[0], T_sur=torch.tensor([STEPS - 4, 1]))
    both = dataclasses.replace(clip, rows=[clip.rows[0], failed])
    # reference 1: split over states 9..12 (4 states); reference 2: states 2..12 (11), whose
    # middle is state 7 -> frame (STEPS // 2 + 1) + 7 // 2 at stride 2
    assert telling_frame([both], stride=2) == (STEPS // 2 + 1) + 7 // 2


def test_without_the_ffmpeg_plugin_the_clip_is_a_gif(tmp_path, monkeypatch) -> None:
    import sys

    from PIL import Image

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if absent
    frames = [np.full((16, 24, 3), v, dtype=np.uint8) for v in (0, 100, 200)]
    path = write_video(frames, tmp_path / "clip.mp4", fps=25.0)
    assert path.suffix == ".gif" and not (tmp_path / "clip.mp4").exists()
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (24, 16)
        assert gif.info["duration"] == 40  # ms per frame at 25 frames/s


def test_a_recipe_without_rendering_stops_before_its_work(tmp_path) -> None:
    import os
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    env = {**os.environ, "MUJOCO_GL": "disable"}  # no GL context can be made
    run = subprocess.run([sys.executable, str(root / "recipes/reproduce/reproduce.py"),
                          f"out_dir={tmp_path}", f"hydra.run.dir={tmp_path}/hydra",
                          f"datasets.out_dir={tmp_path}/data"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode != 0 and "offscreen rendering failed" in run.stderr
    assert "clip.enabled=false" in run.stderr
    assert not (tmp_path / "data").exists()  # nothing was built or trained


def test_headless_rendering_works_when_torchrl_imports_mujoco_before_tkoop() -> None:
    """TorchRL imports MuJoCo on its own import, before tkoop can set MUJOCO_GL=egl; a recipe
    that imports TorchRL first must still render on a machine without a display."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    code = ("import torchrl, mujoco.rendering.classic.gl_context as g\n"
            "assert g._MUJOCO_GL == ''  # MuJoCo chose before tkoop was imported\n"
            "from tkoop.render import check_rendering\n"
            "check_rendering()\n"
            "print('rendered')\n")
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, check=False,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().endswith("rendered")
