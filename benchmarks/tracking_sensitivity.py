"""How much does a small torque change move the robust PID's final error? The yardstick for
the nominal-tracking target of docs/safety_filter.md §3 and §5.

    python benchmarks/tracking_sensitivity.py [--hands Allegro10x] [--seed 1000] [--episodes 20]
                                              [--fractions 0.0001,0.001,0.005] [--workers 2]
                                              [--json PATH]

The target asks that, where the robust PID holds a randomised object without the filter, the
default filter change its final (15 s) position errors by less than 10 % while correcting at
most 5 % of its torque. This runs, on the same seeded objects (``randomize=True``, the
SetPoint task), the robust PID

* alone (the reference),
* with the default filter (``config="robust"``), and
* alone with a white perturbation added to each step's torque, ``u + f ‖u‖ d`` with ``d`` a
  unit vector drawn anew each step from a generator seeded with the episode's seed, for each
  fraction ``f`` of ``--fractions`` — no filter, a torque change of known size and no
  direction of its own.

Over the episodes the PID holds alone, it prints how many of them are still held, the change
of the mean final error over the episodes held both ways (mean(with) / mean(alone) − 1), the
median episode's change, and the filter's mean correction
‖u − u_nom‖ / ‖u_nom‖. Where a perturbation smaller than the filter's correction moves the
final error by more than 10 %, that error is set by where the contacts' stiction stops the
object on the PID's slow integrator tail, and the relative target cannot tell a filter that
tracks from one that does not.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


class _Perturbed:
    """The robust PID with ``u + f ‖u‖ d`` sent, ``d`` a fresh unit vector each step."""

    def __init__(self, policy, fraction: float, seed: int) -> None:
        self.policy, self.fraction = policy, fraction
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.policy.reset()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        u, s = self.policy.predict(obs)
        d = self.rng.standard_normal(u.shape)
        d /= np.linalg.norm(d)
        return u + self.fraction * float(np.linalg.norm(u)) * d, s


def episode(job: tuple[str, int, str, float, float]) -> dict:
    """One episode: (hand, seed, kind "alone" | "filter" | "perturbed", fraction, horizon)."""
    hand, seed, kind, fraction, horizon = job
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401
    from blindgrasp_gym.agents import make_agent
    from blindgrasp_gym.evaluation import run_episode
    from blindgrasp_gym.registration import VERSIONS
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                   horizon_s=horizon)
    policy = make_agent("robust-pid", env)
    run_env = GraspSafetyFilter(env, config="robust") if kind == "filter" else env
    if kind == "perturbed":
        policy = _Perturbed(policy, fraction, seed)
    r = run_episode(run_env, policy, seed=seed, keep_trace=False)
    env.close()
    corr = r.mean_correction / r.mean_nominal_torque if kind == "filter" else None
    return {"hand": hand, "seed": seed, "kind": kind, "fraction": fraction,
            "success": r.success, "final_pos_error": r.final_pos_error, "correction": corr}


def summarise(records: list[dict], hands: list[str], fractions: list[float]) -> list[dict]:
    rows = []
    for hand in hands:
        mine = [r for r in records if r["hand"] == hand]
        alone = {r["seed"]: r for r in mine if r["kind"] == "alone" and r["success"]}
        if not alone:
            continue
        seeds = sorted(alone)
        ref = np.array([alone[s]["final_pos_error"] for s in seeds])
        cases = [("filter", 0.0)] + [("perturbed", f) for f in fractions]
        for kind, frac in cases:
            got = {r["seed"]: r for r in mine if r["kind"] == kind and r["fraction"] == frac}
            held = [s for s in seeds if got[s]["success"]]
            err = np.array([got[s]["final_pos_error"] if got[s]["success"] else np.nan
                            for s in seeds])
            ratio = err / ref - 1
            corr = [got[s]["correction"] for s in seeds if got[s]["correction"] is not None]
            rows.append({"hand": hand, "case": "default filter" if kind == "filter"
                         else f"white {frac:g} of ‖u‖", "fraction": frac,
                         "episodes": len(seeds), "held": len(held),
                         # over the episodes held in both, the same seeds on each side
                         "mean_change": float(np.nanmean(err) / ref[~np.isnan(err)].mean() - 1)
                         if held else float("nan"),
                         "median_change": float(np.nanmedian(ratio)),
                         "within_10pct": int(np.sum(np.abs(ratio) < 0.1)),
                         "mean_correction": float(np.mean(corr)) if corr else None,
                         "seeds": seeds})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hands", default="Allegro10x")
    ap.add_argument("--seed", type=int, default=1000, help="first episode seed")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--horizon", type=float, default=15.0)
    ap.add_argument("--fractions", default="0.0001,0.001,0.005")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    from blindgrasp_gym.parallel import map_in_order

    hands = a.hands.split(",")
    fractions = [float(f) for f in a.fractions.split(",")]
    seeds = range(a.seed, a.seed + a.episodes)
    jobs = [(h, s, k, f, a.horizon) for h in hands for s in seeds
            for k, f in [("alone", 0.0), ("filter", 0.0)] + [("perturbed", f) for f in fractions]]
    records = map_in_order(episode, jobs, a.workers, desc="episodes")
    rows = summarise(records, hands, fractions)
    print(f"robust PID, seeds {a.seed}–{a.seed + a.episodes - 1}, {a.horizon:g} s, over the "
          f"episodes it holds alone: the final position error's change against it alone")
    print("| hand | torque change | held | mean error change | median episode's change | "
          "episodes within 10 % | filter's mean correction |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        c = "–" if r["mean_correction"] is None else f"{100 * r['mean_correction']:.2f} %"
        print(f"| {r['hand']} | {r['case']} | {r['held']}/{r['episodes']} | "
              f"{100 * r['mean_change']:+.1f} % | {100 * r['median_change']:+.1f} % | "
              f"{r['within_10pct']}/{r['episodes']} | {c} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"args": vars(a), "rows": rows, "records": records}, fh, indent=1)


if __name__ == "__main__":
    main()
