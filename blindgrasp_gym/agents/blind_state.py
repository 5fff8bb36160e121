"""What a blind controller knows each step, from joint sensing and the nominal hand model alone.

q, q̇ from the observation; fingertip centres p_t,i and Jacobians Ĵ_t,i (4.18) from the nominal
model; the task-frame state x = (p_a, γ_a) (4.10)–(4.12) and its rate ẋ (4.13)–(4.14) from them.
Shared by the chapter-4/5 controllers so each computes it the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grasp.task_frame import task_state_and_rate_floats
from ..models.nominal import NominalHand

__all__ = ["BlindState", "blind_state", "blind_state_from_terms", "task_error"]


@dataclass
class BlindState:
    q: np.ndarray      # (m,) rad
    qd: np.ndarray     # (m,) rad/s
    p_t: np.ndarray    # (n, 3) fingertip centres, m
    J: np.ndarray      # (n, 3, m) fingertip-centre Jacobians
    x: np.ndarray      # (6,) task-frame state (m, rad)
    dx: np.ndarray     # (6,) its rate (m/s, rad/s)


def blind_state(nominal: NominalHand, obs: np.ndarray, layout: dict, order: list[int],
                R0: np.ndarray) -> BlindState:
    """Evaluate the nominal model at the observed joint state."""
    q = obs[layout["q"]]
    nominal.update(q)
    return blind_state_from_terms(obs, layout, order, R0, nominal.tip_positions(),
                                  nominal.tip_jacobians())


def blind_state_from_terms(obs: np.ndarray, layout: dict, order: list[int],
                           R0: np.ndarray | None, p_t: np.ndarray, J: np.ndarray) -> BlindState:
    """:func:`blind_state` from the nominal's fingertip centres ``p_t`` (n, 3) and Jacobians
    ``J`` (n, 3, m) at the observed q, computed by the caller (the safety filter's own nominal
    terms of the step)."""
    q, qd = obs[layout["q"]], obs[layout["qdot"]]
    pl, vl = p_t.tolist(), (J @ qd).tolist()
    R0l = None if R0 is None else R0.tolist()
    x, dx = task_state_and_rate_floats([pl[k] for k in order], [vl[k] for k in order], R0l)
    return BlindState(q, qd, p_t, J, np.array(x), np.array(dx))


def task_error(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """e = x − r with the orientation part wrapped to (−π, π]."""
    e = x - r
    e[3:] = (e[3:] + np.pi) % (2 * np.pi) - np.pi
    return e
