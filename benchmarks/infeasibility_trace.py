"""Why the real-scale Allegro still lost grasps under ``push-away``: the QP turns infeasible.

    python benchmarks/infeasibility_trace.py [--seed 130] [--horizon 6] [--out docs/img]

One episode (a tuning seed, never a reported one) run twice with the default filter: once with
the rate-limit-release trigger of the backup off (``backup_release=0``, the backup held 0.5 s:
the default before that trigger existed), once as the default is now. Every third step it
measures how feasible the step's rows are: the largest t such that some torque within the
torque bounds meets every row with t to spare, each row scaled by its norm (a linear
program, solved with SciPy's HiGHS; t < 0: the rows are infeasible), for all rows, the no-slip
rows (6.81) alone and the joint-limit rows (6.82)–(6.88) alone. At the first infeasible step
it drops each joint-limit row in turn and reports the rows whose removal makes the no-slip and
joint rows feasible again, with their barrier values. Writes ``OUT/infeasibility.png`` and
``OUT/infeasibility.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import gymnasium as gym  # noqa: E402

import blindgrasp_gym  # noqa: E402,F401
from blindgrasp_gym.agents import make_agent  # noqa: E402
from blindgrasp_gym.registration import VERSIONS  # noqa: E402
from blindgrasp_gym.wrappers import GraspSafetyFilter  # noqa: E402


def feasibility(A: np.ndarray, b: np.ndarray, u_max: float, rows: list[int]) -> float:
    """max t s.t. Â_j u / ‖Â_j‖ − b̂_j / ‖Â_j‖ ≥ t for j in ``rows``, |u| ≤ u_max (t ≤ 1)."""
    from scipy.optimize import linprog

    m = A.shape[1]
    Ar, br = A[rows], b[rows]
    nr = np.linalg.norm(Ar, axis=1)
    nr[nr < 1e-12] = 1.0
    Ar, br = Ar / nr[:, None], br / nr
    c = np.zeros(m + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([-Ar, np.ones((len(rows), 1))]), b_ub=-br,
                  bounds=[(-u_max, u_max)] * m + [(None, 1.0)], method="highs")
    return float(-res.fun) if res.status == 0 else float("nan")


def trace(seed: int, horizon_s: float, **settings) -> dict:
    env = gym.make(f"BlindGrasp/Allegro-SetPoint-v{VERSIONS['Allegro']}", randomize=True,
                   horizon_s=horizon_s)
    f = GraspSafetyFilter(env, **settings)
    flt = f.filter
    policy = make_agent("push-away", env)
    obs, info = f.reset(seed=seed)
    policy.reset()
    policy.seed_episode(seed)
    names = flt.names
    groups = {"slip": [i for i, n in enumerate(names) if n.startswith("slip/")],
              "joint": [i for i, n in enumerate(names) if n.startswith(("q_max/", "q_min/"))]}
    out: dict = {"settings": settings, "t": [], "released": [], "relaxed": [], "backup": [],
                 "margin_t": [], "margin_all": [], "margin_slip": [], "margin_joint": [],
                 "first_infeasible": None}
    k = 0
    while True:
        obs, _, term, trunc, info = f.step(policy.predict(obs)[0])
        rep = info["safety_filter"]
        out["t"].append(info["time"])
        out["released"].append(bool(rep.get("rate_limit_released")))
        out["relaxed"].append(bool(rep.get("relaxed")))
        out["backup"].append(bool(rep.get("backup")))
        if not rep["fallback"] and (k % 3 == 0 or (rep.get("relaxed")
                                                   and out["first_infeasible"] is None)):
            A, b = flt.last_A, flt.last_b
            out["margin_t"].append(info["time"])
            out["margin_all"].append(feasibility(A, b, flt.u_max, list(range(len(b)))))
            out["margin_slip"].append(feasibility(A, b, flt.u_max, groups["slip"]))
            out["margin_joint"].append(feasibility(A, b, flt.u_max, groups["joint"]))
            if rep.get("relaxed") and out["first_infeasible"] is None:
                both = groups["slip"] + groups["joint"]
                drops = []
                for j in groups["joint"]:
                    v = feasibility(A, b, flt.u_max, [i for i in both if i != j])
                    if v >= 0:
                        drops.append({"row": names[j], "margin_without": v,
                                      "h": float(flt._H[j]), "B": float(flt._B[j])})
                out["first_infeasible"] = {
                    "time": info["time"], "all": out["margin_all"][-1],
                    "slip_alone": out["margin_slip"][-1], "joint_alone": out["margin_joint"][-1],
                    "slip_and_joint": feasibility(A, b, flt.u_max, both),
                    "rows_whose_removal_restores_feasibility": sorted(
                        drops, key=lambda d: -d["margin_without"]),
                    "true_beta": [float(x) for x in info["required_friction"]],
                    "friction": float(info["friction"])}
        k += 1
        if term or trunc:
            break
    out["failure"], out["end_s"] = info["failure"], float(info["time"])
    out["backup_share"] = float(np.mean(out["backup"]))
    env.close()
    return out


def plot(runs: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 3.1 * len(runs)), sharex=True,
                             squeeze=False)
    for ax, r in zip(axes[:, 0], runs):
        t = np.asarray(r["margin_t"])
        ax.plot(t, r["margin_slip"], lw=1.0, color="tab:blue", label="no-slip rows alone")
        ax.plot(t, r["margin_joint"], lw=1.0, color="tab:orange", label="joint-limit rows alone")
        ax.plot(t, r["margin_all"], lw=1.4, color="k", label="all rows")
        ax.axhline(0.0, color="grey", lw=0.8)
        ax.set_ylim(-0.05, 0.3)
        ts = np.asarray(r["t"])
        rel = np.asarray(r["released"], dtype=float)
        count = np.convolve(rel, np.ones(10))[:len(rel)]
        ax2 = ax.twinx()
        ax2.plot(ts, count, color="tab:purple", lw=0.6, alpha=0.6,
                 label="rate limit released, last 10 steps")
        ax2.set_ylim(0, 10.5)
        ax2.set_ylabel("releases in 10 steps", fontsize=8, color="tab:purple")
        bk = np.asarray(r["backup"])
        if bk.any():
            ax.fill_between(ts, -0.05, 0.3, where=bk, color="tab:green", alpha=0.18, lw=0,
                            label="backup drives the nominal")
        relaxed = ts[np.asarray(r["relaxed"])]
        ax.plot(relaxed, np.full(len(relaxed), -0.04), "|", color="tab:red", ms=8,
                label="QP infeasible (relaxed)")
        s = r["settings"]
        title = ("rate-limit-release trigger off (backup_release=0, hold 0.5 s)"
                 if s.get("backup_release") == 0 else "the default (backup_release=4, hold 0.1 s)")
        ax.set_title(f"{title}: {r['failure'] or 'held'} at {r['end_s']:.2f} s, "
                     f"backup {100 * r['backup_share']:.0f} % of steps", fontsize=9)
        ax.set_ylabel("feasibility margin t")
        if ax is axes[0, 0]:
            h1, l1 = ax.get_legend_handles_labels()
            h2, l2 = ax2.get_legend_handles_labels()
            ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right", ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=130)
    p.add_argument("--horizon", type=float, default=6.0)
    p.add_argument("--out", default="docs/img")
    a = p.parse_args()
    runs = [trace(a.seed, a.horizon, backup_release=0, backup_hold_s=0.5),
            trace(a.seed, a.horizon)]
    for r in runs:
        print(f"{r['settings'] or 'default'}: {r['failure'] or 'held'} at {r['end_s']:.2f} s, "
              f"backup {r['backup_share']:.1%} of steps, relaxed {sum(r['relaxed'])} steps")
        fi = r["first_infeasible"]
        if fi:
            print(f"  first infeasible at {fi['time']:.3f} s: margins all {fi['all']:+.4f}, "
                  f"no-slip alone {fi['slip_alone']:+.4f}, joint alone {fi['joint_alone']:+.4f},"
                  f" both {fi['slip_and_joint']:+.4f}; true beta {np.round(fi['true_beta'], 2)}"
                  f" vs mu {fi['friction']:.2f}")
            for d in fi["rows_whose_removal_restores_feasibility"][:4]:
                print(f"    without {d['row']}: {d['margin_without']:+.4f} "
                      f"(h = {d['h']:.3f} rad, B = {d['B']:.3f} rad/s)")
    os.makedirs(a.out, exist_ok=True)
    plot(runs, os.path.join(a.out, "infeasibility.png"))
    with open(os.path.join(a.out, "infeasibility.json"), "w") as fh:
        json.dump(runs, fh)
    print(f"saved {a.out}/infeasibility.png, {a.out}/infeasibility.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
