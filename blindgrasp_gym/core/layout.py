"""The observation layout, R0 and the observation vector: pure functions of the hand.

Shared by the simulated env, its compiled snapshot (which writes the same layout), the
hardware env and the safety filter. Nothing here reads a simulator.

Layout (``BlindGraspEnv``'s manual has the table): q (m), q̇ (m), per grasping finger the
tactile channels of :data:`~blindgrasp_gym.sensing.tactile.TACTILE_FIELDS` (unless
``tactile=False``), then x, r and e = x − r (6 each) of (4.10)–(4.12).
"""

from __future__ import annotations

import numpy as np

from ..grasp.task_frame import virtual_frame_rotation
from ..models.hands import HandSpec
from ..models.objects import ObjectSpec, object_spec
from ..sensing.tactile import TACTILE_FIELDS, TACTILE_WIDTH
from .grasp_init import ray_surface_point

__all__ = ["observation_layout", "nominal_frame_rotation", "grasp_targets", "object_rotation",
           "rotation_between", "observation"]


def observation_layout(hand: HandSpec, tactile: bool) -> tuple[dict[str, slice], int]:
    """({name: slice}, size) of the observation of ``hand``."""
    layout: dict[str, slice] = {}
    i = 0

    def add(name: str, size: int) -> None:
        nonlocal i
        layout[name] = slice(i, i + size)
        i += size

    m = hand.n_joints
    add("q", m)
    add("qdot", m)
    if tactile:
        for f in hand.grasping_fingers:
            for field, w in TACTILE_FIELDS:
                add(f"{f.name}/{field}", w)
    add("x", 6)
    add("r", 6)
    add("e", 6)
    return layout, i


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector a onto unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        p = np.eye(3)[np.argmin(np.abs(a))]
        k = np.cross(a, p)
        k /= np.linalg.norm(k)
        return 2 * np.outer(k, k) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def object_rotation(hand: HandSpec, obj: ObjectSpec) -> np.ndarray:
    """The object's nominal orientation in the hand: a long box along the hand's long axis, a
    cylinder along its cylinder axis."""
    if obj.shape == "box" and max(obj.size) > min(obj.size) * 1.01:
        k = int(np.argmax(obj.size))
        return rotation_between(np.eye(3)[k], np.asarray(hand.long_axis, float))
    if obj.shape == "cylinder":
        return rotation_between(np.array([0.0, 0, 1]), np.asarray(hand.cylinder_axis, float))
    return np.eye(3)


def grasp_targets(hand: HandSpec, obj: ObjectSpec, center: np.ndarray, R_obj: np.ndarray,
                  dirs: np.ndarray, squeeze: float) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip-centre targets p_c + (r − δ) n and the outward normals n where the rays from
    the object centre along ``dirs`` leave the object (δ = ``squeeze``, m)."""
    tips, normals = [], []
    for f, d in zip(hand.grasping_fingers, dirs):
        p, n = ray_surface_point(obj.shape, obj.size, R_obj.T @ d)
        p, n = center + R_obj @ p, R_obj @ n
        tips.append(p + (f.tip_radius - squeeze) * n)
        normals.append(n)
    return np.array(tips), np.array(normals)


def nominal_frame_rotation(hand: HandSpec) -> np.ndarray:
    """R0 of (4.12): the virtual-frame rotation (4.11) of the hand's nominal grasp of its
    default object."""
    obj = object_spec(hand.default_object)
    tips, _ = grasp_targets(hand, obj, np.asarray(hand.grasp_center), object_rotation(hand, obj),
                            np.asarray(hand.approach, float), 0.0)
    return virtual_frame_rotation(*tips[list(hand.frame_order)])


def observation(qpos_qvel: list[float], rows: list[float] | None, x: list[float],
                r: list[float]) -> np.ndarray:
    """The float32 observation from plain floats: q and q̇ (2m), the tactile rows
    (``TACTILE_WIDTH`` per finger, slip already a 0/1 flag; None without touch), x and r; e = x − r."""
    parts = list(qpos_qvel)
    if rows is not None:
        if len(rows) % TACTILE_WIDTH:
            raise ValueError(f"tactile rows of {len(rows)} values: expected a multiple of "
                             f"{TACTILE_WIDTH}")
        parts += rows
    parts += x
    parts += r
    parts += [xi - ri for xi, ri in zip(x, r)]
    return np.array(parts, dtype=np.float32)
