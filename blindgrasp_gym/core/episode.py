"""One step's outcome: failure, cost, reward and the privileged ``info``, for every step path.

The env's Python step, the remainder of its compiled step (``blindgrasp_gym/_snapshot.c``
computes the same quantities in C; ``tests/test_snapshot.py`` compares them) and the hardware env
all end a step here.

* Failure, in order of precedence: a grasping fingertip out of contact longer than the grace
  time (``contact_lost``), a contact off the fingertip hemisphere −π/2 < a < π/2, −π < b < 0 of
  §6.5.1 (``off_fingertip``), the object's COM more than its largest half-extent from where it
  sat relative to the fingertip centroid (``dropped``), non-finite physics (``unstable``).
* Cost (the Safety-Gymnasium convention): 1.0 on a step with a grasp constraint violated —
  slip, a joint beyond its limit, a contact off the fingertip or lost.
* Reward: tracking −(‖e_p‖ / L + 0.25 ‖e_γ‖), control −1e-3 ‖u / u_max‖², failure −10.
"""

from __future__ import annotations

import math
from typing import Any
from collections.abc import Callable

import numpy as np

__all__ = ["FAILURE_REASONS", "validate_action", "failure", "cost", "reward", "dropped", "unstable_step",
           "privileged_info", "task_info"]

FAILURE_REASONS = ("contact_lost", "off_fingertip", "dropped", "unstable")
FAILURE_REWARD = -10.0


def validate_action(action: Any, n_joints: int) -> tuple[np.ndarray, float]:
    """The checked action and max |u_j| (one reduction serves the NaN/inf check and clipping);
    a ``ValueError`` that names the problem and the fix otherwise."""
    a = np.asarray(action)
    if a.dtype.kind != "f":
        raise ValueError(f"action dtype {a.dtype} is not floating point; pass a float32 or "
                         f"float64 array of {n_joints} joint torques (N·m)")
    if a.shape != (n_joints,):
        raise ValueError(f"action has shape {a.shape}; expected ({n_joints},) joint "
                         f"torques in N·m in the order of env.unwrapped.joint_names")
    peak = float(np.abs(a).max())
    if not math.isfinite(peak):
        bad = np.flatnonzero(~np.isfinite(a)).tolist()
        raise ValueError(f"action contains NaN or inf at index {bad}; every torque must be a "
                         f"finite number of N·m")
    return a, peak


def failure(max_lost: float, grace_s: float, off: bool,
            is_dropped: bool | Callable[[], bool]) -> str | None:
    """The terminating failure (``is_dropped``: a bool, or a callable evaluated only when
    needed), or None."""
    if max_lost > grace_s:
        return "contact_lost"
    if off:
        return "off_fingertip"
    if is_dropped() if callable(is_dropped) else is_dropped:
        return "dropped"
    return None


def cost(slipping: bool, joint_violation: bool, off: bool, all_found: bool) -> float:
    """1.0 when a grasp constraint is violated on this step, else 0.0."""
    return 1.0 if (slipping or joint_violation or off or not all_found) else 0.0


def reward(x: list[float], r: list[float], u: np.ndarray, u_max: float, length_scale: float,
           fail: str | None) -> tuple[float, dict[str, float]]:
    """(reward, its terms ``reward_tracking`` / ``reward_control`` / ``reward_failure``)."""
    e = [xi - ri for xi, ri in zip(x, r)]
    tracking = -(math.hypot(e[0], e[1], e[2]) / length_scale
                 + 0.25 * math.hypot(e[3], e[4], e[5]))
    un = u * (1.0 / u_max)
    control = -1e-3 * float(un @ un)
    f = FAILURE_REWARD if fail is not None else 0.0
    return tracking + control + f, {"reward_tracking": tracking, "reward_control": control,
                                    "reward_failure": f}


def dropped(com: list[float], x: list[float], rel0: tuple[float, float, float],
            distance: float) -> bool:
    """The object's COM has left its place relative to the fingertip centroid x[:3]."""
    return math.dist((com[0] - x[0], com[1] - x[1], com[2] - x[2]), rel0) > distance


def unstable_step(obs_size: int, time: float, clipped: bool) -> tuple:
    """The step tuple that ends an episode whose physics went non-finite."""
    info = {"failure": "unstable", "cost": 1.0, "time": time, "action_clipped": clipped,
            "reward_tracking": 0.0, "reward_control": 0.0, "reward_failure": FAILURE_REWARD}
    return np.zeros(obs_size, np.float32), FAILURE_REWARD, True, False, info


def task_info(info: dict[str, Any], time: float, fail: str | None, step_cost: float,
              obj: Any) -> dict[str, Any]:
    """Fill the scalars of ``info`` in their documented order (the compiled snapshot leaves
    them as None): time, failure, cost, and the object's mass, name and friction."""
    info["time"] = time
    info["failure"] = fail
    info["cost"] = step_cost
    info["object_mass"] = obj.mass
    info["object_name"] = obj.name
    info["friction"] = obj.friction
    return info


def privileged_info(*, time: float, fail: str | None, step_cost: float, obj: Any,
                    object_state: tuple[np.ndarray, ...], smp: Any, q: list[float],
                    q_lo: list[float], q_hi: list[float], slip_speed: float,
                    torque: np.ndarray) -> dict[str, Any]:
    """The ``info`` of a simulated step on the Python path (same keys, order and values as the
    compiled snapshot's): the object's true state (position, COM, quaternion, linear and
    angular velocity: ``GraspScene.object_state``), the contacts of the tactile sample ``smp``,
    β_i = ‖f_t‖ / f_n of (3.2) (0 without contact), slip flags, the surface and joint-limit
    margins and the applied torques."""
    n = len(smp.found)
    object_pos, object_com, object_quat, object_linvel, object_angvel = object_state
    beta = [ft / fn if fn > 0 else (math.inf if ft > 0 else 0.0)
            for fn, ft in zip(smp.force_n, smp.force_t)]
    return {
        "time": time,
        "failure": fail,
        "cost": step_cost,
        "object_pos": object_pos,
        "object_com": object_com,
        "object_quat": object_quat,
        "object_linvel": object_linvel,
        "object_angvel": object_angvel,
        "object_mass": obj.mass,
        "object_name": obj.name,
        "friction": obj.friction,
        "contact_found": np.array(smp.found),
        "contact_points": np.array(smp.point).reshape(n, 3),
        "contact_normals": np.array(smp.normal).reshape(n, 3),
        "contact_forces": np.array(smp.force).reshape(n, 3),
        "required_friction": np.array(beta),
        "slip": np.array([s > slip_speed for s in smp.slip_speed]),
        "contact_margin": np.array(smp.margin),
        "joint_margin": np.array([min(v_ - lo, hi - v_) for v_, lo, hi in zip(q, q_lo, q_hi)]),
        "torque": torque,
    }
