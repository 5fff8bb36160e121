"""What the four §4.4.2 demonstrations (``ch4-hardware``) need: the study's runs over the
simulated Allegro's static joint friction, viscous joint damping and the Table 4.2 dither.

    python benchmarks/ch4_hardware_variants.py [--joint-friction 0,0.01,0.02,0.05,0.09]
        [--joint-damping 0,0.01,0.05] [--dither on,off] [--mu preset] [--workers 2]
        [--json PATH]

Each cell reruns the study's four runs with ``joint_friction`` (N·m, MuJoCo ``frictionloss``),
``joint_damping`` (N·m·s/rad), the dither on (the study) or off and the fingertip–object
friction μ (``preset``: the objects' 0.9, the study's), and checks the study's four claims. §4.4.2 says the real hand has "a large presence of static friction" (the reason for the
dither) and gives no value; it gives no joint damping. The study keeps the env's frictionless,
undamped joints, the same setting as ``ch6-hardware``: this table is a finding about what the
real hand must have had, not a fitted default. It also prints, per demonstration, the failure
and its time, and the final error of the demonstrated component (e_6 or e_3).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from _common import save_json  # noqa: E402  (benchmarks/_common.py)


def cell(args: tuple[float, float, bool, float | None, float | None]) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from dataclasses import replace

    from blindgrasp_gym.experiments import studies as S

    jf, jd, dither, mu, horizon = args
    study = S.STUDIES["ch4-hardware"]
    res, runs = {}, []
    for run in study.runs:
        akw = dict(run.agent_kwargs) if dither else {**run.agent_kwargs, "dither": None}
        env = {**run.env_kwargs, "joint_friction": jf, "joint_damping": jd}
        if mu is not None:
            env["friction"] = mu
        r = replace(run, env_kwargs=env, agent_kwargs=akw)
        res[run.label] = out = S._run(r, "physical", horizon, None)
        k = 5 if run.env_kwargs["delta_r"][5] else 2
        runs.append({"label": run.label, "failure": out.failure,
                     "failure_time": out.failure_time,
                     "final_error": float(out.trace["e"][-1, k])})
    claims = study.claims(res)
    return {"joint_friction": jf, "joint_damping": jd, "dither": dither, "mu": mu,
            "holds": [c["holds"] for c in claims], "runs": runs}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--joint-friction", default="0,0.01,0.02,0.05,0.09")
    p.add_argument("--joint-damping", default="0,0.01,0.05")
    p.add_argument("--dither", default="on,off")
    p.add_argument("--mu", default="preset", help="comma list; 'preset': the objects' own")
    p.add_argument("--horizon", type=float, default=None, help="override the runs' 8 s")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    jfs = [float(x) for x in a.joint_friction.split(",")]
    jds = [float(x) for x in a.joint_damping.split(",")]
    dithers = [{"on": True, "off": False}[x] for x in a.dither.split(",")]
    mus = [None if x == "preset" else float(x) for x in a.mu.split(",")]
    cells = [(jf, jd, d, mu, a.horizon)
             for mu, d, jf, jd in itertools.product(mus, dithers, jfs, jds)]
    t0 = time.perf_counter()
    if a.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers) as pool:
            rows = pool.map(cell, cells)
    else:
        rows = [cell(c) for c in cells]
    print(f"{'μ':>6} {'dither':>6} {'friction':>8} {'damping':>7}  claims  "
          "sphere 0.20 rot | cube 0.20 rot | sphere 0.09 rot | sphere 0.20 transl")
    for r in rows:
        runs = "  ".join(f"{'✓' if h else '✗'} " + (
            f"{x['failure']} {x['failure_time']:.2f} s" if x["failure"] else
            f"held {x['final_error']:+.3f}") for h, x in zip(r["holds"], r["runs"]))
        mu = "preset" if r["mu"] is None else f"{r['mu']:g}"
        print(f"{mu:>6} {'on' if r['dither'] else 'off':>6} {r['joint_friction']:>8g} "
              f"{r['joint_damping']:>7g}  {sum(r['holds'])}/4  {runs}")
    save_json(a.json, {"args": vars(a), "cells": rows, "wall_s": time.perf_counter() - t0})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
