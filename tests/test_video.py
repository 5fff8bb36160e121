"""Videos of episodes (blindgrasp_gym.video, ``blindgrasp evaluate --video``): the frames that
were rendered are the frames in the file, in order; the command writes one file per agent and
episode, serially and with --workers; without the [video] extra it says what to install.

The [video] extra is in the test extra, so these tests run everywhere the suite does: nothing
here skips when moviepy or imageio-ffmpeg is missing (the imports below fail instead)."""

from __future__ import annotations

import json
import sys

import gymnasium as gym
import imageio_ffmpeg
import moviepy  # noqa: F401  (the [video] extra must be installed for the suite)
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401  (registers the ids)
from blindgrasp_gym import rendering, video
from blindgrasp_gym.cli import main
from blindgrasp_gym.video import EpisodeVideo
from blindgrasp_gym.wrappers import GraspSafetyFilter

ENV = "BlindGrasp/HandModel1-SetPoint-v0"
SMALL = {"width": 160, "height": 120}


class FrameSpy(gym.Wrapper):
    """Keeps a copy of every frame the env renders (what EpisodeVideo was given)."""

    def __init__(self, env):
        super().__init__(env)
        self.frames = []

    def render(self):
        frame = self.env.render()
        self.frames.append(np.array(frame, copy=True))
        return frame


def decode_mp4(path) -> list[np.ndarray]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    w, h = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader]


def decode_gif(path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]


def _record(tmp_path, steps: int, every: int, **kwargs):
    """Random torques through the safety filter (which keeps the grasp, so the episode goes
    on), recorded into ``clip``."""
    env = FrameSpy(GraspSafetyFilter(gym.make(ENV, render_mode="rgb_array", **SMALL)))
    rec = EpisodeVideo(env, tmp_path, every=every, name="clip", **kwargs)
    rec.action_space.seed(0)
    rec.reset(seed=0)
    for _ in range(steps):
        _, _, terminated, truncated, _ = rec.step(rec.action_space.sample())
        assert not (terminated or truncated)
    path = rec.finish()
    rec.close()
    return env.frames, path, rec


def _mad(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(float) - b.astype(float))))


def _assert_same_sequence(captured, decoded, tolerance: float):
    """Same length; each decoded frame is close to its captured frame and closer to it than to
    its neighbours; consecutive captured frames differ."""
    assert len(decoded) == len(captured)
    for a, b in zip(captured, captured[1:]):
        assert _mad(a, b) > 0.2                     # the hand moved between frames
    for i, d in enumerate(decoded):
        own = _mad(d, captured[i])
        assert own < tolerance, (i, own)
        for j in (i - 1, i + 1):
            if 0 <= j < len(captured):
                assert own < _mad(d, captured[j]), (i, j)


# ------------------------------------------------------------------ EpisodeVideo
def test_ten_frame_mp4_holds_the_rendered_frames_in_order(tmp_path):
    """Reset + 9 × 30 steps of filtered random torques, one frame every 30 steps: 10 frames, each
    frame of the decoded MP4 matches the one rendered for it (H.264 is lossy, so within a
    tolerance) and no frame is lost, duplicated or reordered."""
    captured, path, rec = _record(tmp_path, steps=270, every=30, video_format="mp4")
    assert path == str(tmp_path / "clip.mp4") and rec.videos == [path]
    assert len(captured) == 10
    decoded = decode_mp4(path)
    assert decoded[0].shape == (120, 160, 3)
    _assert_same_sequence(captured, decoded, tolerance=4.0)


def test_gif_when_no_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setattr(video, "ffmpeg_available", lambda: False)
    captured, path, rec = _record(tmp_path, steps=150, every=30)
    assert rec.video_format == "gif" and path == str(tmp_path / "clip.gif")
    assert video.video_file(tmp_path, "clip") == path
    _assert_same_sequence(captured, decode_gif(path), tolerance=8.0)


def test_default_stride_plays_in_real_time(tmp_path):
    assert video.frame_stride(0.003, 30) == 11
    assert video.frame_stride(0.05, 30) == 1
    with pytest.raises(ValueError, match="fps"):
        video.frame_stride(0.003, 0)
    env = gym.make(ENV, render_mode="rgb_array", **SMALL)
    try:
        assert EpisodeVideo(env, tmp_path, fps=10).every == 33
    finally:
        env.close()


