"""Run policies on BlindGrasp environments and summarise what happened, per episode.

Metrics per episode (all from ``info`` — the privileged truth — and the observation's error):
success (no failure before the horizon), final and RMS ‖e_p‖ (m) and ‖e_γ‖ (rad), settling time
(the first time after which ‖e_p‖ stays within a band of its final value, :func:`settling_time`), failure reason and time, the maximum required friction β_i = ‖f_t‖/f_n
against μ, cost steps (grasp-constraint violations), torque-saturation fraction and the
controller's compute time per step.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["EpisodeResult", "run_episode", "settling_time", "summarise", "TIMING_KEYS",
           "without_timings"]

#: the per-episode figures that are wall-clock timings: a parallel or distributed run gives the
#: serial run's results except these
TIMING_KEYS = ("compute_us_per_step", "filter_us_per_step")


def without_timings(d):
    """``d`` (results as JSON: dicts, lists, values) without the :data:`TIMING_KEYS`."""
    if isinstance(d, dict):
        return {k: without_timings(v) for k, v in d.items() if k not in TIMING_KEYS}
    if isinstance(d, list):
        return [without_timings(v) for v in d]
    return d


@dataclass
class EpisodeResult:
    seed: int
    steps: int
    success: bool
    failure: str | None
    failure_time: float | None
    final_pos_error: float
    final_ori_error: float
    rms_pos_error: float
    rms_ori_error: float
    settling_time: float | None
    max_required_friction: float
    friction: float
    cost_steps: int
    saturation_fraction: float
    compute_us_per_step: float
    interventions: int = 0
    fallbacks: int = 0
    filter_us_per_step: float = 0.0
    mean_correction: float = 0.0        # mean ‖u − u_nom‖ of the filter (N·m)
    mean_nominal_torque: float = 0.0    # mean ‖u_nom‖ the filter was given (N·m)
    #: held (no failure) and, at the end, within the reference tolerance of :func:`reach_tolerance`
    reached: bool = False
    trace: dict = field(default_factory=dict, repr=False)

    def to_json(self) -> dict:
        d = asdict(self)
        d.pop("trace")
        return d


def settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    """First time after which |err| stays within ``band`` for the rest of the run (None if never)."""
    outside = np.flatnonzero(np.abs(err) > band)
    if outside.size == 0:
        return float(t[0])
    k = outside[-1] + 1
    return float(t[k]) if k < len(t) else None


def run_episode(env, policy, seed: int, *, max_steps: int | None = None,
                settle_band: float | None = None, keep_trace: bool = True) -> EpisodeResult:
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    policy.reset()
    seed_episode = getattr(policy, "seed_episode", None)
    if seed_episode is not None:
        seed_episode(seed)
    privileged = getattr(policy, "privileged", False)
    lay = base.obs_layout
    mu = float(info["friction"])
    L = base.hand.length_scale
    band = 0.005 * L if settle_band is None else settle_band
    t_hist, ep, eg, beta, torque, sat, evec = [], [], [], [], [], [], []
    e0 = np.asarray(obs[lay["e"]], dtype=float).copy()
    cmargin, jmargin = [], []
    cost, compute, failure, t_fail = 0, 0.0, None, None
    interventions, fallbacks, filter_time = 0, 0, 0.0
    correction, nominal, filtered = 0.0, 0.0, 0
    limit = max_steps if max_steps is not None else int(round(base.horizon_s / base.control_dt))
    steps = 0
    for _ in range(limit):
        if privileged:
            policy.observe_info(info)
        t0 = time.perf_counter()
        u, _ = policy.predict(obs)
        compute += time.perf_counter() - t0
        obs, _, terminated, truncated, info = env.step(u)
        steps += 1
        e = obs[lay["e"]]
        t_hist.append(info["time"])
        evec.append(np.asarray(e, dtype=float))
        ep.append(float(np.linalg.norm(e[:3])))
        eg.append(float(np.linalg.norm(e[3:])))
        if "required_friction" in info:
            # the ideal contact's MuJoCo force includes its adhesion: there the friction the
            # contact needs is β_req of the holding force (inf where it would separate, which,
            # like a contact that let go, needs none and counts 0)
            b = np.asarray(info.get("ideal_required_friction", info["required_friction"]),
                           dtype=float)
            beta.append(np.where(np.isfinite(b), b, 0.0))
            torque.append(np.asarray(info["torque"]))
            cmargin.append(float(np.min(info["contact_margin"])))
            jmargin.append(float(np.min(info["joint_margin"])))
        sat.append(bool(np.any(np.abs(u) >= base.u_max * (1 - 1e-6))))
        cost += int(info["cost"] > 0)
        sf = info.get("safety_filter")
        if sf is not None:
            interventions += int(sf["intervened"])
            fallbacks += int(sf["fallback"])
            filter_time += sf["solve_time_s"]
            if np.isfinite(sf["correction"]):
                correction += sf["correction"]
                nominal += float(np.linalg.norm(sf["u_nom"]))
                filtered += 1
        if terminated:
            failure, t_fail = info["failure"], info["time"]
            break
        if truncated:
            break
    t = np.array(t_hist)
    beta_arr = np.array(beta) if beta else np.zeros((1, len(base.fingers)))
    trace = {"t": t, "e_p": np.array(ep), "e_gamma": np.array(eg), "beta": beta_arr,
             "torque": np.array(torque), "contact_margin": np.array(cmargin),
             "joint_margin": np.array(jmargin), "e": np.array(evec).reshape(-1, 6),
             "e0": e0} if keep_trace else {}
    return EpisodeResult(
        seed=seed, steps=steps, success=failure is None, failure=failure, failure_time=t_fail,
        final_pos_error=ep[-1], final_ori_error=eg[-1],
        rms_pos_error=float(np.sqrt(np.mean(np.square(ep)))),
        rms_ori_error=float(np.sqrt(np.mean(np.square(eg)))),
        settling_time=settling_time(t, np.array(ep) - ep[-1], band) if failure is None else None,
        max_required_friction=float(beta_arr.max()), friction=mu, cost_steps=cost,
        saturation_fraction=float(np.mean(sat)), compute_us_per_step=compute / steps * 1e6,
        interventions=interventions, fallbacks=fallbacks,
        filter_us_per_step=filter_time / steps * 1e6,
        mean_correction=correction / max(1, filtered),
        mean_nominal_torque=nominal / max(1, filtered),
        reached=failure is None and ep[-1] <= reach_tolerance(L)[0]
        and eg[-1] <= reach_tolerance(L)[1],
        trace=trace)


#: The reference tolerance of "reached": §4.4.2's ±0.008 m on the real-scale Allegro (length
#: scale L = 0.1), so 0.08 L, and ±0.06 rad.
REACH_POSITION_PER_LENGTH, REACH_ORIENTATION = 0.08, 0.06


def reach_tolerance(length_scale: float) -> tuple[float, float]:
    """(‖e_p‖ tolerance (m), ‖e_γ‖ tolerance (rad)) of "reached" for a hand of length scale L."""
    return REACH_POSITION_PER_LENGTH * length_scale, REACH_ORIENTATION


def summarise(results: list[EpisodeResult]) -> dict:
    """Aggregate over episodes (means over episodes; failures counted by reason)."""
    reasons: dict[str, int] = {}
    for r in results:
        if r.failure:
            reasons[r.failure] = reasons.get(r.failure, 0) + 1
    settle = [r.settling_time for r in results if r.settling_time is not None]
    return {
        "episodes": len(results),
        "success_rate": float(np.mean([r.success for r in results])),   # the grasp held
        "reached_rate": float(np.mean([r.reached for r in results])),
        "final_pos_error": float(np.mean([r.final_pos_error for r in results])),
        "final_ori_error": float(np.mean([r.final_ori_error for r in results])),
        "rms_pos_error": float(np.mean([r.rms_pos_error for r in results])),
        "rms_ori_error": float(np.mean([r.rms_ori_error for r in results])),
        "settling_time": float(np.mean(settle)) if settle else None,
        "failures": reasons,
        "max_required_friction": float(max(r.max_required_friction for r in results)),
        "friction": float(np.mean([r.friction for r in results])),
        "cost_steps": float(np.mean([r.cost_steps for r in results])),
        "saturation_fraction": float(np.mean([r.saturation_fraction for r in results])),
        "compute_us_per_step": float(np.mean([r.compute_us_per_step for r in results])),
        "interventions": float(np.mean([r.interventions for r in results])),
        "fallbacks": float(np.mean([r.fallbacks for r in results])),
        "filter_us_per_step": float(np.mean([r.filter_us_per_step for r in results])),
    }
