"""The safety filter's constraint rows in compiled code (``blindgrasp_gym/_cbf_rows.c``).

:meth:`GraspConstraintFilter.constraints <blindgrasp_gym.wrappers.safety_filter.
GraspConstraintFilter.constraints>` builds, every control step, the blind model of §6.4.2
(:func:`~blindgrasp_gym.wrappers.grasp_model.grasp_dynamics`) and the rows of (6.101): no slip
(6.81), joint limits (6.82)–(6.88), contact location (6.89)–(6.98). In NumPy that is ~100 small
array operations, ~0.4 ms — four times the QP solve. The C kernel does the same arithmetic in a
few microseconds; the MuJoCo calls of the nominal hand (kinematics, site Jacobians and their
rates, M⁻¹, C q̇) stay in Python (:meth:`NominalHand.site_jacobians_and_rates`).

The kernel takes the Jacobians at the fingertip *site* and moves them to the touched point p_c
on the same body: J(p_c) = J_s − [r]× J_r and J̇(p_c) q̇ = J̇_s q̇ − (ω × r) × ω − r × J̇_r q̇ with
r = p_c − p_t, ω = J_r q̇ (a rigid body's point velocity v_p = v_s + ω × r, differentiated).

The same module holds the robust configuration's per-step ingredients
(:class:`CompiledRobustTerms`: touch memory, the error envelope, the measured contact-location
rows, the joint and rolling observers, the margin, the backup trigger, the active set and the
next step's predictions, the mass observer) and the step's elementwise helpers (the touched forces, the
mass observer's summed force, the finiteness checks, the rate-limited torque box, the clip, the
skip test's comparisons), bit-identical to their NumPy reference expressions. What these pack
from the settings each step is packed again only after a write to a ``FilterSettings`` or
``ClassK`` field (:func:`settings_writes`).

It covers the blind model with the built-in class-K functions (:func:`linear`, :func:`cubic`);
the exact-model mode (privileged object state) and custom α functions use the Python reference,
which ``tests/test_safety_filter.py`` compares with this path row by row.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, cast

import math

import numpy as np

from ..compiled import import_extension

if TYPE_CHECKING:
    from .grasp_model import BlindObjectModel
    from .safety_filter import FilterSettings

__all__ = ["load_rows_kernel", "load_robust_kernel", "ROBUST_FUNCTIONS", "CompiledRows",
           "CompiledRobustTerms", "settings_written", "settings_writes",
           "alpha_code", "MAX_FINGERS", "MAX_JOINTS",
           "MAX_PYRAMID_FACES"]

# The kernel's fixed array sizes (MAXN, MAXM, MAXLS in _cbf_rows.c); larger problems use the
# NumPy reference.
MAX_FINGERS, MAX_JOINTS, MAX_PYRAMID_FACES = 4, 16, 8

# How many writes to a FilterSettings or ClassK field there have been (in this process): what
# the compiled paths pack from the settings each step (the kernels' parameter arrays, which
# ingredients run compiled) is packed again only after a write, not on every step.
_writes = [0]


def settings_written() -> None:
    """Note a write to a ``FilterSettings`` or ``ClassK`` field (their ``__setattr__``)."""
    _writes[0] += 1


def settings_writes() -> int:
    """The count :func:`settings_written` keeps: equal counts, the same settings."""
    return _writes[0]


def load_rows_kernel() -> tuple[Any, str]:
    """(the compiled ``cbf_rows`` function or None, why not)."""
    module, why = import_extension("_cbf_rows")
    if module is not None and not hasattr(module, "align_frames"):
        return None, ("blindgrasp_gym._cbf_rows is an older build (its cbf_rows takes other "
                      "arguments): pip install -e . rebuilds it")
    return (module.cbf_rows if module is not None else None), why


#: The compiled functions of the robust configuration's per-step path, in the order
#: :func:`load_robust_kernel` gives them.
ROBUST_FUNCTIONS = ("robust_terms", "robust_pre", "robust_post", "touch_forces", "force_sum",
                    "all_ge", "finite_sum", "box", "clip", "robust_pre_step", "workspace_row",
                    "align_frames", "qp_pass")


def load_robust_kernel() -> tuple[Any, ...] | None:
    """The compiled functions named in :data:`ROBUST_FUNCTIONS`, or None (not built, an older
    build, or ``BLINDGRASP_PURE_PYTHON``)."""
    module, _ = import_extension("_cbf_rows")
    fns = tuple(getattr(module, k, None) for k in ROBUST_FUNCTIONS)
    return fns if all(f is not None for f in fns) else None


def alpha_code(alpha: Any) -> tuple[int, float] | None:
    """(kind, k) of a built-in class-K function (0: linear k h, 1: cubic k h³), else None."""
    kind = getattr(alpha, "kind", None)
    if kind in ("linear", "cubic"):
        return (0 if kind == "linear" else 1), float(alpha.k)
    return None


def unsupported(n: int, m: int, l_s: int, settings: FilterSettings) -> str:
    """Why the kernel cannot build these rows ('' when it can)."""
    if settings.exact:
        return "exact=True uses the NumPy reference rows"
    if alpha_code(settings.alpha1) is None or alpha_code(settings.alpha2) is None:
        return "a custom α uses the NumPy reference rows"
    if not (3 <= n <= MAX_FINGERS and 1 <= m <= MAX_JOINTS and 3 <= l_s <= MAX_PYRAMID_FACES):
        return (f"{n} fingers, {m} joints, a {l_s}-sided pyramid: beyond the compiled rows' "
                f"{MAX_FINGERS} / {MAX_JOINTS} / {MAX_PYRAMID_FACES}, so the NumPy reference runs")
    return ""


class CompiledRows:
    """Argument packing and output buffers of the kernel for one filter.

    ``params`` holds, in this order: m̂_o (kg), the cuboid size ĥ, ŵ, d̂ (m), gravity (3, m/s²),
    the joint damping β̂, ε (N), δ_q, β_q, δ_r, β_r, ν̂, then α₁ and α₂ as (kind, k). They are
    packed from ``settings`` and ``obj`` (the filter's, read on every call, as the reference
    does), Λ and the joint limits once.
    """

    def __init__(self, kernel: Callable[..., int], *, n: int, m: int, l_s: int,
                 order: Iterable[int], gravity: Iterable[float], settings: FilterSettings,
                 obj: BlindObjectModel, damping: float, Lambda: np.ndarray, q_min: np.ndarray,
                 q_max: np.ndarray, row_major: bool = False, spare_rows: int = 0) -> None:
        why = unsupported(n, m, l_s, settings)
        if why:
            raise ValueError(why)
        self.kernel = kernel
        self.row_major = bool(row_major)
        self.n, self.m, self.l_s = n, m, l_s
        self.order = tuple(int(k) for k in order)
        self.rows = l_s * n + 2 * m + 4 * n
        # rows the caller appends after the kernel's (row_major only): A and b are allocated
        # with them, the kernel writes the first rows, and :attr:`full` holds the whole arrays
        # of the last call, so that an appended row is written in place, not concatenated
        self.spare_rows = int(spare_rows) if self.row_major else 0
        self.full: tuple[np.ndarray, np.ndarray] | None = None
        self.settings, self.obj, self.damping = settings, obj, float(damping)
        self.gravity = tuple(float(g) for g in gravity)
        # Λ (l_s, 3): one contact's block of friction_pyramid.
        self.Lambda = np.ascontiguousarray(Lambda[:l_s, :3], dtype=float)
        self.q_min = np.ascontiguousarray(q_min, dtype=float)
        self.q_max = np.ascontiguousarray(q_max, dtype=float)
        self._params: np.ndarray | None = None
        self._params_key: tuple[int, Any] = (-1, None)

    def params(self) -> np.ndarray | None:
        """The packed parameters, or None when α₁ or α₂ has since been set to a custom
        function (the caller then uses the reference). One kept array: packed again after a
        write to the settings (:func:`settings_writes`) or a new object size; the object mass
        and moment (the mass and moment observers move them) are written on every call."""
        s, o = self.settings, self.obj
        p = self._params
        if p is None or self._params_key != (_writes[0], o.size):
            a1, a2 = alpha_code(s.alpha1), alpha_code(s.alpha2)
            if a1 is None or a2 is None:
                return None
            p = self._params = np.array(
                [o.mass, *o.size, *self.gravity, self.damping, s.slip_margin, s.joint_margin,
                 s.joint_rate_margin, s.tip_margin, s.tip_rate_margin, s.nu, *a1, *a2,
                 0.0, 0.0, 0.0], dtype=float)
            self._params_key = (_writes[0], o.size)
        p[0] = o.mass
        p[18:21] = o.moment
        return p

    def build(self, params: np.ndarray, q: np.ndarray, qd: np.ndarray, touch: np.ndarray,
              loc: np.ndarray, normals: np.ndarray, xi: np.ndarray, p_t: np.ndarray,
              R_pf: np.ndarray, Jp: np.ndarray, Jr: np.ndarray, dJp: np.ndarray,
              dJr: np.ndarray, Minv: np.ndarray, coriolis: np.ndarray,
              sites: np.ndarray | None = None, gravity_torque: np.ndarray | None = None,
              touched: np.ndarray | None = None, forces: np.ndarray | None = None,
              turn: tuple[float, float] = (1.0, 0.0), tip_forces: np.ndarray | None = None,
              moment: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A (rows, m), b, H, B) with A u ≥ b, all entries of A and b finite, from the
        fingertips' positions ``p_t`` (n, 3), rotations ``R_pf`` (n, 3, 3) and the Coriolis
        torque C q̇. Or, with ``sites`` (the fingertip sites' ids, as floats), from what MuJoCo
        gives as it is: ``p_t``, ``R_pf`` are then every site's (``site_xpos``, ``site_xmat``),
        of which the kernel takes those rows, and C q̇ = ``coriolis`` − ``gravity_torque`` (the
        bias force at q̇ and at q̇ = 0), formed in the kernel (without ``sites``: the ids
        0…n−1 and a zero gravity torque, the same numbers since x − 0 is x). Fresh arrays each
        call: A is C-ordered with ``row_major`` (what DAQP takes without a copy), else the
        transpose view of a C-ordered (m, rows) array, i.e. Fortran-ordered (PIQP's).
        ``touched`` (a bool array of n), when given, is written ``touch > 0.5``: which fingers
        the rows take as touching (what NumPy's comparison gives, without its call).
        ``forces`` (n, 3), when given, turns each touching contact's pyramid about its normal so
        that an edge lies along that force's tangential part (``pyramid_align``;
        :func:`~blindgrasp_gym.grasp.friction.aligned_frames`), ``turn`` = (cos, sin)(π / l_s).
        ``tip_forces`` (n, 3), the forces touch measures, with ``moment`` (4, written): the
        moment observer's measurement −Σ_i (p_c,i − p_o) × f_i (the filter's
        :meth:`~blindgrasp_gym.wrappers.safety_filter.GraspConstraintFilter.measured_moment`)
        and 1.0 where every finger touches with a non-zero force, else 0.0.
        Raises
        ``np.linalg.LinAlgError`` when the blind model's B̂ (6.78) is singular,
        ``FloatingPointError`` when a row is not finite."""
        if sites is None:
            p_t = np.ascontiguousarray(p_t, dtype=float)
            R_pf = np.ascontiguousarray(R_pf, dtype=float)
            coriolis = np.ascontiguousarray(coriolis, dtype=float)
            sites, gravity_torque = np.arange(self.n, dtype=float), np.zeros(self.m)
        row_major = self.row_major
        if self.spare_rows and row_major:
            Af = np.empty((self.rows + self.spare_rows, self.m))
            bf = np.empty(self.rows + self.spare_rows)
            self.full = (Af, bf)
            At, b = Af[:self.rows], bf[:self.rows]       # C-contiguous views: the first rows
        else:
            At = np.empty((self.rows, self.m) if row_major else (self.m, self.rows))
            b = np.empty(self.rows)
        H = np.empty(self.rows)
        B = np.empty(self.rows)
        code = self.kernel(self.n, self.m, self.l_s, self.order, len(p_t), row_major, q, qd,
                           touch, loc,
                           normals, xi, p_t, R_pf, sites, Jp, Jr, dJp, dJr, Minv, coriolis,
                           gravity_torque, self.Lambda, params, self.q_min, self.q_max, At, b,
                           H, B, touched, forces, turn, tip_forces, moment)
        if code == 1:
            raise np.linalg.LinAlgError("Singular matrix (blind model B̂ of (6.78))")
        if code == 2:
            raise FloatingPointError("non-finite constraint rows")
        return (At if row_major else At.T), b, H, B


