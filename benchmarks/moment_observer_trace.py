"""The blind model's missing gravity moment: one robust-PID episode with and without the moment
observer, traced.

    python benchmarks/moment_observer_trace.py [--hand HandModel1] [--seed 1007]
                                               [--horizon 15] [--out docs/img] [--json PATH]

The thesis's blind model (§6.4.2) puts the object's centre of mass at the virtual frame p_o,
the fingertips' centroid (6.104). Where a real object's lies elsewhere, the torque that holds
it balances the weight's moment (p_com − p_o) × m g, which the model does not have: it
predicts the object turning under that torque. The default filter with
``moment_observer_s`` = 0 and with its default (0.2 s), the robust PID on the set point of a
randomised object (``--seed``), and per control step: the position error ‖e_p‖, the filter's
correction ‖u − u_nom‖ / ‖u_nom‖, the observer's estimate τ̂ beside the privileged truth
(p_com − p_o) × m g (``info``), and the contact-location rows active at the torque sent.
Writes ``OUT/moment_observer_trace.png`` and ``--json``; ``docs/safety_filter.md`` §5 reads
them.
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


def trace(hand: str, seed: int, tau: float, horizon_s: float) -> dict:
    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                   horizon_s=horizon_s)
    f = GraspSafetyFilter(env, config="robust", moment_observer_s=tau)
    flt = f.filter
    policy = make_agent("robust-pid", env)
    obs, info = f.reset(seed=seed)
    policy.reset()
    out: dict = {"moment_observer_s": tau, "seed": seed, "hand": hand,
                 "object": info.get("object_name"), "mass": float(info["object_mass"]),
                 "t": [], "e_p": [], "correction_ratio": [], "moment_estimate": [],
                 "moment_true": [], "location_rows_active": [], "failure": None}
    lay = env.unwrapped.obs_layout
    for _ in range(int(round(horizon_s / env.unwrapped.control_dt))):
        obs, _, term, trunc, info = f.step(policy.predict(obs)[0])
        rep = info["safety_filter"]
        o = np.asarray(obs, dtype=float)
        flt.nominal.update(o[flt._iq], o[flt._iqd])
        p_o = flt.nominal.tip_positions().mean(axis=0)
        truth = np.cross(np.asarray(info["object_com"]) - p_o, info["object_mass"] * flt.gravity)
        e = o[lay["x"]][:3] - o[lay["r"]][:3]
        out["t"].append(float(info["time"]))
        out["e_p"].append(float(np.linalg.norm(e)))
        out["correction_ratio"].append(float(rep["correction"])
                                       / max(float(np.linalg.norm(rep["u_nom"])), 1e-12))
        out["moment_estimate"].append(flt.object.moment.tolist())
        out["moment_true"].append(truth.tolist())
        out["location_rows_active"].append([a for a in rep["active"] if a[:2] in ("a_", "b_")])
        if term or trunc:
            out["failure"] = info["failure"]
            break
    env.close()
    return out


def plot(runs: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for r in runs:
        label = ("thesis model (no moment)" if r["moment_observer_s"] == 0
                 else f"moment observer τ = {r['moment_observer_s']} s")
        t = np.asarray(r["t"])
        ax[0].semilogy(t, np.maximum(r["e_p"], 1e-6), label=label)
        ax[1].plot(t, r["correction_ratio"], label=label)
        if r["moment_observer_s"] > 0:
            est, true = np.asarray(r["moment_estimate"]), np.asarray(r["moment_true"])
            for k, c in enumerate("xyz"):
                ax[2].plot(t, est[:, k], color=f"C{k}", label=f"τ̂_{c} (touch)")
                ax[2].plot(t, true[:, k], color=f"C{k}", ls="--", lw=1,
                           label=f"(p_com − p_o) × m g, {c} (truth)")
    ax[0].set_ylabel("‖e_p‖ (m)")
    ax[0].legend(fontsize=8)
    ax[1].set_ylabel("‖u − u_nom‖ / ‖u_nom‖")
    ax[1].legend(fontsize=8)
    ax[2].set_ylabel("moment about p_o (N·m)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(fontsize=7, ncol=3)
    r = runs[0]
    fig.suptitle(f"{r['hand']}, robust PID + default filter, seed {r['seed']} "
                 f"({r['object']}, {r['mass']:.3f} kg)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hand", default="HandModel1")
    p.add_argument("--seed", type=int, default=1007)
    p.add_argument("--horizon", type=float, default=15.0)
    p.add_argument("--tau", type=float, default=0.2, help="the observer's time constant (s)")
    p.add_argument("--out", default="docs/img")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    runs = [trace(a.hand, a.seed, tau, a.horizon) for tau in (0.0, a.tau)]
    for r in runs:
        share = np.mean([bool(x) for x in r["location_rows_active"]])
        print(f"moment_observer_s={r['moment_observer_s']}: final ‖e_p‖ {r['e_p'][-1] * 1e3:.3f} mm, "
              f"mean correction ratio {np.mean(r['correction_ratio']):.3f}, a location row "
              f"active on {share:.1%} of the steps, failure {r['failure']}")
    est, true = np.asarray(runs[1]["moment_estimate"]), np.asarray(runs[1]["moment_true"])
    print(f"estimate at the end {np.round(est[-1], 4)} N·m, truth {np.round(true[-1], 4)} N·m")
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "moment_observer_trace.png")
    plot(runs, path)
    print(f"saved {path}")
    if a.json:
        os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
        with open(a.json, "w") as fh:
            json.dump(runs, fh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
