"""What the simulated hardware demonstrations need: a hardware study's runs over the simulated
Allegro's static joint friction and viscous joint damping (and, for ``ch4-hardware``, the Table 4.2
dither on or off).

    python benchmarks/ch4_hardware_variants.py [--study ch4-hardware | ch5-hardware]
        [--joint-friction 0,0.01,0.02,0.05,0.09] [--joint-damping 0,0.01,0.05]
        [--dither on,off] [--mu preset] [--workers 2] [--json PATH]

Each cell reruns the study's runs with ``joint_friction`` (N·m, MuJoCo ``frictionloss``),
``joint_damping`` (N·m·s/rad), the dither on (the study) or off (``ch4-hardware`` only; the
§5.4.2 runs have none) and the fingertip–object friction μ (``preset``: the study's objects' own),
and checks the study's claims. §4.4.2 says the real hand has "a large presence of static
friction" (the reason for the dither), and §5.4.2 stops the integrators inside v_p, v_o "to
prevent the hunting effect that results from integral action in the presence of static
friction"; neither gives a value, nor any joint damping. The studies keep the env's
frictionless, undamped joints, the same setting as ``ch6-hardware``: this table is a finding
about what the real hand must have had, not a fitted default. It also prints, per run, the
failure and its time, or the final error of the demonstrated component (e_6, e_3 or e_1).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from _common import save_json  # noqa: E402  (benchmarks/_common.py)


def _component(delta_r: list[float]) -> int:
    """The error component a run demonstrates: ψ (e_6) for a rotation, else the translated one."""
    if delta_r[5]:
        return 5
    return int(next(i for i in range(3) if delta_r[i]))


def cell(args: tuple[str, float, float, bool, float | None, float | None]) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from dataclasses import replace

    from blindgrasp_gym.experiments import studies as S

    name, jf, jd, dither, mu, horizon = args
    study = S.STUDIES[name]
    res, runs = {}, []
    for run in study.runs:
        akw = dict(run.agent_kwargs) if dither else {**run.agent_kwargs, "dither": None}
        env = {**run.env_kwargs, "joint_friction": jf, "joint_damping": jd}
        if mu is not None:
            env["friction"] = mu
        r = replace(run, env_kwargs=env, agent_kwargs=akw)
        res[run.label] = out = S._run(r, "physical", horizon, None)
        k = _component(run.env_kwargs["delta_r"])
        runs.append({"label": run.label, "failure": out.failure,
                     "failure_time": out.failure_time,
                     "final_error": float(out.trace["e"][-1, k])})
    claims = study.claims(res)
    return {"study": name, "joint_friction": jf, "joint_damping": jd, "dither": dither,
            "mu": mu, "holds": [c["holds"] for c in claims], "runs": runs}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--study", default="ch4-hardware", choices=("ch4-hardware", "ch5-hardware"))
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
    if a.study != "ch4-hardware":
        dithers = [True]                  # the study's agents as they are: no dither to drop
    mus = [None if x == "preset" else float(x) for x in a.mu.split(",")]
    cells = [(a.study, jf, jd, d, mu, a.horizon)
             for mu, d, jf, jd in itertools.product(mus, dithers, jfs, jds)]
    t0 = time.perf_counter()
    if a.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers) as pool:
            rows = pool.map(cell, cells)
    else:
        rows = [cell(c) for c in cells]
    print(f"{'μ':>6} {'dither':>6} {'friction':>8} {'damping':>7}  claims  "
          + " | ".join(x["label"] for x in rows[0]["runs"]))
    for r in rows:
        runs = "  ".join(f"{x['failure']} {x['failure_time']:.2f} s" if x["failure"] else
                         f"held {x['final_error']:+.3f}" for x in r["runs"])
        marks = "".join("✓" if h else "✗" for h in r["holds"])
        mu = "preset" if r["mu"] is None else f"{r['mu']:g}"
        dither = "–" if r["study"] != "ch4-hardware" else "on" if r["dither"] else "off"
        print(f"{mu:>6} {dither:>6} {r['joint_friction']:>8g} "
              f"{r['joint_damping']:>7g}  {sum(r['holds'])}/{len(r['holds'])} {marks}  {runs}")
    save_json(a.json, {"args": vars(a), "cells": rows, "wall_s": time.perf_counter() - t0})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
