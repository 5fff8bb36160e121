"""The backup switch at work: one real-scale Allegro episode under ``push-away``, with and
without the filter's ``backup`` (the robust PID as a simplex backup).

    python benchmarks/backup_switch_trace.py [--seed 112] [--horizon 3] [--out docs/img]

Per control step it records the smallest measured contact-location barrier h (6.89)–(6.91)
of each fingertip (rad; below 0 the contact is inside the margin δ_r, at −δ_r it leaves the
§6.5.1 workspace and the episode ends ``off_fingertip``), whether that fingertip's location
rows were active in the QP, and the steps the backup drove the nominal. Writes
``OUT/backup_switch.png`` and ``OUT/backup_switch.json``.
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


def trace(seed: int, horizon_s: float, backup: str | None) -> dict:
    env = gym.make(f"BlindGrasp/Allegro-SetPoint-v{VERSIONS['Allegro']}", randomize=True,
                   horizon_s=horizon_s)
    # the location trigger alone, as it was introduced (the default also triggers on repeated
    # rate-limit releases, docs/safety_filter.md §1 item 7)
    f = GraspSafetyFilter(env, backup=backup, backup_release=0, backup_hold_s=0.5)
    fingers = f.filter.fingers
    policy = make_agent("push-away", env)
    obs, info = f.reset(seed=seed)
    policy.reset()
    policy.seed_episode(seed)
    t, h, active, on = [], [], [], []
    while True:
        u, _ = policy.predict(obs)
        obs, _, term, trunc, info = f.step(u)
        rep = info["safety_filter"]
        bar = rep["barriers"]
        t.append(info["time"])
        h.append([min(bar.get(f"{k}/{fi}", (np.nan, 0))[0] for k in
                      ("a_min", "a_max", "b_min", "b_max")) for fi in fingers])
        act = set(rep["active"])
        active.append([any(f"{k}/{fi}" in act for k in ("a_min", "a_max", "b_min", "b_max"))
                       for fi in fingers])
        on.append(bool(rep.get("backup")))
        if term or trunc:
            break
    env.close()
    return {"backup": backup, "fingers": fingers, "t": t, "h": h, "active": active,
            "backup_on": on, "failure": info["failure"], "end_time": info["time"],
            "object": info["object_name"], "tip_margin": f.filter.settings.tip_margin}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=112)
    p.add_argument("--horizon", type=float, default=3.0)
    p.add_argument("--out", default="docs/img")
    a = p.parse_args()
    runs = [trace(a.seed, a.horizon, None), trace(a.seed, a.horizon, "robust-pid")]
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "backup_switch.json"), "w") as fh:
        json.dump({"seed": a.seed, "runs": runs}, fh)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, r in zip(axes, runs):
        t, h = np.array(r["t"]), np.array(r["h"])
        for i, fi in enumerate(r["fingers"]):
            ax.plot(t, h[:, i], label=fi)
        on = np.array(r["backup_on"])
        if on.any():
            ax.fill_between(t, -0.15, 1.0, where=on, color="tab:green", alpha=0.15,
                            label="backup drives the nominal")
        ax.axhline(0.0, color="k", lw=0.8, ls="--")
        ax.axhline(-r["tip_margin"], color="tab:red", lw=0.8, ls=":")
        ax.set_ylim(-0.15, 1.0)
        ax.set_ylabel("smallest location\nbarrier h (rad)")
        end = "kept" if r["failure"] is None else f"{r['failure']} at {r['end_time']:.2f} s"
        ax.set_title(f"backup={r['backup']!s}: {end}", fontsize=10)
        ax.legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Allegro, push-away, seed {a.seed} ({runs[0]['object']}): dashed h = 0 (the margin "
                 "δ_r), dotted h = −δ_r (the fingertip's edge)", fontsize=9)
    fig.tight_layout()
    path = os.path.join(a.out, "backup_switch.png")
    fig.savefig(path, dpi=110)
    print("wrote", path)
    for r in runs:
        print(f"backup={r['backup']}: failure={r['failure']} at {r['end_time']:.3f} s, "
              f"backup steps {sum(r['backup_on'])}")


if __name__ == "__main__":
    main()
