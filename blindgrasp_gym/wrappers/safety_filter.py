"""The chapter-6 grasp-constraint safety filter: a CBF quadratic program around any policy.

u* = argmin ‖u − u_nom‖²  s.t.  Â u ≥ b̂ + ν̂,  u_min ≤ u ≤ u_max                 (6.101)

with the rows
* no slip (6.81): Λ(μ̂') R_cp f̂_c(u) ≥ ε·1, the contact forces of the blind model being affine
  in u (6.79);
* joint limits (6.82)–(6.88): zeroing CBFs of relative degree two,
  h = q_max − q − δ_q (and q − q_min − δ_q), B = ḣ + α₁(h) − β_q, Ḃ + α₂(B) ≥ ν̂;
* contact location (6.89)–(6.98): the same on the fingertip coordinates ξ = (a, b) with the
  workspace −π/2 < a < π/2, −π < b < 0 of §6.5.1, margins δ_r, β_r. With the object surface
  locally flat (6.106) the contact on the hemisphere is where the object normal n_o meets it:
  ξ = φ(R_pfᵀ n_o), so ξ̇ and ξ̈ follow from the fingertip and object angular velocities and
  accelerations — the flat-object case of (6.93)–(6.96);
* torque bounds (6.99) as box constraints.

The hand terms come from the nominal hand model, the object terms from the blind model of
§6.4.2 (:mod:`blindgrasp_gym.wrappers.grasp_model`), contact points and normals from touch.
The QP solver (``FilterSettings.solver``: PIQP, the thesis configuration's; DAQP, warm-started
from the last active set; or GI, this package's dual active-set solver and the robust
configuration's where its compiled twin is built, else DAQP (:data:`ROBUST_SOLVE`);
:mod:`blindgrasp_gym.qp`) is called directly (setup once, update each step).
DAQP and GI give PIQP's torques and reports when PIQP is run to tight tolerances; at its
default ones PIQP stops up to ~1e-4 u_max from the optimum (``tests/test_qp_backends.py``). When the QP is not
solved, the inputs are not finite, or the optional Lipschitz check
‖u_k − u_{k−1}‖ ≤ a‖x_k − x_{k−1}‖ fails, the filter falls back to the chapter-5 GFO law holding
r = x_{k−1} (Remark 6.8) and says so.

Two named configurations (:data:`FILTER_CONFIGS`, ``config=``): ``"thesis"`` is the above with
§6.5.2's / §6.5.3's values; ``"robust"``, the default (:data:`DEFAULT_CONFIG`), adds measured
robustness — a no-slip margin from the measured force error, touch memory, an object-mass
observer, q̈ and ξ̇ corrections from the encoders and touch, a torque-rate bound, a relaxed QP
when infeasible and a fallback that keeps the rows (the least torque they allow)
(:data:`ROBUST_SETTINGS`; docs/safety_filter.md has the diagnosis and the ablation).
"""

from __future__ import annotations

import copy
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, NoReturn, SupportsFloat, cast
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

from ..agents.registry import AGENTS, make_agent
from ..agents import robust_pid
from ..grasp.fingertip_surface import flat_contact_coordinate_rates
from ..grasp.friction import (aligned_frames, contact_frames, friction_pyramid,
                              inscribed_pyramid_coefficient)
from ..models import tree_dynamics
from ..models.nominal import NominalHand
from ..models.tree_dynamics import TreeDynamics
from ..models.objects import object_spec
from .. import gi_qp
from ..qp import DenseQP, QPResult
from .cbf_rows import (MAX_FINGERS, MAX_JOINTS, MAX_PYRAMID_FACES, CompiledRobustTerms,
                       CompiledRows, load_robust_kernel, load_rows_kernel, settings_written,
                       unsupported)
from .cbf_rows import _writes as _settings_writes
from .grasp_model import BlindObjectModel, ObjectState, grasp_dynamics

# MuJoCo's functions the filter calls each step, looked up once
_mj_kinematics, _mj_comPos, _mj_comVel, _mj_rne = (mujoco.mj_kinematics, mujoco.mj_comPos,
                                                    mujoco.mj_comVel, mujoco.mj_rne)
_mj_jacSite, _mj_jacDot, _mj_crb = mujoco.mj_jacSite, mujoco.mj_jacDot, mujoco.mj_crb
_mj_factorM, _mj_solveM = mujoco.mj_factorM, mujoco.mj_solveM

__all__ = ["ClassK", "linear", "cubic", "FilterSettings", "DEPRECATED_NAMES", "HAND_FILTER_DEFAULTS", "ROBUST_SETTINGS", "ROBUST_SLIP_MARGIN",
           "FILTER_CONFIGS", "DEFAULT_CONFIG", "GraspConstraintFilter", "GraspSafetyFilter",
           "FilterReport", "BarrierValues"]


class ClassK:
    """An extended class-K function α(h) = k h (``"linear"``) or k h³ (``"cubic"``), with its
    derivative: a named, picklable value (the compiled rows read ``kind`` and ``k``)."""

    __slots__ = ("kind", "k")

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        settings_written()         # the compiled paths pack (kind, k) again

    def __init__(self, kind: str, k: float):
        if kind not in ("linear", "cubic"):
            raise ValueError(f"class-K kind {kind!r}: 'linear' or 'cubic'")
        self.kind, self.k = kind, k

    def __call__(self, h: Any) -> Any:
        return self.k * h if self.kind == "linear" else self.k * h ** 3

    def derivative(self, h: Any) -> Any:
        return self.k if self.kind == "linear" else 3 * self.k * h * h

    @property
    def label(self) -> str:
        return f"{self.kind}({self.k:g})"

    def __repr__(self) -> str:
        return self.label

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ClassK) and (self.kind, self.k) == (other.kind, other.k)

    def __hash__(self) -> int:
        return hash((self.kind, self.k))

    def __reduce__(self) -> tuple[Any, tuple[str, float]]:
        return ClassK, (self.kind, self.k)


def linear(k: float) -> ClassK:
    """α(h) = k h, an extended class-K function."""
    return ClassK("linear", k)


def cubic(k: float) -> ClassK:
    """α(h) = k h³, an extended class-K function."""
    return ClassK("cubic", k)


def _vec(alpha: Callable[[Any], Any], h: np.ndarray) -> np.ndarray:
    """α applied elementwise (vectorised when ``α`` accepts arrays, as linear/cubic do)."""
    if getattr(alpha, "label", None) is not None:
        return np.asarray(alpha(h), dtype=float)
    return np.array([alpha(v) for v in h], dtype=float)


def _vec_derivative(alpha: Callable[[Any], Any], h: np.ndarray) -> np.ndarray:
    d = getattr(alpha, "derivative", None)
    if d is not None and getattr(alpha, "label", None) is not None:
        return np.asarray(d(h), dtype=float) * np.ones_like(h)
    return np.array([_derivative(alpha, v) for v in h])


def _derivative(alpha: Callable[[float], float], h: float) -> float:
    d = getattr(alpha, "derivative", None)
    if d is not None:
        return float(d(h))
    eps = 1e-6 * max(1.0, abs(h))
    return (alpha(h + eps) - alpha(h - eps)) / (2 * eps)


def _pyramid_rows(Lambda: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """L = Λ R_cpᵀ per contact, (n, l_s, 3), from Λ (l_s, 3) and the contact frames R_cp
    (n, 3, 3): L[i, k, j] = (Λ[k, 0] R[i, j, 0] + Λ[k, 1] R[i, j, 1]) + Λ[k, 2] R[i, j, 2], each
    product and sum one IEEE operation in that order (what ``robust_pre_step`` in
    ``_cbf_rows.c`` computes, so both give the same bits)."""
    lam = Lambda[None, :, None, :]
    R = frames[:, None, :, :]
    return (lam[..., 0] * R[..., 0] + lam[..., 1] * R[..., 1]) + lam[..., 2] * R[..., 2]


def _rows_times_force(L: np.ndarray, f: np.ndarray) -> np.ndarray:
    """L f per contact, (n, l_s), from L (n, l_s, 3) and the forces f (n, 3):
    (L[i, k, 0] f[i, 0] + L[i, k, 1] f[i, 1]) + L[i, k, 2] f[i, 2] (``robust_pre_step``'s
    order)."""
    F = f[:, None, :]
    return (L[..., 0] * F[..., 0] + L[..., 1] * F[..., 1]) + L[..., 2] * F[..., 2]


def _dot3(a: Any, b: Any) -> float:
    """(a₀b₀ + a₁b₁) + a₂b₂ of two 3-vectors in Python floats (``robust_pre_step``'s
    order)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    return (a0 * float(b[0]) + a1 * float(b[1])) + a2 * float(b[2])


def _finite_sum(x: np.ndarray) -> bool:
    """A sum is finite only if every entry is (one reduction instead of isfinite + all)."""
    return math.isfinite(x.sum())


_PENDING = "(barrier values not made yet)"


class BarrierValues(dict):
    """{row name: (h, B)} of one filter step. The values are tuples of floats (immutable), so a
    deep copy is a plain copy — SB3's ``DummyVecEnv`` deep-copies every step's info, and copying
    ~50 tuples one by one cost more than the filter step itself; a copy of one not yet made
    is deferred too.

    Built lazily: :meth:`deferred` keeps the step's arrays of h and B (and the row names), and
    the ~50 tuples are made on first use (a read, iteration, ``len``, a copy or pickling), so a
    step whose report nobody reads does not pay for them."""

    __slots__ = ("_parts",)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._parts: list[tuple[Any, np.ndarray, Any]] | None = None

    @classmethod
    def deferred(cls, names: list[str], h: np.ndarray, B: np.ndarray) -> BarrierValues:
        """{names[k]: (h[k], B[k])}, made when first used (``h``, ``B`` are not changed
        after)."""
        out = dict.__new__(cls)      # what cls() makes, without the Python-level __init__
        out._parts = [(names, h, B)]
        # a placeholder until made, so that code reading the dict's C storage directly sees it
        # is not empty (the json encoder then asks .items(), which makes it)
        dict.__setitem__(out, _PENDING, None)
        return out

    def defer(self, names: list[str], h: np.ndarray, B: Any) -> None:
        """Add {names[k]: (h[k], B[k])} (``B`` an array or a tuple), when first used."""
        if self._parts is None:
            if dict.__len__(self):              # already made (or a plain dict): add now
                self._parts = [(names, h, B)]
                self._fill()
                return
            self._parts = []
            dict.__setitem__(self, _PENDING, None)
        self._parts.append((names, h, B))

    def _fill(self) -> None:
        parts = self._parts
        if parts is not None:
            self._parts = None
            dict.pop(self, _PENDING, None)
            for names, h, B in parts:
                if isinstance(h, _SlipMargin):
                    h = h()
                dict.update(self, zip(names, zip(h.tolist(), B if isinstance(B, tuple)
                                                 else B.tolist())))

    def __eq__(self, other: object) -> bool:
        self._fill()
        if isinstance(other, BarrierValues):
            other._fill()
        return dict.__eq__(self, other)

    def __ne__(self, other: object) -> bool:
        return not self == other

    def __deepcopy__(self, memo: dict[int, Any]) -> BarrierValues:
        return self.__copy__()

    def __copy__(self) -> BarrierValues:
        """A copy; one not yet made stays deferred, sharing the step's arrays (which nothing
        changes after :meth:`deferred` and :meth:`defer`), so SB3's per-step deep copy of
        the info does not make the ~50 tuples either."""
        parts = self._parts
        if parts is not None:
            out = dict.__new__(BarrierValues)
            out._parts = list(parts)
            dict.__setitem__(out, _PENDING, None)
            return out
        out = dict.__new__(BarrierValues)        # made: the entries, past the read wrappers
        out._parts = None
        dict.update(out, dict.items(self))
        return out

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled deferred: the row names as one string and h, B as two arrays, not ~50
        (name, (h, B)) entries (a vector env's workers pickle every step's info: the entries
        took ~40 of the report's ~46 µs to pickle and half its bytes); made on first use
        after unpickling, the same entries."""
        parts = self._parts
        if parts is None:
            return BarrierValues, (dict(self),)
        hs, Bs = [], []
        for _, h, B in parts:
            hs.append(h() if isinstance(h, _SlipMargin) else h)
            Bs.append(np.asarray(B, dtype=float))
        return _barriers_from, (_joined_names([p[0] for p in parts]), np.concatenate(hs),
                                np.concatenate(Bs))


#: the row names of a report's barrier values joined for pickling, by the ids of their lists
#: (a filter's own lists, which it keeps): {ids: (the lists, the string)}
_JOINED: dict[tuple[int, ...], tuple[list[list[str]], str]] = {}
_NAME_SEPARATOR = "\x1f"


def _joined_names(names: list[list[str]]) -> str:
    key = tuple(map(id, names))
    hit = _JOINED.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], names)):
        return hit[1]
    if len(_JOINED) > 256:
        _JOINED.clear()
    joined = _NAME_SEPARATOR.join(n for part in names for n in part)
    _JOINED[key] = (names, joined)
    return joined


def _barriers_from(joined: str, h: np.ndarray, B: np.ndarray) -> BarrierValues:
    """A pickled :class:`BarrierValues` back, deferred."""
    return BarrierValues.deferred(joined.split(_NAME_SEPARATOR) if joined else [], h, B)


class FilterReport(dict):
    """One filter step's report (:meth:`GraspConstraintFilter.solve`, ``info["safety_filter"]``):
    a plain dict of its keys, whose deep copy copies what can change (arrays, lists) and shares
    what cannot (numbers, strings, ``None``; :class:`BarrierValues` copies itself). SB3's
    ``DummyVecEnv`` deep-copies every step's info: ``copy.deepcopy`` of the same report as a
    plain dict took ~8 µs (1.7 µs per array, 2.4 µs for the list of active row names), this
    ~4 µs, measured side by side. Any other value is deep-copied as ``copy.deepcopy`` would."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any]) -> FilterReport:
        out = FilterReport()
        memo[id(self)] = out
        for k, v in dict.items(self):
            t = type(v)
            if t in _SHARED:
                pass
            elif t is np.ndarray and v.dtype != object:
                v = v.copy()
            elif t is BarrierValues:
                v = v.__copy__()              # (its deep copy: the values are immutable)
            elif t is list:
                v = [x if type(x) in _SHARED else copy.deepcopy(x, memo) for x in v]
            else:
                v = copy.deepcopy(v, memo)
            dict.__setitem__(out, k, v)
        return out


#: the immutable value types a :class:`FilterReport`'s deep copy shares
_SHARED = frozenset({bool, int, float, str, type(None)})


class _SlipMargin:
    """The no-slip rows' predicted pyramid margin at u, the slack A u − b̂ where the finger
    touches and NaN where not, computed when the report's barrier values are first read."""

    __slots__ = ("touch", "l_s", "slack")

    def __init__(self, touch: np.ndarray, l_s: int, slack: np.ndarray) -> None:
        self.touch, self.l_s, self.slack = touch, l_s, slack

    def __call__(self) -> np.ndarray:
        return np.where(np.repeat(self.touch, self.l_s), self.slack, math.nan)


def _filled(name: str) -> Callable[..., Any]:
    method = getattr(dict, name)

    def call(self: BarrierValues, *args: Any, **kwargs: Any) -> Any:
        self._fill()
        return method(self, *args, **kwargs)
    call.__name__ = name
    call.__doc__ = method.__doc__
    return call


for _name in ("__getitem__", "__contains__", "__iter__", "__len__", "__repr__", "__or__", "__ror__", "__ior__", "__reversed__", "__setitem__",
              "__delitem__", "keys", "values", "items", "get", "copy", "update", "setdefault",
              "pop", "popitem", "clear"):
    setattr(BarrierValues, _name, _filled(_name))
BarrierValues.__hash__ = None  # type: ignore[assignment]


