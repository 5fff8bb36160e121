"""Videos of episodes: Gymnasium's ``RecordVideo``, fitted to a BlindGrasp env.

A BlindGrasp step is 3 ms (``render_fps`` 333), and a 15 s episode is 5000 steps. Rendering
each step offscreen takes 50–80 ms on a CPU, and ``RecordVideo`` keeps every frame in memory
until the episode ends (0.5 MB a frame at 480 × 360). :class:`EpisodeVideo` therefore keeps
one frame every ``every`` steps. By default that is every 11th step, so that 30 fps plays in
real time (450 frames, ~230 MB and ~30 s of rendering for a 15 s episode). It also names each
file after the episode it shows (``name``, set before the reset) rather than
``rl-video-episode-N``.

The files are MP4 (H.264), written with ``imageio-ffmpeg`` and the ffmpeg binary its wheels
ship. Where no ffmpeg can be found (an ``imageio-ffmpeg`` without a bundled binary, and none
on the PATH or in ``IMAGEIO_FFMPEG_EXE``) they are animated GIFs, written with Pillow. All of it
is the ``[video]`` extra, ``pip install -e ".[video]"``: ``imageio-ffmpeg``, and ``moviepy``,
without which ``RecordVideo`` does not start. :func:`require_video` says so when it is missing.

Frames need an offscreen OpenGL backend. Without a display, call
:func:`blindgrasp_gym.rendering.choose_offscreen_backend` before anything imports ``mujoco``.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from gymnasium.wrappers import RecordVideo

__all__ = ["INSTALL_HINT", "VideoDependencyError", "require_video", "ffmpeg_available",
           "frame_stride", "video_name", "video_file", "probe_render", "EpisodeVideo"]

#: What to run when the video extra is missing.
INSTALL_HINT = 'pip install -e ".[video]"'


class VideoDependencyError(ImportError):
    """moviepy (the ``[video]`` extra) is not installed."""


def require_video() -> None:
    """Raise :class:`VideoDependencyError`, with the command that installs it, unless moviepy
    (which ``gymnasium.wrappers.RecordVideo`` writes with) imports."""
    try:
        import moviepy  # noqa: F401
    except ImportError:
        raise VideoDependencyError(
            f"videos need moviepy (the [video] extra), which is not installed: {INSTALL_HINT} "
            "(or pip install \"blindgrasp-gym[video]\")") from None


def ffmpeg_available() -> bool:
    """Whether ``imageio-ffmpeg`` finds an ffmpeg binary (its own, ``IMAGEIO_FFMPEG_EXE`` or the
    PATH's), which MP4 needs."""
    try:
        import imageio_ffmpeg

        return bool(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError, OSError):
        return False


def frame_stride(control_dt: float, fps: float) -> int:
    """Steps per frame so that ``fps`` frames a second play in real time (at least 1)."""
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    return max(1, int(round(1.0 / (fps * control_dt))))


def video_name(env_id: str, agent: str, seed: int, filtered: bool) -> str:
    """File name (no suffix) of one episode: ``<task id>_<agent>_<filtered|unfiltered>_seed<N>``,
    with characters other than letters, digits, ``.``, ``-`` and ``_`` replaced by ``_``
    (``sb3:runs/train`` becomes ``sb3_runs_train``)."""
    task = env_id.rsplit("/", 1)[-1]
    raw = f"{task}_{agent}_{'filtered' if filtered else 'unfiltered'}_seed{seed}"
    return re.sub(r"[^A-Za-z0-9._-]", "_", raw)


def video_file(folder: str | os.PathLike[str], name: str, video_format: str | None = None) -> str:
    """The path :class:`EpisodeVideo` writes episode ``name`` to in ``folder``."""
    fmt = video_format or ("mp4" if ffmpeg_available() else "gif")
    return os.path.join(os.fspath(folder), f"{name}.{fmt}")


def probe_render(env: gym.Env, seed: int | None = None) -> str | None:
    """None when ``env`` (made with ``render_mode="rgb_array"``) renders a frame after a reset,
    else one line that says why not: an unusable backend or a missing OpenGL library
    (:func:`blindgrasp_gym.rendering.check_render_mode`), or a context that does not start."""
    try:
        env.reset(seed=seed)
        frame = env.render()
    except Exception as exc:                # OpenGL failures come as several exception types
        text = str(exc).strip()
        return f"cannot render offscreen frames: {text.splitlines()[0] if text else repr(exc)}"
    if getattr(frame, "ndim", 0) != 3:
        return f"the env renders no RGB frame (got {type(frame).__name__})"
    return None


class EpisodeVideo(RecordVideo):
    """``gymnasium.wrappers.RecordVideo`` that records every episode, one frame every ``every``
    steps, into ``<video_folder>/<name>.mp4`` (``.gif`` where no ffmpeg is found).

    * ``fps``: frames per second of the file (default 30).
    * ``every``: steps per frame; default :func:`frame_stride` of the env's ``control_dt`` and
      ``fps``, so the video plays in real time. The reset's frame is always kept.
    * ``name``: the file name of the next episode, read when the episode starts; set it before
      each ``reset``. ``None`` keeps RecordVideo's ``<name_prefix>-episode-<N>``.
    * ``video_format``: ``"mp4"``, ``"gif"``, or ``None`` for MP4 where ffmpeg is found.
    * ``episode_trigger``: which episodes to record (default: every one).

    An episode's file is written when the next one starts, at :meth:`finish` or at ``close``.
    A file of the same name is replaced. ``videos`` lists the paths written so far. It works
    over :class:`blindgrasp_gym.wrappers.GraspSafetyFilter` (or under it): the frames show the
    simulator either way.
    """

    def __init__(self, env: gym.Env, video_folder: str | os.PathLike[str], *, fps: int = 30,
                 every: int | None = None, name: str | None = None,
                 video_format: str | None = None,
                 episode_trigger: Callable[[int], bool] | None = None,
                 name_prefix: str = "rl-video") -> None:
        require_video()
        if video_format not in (None, "mp4", "gif"):
            raise ValueError(f"video_format={video_format!r}; use 'mp4', 'gif' or None")
        if every is None:
            every = frame_stride(float(getattr(env.unwrapped, "control_dt", 1.0 / 30)), fps)
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"every must be an int ≥ 1, got {every!r}")
        with warnings.catch_warnings():           # the files are named per episode
            warnings.filterwarnings("ignore", message=".*Overwriting existing videos")
            super().__init__(env, os.fspath(video_folder),
                             episode_trigger=episode_trigger or (lambda _episode: True),
                             name_prefix=name_prefix, fps=fps, disable_logger=True)
        self.every = every
        self.name = name
        self.video_format = video_format or ("mp4" if ffmpeg_available() else "gif")
        self.videos: list[str] = []
        self._steps = 0

    # ------------------------------------------------------------------ RecordVideo hooks
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self._steps = 0
        return super().reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        self._steps += 1
        return super().step(action)

    def _capture_frame(self) -> None:
        # RecordVideo captures at the reset (step 0) and after every step: keep every k-th
        if self._steps % self.every == 0:
            super()._capture_frame()

    def start_recording(self, video_name: str) -> None:
        super().start_recording(self.name if self.name is not None else video_name)

    def stop_recording(self) -> None:
        """Write the episode's frames (if any) and stop recording. The MP4 is written with
        imageio-ffmpeg itself, every frame kept (moviepy's ``ImageSequenceClip``, which
        ``RecordVideo`` uses, drops the last frame of many clip lengths)."""
        assert self._video_name is not None
        path = os.path.join(self.video_folder, f"{self._video_name}.{self.video_format}")
        frames, self.recorded_frames = self.recorded_frames, []
        self.recording, self._video_name = False, None
        if not frames:
            gym.logger.warn("Ignored saving a video as there were zero frames to save.")
            return
        if self.video_format == "mp4":
            _write_mp4(path, frames, self.frames_per_sec)
        else:
            _write_gif(path, frames, self.frames_per_sec)
        self.videos.append(path)

    def finish(self) -> str | None:
        """Write the episode being recorded now (rather than at the next reset); its path, or
        None when nothing was being recorded."""
        if not self.recording:
            return None
        n = len(self.videos)
        self.stop_recording()
        return self.videos[-1] if len(self.videos) > n else None


def _write_mp4(path: str, frames: list[Any], fps: float) -> None:
    import imageio_ffmpeg
    import numpy as np

    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(path, (w, h), fps=fps, codec="libx264", quality=7,
                                         macro_block_size=2, ffmpeg_log_level="error")
    writer.send(None)
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f[..., :3], dtype=np.uint8))
    finally:
        writer.close()


def _write_gif(path: str, frames: list[Any], fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=max(20, int(round(1000.0 / fps))), optimize=False)
