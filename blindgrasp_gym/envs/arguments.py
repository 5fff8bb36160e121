"""The simulated env's keyword parameters, checked: types, values and what they imply.

``BlindGraspEnv`` declares the parameters (so that Python rejects an unknown one with its
standard ``TypeError``); :func:`parse_arguments` checks their types and values, with messages that
name the parameter and what it accepts, and derives the physics options, the frame skip, the
slip threshold and the base object.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.grasp_reset import object_with
from ..models.hands import HandSpec, hand_spec
from ..models.objects import OBJECT_PRESETS, ObjectSpec, object_spec
from ..models.scene import CONTACT_MODES, SceneOptions
from .tasks import TASKS, Task, reference_task

__all__ = ["EnvArguments", "parse_arguments"]

_KWARGS: dict[str, tuple[tuple[type, ...], str]] = {
    "hand": ((str,), "HandModel1 | Allegro10x | Allegro"),
    "task": ((str,), " | ".join(TASKS)),
    "object": ((str, dict, ObjectSpec, type(None)),
               "a preset name (" + ", ".join(sorted(OBJECT_PRESETS)) + "), a dict or ObjectSpec"),
    "object_mass": ((int, float, type(None)), "kg > 0"),
    "friction": ((int, float, type(None)), "μ > 0"),
    "delta_r": ((list, tuple, np.ndarray, type(None)), "6 numbers (m, m, m, rad, rad, rad)"),
    "tactile": ((bool,), "True | False"),
    "tactile_noise": ((int, float, dict), "std ≥ 0 or {location, normal, force, force_quantum}"),
    "control_dt": ((int, float), "s, a multiple of physics_dt"),
    "physics_dt": ((int, float), "s"),
    "hand_gravity": ((bool,), "True | False"),
    "joint_damping": ((int, float), "β ≥ 0 (N·m·s/rad)"),
    "joint_friction": ((int, float), "≥ 0 (N·m)"),
    "joint_armature": ((int, float, type(None)), "≥ 0 (kg·m²) or None (the hand's value)"),
    "randomize": ((bool,), "True | False"),
    "horizon_s": ((int, float), "s > 0"),
    "contact_grace_s": ((int, float), "s ≥ 0"),
    "slip_speed": ((int, float, type(None)), "m/s > 0"),
    "task_kwargs": ((dict, type(None)), "dict passed to the task"),
    "render_mode": ((str, type(None)), "None | 'rgb_array' | 'human'"),
    "contact": ((str,), "'physical' | 'ideal'"),
    "width": ((int,), "pixels"),
    "height": ((int,), "pixels"),
}


def _check_kwargs(kwargs: dict[str, Any]) -> None:
    """The value types of the env's keyword parameters (unknown names are Python's own
    ``TypeError``, raised by the signature)."""
    for k, v in kwargs.items():
        types, accepted = _KWARGS[k]
        if isinstance(v, bool) and bool not in types:
            raise TypeError(f"{k}={v!r}: expected {accepted}")
        if not isinstance(v, types):
            raise TypeError(f"{k}={v!r} has type {type(v).__name__}; expected {accepted}")


@dataclass
class EnvArguments:
    """The checked parameters of one env."""

    hand: HandSpec
    task: Task
    control_dt: float
    frame_skip: int
    horizon_s: float
    contact_grace_s: float
    slip_speed: float
    tactile: bool
    randomize: bool
    noise: Any
    options: SceneOptions
    object_base: ObjectSpec
    render_mode: str | None
    width: int
    height: int


def parse_arguments(kwargs: dict[str, Any]) -> EnvArguments:
    """Check every parameter (``TypeError`` / ``ValueError`` naming it) and derive the rest."""
    from ..sensing.tactile_noise import parse_noise

    _check_kwargs(kwargs)
    hand = hand_spec(kwargs["hand"])
    task_name = kwargs["task"]
    if task_name not in TASKS:
        raise ValueError(f"unknown task {task_name!r}; choose one of {sorted(TASKS)}")
    control_dt = float(kwargs["control_dt"])
    physics_dt = float(kwargs["physics_dt"])
    if not (physics_dt > 0 and control_dt > 0):
        raise ValueError("control_dt and physics_dt must be positive seconds")
    skip = control_dt / physics_dt
    if abs(skip - round(skip)) > 1e-6 or round(skip) < 1:
        raise ValueError(f"control_dt={control_dt} must be a whole multiple of "
                         f"physics_dt={physics_dt} (e.g. 0.003 with 0.0005)")
    horizon_s = float(kwargs["horizon_s"])
    if not horizon_s > 0:
        raise ValueError(f"horizon_s must be > 0 s, got {horizon_s}")
    grace = float(kwargs["contact_grace_s"])
    if grace < 0:
        raise ValueError("contact_grace_s must be ≥ 0 s")
    L = hand.length_scale
    noise = parse_noise(kwargs["tactile_noise"])
    for k in ("joint_damping", "joint_friction", "joint_armature"):
        if float(kwargs.get(k) or 0.0) < 0:
            raise ValueError(f"{k} must be ≥ 0, got {kwargs[k]}")
    armature = kwargs["joint_armature"]
    if kwargs["contact"] not in CONTACT_MODES:
        raise ValueError(f"contact={kwargs['contact']!r}; use 'physical' (Coulomb friction, "
                         "the default) or 'ideal' (Assumption 4.3: rolling without slip or "
                         "separation)")
    options = SceneOptions(timestep=physics_dt, hand_gravity=bool(kwargs["hand_gravity"]),
                           joint_damping=float(kwargs["joint_damping"]),
                           joint_friction=float(kwargs["joint_friction"]),
                           joint_armature=None if armature is None else float(armature),
                           contact=kwargs["contact"])
    obj = kwargs["object"]
    base: ObjectSpec = object_spec(obj if obj is not None else hand.default_object)
    base = object_with(base, kwargs["object_mass"], kwargs["friction"])
    task = reference_task(task_name, L, kwargs["delta_r"], kwargs["task_kwargs"])
    render_mode = kwargs["render_mode"]
    if render_mode not in (None, "rgb_array", "human"):
        raise ValueError(f"render_mode={render_mode!r}; use None, 'rgb_array' or 'human'")
    return EnvArguments(hand=hand, task=task, control_dt=control_dt, frame_skip=int(round(skip)),
                        horizon_s=horizon_s, contact_grace_s=grace,
                        slip_speed=float(kwargs["slip_speed"] or 0.005 * L),
                        tactile=bool(kwargs["tactile"]), randomize=bool(kwargs["randomize"]),
                        noise=noise, options=options, object_base=base, render_mode=render_mode,
                        width=int(kwargs["width"]), height=int(kwargs["height"]))