def test_unnamed_episodes_keep_record_video_names(tmp_path):
    env = gym.make(ENV, render_mode="rgb_array", horizon_s=0.03, **SMALL)
    rec = EpisodeVideo(env, tmp_path, every=5, name_prefix="hm1")
    for seed in (0, 1):
        rec.reset(seed=seed)
        for _ in range(10):
            rec.step(np.zeros(rec.action_space.shape, np.float32))
    rec.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hm1-episode-0.mp4",
                                                          "hm1-episode-1.mp4"]


def test_video_name_is_a_safe_file_name():
    assert video.video_name("BlindGrasp/Allegro-SetPoint-v1", "sb3:runs/train", 3, True) == \
        "Allegro-SetPoint-v1_sb3_runs_train_filtered_seed3"
    assert video.video_name(ENV, "robust-pid", 0, False) == \
        "HandModel1-SetPoint-v0_robust-pid_unfiltered_seed0"


def test_bad_arguments(tmp_path):
    env = gym.make(ENV, render_mode="rgb_array", **SMALL)
    try:
        with pytest.raises(ValueError, match="video_format"):
            EpisodeVideo(env, tmp_path, video_format="avi")
        with pytest.raises(ValueError, match="every"):
            EpisodeVideo(env, tmp_path, every=0)
    finally:
        env.close()


def test_probe_render_says_why_in_one_line():
    class Broken(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (1,))
        action_space = gym.spaces.Box(-1, 1, (1,))

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, np.float32), {}

        def render(self):
            raise RuntimeError("eglInitialize failed\nsecond line")

    assert video.probe_render(Broken()) == \
        "cannot render offscreen frames: eglInitialize failed"


