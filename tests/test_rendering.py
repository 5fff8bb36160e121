"""blindgrasp_gym.rendering: the backend is chosen only when asked, and unusable render modes
fail with an error that says what to do. Importing the package changes no environment variable."""

import json
import os
import subprocess
import sys
import types

import pytest

from blindgrasp_gym import rendering


@pytest.fixture
def headless_linux(monkeypatch):
    """Linux, no display, MUJOCO_GL unset, mujoco not imported (all restored afterwards)."""
    monkeypatch.setattr(sys, "platform", "linux")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    return monkeypatch


def _fake_mujoco(monkeypatch, backend: str):
    """Put a stand-in ``mujoco`` in sys.modules whose GLContext comes from ``mujoco.<backend>``."""
    ctx = type("GLContext", (), {"__module__": f"mujoco.{backend}"})
    monkeypatch.setitem(sys.modules, "mujoco", types.SimpleNamespace(GLContext=ctx))


# ------------------------------------------------------------------ choose_offscreen_backend
def test_chooses_egl_headless_linux(headless_linux):
    assert rendering.choose_offscreen_backend() == "egl"
    assert os.environ["MUJOCO_GL"] == "egl"


@pytest.mark.parametrize("var", ["DISPLAY", "WAYLAND_DISPLAY"])
def test_leaves_a_display_alone(headless_linux, var):
    headless_linux.setenv(var, ":0" if var == "DISPLAY" else "wayland-0")
    assert rendering.choose_offscreen_backend() is None
    assert "MUJOCO_GL" not in os.environ


def test_respects_the_users_choice(headless_linux):
    headless_linux.setenv("MUJOCO_GL", "osmesa")
    assert rendering.choose_offscreen_backend() is None
    assert os.environ["MUJOCO_GL"] == "osmesa"


@pytest.mark.parametrize("platform", ["darwin", "win32"])
def test_only_on_linux(headless_linux, platform):
    headless_linux.setattr(sys, "platform", platform)
    assert rendering.choose_offscreen_backend() is None
    assert "MUJOCO_GL" not in os.environ


def test_too_late_once_mujoco_is_imported(headless_linux):
    _fake_mujoco(headless_linux, "glfw")
    assert rendering.choose_offscreen_backend() is None
    assert "MUJOCO_GL" not in os.environ


# ------------------------------------------------------------------ check_render_mode
def test_none_always_passes(headless_linux):
    rendering.check_render_mode(None)
    assert "MUJOCO_GL" not in os.environ


def test_unknown_mode(headless_linux):
    with pytest.raises(ValueError, match="render_mode"):
        rendering.check_render_mode("ascii")


def test_human_without_display_raises_before_any_viewer(headless_linux):
    with pytest.raises(RuntimeError, match="no.*display|display.*none") as exc:
        rendering.check_render_mode("human")
    assert "rgb_array" in str(exc.value)


def test_human_with_display_passes(headless_linux):
    headless_linux.setenv("WAYLAND_DISPLAY", "wayland-0")
    rendering.check_render_mode("human")
    headless_linux.delenv("WAYLAND_DISPLAY")
    headless_linux.setattr(sys, "platform", "darwin")          # no DISPLAY needed on macOS
    rendering.check_render_mode("human")


def test_osmesa_missing_library(headless_linux):
    headless_linux.setenv("MUJOCO_GL", "osmesa")
    headless_linux.setattr(rendering.ctypes.util, "find_library",
                           lambda name: None if name == "OSMesa" else f"lib{name}.so")
    with pytest.raises(RuntimeError, match="libosmesa6") as exc:
        rendering.check_render_mode("rgb_array")
    assert "egl" in str(exc.value)


def test_osmesa_present_passes(headless_linux):
    headless_linux.setenv("MUJOCO_GL", "osmesa")
    headless_linux.setattr(rendering.ctypes.util, "find_library", lambda name: f"lib{name}.so")
    rendering.check_render_mode("rgb_array")


def test_osmesa_of_the_imported_mujoco_counts(headless_linux):
    """MUJOCO_GL changed after import does not matter: the imported backend is checked."""
    _fake_mujoco(headless_linux, "osmesa")
    headless_linux.setenv("MUJOCO_GL", "egl")
    headless_linux.setattr(rendering.ctypes.util, "find_library",
                           lambda name: None if name == "OSMesa" else f"lib{name}.so")
    with pytest.raises(RuntimeError, match="OSMesa"):
        rendering.check_render_mode("rgb_array")


def test_egl_missing_library(headless_linux):
    headless_linux.setenv("MUJOCO_GL", "egl")
    headless_linux.setattr(rendering.ctypes.util, "find_library",
                           lambda name: None if name == "EGL" else f"lib{name}.so")
    with pytest.raises(RuntimeError, match="libegl1"):
        rendering.check_render_mode("rgb_array")


def test_rgb_array_headless_glfw_after_import(headless_linux):
    _fake_mujoco(headless_linux, "glfw")
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        rendering.check_render_mode("rgb_array")


def test_rgb_array_headless_before_import_selects_egl(headless_linux):
    headless_linux.setattr(rendering.ctypes.util, "find_library", lambda name: f"lib{name}.so")
    rendering.check_render_mode("rgb_array")
    assert os.environ["MUJOCO_GL"] == "egl"


def test_rendering_disabled(headless_linux):
    headless_linux.setenv("MUJOCO_GL", "disable")
    with pytest.raises(RuntimeError, match="off"):
        rendering.check_render_mode("rgb_array")


# ------------------------------------------------------------------ no side effect on import
def test_import_changes_no_environment_variable():
    """In a fresh interpreter with no display and no MUJOCO_GL, ``import blindgrasp_gym`` sets
    nothing. Gymnasium is imported first because it sets PYGAME_HIDE_SUPPORT_PROMPT itself."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = ("import json, os, sys, gymnasium; before = dict(os.environ); import blindgrasp_gym; "
            "print(json.dumps({'changed': sorted(k for k in set(before) | set(os.environ) "
            "if before.get(k) != os.environ.get(k)), 'mujoco': 'mujoco' in sys.modules, "
            "'MUJOCO_GL': os.environ.get('MUJOCO_GL')}))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"changed": [], "mujoco": False, "MUJOCO_GL": None}
