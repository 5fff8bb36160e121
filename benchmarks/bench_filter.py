"""Safety-filter step time per QP backend against the bare QP solves it makes, per hand, in one run.

    python benchmarks/bench_filter.py [--steps 300] [--repeat 3] [--configs thesis,robust]
        [--nominal hold|random|robust-pid|random0.3[,...]] [--driver piqp|daqp|gi] [--json PATH]
        [--stages [--stages-hand HAND]]

One filter per backend the filter calls directly (PIQP, DAQP, GI; ``FilterSettings.solver``) sees
the same observation and nominal torque every step; the ``--driver``'s torque steps the env
(by default each configuration's own solver: PIQP for ``thesis``, GI for ``robust``). Each
filter keeps its own state (the rate limit's centre is its own last torque, the backup switch
its own triggers), so a backend whose torques part from the driver's (PIQP's inexact optimum,
over long runs) times different work: the max |Δu| column says when. For each hand and configuration: median and p99 of one filter step
per backend (build the constraints of (6.101) and solve), the bare solve of the driver's QP by
each solver (PIQP: DenseSolver update + solve; DAQP: Model update + solve, warm-started; GI:
this package's dual active-set solver, cold; all with the torque bounds as their box), the
filter / bare ratio, the same QP through ``qpsolvers.solve_qp`` with PIQP and DAQP (which
rebuild the solver every call), and the largest difference of each backend's filtered torque
from the driver's (× u_max). The nominal torque is the reset's hold torque, the random agent's
(±u_max), the robust PID's (``robust-pid``) or uniform ±0.3 u_max (``random0.3``); several,
comma-separated, are timed in turn. Steps that fell back (``report["fallback"]``) are timed
apart (``fallback_median_us``), so ``filter_median_us`` and ``filter_p99_us`` are the filter's
own QP steps; ``<solver>_median_us`` is the bare solve. Of those, the relaxed steps (an
infeasible QP relaxed: three solves) and the backup steps (the backup agent's torque filtered)
are counted (``relaxed_steps``, ``backup_steps``) and timed by kind (``relaxed_median_us``,
``backup_median_us``, ``other_median_us``; the last columns print the driver's), since under a
hostile nominal they set the p99. The backends run in turn, each first on
every third step. Each hand is run ``--repeat`` times and the least-disturbed run (lowest sum
of the filter medians) is reported, as ``timeit`` reports its minimum; every run's sum is in
the JSON.

``--stages`` times, instead, where one filter step goes (the default configuration on the
``--stages-hand``, with its solver, each nominal): each stage of ``GraspConstraintFilter.solve`` is wrapped
by a timer (the nominal model's terms, by the compiled twin of MuJoCo's calls, the compiled rows with their arguments, the
robust terms before and after, the mass observer, the QP, …; a stage marked "apart" is one
that a version of the filter folds into another), in filtered episodes as above;
the median per step of each stage and of the whole step are printed (and saved with
``--json``). The wrappers add ~0.3 µs per wrapped call; "the rest" is the whole step less the
stages.
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from typing import Any

import daqp
import numpy as np
import piqp
import qpsolvers

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.qp import DenseQP
from blindgrasp_gym.wrappers import FilterSettings
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter
from _common import least_disturbed, save_json  # benchmarks/_common.py (this folder is on sys.path)

HANDS = ("HandModel1", "Allegro10x", "Allegro")
FILTER_BACKENDS = ("piqp", "daqp", "gi")                # what the filter calls directly
BARE = ("piqp", "daqp", "gi", "qpsolvers:piqp", "qpsolvers:daqp")
NOMINALS = ("hold", "random", "robust-pid", "random0.3")


class _Bare:
    """The driver's QP, min ‖u − u_nom‖² s.t. A u ≥ b, x_l ≤ u ≤ x_u, straight into each solver."""

    def __init__(self, m: int, rows: int):
        self.m, self.rows = m, rows
        self.piqp: Any = None
        self.daqp: Any = None
        self.gi = DenseQP(m, 0, rows, solver="gi", constant=("P",), duals=False)
        self.noeq = (np.zeros((0, m)), np.zeros(0))
        self.P = 2.0 * np.eye(m)
        self.inf = np.full(rows, np.inf)

    def solve(self, name: str, c: np.ndarray, A: np.ndarray, b: np.ndarray, xl: np.ndarray,
              xu: np.ndarray) -> tuple[float, bool]:
        """(seconds, solved) of one solve, the setup of a persistent solver not counted."""
        if name == "piqp":
            if self.piqp is None:
                self.piqp = piqp.DenseSolver()
                self.piqp.settings.verbose = False
                self.piqp.setup(P=self.P, c=c, A=np.zeros((0, self.m), order="F"),
                                b=np.zeros(0), G=np.asfortranarray(A), h_l=b, h_u=self.inf,
                                x_l=xl, x_u=xu)
            t0 = time.perf_counter()
            self.piqp.update(c=c, G=np.asfortranarray(A), h_l=b, x_l=xl, x_u=xu)
            ok = self.piqp.solve() == piqp.PIQP_SOLVED
            return time.perf_counter() - t0, ok
        if name == "daqp":
            if self.daqp is None:
                self.daqp = daqp.Model()
                self.daqp.setup(self.P, c, np.ascontiguousarray(A), np.concatenate([xu, self.inf]),
                                np.concatenate([xl, b]), np.zeros(self.m + self.rows, np.intc))
            t0 = time.perf_counter()
            self.daqp.update(f=c, A=np.ascontiguousarray(A), bupper=np.concatenate([xu, self.inf]),
                             blower=np.concatenate([xl, b]))
            ok = self.daqp.solve()[2] == 1
            return time.perf_counter() - t0, ok
        if name == "gi":
            t0 = time.perf_counter()
            ok = self.gi.solve(self.P, c, *self.noeq, A, b, self.inf, xl, xu).solved
            return time.perf_counter() - t0, ok
        t0 = time.perf_counter()
        x = qpsolvers.solve_qp(self.P, c, -A, -b, lb=xl, ub=xu, solver=name.split(":")[1])
        return time.perf_counter() - t0, x is not None