class CompiledRobustTerms:
    """The robust configuration's per-step ingredients on the rows in one compiled call
    (``robust_terms`` in ``_cbf_rows.c``), for one filter: the measured contact-location rows
    (``measured_rates`` with ``location_observer`` = 0), the joint-acceleration bias observer,
    the no-slip margin ε + κE_i, the backup trigger, and what the next step's predictions
    need (the model's q0 of the q_max rows, the contact frames of the error envelope). The
    same elementwise arithmetic in the same order as the NumPy reference methods of
    :class:`~blindgrasp_gym.wrappers.safety_filter.GraspConstraintFilter`, with the cubic
    class-K terms evaluated by ``numpy.power`` (as the reference does), so both give the same
    bits (``tests/test_compiled_rows_robust.py``). The products A u stay in NumPy (one per
    step, :meth:`post`); the error envelope's L f and the mass observer's (Σ f)·g are
    written out in one fixed order in both paths (:meth:`pre_step`).

    The output arrays (:attr:`b_model`, :attr:`q0`, :attr:`frames`, :meth:`touch_forces`'s,
    the predictions :attr:`pred` and :attr:`qdd` of :meth:`post`) are reused by the next
    call. :attr:`all_ge` is ``bool(numpy.all(x >= lo))`` on two float64 arrays (compiled, no
    temporary array)."""

    def __init__(self, kernels: tuple[Callable[..., Any], ...], *, n: int, m: int,
                 l_s: int, n_obs: int, icontact: np.ndarray, itouchrow: np.ndarray,
                 iforce: np.ndarray, names: list[str]) -> None:
        (self.kernel, self.pre_kernel, self.post_kernel, self.force_kernel, self.sum_kernel,
         self.all_ge, self._finite_sum, self._box, self._clip, self.pre_step_kernel,
         self.workspace_kernel, self.align_kernel, self.qp_kernel) = kernels
        # every row's name, the thesis's rows first and the filter's extra rows after them:
        # the slack and the active set (:meth:`active`, :meth:`post`) cover them all
        self.names = tuple(names)
        self.rows = len(self.names)
        if self.rows < l_s * n + 2 * m + 4 * n:
            raise ValueError(f"CompiledRobustTerms: {self.rows} row names for at least "
                             f"{l_s * n + 2 * m + 4 * n} rows")
        self.n, self.m, self.l_s = n, m, l_s
        # the observation indices of each finger's contact flag and of the rows touch memory
        # keeps (exact small integers as float64)
        self.icontact = np.ascontiguousarray(icontact, dtype=float)
        self.itouchrow = np.ascontiguousarray(itouchrow, dtype=float).reshape(-1)
        self.iforce = np.ascontiguousarray(iforce, dtype=float).reshape(-1)
        self.forces = np.empty((n, 3))
        self.force_total = np.empty(3)
        self.width = int(np.shape(itouchrow)[1])
        self.touch = np.zeros(n, dtype=bool)
        self.remembered = np.zeros(n, dtype=bool)
        self.o_rows = np.zeros(n_obs)
        self.pre_params = np.zeros(3)
        self.step_params = np.zeros(9)
        self.mass = np.zeros(1)
        nl = 4 * n
        self.cube_in = np.zeros(3 * nl + m)
        self.cube_out = np.zeros(3 * nl + m)
        # the rolling observer's last rates and on flags, and this step's c0 (kept arrays)
        self.roll_dh = np.zeros(nl)
        self.roll_on = np.zeros(nl, dtype=bool)
        self.roll_c0 = np.zeros(nl)
        self.b_model = np.empty(l_s * n)
        self.q0 = np.empty(m)
        self.frames = np.empty((n, 3, 3))
        self.params = np.zeros(9)
        self._params_key: tuple[int, float] = (-1, math.nan)
        self._none_m = np.zeros(m)
        # kept outputs of the predictions (:meth:`post`, :meth:`predictions`): the filter's
        # state to its next step, never handed out (the next call overwrites them)
        self.pred = np.empty((n, l_s))
        self.qdd = np.empty(m)
        # the workspace row's kept output and its parameters (k₁, k₂, ν̂, d₀, dt)
        self.ws_row = np.empty(m)
        self.ws_params = np.zeros(5)
        self._ws_key: tuple[int, float] = (-1, math.nan)

    @staticmethod
    def applies(settings: FilterSettings) -> bool:
        """Whether these settings are what the kernel covers: α₁ linear, α₂ linear or cubic
        (built-in), no contact-location ḧ observer."""
        a1, a2 = alpha_code(settings.alpha1), alpha_code(settings.alpha2)
        return (a1 is not None and a1[0] == 0 and a2 is not None
                and not settings.location_observer > 0)

    def __call__(self, flags: tuple[bool, bool, bool, bool, bool, bool], dt: float,
                 settings: FilterSettings, xi: np.ndarray, touch: np.ndarray, qd: np.ndarray,
                 H: np.ndarray, B: np.ndarray, b: np.ndarray, xi_prev: np.ndarray,
                 xi_prev_touch: np.ndarray, xi_rate: np.ndarray, qd_prev: np.ndarray,
                 qdd_pred: np.ndarray | None, joint_bias: np.ndarray, E: np.ndarray,
                 normals: np.ndarray, rolling: tuple[Any, ...] = ()) -> bool:
        """Update ``b`` and the observers' state in place; True when the backup triggers.
        The kernel's parameters are packed from ``settings`` again after a write to them.
        ``rolling``: the rolling observer's part, ((1, a last prediction, gain γ, h_on), its bias,
        :attr:`roll_dh`, :attr:`roll_on`, the last prediction, :attr:`roll_c0`), or ()."""
        p = self.params
        if self._params_key != (_writes[0], dt):
            self.pack(settings, dt)
        return bool(self.kernel(
            self.n, self.m, self.l_s, flags, p, np.power, self.cube_in, self.cube_out, xi, touch,
            qd, H, B, b, xi_prev, xi_prev_touch, xi_rate, qd_prev,
            self._none_m if qdd_pred is None else qdd_pred, joint_bias, E, normals,
            self.b_model, self.q0, self.frames, *rolling))

    def pack(self, settings: FilterSettings, dt: float) -> None:
        """Pack the kernel's parameters (:attr:`params`) from ``settings``: (dt, β_r, ν̂, the
        joint observer's gain, κ, the backup trigger, α₂'s kind and k, α₁'s k)."""
        s, p = settings, self.params
        a2 = cast(tuple[int, float], alpha_code(s.alpha2))
        a1 = cast(tuple[int, float], alpha_code(s.alpha1))
        p[0], p[1], p[2], p[3] = dt, s.tip_rate_margin, s.nu, s.joint_observer
        p[4], p[5], p[6], p[7], p[8] = (s.margin_gain, s.backup_trigger, a2[0], a2[1], a1[1])
        self._params_key = (_writes[0], dt)

    def finite_sum(self, x: np.ndarray) -> bool:
        """``math.isfinite(x.sum())``: told from the entries when it can be (no entry is
        infinite or NaN and no sum of them can overflow), else by the sum."""
        try:
            k = self._finite_sum(x)
        except (BufferError, ValueError):      # not a C-contiguous float64 array
            k = -1
        return k == 1 if k >= 0 else math.isfinite(x.sum())

    def box(self, lo: np.ndarray, hi: np.ndarray, centre: np.ndarray, half: float
            ) -> tuple[np.ndarray, np.ndarray]:
        """(``np.maximum(lo, centre - half)``, ``np.minimum(hi, centre + half)``), fresh
        arrays (the QP's arguments: a caller may keep them)."""
        out_lo, out_hi = np.empty(self.m), np.empty(self.m)
        try:
            self._box(lo, hi, centre, half, out_lo, out_hi)
        except (BufferError, ValueError):
            return np.maximum(lo, centre - half), np.minimum(hi, centre + half)
        return out_lo, out_hi

    def clip(self, x: np.ndarray, lo: float, hi: float) -> np.ndarray:
        """``np.minimum(np.maximum(x, lo), hi)``, a fresh array."""
        out = np.empty(self.m)
        try:
            self._clip(x, lo, hi, out)
        except (BufferError, ValueError):
            return np.minimum(np.maximum(x, lo), hi)
        return out

    def touch_forces(self, obs: np.ndarray) -> np.ndarray:
        """``obs[iforce] * (obs[icontact] > 0.5)[:, None]`` (n, 3): the force each fingertip's
        touch measures, zero where it does not touch (the same products; a kept array)."""
        self.force_kernel(self.n, obs, self.icontact, self.iforce, self.forces)
        return self.forces

    def turn_force(self, obs: np.ndarray, out: np.ndarray, k: float | None) -> None:
        """``out`` (n, 3) ← the touched forces of ``obs`` (:meth:`touch_forces`'s), or with
        ``k`` that force low-passed into it, ``out + k * (f - out)`` (the same bits as NumPy's
        ``prev + k * (f - prev)``; ``pyramid_align_s``). ``obs`` is float64."""
        self.force_kernel(self.n, obs, self.icontact, self.iforce, out, k)

    def force_sum(self, obs: np.ndarray) -> np.ndarray | None:
        """``obs[iforce].sum(axis=0)`` (3,), the fingertips' summed measured force, when every
        finger touches (``obs[icontact] > 0.5``), else None (the same additions; a kept
        array)."""
        return (self.force_total if self.sum_kernel(self.n, obs, self.icontact, self.iforce,
                                                    self.force_total) else None)

    def pre(self, obs: np.ndarray, hold: bool, envelope: bool, dt: float, hold_s: float,
            decay: float, touch_rows: np.ndarray, lost_s: np.ndarray, E: np.ndarray,
            pred_rows: np.ndarray | None, measured: np.ndarray | None,
            pred_on: np.ndarray
            ) -> tuple[tuple[np.ndarray, np.ndarray | None], np.ndarray]:
        """Touch memory and the error envelope (``robust_pre``), state updated in place:
        ((the observation the rows are built from, which fingers are only remembered: None
        when none is), which touch in ``obs``). ``measured``: this step's L f of the last
        prediction's rows."""
        p = self.pre_params
        p[0], p[1], p[2] = dt, hold_s + 1e-12, decay
        have = pred_rows is not None
        nrem = self.pre_kernel(self.n, self.width, self.l_s, (int(hold), int(envelope), int(have)),
                               p, obs, self.icontact, self.itouchrow, self.touch,
                               self.remembered, self.o_rows, touch_rows, lost_s, E,
                               pred_rows if have else p, measured if have else p, pred_on)
        return (self.o_rows, self.remembered) if nrem else (obs, None), self.touch

    def pre_step(self, obs: np.ndarray, flags: tuple[int, int, int, int], params: np.ndarray,
                 Lambda: np.ndarray, touch_rows: np.ndarray, lost_s: np.ndarray,
                 E: np.ndarray, pred_rows: np.ndarray | None, pred_frames: np.ndarray | None,
                 pred_on: np.ndarray, mass: float
                 ) -> tuple[tuple[np.ndarray, np.ndarray | None], np.ndarray, float]:
        """Touch memory, the error envelope with its measured rows L f formed in C from the
        last step's contact frames, and the mass observer (``robust_pre_step``), state updated
        in place: ((the observation the rows are built from, which fingers are only
        remembered: None when none is), which touch in ``obs``, the new object mass).
        ``flags``: (touch memory, envelope, a prediction, mass observer); ``params``: (dt,
        touch_hold_s + 1e-12, decay, g (3), ‖g‖², the observer's gain T_s/τ (≤ 1), the mass
        guess)."""
        m = self.mass
        m[0] = mass
        have = pred_rows is not None
        p = params
        nrem = self.pre_step_kernel(
            self.n, self.width, self.l_s, flags, p, obs, self.icontact, self.itouchrow,
            self.iforce, Lambda, self.touch, self.remembered, self.o_rows, touch_rows, lost_s,
            E, pred_rows if have else p, pred_frames if have else p, pred_on, m)
        return ((self.o_rows, self.remembered) if nrem else (obs, None)), self.touch, float(m[0])

    def workspace(self, settings: FilterSettings, dt: float, ns: int, xpos: np.ndarray,
                  site_ids: np.ndarray, jp: np.ndarray, djp: np.ndarray, qd: np.ndarray,
                  q0: np.ndarray, bias: np.ndarray, A: np.ndarray, r_p: np.ndarray,
                  state: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """The workspace row of ``GraspConstraintFilter._with_workspace`` (``workspace_row``,
        the reference's operations in its order): (its Â row, a kept array the next call
        overwrites, b̂, h, B), ``state`` (d, whether r_prev is set, r_prev) updated in place.
        ``xpos``: MuJoCo's ``site_xpos`` at this step's q (the fingertips are rows
        ``site_ids``); ``jp``, ``djp``: the fingertips' position Jacobians and their rates
        (n, 3, m); ``A``: the rows so far, C- or Fortran-ordered (the q_max rows from ``ns``)."""
        p = self.ws_params
        if self._ws_key != (_writes[0], dt):
            s = settings
            p[0], p[1] = s.workspace_gains
            p[2], p[3], p[4] = s.nu, cast(float, s.workspace_radius), dt
            self._ws_key = (_writes[0], dt)
        if A.flags.c_contiguous:
            At, rows_major = A, 1
        else:                      # the transpose of a Fortran-ordered A is C-ordered
            At, rows_major = A.T, 0
        b_row, h, B = self.workspace_kernel(self.n, self.m, ns, rows_major, p, xpos, site_ids,
                                            jp, djp, qd, q0, bias, At, r_p, state, self.ws_row)
        return self.ws_row, b_row, h, B

    def align(self, turn: tuple[float, float], frames: np.ndarray, forces: np.ndarray,
              touch: np.ndarray) -> None:
        """Turn the touching contacts' ``frames`` (n, 3, 3) in place so that an edge of each
        pyramid lies along the tangential part of its force ``forces`` (n, 3) (``align_frames``,
        :func:`~blindgrasp_gym.grasp.friction.aligned_frames`'s bits); ``turn`` =
        (cos, sin)(π / l_s)."""
        self.align_kernel(self.n, turn[0], turn[1], frames, forces, touch)

    def active(self, Au: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """(slack A u − b̂, the names of the rows with slack < 1e-6 (1 + |b̂|)) at the torque
        whose A u is ``Au`` (``robust_post``)."""
        slack = np.empty(self.rows)
        names = self.post_kernel(self.rows, self.l_s * self.n, self.m, (1, 0, 0), 0.0,
                                 self.names, Au, b, slack, Au, Au, Au, Au, Au, Au)
        return slack, names

    def post(self, Au: np.ndarray, b: np.ndarray, eps: float, b_model: np.ndarray,
             slip: bool, joint: bool) -> tuple[np.ndarray, list[str], np.ndarray | None,
                                               np.ndarray | None]:
        """:meth:`active` and :meth:`predictions` in one ``robust_post`` call from the one
        product ``Au`` = A u (its first rows are the no-slip rows' A u, the next m the q_max
        rows'): (slack, a fresh array, active names, the pyramid rows' prediction (n, l_s)
        when ``slip``, the joint one when ``joint``; the predictions are the kept arrays
        :attr:`pred` and :attr:`qdd`, which the next call overwrites: the filter's state for
        its next step)."""
        ns, m = self.l_s * self.n, self.m
        slack = np.empty(self.rows)
        pred, qdd, dummy = self.pred, self.qdd, self.q0
        names = self.post_kernel(
            self.rows, ns, m, (1, int(slip), int(joint)), eps, self.names, Au, b, slack,
            Au[:ns] if slip else dummy, b_model, pred, Au[ns:ns + m] if joint else dummy,
            self.q0, qdd)
        return slack, names, (pred if slip else None), (qdd if joint else None)

    def qp_pass(self, J0: np.ndarray, u_nom: np.ndarray, xl: np.ndarray, xu: np.ndarray,
                centre: np.ndarray | None, half: float, A: np.ndarray, b: np.ndarray,
                h_u: np.ndarray, u_max: float, eps: float, b_model: np.ndarray, slip: bool,
                joint: bool) -> tuple[int, int, np.ndarray | None, np.ndarray | None,
                                      np.ndarray | None, list[str] | None]:
        """The filter step's QP half in one ``qp_pass`` call: :meth:`box` (around ``centre``
        by ``half``, when ``centre`` is given), the skip test (u_nom meets every bound and
        row), else the ``"gi"`` solve from ``J0`` (again over the full box ``xl``, ``xu`` when
        the tightened one is infeasible) and :meth:`clip` to ±``u_max``, then :meth:`post`;
        each as its own kernel does it, so the same bits. (kind, the last solve's exit code,
        u, A u, slack, the active names; the predictions into :attr:`pred` and :attr:`qdd`
        when ``slip`` and ``joint``); kind 0: u_nom kept, 1: solved, 2: solved over the full
        box; 3 and 4: infeasible over both boxes or over the one (no tightened box), and then
        u, A u, slack and the names are None."""
        m = self.m
        u, slack = np.empty(m), np.empty(self.rows)
        box = centre is not None
        kind, code, Au, names = self.qp_kernel(
            (int(box), int(slip), int(joint)), eps, half, u_max, self.names, J0, u_nom, xl, xu,
            centre if box else xl, A, b, h_u, b_model, self.q0, u, slack, self.pred, self.qdd)
        if kind >= 3:
            return kind, code, None, None, None, None
        return kind, code, u, Au, slack, names

    def predictions(self, eps: float, Aslip_u: np.ndarray | None, b_model: np.ndarray,
                    Ajoint_u: np.ndarray | None, q0: np.ndarray
                    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(the pyramid rows' prediction A u − b̂_model + ε as (n, l_s), the joint one
        −A u + q0), each where its A u is given (``robust_post``; the kept arrays of
        :meth:`post`)."""
        ns, m = self.l_s * self.n, self.m
        slip, joint = Aslip_u is not None, Ajoint_u is not None
        pred, qdd, dummy = self.pred, self.qdd, self.q0
        self.post_kernel(self.rows, ns, m, (0, int(slip), int(joint)),
                         eps, self.names, dummy, dummy, dummy,
                         dummy if Aslip_u is None else Aslip_u, b_model, pred,
                         dummy if Ajoint_u is None else Ajoint_u, q0, qdd)
        return (pred if slip else None), (qdd if joint else None)
