"""Choosing and checking MuJoCo's OpenGL backend, without touching the process by import.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and keeps that backend for
the life of the process. Importing :mod:`blindgrasp_gym` therefore changes nothing. Code that
is about to render (a command that writes frames, a script, a test) calls
:func:`choose_offscreen_backend` before anything imports ``mujoco``. The env calls
:func:`check_render_mode` before it opens a renderer or a viewer, so that a missing display or
library becomes a clear error. Otherwise GLFW's failure ends the interpreter, or OpenGL's
messages say nothing useful.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

__all__ = ["has_display", "choose_offscreen_backend", "check_render_mode", "SceneView"]

_RENDER_MODES = ("rgb_array", "human")
#: Values of MUJOCO_GL under which MuJoCo uses GLFW (which needs a display).
_GLFW_VALUES = ("", "glfw", "enable", "enabled", "on", "true", "1")


def _linux() -> bool:
    return sys.platform.startswith("linux")


def has_display() -> bool:
    """Whether this process can reach a display. Outside Linux this is assumed True: macOS and
    Windows do not rely on DISPLAY / WAYLAND_DISPLAY."""
    if not _linux():
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def choose_offscreen_backend() -> str | None:
    """Select an offscreen backend when nothing else can work, and only then.

    Sets ``MUJOCO_GL`` and returns its value only on Linux, only when ``MUJOCO_GL`` is unset,
    only when there is no display (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``), and only when
    ``mujoco`` is not imported yet. Setting it later would not change MuJoCo's backend. The
    value is ``"egl"`` (a GPU's or Mesa's), or ``"osmesa"`` where libEGL cannot be found but
    libOSMesa can. Where neither can be found it sets nothing (MuJoCo then keeps GLFW, which
    imports without a display, and :func:`check_render_mode` says what to install). In every
    other case it changes nothing and returns None. So a program that may render can call it
    first thing, whether it renders or not.
    """
    if not _linux() or "MUJOCO_GL" in os.environ or has_display() or "mujoco" in sys.modules:
        return None
    if ctypes.util.find_library("EGL") is not None:
        backend = "egl"
    elif ctypes.util.find_library("OSMesa") is not None:
        backend = "osmesa"
    else:
        return None
    os.environ["MUJOCO_GL"] = backend
    return backend


def _backend() -> str:
    """The backend in use: the one the imported ``mujoco`` chose, otherwise the one that
    ``MUJOCO_GL`` will select ('' for MuJoCo's default)."""
    mj = sys.modules.get("mujoco")
    ctx = getattr(mj, "GLContext", None) if mj is not None else None
    module = getattr(ctx, "__module__", "") or ""
    if module.startswith("mujoco."):
        return module.split(".")[-1]
    return os.environ.get("MUJOCO_GL", "").strip().lower()


def check_render_mode(mode: str | None) -> None:
    """Raise a RuntimeError that says what to do when ``mode`` cannot work in this process.

    Call it before a viewer or renderer starts. GLFW without a display ends the interpreter rather
    than raising.

    * ``"human"`` on Linux with neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set: there is no
      display for a viewer. Use ``render_mode="rgb_array"``.
    * ``"rgb_array"`` with the OSMesa backend when the OSMesa library cannot be found, or with
      EGL when libEGL cannot be found: name the package to install, or the other backend.
    * ``"rgb_array"`` on Linux without a display when MuJoCo uses (or will use) GLFW: choose EGL
      (or OSMesa) with :func:`choose_offscreen_backend` if ``mujoco`` is not imported yet (and
      name the packages when neither library is installed). Otherwise say to set
      ``MUJOCO_GL=egl`` before ``mujoco`` is imported.

    ``None`` (no rendering) always passes. An unknown mode raises ValueError.
    """
    if mode is None:
        return
    if mode not in _RENDER_MODES:
        raise ValueError(f"render_mode={mode!r}; use None, 'rgb_array' or 'human'")
    if mode == "human":
        if not has_display():
            raise RuntimeError(
                "render_mode='human' needs a display, and this process has none (neither DISPLAY "
                "nor WAYLAND_DISPLAY is set). Use render_mode='rgb_array' for offscreen frames, "
                "or run under a display server (for example xvfb-run).")
        return
    backend = _backend()
    if backend in ("disable", "disabled", "off", "false", "0"):
        raise RuntimeError(f"MUJOCO_GL={backend} turns MuJoCo's rendering off; unset it, or set "
                           "it to egl or osmesa for offscreen frames")
    if backend in _GLFW_VALUES and _linux() and not has_display():
        chosen = choose_offscreen_backend()
        if chosen is not None:
            backend = chosen
        elif "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ:
            raise RuntimeError(
                "render_mode='rgb_array' without a display needs an offscreen OpenGL library, "
                "and neither libEGL nor libOSMesa is installed. Install one (Debian/Ubuntu: apt "
                "install libegl1, or libosmesa6; Fedora: dnf install libglvnd-egl, or "
                "mesa-libOSMesa).")
        else:
            raise RuntimeError(
                "render_mode='rgb_array' without a display needs an offscreen OpenGL backend, but "
                "MuJoCo was imported with GLFW, which needs a display. Set MUJOCO_GL=egl (or "
                "osmesa) in the environment, or call "
                "blindgrasp_gym.rendering.choose_offscreen_backend() before anything imports "
                "mujoco.")
    if backend == "osmesa" and ctypes.util.find_library("OSMesa") is None:
        raise RuntimeError(
            "MUJOCO_GL=osmesa, but the OSMesa library is not installed. Install it (Debian/Ubuntu: "
            "apt install libosmesa6; Fedora: dnf install mesa-libOSMesa), or use MUJOCO_GL=egl "
            "(GPU or Mesa EGL).")
    if backend == "egl" and ctypes.util.find_library("EGL") is None:
        raise RuntimeError(
            "MUJOCO_GL=egl, but the EGL library (libEGL) is not installed. Install it "
            "(Debian/Ubuntu: apt install libegl1; Fedora: dnf install libglvnd-egl), or use "
            "MUJOCO_GL=osmesa (software rendering, package libosmesa6).")


class SceneView:
    """The env's frames (``"rgb_array"``: an offscreen renderer and a free camera looking at the
    grasp) or viewer window (``"human"``), opened on first use after :func:`check_render_mode`
    and reopened when the env switches models (another object shape)."""

    def __init__(self, mode: str, hand, width: int, height: int):
        self.mode, self.hand, self.width, self.height = mode, hand, width, height
        self._renderer = None
        self._camera = None
        self._viewer = None
        self._model = None

    def render(self, model, data):
        """An (height, width, 3) uint8 frame (``"rgb_array"``), or None after updating the
        viewer (``"human"``)."""
        import mujoco
        import numpy as np

        if self._model is not model:
            self.close()
        if self._renderer is None and self._viewer is None:
            check_render_mode(self.mode)
            self._model = model
            if self.mode == "rgb_array":
                self._renderer = mujoco.Renderer(model, self.height, self.width)
                cam = self._camera = mujoco.MjvCamera()
                mujoco.mjv_defaultFreeCamera(model, cam)
                cam.lookat[:] = np.asarray(self.hand.grasp_center)
                cam.distance = 6.0 * float(np.max(self.hand.palm_half_size))
                cam.azimuth, cam.elevation = 135.0, -25.0
            else:
                import importlib

                self._viewer = importlib.import_module("mujoco.viewer").launch_passive(model, data)
        if self._renderer is not None:
            self._renderer.update_scene(data, self._camera)
            return self._renderer.render()
        self._viewer.sync()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self._model = None