def bench(hand: str, steps: int, config: str = "robust", nominal: str = "hold",
          driver: str = "piqp") -> dict:
    env = BlindGraspEnv(hand=hand)
    filters = {b: GraspConstraintFilter(env, config=config, solver=b) for b in FILTER_BACKENDS}
    flt = filters[driver]
    m, u_max = flt.m, flt.u_max
    policy = (make_agent(nominal, env) if nominal in ("random", "robust-pid") else None)
    rng = np.random.default_rng(0)
    seed = 0
    obs, info = env.reset(seed=seed)

    def reset_filters(info: dict) -> None:
        for f in filters.values():
            f.reset(initial_torque=info.get("hold_torque"))
            f.observe_info(info)
        if policy is not None:
            policy.reset()

    reset_filters(info)
    hold = np.asarray(info["hold_torque"], dtype=float)
    t_filter: dict[str, list[float]] = {b: [] for b in FILTER_BACKENDS}
    t_fallback: dict[str, list[float]] = {b: [] for b in FILTER_BACKENDS}
    t_bare: dict[str, list[float]] = {s: [] for s in BARE}
    bare_failed = dict.fromkeys(BARE, 0)
    fallbacks = dict.fromkeys(FILTER_BACKENDS, 0)
    relaxed = dict.fromkeys(FILTER_BACKENDS, 0)
    backups = dict.fromkeys(FILTER_BACKENDS, 0)
    # the solve-path samples by kind: a relaxed step (three solves), a backup step (the backup
    # agent's torque filtered), any other
    t_kind: dict[str, dict[str, list[float]]] = {
        b: {"relaxed": [], "backup": [], "other": []} for b in FILTER_BACKENDS}
    du_max = dict.fromkeys(FILTER_BACKENDS, 0.0)
    bare = _Bare(m, flt.rows)
    for k in range(steps):
        if nominal == "random0.3":
            u_nom = rng.uniform(-0.3, 0.3, m) * u_max
        else:
            u_nom = np.asarray(policy.act(obs) if policy is not None else hold, dtype=float)
        u_prev = None if flt._u_applied is None else flt._u_applied.copy()
        order = FILTER_BACKENDS[k % 3:] + FILTER_BACKENDS[:k % 3]    # each first in turn
        out = {}
        dt = {}
        for b in order:
            t0 = time.perf_counter()
            out[b] = filters[b].solve(obs, u_nom)
            dt[b] = time.perf_counter() - t0
        for b, (_, rep) in out.items():
            (t_fallback if rep["fallback"] else t_filter)[b].append(dt[b])
            fallbacks[b] += int(rep["fallback"])
            relaxed[b] += int(bool(rep.get("relaxed")))
            backups[b] += int(bool(rep.get("backup")))
            if not rep["fallback"]:
                kind = ("relaxed" if rep.get("relaxed") else
                        "backup" if rep.get("backup") else "other")
                t_kind[b][kind].append(dt[b])
        ud = out[driver][0]
        for b, (u_b, _) in out.items():
            du_max[b] = max(du_max[b], float(np.abs(u_b - ud).max()) / u_max)
        u, rep = out[driver]
        if not rep["fallback"] and not rep.get("relaxed"):
            # the QP the driver solved: the torque box, tightened by the rate limit
            xl, xu = flt._qp_xl, flt._qp_xu
            rl = flt.settings.rate_limit
            if rl is not None and u_prev is not None and not rep.get("rate_limit_released"):
                xl = np.maximum(xl, u_prev - rl * u_max)
                xu = np.minimum(xu, u_prev + rl * u_max)
            c = -2.0 * u_nom
            names = BARE[k % len(BARE):] + BARE[:k % len(BARE)]
            for s in names:
                dt_bare, ok = bare.solve(s, c, flt.last_A, flt.last_b, xl, xu)
                t_bare[s].append(dt_bare)
                bare_failed[s] += int(not ok)
        obs, _, term, trunc, info = env.step(np.asarray(u, dtype=np.float32))
        for f in filters.values():
            f.observe_info(info)
        if term or trunc:            # a new episode, so every sample is a held grasp
            seed += 1
            obs, info = env.reset(seed=seed)
            hold = np.asarray(info["hold_torque"], dtype=float)
            reset_filters(info)
    tf = {b: np.array(v) * 1e6 for b, v in t_filter.items()}
    tb = {s: np.array(v) * 1e6 for s, v in t_bare.items()}

    def stat(v: np.ndarray, q: float | None = None) -> float:
        if not len(v):
            return float("nan")
        return float(np.median(v) if q is None else np.percentile(v, q))
    med = {b: stat(v) for b, v in tf.items()}
    bare_med = {s: stat(v) for s, v in tb.items()}
    return {"hand": hand, "config": config, "nominal": nominal, "driver": driver, "joints": m,
            "rows": flt.rows, "steps": steps, "bare_samples": len(t_bare["piqp"]),
            "filter_median_us": med,
            "filter_p99_us": {b: stat(v, 99) for b, v in tf.items()},
            "fallback_median_us": {b: stat(np.array(v) * 1e6) for b, v in t_fallback.items()},
            **{f"{s}_median_us": bare_med[s] for s in FILTER_BACKENDS},
            "bare_median_us": bare_med,
            "ratio": {b: med[b] / bare_med[b] for b in FILTER_BACKENDS},
            "bare_failed": bare_failed, "fallback_steps": fallbacks, "relaxed_steps": relaxed,
            "backup_steps": backups,
            **{f"{kind}_median_us": {b: stat(np.array(t_kind[b][kind]) * 1e6)
                                     for b in FILTER_BACKENDS}
               for kind in ("relaxed", "backup", "other")},
            "max_du_over_u_max": du_max, "sum_filter_median_us": sum(med.values())}


