"""Safety-filter step time against the bare QP solve it makes, per hand, in one run.

    python benchmarks/bench_filter.py [--steps 300] [--repeat 3] [--configs thesis,robust]
        [--json PATH]

For each hand: median and p99 of one filter step (build the constraints of (6.101) and solve),
the bare PIQP solve of the same QP (DenseSolver update + solve, torque bounds as PIQP's box), their ratio, and the same QP
through ``qpsolvers.solve_qp(..., solver="piqp")`` (which rebuilds the solver every call).
Each hand is run ``--repeat`` times and the least-disturbed run (lowest filter median) is
reported, as ``timeit`` reports its minimum; every run's median is in the JSON.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import piqp
import qpsolvers

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers import GraspSafetyFilter
from _common import least_disturbed, save_json  # benchmarks/_common.py (this folder is on sys.path)

HANDS = ("HandModel1", "Allegro10x", "Allegro")


def bench(hand: str, steps: int, config: str = "robust") -> dict:
    env = BlindGraspEnv(hand=hand)
    f = GraspSafetyFilter(env, config=config)
    obs, info = f.reset(seed=0)
    u_nom = info["hold_torque"].astype(np.float32)
    flt = f.filter
    m = flt.m
    t_filter, t_bare, t_qps = [], [], []
    bare = None
    fallbacks = 0
    seed = [0]
    for _ in range(steps):
        t0 = time.perf_counter()
        u, rep = flt.solve(obs, u_nom)
        t_filter.append(time.perf_counter() - t0)
        if rep["fallback"]:
            fallbacks += 1
            obs = _advance(env, flt, u, seed)
            continue
        A, b = flt.last_A, flt.last_b
        P, c = 2.0 * np.eye(m), -2.0 * u_nom.astype(float)
        lb, ub = np.full(m, -flt.u_max), np.full(m, flt.u_max)
        if bare is None:     # the same QP straight into PIQP: setup once, then update + solve
            bare = piqp.DenseSolver()
            bare.settings.verbose = False
            bare.setup(P=P, c=c, A=np.zeros((0, m), order="F"), b=np.zeros(0),
                       G=np.asfortranarray(A), h_l=b, h_u=np.full(len(b), np.inf), x_l=lb, x_u=ub)
        t0 = time.perf_counter()
        bare.update(c=c, G=np.asfortranarray(A), h_l=b)
        status = bare.solve()
        t_bare.append(time.perf_counter() - t0)
        assert status == piqp.PIQP_SOLVED, status
        t0 = time.perf_counter()
        qpsolvers.solve_qp(P, c, -A, -b, lb=lb, ub=ub,
                           solver="piqp")
        t_qps.append(time.perf_counter() - t0)
        obs = _advance(env, flt, u, seed)
    tf, tb, tq = (np.array(x) * 1e6 for x in (t_filter, t_bare, t_qps))
    return {"hand": hand, "config": config, "joints": m, "rows": flt.rows,
            "filter_median_us": float(np.median(tf)), "filter_p99_us": float(np.percentile(tf, 99)),
            "piqp_median_us": float(np.median(tb)), "ratio": float(np.median(tf) / np.median(tb)),
            "qpsolvers_median_us": float(np.median(tq)), "fallback_steps": fallbacks,
            "steps": steps}


def _advance(env, flt, u, seed: list) -> np.ndarray:
    """Step with the filtered torque (the filter in the loop); a new episode if the grasp
    ends, so every sample is a held grasp."""
    obs, _, term, trunc, _ = env.step(np.asarray(u, dtype=np.float32))
    if term or trunc:
        seed[0] += 1
        obs, _ = env.reset(seed=seed[0])
        flt.reset(initial_torque=env.scene.u_hold if hasattr(env, "scene") else None)
    return obs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--repeat", type=int, default=3,
                   help="runs per hand; the one with the lowest filter median is reported")
    p.add_argument("--configs", default="thesis,robust",
                   help="filter configurations to time (comma-separated)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    rows = []
    for h in HANDS:
        for config in args.configs.split(","):
            rows.append(least_disturbed(lambda h=h, config=config: bench(h, args.steps, config),
                                        args.repeat,
                                        "filter_median_us"))
    print(f"{'hand':<11} {'config':<7} {'joints':>6} {'rows':>5} {'filter med [us]':>15} "
          f"{'p99 [us]':>9} {'PIQP med [us]':>13} {'ratio':>6} {'qpsolvers [us]':>14} "
          f"{'fallbacks':>9}")
    for r in rows:
        print(f"{r['hand']:<11} {r['config']:<7} {r['joints']:>6} {r['rows']:>5} "
              f"{r['filter_median_us']:>15.0f} "
              f"{r['filter_p99_us']:>9.0f} {r['piqp_median_us']:>13.0f} {r['ratio']:>6.1f} "
              f"{r['qpsolvers_median_us']:>14.0f} {r['fallback_steps']:>9}")
    save_json(args.json, rows)


if __name__ == "__main__":
    main()
