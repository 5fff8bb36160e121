"""Where do the three §6.5.3 demonstrations behave as the thesis reports? A grid over the
simulated Allegro's static joint friction and the fingertip–sphere friction coefficient.

    python benchmarks/ch6_hardware_friction_grid.py [--joint-friction 0,0.005,0.01,0.02,0.04]
        [--mu 0.5,0.7,0.9,1.2] [--workers 2] [--json PATH] [--out DIR]

For each cell the study's three runs (``ch6-hardware``: r_ψ = 0.3 rad with the filter, 0.7 rad
alone, 0.7 rad with the filter) run with ``joint_friction`` (N·m, MuJoCo ``frictionloss``) and
``friction`` (μ), and the study's six claims are checked. The thesis gives neither value; the
study itself keeps the env's defaults (no joint friction, μ = 0.9), stated before any run. This
grid is a finding about where the real hand must have been, not a fitted default. Output: the
table, ``DIR/ch6_hardware_friction_grid.png`` (claims that hold per cell) and ``--json``.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from _common import save_json  # noqa: E402  (benchmarks/_common.py)


def cell(args: tuple[float, float, float | None]) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from dataclasses import replace

    from blindgrasp_gym.experiments import studies as S

    jf, mu, horizon = args
    study = S.STUDIES["ch6-hardware"]
    res = {}
    for run in study.runs:
        r = replace(run, env_kwargs={**run.env_kwargs, "joint_friction": jf, "friction": mu})
        res[run.label] = S._run(r, "physical", horizon, None)
    claims = study.claims(res)
    return {"joint_friction": jf, "mu": mu, "holds": [c["holds"] for c in claims],
            "claims": [c["claim"] for c in claims],
            "evidence": [c["evidence"] for c in claims]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--joint-friction", default="0,0.005,0.01,0.02,0.04")
    p.add_argument("--mu", default="0.5,0.7,0.9,1.2")
    p.add_argument("--horizon", type=float, default=None, help="override the runs' 10 s")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None)
    p.add_argument("--out", default="runs/friction-grid")
    a = p.parse_args(argv)
    jfs = [float(x) for x in a.joint_friction.split(",")]
    mus = [float(x) for x in a.mu.split(",")]
    cells = [(jf, mu, a.horizon) for jf, mu in itertools.product(jfs, mus)]
    from tqdm import tqdm

    t0 = time.perf_counter()
    if a.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(a.workers) as pool:
            rows = list(tqdm(pool.imap(cell, cells), total=len(cells), desc="cells"))
    else:
        rows = [cell(c) for c in tqdm(cells, desc="cells")]
    print(f"{'joint friction [N·m]':>20} {'μ':>5}  D1 D1 D2 D2 D3 D3  claims")
    for r in rows:
        marks = "  ".join("✓" if h else "✗" for h in r["holds"])
        print(f"{r['joint_friction']:>20g} {r['mu']:>5g}  {marks}  {sum(r['holds'])}/6")
    all_ok = [(r["joint_friction"], r["mu"]) for r in rows if all(r["holds"])]
    print(f"all six claims hold in {len(all_ok)} of {len(rows)} cells: {all_ok}")
    os.makedirs(a.out, exist_ok=True)
    _plot(rows, jfs, mus, os.path.join(a.out, "ch6_hardware_friction_grid.png"))
    save_json(a.json, {"args": vars(a), "cells": rows, "all_hold": all_ok,
                       "wall_s": time.perf_counter() - t0})
    return 0


def _plot(rows, jfs, mus, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    grid = np.zeros((len(jfs), len(mus)))
    for r in rows:
        grid[jfs.index(r["joint_friction"]), mus.index(r["mu"])] = sum(r["holds"])
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    im = ax.imshow(grid, origin="lower", cmap="viridis", vmin=0, vmax=6, aspect="auto")
    for i, j in itertools.product(range(len(jfs)), range(len(mus))):
        ax.text(j, i, f"{int(grid[i, j])}/6", ha="center", va="center",
                color="w" if grid[i, j] < 4 else "k")
    ax.set_xticks(range(len(mus)), [f"{m:g}" for m in mus])
    ax.set_yticks(range(len(jfs)), [f"{j:g}" for j in jfs])
    ax.set_xlabel("fingertip–sphere friction μ")
    ax.set_ylabel("static joint friction [N·m]")
    ax.set_title("ch6-hardware: claims that hold (of 6)")
    fig.colorbar(im, ax=ax, label="claims holding")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
