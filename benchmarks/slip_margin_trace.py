"""The no-slip margin ε as the grip floor: one zero-torque episode per ε, traced.

    python benchmarks/slip_margin_trace.py [--seed 7003] [--eps 0.03,0.075,0.15]
                                           [--hand Allegro] [--out docs/img] [--json PATH]

Under the ``zero`` policy the default (``robust``) filter sends the least torque its rows
allow, so the no-slip rows (6.81), Λ R_cpᵀ f̂_c ≥ ε + κE_i, set how hard the fingertips
press: ε is the grip's floor. One episode per ε (``robust+slip_margin=ε``, randomised object
of ``--seed``), and per control step, from the privileged truth in ``info``: each contact's
normal force, its friction ratio β_i / μ (``required_friction`` over ``friction``), the object's
tilt from its reset orientation, and the smallest no-slip margin the filter predicted at the
torque it sent (``slip/*`` barrier values). Writes ``OUT/slip_margin_trace.png`` and
``OUT/slip_margin_trace.json``; ``docs/safety_filter.md`` §5 reads them.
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


def _tilt(q0: np.ndarray, q: np.ndarray) -> float:
    """The angle (rad) between two unit quaternions (w, x, y, z)."""
    return float(2.0 * np.arccos(min(1.0, abs(float(np.dot(q0, q))))))


def trace(hand: str, seed: int, eps: float, horizon_s: float) -> dict:
    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                   horizon_s=horizon_s)
    f = GraspSafetyFilter(env, config="robust", slip_margin=eps)
    policy = make_agent("zero", env)
    obs, info = f.reset(seed=seed)
    policy.reset()
    q0 = np.asarray(info["object_quat"], dtype=float)
    out: dict = {"eps": eps, "seed": seed, "hand": hand, "object": info.get("object_name"),
                 "mass": float(info["object_mass"]), "friction": float(info["friction"]),
                 "t": [], "fn": [], "beta_over_mu": [], "tilt": [], "min_slip_margin": [],
                 "failure": None, "failure_time": None}
    for _ in range(int(round(horizon_s / env.unwrapped.control_dt))):
        obs, _, term, trunc, info = f.step(policy.predict(obs)[0])
        bar = info["safety_filter"]["barriers"]
        slip = [v[0] for k, v in bar.items() if k.startswith("slip/") and np.isfinite(v[0])]
        out["t"].append(float(info["time"]))
        out["fn"].append([float(np.linalg.norm(x)) for x in np.asarray(info["contact_forces"])])
        out["beta_over_mu"].append((np.asarray(info["required_friction"], dtype=float)
                                    / float(info["friction"])).tolist())
        out["tilt"].append(_tilt(q0, np.asarray(info["object_quat"], dtype=float)))
        out["min_slip_margin"].append(min(slip) if slip else float("nan"))
        if term or trunc:
            out["failure"] = info.get("failure")
            out["failure_time"] = float(info["time"]) if info.get("failure") else None
            break
    env.close()
    return out


def plot(runs: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, r in enumerate(runs):
        t, c = np.array(r["t"]), colors[k % len(colors)]
        end = (f"lost at {r['failure_time']:.2f} s ({r['failure']})" if r["failure"]
               else "held 15 s")
        lab = f"ε = {r['eps']:g} N: {end}"
        axes[0].plot(t, np.min(np.array(r["fn"]), axis=1), color=c, label=lab)
        axes[1].plot(t, np.max(np.array(r["beta_over_mu"]), axis=1), color=c, label=lab)
        axes[2].plot(t, r["tilt"], color=c, label=lab)
    r0 = runs[0]
    axes[0].set_ylabel("smallest normal\nforce [N]")
    axes[0].set_yscale("log")
    axes[0].axhline(r0["mass"] * 9.81, color="k", lw=0.8, ls=":")
    axes[0].text(0.2, r0["mass"] * 9.81 * 1.1, "object weight", fontsize=8)
    axes[1].set_ylabel("largest β_i / μ\n(true)")
    axes[1].axhline(1.0, color="k", lw=0.8, ls=":")
    axes[2].set_ylabel("object tilt [rad]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(f"{r0['hand']}, zero torque through the default filter, seed {r0['seed']} "
                      f"({r0['object']}, {r0['mass'] * 1000:.0f} g, μ = {r0['friction']:.2f})",
                      fontsize=9)
    axes[2].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hand", default="Allegro")
    p.add_argument("--seed", type=int, default=7003)
    p.add_argument("--eps", default="0.03,0.075,0.15")
    p.add_argument("--horizon", type=float, default=15.0)
    p.add_argument("--out", default="docs/img")
    p.add_argument("--json", default=None, help="default: OUT/slip_margin_trace.json")
    a = p.parse_args(argv)
    runs = [trace(a.hand, a.seed, float(e), a.horizon) for e in a.eps.split(",")]
    for r in runs:
        fn = np.array(r["fn"])
        end = f"lost at {r['failure_time']:.3f} s ({r['failure']})" if r["failure"] else "held"
        print(f"ε = {r['eps']:g} N: {end}; median smallest normal force "
              f"{np.median(fn.min(axis=1)):.3f} N, largest tilt {max(r['tilt']):.3f} rad")
    os.makedirs(a.out, exist_ok=True)
    plot(runs, os.path.join(a.out, "slip_margin_trace.png"))
    with open(a.json or os.path.join(a.out, "slip_margin_trace.json"), "w") as fh:
        json.dump(runs, fh)
    print(f"saved {a.out}/slip_margin_trace.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
