"""Compute time of one control step for each baseline policy on each hand.

    python benchmarks/bench_agents.py [--steps 200] [--repeat 3] [--json PATH]

Times ``policy.predict(obs)`` only (not the environment), median and 99th percentile, on
observations from a rollout of the policy itself (reset on failure). Each (hand, agent) is run
``--repeat`` times and the run with the lowest median is reported (as ``timeit`` reports the
minimum): on a shared virtual machine whole runs are sometimes 1.5× slower than others, and the
least-disturbed run is the policy's own cost. All repeats are in the JSON.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from blindgrasp_gym.agents import agent_names, make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from _common import least_disturbed, save_json  # benchmarks/_common.py (this folder is on sys.path)

HANDS = ("HandModel1", "Allegro10x", "Allegro")


def bench(hand: str, agent: str, steps: int) -> dict:
    env = BlindGraspEnv(hand=hand)
    pol = make_agent(agent, env)
    obs, info = env.reset(seed=0)
    pol.reset()
    times = []
    for _ in range(steps):
        if getattr(pol, "privileged", False):
            pol.observe_info(info)
        t0 = time.perf_counter()
        u, _ = pol.predict(obs)
        times.append(time.perf_counter() - t0)
        obs, _, term, trunc, info = env.step(u)
        if term or trunc:
            obs, info = env.reset(seed=0)
            pol.reset()
    t = np.array(times) * 1e6
    return {"hand": hand, "agent": agent, "median_us": float(np.median(t)),
            "p99_us": float(np.percentile(t, 99))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    rows = []
    for h in HANDS:
        for a in agent_names():
            rows.append(least_disturbed(lambda h=h, a=a: bench(h, a, args.steps), args.repeat,
                                        "median_us"))
    print(f"{'agent':<22} " + " ".join(f"{h + ' med/p99 [us]':>26}" for h in HANDS))
    for a in agent_names():
        cells = []
        for h in HANDS:
            r = next(x for x in rows if x["hand"] == h and x["agent"] == a)
            cells.append(f"{r['median_us']:>12.0f} / {r['p99_us']:<11.0f}")
        print(f"{a:<22} " + " ".join(f"{c:>26}" for c in cells))
    save_json(args.json, rows)


if __name__ == "__main__":
    main()