#: (label, object path, method) of the stages --stages times, in the order of a step
STAGES = (("touch memory + error envelope (+ mass observer)", "", "_robust_pre"),
          ("mass observer (apart)", "", "_observe_mass"),
          ("nominal model's terms (the compiled twin, or MuJoCo's calls)", "", "_nominal_terms"),
          ("rows' parameters", "_rows", "params"),
          ("compiled rows (kernel call)", "_rows", "build"),
          ("robust terms (measured rates, joint observer, margin, trigger)", "", "_robust_terms"),
          ("robust terms' kernel (called by _rows_fast)", "_robust", "kernel"),
          ("workspace row (its compiled twin, or NumPy)", "", "_with_workspace"),
          ("backup switch", "", "_backup_nominal"),
          ("skip test (u_nom meets every row)", "", "_meets"),
          ("QP (DenseQP, the default's solver)", "qp", "solve"),
          ("slack + active set (apart)", "", "_active"),
          ("next step's predictions (apart)", "_robust", "predictions"),
          ("slack, active set, predictions (one call)", "_robust", "post"),
          ("QP half in one call: box, skip test, GI, clip, slack, predictions", "_robust",
           "qp_pass"))


def stages(hand: str, steps: int, nominal: str) -> dict:
    """Median µs per step of each stage of the default filter's step (see the module doc)."""
    env = BlindGraspEnv(hand=hand)
    flt = GraspConstraintFilter(env)           # the default configuration, its own solver
    spent: dict[str, float] = {}

    def timed(label: str, fn: Any) -> Any:
        def call(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0
        return call
    for label, path, name in STAGES:
        owner = getattr(flt, path) if path else flt
        if name == "kernel" and not hasattr(flt, "_rows_fast"):
            continue            # (a filter without it calls the kernel inside _robust_terms)
        if owner is not None and hasattr(owner, name):
            setattr(owner, name, timed(label, getattr(owner, name)))
    policy = make_agent(nominal, env) if nominal in ("random", "robust-pid") else None
    rng = np.random.default_rng(0)
    seed = 0
    obs, info = env.reset(seed=seed)
    flt.reset(initial_torque=info.get("hold_torque"))
    samples: dict[str, list[float]] = {label: [] for label, _, _ in STAGES}
    whole: list[float] = []
    skipped = 0
    hold = np.asarray(info["hold_torque"], dtype=float)
    for _ in range(steps):
        if nominal == "random0.3":
            u_nom = rng.uniform(-0.3, 0.3, flt.m) * flt.u_max
        else:
            u_nom = np.asarray(policy.act(obs) if policy is not None else hold, dtype=float)
        spent.clear()
        t0 = time.perf_counter()
        u, rep = flt.solve(obs, u_nom)
        dt = time.perf_counter() - t0
        if not rep["fallback"]:
            whole.append(dt)
            skipped += int(bool(rep.get("skipped")))
            for label in samples:
                samples[label].append(spent.get(label, 0.0))
        obs, _, term, trunc, info = env.step(np.asarray(u, dtype=np.float32))
        if term or trunc:
            seed += 1
            obs, info = env.reset(seed=seed)
            hold = np.asarray(info["hold_torque"], dtype=float)
            flt.reset(initial_torque=info.get("hold_torque"))
            if policy is not None:
                policy.reset()
    med = {label: float(np.median(v)) * 1e6 for label, v in samples.items() if any(v)}
    total = float(np.median(whole)) * 1e6
    rest = float(np.median(np.array(whole) - np.sum([samples[k] for k in med], axis=0))) * 1e6
    return {"hand": hand, "nominal": nominal, "steps": len(whole), "skipped": skipped,
            "stage_median_us": med, "rest_median_us": rest, "whole_median_us": total}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--repeat", type=int, default=3,
                   help="runs per hand; the one with the lowest sum of filter medians is reported")
    p.add_argument("--configs", default="thesis,robust",
                   help="filter configurations to time (comma-separated)")
    p.add_argument("--nominal", default="hold",
                   help="the nominal torque (comma-separated to time several): hold (the "
                        "reset's hold torque), random (the random agent, ±u_max), robust-pid, "
                        "random0.3 (uniform ±0.3 u_max)")
    p.add_argument("--driver", choices=FILTER_BACKENDS, default=None,
                   help="the backend whose torque steps the env (default: each configuration's "
                        "own solver, PIQP for thesis, GI for robust)")
    p.add_argument("--stages", action="store_true",
                   help="time each stage of the default filter's step instead (see the doc)")
    p.add_argument("--stages-hand", default="Allegro", choices=HANDS)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    nominals = args.nominal.split(",")
    for nom in nominals:
        if nom not in NOMINALS:
            p.error(f"--nominal {nom!r}: choose from {', '.join(NOMINALS)}")
    if args.stages:
        runs = [least_disturbed(partial(stages, args.stages_hand, args.steps, nom),
                                args.repeat, "whole_median_us") for nom in nominals]
        print(f"{args.stages_hand}, default filter "
              f"({FilterSettings.for_hand(args.stages_hand).solver}): median µs per step")
        print(f"{'stage':<64} " + " ".join(f"{r['nominal']:>10}" for r in runs))
        for label, _, _ in STAGES:
            print(f"{label:<64} " + " ".join(
                f"{r['stage_median_us'].get(label, float('nan')):>10.1f}" for r in runs))
        print(f"{'the rest (checks, products A u, report, call overhead)':<64} "
              + " ".join(f"{r['rest_median_us']:>10.1f}" for r in runs))
        print(f"{'whole step':<64} " + " ".join(f"{r['whole_median_us']:>10.1f}" for r in runs))
        save_json(args.json, runs)
        return
    rows = []
    for h in HANDS:
        for config in args.configs.split(","):
            for nom in nominals:
                driver = args.driver or FilterSettings.for_hand(h, config).solver
                rows.append(least_disturbed(
                    partial(bench, h, args.steps, config, nom, driver),
                    args.repeat, "sum_filter_median_us"))
    drivers = ", ".join(sorted({f"{r['config']}: {r['driver']}" for r in rows}))
    print(f"the env steps with the driver's torque ({drivers}); times in µs (medians unless "
          "p99; fallback steps apart)")
    fb_names = {"piqp": "PIQP", "daqp": "DAQP", "gi": "GI"}
    names = [fb_names[b] for b in FILTER_BACKENDS]
    head = (f"{'hand':<11} {'config':<7} {'nominal':<10} {'joints':>6} {'rows':>4} | "
            + " ".join(f"{'filter ' + n if i == 0 else n:>{11 if i == 0 else 5}} {'p99':>5}"
                       for i, n in enumerate(names)) + " | "
            + " ".join(f"{'bare ' + n if i == 0 else n:>{9 if i == 0 else 5}}"
                       for i, n in enumerate(names)) + " | "
            + " ".join(f"{'ratio ' + n if i == 0 else n:>{10 if i == 0 else 5}}"
                       for i, n in enumerate(names)) + " | "
            f"{'qpsolvers PIQP':>14} {'DAQP':>5} | "
            f"{'max|Δu − Δu_driver|/u_max':>27} {'fallbacks':>9} {'fb median':>9} | "
            f"{'driver: relaxed':>15} {'backup':>6} {'median':>14}")
    print(head)
    for r in rows:
        f, p99, bm, ra = (r["filter_median_us"], r["filter_p99_us"], r["bare_median_us"],
                          r["ratio"])
        fb = "/".join(str(r["fallback_steps"][b]) for b in FILTER_BACKENDS)
        fbm = "/".join(f"{r['fallback_median_us'][b]:.0f}" for b in FILTER_BACKENDS)
        du = "/".join(f"{r['max_du_over_u_max'][b]:.0e}" for b in FILTER_BACKENDS)
        d = r["driver"]
        print(f"{r['hand']:<11} {r['config']:<7} {r['nominal']:<10} {r['joints']:>6} "
              f"{r['rows']:>4} | "
              + " ".join(f"{f[b]:>{11 if i == 0 else 5}.0f} {p99[b]:>5.0f}"
                         for i, b in enumerate(FILTER_BACKENDS)) + " | "
              + " ".join(f"{bm[b]:>{9 if i == 0 else 5}.0f}"
                         for i, b in enumerate(FILTER_BACKENDS)) + " | "
              + " ".join(f"{ra[b]:>{10 if i == 0 else 5}.1f}"
                         for i, b in enumerate(FILTER_BACKENDS)) + " | "
              f"{bm['qpsolvers:piqp']:>14.0f} {bm['qpsolvers:daqp']:>5.0f} | "
              f"{du:>27} {fb:>9} {fbm:>9} | "
              f"{r['relaxed_steps'][d]:>15} {r['backup_steps'][d]:>6} "
              f"{r['relaxed_median_us'][d]:>4.0f}/{r['backup_median_us'][d]:>4.0f}/"
              f"{r['other_median_us'][d]:>4.0f}")
    save_json(args.json, rows)


if __name__ == "__main__":
    main()