@dataclass
class FilterSettings:
    """Margins and gains. The dataclass defaults are §6.5.2's (Hand Model 1, blind nominal) with
    every robustness ingredient off; :meth:`for_hand` gives a named configuration for a hand
    (``"thesis"``: §6.5.3's values on the real-scale Allegro; ``"robust"``: the default).
    :meth:`validate` checks every value."""

    mu_hat: float = 0.9              # friction guess μ̂ (inscribed 4-sided pyramid)
    l_s: int = 4
    pyramid_align: bool = False      # turn each pyramid so an edge lies along the touched force
    pyramid_align_s: float = 0.1     # ... low-passed with this time constant (s; 0: this step's)
    slip_margin: float = 0.03        # no-slip margin ε of (6.81) (N)
    joint_margin: float = 0.1        # joint-limit margin δ_q of (6.82)–(6.84) (rad)
    joint_rate_margin: float = 0.05  # joint-limit rate margin β_q of (6.84) (rad/s)
    tip_margin: float = 0.1          # fingertip-workspace margin δ_r of (6.89)–(6.91) (rad)
    tip_rate_margin: float = 1.0     # fingertip-workspace rate margin β_r of (6.91) (rad/s)
    nu: float = 0.00011              # sampling margin ν̂ (6.101)
    alpha1: Callable = field(default_factory=lambda: linear(2.0))
    alpha2: Callable = field(default_factory=lambda: cubic(1.0))
    object_mass: float | None = None     # m̂_o (kg); None: the hand's default object
    object_size: tuple | None = None     # (ĥ, ŵ, d̂) (m) of the cuboid inertia (6.103)
    joint_damping: float | None = None   # β̂ of τ̂_e = −β̂ q̇; None: the env's
    lipschitz: float | None = None       # a of Remark 6.8; None: no check
    exact: bool = False                  # privileged exact object model from info (§6.5.1)
    solver: str = "piqp"                 # QP backend: "piqp", "daqp", "gi" or "qpsolvers:NAME"
    # --- robustness ingredients beyond the thesis (all off in the thesis configuration) ---
    margin_gain: float = 0.0             # κ: no-slip margin grows by κ × measured prediction error
    margin_decay_s: float = 0.3          # time constant of that error's envelope (s)
    touch_hold_s: float = 0.0            # keep a fingertip's rows through a loss of touch (s)
    rate_limit: float | None = None      # max |u_k − u_{k−1}| per control step, × u_max
    measured_rates: bool = False         # contact-location rows also with touch's measured ξ̇
    joint_observer: float = 0.0          # gain (0–1) of the joint-acceleration bias observer
    location_observer: float = 0.0       # gain (0–1) of the contact-location ḧ bias observer
    rolling_observer: float = 0.0        # gain (0–1) of that observer measured by the joints
    rolling_observer_h: float | None = None  # it loosens only rows with h ≥ this (rad); None: all
    rolling_observer_rest: float | None = None  # ... and only while every |q̇| < this (rad/s)
    relax: float | None = None           # ρ: an infeasible QP is softened, not the GFO fallback
    relax_slip_weight: float = 10.0      # w of the no-slip rows' slack in that QP (CBF rows: 1)
    mass_observer_s: float = 0.0         # τ of the object-mass estimate from touch (0: off)
    moment_observer_s: float = 0.0       # τ of the object's external moment from touch (0: off)
    fallback: str = "gfo"                # "gfo" (Remark 6.8) or "rows" (the rows around u = 0)
    skip_feasible: bool = False          # u = u_nom exactly, no solve, when u_nom meets every row
    backup: str | None = None            # agent that replaces u_nom while a trigger holds (simplex)
    backup_trigger: float = 0.0          # a contact-location barrier h below this triggers (rad)
    backup_hold_s: float = 0.5           # the backup stays on this long after the last trigger (s)
    backup_kwargs: dict | None = None    # keyword arguments of the backup agent (None: its defaults)
    normal_force_max: float | None = None  # ceiling on each contact's predicted normal force (N)
    workspace_radius: float | None = None  # p̂_a stays this much nearer r than ‖p̂_a − r‖ at reset (m)
    workspace_gains: tuple = (2.0, 10.0)   # its linear class-K gains k₁, k₂ (1/s)
    backup_release: int = 0              # also trigger when the rate limit was released on this
    #                                      many of the last 10 steps (0: off)
    report_barriers: bool = True         # the report's barrier values (False: an empty dict)
    config: str = "thesis"               # the name of the configuration these came from

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        settings_written()         # what the filter packs from the settings is packed again

    def validate(self) -> FilterSettings:
        """Raise ``ValueError`` naming the first bad setting (and what it accepts)."""
        def bad(name: str, what: str) -> NoReturn:
            raise ValueError(f"safety-filter setting {name}={getattr(self, name)!r}: must be "
                             f"{what}")
        for name in ("mu_hat", "margin_decay_s", "relax_slip_weight"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "a finite number > 0")
        for name in ("joint_observer", "location_observer", "rolling_observer"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                bad(name, "a gain in [0, 1] (0: off)")
        v = self.rolling_observer_h
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            bad("rolling_observer_h", "None (the observer loosens every row) or a finite "
                "barrier value h in rad (it loosens only rows with h at least that)")
        v = self.rolling_observer_rest
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            bad("rolling_observer_rest", "None (the observer loosens rows whatever the joints "
                "do) or a joint speed > 0 in rad/s (it loosens rows only while every joint "
                "moves slower than that)")
        for name in ("slip_margin", "joint_margin", "joint_rate_margin", "tip_margin",
                     "tip_rate_margin", "nu", "margin_gain",
                     "touch_hold_s", "mass_observer_s", "moment_observer_s",
                     "pyramid_align_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                bad(name, "a finite number ≥ 0")
        if not (isinstance(self.l_s, int) and self.l_s >= 3):
            bad("l_s", "an integer ≥ 3 (pyramid faces)")
        if self.rate_limit is not None and not (
                isinstance(self.rate_limit, (int, float)) and 0 < self.rate_limit <= 2):
            bad("rate_limit", "None (off) or a fraction of u_max per step in (0, 2]")
        for name in ("measured_rates", "exact", "skip_feasible", "pyramid_align",
                     "report_barriers"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "True or False")
        if self.fallback not in ("gfo", "rows"):
            bad("fallback", "'gfo' (the chapter-5 GFO, Remark 6.8) or 'rows' (the filter's own "
                            "rows around zero torque)")
        if self.relax is not None and not (isinstance(self.relax, (int, float))
                                           and math.isfinite(self.relax) and self.relax > 0):
            bad("relax", "None (off: the GFO fallback) or a slack weight > 0")
        if self.lipschitz is not None and not (
                isinstance(self.lipschitz, (int, float)) and self.lipschitz > 0):
            bad("lipschitz", "None (off) or a number > 0")
        if not (isinstance(self.solver, str) and self.solver):
            bad("solver", "a QP solver name: 'piqp', 'daqp', 'gi' or 'qpsolvers:NAME'")
        if self.object_mass is not None and not self.object_mass > 0:
            bad("object_mass", "None (the hand's default object) or a mass > 0 kg")
        if self.backup is not None:
            if self.backup not in AGENTS:
                bad("backup", f"None (off) or an agent name: {', '.join(sorted(AGENTS))}")
        if self.backup_kwargs is not None and not (
                isinstance(self.backup_kwargs, dict)
                and all(isinstance(k, str) for k in self.backup_kwargs)):
            bad("backup_kwargs", "None or a dict of the backup agent's keyword arguments, "
                                 "e.g. {'error_limit': [0.005, 0.05]} for robust-pid")
        if not (isinstance(self.backup_trigger, (int, float))
                and math.isfinite(self.backup_trigger)):
            bad("backup_trigger", "a finite barrier value (rad; 0: at the margin δ_r)")
        if not (isinstance(self.backup_release, int) and 0 <= self.backup_release <= 10):
            bad("backup_release", "an integer in 0–10 (0: off; k: the rate limit released on k "
                                  "of the last 10 steps triggers the backup)")
        if not (isinstance(self.backup_hold_s, (int, float))
                and math.isfinite(self.backup_hold_s) and self.backup_hold_s > 0):
            bad("backup_hold_s", "a finite time > 0 s")
        if self.normal_force_max is not None and not (
                isinstance(self.normal_force_max, (int, float))
                and math.isfinite(self.normal_force_max)
                and self.normal_force_max > self.slip_margin / self.mu_hat):
            bad("normal_force_max", "None (off) or a force in N above slip_margin / mu_hat "
                                    "(the least normal force the no-slip rows allow)")
        if self.workspace_radius is not None and not (
                isinstance(self.workspace_radius, (int, float))
                and math.isfinite(self.workspace_radius) and self.workspace_radius > 0):
            bad("workspace_radius", "None (off) or a distance > 0 in m (how much farther from "
                                    "the reference than at reset the fingertip centroid may go)")
        g = self.workspace_gains
        if not (isinstance(g, (tuple, list)) and len(g) == 2
                and all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in g)):
            bad("workspace_gains", "(k1, k2), two finite gains > 0 in 1/s (the workspace row's "
                                   "B = ḣ + k1 h, Ḃ + k2 B ≥ ν̂)")
        return self

    @classmethod
    def for_hand(cls, hand: str, config: str = "robust") -> FilterSettings:
        """The settings of configuration ``config`` for ``hand`` (a hand name):

        * ``"thesis"`` — §6.5.2's values, and §6.5.3's hardware values on the real-scale
          Allegro (:data:`HAND_FILTER_DEFAULTS`); what the ``ch6-*`` studies use;
        * ``"robust"`` (the product default) — the thesis rows plus the ingredients of
          :data:`ROBUST_SETTINGS` (``docs/safety_filter.md`` has the evidence for each).
        """
        if config not in FILTER_CONFIGS:
            raise ValueError(f"unknown safety-filter configuration {config!r}; choose one of "
                             f"{sorted(FILTER_CONFIGS)}")
        factory = HAND_FILTER_DEFAULTS.get(hand)
        s = cls(**factory()) if factory is not None else cls()
        for k, v in FILTER_CONFIGS[config](hand).items():
            setattr(s, k, v)
        s.config = config
        return s


#: Old setting names (kept working, with a DeprecationWarning) → their names now. The env's
#: set-point change Δr is ``delta_r`` and robust-pid's ε (4.43) is ``eps``: these were the same
#: words for the filter's δ_r and ε.
DEPRECATED_NAMES = {"eps": "slip_margin", "delta_q": "joint_margin",
                    "beta_q": "joint_rate_margin", "delta_r": "tip_margin",
                    "beta_r": "tip_rate_margin"}


def _renamed(settings: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in settings.items():
        if k in DEPRECATED_NAMES:
            new = DEPRECATED_NAMES[k]
            warnings.warn(f"safety-filter setting {k!r} is now {new!r}; the old name will be "
                          "removed", DeprecationWarning, stacklevel=3)
            if new in settings:
                raise TypeError(f"safety-filter settings {k!r} and {new!r} are the same setting; "
                                f"pass {new!r} only")
            k = new
        out[k] = v
    return out


def _alias(old: str, new: str) -> property:
    def get(self: FilterSettings) -> Any:
        warnings.warn(f"FilterSettings.{old} is now .{new}", DeprecationWarning, stacklevel=2)
        return getattr(self, new)

    def set_(self: FilterSettings, value: Any) -> None:
        warnings.warn(f"FilterSettings.{old} is now .{new}", DeprecationWarning, stacklevel=2)
        setattr(self, new, value)
    return property(get, set_, doc=f"Deprecated name of :attr:`{new}`.")


_dataclass_init = FilterSettings.__init__


def _init_with_old_names(self: FilterSettings, *args: Any, **kwargs: Any) -> None:
    _dataclass_init(self, *args, **_renamed(kwargs))


_init_with_old_names.__doc__ = _dataclass_init.__doc__
FilterSettings.__init__ = _init_with_old_names  # type: ignore[method-assign]
for _old, _new in DEPRECATED_NAMES.items():
    setattr(FilterSettings, _old, _alias(_old, _new))


# Per-hand defaults. The real-scale Allegro takes the §6.5.3 hardware values: ν̂ = 0.01,
# ε = 0.15 N, δ_r = 0.10 rad, β_r = 0.10 rad/s, δ_q = 0.05 rad, β_q = 0.10 rad/s, α₁(h) = 3.3 h,
# α₂(h) = 10 h³, μ̂ = 1.06 and a nominal cube of 0.04 m and 0.05 kg. §6.5.2's (Hand Model 1)
# ask the Allegro's light links for joint accelerations of a few mrad/s² towards a limit 0.2 rad
# away, and the filter starves the grasp of squeeze (the index fingertip lets go at once).
HAND_FILTER_DEFAULTS: dict[str, Callable[[], dict[str, Any]]] = {
    "Allegro": lambda: dict(nu=0.01, slip_margin=0.15, tip_margin=0.10, tip_rate_margin=0.10,
                            joint_margin=0.05, joint_rate_margin=0.10, alpha1=linear(3.3),
                            alpha2=cubic(10.0), mu_hat=1.06,
                            object_mass=0.05, object_size=(0.04, 0.04, 0.04)),
}


def _robust(hand: str) -> dict[str, Any]:
    """The product default's additions to the thesis rows (docs/safety_filter.md). The object
    guess is the hand's default object on every hand (the thesis's §6.5.3 hardware guess,
    a 0.05 kg, 0.04 m cube, is 2.5× the mass of the real-scale Allegro's objects). The friction
    guess is the lower end of the friction ``randomize=True`` draws: Assumption 5.10 asks for
    μ̂ ≤ μ, which the thesis's μ̂ = 0.9 (1.06 on the Allegro) breaks for a third of them. The
    class-K functions are α₁(h) = 2 h (§6.5.2) and α₂(h) = 10 h³ (§6.5.3) on every hand:
    §6.5.2's α₂ = h³ with β_r = 1 rad/s allows a contact ~1 rad/s² of rolling acceleration
    even 1 rad from the edge, and the filter rewrites 80–90 % of the robust PID's torque;
    §6.5.3's α₁ = 3.3 h lets hostile policies approach the limits faster (more grasps lost on
    Allegro10x, docs/safety_filter.md). The workspace row keeps the fingertip centroid
    within :data:`WORKSPACE_RADIUS` × the hand's length scale of where it started, relative to
    the reference (3 mm on the real-scale Allegro, 3 cm on the others). The no-slip margin ε
    is :data:`ROBUST_SLIP_MARGIN`'s where it names the hand (the real-scale Allegro: half of
    §6.5.3's 0.15 N), else the thesis's (§6.5.2's 0.03 N)."""
    from ..envs.blind_grasp import RANDOM_FRICTION
    from ..models.hands import hand_spec

    eps = {"slip_margin": ROBUST_SLIP_MARGIN[hand]} if hand in ROBUST_SLIP_MARGIN else {}
    return {**ROBUST_SETTINGS, **ROBUST_SOLVE, "object_mass": None, "object_size": None,
            "mu_hat": RANDOM_FRICTION[0], "alpha1": linear(2.0), "alpha2": cubic(10.0),
            "workspace_radius": WORKSPACE_RADIUS * hand_spec(hand).length_scale,
            "workspace_gains": WORKSPACE_GAINS, **eps}


#: The product default's no-slip margin ε (N) of (6.81) where it is not the thesis's. On the
#: real-scale Allegro §6.5.3's 0.15 N (a hardware value, with no measured error envelope beside
#: it) took a quarter to a third of the robust PID's correction: with the envelope's ε + κE_i,
#: 0.075 N (chosen from 0.03 / 0.075 / 0.15 on tuning seeds 100–107) lowered its mean
#: correction on the held-out and fresh seeds and lost no grasp; 0.03 N left a 13 g cube a grip
#: below its weight under zero torque and lost it (docs/safety_filter.md §5).
ROBUST_SLIP_MARGIN: dict[str, float] = {"Allegro": 0.075}


#: The product default's ``workspace_radius`` in units of the hand's length scale (m), and the
#: row's gains (k₁, k₂) in 1/s (docs/safety_filter.md §1 item 9: tuned on seeds 3000–3007).
WORKSPACE_RADIUS = 0.03
WORKSPACE_GAINS = (5.0, 50.0)


#: The robustness ingredients of the product default, each a named setting of
#: :class:`FilterSettings`; ``benchmarks/bench_filter_robustness.py --ablation`` turns each off.
ROBUST_SETTINGS: dict[str, Any] = dict(margin_gain=1.0, margin_decay_s=0.3, touch_hold_s=0.1,
                                       rate_limit=0.02, measured_rates=True,
                                       joint_observer=0.2, relax=1e4, mass_observer_s=0.2,
                                       moment_observer_s=0.2,
                                       fallback="rows", backup="robust-pid", backup_release=4,
                                       backup_hold_s=0.01, pyramid_align=True,
                                       pyramid_align_s=0.1)
# backup_hold_s: 0.1 s before; on the tuning seeds (100–139) every hold from one step to
# 0.1 s kept every grasp on every hand, and the backup's share of the Allegro's steps under
# `random` fell 23.6 → 6.8 % at 0.01 s (docs/safety_filter.md §1 item 7, §3)
#: How the product default solves its QP (not robustness ingredients, so not in the ablation):
#: GI, this package's dual active-set solver (:mod:`blindgrasp_gym.gi_qp`: the exact optimum,
#: cold from u_nom; on these QPs 8–20 % less per filter step than DAQP warm-started, which was
#: the default before and is 3–8× faster than PIQP's interior point; README, "Safety-filter
#: speed"), and no solve at all when u_nom already meets every row. GI only where its compiled
#: twin is built: its NumPy reference (for the tests) costs ~0.2 ms a step more, ~2.5 ms at the
#: p99, which a 3 ms hardware loop cannot carry, so without the extension (or with
#: ``BLINDGRASP_PURE_PYTHON``) the default solves with DAQP, whose torques are GI's to ~1e-10
#: u_max. The thesis configuration keeps PIQP and always solves, so its studies reproduce
#: unchanged.
ROBUST_SOLVE: dict[str, Any] = dict(solver="gi" if gi_qp.compiled() is not None else "daqp",
                                    skip_feasible=True)

#: Named filter configurations: ``thesis`` (the §6.5.2 / §6.5.3 values) and ``robust``.
FILTER_CONFIGS: dict[str, Callable[[str], dict[str, Any]]] = {
    "thesis": lambda hand: {},
    "robust": _robust,
}
DEFAULT_CONFIG = "robust"


class GraspConstraintFilter:
    """``solve(obs, u_nom) -> (u, report)`` for one BlindGrasp environment (no Gymnasium needed
    at run time: the env only provides the layout and the hand description).

    The rows are built by the compiled kernel (:mod:`.cbf_rows`) when it is built and applies
    (blind model, built-in α); otherwise by the NumPy reference :meth:`constraints_reference`.
    :attr:`backend` says which.
    """

    def __init__(self, env: gym.Env, settings: FilterSettings | None = None,
                 **overrides: Any) -> None:
        base: Any = env.unwrapped           # a BlindGrasp env (or the hardware env)
        config = overrides.pop("config", DEFAULT_CONFIG)
        s = settings or FilterSettings.for_hand(base.hand.name, config)
        for k, v in _renamed(overrides).items():
            if k not in FilterSettings.__dataclass_fields__:
                raise TypeError(f"unknown safety-filter setting {k!r}; accepted: "
                                f"{sorted(FilterSettings.__dataclass_fields__)}")
            setattr(s, k, v)
        self.settings = s.validate()
        self.control_dt = float(base.control_dt)
        #: robustness ingredients switched off for this env, with the reason
        self.disabled: dict[str, str] = {}
        if not getattr(base, "force_sensing", True):
            for name, off in (("margin_gain", 0.0), ("mass_observer_s", 0.0),
                              ("moment_observer_s", 0.0)):
                if getattr(s, name):
                    setattr(s, name, off)
                    self.disabled[name] = ("the environment's touch measures no force (emulated "
                                           "tactile sensing): off")
            # the default's smaller ε (ROBUST_SLIP_MARGIN) rests on the measured error
            # envelope beside it, which is off here: the thesis's ε, unless one was asked for
            hand_eps = ROBUST_SLIP_MARGIN.get(base.hand.name)
            asked = any(DEPRECATED_NAMES.get(k, k) == "slip_margin" for k in overrides)
            if (settings is None and config == "robust" and not asked
                    and hand_eps is not None and s.slip_margin == hand_eps):
                s.slip_margin = FilterSettings.for_hand(base.hand.name, "thesis").slip_margin
                self.disabled["slip_margin"] = (
                    f"{hand_eps} N rests on the force-error envelope (margin_gain), which is off "
                    f"without force sensing: the thesis's {s.slip_margin} N")
        if not base.tactile:
            raise ValueError("the safety filter needs touch (contact points and normals): make "
                             "the environment with tactile=True")
        self.layout = base.obs_layout
        self.hand = base.hand
        self.fingers = list(base.fingers)
        self.n, self.m = len(self.fingers), base.n_joints
        self.u_max = float(base.u_max)
        self.q_min, self.q_max = base.q_min.copy(), base.q_max.copy()
        self.radii = base.radii.copy()
        self.order = list(self.hand.frame_order)
        self.gravity = base.options.gravity * np.asarray(self.hand.gravity_dir, dtype=float)
        default = object_spec(self.hand.default_object)
        self.object = BlindObjectModel(
            mass=float(s.object_mass if s.object_mass is not None else default.mass),
            size=tuple(s.object_size if s.object_size is not None else 2 * default.half_extent()))
        self.mass_guess = self.object.mass
        self.damping = float(base.options.joint_damping if s.joint_damping is None
                             else s.joint_damping)
        self.nominal = NominalHand(self.hand, options=base.options)
        # The blind model (6.78) takes the hand's C(q, q̇) q̇ alone (the bias force less
        # gravity: the links' gravity is compensated). This model is the filter's own, so it
        # is built without gravity: its bias force is C q̇ at once (one MuJoCo pass fewer a
        # step), and its gravity_torque() is zero. The thesis configuration keeps gravity and
        # subtracts it (C q̇ = bias − gravity, as before), so that its published studies'
        # torques stay the same bits.
        self._gravity_free = s.config != "thesis"
        if self._gravity_free:
            self.nominal.model.opt.gravity[:] = 0.0
        self.mu_lin = inscribed_pyramid_coefficient(s.mu_hat, s.l_s)
        self.Lambda = friction_pyramid(self.mu_lin, s.l_s)
        # (cos, sin)(π / l_s): where pyramid_align puts an edge (aligned_frames)
        self._turn = (math.cos(math.pi / s.l_s), math.sin(math.pi / s.l_s))
        self.n_slip = s.l_s * self.n
        #: the rows of (6.81)–(6.98) (what the compiled kernel builds), then the normal-force
        #: ceiling's one row per finger when ``normal_force_max`` is set
        self.n_core = self.n_slip + 2 * self.m + 4 * self.n
        self.n_ceiling = self.n if s.normal_force_max is not None else 0
        self.n_workspace = 1 if s.workspace_radius is not None else 0
        self.n_extra = self.n_ceiling + self.n_workspace     # rows after the thesis's
        self.rows = self.n_core + self.n_extra
        # min ‖u − u_nom‖² = ½ uᵀ(2I)u − 2 u_nomᵀ u; rows Â u ≥ b̂; torque bounds as PIQP's box.
        # The torque bounds change each step under the rate limit, so they are sent each solve.
        self.qp = DenseQP(self.m, 0, self.rows, solver=s.solver,
                          constant=("P", "A", "b", "h_u"), duals=False)
        self._qp_P, self._qp_A, self._qp_b = 2.0 * np.eye(self.m), np.zeros((0, self.m)), np.zeros(0)
        self._qp_hu = np.full(self.rows, np.inf)
        self._qp_xl, self._qp_xu = np.full(self.m, -self.u_max), np.full(self.m, self.u_max)
        self._relaxed_qp: DenseQP | None = None
        self._relaxed_key: tuple[Any, float] | None = None   # (ρ, w) its constant P was made of
        self._relaxed_soft_wanted = True   # relaxed_soft: DAQP's soft rows where DAQP relaxes
        self._relaxed_soft = False         # whether the solver made is that
        if s.relax is not None:
            self._relaxed_setup()     # (its solver set up now, not at a first relaxed step)
        self.fallback_policy = make_agent("gfo", env)     # per-hand gains (registry)
        self.backup_policy = None
        if s.backup is not None:
            try:
                self.backup_policy = make_agent(s.backup, env, **(s.backup_kwargs or {}))
            except TypeError as exc:
                raise ValueError(f"safety-filter setting backup_kwargs={s.backup_kwargs!r}: "
                                 f"not keyword arguments of the {s.backup!r} agent ({exc})"
                                 ) from exc
        self._backup_steps = max(1, int(round(s.backup_hold_s / self.control_dt)))
        self._backup_terms: tuple[Any, bool] = (None, False)   # _backup_takes_terms' decision
        self.names = ([f"slip/{f}/{j}" for f in self.fingers for j in range(s.l_s)]
                      + [f"q_max/{j}" for j in base.joint_names]
                      + [f"q_min/{j}" for j in base.joint_names]
                      + [f"{k}/{f}" for f in self.fingers
                         for k in ("a_min", "a_max", "b_min", "b_max")]
                      + [f"f_max/{f}" for f in self.fingers][:self.n_ceiling]
                      + ["workspace/centroid"][:self.n_workspace])
        lay = self.layout

        def idx(key: str) -> np.ndarray:
            sl = lay[key]
            return np.arange(sl.start, sl.stop)

        self._iq, self._iqd = idx("q"), idx("qdot")
        if self.n_workspace and "r" not in lay:
            raise ValueError("safety-filter setting workspace_radius="
                             f"{s.workspace_radius!r}: needs the task's reference r in the "
                             "observation; this env has none (use workspace_radius=None)")
        self._ir = idx("r") if "r" in lay else np.arange(0)
        # the reference's position r_p, as a slice (a view of the observation)
        self._sr3 = slice(lay["r"].start, lay["r"].start + 3) if "r" in lay else slice(0, 0)
        self._icontact = np.array([idx(f"{f}/contact")[0] for f in self.fingers])
        self._ilocation = np.stack([idx(f"{f}/location") for f in self.fingers])
        self._inormal = np.stack([idx(f"{f}/normal") for f in self.fingers])
        self._ixi = np.stack([idx(f"{f}/xi") for f in self.fingers])
        self._sq, self._sqd, self._sx = lay["q"], lay["qdot"], lay["x"]
        # contact flags, locations, normals, ξ and forces of every finger, in that order (one
        # gather)
        self._iforce = np.stack([idx(f"{f}/force") for f in self.fingers])
        self._igather = np.concatenate([self._icontact, self._ilocation.ravel(),
                                        self._inormal.ravel(), self._ixi.ravel(),
                                        self._iforce.ravel()])
        # the moment observer's measurement of this step: (τ, 1.0 where every finger touches
        # with a force), written by the rows; its last step's is _moment_last (reset())
        self._moment_meas = np.zeros(4)
        self._rows_obs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._ez = np.array([0.0, 0.0, 1.0])      # a unit normal for rows that are off
        # what touch memory restores: the contact flag, location, ξ and normal of each finger
        self._itouchrow = np.concatenate([self._icontact[:, None], self._ilocation, self._ixi,
                                          self._inormal], axis=1)
        self._joint_sign = np.concatenate([np.full(self.m, -1.0), np.full(self.m, 1.0)])
        self._joint_bound = np.concatenate([self.q_max, self.q_min])
        # the fingertip workspace −π/2 < a < π/2, −π < b < 0 of §6.5.1 as ±ξ_k + offset > 0
        self._xi_component = np.array([0, 0, 1, 1])
        self._xi_sign = np.array([1.0, -1.0, 1.0, -1.0])
        self._loc_sign = np.tile(self._xi_sign, self.n)     # per location row
        self._xi_offset = np.array([math.pi / 2, math.pi / 2, math.pi, 0.0])
        self._cbf_names = self.names[self.n_slip:self.n_core]
        self._ceiling_names = self.names[self.n_core:self.n_core + self.n_ceiling]
        self._workspace_names = self.names[self.n_core + self.n_ceiling:]
        self._ceiling_nan = (math.nan,) * self.n_ceiling
        self._slip_names = self.names[:self.n_slip]
        self._slip_nan = (math.nan,) * self.n_slip
        self._nominal_buffers: tuple[Any, ...] | None = None
        self._gg: tuple[Any, float] = (None, 0.0)   # (gravity, ‖gravity‖²) of the mass observer
        self._plan: tuple[Any, ...] = (-1,)   # made by _step_plan on the first step
        self._fuse_qp = True
        # the nominal terms by the compiled twin of the MuJoCo calls (models.tree_dynamics),
        # in the product default; the thesis configuration keeps MuJoCo's calls, so that its
        # studies' torques stay the same bits
        self._nominal_twin = self._gravity_free
        robust = load_robust_kernel()
        #: the robustness ingredients' compiled path (None: the NumPy reference methods)
        self._robust = (CompiledRobustTerms(robust, n=self.n, m=self.m, l_s=s.l_s,
                                            n_obs=int(getattr(base, "obs_size", None)
                                                      or base.observation_space.shape[0]), icontact=self._icontact,
                                            itouchrow=self._itouchrow, iforce=self._iforce,
                                            names=self.names)
                        if robust is not None and self.n <= MAX_FINGERS and self.m <= MAX_JOINTS
                        and s.l_s <= MAX_PYRAMID_FACES else None)
        self._site_ids = np.asarray(self.nominal.site_ids)
        kernel, self.backend_reason = load_rows_kernel()
        self._rows = None
        if kernel is not None:
            self.backend_reason = unsupported(self.n, self.m, s.l_s, s)
            if not self.backend_reason:
                self._rows = CompiledRows(
                    kernel, n=self.n, m=self.m, l_s=s.l_s, order=self.order,
                    gravity=self.gravity, settings=s, obj=self.object, damping=self.damping,
                    Lambda=self.Lambda, q_min=self.q_min, q_max=self.q_max,
                    # DAQP and GI take A row by row, PIQP by columns
                    row_major=s.solver in ("daqp", "gi"),
                    # the workspace row is written into the rows' own arrays (no ceiling rows
                    # before it)
                    spare_rows=self.n_workspace if not self.n_ceiling else 0)
        self.reset()

    @property
    def fuse_qp(self) -> bool:
        """Whether the QP half of a step runs as one compiled call
        (:meth:`CompiledRobustTerms.qp_pass`) where it can (the compiled robust terms and
        rows, ``skip_feasible``, the ``"gi"`` solver's compiled twin): True by default; False
        runs the same steps as separate calls, the same bits (for comparison:
        ``benchmarks/bench_fused_qp.py``, ``tests/test_compiled_rows_robust.py``)."""
        return self._fuse_qp

    @fuse_qp.setter
    def fuse_qp(self, value: bool) -> None:
        self._fuse_qp = bool(value)
        self._plan = (-1,)                # made again at the next step

    @property
    def nominal_twin(self) -> bool:
        """Whether the nominal hand's per-step terms come from the compiled twin of MuJoCo's
        calls (:class:`..models.tree_dynamics.TreeDynamics`: the same quantities to rounding,
        1e-10 relative in its tests) where the model is a tree of hinge joints and the
        extension is built: True by default, False in the thesis configuration (MuJoCo's
        calls, its studies' bits; True there too computes its model's gravity torque apart,
        as MuJoCo's path does). Set it to compare the two (``benchmarks/bench_filter.py --stages``,
        ``tests/test_tree_dynamics.py``); :attr:`nominal_backend` says which runs."""
        return self._nominal_twin

    @nominal_twin.setter
    def nominal_twin(self, value: bool) -> None:
        self._nominal_twin = bool(value)
        self._nominal_buffers = None      # made again at the next step

    @property
    def relaxed_soft(self) -> bool:
        """Whether the relaxed QP (``relax``, :meth:`_solve_relaxed`) goes to DAQP with its
        rows soft (:class:`..qp.DenseQP`'s ``soft``: m variables, the slacks in DAQP's dual)
        where DAQP solves it (the ``"daqp"`` and ``"gi"`` filters): True by default. False:
        the QP with the m + rows slacks as variables, as the PIQP filter solves it. The same
        optimum to rounding (the tests compare the two); the soft form is ~1.4× faster
        in a hostile closed loop (docs/safety_filter.md §2)."""
        return self._relaxed_soft_wanted

    @relaxed_soft.setter
    def relaxed_soft(self, value: bool) -> None:
        self._relaxed_soft_wanted = bool(value)
        if self.settings.relax is not None:
            self._relaxed_setup()         # (its warm-up solve made now, not mid-episode)

    @property
    def nominal_backend(self) -> str:
        """``"compiled"`` (the twin, :attr:`nominal_twin`) or ``"mujoco"``: what computes the
        nominal terms of the compiled rows' steps."""
        buf = self._nominal_buffers
        if buf is None:
            buf = self._nominal_buffers = self._nominal_setup()
        return "compiled" if buf[-1] is not None else "mujoco"

    @property
    def backend(self) -> str:
        """``"compiled"`` (blindgrasp_gym._cbf_rows) or ``"python"`` (see
        :attr:`backend_reason`)."""
        return "compiled" if self._rows is not None else "python"

    def reset(self, initial_torque: np.ndarray | None = None) -> None:
        """Start an episode. ``initial_torque`` is the torque the hand is applying now (the
        command that holds the grasp: the env's ``info["hold_torque"]`` at reset, the last
        command on hardware); the rate limit starts from it. Without it the first step is not
        rate limited."""
        self.prev_u: np.ndarray | None = None
        self.prev_state: np.ndarray | None = None
        self.last_x: np.ndarray | None = None
        self._u_applied = (None if initial_torque is None
                           else np.clip(np.asarray(initial_torque, dtype=float).reshape(-1),
                                        -self.u_max, self.u_max))
        self.fallback_policy.reset()
        self._backup_left = 0                    # steps the backup stays on
        self._was_relaxed = False                # last step's QP was infeasible
        self._released = [False] * 10            # the rate limit released, last 10 steps
        self._n_released = 0                     # how many of them
        if self.backup_policy is not None:
            self.backup_policy.reset()
        # each episode's solves start cold: its torques do not depend on the episode before
        self.qp.cold_start()
        if self._relaxed_qp is not None:
            self._relaxed_qp.cold_start()
        self.stats = {"steps": 0, "interventions": 0, "fallbacks": 0, "relaxed": 0,
                      "backup_steps": 0, "backup_switches": 0,
                      # the steps on which each backup trigger fired (one step may count in
                      # more than one): a contact inside its location margin, last step's QP
                      # infeasible, the rate limit left on backup_release of the last 10
                      "backup_by_location": 0, "backup_by_infeasible": 0,
                      "backup_by_release": 0, "time_s": 0.0}
        n = self.n
        self.error_envelope = np.zeros(n)        # E_i (N): measured no-slip prediction error
        # the touched forces the pyramids turn to (pyramid_align), low-passed: None until a
        # solve has made them
        self._turn_force: np.ndarray | None = None
        self._pred_rows: np.ndarray | None = None    # (n, l_s) L f̂(u) predicted last step
        self._pred_frames: np.ndarray | None = None   # (n, 3, 3) their contact frames R_cp
        self._pred_on = np.zeros(n, dtype=bool)
        self._touch_rows = np.zeros((n, self._itouchrow.shape[1]))
        self._lost_s = np.full(n, math.inf)      # time since each finger last touched
        self._xi_prev: np.ndarray | None = None  # (n, 2) ξ touch measured last step
        self._xi_prev_touch = np.zeros(n, dtype=bool)    # and which fingers touched then
        self._xi_rate = np.zeros((n, 2))         # its low-passed rate (rad/s)
        self.location_bias = np.zeros(4 * n)     # ḧ bias of the contact-location rows
        self._loc_pred = None
        self._loc_c0: np.ndarray | None = None
        self.rolling_bias = np.zeros(4 * n)      # ḧ bias of those rows, joint-measured
        self._roll_prev: tuple[np.ndarray, np.ndarray] | None = None   # (ḣ, on) last step
        self._roll_pred: np.ndarray | None = None   # the rows' s ḧ(u) predicted last step
        self._roll_c0: np.ndarray | None = None     # their s ḧ₀ this step
        self.joint_bias = np.zeros(self.m)       # d̂: measured − predicted q̈ (rad/s²)
        self.object.mass = self.mass_guess       # m̂_o (the mass observer moves it)
        self.object.moment = np.zeros(3)         # its external moment (the moment observer)
        self._moment_last = np.zeros(4)          # that observer's last step's measurement
        # m̂² times this is the square of the largest moment it may estimate (m̂ ‖g‖ × half
        # the guessed cuboid's diagonal)
        self._moment_cap = 0.25 * self._gravity_norm2() * sum(x * x for x in self.object.size)
        self._qdd_pred: np.ndarray | None = None  # q̈ = Q u + q0 predicted last step
        self._qd_prev: np.ndarray | None = None
        # the workspace row's state: (d (m), NaN until its first step; whether the reference's
        # position last step is kept; that position r_p (3))
        self._ws_state = np.array([math.nan, 0.0, 0.0, 0.0, 0.0])
        self._ws_hB: tuple[float, float] = (math.nan, math.nan)   # its h, B this step
        self._nt_last: tuple[Any, ...] | None = None   # _nominal_terms' arrays of this step
        self._zeros_m = np.zeros(self.m)

    # ------------------------------------------------------------------ robustness
    def _remember_touch(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the observation the rows are built from, which fingers are only remembered).
        Touch memory (``touch_hold_s``): a fingertip that lost touch less than
        ``touch_hold_s`` ago keeps its last contact location, ξ and normal, so its no-slip
        rows keep asking for a squeeze and draw it back (the thesis drops the rows)."""
        touch = obs[self._icontact] > 0.5
        self._touch_rows[touch] = obs[self._itouchrow[touch]]
        self._lost_s = np.where(touch, 0.0, self._lost_s + self.control_dt)
        remembered = ~touch & (self._lost_s <= self.settings.touch_hold_s + 1e-12)
        if not remembered.any():
            return obs, remembered
        o = obs.copy()
        o[self._itouchrow[remembered]] = self._touch_rows[remembered]
        return o, remembered

    def _measured_location_rows(self, obs: np.ndarray, b: np.ndarray) -> None:
        """``measured_rates``: the contact-location rows (6.89)–(6.98) once more with the rate
        ξ̇ that touch measures (a finite difference of ξ, low-passed over ~3 steps) in place
        of the blind model's, keeping for each row the more demanding of the two. The model's
        ξ̇ assumes a flat object moving with the virtual frame (6.104)–(6.106); a curved or
        rolling object drifts over the fingertip with a ξ̇ the model does not see."""
        xi = obs[self._ixi]
        touch = obs[self._icontact] > 0.5
        prev = self._xi_prev
        if prev is not None:
            rate = (xi - prev) / self.control_dt
            self._xi_rate = np.where(touch[:, None] & self._xi_prev_touch[:, None],
                                     self._xi_rate + 0.35 * (rate - self._xi_rate), 0.0)
        self._xi_prev, self._xi_prev_touch = xi.copy(), touch
        if prev is None:
            return
        s = self.settings
        r0 = self.n_slip + 2 * self.m
        rows = slice(r0, r0 + 4 * self.n)
        h, B = self._H[rows], self._B[rows]
        on = np.repeat(touch, 4) & np.isfinite(h)
        if not on.any():
            return
        a1h = _vec(s.alpha1, h)
        dh_model = B - a1h + s.tip_rate_margin
        dh_meas = self._loc_sign * self._xi_rate[:, self._xi_component].ravel()
        B_meas = dh_meas + a1h - s.tip_rate_margin
        if s.location_observer > 0:
            # ḧ = Â u + c0 of the model (6.98); d̂ ← d̂ + γ (ḧ_measured − ḧ_predicted − d̂)
            c0 = -self._row_drift(b[rows], h, dh_model, B)
            if self._loc_pred is not None:
                ddh = (dh_meas - self._loc_dh_prev) / self.control_dt
                ok = on & self._loc_on
                self.location_bias = np.where(
                    ok, self.location_bias + s.location_observer * (
                        ddh - self._loc_pred - self.location_bias), 0.0)
            self._loc_c0, self._loc_dh_prev, self._loc_on = c0, dh_meas, on
        b_meas = (b[rows] + _vec_derivative(s.alpha1, h) * (dh_model - dh_meas)
                  + _vec(s.alpha2, B) - _vec(s.alpha2, B_meas))
        b[rows] = np.where(on, np.maximum(b[rows], b_meas), b[rows])
        if s.location_observer > 0:
            b[rows] -= np.where(on, self.location_bias, 0.0)

    def _rolling_rows(self, b: np.ndarray, b_loc: np.ndarray, qd: np.ndarray) -> None:
        """``rolling_observer`` γ: a bias observer on ḧ of the contact-location rows
        (6.89)–(6.98) whose measurement is the blind model's own rate ḣ, i.e. the flat-object
        rolling kinematics (6.104)–(6.106) at the measured q, q̇ (the joint encoders), not
        touch's twice-differenced ξ (``location_observer``):
        d̂ ← d̂ + γ ((ḣ_k − ḣ_{k−1})/T_s − ḧ_predicted − d̂), with ḧ_predicted = Â u + s ḧ₀ of
        the last step at the torque it sent; the rows then ask Â u + s ḧ₀ + d̂ for (6.98).
        What it removes is the model's *dynamics* error: at rest the blind model's object
        (the virtual frame, a cuboid guess) predicts a rolling acceleration for the torque
        that holds the object still, and the row stays active on a contact far from its edge
        (docs/safety_filter.md §5). ``b_loc`` is the rows' b̂ as the rows kernel built them
        (before the measured-rate rows and the other observers); ``b`` is updated in place;
        ``qd`` the measured joint rates (:meth:`_rolling_gate`).
        The barrier values h, B of the rows give ḣ = B − α₁(h) + β_r."""
        s = self.settings
        r0 = self.n_slip + 2 * self.m
        rows = slice(r0, r0 + 4 * self.n)
        h, B = self._H[rows], self._B[rows]
        on = np.isfinite(h) & np.repeat(self._touch, 4)
        h, B = np.where(on, h, 1.0), np.where(on, B, 0.0)
        dh = B - _vec(s.alpha1, h) + s.tip_rate_margin
        c0 = -self._row_drift(b_loc, h, dh, B)
        prev, pred = self._roll_prev, self._roll_pred
        if prev is not None and pred is not None:
            ddh = (dh - prev[0]) / self.control_dt
            self.rolling_bias = np.where(on & prev[1], self.rolling_bias + s.rolling_observer * (
                ddh - pred - self.rolling_bias), 0.0)
        else:
            self.rolling_bias = np.zeros(4 * self.n)
        self._roll_prev, self._roll_c0 = (dh, on), c0
        gate = self._rolling_gate(qd)
        bias = self.rolling_bias
        b[rows] -= np.where(on & ((bias <= 0.0) | (h >= gate)), bias, 0.0)

    def _robust_terms(self, o_rows: np.ndarray, obs: np.ndarray, b: np.ndarray) -> bool:
        """:meth:`_measured_location_rows`, :meth:`_joint_rows_with_bias`, the no-slip margin,
        the backup trigger of :meth:`_backup_nominal` and what the post-solve predictions
        need, by the compiled :class:`CompiledRobustTerms` (the same bits): ``b`` updated in
        place; returns the backup trigger."""
        s = self.settings
        flags = self._observer_flags()
        meas, joint = flags[0], flags[2]
        xp = cast(np.ndarray, self._xi_prev) if meas else self._xi_rate
        xpt = self._xi_prev_touch if meas else self._touch
        qp = cast(np.ndarray, self._qd_prev) if joint else self.joint_bias
        ro = self._rows_obs            # what the compiled rows gathered from o_rows
        if ro is not None and ro[0] is o_rows:
            normals, xi = ro[1], ro[2]
        else:
            normals, xi = o_rows[self._inormal], o_rows[self._ixi]
        robust = cast(CompiledRobustTerms, self._robust)
        return robust(
            flags, self.control_dt, s, xi, self._touch, obs[self._sqd],
            self._H, self._B, b, xp, xpt, self._xi_rate, qp, self._qdd_pred, self.joint_bias,
            self.error_envelope, normals, self._rolling_args(s, robust, obs[self._sqd]))

    def _observer_flags(self) -> tuple[bool, bool, bool, bool, bool, bool]:
        """The compiled robust terms' flags (measured rates, a ξ of the last step, the joint
        observer, a q̈ prediction of the last step, the margin, the backup), with the
        observers' first-step state made (zeros) where they need one."""
        s = self.settings
        meas = bool(s.measured_rates)
        joint = s.joint_observer > 0
        has_prev = self._xi_prev is not None
        if meas and not has_prev:
            self._xi_prev = np.zeros((self.n, 2))
            self._xi_prev_touch = np.zeros(self.n, dtype=bool)
        jpred = self._qdd_pred is not None and self._qd_prev is not None
        if joint and self._qd_prev is None:
            self._qd_prev = np.zeros(self.m)
        return (meas, has_prev, joint, jpred, s.margin_gain > 0,
                self.backup_policy is not None)

    def _rolling_gate(self, qd: np.ndarray) -> float:
        """The h above which :meth:`_rolling_rows` lets a loosening bias (> 0) apply, this
        step: ``rolling_observer_h`` (−∞ for None: every row), near its edge a contact keeps
        the thesis row; +∞ (no row) while some joint moves at ``rolling_observer_rest`` or
        faster, since the observer measures the model's error at rest (the cuboid guess
        accelerating under the torque that holds the object still) and a moving hand is
        where the thesis rows are needed. A tightening bias applies everywhere."""
        s = self.settings
        rest = s.rolling_observer_rest
        if rest is not None and not float(np.max(np.abs(qd))) < rest:
            return math.inf
        return -math.inf if s.rolling_observer_h is None else float(s.rolling_observer_h)

    def _rolling_args(self, s: FilterSettings, robust: CompiledRobustTerms, qd: np.ndarray
                      ) -> tuple[Any, ...]:
        """The compiled robust terms' arguments of :meth:`_rolling_rows` (``rolling_observer``
        on; () when off), the observer's state as kept arrays: the kernel updates the bias,
        the last rates and on flags in place and writes this step's c0, which the state
        attributes then name (the same values the reference gives)."""
        if not s.rolling_observer > 0:
            return ()
        pred = self._roll_pred if self._roll_prev is not None else None
        self._roll_prev = (robust.roll_dh, robust.roll_on)
        self._roll_c0 = robust.roll_c0
        gate = self._rolling_gate(qd)
        return ((1, int(pred is not None), float(s.rolling_observer), gate), self.rolling_bias,
                robust.roll_dh, robust.roll_on, robust.roll_c0 if pred is None else pred,
                robust.roll_c0)

    def _rows_fast(self, o_rows: np.ndarray, obs: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, dict, bool]:
        """:meth:`constraints` by the compiled rows, then :meth:`_robust_terms`, in one method
        (the default configuration's step: the same calls of the same kernels, without the
        layers between them): (Â, b̂ with the robust terms, the barrier values, the backup
        trigger). Raises as :meth:`constraints` does."""
        rows: CompiledRows = self._rows  # type: ignore[assignment]  # (the plan chose this)
        params = rows.params()
        if params is None:          # (a custom α: the plan does not choose this method then)
            A, b, barriers = self.constraints(o_rows)
            return A, b, barriers, self._robust_terms(o_rows, obs, b)
        self._rows_obs = None
        sq, sqd = self._sq, self._sqd
        q, qd = o_rows[sq], o_rows[sqd]
        xpos, xmat, sites, Jp, Jr, dJp, dJr, Minv, bias, grav = self._nominal_terms(q, qd)
        n = self.n
        g = o_rows[self._igather]
        touch, normals, xi = g[:n], g[4 * n:7 * n], g[7 * n:9 * n]
        tb = self._touch = np.empty(n, dtype=bool)   # touch > 0.5, written by the kernel
        s = self.settings
        mo = s.moment_observer_s > 0
        A, b, H, Bv = rows.build(params, q, qd, touch, g[n:4 * n], normals, xi, xpos, xmat, Jp,
                                 Jr, dJp, dJr, Minv, bias, sites, grav, tb,
                                 self._turned_by(o_rows) if s.pyramid_align else None,
                                 self._turn, g[9 * n:] if mo else None,
                                 self._moment_meas if mo else None)
        self._H, self._B = H, Bv
        s = self.settings
        # _robust_terms
        flags = self._observer_flags()
        meas, joint = flags[0], flags[2]
        qdd_pred, qd_prev = self._qdd_pred, self._qd_prev
        robust: CompiledRobustTerms = self._robust  # type: ignore[assignment]
        dt = self.control_dt
        p = robust.params
        if robust._params_key != (_settings_writes[0], dt):
            robust.pack(s, dt)
        low = robust.kernel(
            n, self.m, robust.l_s, flags, p, np.power, robust.cube_in, robust.cube_out, xi, tb,
            obs[sqd], H, Bv, b, self._xi_prev if meas else self._xi_rate,
            self._xi_prev_touch if meas else tb, self._xi_rate,
            qd_prev if joint else self.joint_bias,
            robust._none_m if qdd_pred is None else qdd_pred, self.joint_bias,
            self.error_envelope, normals, robust.b_model, robust.q0, robust.frames,
            *self._rolling_args(s, robust, obs[sqd]))
        ns = self.n_slip
        return A, b, BarrierValues.deferred(self._cbf_names, H[ns:], Bv[ns:]), bool(low)

    def _update_turn_force(self, o_rows: np.ndarray) -> None:
        """``pyramid_align``: f̄ ← f̄ + k (f − f̄) with f the forces touch measures in the rows'
        observation (zero where a finger does not touch) and k = min(1, T_s / τ), τ =
        ``pyramid_align_s`` (f̄ = f at the first step after a reset, or with τ = 0). Turning
        each pyramid to this step's force alone made the rows jump with the force's
        direction from step to step, and the rate-limited QP infeasible more often
        (docs/safety_filter.md §5)."""
        prev, tau = self._turn_force, self.settings.pyramid_align_s
        robust = self._robust
        if robust is not None and o_rows.dtype == np.float64:
            # compiled, the same bits, into the filter's own array (nothing else holds it)
            if prev is None or tau <= 0:
                if prev is None:
                    prev = self._turn_force = np.empty((self.n, 3))
                robust.turn_force(o_rows, prev, None)
            else:
                robust.turn_force(o_rows, prev, min(1.0, self.control_dt / tau))
            return
        f = self._touched_forces(o_rows)
        if prev is not None and tau > 0:
            f = prev + min(1.0, self.control_dt / tau) * (f - prev)
        self._turn_force = f

    def _turned_by(self, obs: np.ndarray) -> np.ndarray:
        """The touched forces (n, 3) the pyramids turn to: the low-passed ones of the last
        :meth:`solve` (this step's, inside it), or ``obs``'s own before any solve."""
        f = self._turn_force
        if f is None:
            f = self._touched_forces(obs)
        return f

    def _touched_forces(self, obs: np.ndarray) -> np.ndarray:
        """The force each fingertip's touch measures in ``obs`` (n, 3), zero where it does not
        touch (the NumPy reference of :meth:`CompiledRobustTerms.touch_forces`, a fresh
        array)."""
        return obs[self._iforce] * (obs[self._icontact] > 0.5)[:, None]

    def _robust_pre(self, obs: np.ndarray
                    ) -> tuple[tuple[np.ndarray, np.ndarray | None], np.ndarray]:
        """:meth:`_remember_touch`, :meth:`_update_error_envelope` and
        :meth:`_observe_mass` by the compiled :meth:`CompiledRobustTerms.pre_step` (the same
        bits; the parameters from the step's plan, :meth:`_step_plan`): ((the observation the
        rows are built from, which fingers are only remembered or None), which touch in
        ``obs``)."""
        plan = self._plan
        flags = plan[11]
        pred = self._pred_rows if flags[1] else None
        if pred is not None:
            flags = (flags[0], flags[1], 1, flags[3])
        robust: CompiledRobustTerms = self._robust  # type: ignore[assignment]
        out, touch, mass = robust.pre_step(
            obs, flags, plan[10], self.Lambda, self._touch_rows, self._lost_s,
            self.error_envelope, pred, self._pred_frames, self._pred_on, self.object.mass)
        if flags[3]:
            self.object.mass = mass
        return out, touch

    def _observe_mass(self, obs: np.ndarray, touch: np.ndarray | None = None) -> None:
        """``mass_observer_s`` τ: the blind model's object mass from touch. With every
        fingertip touching, the object's weight is what the measured contact forces hold up
        on average, m = −(Σ_i f_i)·g / ‖g‖² (3.5) with the object's acceleration averaged
        out: m̂ ← m̂ + (T_s/τ)(m − m̂), kept within [0.2, 5] × the guess. Every row of the
        model — contact forces (6.79), joint and object accelerations (6.86), (3.5) — then
        uses m̂ (and the cuboid inertia (6.103) of m̂). A wrong mass is the blind model's
        largest error on randomised objects: a 0.11 kg guess for a 0.77 kg box."""
        g = self.gravity
        total = None
        if touch is not None:
            robust = self._robust
            if robust is not None:      # compiled: the touch test and the sum in one call
                total = robust.force_sum(obs)
                if total is None:
                    return
            elif not touch.all():
                return
        gg = self._gravity_norm2()
        if gg == 0.0 or (touch is None and not bool(np.all(obs[self._icontact] > 0.5))):
            return
        if total is None:
            total = obs[self._iforce].sum(axis=0)
        m = -_dot3(total, g) / gg
        m = min(max(m, 0.2 * self.mass_guess), 5.0 * self.mass_guess)
        k = min(1.0, self.control_dt / self.settings.mass_observer_s)
        self.object.mass += k * (m - self.object.mass)

    @staticmethod
    def measured_moment(p_t: np.ndarray, p_c: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """The moment observer's measurement (``moment_observer_s``): −Σ_i (p_c,i − p_o) × f_i
        (N·m), with p_o the virtual frame's origin (the fingertips' centroid, (6.104)), p_c,i
        the touched points and f_i the forces of the fingertips on the object that touch
        measures. At rest the object's weight and these forces balance, so this is the
        weight's moment about p_o, (p_com − p_o) × m g: what the thesis's blind model, whose
        object has its centre of mass at p_o, leaves out of w_e in (3.5). Finger by finger
        from the first, as the compiled rows add it."""
        p_o = p_t.sum(axis=0) / p_t.shape[0]
        acc = np.zeros(3)
        for r, f in zip((p_c - p_o).tolist(), forces.tolist()):
            acc += (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2],
                    r[0] * f[1] - r[1] * f[0])
        return -acc

    def _observe_moment(self) -> None:
        """``moment_observer_s`` τ: the blind model's external moment about the virtual frame
        from touch, τ̂ ← τ̂ + (T_s/τ)(τ − τ̂) with τ the last step's :meth:`measured_moment`
        (made by its rows, with every fingertip touching and pressing: a finger only touch
        memory keeps measures no force; the inertial part averaged out as in the mass
        observer), before this step's rows are built, as the mass observer; its
        norm kept within m̂ ‖g‖ × half the guessed cuboid's diagonal (no centre of mass lies
        farther from the fingertips' centroid). Every row of the model (contact forces (6.79),
        joint and object accelerations (6.86), (3.5)) then has w_e = (m̂ g, τ̂): the object's
        weight acting off the virtual frame, which the thesis's model (its centre of mass at
        p_o) takes as an unbalanced moment that turns the object and rolls the contacts
        under a torque that holds the real object still (docs/safety_filter.md §5)."""
        obj = self.object
        k = min(1.0, self.control_dt / self.settings.moment_observer_s)
        (mx, my, mz, _), (ex, ey, ez) = self._moment_last.tolist(), obj.moment.tolist()
        ex += k * (mx - ex)
        ey += k * (my - ey)
        ez += k * (mz - ez)
        cap2 = obj.mass * obj.mass * self._moment_cap
        norm2 = ex * ex + ey * ey + ez * ez
        if norm2 > cap2:
            c = math.sqrt(cap2 / norm2)
            ex, ey, ez = ex * c, ey * c, ez * c
        obj.moment[:] = (ex, ey, ez)

    def _joint_rows_with_bias(self, obs: np.ndarray, b: np.ndarray) -> None:
        """``joint_observer`` γ: d̂ ← d̂ + γ (q̈_measured − q̈_predicted − d̂), with q̈_measured
        the finite difference of q̇ over the last hold and q̈_predicted = Q u + q0 (6.86) of
        the last step at the torque it sent; the joint-limit rows (6.88) then use
        Q u + q0 + d̂. The blind model's q̈ misses what it cannot see (the object's true mass
        and shape, contacts that roll or slip); on the light real-scale Allegro links that
        bias alone walks a joint into its limit with the row active."""
        qd = obs[self._iqd]
        if self._qdd_pred is not None and self._qd_prev is not None:
            meas = (qd - self._qd_prev) / self.control_dt
            g = self.settings.joint_observer
            self.joint_bias += g * (meas - self._qdd_pred - self.joint_bias)
        self._qd_prev = qd.copy()
        r, m = self.n_slip, self.m
        b[r:r + m] += self.joint_bias          # q_max rows: −q̈ ≥ …
        b[r + m:r + 2 * m] -= self.joint_bias  # q_min rows:  q̈ ≥ …

    def _row_drift(self, b: np.ndarray, h: np.ndarray, dh: np.ndarray, B: np.ndarray
                   ) -> np.ndarray:
        """For CBF rows (6.88), (6.98) built as Â u ≥ b̂ = ν̂ − s ḧ₀ − α₁′(h) ḣ − α₂(B): the
        model's own s ḧ₀ = −(b̂ − ν̂ + α₁′(h) ḣ + α₂(B)), the part of sḧ that no torque makes
        (s the row's sign), so that s ḧ(u) = Â u + s ḧ₀ = Â u − this."""
        s = self.settings
        return b - s.nu + _vec_derivative(s.alpha1, h) * dh + _vec(s.alpha2, B)

    def _update_error_envelope(self, obs: np.ndarray) -> None:
        """E_i ← max(e_i, E_i e^{−T_s/τ}) with e_i the largest amount by which last step's
        predicted pyramid rows L f̂(u) exceeded the rows of the force touch measures now (N);
        a finger that lost touch measures zero force."""
        decay = math.exp(-self.control_dt / self.settings.margin_decay_s)
        E = self.error_envelope * decay
        if self._pred_rows is not None:
            f = self._touched_forces(obs)
            measured = _rows_times_force(
                _pyramid_rows(self.Lambda, cast(np.ndarray, self._pred_frames)), f)
            e = np.max(self._pred_rows - measured, axis=1)
            E = np.where(self._pred_on, np.maximum(E, e), E)
        self.error_envelope = np.maximum(E, 0.0)

    # ------------------------------------------------------------------ constraints
    def observe_info(self, info: dict) -> None:
        """Exact-model mode: the step's privileged info (object state, true contacts)."""
        if "object_inertia" in info:
            self._inertia = np.asarray(info["object_inertia"], dtype=float)
        self._info = info           # (read only by the exact mode's rows, which copy it)

    def constraints(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        """Â (rows, m), b̂ (rows,) with Â u ≥ b̂ meaning (6.81), (6.88), (6.98) with ν̂, and the
        barrier values {name: (h, B)} of the CBF rows (6.82)–(6.84), (6.89)–(6.91) (rad, rad/s).
        The no-slip rows (6.81) are not CBFs of the state: :meth:`solve` reports for them the
        predicted pyramid margin h = Λ_j R_cp f̂_c(u) − ε (N) at the returned torque, B = NaN.
        Raises ``np.linalg.LinAlgError`` when the blind model is singular; the compiled rows
        also raise ``FloatingPointError`` when a row is not finite (the reference returns it,
        and :meth:`solve` checks)."""
        rows = self._rows
        params = rows.params() if rows is not None else None
        self._rows_obs = None
        if params is None:
            return self.constraints_reference(obs)
        obs = np.asarray(obs, dtype=float)
        q, qd = obs[self._sq], obs[self._sqd]          # views (slices of the layout)
        xpos, xmat, sites, Jp, Jr, dJp, dJr, Minv, bias, grav = self._nominal_terms(q, qd)
        n = self.n
        g = obs[self._igather]        # the touch readings in one gather, then flat views of
        touch, normals, xi = g[:n], g[4 * n:7 * n], g[7 * n:9 * n]   # it (the kernels take
        self._touch = np.empty(n, dtype=bool)        # those); touch > 0.5, by the kernel
        self._rows_obs = (obs, normals, xi)
        mo = self.settings.moment_observer_s > 0
        A, b, H, Bv = cast(CompiledRows, rows).build(    # rows is not None: params is not
            params, q, qd, touch, g[n:4 * n], normals, xi, xpos, xmat, Jp, Jr,
            dJp, dJr, Minv, bias, sites, grav, self._touch,
            self._turned_by(obs) if self.settings.pyramid_align else None, self._turn,
            g[9 * n:] if mo else None, self._moment_meas if mo else None)
        self._H, self._B = H, Bv
        ns = self.n_slip
        return A, b, BarrierValues.deferred(self._cbf_names, H[ns:], Bv[ns:])

    def _nominal_terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, ...]:
        """The nominal hand's terms the compiled rows take, at (q, q̇): MuJoCo's ``site_xpos``
        and ``site_xmat`` (the kernel picks the fingertip sites' rows, the float ids that come
        next), the site Jacobians and their rates, M⁻¹, the bias force and the gravity torque
        (the kernel forms C q̇ = bias − gravity) — what :meth:`NominalHand.update`,
        ``site_jacobians_and_rates``, ``mass_matrix_inverse``, ``coriolis_torque``,
        ``tip_positions`` and ``tip_rotations`` give (the same MuJoCo calls on the same inputs,
        so the same numbers), in one pass: one ``mj_comVel`` for the Jacobian rates and the
        bias force, which is C q̇ itself (the filter's nominal model has no gravity, so the
        gravity torque is the kept zeros), instead of four; in the thesis configuration (a
        model with gravity) the gravity torque first (q̇ = 0), then that pass. The arrays are
        kept between steps (the caller uses them before the next call)."""
        buf = self._nominal_buffers
        if buf is None:
            buf = self._nominal_buffers = self._nominal_setup()
        mm, d, qpos, qvel, grav, bias, Minv, eye, fingers, out, twin = buf
        if twin is not None:          # the compiled twin: the same terms in one call
            twin[0](twin[1], twin[2], q, qd, twin[3], twin[4], *twin[5])
            self._nt_last = out
            return out
        qpos[:] = q
        if self._gravity_free:
            qvel[:] = qd
            _mj_kinematics(mm, d)
            _mj_comPos(mm, d)
        else:
            qvel[:] = 0.0
            _mj_kinematics(mm, d)
            _mj_comPos(mm, d)
            # gravity alone: the bias force at q̇ = 0 (NominalHand.gravity_torque)
            _mj_comVel(mm, d)
            _mj_rne(mm, d, 0, grav)
            qvel[:] = qd
        _mj_comVel(mm, d)
        for jp, jr, djp, djr, sid, xpos, body in fingers:
            _mj_jacSite(mm, d, jp, jr, sid)
            _mj_jacDot(mm, d, djp, djr, xpos, body)
        _mj_rne(mm, d, 0, bias)
        _mj_crb(mm, d)
        _mj_factorM(mm, d)
        _mj_solveM(mm, d, Minv, eye)
        self._nt_last = out                # for the workspace row (the same terms, this step)
        return out

    def _nominal_setup(self) -> tuple[Any, ...]:
        """The buffers of :meth:`_nominal_terms` (MuJoCo's own arrays as views)."""
        nom = self.nominal
        mm, d = nom.model, nom.data
        n, nv = self.n, nom.nv
        jac = tuple(np.zeros((n, 3, nv)) for _ in range(4))
        Minv, bias, grav = np.empty((nv, nv)), np.zeros(nv), np.zeros(nv)
        fingers = [(jac[0][i], jac[1][i], jac[2][i], jac[3][i], sid, d.site_xpos[sid],
                    int(mm.site_bodyid[sid])) for i, sid in enumerate(nom.site_ids.tolist())]
        out = (d.site_xpos, d.site_xmat, self._site_ids.astype(float), *jac, Minv, bias, grav)
        twin = None
        if self._nominal_twin and TreeDynamics.unsupported(mm, nom.site_ids) is None:
            tree = TreeDynamics(mm, nom.site_ids)
            xpos, xmat = np.zeros((mm.nsite, 3)), np.zeros((mm.nsite, 9))
            outs = (xpos, xmat, *jac, Minv, bias, grav)
            out = (xpos, xmat, self._site_ids.astype(float), *jac, Minv, bias, grav)
            ext = tree_dynamics.compiled()
            assert ext is not None        # (unsupported() said it is built)
            # (with the model's gravity, the thesis configuration's, its torque apart too)
            twin = (ext.terms, tree.ints, tree.reals, int(not self._gravity_free), tree.nsite,
                    outs)
        return mm, d, d.qpos, d.qvel, grav, bias, Minv, nom._eye, fingers, out, twin

    def constraints_reference(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        """:meth:`constraints` in NumPy: the reference the compiled rows are tested against,
        and the path of the exact-model mode and of custom α functions."""
        s = self.settings
        n, m, ls = self.n, self.m, s.l_s
        q, qd = obs[self._iq], obs[self._iqd]
        self._nt_last = None             # (the workspace row then reads the model itself)
        self.nominal.update(q, qd)
        p_t = self.nominal.tip_positions()
        R_pf0 = self.nominal.tip_rotations()
        touch = obs[self._icontact] > 0.5
        self._touch = touch
        # Touched points p_c = p_t + R_pf ℓ and normals; untouched fingers: towards the centroid.
        p_c = p_t + np.einsum("nij,nj->ni", R_pf0, obs[self._ilocation]) * touch[:, None]
        normals = obs[self._inormal]
        if not touch.all():
            d = p_t.sum(axis=0) / n - p_t
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            normals = np.where(touch[:, None], normals, d)
        exact = None
        if s.exact:
            info = getattr(self, "_info", None)
            inertia = getattr(self, "_inertia", None)
            if info is None or inertia is None:
                raise RuntimeError("exact=True needs observe_info(info) with the reset's info "
                                   "first (the wrapper does this)")
            info = {**info, "object_inertia": inertia}
            exact = ObjectState.from_info(info)
            found = np.asarray(info["contact_found"])
            p_c = np.where(found[:, None], info["contact_points"], p_c)
        dyn = grasp_dynamics(self.nominal, q, qd, p_c, self.object, self.gravity, self.order,
                             self.damping, exact=exact)
        if s.moment_observer_s > 0:          # as the compiled rows: the moment, and whether
            forces = obs[self._iforce]       # every finger touches with a force
            self._moment_meas[:3] = self.measured_moment(p_t, p_c, forces)
            self._moment_meas[3] = float(touch.all() and bool(
                np.all(np.einsum("ij,ij->i", forces, forces) > 0.0)))
        A = np.empty((self.n_core, m))
        b = np.empty(self.n_core)
        H = np.full(self.n_core, math.nan)        # barrier values h, B per row (NaN: none)
        Bv = np.full(self.n_core, math.nan)
        # No slip (6.81): Λ R_cpᵀ (F u + f0) ≥ ε per touching finger.
        frames = contact_frames(normals)
        if s.pyramid_align:      # an edge along each touched force's tangential part
            frames = aligned_frames(frames, self._turned_by(obs) * touch[:, None], ls)
        L = self.Lambda @ frames.transpose(0, 2, 1)                         # (n, l_s, 3)
        A[:self.n_slip] = np.einsum("nkj,njm->nkm", L, dyn.F.reshape(n, 3, m)).reshape(-1, m)
        b[:self.n_slip] = s.slip_margin - np.einsum("nkj,nj->nk", L, dyn.f0.reshape(n, 3)).reshape(-1)
        if not touch.all():      # no contact: nothing to keep in the cone
            off = np.repeat(~touch, ls)
            A[:self.n_slip][off] = 0.0
            b[:self.n_slip][off] = -1.0
        r = self.n_slip
        # Joint limits (6.82)–(6.88): q̈ = Q u + q0; rows q_max then q_min.
        a1, a2 = s.alpha1, s.alpha2
        sign = self._joint_sign
        q2, qd2 = np.concatenate([q, q]), np.concatenate([qd, qd])
        h = sign * (q2 - self._joint_bound) - s.joint_margin        # q_max − q − δ or q − q_min − δ
        dh = sign * qd2
        B = dh + _vec(a1, h) - s.joint_rate_margin
        A[r:r + m], A[r + m:r + 2 * m] = -dyn.Q, dyn.Q
        b[r:r + 2 * m] = (s.nu - sign * np.concatenate([dyn.q0, dyn.q0])
                          - _vec_derivative(a1, h) * dh - _vec(a2, B))
        H[r:r + 2 * m], Bv[r:r + 2 * m] = h, B
        r += 2 * m
        # Contact location (6.89)–(6.98), flat object: ξ = φ(R_pfᵀ n_o), ξ̈ = D (ω̇_o − ω̇_f) + c
        # with the relative angular acceleration affine in u: W u + w0.
        W = dyn.X[3:][None] - dyn.Jr @ dyn.Q                                # (n, 3, m)
        w0 = dyn.x0[3:][None] - dyn.Jr @ dyn.q0 - dyn.dJr_qd                # (n, 3)
        rows = slice(r, r + 4 * n)
        xi = obs[self._ixi]                                                  # (n, 2)
        Xi = np.zeros((n, 2, m))
        xi0 = np.zeros((n, 2))
        dxi = np.zeros((n, 2))
        for i in range(n):
            if touch[i]:
                dxi[i], D, c = flat_contact_coordinate_rates(dyn.R_pf[i], -normals[i],
                                                             dyn.omega_o, dyn.omega_f[i])
                Xi[i] = D @ W[i]
                xi0[i] = D @ w0[i] + c
        # per finger: a_min, a_max, b_min, b_max with h = ±ξ_k + offset − δ_r
        k = self._xi_component
        sgn = self._xi_sign
        h = sgn * xi[:, k] + self._xi_offset - s.tip_margin                      # (n, 4)
        dh = sgn * dxi[:, k]
        B = dh + _vec(a1, h.ravel()).reshape(n, 4) - s.tip_rate_margin
        A[rows] = (sgn[None, :, None] * Xi[:, k]).reshape(-1, m)
        b[rows] = (s.nu - sgn * xi0[:, k]
                   - _vec_derivative(a1, h.ravel()).reshape(n, 4) * dh
                   - _vec(a2, B.ravel()).reshape(n, 4)).ravel()
        on = np.repeat(touch, 4)
        H[rows] = np.where(on, h.ravel(), math.nan)
        Bv[rows] = np.where(on, B.ravel(), math.nan)
        if not touch.all():
            A[rows][~on] = 0.0
            b[rows][~on] = -1.0
        self._H, self._B = H, Bv
        barriers = BarrierValues(zip(self._cbf_names, zip(H[self.n_slip:].tolist(),
                                                          Bv[self.n_slip:].tolist())))
        return A, b, barriers

    # ------------------------------------------------------------------ solve
    def _step_plan(self) -> tuple[Any, ...]:
        """What ``solve`` decides from the settings alone, made again after a write to them
        (or another compiled path: ``_robust``, ``backup_policy``, ``_rows``, the gravity or
        the mass guess): (the settings writes it was made at, ``_robust``, ``backup_policy``,
        touch memory and the envelope compiled, the robust terms compiled, the envelope's
        decay e^{−T_s/τ}, the rate limit's step (N·m) or None, the active set and the
        predictions in one compiled call after the step, the gravity, the mass guess,
        ``robust_pre_step``'s parameters and flags, the rows and the robust terms in one
        method (:meth:`_rows_fast`), ``_rows``, J₀ of the QP half in one compiled call
        (:meth:`CompiledRobustTerms.qp_pass`) or None)."""
        s, robust = self.settings, self._robust
        pre_fast = robust is not None and (s.touch_hold_s > 0 or s.margin_gain > 0)
        fast = (robust is not None and (
            s.measured_rates or s.joint_observer > 0 or s.margin_gain > 0
            or self.backup_policy is not None) and CompiledRobustTerms.applies(s))
        decay = math.exp(-self.control_dt / s.margin_decay_s)
        du = None if s.rate_limit is None else s.rate_limit * self.u_max
        one_post = fast and s.lipschitz is None
        g = self.gravity
        mass = s.mass_observer_s > 0
        pre_params = np.array([self.control_dt, s.touch_hold_s + 1e-12, decay, *g,
                               self._gravity_norm2(), min(1.0, self.control_dt / s.mass_observer_s)
                               if mass else 0.0, self.mass_guess])
        pre_flags = (int(s.touch_hold_s > 0), int(s.margin_gain > 0), 0, int(mass))
        fused = pre_fast and fast and self._rows is not None
        # the QP half in one compiled call (CompiledRobustTerms.qp_pass): the default's
        # steps, with GI's compiled twin as the solver and J₀ = L⁻ᵀ of the constant P = 2I
        fused_qp = (self._fuse_qp and one_post and s.skip_feasible and self._rows is not None
                    and self.qp.solver == "gi" and gi_qp.compiled() is not None)
        J0 = gi_qp.inverse_cholesky(self._qp_P) if fused_qp else None
        plan = (_settings_writes[0], robust, self.backup_policy, pre_fast, fast, decay, du,
                one_post, g, self.mass_guess, pre_params, pre_flags, fused, self._rows, J0)
        self._plan = plan
        return plan

    def _gravity_norm2(self) -> float:
        """‖g‖² of the mass observer ((g₀g₀ + g₁g₁) + g₂g₂), kept while ``gravity`` is."""
        g = self.gravity
        cached = self._gg
        if cached[0] is g:
            return cached[1]
        gg = _dot3(g, g)
        self._gg = (g, gg)
        return gg

    def solve(self, obs: np.ndarray, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        t0 = time.perf_counter()
        obs_in = obs
        obs = np.asarray(obs, dtype=float)
        # obs is this step's own array when the conversion made one (the env's float32
        # observation): nothing else holds or writes it, so the state kept from it can be views
        own_obs = obs is not obs_in and obs.base is None
        u_nom = np.array(u_nom, dtype=float)   # a copy: the report keeps it
        if u_nom.ndim != 1:
            u_nom = u_nom.reshape(-1)
        u_nom0 = u_nom                         # the policy's (the report's u_nom)
        report: dict[str, Any] = FilterReport(u_nom=u_nom, fallback=False, status="solved",
                                              active=[], barriers={})
        reason = None
        s = self.settings
        self._nt_last = None               # _nominal_terms' arrays, once this step makes them
        robust = self._robust
        # the compiled robust terms where the step's plan runs them (``fast``): typed so, with
        # no runtime cast on the hot path (typing.cast is a call)
        rob: CompiledRobustTerms = robust  # type: ignore[assignment]
        plan = self._plan
        if (plan[0] != _settings_writes[0] or plan[1] is not robust
                or plan[2] is not self.backup_policy or plan[8] is not self.gravity
                or plan[9] != self.mass_guess or plan[13] is not self._rows):
            plan = self._step_plan()
        pre_fast, plan_fast, du, one_post = plan[3], plan[4], plan[6], plan[7]
        finite = robust.finite_sum if robust is not None else _finite_sum
        nom_ok = u_nom.shape == (self.m,) and finite(u_nom)
        rows_fallback = None      # why u_nom was replaced by zero torque ("rows" fallback)
        if not finite(obs):
            reason = "non-finite observation"
        elif not nom_ok:
            if s.fallback == "rows":
                # the least torque the rows allow: the same QP around u_nom = 0
                rows_fallback = "non-finite or mis-shaped u_nom: the rows around zero torque"
                u_nom = np.zeros(self.m)
            else:
                reason = "non-finite or mis-shaped u_nom"
        u = None
        ns = self.n_slip
        b_model = None
        kind = -1                 # qp_pass's outcome (-1: not run; 0-2: u, slack, predictions)
        slack: np.ndarray                  # A u − b̂ at the torque sent (where rows were built)
        pred: np.ndarray | None = None     # the next step's predictions (compiled robust terms)
        qdd: np.ndarray | None = None
        built = False             # the rows were built this step (report["barriers"] holds them)
        fast = False              # the compiled robust terms ran (CompiledRobustTerms)
        Au = None                 # A u at the torque u (one product for the slack, active set
        #                           and the next step's predictions)
        post = False              # active set and predictions left for one compiled call below
        if reason is None:
            remembered: np.ndarray | None
            if pre_fast:
                # the same as the reference lines below, touch memory, the envelope and the
                # mass observer compiled
                (o_rows, remembered), _ = self._robust_pre(obs)
                if s.touch_hold_s <= 0:
                    remembered = None
            else:
                o_rows, remembered = (self._remember_touch(obs) if s.touch_hold_s > 0
                                      else (obs, None))
                if s.mass_observer_s > 0:
                    self._observe_mass(obs)
                if s.margin_gain > 0:
                    self._update_error_envelope(obs)
            low = None
            if s.moment_observer_s > 0 and self._moment_last[3] > 0.0:
                self._observe_moment()          # from the last step's rows' measurement
            if s.pyramid_align:
                self._update_turn_force(o_rows)
            try:
                if plan[12]:    # the compiled rows and robust terms in one method
                    A, b, barriers, low = self._rows_fast(o_rows, obs)
                else:
                    A, b, barriers = self.constraints(o_rows)
            except np.linalg.LinAlgError as exc:
                reason = f"singular model ({exc})"
            except FloatingPointError:
                reason = "non-finite constraints"
            else:
                if s.report_barriers:
                    report["barriers"] = barriers
                built = True
                if s.moment_observer_s > 0:
                    # this step's measurement is the next step's last one (a swap of the two
                    # kept arrays: constraints() called between two steps writes _moment_meas)
                    self._moment_meas, self._moment_last = self._moment_last, self._moment_meas
                if remembered is not None and remembered.any():
                    report["remembered"] = [f for f, r in zip(self.fingers, remembered) if r]
                fast = plan_fast
                r_loc = ns + 2 * self.m            # the contact-location rows' first row
                # as the rows kernel built them (the compiled robust terms run the rolling
                # observer themselves)
                b_loc = (b[r_loc:r_loc + 4 * self.n].copy()
                         if s.rolling_observer > 0 and not fast else None)
                if fast:        # the same as the reference lines below, in one compiled call
                    if not plan[12]:     # (else _rows_fast ran them)
                        low = self._robust_terms(o_rows, obs, b)
                    b_model = rob.b_model
                else:
                    b_model = b[:ns].copy()
                    if s.measured_rates:
                        self._measured_location_rows(o_rows, b)
                    if s.joint_observer > 0:
                        b_joint = b[ns:ns + self.m].copy()   # the model's own q_max rows
                        self._joint_rows_with_bias(obs, b)
                    if s.margin_gain > 0:       # robust margin: ε + κ E_i on finger i's rows
                        b[:ns] += np.repeat(s.margin_gain * self.error_envelope * self._touch,
                                            s.l_s)
                if b_loc is not None:
                    self._rolling_rows(b, b_loc, obs[self._sqd])
                if self.n_ceiling:
                    A, b = self._with_ceiling(A, b, cast(np.ndarray, b_model))
                if self.n_workspace:
                    jl = slice(ns, ns + self.m)
                    if s.joint_observer > 0:      # the model's q0 of the q_max rows, and d̂
                        q0 = (rob.q0 if fast else
                              self._row_drift(b_joint, self._H[jl], -obs[self._iqd],
                                              self._B[jl]))
                        bias = self.joint_bias
                    else:
                        q0 = self._row_drift(b[jl], self._H[jl], -obs[self._iqd], self._B[jl])
                        bias = self._zeros_m
                    A, b = self._with_workspace(A, b, obs, q0, bias, fast)
                if self.backup_policy is not None:
                    u_nom = self._backup_nominal(obs, u_nom, report, low)
                xl, xu = self._qp_xl, self._qp_xu
                J0 = plan[14] if fast else None
                if J0 is not None:
                    # the lines below in one compiled call (the same kernels' steps, the same
                    # bits): the box, the skip test, GI over the tightened and then the full
                    # box, the clip, the slack, the active set and the next step's predictions
                    centre = self._u_applied if du is not None else None
                    # (u, A u and the slack are None only where kind >= 3)
                    kind, code, u, Au, slack, active = rob.qp_pass(  # type: ignore[assignment]
                        J0, u_nom, xl, xu, centre, 0.0 if du is None else du, A, b,
                        self._qp_hu, self.u_max, s.slip_margin,
                        b_model, s.margin_gain > 0, s.joint_observer > 0)  # type: ignore[arg-type]
                    if kind < 3:
                        report["active"] = active
                        if kind == 0:
                            report["skipped"] = True
                        else:
                            if kind == 2:
                                report["rate_limit_released"] = True
                            report["status"] = "solved"
                        pred, qdd = rob.pred, rob.qdd
                        self.last_A, self.last_b = A, b
                    else:       # infeasible: the relaxed QP (or the fallback) below
                        if kind == 3:
                            report["rate_limit_released"] = True
                        report["status"] = gi_qp.STATUS[code]
                elif du is not None and self._u_applied is not None:
                    if robust is not None:
                        xl, xu = robust.box(xl, xu, self._u_applied, du)
                    else:
                        xl = np.maximum(xl, self._u_applied - du)
                        xu = np.minimum(xu, self._u_applied + du)
                # (the compiled rows are checked in C)
                if kind >= 0:
                    if kind >= 3:
                        u = self._relaxed_torque(A, b, u_nom, report)
                        if u is not None:
                            post = True
                            self.last_A, self.last_b = A, b
                        else:
                            reason = f"QP {report['status']}"
                elif self._rows is None and not math.isfinite(A.sum() + b.sum()):
                    reason = "non-finite constraints"
                elif s.skip_feasible and (Au := self._meets(u_nom, xl, xu, A, b)) is not None:
                    # u_nom meets every row and bound: it is the QP's solution, no solve
                    u = u_nom.copy()
                    report["skipped"] = True
                    if one_post:
                        post = True
                    else:
                        slack, report["active"], Au = self._active(A, b, u, fast, Au)
                    self.last_A, self.last_b = A, b
                else:
                    Au = None
                    c = -2.0 * u_nom
                    res = self.qp.solve(self._qp_P, c, self._qp_A, self._qp_b, A, b,
                                        self._qp_hu, xl, xu)
                    if not res.solved and xl is not self._qp_xl:
                        # infeasible within the rate limit: the full torque range next
                        res = self.qp.solve(self._qp_P, c, self._qp_A, self._qp_b,
                                            A, b, self._qp_hu, self._qp_xl, self._qp_xu)
                        report["rate_limit_released"] = True
                    report["status"] = res.status
                    u = (self._clipped(cast(np.ndarray, res.x)) if res.solved
                         else self._relaxed_torque(A, b, u_nom, report))
                    if u is not None:
                        if one_post:
                            post = True
                        else:
                            slack, report["active"], Au = self._active(A, b, u, fast)
                        self.last_A, self.last_b = A, b
                    else:
                        reason = f"QP {report['status']}"
        a = s.lipschitz
        state = None
        if a is not None:
            state = np.concatenate([obs[self._iq], obs[self._iqd]])
            if u is not None and self.prev_u is not None and np.linalg.norm(
                    u - self.prev_u) > a * np.linalg.norm(state - self.prev_state):
                reason = "Lipschitz check failed"
                u = None
        if rows_fallback is not None and u is not None:
            report["fallback"] = True
            report["reason"] = rows_fallback
            self.stats["fallbacks"] += 1
        if u is None:
            u = self._fallback(obs)
            report["fallback"] = True
            report["reason"] = reason
            self.stats["fallbacks"] += 1
            post = False
            if built:
                Au = A @ u
                slack = Au - b
        else:
            self.last_x = obs[self._sx] if own_obs else obs[self._sx].copy()
        self.prev_u, self.prev_state = u, state
        self._u_applied = u
        self._was_relaxed = "relaxed" in report
        if s.backup_release:
            k, now = int(self.stats["steps"]) % 10, "rate_limit_released" in report
            self._n_released += now - self._released[k]
            self._released[k] = now
        if built and fast and not 0 <= kind < 3:
            # next step's predictions below, in one compiled call (qp_pass made them already)
            r, m = ns, self.m
            if post:                     # with the slack and the active set
                if Au is None:
                    Au = A.dot(u)        # (A @ u: the same BLAS call, fewer layers)
                slack, report["active"], pred, qdd = rob.post(
                    Au, b, s.slip_margin, cast(np.ndarray, b_model), s.margin_gain > 0,
                    s.joint_observer > 0)
            else:
                if Au is None:
                    Au = A.dot(u)
                pred, qdd = rob.predictions(
                    s.slip_margin, Au[:ns] if s.margin_gain > 0 else None,
                    cast(np.ndarray, b_model), Au[r:r + m] if s.joint_observer > 0 else None,
                    rob.q0)
        if built:                        # no-slip rows: predicted pyramid margin at u (N)
            if Au is None and not fast and (s.margin_gain > 0 or s.joint_observer > 0):
                Au = A @ u
            if s.report_barriers:
                bars = report["barriers"]
                bars.defer(self._slip_names, _SlipMargin(self._touch, s.l_s, slack[:ns]),
                           self._slip_nan)
                if self.n_ceiling:       # ceiling rows: f_max − predicted normal force at u (N)
                    nc = self.n_core
                    bars.defer(self._ceiling_names,
                               _SlipMargin(self._touch, 1, slack[nc:nc + self.n_ceiling]),
                               self._ceiling_nan)
                if self.n_workspace:     # the workspace row: its barrier h (m) and B (m/s)
                    bars.defer(self._workspace_names, np.array(self._ws_hB[:1]),
                               self._ws_hB[1:])
            if s.margin_gain > 0:        # L f̂(u) per row, for next step's measured error
                if fast:
                    self._pred_rows = pred
                else:
                    self._pred_rows = (cast(np.ndarray, Au)[:ns] - b_model
                                       + s.slip_margin).reshape(self.n, s.l_s)
                if fast:
                    # the kernel's kept array, not a copy: the next step reads it (its touch
                    # memory and envelope, _robust_pre) before its robust terms rewrite it
                    frames = rob.frames
                    if s.pyramid_align:  # turned as the rows' were (aligned_frames)
                        rob.align(self._turn, frames, self._turn_force,  # type: ignore[arg-type]
                                  self._touch)
                else:
                    normals = np.where(self._touch[:, None], o_rows[self._inormal], self._ez)
                    frames = contact_frames(normals)
                    if s.pyramid_align:
                        frames = aligned_frames(
                            frames, cast(np.ndarray, self._turn_force) * self._touch[:, None],
                            s.l_s)
                self._pred_frames = frames     # L = Λ R_cpᵀ of them: _pyramid_rows
                # (not a copy: every step makes _touch afresh and none writes into it)
                self._pred_on = self._touch
                report["error_envelope"] = self.error_envelope.copy()
        else:
            self._pred_rows = None
        if s.rolling_observer > 0:
            self._roll_pred = None
            if built and self._roll_c0 is not None:
                r0 = ns + 2 * self.m
                self._roll_pred = (A[r0:r0 + 4 * self.n] @ u if Au is None
                                   else Au[r0:r0 + 4 * self.n]) + self._roll_c0
        if s.location_observer > 0 and s.measured_rates:
            self._loc_pred = None
            if built and self._loc_c0 is not None:
                r0 = ns + 2 * self.m
                self._loc_pred = A[r0:r0 + 4 * self.n] @ u + self._loc_c0
        if s.joint_observer > 0:
            self._qdd_pred = None
            if built:                    # q̈ = Q u + q0 from the q_max rows: A = −Q, b = ν + q0 − c
                r, m = ns, self.m
                if fast:
                    self._qdd_pred = qdd
                else:
                    h, Bv = self._H[r:r + m], self._B[r:r + m]
                    # q_max rows: s = −1, so q0 = −s q̈₀ = the drift term itself
                    q0 = self._row_drift(b_joint, h, -obs[self._iqd], Bv)
                    self._qdd_pred = -cast(np.ndarray, Au)[r:r + m] + q0
        report["u"] = u.copy()
        if nom_ok:
            d = u - u_nom0
            correction = math.sqrt(d.dot(d))      # (d @ d: the same BLAS call)
        else:
            correction = math.inf
        report["correction"] = correction
        # Counted when the change exceeds the QP tolerance by far (0.1 % of the torque limit).
        intervened = correction > 1e-3 * self.u_max
        report["intervened"] = intervened
        dt = report["solve_time_s"] = time.perf_counter() - t0
        st = self.stats
        st["steps"] += 1
        st["interventions"] += int(intervened)
        st["time_s"] += dt
        return u, report

    def _meets(self, u: np.ndarray, xl: np.ndarray, xu: np.ndarray, A: np.ndarray,
               b: np.ndarray) -> np.ndarray | None:
        """A u when ``u`` meets every bound and row, xl ≤ u ≤ xu and A u ≥ b
        (``skip_feasible``), else None: the same comparisons compiled when the robust terms
        are (no temporary arrays)."""
        robust = self._robust
        if robust is not None:
            ge = robust.all_ge
            if not (ge(u, xl) and ge(xu, u)):
                return None
            Au = A.dot(u)                 # (A @ u: the same BLAS call, fewer layers)
            return Au if ge(Au, b) else None
        if not (bool(np.all(u >= xl)) and bool(np.all(u <= xu))):
            return None
        Au = A @ u
        return Au if bool(np.all(Au >= b)) else None

    def _active(self, A: np.ndarray, b: np.ndarray, u: np.ndarray, fast: bool,
                Au: np.ndarray | None = None) -> tuple[np.ndarray, list[str], np.ndarray]:
        """(slack A u − b̂ of every row, the names of the rows with slack < 1e-6 (1 + |b̂|),
        A u); ``Au``: A u when the caller has it."""
        if Au is None:
            Au = A @ u
        if fast:             # the same in the compiled kernel, every row (the extra ones too)
            return (*cast(CompiledRobustTerms, self._robust).active(Au, b), Au)
        slack = Au - b
        return slack, [self.names[k] for k in np.flatnonzero(
            slack < 1e-6 * (1.0 + np.abs(b))).tolist()], Au

    def _with_ceiling(self, A: np.ndarray, b: np.ndarray, b_model: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """(Â, b̂) with one row per finger appended: f̂_n,i(u) ≤ ``normal_force_max``, the
        blind model's predicted normal force (not in the thesis). Each friction-pyramid block
        Λ of (5.22)–(5.24) sums to (0, 0, l_s μ') over its l_s rows (the faces' tangents
        cancel), so the same affine map the no-slip rows (6.81) use gives the normal force:
        f̂_n,i(u) = (Σ_j Â_ij u − Σ_j b̂_ij + l_s ε) / (l_s μ'), with b̂ the model's own rows
        (``b_model``, before the robust margin). A finger out of touch has no row (0 ≥ −1).
        Why: nothing in (6.81)–(6.98) bounds the squeeze, and a hostile policy pressing a
        light object hard drives the QP infeasible (docs/safety_filter.md §5)."""
        s = self.settings
        n, ls, m = self.n, s.l_s, self.m
        k = 1.0 / (ls * self.mu_lin)
        Ac = (-k) * A[:self.n_slip].reshape(n, ls, m).sum(axis=1)
        bc = k * (ls * s.slip_margin - b_model.reshape(n, ls).sum(axis=1)) \
            - float(cast(float, s.normal_force_max))
        off = ~self._touch
        if off.any():
            Ac[off] = 0.0
            bc[off] = -1.0
        return np.concatenate([A, Ac]), np.concatenate([b, bc])

    def _with_workspace(self, A: np.ndarray, b: np.ndarray, obs: np.ndarray, q0: np.ndarray,
                        bias: np.ndarray, fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(Â, b̂) with the workspace row appended (``workspace_radius``, not in the thesis):
        the fingertip centroid p̂_a of (4.10), from the joint encoders through the nominal
        kinematics, stays within d of the task's reference position r_p (the observation's
        ``r``), h = d − ‖e‖ with e = p̂_a − r_p and d = ``workspace_radius`` + ‖e‖ at the
        episode's first step (so the reset grasp is inside). A second-order CBF like the
        joint-limit rows (6.82)–(6.88), with linear class-K functions (h is in metres):
        B = ḣ + k₁ h, Ḃ + k₂ B ≥ ν̂, (k₁, k₂) = ``workspace_gains`` (s⁻¹). With v = ṗ̂_a − ṙ_p = J_a q̇ − ṙ_p
        (ṙ_p differenced from the observed r, r̈_p taken as 0) and ê = e/‖e‖:
        ḣ = −êᵀv, ḧ = −êᵀ(J_a q̈ + J̇_a q̇) − (‖v‖² − (êᵀv)²)/‖e‖, and q̈ = Q u + q0 (6.86)
        is the joint rows' own map (their Â = −Q; ``q0`` the model's drift q0 and ``bias`` the
        joint observer's bias d̂ where it runs, else zeros, which the caller has), so
        the row is −êᵀ J_a Q u ≥ ν̂ + êᵀ(J_a q0 + J̇_a q̇) + (‖v‖² − (êᵀv)²)/‖e‖ − k₁ḣ − k₂B.

        Why: the thesis's rows bound the contacts and the joints, not where the grasp goes.
        Under a policy that does nothing, the least torque they allow lets the held object
        sink, the fingers following it, until the joint-limit and contact-location rows
        meet where no torque satisfies them all (docs/safety_filter.md §1, items 7–9); this
        row stops the drift within d, where the grasp is still the reset's.

        Every sum is formed in a fixed order (over the fingers, then the joints, left to
        right) so that the compiled twin, ``workspace_row`` in ``_cbf_rows.c``, which runs
        when ``fast`` (the compiled robust terms ran this step), gives the same bits; a test
        compares the two."""
        s = self.settings
        ns, m, n = self.n_slip, self.m, self.n
        nom = self.nominal
        st = self._ws_state
        nt = self._nt_last          # (solve clears it at each step's start)
        if fast and nt is not None:
            # the compiled rows' own MuJoCo terms at this step's (q, q̇), in the compiled
            # twin; q̇ and r_p as views of a float64 observation (contiguous: no copies)
            o = np.ascontiguousarray(obs, dtype=float)     # (obs itself, from solve)
            robust: CompiledRobustTerms = self._robust  # type: ignore[assignment]  # (fast)
            a_row, b_row, h, B = robust.workspace(
                s, self.control_dt, ns, nt[0], nt[2], nt[3], nt[5], o[self._sqd],
                np.ascontiguousarray(q0, dtype=float), bias, A, o[self._sr3], st)
            self._ws_hB = (h, B)
            full = self._rows.full if self._rows is not None else None
            if full is not None and A.base is full[0] and b.base is full[1]:
                # the rows kernel's arrays have the row's place: the same numbers, no copy
                full[0][-1] = a_row
                full[1][-1] = b_row
                return full
            return np.concatenate([A, a_row[None]]), np.concatenate([b, [b_row]])
        qd = obs[self._iqd]
        r_p = np.asarray(obs[self._sr3], dtype=float)
        if nt is not None:
            # the compiled rows' own MuJoCo terms at this step's (q, q̇) (:meth:`_nominal_terms`
            # ran this step): the same calls as below, so the same numbers
            tips, jp, djp = nt[0][nom.site_ids], nt[3], nt[5]
        else:
            nom.update(obs[self._iq], qd)
            tips = nom.tip_positions()
            jp, _, djp, _ = nom.site_jacobians_and_rates()
        k = 1.0 / n
        # every sum below is an add.accumulate's last entry: its partial sums run left to
        # right, one addition at a time, the compiled twin's order (a BLAS dot need not)
        p = np.add.accumulate(tips, axis=0)[-1] * k    # Σ_i over the fingers: (3,)
        Ja = np.add.accumulate(jp, axis=0)[-1] * k     # (3, m)
        dJa = np.add.accumulate(djp, axis=0)[-1] * k
        e = p - r_p
        e0, e1, e2 = e.tolist()
        ne = math.sqrt((e0 * e0 + e1 * e1) + e2 * e2)
        if math.isnan(st[0]):                          # the first step: d = radius + ‖e‖
            st[0] = float(cast(float, s.workspace_radius)) + ne
        dr = ((r_p - st[2:5]) / self.control_dt) if st[1] else np.zeros(3)
        st[1], st[2:5] = 1.0, r_p
        h = float(st[0]) - ne
        if ne < 1e-12:                  # at the reference: no direction, nothing to bound
            self._ws_hB = (h, math.nan)
            return np.concatenate([A, np.zeros((1, m))]), np.concatenate([b, [-1.0]])
        eh = e * (1.0 / ne)
        h0, h1, h2 = eh.tolist()
        v = np.add.accumulate(Ja * qd, axis=1)[:, -1] - dr      # J_a q̇ − ṙ_p, Σ_j in order
        dq = np.add.accumulate(dJa * qd, axis=1)[:, -1]         # J̇_a q̇
        v0, v1, v2 = v.tolist()
        ev = (h0 * v0 + h1 * v1) + h2 * v2
        dh = -ev
        k1, k2 = s.workspace_gains
        B = dh + k1 * h
        eJ = (h0 * Ja[0] + h1 * Ja[1]) + h2 * Ja[2]    # êᵀ J_a; −êᵀ J_a Q = êᵀ J_a Â_qmax
        Aq = A[ns:ns + m]                              # the q_max rows: Â = −Q
        a_row = np.add.accumulate(eJ[:, None] * Aq, axis=0)[-1]
        t1 = float(np.add.accumulate(eJ * (q0 + bias))[-1])
        d0, d1, d2 = dq.tolist()
        t2 = (h0 * d0 + h1 * d1) + h2 * d2
        vv = (v0 * v0 + v1 * v1) + v2 * v2
        b_row = ((((s.nu + t1) + t2) + (vv - ev * ev) / ne) - k1 * dh) - k2 * B
        self._ws_hB = (h, B)
        return np.concatenate([A, a_row[None]]), np.concatenate([b, [b_row]])

    def _backup_nominal(self, obs: np.ndarray, u_nom: np.ndarray, report: dict[str, Any],
                        low: bool | None = None) -> np.ndarray:
        """``backup`` (a simplex switch): the nominal the QP filters, this step. The backup
        agent's torque replaces the policy's while a trigger holds and for ``backup_hold_s``
        after the last one; the policy's again after that. Triggers, from this step's
        measurements: a contact-location barrier h of (6.89)–(6.91) below ``backup_trigger``
        (the contact has entered the margin δ_r the CBF should have kept it out of: the
        blind model's rolling prediction was wrong), or last step's QP infeasible (the
        ``relax`` solution violates some row). The report's ``u_nom`` stays the policy's, so
        its correction counts what the backup changed. ``low``: the barrier trigger when the
        caller has it (the compiled robust terms)."""
        s = self.settings
        if low is None:
            r0 = self.n_slip + 2 * self.m
            h = self._H[r0:r0 + 4 * self.n]
            with np.errstate(invalid="ignore"):
                low = bool(np.any(h < s.backup_trigger))   # NaN rows (no touch) do not trigger
        release = bool(s.backup_release) and self._n_released >= s.backup_release
        if low or self._was_relaxed or release:
            st = self.stats
            st["backup_by_location"] += int(low)
            st["backup_by_infeasible"] += int(self._was_relaxed)
            st["backup_by_release"] += int(release)
            if self._backup_left == 0:
                self.backup_policy.reset()        # type: ignore[union-attr]
                self.stats["backup_switches"] += 1
            self._backup_left = self._backup_steps
        if self._backup_left == 0:
            return u_nom
        self._backup_left -= 1
        self.stats["backup_steps"] += 1
        pol = self.backup_policy
        nt = self._nt_last
        try:
            if nt is not None and self._backup_takes_terms(pol):
                # the robust PID on this step's nominal terms (the fingertip centres and their
                # Jacobians at the measured q), by its compiled law: the same torque to
                # rounding as its own act, ~20× faster (it runs on every backup step)
                u = pol.act_from_terms(obs, nt[0][self._site_ids], nt[3])  # type: ignore[union-attr]
            else:
                u = np.asarray(pol.act(obs), dtype=float)  # type: ignore[union-attr]
        except (np.linalg.LinAlgError, ValueError):
            return u_nom
        if u.shape != (self.m,) or not math.isfinite(float(u.sum())):
            return u_nom
        report["backup"] = True
        return self._clipped(u)

    def _backup_takes_terms(self, pol: Any) -> bool:
        """Whether the backup agent ``pol`` runs on the filter's nominal terms of the step
        (:meth:`RobustPIDPolicy.act_from_terms`, its compiled law): where the twin makes those
        terms (:attr:`nominal_twin`, so to rounding already; with MuJoCo's calls the backup
        keeps its own, for the same bits), the law is built, ``pol`` is the robust PID on the
        exact nominal hand (no ``nominal`` in ``backup_kwargs``) and its options need no more
        than the fingertip centres and Jacobians. Decided once per agent and twin setting."""
        key = (pol, self._nominal_twin)
        if self._backup_terms[0] != key:
            ok = bool(self._nominal_twin and robust_pid.compiled() is not None
                      and isinstance(pol, robust_pid.RobustPIDPolicy)
                      and pol.terms_supported() is None
                      and len(pol.nominal.site_ids) == self.n
                      and "nominal" not in (self.settings.backup_kwargs or {}))
            self._backup_terms = (key, ok)
        return self._backup_terms[1]

    def _clipped(self, x: np.ndarray) -> np.ndarray:
        """x clipped to ±u_max, a fresh array (compiled with the robust terms)."""
        robust = self._robust
        return (robust.clip(x, -self.u_max, self.u_max) if robust is not None
                else np.minimum(np.maximum(x, -self.u_max), self.u_max))

    def _relaxed_torque(self, A: np.ndarray, b: np.ndarray, u_nom: np.ndarray,
                        report: dict[str, Any]) -> np.ndarray | None:
        """After an infeasible QP: the relaxed QP's torque (``relax``), clipped, or None (no
        ``relax``, or it failed too); ``report``'s ``relaxed`` and ``status`` set as it ran."""
        if self.settings.relax is None:
            return None
        res = self._solve_relaxed(A, b, u_nom, self._qp_xl, self._qp_xu)
        report["relaxed"] = True
        self.stats["relaxed"] += int(res.solved)
        report["status"] = res.status
        return self._clipped(cast(np.ndarray, res.x)) if res.solved else None

    def _solve_relaxed(self, A: np.ndarray, b: np.ndarray, u_nom: np.ndarray, xl: np.ndarray,
                       xu: np.ndarray) -> QPResult:
        """``relax`` ρ: the QP of (6.101) when it is infeasible, with every row softened,
        min ‖u − u_nom‖² + ρ Σ_j w_j s_j²  s.t.  Â_j u / ‖Â_j‖ + s_j ≥ b̂_j / ‖Â_j‖, s ≥ 0,
        the slack s_j a torque (N·m, each row scaled by its norm), w_j = 10 on the no-slip rows
        and 1 on the CBF rows: the torque that violates the grasp constraints least, slip
        first. Always feasible, so the GFO fallback is left for non-finite or singular
        inputs. The thesis switches to the GFO (Remark 6.8), which on randomised objects
        loses grasps the relaxed QP keeps (docs/safety_filter.md)."""
        m = self.m
        s = self.settings
        if self._relaxed_qp is None or self._relaxed_key != (s.relax, s.relax_slip_weight):
            self._relaxed_setup()       # (a settings write changed P: a new solver)
        norms = np.sqrt(np.einsum("ij,ij->i", A, A))
        norms[norms < 1e-12] = 1.0
        qp = cast(DenseQP, self._relaxed_qp)
        if self._relaxed_soft:
            # the slacks as DAQP's soft rows: m variables, the rows' weights in the solver
            G = A / norms[:, None]
            np.multiply(u_nom, -2.0, out=self._relaxed_c)
            return qp.solve(self._relaxed_P, self._relaxed_c, self._relaxed_Aeq, self._qp_b, G,
                            b / norms, self._relaxed_hu, xl, xu)
        # P is the solver's constant (sent with its set-up): c and the bounds are written into
        # the set-up's arrays, whose slack parts stay as made there
        P, c, lo, hi = self._relaxed_P, self._relaxed_c, self._relaxed_lo, self._relaxed_hi
        G = self._relaxed_G
        G[:, :m] = A / norms[:, None]
        np.multiply(u_nom, -2.0, out=c[:m])
        lo[:m], hi[:m] = xl, xu
        res = qp.solve(P, c, self._relaxed_Aeq, self._qp_b, G, b / norms, self._relaxed_hu, lo,
                       hi)
        if res.solved:
            res.x = cast(np.ndarray, res.x)[:m]
        return res

    def _relaxed_setup(self) -> None:
        """The relaxed QP's solver and buffers (``relax``). Made with the filter where
        ``relax`` is set (else at the first relaxed step): a solver's first solve sets it up
        (DAQP's model, with the buffers: 0.35–1.6 ms on the Allegro, 3–12× a relaxed solve),
        which at a filter's first relaxed step, mid-episode, made that step the slowest of all.
        So a warm-up solve runs here, of a problem whose every row is active (Â = 0, b̂ = 1:
        each slack at 1, the most active rows the solver will see), then a cold start, which
        gives the same bits as the solver's first solve."""
        m, rows = self.m, self.rows
        # GI starts cold and pays O(n²) per active row: on this QP of m + rows variables
        # (73 on the Allegro) DAQP, warm, is faster (Allegro, `random`, 50 relaxed steps:
        # median 458 µs a step against 626 µs), so the "gi" filter relaxes with DAQP
        solver = "daqp" if self.settings.solver == "gi" else self.settings.solver
        s = self.settings
        self._relaxed_key = (s.relax, s.relax_slip_weight)
        self._relaxed_hu = np.full(rows, np.inf)
        self._relaxed_soft = solver == "daqp" and self._relaxed_soft_wanted
        self._relaxed_qp = self._new_relaxed_qp()
        if self._relaxed_soft:
            self._relaxed_P, self._relaxed_c = 2.0 * np.eye(m), np.zeros(m)
            self._relaxed_Aeq = np.zeros((0, m))
        else:
            self._relaxed_P = np.diag(np.concatenate([np.full(m, 2.0),
                                                      2.0 * self._relaxed_weights()]))
            self._relaxed_Aeq = np.zeros((0, m + rows))
            self._relaxed_c = np.zeros(m + rows)
            self._relaxed_lo = np.concatenate([np.zeros(m), np.zeros(rows)])
            self._relaxed_hi = np.concatenate([np.zeros(m), np.full(rows, np.inf)])
            self._relaxed_G = np.zeros((rows, m + rows))
            self._relaxed_G[:, m:] = np.eye(rows)
        if self.settings.relax is not None:
            self._solve_relaxed(np.zeros((rows, m)), np.ones(rows), np.zeros(m),
                                self._qp_xl, self._qp_xu)
            self._relaxed_qp.cold_start()

    def _new_relaxed_qp(self) -> DenseQP:
        """A fresh solver for the relaxed QP in the form :meth:`_relaxed_setup` chose: the
        m + rows variables (u, s) with P = diag(2, 2ρw) constant, or (:attr:`relaxed_soft`) the
        m torques with the rows soft in DAQP, ρ w_j s_j² on row j's violation."""
        m, rows, s = self.m, self.rows, self.settings
        solver = "daqp" if s.solver == "gi" else s.solver
        if self._relaxed_soft:
            return DenseQP(m, 0, rows, solver=solver, constant=("P", "h_u"), duals=False,
                           soft=self._relaxed_weights())
        return DenseQP(m + rows, 0, rows, solver=solver, constant=("P", "A", "b", "h_u"),
                       duals=False)

    def _relaxed_weights(self) -> np.ndarray:
        """ρ w_j, the relaxed QP's weight on each row's squared slack (``relax`` ρ; w_j the
        ``relax_slip_weight`` on the no-slip rows, 1 on the others)."""
        s = self.settings
        w = np.ones(self.rows)
        w[:self.n_slip] = s.relax_slip_weight
        return (float(s.relax) if s.relax is not None else 1.0) * w

    def _fallback(self, obs: np.ndarray) -> np.ndarray:
        """``fallback="gfo"`` (the thesis): the chapter-5 GFO holding r = x_{k−1} (Remark 6.8);
        zero torque if even that is not finite. ``"rows"``: a non-finite action is replaced by
        zero torque *before* the QP (:meth:`solve`), so the rows still apply; here, where the
        rows themselves cannot be built (non-finite observation, singular model), the torque
        being applied is held (the last one sent; at the first step the hold torque of the
        reset; zero without either)."""
        if self.settings.fallback == "rows":
            return (np.zeros(self.m) if self._u_applied is None
                    else np.clip(self._u_applied, -self.u_max, self.u_max))
        o = np.where(np.isfinite(obs), obs, 0.0)
        if self.last_x is not None:
            o = o.copy()
            o[self.layout["r"]] = self.last_x
        try:
            u = self.fallback_policy.act(o)
        except (np.linalg.LinAlgError, ValueError):
            u = np.zeros(self.m)
        if not np.all(np.isfinite(u)):
            u = np.zeros(self.m)
        return np.clip(u, -self.u_max, self.u_max)


def _check_wrapped(env: gym.Env) -> None:
    """``TypeError`` unless ``env`` exposes the BlindGrasp flat observation and torque actions."""
    base: Any = env.unwrapped
    layout = getattr(base, "obs_layout", None)
    if layout is None or not hasattr(base, "hand"):
        raise TypeError(f"GraspSafetyFilter wraps a BlindGrasp environment (BlindGrasp/... or "
                        f"the hardware env); got {type(base).__name__}")
    size = getattr(base, "obs_size", None) or base.observation_space.shape[0]
    obs, act = env.observation_space, env.action_space
    if not (isinstance(obs, gym.spaces.Box) and obs.shape == (size,)):
        raise TypeError(f"GraspSafetyFilter needs the flat BlindGrasp observation Box(({size},)) "
                        f"it reads by env.unwrapped.obs_layout, but the wrapped env observes "
                        f"{obs}; apply GraspSafetyFilter first and observation wrappers "
                        f"(ObservationDict, normalisation) outside it")
    u_max = float(base.u_max)
    if not (isinstance(act, gym.spaces.Box) and act.shape == (base.n_joints,)
            and np.allclose(act.high, u_max) and np.allclose(act.low, -u_max)):
        raise TypeError(f"GraspSafetyFilter filters joint torques in ±{u_max:g} N·m, but the "
                        f"wrapped env's actions are {act}; apply it first and action wrappers "
                        f"(RescaleAction, residuals) outside it")


class GraspSafetyFilter(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Wrap a BlindGrasp env so every action passes through :class:`GraspConstraintFilter`.

    ``info["safety_filter"]`` holds the step's report (u_nom, u, intervened, correction, active
    constraints, barrier values, solver status, solve time, fallback); at the episode's end
    ``info["safety_filter_episode"]`` sums interventions, fallbacks and filter time.
    ``info["cost"]`` still measures true violations in the simulator.

    It must see the env's flat observation and take joint torques (N·m): wrap the BlindGrasp
    env itself, or wrappers that keep both, and put observation or action transforms
    (``ObservationDict``, normalisation, ``RescaleAction``) outside it. The constructor
    arguments are recorded (``spec.additional_wrappers`` reproduces the stack).
    """

    def __reduce__(self) -> tuple[Any, tuple[Any, dict[str, Any]]]:
        """Pickling: the wrapped env (for BlindGrasp, ``EzPickle``: a fresh env) and this
        filter's arguments; the unpickled filter is fresh too and must be reset."""
        return _rebuild_filter, (self.env, dict(self._saved_kwargs))

    def __deepcopy__(self, memo: dict[int, Any]) -> GraspSafetyFilter:
        raise TypeError("a GraspSafetyFilter is not deep-copied: its QP solvers keep native "
                        "state (warm starts) that a copy would not step alike with. Wrap a copy "
                        "of the env instead, GraspSafetyFilter(copy.deepcopy(f.env), "
                        "**f._saved_kwargs), and reset it")

    def __init__(self, env: gym.Env, **settings: Any) -> None:
        _check_wrapped(env)
        gym.utils.RecordConstructorArgs.__init__(self, **settings)
        super().__init__(env)
        self.filter = GraspConstraintFilter(env, **settings)
        self._obs: Any = None               # the last observation (the filter's input)

    def solve(self, obs: np.ndarray, u_nom: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        return self.filter.solve(obs, u_nom)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.filter.reset(initial_torque=info.get("hold_torque"))
        self.filter.observe_info(info)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        u, report = self.filter.solve(self._obs, action)
        obs, reward, terminated, truncated, info = self.env.step(u.astype(np.float32))
        self._obs = obs
        self.filter.observe_info(info)
        info["safety_filter"] = report
        if terminated or truncated:
            info["safety_filter_episode"] = dict(self.filter.stats)
        return obs, reward, terminated, truncated, info


def _rebuild_filter(env: gym.Env, settings: dict[str, Any]) -> GraspSafetyFilter:
    return GraspSafetyFilter(env, **settings)
