"""Policies by name, with the thesis's gains for each hand as defaults."""

from __future__ import annotations

from typing import Any
from collections.abc import Callable

from .adversarial import PushAwayPolicy
from .base import Policy
from .computed_torque import ComputedTorquePolicy
from .gfo import GraspForcePolicy
from .passivity import PassivityPolicy
from .robust_pid import RobustPIDPolicy
from .robust_tracking import RobustTrackingPolicy
from .squeeze_hold import SqueezeHoldPolicy
from .trivial import HoldPolicy, RandomPolicy, ZeroPolicy

__all__ = ["AGENTS", "make_agent", "agent_names"]

# Gains of the thesis studies, per hand (lengths and masses differ by orders of magnitude).
_PID_DEFAULTS: dict[str, dict[str, Any]] = {
    "HandModel1": dict(M_hat=0.01, K1=1.0, K2=2.5, eps=0.001, k_f=10.0),       # §4.6, table 4.3
    # Table 5.1 (the sampled-data study at T_s = 3 ms). The §4.4.1 value ε = 0.0005 (K_d = 40)
    # destabilises the orientation loop of this grasp when sampled at 3 ms.
    "Allegro10x": dict(M_hat=0.02, K1=1.0, K2=2.5, eps=0.005, k_f=10.0),
    "Allegro": dict(K_p=[500, 500, 500, 0.8, 0.8, 0.8], K_i=[50, 50, 50, 0.6, 0.6, 0.6],
                    K_d=[0.008, 0.008, 0.008, 0.16, 0.16, 0.16], k_f=60.0),   # §6.5.3 hardware
}
_CENTROID_DEFAULTS = _PID_DEFAULTS
# The GFO's PID part (5.14): table 5.1 for the simulated hands (the GraspForcePolicy defaults);
# on the real-scale Allegro the §6.5.3 hardware gains (table 5.1's would ask for more than the
# 0.7 N·m torque limit from the first step, and the QP is infeasible).
_GFO_DEFAULTS: dict[str, dict[str, Any]] = {
    "Allegro": {k: v for k, v in _PID_DEFAULTS["Allegro"].items() if k != "k_f"},
}


def _robust_pid(env, **kw):
    return RobustPIDPolicy(env, **{**_PID_DEFAULTS[env.unwrapped.hand.name], **kw})


def _gfo_defaults(env) -> dict[str, Any]:
    return _GFO_DEFAULTS.get(env.unwrapped.hand.name, {})


def _conventional_centroid(env, **kw):
    return RobustPIDPolicy(env, tactile=True,
                           **{**_CENTROID_DEFAULTS[env.unwrapped.hand.name], **kw})


AGENTS: dict[str, tuple[Callable[..., Policy], str]] = {
    "zero": (ZeroPolicy, "zero torque"),
    "hold": (HoldPolicy, "the constant torque that held the grasp at reset — privileged (reads "
                         "info['hold_torque'] once); the studies' control"),
    "random": (RandomPolicy, "uniform random torques within the limits (seeded per episode)"),
    "push-away": (PushAwayPolicy, "adversarial: full torque pushing fingertips off the object or "
                                  "joints into their limits, a new attack every 0.1 s"),
    "squeeze": (SqueezeHoldPolicy, "centroid squeeze (4.21) only"),
    "robust-pid": (_robust_pid, "chapter-4 robust PID (4.16), (4.17), (4.21)"),
    "robust-tracking": (RobustTrackingPolicy,
                        "chapter-4 tracking law (4.47)-(4.50), high-gain observer, r̈ feed-forward"),
    "conventional-centroid": (_conventional_centroid,
                              "chapter-5 conventional centroid law (5.13)-(5.15), tactile Ĝ"),
    "gfo": (lambda env, **kw: GraspForcePolicy(env, **{**_gfo_defaults(env), **kw}),
            "chapter-5 grasp force optimisation (5.26), (5.27) with friction margin ε"),
    "conventional-gfo": (lambda env, **kw: GraspForcePolicy(env, **{**_gfo_defaults(env),
                                                                    "margin": 0.0, **kw}),
                         "the same QP with ε = 0 (§5.4.1)"),
    "computed-torque": (ComputedTorquePolicy,
                        "(6.112)-(6.116) with the exact model — privileged (reads info)"),
    "passivity": (PassivityPolicy, "passivity-based blind grasping [116], (6.120)-(6.126)"),
}


def agent_names() -> list[str]:
    return list(AGENTS)


def make_agent(name: str, env, **kwargs) -> Policy:
    """The policy ``name`` for ``env`` with keyword overrides of its defaults."""
    try:
        factory, _ = AGENTS[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; choose one of {agent_names()}") from None
    try:
        return factory(env, **kwargs)
    except TypeError as exc:
        raise TypeError(f"bad agent keyword arguments for {name!r}: {exc}") from None
