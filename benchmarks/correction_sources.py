"""Where does the default filter's correction of the robust PID come from? Which rows are active
on the steps that correct it, and when.

    python benchmarks/correction_sources.py [--hand Allegro10x] [--seed 100] [--episodes 30]
                                            [--horizon 15] [--filter robust] [--workers 2]
                                            [--json PATH]

On randomised SetPoint objects (``randomize=True``) it runs the robust PID alone, keeps the
seeds it holds for the whole horizon, and runs those again with the default filter (or
``--filter``: a configuration name of ``bench_filter_robustness.py``, such as
``robust+joint_rate_margin=0.0``). On every
step of the filtered runs it takes the correction ‖u − u_nom‖ and the names of the active rows
(the report's ``active``: slack below the QP's tolerance), and sorts the step by the kinds of
row active on it:

* ``slip`` (the no-slip pyramid rows (6.81)), ``q_max`` / ``q_min`` (the joint-limit rows
  (6.88)), ``location`` (the contact-location rows (6.98)), ``f_max``, ``workspace``;
* ``bounds`` where the torque changed with no row active: the torque box or the rate limit.

It prints each signature's share of the summed correction, in three windows of the episode
(the first 2 s, 2 s to two thirds of the horizon, the rest), and the correction against the
PID's torque in each window. The defaults are tuning seeds; a figure for a report uses other
seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

KINDS = (("slip/", "slip"), ("q_max/", "q_max"), ("q_min/", "q_min"), ("a_min/", "location"),
         ("a_max/", "location"), ("b_min/", "location"), ("b_max/", "location"),
         ("f_max/", "f_max"), ("workspace/", "workspace"))


def signature(active: list[str]) -> str:
    """The kinds of row among the active names, sorted and joined: "q_max+slip"; "bounds" for
    none."""
    kinds = {k for name in active for prefix, k in KINDS if name.startswith(prefix)}
    return "+".join(sorted(kinds)) or "bounds"


def episode(job: tuple[str, int, float, str | None]) -> dict:
    """One robust-PID episode: (hand, seed, horizon, filter configuration or None) → its
    outcome and, filtered, the correction per step with each step's signature."""
    hand, seed, horizon, config = job
    filtered = config is not None
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401
    from blindgrasp_gym.agents import make_agent
    from blindgrasp_gym.experiments.robustness import _filter_kwargs
    from blindgrasp_gym.registration import VERSIONS
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    base = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                    horizon_s=horizon)
    env = GraspSafetyFilter(base, **(_filter_kwargs(config, hand) or {})) if filtered else base
    policy = make_agent("robust-pid", base)
    obs, info = env.reset(seed=seed)
    policy.reset()
    t, corr, nom, sig = [], [], [], []
    failure = None
    while True:
        u, _ = policy.predict(obs)
        obs, _, term, trunc, info = env.step(u)
        if filtered:
            rep = info["safety_filter"]
            c = float(rep["correction"])
            t.append(float(info["time"]))
            corr.append(c)
            nom.append(float(np.linalg.norm(u)))
            sig.append(signature(rep.get("active", [])) if c > 1e-12 else "")
        if term or trunc:
            failure = info.get("failure")
            break
    env.close()
    return {"hand": hand, "seed": seed, "filtered": filtered, "held": failure is None,
            "failure": failure, "t": t, "correction": corr, "nominal": nom, "signature": sig}


def summarise(records: list[dict], horizon: float) -> dict:
    """Signature shares of the summed correction per window, and the correction ratio."""
    windows = [(0.0, 2.0), (2.0, 2.0 * horizon / 3.0), (2.0 * horizon / 3.0, horizon + 1.0)]
    out: dict = {"windows": [], "seeds": [r["seed"] for r in records]}
    for lo, hi in windows:
        by: dict[str, float] = {}
        total = nominal = 0.0
        steps = active_steps = 0
        for r in records:
            for tk, c, n, s in zip(r["t"], r["correction"], r["nominal"], r["signature"]):
                if not lo < tk <= hi:
                    continue
                steps += 1
                total += c
                nominal += n
                if s:
                    active_steps += 1
                    by[s] = by.get(s, 0.0) + c
        shares = sorted(((k, v / total) for k, v in by.items()), key=lambda kv: -kv[1]) \
            if total > 0 else []
        out["windows"].append({"from_s": lo, "to_s": min(hi, horizon), "steps": steps,
                               "correcting_steps": active_steps,
                               "correction_ratio": total / nominal if nominal else float("nan"),
                               "shares": shares})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hand", default="Allegro10x")
    ap.add_argument("--seed", type=int, default=100, help="first seed (tuning seeds by default)")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--horizon", type=float, default=15.0)
    ap.add_argument("--filter", default="robust", help="the filter configuration")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    from blindgrasp_gym.parallel import map_in_order

    seeds = list(range(a.seed, a.seed + a.episodes))
    alone = map_in_order(episode, [(a.hand, s, a.horizon, None) for s in seeds], a.workers,
                         desc="alone")
    held = [r["seed"] for r in alone if r["held"]]
    filtered = map_in_order(episode, [(a.hand, s, a.horizon, a.filter) for s in held], a.workers,
                            desc="filtered")
    kept = [r for r in filtered if r["held"]]
    summary = summarise(kept, a.horizon)
    print(f"{a.hand}, robust PID with the filter {a.filter}, seeds {a.seed}–{seeds[-1]}: held "
          f"alone {held}, of them held filtered {len(kept)}")
    print("| window (s) | correcting steps | correction / PID torque | share of the correction "
          "by the rows active on its step |")
    print("|---|---|---|---|")
    for w in summary["windows"]:
        shares = ", ".join(f"{k} {100 * v:.1f} %" for k, v in w["shares"][:5]) or "–"
        print(f"| {w['from_s']:g}–{w['to_s']:g} | {w['correcting_steps']} of {w['steps']} | "
              f"{100 * w['correction_ratio']:.2f} % | {shares} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"args": vars(a), "held_alone": held, "summary": summary}, fh, indent=1)


if __name__ == "__main__":
    main()