# ------------------------------------------------------------------ the [video] extra
def test_missing_extra_names_the_install_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "moviepy", None)        # import moviepy → ImportError
    with pytest.raises(video.VideoDependencyError, match=r'pip install -e "\.\[video\]"'):
        video.require_video()
    assert main(["evaluate", "--agent", "zero", "--max-steps", "3",
                 "--video", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --video") and \
        'pip install -e ".[video]"' in err[0]
    assert not (tmp_path / "v").exists()                     # refused before anything ran


# ------------------------------------------------------------------ blindgrasp evaluate --video
def _evaluate(tmp_path, *extra: str) -> tuple[int, dict]:
    out = tmp_path / "out.json"
    rc = main(["evaluate", "--env", ENV, "--env-kwargs", json.dumps(SMALL), "--max-steps", "30",
               "--no-progress", "--json", str(out), "--video", str(tmp_path / "videos"), *extra])
    return rc, (json.loads(out.read_text()) if out.exists() else {})


@pytest.mark.parametrize("filtered", [False, True])
def test_cli_writes_one_video_per_agent_and_episode(tmp_path, filtered, capsys):
    rc, out = _evaluate(tmp_path, "--agent", "hold,robust-pid", "--episodes", "2",
                        *(["--filter"] if filtered else []))
    assert rc == 0, capsys.readouterr().err
    tag = "filtered" if filtered else "unfiltered"
    names = sorted(p.name for p in (tmp_path / "videos").iterdir())
    assert names == sorted(f"HandModel1-SetPoint-v0_{a}_{tag}_seed{s}.mp4"
                           for a in ("hold", "robust-pid") for s in (0, 1))
    assert out["agents"]["robust-pid"]["videos"] == [
        str(tmp_path / "videos" / f"HandModel1-SetPoint-v0_robust-pid_{tag}_seed{s}.mp4")
        for s in (0, 1)]
    frames = decode_mp4(tmp_path / "videos" / f"HandModel1-SetPoint-v0_robust-pid_{tag}_seed0.mp4")
    assert len(frames) == 3 and frames[0].shape == (120, 160, 3)   # steps 0, 11, 22 of 30
    assert "saved 4 video(s)" in capsys.readouterr().out


def test_cli_video_does_not_change_the_results(tmp_path):
    rc, with_video = _evaluate(tmp_path, "--agent", "random", "--filter")
    assert rc == 0
    plain = tmp_path / "plain.json"
    assert main(["evaluate", "--env", ENV, "--env-kwargs", json.dumps(SMALL), "--max-steps",
                 "30", "--no-progress", "--json", str(plain), "--agent", "random",
                 "--filter"]) == 0
    keep = ("success", "failure", "final_pos_error", "final_ori_error", "max_required_friction",
            "cost_steps", "interventions")
    a = with_video["agents"]["random"]["episodes"][0]
    b = json.loads(plain.read_text())["agents"]["random"]["episodes"][0]
    assert {k: a[k] for k in keep} == {k: b[k] for k in keep}


def test_cli_video_with_workers_and_a_cap(tmp_path, capsys):
    """--workers 2: each worker renders and writes its own episodes; --video-episodes 1 keeps
    the first episode of each agent only."""
    rc, out = _evaluate(tmp_path, "--agent", "hold", "--episodes", "2", "--workers", "2",
                        "--video-episodes", "1", "--video-fps", "100")
    assert rc == 0, capsys.readouterr().err
    files = list((tmp_path / "videos").iterdir())
    assert [p.name for p in files] == ["HandModel1-SetPoint-v0_hold_unfiltered_seed0.mp4"]
    assert len(decode_mp4(files[0])) == 11                 # every 3rd step of 30, and the reset


def test_cli_video_headless_in_a_fresh_process(tmp_path):
    """No display, MUJOCO_GL unset: the command itself picks the offscreen backend before its
    parser imports mujoco (the in-process tests run under conftest's choice)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run(
        [sys.executable, "-m", "blindgrasp_gym.cli", "evaluate", "--agent", "hold",
         "--max-steps", "12", "--env-kwargs", json.dumps(SMALL), "--no-progress",
         "--video", str(tmp_path)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    path = tmp_path / "HandModel1-SetPoint-v0_hold_unfiltered_seed0.mp4"
    assert len(decode_mp4(path)) == 2                       # steps 0 and 11


@pytest.mark.parametrize("extra, message", [
    (["--video-fps", "0"], "--video-fps must be > 0"),
    (["--video-episodes", "0"], "--video-episodes must be > 0"),
    (["--env-kwargs", '{"render_mode": "human"}'], "drop render_mode='human'"),
])
def test_cli_video_errors_are_one_line(tmp_path, capsys, extra, message):
    assert main(["evaluate", "--agent", "zero", "--max-steps", "3",
                 "--video", str(tmp_path / "v"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_cli_video_into_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("")
    assert main(["evaluate", "--agent", "zero", "--max-steps", "3", "--video", str(f)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


# ------------------------------------------------------------------ the offscreen backend
@pytest.fixture
def headless_linux(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    return monkeypatch


def _libraries(monkeypatch, *present: str):
    monkeypatch.setattr(rendering.ctypes.util, "find_library",
                        lambda name: f"lib{name}.so" if name in present else None)


def test_osmesa_is_chosen_where_only_osmesa_is_installed(headless_linux):
    _libraries(headless_linux, "OSMesa")
    assert rendering.choose_offscreen_backend() == "osmesa"
    assert rendering.os.environ["MUJOCO_GL"] == "osmesa"


def test_egl_is_preferred(headless_linux):
    _libraries(headless_linux, "EGL", "OSMesa")
    assert rendering.choose_offscreen_backend() == "egl"


def test_nothing_is_set_without_either_library(headless_linux):
    """MuJoCo then keeps GLFW, which imports headless (a MUJOCO_GL naming a missing library
    could stop ``import mujoco``), and check_render_mode names the packages to install."""
    _libraries(headless_linux)
    assert rendering.choose_offscreen_backend() is None
    assert "MUJOCO_GL" not in rendering.os.environ
    with pytest.raises(RuntimeError, match="libegl1.*libosmesa6"):
        rendering.check_render_mode("rgb_array")


def test_check_render_mode_uses_the_chosen_osmesa(headless_linux):
    _libraries(headless_linux, "OSMesa")
    rendering.check_render_mode("rgb_array")
    assert rendering.os.environ["MUJOCO_GL"] == "osmesa"
