"""Manipulation tasks: the reference r(t) for the task-frame state x and any external wrench.

Each task is a small object with ``reference(t) -> (r, ṙ, r̈)`` (6-vectors in the units of
x = (p_a, γ_a): m and rad) and ``wrench(t) -> w_e`` (N, N·m, applied at the object's centre of
mass in 𝒫). ``reset(x0, rng)`` fixes the initial state x(0) and draws any random targets.
Lengths in the thesis studies are for the 1×-scale hands; ``length_scale`` (0.1 for the real
Allegro) scales them. Every task's reference counts as *reached* (``evaluate``'s column,
:func:`blindgrasp_gym.evaluation.reach_tolerance`) when, at the end, ‖e_p‖ ≤ 0.08 L and
‖e_γ‖ ≤ 0.06 rad: §4.4.2's ±0.008 m and ±0.06 rad on the real-scale Allegro (L = 0.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["reference_task", "make_task", "Task", "SetPoint", "Trajectory", "Disturbance", "TwistAndPull", "Reorient", "TASKS",
           "make_task"]


@dataclass
class Task:
    length_scale: float = 1.0
    x0: np.ndarray = field(default_factory=lambda: np.zeros(6))

    name = "task"

    def reset(self, x0: np.ndarray, rng: np.random.Generator) -> None:
        self.x0 = np.array(x0, dtype=float)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.x0.copy(), np.zeros(6), np.zeros(6)

    def reference_point(self, t: float) -> np.ndarray:
        """r(t) alone, for the env's step (m, rad). May return an internal array: read it, do
        not modify it."""
        return self.reference(t)[0]

    def wrench(self, t: float) -> np.ndarray | None:
        return None

    def _scale(self) -> np.ndarray:
        s = self.length_scale
        return np.array([s, s, s, 1.0, 1.0, 1.0])


def _as6(v: ArrayLike, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 6 finite numbers (m, m, m, rad, rad, rad), got {v!r}")
    return a


@dataclass
class SetPoint(Task):
    """§4.4.1: r = x(0) + Δr, constant. Default Δr = (0, 0, 0.02 L, 0, 0, 0.1): lift by 2 cm and
    turn by 0.1 rad (L = 0.1 for the real Allegro); a given ``delta_r`` is used as is."""

    delta_r: np.ndarray | None = None
    name = "setpoint"

    def __post_init__(self) -> None:
        if self.delta_r is None:
            self.delta_r = np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.1]) * self._scale()
        self.delta_r = _as6(self.delta_r, "delta_r")

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.x0 + self.delta_r, np.zeros(6), np.zeros(6)

    def reference_point(self, t: float) -> np.ndarray:
        return self.x0 + self.delta_r


@dataclass
class Trajectory(Task):
    """§4.6 rose curve: r = x(0) + (0, A cos 2t cos t, A cos 2t sin t, 0, 0, 0), A = 0.08 m."""

    amplitude: float = 0.08
    name = "trajectory"

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        A = self.amplitude * self.length_scale
        c2, s2, c1, s1 = np.cos(2 * t), np.sin(2 * t), np.cos(t), np.sin(t)
        # y = A c2 c1, z = A c2 s1 and their first and second time derivatives.
        y, z = A * c2 * c1, A * c2 * s1
        dy = A * (-2 * s2 * c1 - c2 * s1)
        dz = A * (-2 * s2 * s1 + c2 * c1)
        ddy = A * (-4 * c2 * c1 + 4 * s2 * s1 - c2 * c1)
        ddz = A * (-4 * c2 * s1 - 4 * s2 * c1 - c2 * s1)
        r = self.x0 + np.array([0.0, y, z, 0, 0, 0])
        return r, np.array([0.0, dy, dz, 0, 0, 0]), np.array([0.0, ddy, ddz, 0, 0, 0])


@dataclass
class Disturbance(Task):
    """§5.4.1: hold r = x(0) while a step wrench w_e acts on the object from ``step_time``."""

    wrench_step: np.ndarray | None = None
    step_time: float = 0.0
    name = "disturbance"

    def __post_init__(self) -> None:
        if self.wrench_step is None:
            self.wrench_step = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
        self.wrench_step = _as6(self.wrench_step, "wrench")

    def wrench(self, t: float) -> np.ndarray | None:
        return self.wrench_step if t >= self.step_time else None

    def reference_point(self, t: float) -> np.ndarray:
        return self.x0


@dataclass
class TwistAndPull(Task):
    """§6.5.1: Δr(t) = (0, 0, 0.0125 t cos 2t + 0.1, 0, 0, 0.3 cos 2t) (lengths scaled)."""

    name = "twist_and_pull"

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.length_scale
        c, sn = np.cos(2 * t), np.sin(2 * t)
        r = self.x0 + np.array([0, 0, s * (0.0125 * t * c + 0.1), 0, 0, 0.3 * c])
        dr = np.array([0, 0, s * 0.0125 * (c - 2 * t * sn), 0, 0, -0.6 * sn])
        ddr = np.array([0, 0, s * 0.0125 * (-4 * sn - 4 * t * c), 0, 0, -1.2 * c])
        return r, dr, ddr


@dataclass
class Reorient(Task):
    """Random reorientation: a new orientation target Δγ ~ U(±max_angle) per axis each episode,
    and a position offset ~ U(±max_offset) (m, scaled)."""

    max_angle: float = 0.3
    max_offset: float = 0.03
    target: np.ndarray = field(default_factory=lambda: np.zeros(6))
    name = "reorient"

    def reset(self, x0: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(x0, rng)
        d = np.concatenate([rng.uniform(-1, 1, 3) * self.max_offset * self.length_scale,
                            rng.uniform(-1, 1, 3) * self.max_angle])
        self.target = self.x0 + d

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.target.copy(), np.zeros(6), np.zeros(6)

    def reference_point(self, t: float) -> np.ndarray:
        return self.target


TASKS = {
    "setpoint": SetPoint,
    "trajectory": Trajectory,
    "disturbance": Disturbance,
    "twist_and_pull": TwistAndPull,
    "reorient": Reorient,
}


def reference_task(name: str, length_scale: float, delta_r: ArrayLike | None = None,
                   task_kwargs: dict | None = None) -> Task:
    """The env's task from its ``task``, ``delta_r`` (set point only) and ``task_kwargs``
    (``wrench`` is the disturbance task's ``wrench_step``); a bad keyword names the task."""
    kw = dict(task_kwargs or {})
    if "wrench" in kw:
        kw["wrench_step"] = kw.pop("wrench")
    if delta_r is not None:
        if name != "setpoint":
            raise ValueError(f"delta_r applies to task='setpoint' only, not {name!r}")
        kw["delta_r"] = delta_r
    try:
        return make_task(name, length_scale, **kw)
    except TypeError as exc:
        raise TypeError(f"bad task_kwargs for task {name!r}: {exc}") from None


def make_task(name: str, length_scale: float, **kwargs: Any) -> Task:
    try:
        cls = TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; choose one of {sorted(TASKS)}") from None
    return cls(length_scale=length_scale, **kwargs)
