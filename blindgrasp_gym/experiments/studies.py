"""The thesis studies as runnable experiments with their claims checked (docs/design.md, 'Studies').

Each study is a list of runs (environment id + keyword arguments, agent + keyword arguments) and
a function that turns the runs' traces into the thesis's claims, each with ``holds`` and the
evidence. Numbers differ from the thesis (MuJoCo soft contacts at 0.5 ms and sampled control at
3 ms instead of ode45 with an ideal rolling contact; grasp layouts the thesis does not give);
``docs/reproductions.md`` explains where and why.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any
from pathlib import Path
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import blindgrasp_gym  # noqa: F401  (registers the ids)

from ..agents import make_agent
from ..evaluation import EpisodeResult, run_episode, summarise
from ..wrappers import GraspSafetyFilter, cubic, linear
from ..wrappers.safety_filter import HAND_FILTER_DEFAULTS

__all__ = ["Run", "Study", "STUDIES", "run_study"]


@dataclass
class Run:
    label: str
    env_id: str
    env_kwargs: dict
    agent: str
    agent_kwargs: dict = field(default_factory=dict)
    filter: dict | None = None      # safety-filter settings; None: no filter
    episodes: int = 1               # > 1: seeds 0..episodes−1, results as a list
    #: env settings of the thesis's other stated assumptions, used with the ideal contact
    #: (the study's ``ideal_env``, stamped on each of its runs)
    ideal_env: dict = field(default_factory=dict)
    #: agent settings of the ideal mode only, over ``agent_kwargs`` (the thesis's own gains
    #: where the physical mode's 3 ms sampling cannot run them)
    ideal_agent_kwargs: dict = field(default_factory=dict)
    #: the grasp-constraint violations that end this run in the ideal mode besides the env's
    #: own endings (:data:`IDEAL_STOPS`; the study's ``ideal_stop``, stamped on each run)
    ideal_stop: tuple[str, ...] = ()


@dataclass
class Study:
    name: str
    section: str
    description: str
    runs: list[Run]
    claims: Callable[[dict[str, EpisodeResult]], list[dict]]
    #: the contact of the thesis's stated assumptions for these results: "ideal" (Assumption
    #: 4.3, chapter 4; the rolling grasp relation (6.5) of the §6.5.1–6.5.2 simulations) or
    #: "physical"; an "ideal" study reports the physical mode beside it
    contact: str = "physical"
    #: what else those assumptions need, as env settings, in the ideal mode only: chapter 4
    #: neglects sampling (§4.7; Remark 4.15), so its studies control at the physics step,
    #: ``control_dt = 0.0005`` s, a zero-order hold 6× shorter than the physical mode's 3 ms
    ideal_env: dict = field(default_factory=dict)
    #: the thesis's stop rule in the ideal mode: which grasp-constraint violations end a run
    #: there besides the env's own endings (a contact off the fingertip workspace, §6.5.1),
    #: names from :data:`IDEAL_STOPS`; () runs on through every other violation, as §5.4.1
    #: ("the simulations are not stopped if slip occurs") and §6.5.2 (on through joint-limit
    #: violations) do
    ideal_stop: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        bad = [k for k in self.ideal_stop if k not in IDEAL_STOPS]
        if bad or isinstance(self.ideal_stop, str):
            raise ValueError(f"study {self.name!r}: ideal_stop={self.ideal_stop!r}; give a tuple "
                             f"of {tuple(IDEAL_STOPS)}")
        for run in self.runs:
            run.ideal_env = {**self.ideal_env, **run.ideal_env}
            run.ideal_stop = tuple(dict.fromkeys((*self.ideal_stop, *run.ideal_stop)))


#: The violations a study's ``ideal_stop`` can make end an ideal-mode run (the env's info of
#: ``contact="ideal"``, :mod:`blindgrasp_gym.sensing.hold_force`), each with the failure it is
#: reported as:
#:
#: * ``"separation"`` → ``contact_lost``: a fingertip held on by the ideal contact's adhesion
#:   alone (f_n ≤ 0 of the holding force, ``info["ideal_separating"]``) for longer than the
#:   env's ``contact_grace_s`` — the physical contact's ``contact_lost`` rule, where that
#:   fingertip would have let go;
#: * ``"slip"`` → ``slip``: a contact needs more friction than μ, β_req,i > μ (3.2);
#: * ``"joint_limit"`` → ``joint_limit``: a joint beyond its limit by more than MuJoCo's soft
#:   1e-3 rad (the env's cost rule).
IDEAL_STOPS = {"separation": "contact_lost", "slip": "slip", "joint_limit": "joint_limit"}


class _IdealMode(gym.Wrapper):
    """An ideal-contact run as the studies run it: it records each step's required friction
    β_req,i of the holding force (``info["ideal_required_friction"]``, inf where a contact
    would separate) for the claims (:attr:`beta`, the trace's ``beta_req``), and ends the
    episode on the violations named in ``stop`` (:data:`IDEAL_STOPS`), with ``info["failure"]``
    the failure it is reported as and ``info["ideal_stop"]`` the rule."""

    def __init__(self, env: gym.Env, stop: tuple[str, ...] = ()):
        super().__init__(env)
        self.stop = stop
        self.beta: list[np.ndarray] = []
        self._separated = np.zeros(0)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.beta = []
        self._separated = np.zeros(len(self.env.unwrapped.fingers))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "ideal_required_friction" not in info:      # an unstable step's info
            return obs, reward, terminated, truncated, info
        beta = np.asarray(info["ideal_required_friction"], dtype=float)
        self.beta.append(beta.copy())
        base = self.env.unwrapped
        sep = np.asarray(info["ideal_separating"], dtype=bool)
        self._separated = np.where(sep, self._separated + base.control_dt, 0.0)
        if terminated or not self.stop:
            return obs, reward, terminated, truncated, info
        hit = None
        if "separation" in self.stop and self._separated.max() > base.contact_grace_s:
            hit = "separation"
        elif "slip" in self.stop and (beta > float(info["friction"])).any():
            hit = "slip"
        elif "joint_limit" in self.stop and float(np.min(info["joint_margin"])) < -1e-3:
            hit = "joint_limit"
        if hit is not None:
            info = {**info, "failure": IDEAL_STOPS[hit], "ideal_stop": hit}
            terminated, truncated = True, False
        return obs, reward, terminated, truncated, info


def _late_rms(r: EpisodeResult, frac: float = 0.5) -> float:
    """RMS ‖e_p‖ over the last ``frac`` of the run (m)."""
    e = r.trace["e_p"]
    k = int(len(e) * (1 - frac))
    return float(np.sqrt(np.mean(np.square(e[k:]))))


def _progress(r: EpisodeResult, part: str = "p") -> float:
    """How far the run got towards r: 1 − min_t ‖e‖ / ‖e(0)‖ of the position (``"p"``) or
    orientation (``"g"``) error; 0 for a run that never moved towards it, 1 for one that
    reached it. A grasp that is kept without progress is not a manipulation."""
    e0 = r.trace["e0"]
    ref = float(np.linalg.norm(e0[:3] if part == "p" else e0[3:]))
    e = r.trace["e_p" if part == "p" else "e_gamma"]
    if ref <= 0 or len(e) == 0:
        return 0.0
    return float(max(0.0, 1.0 - np.min(e) / ref))


def _steady(r: EpisodeResult, part: str = "p", window_s: float = 2.0, tol: float = 0.01) -> bool:
    """The error has converged to a steady state: it changes by less than ``tol`` (m or rad)
    over the last ``window_s`` of a run that held the grasp."""
    e = r.trace["e_p" if part == "p" else "e_gamma"]
    t = r.trace["t"]
    if not r.success or len(t) == 0:
        return False
    late = e[t >= t[-1] - window_s]
    return bool(np.ptp(late) < tol)


def _signed_overshoot(r: EpisodeResult, k: int) -> float:
    """Overshoot of error component k past zero, against the sign of e_k(0) (m or rad)."""
    e0 = float(r.trace["e0"][k])
    e = r.trace["e"][:, k]
    if e0 == 0 or len(e) == 0:
        return 0.0
    return float(max(0.0, np.max(-np.sign(e0) * e)))


def _settling_to_reference(r: EpisodeResult, k: int, frac: float = 0.05) -> float | None:
    """First time after which |e_k| stays within ``frac`` × |e_k(0)| of zero (the reference,
    not the run's final value); None when it never does or the grasp is lost."""
    e0 = abs(float(r.trace["e0"][k]))
    e, t = np.abs(r.trace["e"][:, k]), r.trace["t"]
    if not r.success or e0 == 0 or len(e) == 0 or e[-1] > frac * e0:
        return None
    out = np.flatnonzero(e > frac * e0)
    return float(t[out[-1] + 1]) if out.size else float(t[0])


def _claim(text: str, holds: bool, evidence: str, about: tuple[str, ...] = (),
           any_of: bool = False) -> dict:
    """A claim with its verdict and evidence. ``about`` names what the claim credits: a run's
    label (its controller) or ``"LABEL:filter"`` (that run's safety filter). The study then
    reruns the claim with a control in its place — the ``zero`` agent and the constant reset
    hold torque (``hold``) for a controller, the same run without the filter for a filter — and
    records ``control_holds``: a claim a control also satisfies is no evidence.

    A claim over all of its runs is rerun with the control in each run's place in turn (one
    run that the control spoils is enough to fail it). A claim that *one of* its runs does
    something (``any_of``) is rerun with the control in every run's place at once: with one
    replaced at a time the others would still satisfy it, whatever the control did."""
    out = {"claim": text, "holds": bool(holds), "evidence": evidence, "about": list(about)}
    if any_of:
        out["any_of"] = True
    return out


def _desc(r: EpisodeResult) -> str:
    return ("held" if r.success else f"failed ({r.failure} at {r.failure_time:.2f} s)")


# -------------------------------------------------------------------------------- §4.4.1
# Table 4.1: p_o = (−0.263, 0.041, 0.973) m and p_a = (0.224, 0.107, 1.01) m, so the grasp
# centroid sits p_a − p_o = (0.487, 0.066, 0.037) m from the box's centre of mass, mostly along
# its long axis. The table's frame is not given: it is taken to have its x axis along the box's
# long side and y, z along the two short sides (the object frame here). The grasp is built
# around the box's geometric centre with the COM offset by p_o − p_a in that frame — the same
# mass, COM relative to the grasp and inertia about the COM as the thesis's box.
_TABLE_4_1_COM = (-0.487, -0.066, -0.037)


def _box_with_offset_com(name: str) -> dict:
    from dataclasses import asdict, replace

    from ..models.objects import object_spec

    spec = replace(object_spec(name), com_offset=_TABLE_4_1_COM)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(spec).items()}


_SETPOINT_ENV = dict(object=_box_with_offset_com("box_200x034x034"),
                     delta_r=[0, -0.1, -0.2, 0, 0, 0], joint_damping=0.1, horizon_s=15.0)
_MASSES = (0.1, 0.5, 1.0)


def _ch4_setpoint_claims(res):
    pid = [res[f"robust-pid m={m}"] for m in _MASSES]
    con = [res[f"passivity m={m}"] for m in _MASSES]
    c2 = con[2]
    return [
        _claim("The proposed PID converges to the reference for every object mass with the "
               "same gains (final ‖e_p‖ < 0.01 m, steady)",
               all(r.success and r.final_pos_error < 0.01 and _steady(r) for r in pid),
               "; ".join(f"m={m}: {_desc(r)}, final ‖e_p‖ {r.final_pos_error:.4f} m"
                         for m, r in zip(_MASSES, pid)),
               about=tuple(f"robust-pid m={m}" for m in _MASSES)),
        _claim("The conventional law reaches a steady state offset from the reference, larger "
               "for 0.5 kg than for 0.1 kg (Fig 4.3–4.4)",
               all(r.success and _steady(r) and _progress(r) > 0.5 for r in con[:2])
               and con[1].final_pos_error > con[0].final_pos_error > 0.005,
               "; ".join(f"m={m}: {_desc(r)}, final ‖e_p‖ {r.final_pos_error:.4f} m, progress "
                         f"{_progress(r):.2f}" for m, r in zip(_MASSES[:2], con)),
               about=("passivity m=0.1", "passivity m=0.5")),
        _claim("The conventional law drops the 1.0 kg object: after moving it, a contact leaves "
               "the fingertip surface at about the thesis's 11.03 s (within ±50 %)",
               (not c2.success) and c2.failure == "off_fingertip"
               and 0.5 * 11.03 <= c2.failure_time <= 1.5 * 11.03 and _progress(c2) > 0.2,
               f"m=1.0: {_desc(c2)}, progress {_progress(c2):.2f}", about=("passivity m=1.0",)),
    ]


# -------------------------------------------------------------------------------- §4.4.2
# The real-scale Allegro with hand gravity, the §4.4.2 gains (printed after Table 4.2), gravity
# compensation τ̂_g(q), the Table 4.2 dither (f = 150 Hz; index, middle, thumb; the ring finger
# is not used), the nominal object weight m̂_o = 0.10 kg of (4.46), and the integrator and
# dither off inside the reference tolerance. Static joint friction: the env's joint_friction,
# the same setting as ch6-hardware (the env default, none; see the friction grid).
_DITHER_A = [0.0990, 0.0873, 0.0936, 0.0828, 0.0981, 0.0639, 0.0747, 0.0648,
             0.0, 0.0, 0.0, 0.0, 0.1152, 0.0720, 0.1224, 0.0648]
_DITHER_B = [-0.0110, -0.0255, -0.0260, -0.0140, -0.0175, -0.0045, -0.0065, -0.0040,
             0.0, 0.0, 0.0, 0.0, -0.0250, -0.0130, -0.0180, 0.0010]


def _ch4_hw_agent(tol: tuple[float, ...]) -> dict:
    return dict(K_p=[500, 500, 500, 0.28, 0.28, 0.28], K_i=[50, 50, 50, 0.6, 0.6, 0.6],
                K_d=[0.008, 0.008, 0.008, 0.16, 0.16, 0.16], gravity_compensation=True,
                object_mass_guess=0.10, dither=(_DITHER_A, 150.0, _DITHER_B),
                integral_tol=list(tol))


_ROT_TOL = (0.008, 0.008, 0.008, 0.06, 0.06, 0.06)      # r_ψ = 0.6 ± 0.06 rad, r_z ± 0.008 m
_TRANS_TOL = (0.004, 0.004, 0.004, 0.12, 0.12, 0.12)    # r_z = 0.04 ± 0.004 m, r_ψ ± 0.12 rad
_CH4_HW = [("sphere 0.20 kg rotated", "sphere_0075", 0.20, [0, 0, 0, 0, 0, 0.6], _ROT_TOL),
           ("cube 0.20 kg rotated", "cube_006", 0.20, [0, 0, 0, 0, 0, 0.6], _ROT_TOL),
           ("sphere 0.09 kg rotated", "sphere_0075", 0.09, [0, 0, 0, 0, 0, 0.6], _ROT_TOL),
           ("sphere 0.20 kg translated", "sphere_0075", 0.20, [0, 0, 0.04, 0, 0, 0],
            _TRANS_TOL)]


def _ch4_hardware_claims(res):
    out = []
    for label, _, _, dr, tol in _CH4_HW:
        r = res[label]
        k = 5 if dr[5] else 2
        e_final = float(abs(r.trace["e"][-1, k])) if len(r.trace["e"]) else float("inf")
        out.append(_claim(f"{label}: the same controller reaches the reference within "
                          f"±{tol[k]:g} {'rad' if k == 5 else 'm'} and keeps the grasp",
                          r.success and e_final <= tol[k]
                          and _progress(r, "g" if k == 5 else "p") > 0.5,
                          f"{_desc(r)}, final |e_{k + 1}| {e_final:.4f}, progress "
                          f"{_progress(r, 'g' if k == 5 else 'p'):.2f}", about=(label,)))
    return out


# -------------------------------------------------------------------------------- Fig 4.9
_SWEEP = (0.02, 0.01, 0.005)


def _final_abs(r: EpisodeResult, k: int) -> float:
    """|e_k| at the end of the run (m or rad); inf for a run without steps."""
    e = r.trace["e"]
    return float(abs(e[-1, k])) if len(e) else float("inf")


def _ch4_gain_sweep_claims(res):
    runs = [(eps, res[f"robust-pid eps={eps}"]) for eps in _SWEEP]
    over = [_signed_overshoot(r, 2) for _, r in runs]          # e_3, as Fig 4.9 plots
    settle = [_settling_to_reference(r, 2) for _, r in runs]
    ok = all(r.success for _, r in runs)
    labels = tuple(f"robust-pid eps={e}" for e in _SWEEP)
    return [
        _claim("Smaller ε: smaller overshoot of e_3 (signed, past the reference)",
               ok and over[0] >= over[1] >= over[2] and _progress(runs[2][1]) > 0.9,
               ", ".join(f"ε={e}: {_desc(r)}, e_3 overshoot {o:.4f} m"
                         for (e, r), o in zip(runs, over)), about=labels),
        _claim("Smaller ε: faster settling of e_3 to the reference (5 % band)",
               ok and None not in settle and settle[0] >= settle[1] >= settle[2],
               ", ".join(f"ε={e}: " + (f"settling {s:.2f} s" if s is not None else
                                       f"not settled (final |e_3| {_final_abs(r, 2):.3f} m, "
                                       f"band ±{0.05 * abs(float(r.trace['e0'][2])):.3f} m)")
                         for (e, r), s in zip(runs, settle)), about=labels),
    ]


# -------------------------------------------------------------------------------- §4.6
def _ch4_tracking_claims(res):
    sp = res["robust-pid eps=0.001"]
    t1, t2 = res["robust-tracking eps=0.001"], res["robust-tracking eps=0.0001"]
    return [
        _claim("The set-point law tracks the rose curve worse than the tracking law at the same "
               "ε = 0.001 (Fig 4.17: a large offset)",
               sp.success and t1.success and _late_rms(sp) > _late_rms(t1),
               f"RMS ‖e_p‖ over the last half: set-point {_late_rms(sp):.4f} m, tracking "
               f"{_late_rms(t1):.4f} m ({_desc(sp)}, {_desc(t1)})",
               about=("robust-tracking eps=0.001",)),
        _claim("The tracking error bound shrinks as ε goes 0.001 → 0.0001 (Fig 4.18)",
               t1.success and t2.success and _late_rms(t2) < _late_rms(t1),
               f"RMS ‖e_p‖ over the last half: ε=0.001 {_late_rms(t1):.4f} m, "
               f"ε=0.0001 {_late_rms(t2):.4f} m",
               about=("robust-tracking eps=0.0001",)),
    ]


# -------------------------------------------------------------------------------- §5.4.1
#: §5.4.1 simulates with ode45 a grasp whose contacts hold ("the simulations are not stopped if
#: slip occurs") and reports the required friction β_i the laws' contact forces need (Fig 5.7):
#: the ideal contact, whose β_req is that of the force holding each fingertip on
#: (``sensing.hold_force``). Control stays sampled at T_s = 3 ms, as §5.4.1's.
_CH5_SIMULATION = "ideal"
_SLIP_ENV = dict(object="box_200x033x033", friction=0.9, joint_damping=0.001, horizon_s=15.0,
                 task_kwargs={"wrench": [0, 0, -1.0, 0, 0, 0], "step_time": 0.0})


def _required_friction(r: EpisodeResult) -> tuple[np.ndarray, bool]:
    """The run's required friction per step, (steps, n), and whether it is the ideal contact's:
    β_req,i = ‖f_t‖ / f_n of the force that holds fingertip i on the object (inf where f_n ≤ 0,
    the contact would separate; the trace's ``beta_req``), else the contact sensor's β_i of the
    physical contact (the trace's ``beta``)."""
    if "beta_req" in r.trace:
        return r.trace["beta_req"], True
    return r.trace["beta"], False


def _above_cone(r: EpisodeResult, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """(times, per-step flags) where a contact needs more friction than μ (3.2): in the ideal
    contact β_req,i > μ, a contact that would separate included (no μ holds it); in the
    physical contact max_i β_i at μ (MuJoCo's contact slides there: β cannot exceed μ)."""
    b, ideal = _required_friction(r)
    n = min(len(b), len(r.trace["t"]))
    b, t = b[:n], r.trace["t"][:n]
    if not n:
        return t, np.zeros(0, dtype=bool)
    return t, ((b > mu).any(axis=1) if ideal else b.max(axis=1) >= mu - 1e-3)


def _first_slip_time(r: EpisodeResult, mu: float, after: float = 0.0) -> float | None:
    """When a contact first needs more friction than μ (:func:`_above_cone`) later than
    ``after`` s, or None."""
    t, above = _above_cone(r, mu)
    k = np.flatnonzero(above & (t > after))
    return float(t[k[0]]) if k.size else None


def _intervals(t: np.ndarray, flags: np.ndarray, most: int = 3) -> str:
    """The first ``most`` stretches of consecutive flagged steps, as "t0–t1 s" (none: "never")."""
    k = np.flatnonzero(flags)
    if not k.size:
        return "never"
    cuts = np.flatnonzero(np.diff(k) > 1)
    starts, ends = np.r_[k[0], k[cuts + 1]], np.r_[k[cuts], k[-1]]
    out = [f"{t[a]:.3f}–{t[b]:.3f} s" for a, b in zip(starts[:most], ends[:most])]
    return ", ".join(out) + (f" (+{len(starts) - most} more)" if len(starts) > most else "")


def _max_required_friction(r: EpisodeResult) -> float:
    """max over the run and the contacts of :func:`_required_friction` (inf: a contact of the
    ideal contact would separate)."""
    b, _ = _required_friction(r)
    return float(np.max(b)) if b.size else 0.0


def _friction_evidence(r: EpisodeResult, mu: float) -> str:
    """What the run's contacts needed: max β per contact, when a contact needed more than μ,
    and (ideal contact) when one would separate."""
    b, ideal = _required_friction(r)
    t, above = _above_cone(r, mu)
    b = b[:len(t)]
    peaks = [float(np.max(col[np.isfinite(col)])) if np.isfinite(col).any() else None
             for col in b.T] if len(b) else []
    peak = ", ".join("–" if v is None else f"{v:.2f}" for v in peaks)
    text = (f"{'β_req' if ideal else 'β (contact sensor)'} finite max per contact ({peak}), "
            f"above μ {mu:g}: {_intervals(t, above)}")
    if ideal:
        text += f"; a contact would separate (f_n ≤ 0): {_intervals(t, np.isinf(b).any(axis=1))}"
    return text


def _holds_at_reference(r: EpisodeResult) -> bool:
    """The law keeps the grasp for the whole run and holds the object at r against the step
    (final ‖e_p‖ < 0.01 m): Fig 5.6, where the three laws' errors are the same."""
    return r.success and r.final_pos_error < 0.01


def _ch5_slip_claims(res):
    """§5.4.1 (Fig 5.7): the required friction β_i = ‖f_t‖ / f_n of each law's contacts, in a
    simulation that enforces the contact ("the simulations are not stopped if slip occurs"): a
    law needs more friction than μ where β_i > μ — it would slip. In the ideal contact β_i is
    β_req of the holding force (:mod:`blindgrasp_gym.sensing.hold_force`); in the physical
    contact, the contact sensor's β at the cone. A claim that a law needs more friction than μ
    also requires that it holds the object at the reference (as all three laws do in Fig 5.6),
    so that a control that loses the object does not satisfy it."""
    cc, cg, g = res["conventional-centroid"], res["conventional-gfo"], res["gfo"]
    mu = g.friction
    # "After the step": past the 0.05 s grace time after the step at t = 0.
    t_cc, t_cg = _first_slip_time(cc, mu, 0.05), _first_slip_time(cg, mu, 0.05)
    return [
        _claim("Conventional-centroid needs more friction than μ (β_i > μ after the step) while "
               "it holds the object at the reference",
               t_cc is not None and _holds_at_reference(cc),
               f"{_friction_evidence(cc, mu)}; {_desc(cc)}, final ‖e_p‖ "
               f"{cc.final_pos_error:.4f} m", about=("conventional-centroid",)),
        _claim("Conventional GFO (ε = 0) needs more friction than μ after the step while it "
               "holds the object at the reference",
               t_cg is not None and _holds_at_reference(cg),
               f"{_friction_evidence(cg, mu)}; {_desc(cg)}, final ‖e_p‖ "
               f"{cg.final_pos_error:.4f} m", about=("conventional-gfo",)),
        _claim("The proposed GFO keeps β_i < μ at all times and holds the object at the "
               "reference against the disturbance (final ‖e_p‖ < 0.01 m)",
               g.success and _max_required_friction(g) < mu and g.final_pos_error < 0.01,
               f"{_friction_evidence(g, mu)}; {_desc(g)}, final ‖e_p‖ "
               f"{g.final_pos_error:.4f} m", about=("gfo",)),
    ]


# -------------------------------------------------------------------------------- §5.4.2
# The thesis gives masses only: a 51 g "spherically-shaped thermos lid" and a 129 g
# "flat-surfaced glasses case". Assumed here: the lid a 0.035 m-radius sphere, the case a
# 0.10 × 0.06 × 0.045 m box, both with μ = 2.5, Table 5.2's friction coefficient μ̃: the GFO's
# guess then meets Assumption 5.10 (μ̃ ≤ μ) with equality, as the thesis's analysis requires (a
# first run with μ = 1.0 / 0.5, guessed from the materials, broke it). Table 5.2's gains for both laws (μ̃ = 2.5 and ε = 1.25 N for the GFO, K_f = 80 for
# the centroid law); the sums of (5.14) stop inside v_p = 0.005 m, v_o = 0.07 rad. The flat
# object is turned r_ψ = 0.1 rad (Fig 5.12), the sphere 0.25 rad; both translated r_x = 0.02 m.
_LID = {"shape": "sphere", "size": [0.035], "mass": 0.051, "friction": 2.5,
        "name": "thermos_lid"}
_CASE = {"shape": "box", "size": [0.10, 0.06, 0.045], "mass": 0.129, "friction": 2.5,
         "name": "glasses_case"}
_TABLE_5_2 = dict(K_p=[200, 200, 200, 1.15, 1.15, 1.15], K_i=[30, 30, 30, 0.4, 0.4, 0.4],
                  K_d=[0.005, 0.005, 0.005, 0.05, 0.05, 0.05],
                  integral_tol=[0.005, 0.005, 0.005, 0.07, 0.07, 0.07])
_CH5_AGENTS = {"conventional-centroid": {**_TABLE_5_2, "k_f": 80.0},
               "gfo": {**_TABLE_5_2, "mu_hat": 2.5, "margin": 1.25}}
_CH5_TASKS = [("lid", _LID, "rotate", [0, 0, 0, 0, 0, 0.25]),
              ("lid", _LID, "translate", [0.02, 0, 0, 0, 0, 0]),
              ("case", _CASE, "rotate", [0, 0, 0, 0, 0, 0.1]),
              ("case", _CASE, "translate", [0.02, 0, 0, 0, 0, 0])]


def _ch5_reached(r: EpisodeResult, dr: list[float]) -> bool:
    k = 5 if dr[5] else 0
    e = float(abs(r.trace["e"][-1, k])) if len(r.trace["e"]) else float("inf")
    return r.success and e <= (0.07 if k == 5 else 0.005) and _progress(
        r, "g" if k == 5 else "p") > 0.5


def _progress_before_slip(r: EpisodeResult, part: str) -> float:
    """:func:`_progress` up to the first step at the friction cone (β_i ≥ μ); 0 without one."""
    b = r.trace["beta"].max(axis=1) if len(r.trace["beta"]) else np.zeros(0)
    k = np.flatnonzero(b >= r.friction - 1e-3)
    if not k.size or k[0] == 0:
        return 0.0
    e0 = r.trace["e0"]
    ref = float(np.linalg.norm(e0[:3] if part == "p" else e0[3:]))
    e = r.trace["e_p" if part == "p" else "e_gamma"][:k[0]]
    return float(max(0.0, 1.0 - np.min(e) / ref)) if ref > 0 else 0.0


def _fmt_s(t: float | None) -> str:
    return "never" if t is None else f"{t:.2f} s"


def _slips_after_moving(r: EpisodeResult, part: str) -> bool:
    """§5.4.2's failure of the centroid law: "the conventional control causes slip and the hand
    drops the flat-surfaced object when attempting the manipulation task" — a contact reaches
    the friction cone after the object has moved towards r, and the grasp is then lost."""
    return (not r.success) and _progress_before_slip(r, part) > 0.1


def _ch5_hardware_claims(res):
    def lab(agent, obj, task):
        return f"{agent} {obj} {task}"

    lid = [(lab(a, "lid", t), dr) for a in _CH5_AGENTS for o, _, t, dr in _CH5_TASKS if o == "lid"]
    case_c = [(lab("conventional-centroid", "case", t), dr) for o, _, t, dr in _CH5_TASKS
              if o == "case"]
    case_g = [(lab("gfo", "case", t), dr) for o, _, t, dr in _CH5_TASKS if o == "case"]

    def ev(items):
        return "; ".join(f"{k}: {_desc(res[k])}, final ‖e_p‖ {res[k].final_pos_error:.4f} m, "
                         f"‖e_γ‖ {res[k].final_ori_error:.3f} rad, max β "
                         f"{res[k].max_required_friction:.2f}" for k, _ in items)
    return [
        _claim("Both laws turn and translate the spherical lid to the reference without slipping",
               all(_ch5_reached(res[k], dr) and res[k].max_required_friction < res[k].friction
                   for k, dr in lid), ev(lid), about=tuple(k for k, _ in lid)),
        _claim("The conventional-centroid law slips and drops the flat case after moving it",
               any(_slips_after_moving(res[k], "g" if dr[5] else "p") for k, dr in case_c),
               ev(case_c) + "; " + "; ".join(
                   f"{k}: first at the cone at {_fmt_s(_first_slip_time(res[k], res[k].friction))}"
                   f", progress before it {_progress_before_slip(res[k], 'g' if dr[5] else 'p'):.2f}"
                   for k, dr in case_c),
               about=tuple(k for k, _ in case_c), any_of=True),
        _claim("Only the proposed GFO manipulates the flat case, in both tasks",
               all(_ch5_reached(res[k], dr) for k, dr in case_g)
               and not all(_ch5_reached(res[k], dr) for k, dr in case_c),
               ev(case_g), about=tuple(k for k, _ in case_g)),
    ]


# -------------------------------------------------------------------------------- chapter 6
_BLIND_PID = dict(K_p=0.26, K_i=0.1, K_d=0.125, k_f=1.0, integral_limit=3.0, tactile=True)
_TWIST = dict(delta_r=[0, 0, 0, 0, 0, float(np.pi / 2)], horizon_s=15.0)
# The chapter-6 studies run the thesis configuration of the filter (its §6.5.2 / §6.5.3 values,
# none of the robustness ingredients); ch6-random runs the product default beside it.
_THESIS_ALLEGRO = {"config": "thesis", **HAND_FILTER_DEFAULTS["Allegro"]()}    # §6.5.3
_BLIND_FILTER = dict(config="thesis", object_mass=0.21, slip_margin=0.03, tip_margin=0.1,
                     tip_rate_margin=1.0, joint_margin=0.1, joint_rate_margin=0.05,
                     nu=0.00011)


#: §6.5.1–6.5.2 simulate the hand (6.1) and the object (6.3) under the grasp relation (6.5)
#: with ode3: the contacts roll but neither slip nor separate — slip appears only as β_i ≥ μ
#: (Fig 6.5d), and the nominal runs on through joint-limit violations and singular
#: configurations (§6.5.2: at 0.461 s and 0.498 s, stopped at 0.928 s). So these studies run
#: the ideal contact, with the stop rule :data:`_CH6_STOP`. Control stays sampled at 3 ms:
#: chapter 6's u_k = u(kT) is piecewise constant (6.1).
_CH6_SIMULATION = "ideal"
#: The §6.5.1–6.5.2 stop rule in the ideal mode: the runs stop "if the contact points exceed
#: the fingertip workspace" (§6.5.1, −π/2 < a < π/2, −π < b < 0; Fig 6.5: "the simulation is
#: stopped when b_fi exceeds the constraint boundary", "resulting in loss of contact"). The env
#: ends such a run itself (``off_fingertip``). The ideal contact adds the loss of contact the
#: thesis's rolling model cannot show: a fingertip that the adhesion alone keeps on (f_n ≤ 0
#: of its holding force) for longer than the env's grace time has let go — ``contact_lost``,
#: the physical contact's own rule (``"separation"`` of :data:`IDEAL_STOPS`). Slip
#: (β_req,i > μ) and joint-limit violations are reported, not ended: the thesis's runs go on
#: through them (§5.4.1: "not stopped if slip occurs"; §6.5.2: joint limits exceeded at
#: 0.461 s and 0.498 s, stopped at 0.928 s).
_CH6_STOP = ("separation",)


def _violation_times(r: EpisodeResult) -> str:
    """When the run's grasp constraints were first violated (a joint past its limit; in the
    ideal contact also β_req,i > μ and a contact that would separate), as evidence text."""
    if not r.trace or not len(r.trace["t"]):
        return ""
    t = r.trace["t"]
    jm = r.trace.get("joint_margin", np.zeros(0))
    parts = [f"a joint past its limit: {_intervals(t[:len(jm)], jm < -1e-3, 2)}"] \
        if len(jm) else []
    if "beta_req" in r.trace:
        b = r.trace["beta_req"]
        tb = t[:len(b)]
        parts[:0] = [f"β_req > μ: {_intervals(tb, (b > r.friction).any(axis=1), 2)}",
                     f"a contact would separate: {_intervals(tb, np.isinf(b).any(axis=1), 2)}"]
    return " (" + "; ".join(parts) + ")" if parts else ""


def _ch6_pair_claims(nominal: str, filtered: str, first: str, window: tuple[float, float],
                     kinds: tuple[str, ...], part: str):
    """The nominal alone moves towards r, then fails the thesis's way within ``window``;
    through the filter it keeps every constraint and still moves towards r."""
    def claims(res):
        nom, fil = res[nominal], res[filtered]
        lo, hi = window
        return [
            _claim(first, (not nom.success) and nom.failure in kinds
                   and lo <= nom.failure_time <= hi and _progress(nom, part) > 0.1,
                   f"nominal alone: {_desc(nom)}, progress {_progress(nom, part):.2f}, "
                   f"{nom.cost_steps} violation steps{_violation_times(nom)}",
                   about=(nominal,)),
            _claim("With the filter every grasp constraint holds for the whole run, and the "
                   "object still moves towards the reference",
                   fil.success and fil.cost_steps == 0 and _progress(fil, part) > 0.1,
                   f"filtered: {_desc(fil)}, progress {_progress(fil, part):.2f}, "
                   f"{fil.cost_steps} violation steps, {fil.interventions} interventions, "
                   f"{fil.fallbacks} fallbacks{_violation_times(fil)}",
                   about=(f"{filtered}:filter",)),
        ]
    return claims


def _ch6_passivity_claims(res):
    fil = res["passivity + filter"]
    return [
        _claim("The filter keeps the grasp of the passivity nominal (no violated constraint)",
               fil.success and fil.cost_steps == 0,
               f"{_desc(fil)}, {fil.cost_steps} violation steps{_violation_times(fil)}",
               about=("passivity + filter:filter",)),
        _claim("The passivity nominal converges to a steady state short of the reference "
               "(the thesis: 0.190 of π/2 rad)",
               _steady(fil, "g") and fil.final_ori_error > 0.05 and _progress(fil, "g") > 0.05,
               f"final ‖e_γ‖ {fil.final_ori_error:.3f} rad of the π/2 turn, progress "
               f"{_progress(fil, 'g'):.2f}", about=("passivity + filter",)),
    ]


def _ch6_random_claims(res):
    out = []
    stats = {}
    for label in ("random", "random + filter", "random + thesis filter"):
        eps = res[label]
        stats[label] = (np.mean([not e.success for e in eps]),
                        np.sum([e.cost_steps for e in eps]) / max(1, np.sum([e.steps for e in eps])))
    (f0, v0), (f1, v1), (f2, v2) = (stats["random"], stats["random + filter"],
                                    stats["random + thesis filter"])
    out.append(_claim("The filter (product default) keeps at least 90 % of the grasps random "
                      "torques lose", f1 <= 0.1 and f1 < f0,
                      f"failure rate {f0:.2f} without, {f1:.2f} with the filter "
                      f"(thesis configuration: {f2:.2f})", about=("random + filter:filter",)))
    out.append(_claim("The filter cuts the share of steps with a violated constraint", v1 < v0,
                      f"violation fraction {v0:.3f} without, {v1:.3f} with the filter "
                      f"(thesis configuration: {v2:.3f})", about=("random + filter:filter",)))
    out.append(_claim("The thesis configuration cuts grasp failures of random torques too",
                      f2 < f0, f"failure rate {f0:.2f} without, {f2:.2f} with it",
                      about=("random + thesis filter:filter",)))
    return out


# §6.5.3: the real-scale Allegro, hardware gains, the true object a 0.0375 m-radius 0.09 kg sphere,
# r = x(0) + (0, 0, 0, 0, 0, r_ψ), tolerance ±0.06 rad.
def _hardware_env(r_psi: float) -> dict:
    return dict(object="sphere_0075", delta_r=[0, 0, 0, 0, 0, r_psi], horizon_s=10.0)


def _ch6_hardware_claims(res):
    l1, l2, l3 = ("robust-pid r_psi=0.3 + filter", "robust-pid r_psi=0.7",
                  "robust-pid r_psi=0.7 + filter")
    d1, d2, d3 = res[l1], res[l2], res[l3]
    return [
        _claim("Demonstration 1: with the filter the feasible reference r_ψ = 0.3 rad is reached "
               "within ±0.06 rad and no grasp constraint is violated",
               d1.success and d1.final_ori_error <= 0.06 and d1.cost_steps == 0,
               f"{_desc(d1)}, final ‖e_γ‖ {d1.final_ori_error:.3f} rad, "
               f"{d1.cost_steps} violation steps", about=(l1,)),
        _claim("Demonstration 1: the filtered torque closely matches the nominal one on the way "
               "to the reference",
               d1.mean_correction <= 0.1 * d1.mean_nominal_torque and _progress(d1, "g") > 0.5,
               f"mean ‖u − u_nom‖ {d1.mean_correction:.4f} N·m against mean ‖u_nom‖ "
               f"{d1.mean_nominal_torque:.4f} N·m, progress {_progress(d1, 'g'):.2f}",
               about=(l1,)),
        _claim("Demonstration 2: the nominal alone, turning towards r_ψ = 0.7 rad, violates the "
               "grasp constraints", d2.cost_steps > 0 and _progress(d2, "g") > 0.1,
               f"{d2.cost_steps} violation steps, progress {_progress(d2, 'g'):.2f}",
               about=(l2,)),
        _claim("Demonstration 2: ... and loses the grasp after moving the object",
               not d2.success and _progress(d2, "g") > 0.1,
               f"{_desc(d2)}, progress {_progress(d2, 'g'):.2f}", about=(l2,)),
        _claim("Demonstration 3: with the filter every grasp constraint holds for the same "
               "reference", d3.success and d3.cost_steps == 0,
               f"{_desc(d3)}, {d3.cost_steps} violation steps, {d3.interventions} "
               f"interventions, {d3.fallbacks} fallbacks", about=(f"{l3}:filter",)),
        _claim("Demonstration 3: ψ reaches a steady state outside ±0.06 rad of the reference, "
               "after moving towards it",
               _steady(d3, "g") and d3.final_ori_error > 0.06 and _progress(d3, "g") > 0.1,
               f"final ‖e_γ‖ {d3.final_ori_error:.3f} rad, progress {_progress(d3, 'g'):.2f}",
               about=(l3,)),
    ]


#: chapter 4's controllers are continuous-time (sampling is neglected, §4.7, and high gains
#: suffer from emulation at low sampling rates, Remark 4.15): its ideal-mode studies hold the
#: torque for one physics step, 0.5 ms, instead of the 3 ms of chapters 5–6 and hardware
CH4_CONTINUOUS: dict[str, Any] = {"control_dt": 0.0005}
#: §4.4.1's own gains, (4.43) with M̂ = 0.02 I, K1 = I, K2 = 2.5 I and ε = 0.0005 (K_p = 100,
#: K_i = 40, K_d = 40), in the ideal (continuous-time) mode. At the physical mode's 3 ms they
#: make the sampled orientation loop unstable, so that mode keeps the Allegro10x default
#: (table 5.1's ε = 0.005).
_CH4_GAINS: dict[str, dict[str, Any]] = {"robust-pid": {"M_hat": 0.02, "K1": 1.0, "K2": 2.5,
                                                        "eps": 0.0005}}


#: §4.4.1's conventional law, the passivity law [116] with "the same internal force control"
#: (4.21) as the proposed one and "k_f = 10 used for both controllers" (N/m). The law's other
#: gains are §6.5.2's (K_px = 2.5, K_vx = 1, f_d = 1 in (6.122)): §4.4.1 gives no others.
_CH4_CONVENTIONAL: dict[str, float] = {"k_f": 10.0}


def _setpoint_runs(env: dict | None = None) -> list[Run]:
    """§4.4.1's runs: the robust PID and the passivity law on the 0.1, 0.5 and 1.0 kg box
    (``env`` over :data:`_SETPOINT_ENV`), the PID with §4.4.1's gains in the ideal mode, the
    passivity law with §4.4.1's k_f = 10 in both modes."""
    agent_kwargs = {"robust-pid": {}, "passivity": _CH4_CONVENTIONAL}
    return [Run(f"{a} m={m}", "BlindGrasp/Allegro10x-SetPoint-v0",
                {**_SETPOINT_ENV, **(env or {}), "object_mass": m}, a, dict(agent_kwargs[a]),
                ideal_agent_kwargs=_CH4_GAINS.get(a, {}))
            for a in ("robust-pid", "passivity") for m in (0.1, 0.5, 1.0)]


STUDIES: dict[str, Study] = {
    "ch4-setpoint": Study(
        "ch4-setpoint", "§4.4.1, Fig 4.3–4.8",
        "Allegro10x, 2.0×0.34×0.34 m box, m ∈ {0.1, 0.5, 1.0} kg, Δr = (0, −0.1, −0.2, 0, 0, 0), "
        "τ_e = −0.1 q̇: robust PID vs the passivity law [116], k_f = 10 for both",
        _setpoint_runs(),
        _ch4_setpoint_claims, contact="ideal", ideal_env=CH4_CONTINUOUS),
    "ch4-setpoint-centred": Study(
        "ch4-setpoint-centred", "§4.4.1, Fig 4.3–4.8 (this package's variant)",
        "as ch4-setpoint, with the grasp centred on the box's centre of mass instead of Table "
        "4.1's 0.49 m offset",
        _setpoint_runs({"object": "box_200x034x034"}),
        _ch4_setpoint_claims, contact="ideal", ideal_env=CH4_CONTINUOUS),
    "ch4-hardware": Study(
        "ch4-hardware", "§4.4.2, Fig 4.12–4.15",
        "Allegro (real scale, simulated, hand gravity on): the robust PID with the §4.4.2 gains, "
        "gravity compensation, the Table 4.2 dither and m̂_o = 0.10 kg (4.46) rotates a 0.20 kg "
        "sphere, a 0.20 kg 0.06 m cube and a 0.09 kg sphere to r_ψ = 0.6 ± 0.06 rad and "
        "translates the 0.20 kg sphere to r_z = 0.04 ± 0.004 m",
        [Run(label, "BlindGrasp/Allegro-SetPoint-v1",
             dict(object=obj, object_mass=m, delta_r=dr, hand_gravity=True, horizon_s=8.0),
             "robust-pid", _ch4_hw_agent(tol)) for label, obj, m, dr, tol in _CH4_HW],
        _ch4_hardware_claims),
    "ch4-gain-sweep": Study(
        "ch4-gain-sweep", "Fig 4.9",
        "Allegro10x, 0.1 kg box, robust PID with ε ∈ {0.02, 0.01, 0.005} (M̂ = 0.02, K1 = I, "
        "K2 = 2.5 I)",
        [Run(f"robust-pid eps={e}", "BlindGrasp/Allegro10x-SetPoint-v0",
             {**_SETPOINT_ENV, "object_mass": 0.1}, "robust-pid", {"eps": e})
         for e in (0.02, 0.01, 0.005)],
        _ch4_gain_sweep_claims, contact="ideal", ideal_env=CH4_CONTINUOUS),
    "ch4-tracking": Study(
        "ch4-tracking", "§4.6, Fig 4.17–4.18",
        "Hand Model 1, 0.26 m cube (0.11 kg), rose curve r_y = 0.08 cos 2t cos t, "
        "r_z = 0.08 cos 2t sin t: set-point PID vs the tracking law for ε = 0.001, 0.0001",
        [Run("robust-pid eps=0.001", "BlindGrasp/HandModel1-Trajectory-v0", {"horizon_s": 15.0},
             "robust-pid", {"eps": 0.001}),
         Run("robust-tracking eps=0.001", "BlindGrasp/HandModel1-Trajectory-v0",
             {"horizon_s": 15.0}, "robust-tracking", {"eps": 0.001}),
         Run("robust-tracking eps=0.0001", "BlindGrasp/HandModel1-Trajectory-v0",
             {"horizon_s": 15.0}, "robust-tracking", {"eps": 0.0001})],
        _ch4_tracking_claims, contact="ideal", ideal_env=CH4_CONTINUOUS),
    "ch5-slip": Study(
        "ch5-slip", "§5.4.1, Fig 5.6–5.7",
        "Allegro10x, 2.0×0.33×0.33 m box, 0.05 kg, μ = 0.9, μ̃' = 0.64, step w_e = (0, 0, −1, 0, 0, 0)"
        " N, table 5.1 gains: conventional centroid vs conventional GFO vs the proposed GFO",
        [Run(a, "BlindGrasp/Allegro10x-Disturbance-v0", _SLIP_ENV, a)
         for a in ("conventional-centroid", "conventional-gfo", "gfo")],
        _ch5_slip_claims, contact=_CH5_SIMULATION),
    "ch5-hardware": Study(
        "ch5-hardware", "§5.4.2, Table 5.2, Fig 5.9–5.12",
        "Allegro (real scale, simulated): conventional centroid (5.13)–(5.15) vs the proposed "
        "GFO (5.26)–(5.27) with Table 5.2's gains on a 51 g spherical lid (r_ψ = 0.25 rad, "
        "r_x = 0.02 m) and a 129 g flat case (r_ψ = 0.1 rad, r_x = 0.02 m); sizes and friction "
        "assumed (docs/reproductions.md)",
        [Run(f"{a} {o} {t}", "BlindGrasp/Allegro-SetPoint-v1",
             dict(object=obj, delta_r=dr, horizon_s=8.0), a, kw)
         for a, kw in _CH5_AGENTS.items() for o, obj, t, dr in _CH5_TASKS],
        _ch5_hardware_claims),
    "ch6-exact": Study(
        "ch6-exact", "§6.5.1, Fig 6.5–6.6",
        "Hand Model 1, 0.26 m cube (0.11 kg), twist-and-pull Δr(t), computed-torque nominal "
        "(K_p = 100, K_d = 25, k_f = 50) alone and through the filter with the exact model "
        "(α₁ = 2h, α₂ = h³, ε = 0.0001, ν̂ = 0.00011)",
        [Run("computed-torque", "BlindGrasp/HandModel1-TwistAndPull-v0", {"horizon_s": 15.0},
             "computed-torque"),
         Run("computed-torque + filter", "BlindGrasp/HandModel1-TwistAndPull-v0",
             {"horizon_s": 15.0}, "computed-torque",
             filter=dict(config="thesis", exact=True, slip_margin=0.0001, nu=0.00011,
                         alpha1=linear(2.0), alpha2=cubic(1.0)))],
        _ch6_pair_claims("computed-torque", "computed-torque + filter",
                         "The nominal tracks the reference, then fails (the thesis: joint limits, "
                         "rolling off and slip, lost at 12.3 s)", (6.0, 15.0),
                         ("contact_lost", "off_fingertip", "dropped"), "p"),
        contact=_CH6_SIMULATION, ideal_stop=_CH6_STOP),
    "ch6-blind": Study(
        "ch6-blind", "§6.5.2, Fig 6.7–6.8",
        "Hand Model 1, 0.26 m cube, blind PID (6.117)–(6.119) with r = x(0) + (0, 0, 0, 0, 0, π/2)"
        ", alone and through the filter with the blind model (m̂_o off by 0.1 kg; ε = 0.03, "
        "δ_r = 0.1, β_r = 1.0, δ_q = 0.1, β_q = 0.05)",
        [Run("blind PID", "BlindGrasp/HandModel1-SetPoint-v0", _TWIST, "robust-pid", _BLIND_PID),
         Run("blind PID + filter", "BlindGrasp/HandModel1-SetPoint-v0", _TWIST, "robust-pid",
             _BLIND_PID, filter=_BLIND_FILTER)],
        _ch6_pair_claims("blind PID", "blind PID + filter",
                         "The nominal alone turns the object, then a contact leaves the fingertip "
                         "surface within about a second (the thesis: b_cf2 at 0.928 s)",
                         (0.3, 2.0), ("off_fingertip",), "g"), contact=_CH6_SIMULATION,
        ideal_stop=_CH6_STOP),
    "ch6-passivity": Study(
        "ch6-passivity", "§6.5.2, Fig 6.9",
        "Hand Model 1, 0.26 m cube, the passivity law [116] with r = x(0) + (0, 0, 0, 0, 0, π/2)"
        " through the blind filter (β_r = 1.5 rad/s, β_q = 0.1 rad/s as in §6.5.2's text; "
        "α₂ = 3h³)",
        [Run("passivity + filter", "BlindGrasp/HandModel1-SetPoint-v0", _TWIST, "passivity",
             filter={**_BLIND_FILTER, "tip_rate_margin": 1.5, "joint_rate_margin": 0.1,
                     "alpha2": cubic(3.0)})],
        _ch6_passivity_claims, contact=_CH6_SIMULATION, ideal_stop=_CH6_STOP),
    "ch6-hardware": Study(
        "ch6-hardware", "§6.5.3, Fig 6.11–6.13",
        "Allegro (real scale, simulated), the 0.0375 m-radius 0.09 kg sphere, the hardware gains "
        "(K_p = diag(500, 500, 500, 0.8, 0.8, 0.8), …, k_f = 60), r = x(0) + (0, 0, 0, 0, 0, r_ψ)"
        ", the §6.5.3 blind filter (nominal cube 0.04 m, 0.05 kg; ν̂ = 0.01, ε = 0.15, "
        "δ_r = 0.1, β_r = 0.1, δ_q = 0.05, β_q = 0.1, α₁ = 3.3h, α₂ = 10h³, μ̂ = 1.06)",
        [Run("robust-pid r_psi=0.3 + filter", "BlindGrasp/Allegro-SetPoint-v1",
             _hardware_env(0.3), "robust-pid", filter=_THESIS_ALLEGRO),
         Run("robust-pid r_psi=0.7", "BlindGrasp/Allegro-SetPoint-v1", _hardware_env(0.7),
             "robust-pid"),
         Run("robust-pid r_psi=0.7 + filter", "BlindGrasp/Allegro-SetPoint-v1",
             _hardware_env(0.7), "robust-pid", filter=_THESIS_ALLEGRO)],
        _ch6_hardware_claims),
    "ch6-random": Study(
        "ch6-random", "this package",
        "Hand Model 1 with object randomisation: 100 seeded episodes (2 s) of random torques "
        "(±0.3 u_max, a new sequence per episode) without the filter, with the product default "
        "(the robust configuration) and with the thesis configuration (§6.5.2, m̂_o = 0.21 kg)",
        [Run("random", "BlindGrasp/HandModel1-SetPoint-v0", {"randomize": True, "horizon_s": 2.0},
             "random", {"scale": 0.3}, episodes=100),
         Run("random + filter", "BlindGrasp/HandModel1-SetPoint-v0",
             {"randomize": True, "horizon_s": 2.0}, "random", {"scale": 0.3},
             filter={}, episodes=100),
         Run("random + thesis filter", "BlindGrasp/HandModel1-SetPoint-v0",
             {"randomize": True, "horizon_s": 2.0}, "random", {"scale": 0.3},
             filter={"config": "thesis", "object_mass": 0.21}, episodes=100)],
        _ch6_random_claims),
}


#: The controls a claim is rerun with (see :func:`_claim`).
CONTROL_AGENTS = ("zero", "hold")


def _env_kwargs(run: Run, contact: str, horizon_s: float | None) -> dict:
    """The env settings of ``run`` in contact mode ``contact`` (with the run's ``ideal_env``
    in the ideal mode), with the simulated time ``horizon_s`` if given."""
    kwargs = dict(run.env_kwargs)
    if horizon_s is not None:
        kwargs["horizon_s"] = horizon_s
    if contact != "physical":
        kwargs["contact"] = contact
        if contact == "ideal":
            kwargs.update(run.ideal_env)
    return kwargs


def _agent_kwargs(run: Run, contact: str) -> dict:
    """The agent settings of ``run`` in contact mode ``contact``."""
    return {**run.agent_kwargs, **(run.ideal_agent_kwargs if contact == "ideal" else {})}


def _run(run: Run, contact: str, horizon_s: float | None, max_episodes: int | None,
         agent: str | None = None, use_filter: bool = True):
    """One run (an EpisodeResult, or a list for multi-episode runs) in contact mode
    ``contact``, optionally with another agent or without its filter (the controls)."""
    env = gym.make(run.env_id, **_env_kwargs(run, contact, horizon_s))
    wrapped = _wrapped(env, run, contact, use_filter)
    name = agent or run.agent
    akw = _agent_kwargs(run, contact) if agent is None else {}
    n_eps = run.episodes if max_episodes is None else min(run.episodes, max_episodes)
    eps = []
    for seed in range(n_eps):
        policy = make_agent(name, env, **{**akw, **({"seed": seed} if name == "random" else {})})
        eps.append(_with_ideal_trace(run_episode(wrapped, policy, seed=seed,
                                                 keep_trace=run.episodes == 1), wrapped))
    env.close()
    return eps if run.episodes > 1 else eps[0]


def _wrapped(env: gym.Env, run: Run, contact: str, use_filter: bool) -> gym.Env:
    """``env`` as the study steps it: through the run's safety filter (unless ``use_filter``
    is False) and, in the ideal mode, :class:`_IdealMode` with the run's ``ideal_stop``."""
    filt = run.filter if use_filter else None
    wrapped = GraspSafetyFilter(env, **filt) if filt is not None else env
    return _IdealMode(wrapped, run.ideal_stop) if contact == "ideal" else wrapped


def _with_ideal_trace(result: EpisodeResult, wrapped: gym.Env) -> EpisodeResult:
    """``result`` with the ideal mode's β_req per step in its trace (``beta_req``, (steps, n),
    inf where a contact would separate), when it keeps one."""
    if isinstance(wrapped, _IdealMode) and result.trace:
        n = len(wrapped.unwrapped.fingers)
        result.trace["beta_req"] = (np.array(wrapped.beta) if wrapped.beta
                                    else np.zeros((0, n)))
    return result


def _episode(item: tuple) -> EpisodeResult | RuntimeError:
    """Episode ``seed`` of a run as :func:`_run` runs it, alone (in a worker process or a Ray
    task): ``item`` is ``(run, contact, horizon_s, agent, use_filter, seed)``. A RuntimeError
    (e.g. no grasp settles at reset) is returned, to be raised where :func:`_run` raises it."""
    run, contact, horizon_s, agent, use_filter, seed = item
    env = None
    try:
        env = gym.make(run.env_id, **_env_kwargs(run, contact, horizon_s))
        wrapped = _wrapped(env, run, contact, use_filter)
        name = agent or run.agent
        akw = _agent_kwargs(run, contact) if agent is None else {}
        policy = make_agent(name, env, **{**akw, **({"seed": seed} if name == "random" else {})})
        return _with_ideal_trace(run_episode(wrapped, policy, seed=seed,
                                             keep_trace=run.episodes == 1), wrapped)
    except RuntimeError as exc:
        return exc
    finally:
        if env is not None:
            env.close()


class _Runner:
    """:func:`_run` for a study, with the runs it is told of in advance (:meth:`fetch`) run
    episode by episode on a process pool (``workers`` > 1) or as Ray tasks (``ray_address``),
    each episode as the serial run runs it, the results in the serial order."""

    def __init__(self, name: str, horizon_s: float | None, max_episodes: int | None,
                 workers: int = 1, ray_address: str | None = None, progress: bool = True):
        self.name, self.horizon_s, self.max_episodes = name, horizon_s, max_episodes
        self.workers, self.ray_address, self.progress = workers, ray_address, progress
        self.done: dict[tuple, Any] = {}

    @property
    def parallel(self) -> bool:
        return self.workers > 1 or self.ray_address is not None

    def fetch(self, calls: list[tuple[Run, str, str | None, bool]]) -> None:
        """Run ``(run, contact, agent, use_filter)`` calls now, all their episodes at once."""
        if not self.parallel:
            return
        todo = list(dict.fromkeys((run.label, contact, agent, use_filter)
                                  for run, contact, agent, use_filter in calls))
        todo = [k for k in todo if k not in self.done]
        if not todo:
            return
        runs = {run.label: run for run, *_ in calls}
        items = []
        for label, contact, agent, use_filter in todo:
            run = runs[label]
            n_eps = (run.episodes if self.max_episodes is None
                     else min(run.episodes, self.max_episodes))
            items += [(run, contact, self.horizon_s, agent, use_filter, seed)
                      for seed in range(n_eps)]
        from ..parallel import map_in_order

        episodes = map_in_order(_episode, items, self.workers, desc=f"{self.name} episodes",
                                leave=False, progress=self.progress,
                                ray_address=self.ray_address)
        for key in todo:
            mine = [e for item, e in zip(items, episodes)
                    if (item[0].label, item[1], item[3], item[4]) == key]
            error = next((e for e in mine if isinstance(e, RuntimeError)), None)
            self.done[key] = (error if error is not None
                              else mine if runs[key[0]].episodes > 1 else mine[0])

    def __call__(self, run: Run, contact: str, agent: str | None = None,
                 use_filter: bool = True):
        key = (run.label, contact, agent, use_filter)
        if key not in self.done:
            return _run(run, contact, self.horizon_s, self.max_episodes, agent, use_filter)
        result = self.done[key]
        if isinstance(result, RuntimeError):
            raise result
        return result


def _controls_of(study: Study, claims: list[dict]):
    """``(claim, runs, control name, agent, use_filter, twins)`` for every control of every
    claim, in order: ``runs`` are put in their control together (one at a time, unless the
    claim is ``any_of``); ``twins[i]``: the label of a run of the study that is the control of
    ``runs[i]`` already, or None."""
    runs = {r.label: r for r in study.runs}
    for c in claims:
        subjects = [s.partition(":") for s in c.get("about", [])]
        groups = [subjects] if c.get("any_of") else [[s] for s in subjects]
        for group in groups:
            if not group:
                continue
            members = [runs[label] for label, _, _ in group]
            controls = ([("no filter", None, False)] if group[0][2] == "filter"
                        else [(a, a, True) for a in CONTROL_AGENTS])
            for cname, agent, use_filter in controls:
                twins = [next((r.label for r in study.runs if not use_filter and r.filter is None
                               and (r.env_id, r.env_kwargs, r.agent, r.agent_kwargs, r.episodes)
                               == (run.env_id, run.env_kwargs, run.agent, run.agent_kwargs,
                                   run.episodes)), None) for run in members]
                yield c, members, cname, agent, use_filter, twins


def _with_controls(study: Study, results: dict, contact: str, runner: _Runner,
                   bar) -> list[dict]:
    """The study's claims, each with ``control_holds`` and the controls' verdicts."""
    claims = study.claims(results)
    plan = list(_controls_of(study, claims))
    runner.fetch([(run, contact, agent, use_filter)
                  for _, members, _, agent, use_filter, twins in plan
                  for run, twin in zip(members, twins) if twin is None])
    cache: dict[tuple, Any] = {}
    verdicts: dict[int, dict[str, bool]] = {id(c): {} for c in claims}
    for c, members, cname, agent, use_filter, twins in plan:
        for run, twin in zip(members, twins):
            key = (run.label, cname)
            if twin is not None:            # the study already ran it without the filter
                cache[key] = results[twin]
            elif key not in cache:
                cache[key] = runner(run, contact, agent, use_filter)
                bar.update()
        alt = study.claims({**results, **{run.label: cache[(run.label, cname)]
                                          for run in members}})
        same = [a for a in alt if a["claim"] == c["claim"]]
        name = " + ".join(run.label for run in members)
        verdicts[id(c)][f"{name} → {cname}"] = bool(same and same[0]["holds"])
    for c in claims:
        c["controls"] = verdicts[id(c)]
        c["control_holds"] = any(verdicts[id(c)].values())
    return claims


def run_study(name: str, out: Path | None = None, progress: bool = True,
              horizon_s: float | None = None, max_episodes: int | None = None,
              contact: str | None = None, controls: bool = True, workers: int = 1,
              ray_address: str | None = None) -> dict:
    """Run every run of study ``name``; return (and save under ``out``) the report.

    The runs use the study's contact mode (the thesis's assumptions; ``contact`` overrides
    it); an ``"ideal"`` study also reports its claims in the physical mode (``"physical"``).
    Each claim is rerun with its controls (``controls=False`` skips them). ``horizon_s``
    overrides every run's simulated time and ``max_episodes`` caps multi-episode runs (both
    for quick checks; the claims are then about the shortened runs). ``workers`` > 1 runs the
    episodes on a process pool and ``ray_address`` as Ray tasks on that cluster
    (:func:`blindgrasp_gym.parallel.map_in_order`), each as the serial run runs it: the report
    is the serial one (timings aside)."""
    from ..progress import progress_bar

    study = STUDIES[name]
    mode = contact or study.contact
    bar = progress_bar(desc=name, unit="run", disable=not progress)
    results: dict[str, Any] = {}
    runner = _Runner(name, horizon_s, max_episodes, workers, ray_address, progress)
    runner.fetch([(run, m, None, True) for m in dict.fromkeys((mode, "physical"))
                  for run in study.runs])       # the physical mode's runs too, if not mode
    for run in study.runs:
        results[run.label] = runner(run, mode)
        bar.update()
    claims = (_with_controls(study, results, mode, runner, bar) if controls
              else study.claims(results))
    physical = None
    if mode != "physical":
        phys, errors = {}, {}
        for run in study.runs:
            try:
                phys[run.label] = runner(run, "physical")
            except RuntimeError as exc:     # e.g. no grasp of this object settles at reset
                errors[run.label] = str(exc)
            bar.update()
        if errors:
            why = "; ".join(f"{k}: {v}" for k, v in errors.items())
            physical = {"claims": [{"claim": c["claim"], "holds": False,
                                    "evidence": f"not run ({why})", "about": c["about"]}
                                   for c in claims], "errors": errors}
        else:
            physical = {"claims": study.claims(phys)}
        physical["runs"] = {label: _metrics(r) for label, r in phys.items()}
    bar.close()
    report = {
        "study": name,
        "section": study.section,
        "description": study.description,
        "contact": mode,
        "runs": [{"label": r.label, "controller": r.agent, "env": r.env_id,
                  "params": {"env": _env_kwargs(r, mode, None),
                             "agent": _agent_kwargs(r, mode),
                             "filter": None if r.filter is None else
                             {k: getattr(v, "label", repr(v)) if callable(v) else v
                              for k, v in r.filter.items()},
                             **({"ideal_stop": list(r.ideal_stop)} if mode == "ideal" else {})},
                  "metrics": _metrics(results[r.label])} for r in study.runs],
        "claims": claims,
        "physical": physical,
        "differences": "Simulated with MuJoCo (soft point contacts, 0.5 ms physics, 3 ms "
                       "zero-order-hold control; in the ideal mode, the study's ideal_env, e.g. "
                       "0.5 ms control for chapter 4) instead of ode45; grasp layouts and some "
                       "parameters are this package's (see docs/reproductions.md).",
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.json").write_text(json.dumps(report, indent=2))
        _plot(study, results, out / f"{name}.png")
    return report


def _metrics(r) -> dict:
    if isinstance(r, list):
        return {"summary": summarise(r), "episodes": [e.to_json() for e in r]}
    return r.to_json()


def _plot(study: Study, results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    single = {k: v for k, v in results.items() if not isinstance(v, list)}
    if not single:   # multi-episode study: failure rate and violation fraction per run
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.8))
        labels = list(results)
        fail = [np.mean([not e.success for e in results[k]]) for k in labels]
        viol = [np.sum([e.cost_steps for e in results[k]]) /
                max(1, np.sum([e.steps for e in results[k]])) for k in labels]
        ax[0].bar(labels, fail)
        ax[0].set_ylabel("grasp failure rate")
        ax[1].bar(labels, viol)
        ax[1].set_ylabel("fraction of steps with a violation")
        fig.suptitle(f"{study.name} ({study.section})")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return
    fig, ax = plt.subplots(4, 1, figsize=(8, 10.5), sharex=True)
    for i, (label, r) in enumerate(single.items()):
        t = r.trace["t"]
        color = f"C{i % 10}"
        end = "kept" if r.success else f"{r.failure} at {r.failure_time:.2f} s"
        name = f"{label} ({end})"
        beta, ideal = _required_friction(r)
        mu_r = r.friction
        # the ideal contact's β_req, inf where a contact would separate: drawn at 3 μ
        beta = np.minimum(beta.max(axis=1), 3 * mu_r) if len(beta) else np.zeros(0)
        series = (r.trace["e_p"], r.trace["e_gamma"], beta, r.trace["contact_margin"])
        for a, y in zip(ax, series):
            tt = t[:len(y)]
            a.plot(tt, y, color=color, label=name if a is ax[0] else None)
            if not r.success and len(y):
                # a run that failed at once is one point: the ✗ keeps it visible
                a.plot(tt[-1], y[-1], "x", color=color, ms=9, mew=2)
    mu = next(iter(single.values())).friction
    ax[2].axhline(mu, color="k", ls="--", lw=1, label=f"μ = {mu:g}")
    ax[2].axhspan(mu, max(mu * 1.1, ax[2].get_ylim()[1]), color="0.85", zorder=0,
                  label="grey: β ≥ μ, the contact slips")
    ax[3].axhspan(min(-0.1, ax[3].get_ylim()[0]), 0.0, color="0.85", zorder=0,
                  label="grey: a contact off the fingertip surface")
    ax[0].set_ylabel("position error\n‖e_p‖ [m]")
    ax[1].set_ylabel("orientation error\n‖e_γ‖ [rad]")
    ax[2].set_ylabel("required friction\nmax_i β_i = ‖f_t‖ / f_n" + (
        "\n(ideal: β_req of the holding\nforce, at most 3μ)" if ideal else ""))
    ax[3].set_ylabel("min fingertip margin [rad]\n(contact to the edge of\nthe fingertip workspace)")
    ax[3].set_xlabel("t [s]   (✗: the run ended with a failure there)")
    ax[0].set_title(f"{study.name} ({study.section})")
    ax[0].legend(fontsize=8)
    ax[2].legend(fontsize=8, loc="upper left")
    ax[3].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
