"""Does the safety filter keep the grasp under any policy? Grasp failures and violation steps.

    python benchmarks/bench_filter_robustness.py [--episodes 20] [--horizon 15] [--seed 1000]
        [--workers 2] [--filters none,thesis,robust] [--ablation] [--json PATH] [--out DIR]

For HandModel1, Allegro10x and Allegro with ``randomize=True`` (objects, masses, friction,
centre-of-mass offsets and grasp placements drawn from each episode's seed): the hostile
policies ``zero``, ``random`` (±u_max), ``random-0.3`` (±0.3 u_max), ``push-away`` and an
untrained SAC actor (``sac-init``), each without the filter and with each named filter
configuration; then the baselines — ``gfo`` (the thesis's fallback) and ``robust-pid`` holding
Δr = 0 on the same objects, each configuration's fallback alone (a policy that returns NaN
every step, so every step falls back), and ``robust-pid`` on the set point with and without the filter (its final
errors and its mean correction against its mean torque). ``--ablation`` adds the robust
configuration with each ingredient off, one at a time, on the hostile policies.

The settings were tuned on seeds 100–105 (2 s episodes); the default ``--seed 1000`` reports
on held-out seeds. Results: the printed tables, ``--json`` (every episode and the summary),
``DIR/robustness.csv`` and ``DIR/survival.png`` (grasps kept over time).
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from blindgrasp_gym.experiments.robustness import (ABLATIONS, format_table, plot_survival,  # noqa: E402
                                                   run_grid, summarise)
from _common import save_json  # noqa: E402  (benchmarks/_common.py)

HOSTILE = ("zero", "random", "random-0.3", "push-away", "sac-init")
BASELINES = ("gfo-hold", "robust-pid-hold")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hands", default="HandModel1,Allegro10x,Allegro")
    p.add_argument("--policies", default=",".join(HOSTILE))
    p.add_argument("--filters", default="none,thesis,robust")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--horizon", type=float, default=15.0)
    p.add_argument("--seed", type=int, default=1000, help="first episode seed (held out)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ablation", action="store_true", help="each robust ingredient off")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--json", default=None)
    p.add_argument("--out", default="runs/robustness")
    a = p.parse_args(argv)
    hands = a.hands.split(",")
    filters = a.filters.split(",")
    policies = [x for x in a.policies.split(",") if x]
    t0 = time.perf_counter()
    records = run_grid(hands, policies, filters, a.episodes, a.horizon, a.seed, a.workers)
    # the product default and any variant of it named in --filters (their fallback alone and
    # robust-pid's tracking are measured for each)
    robustish = [f for f in filters if f not in ("none", "thesis")] or ["robust"]
    if not a.no_baselines:
        records += run_grid(hands, BASELINES, ["none"], a.episodes, a.horizon, a.seed, a.workers)
        records += run_grid(hands, ["nan"], ["thesis", *robustish], a.episodes, a.horizon,
                            a.seed, a.workers)
        records += run_grid(hands, ["robust-pid"], ["none", *robustish], a.episodes, a.horizon,
                            a.seed, a.workers)
    if a.ablation:
        records += run_grid(hands, policies, list(ABLATIONS), a.episodes, a.horizon, a.seed,
                            a.workers)
    rows = summarise(records)
    print(format_table(rows))
    tracking = [t for f in robustish for t in _tracking_effect(records, f)]
    for t in tracking:
        print(f"{t['hand']:11s} robust-pid with {t['filter']}, on the {t['held']} episodes it holds "
              f"unfiltered: final |e_p| {t['e_p_none']:.2e} -> {t['e_p_filter']:.2e} m "
              f"({t['e_p_change']:+.1%}), |e_g| {t['e_g_none']:.2e} -> {t['e_g_filter']:.2e} rad "
              f"({t['e_g_change']:+.1%}); mean correction {t['correction_ratio']:.2%} of mean "
              f"torque; per episode: median |e_p| change {t['median_e_p_change']:+.1%}, "
              f"{t['episodes_within_10pct']} within 10 %, median correction "
              f"{t['median_correction_ratio']:.2%}")
    wall = time.perf_counter() - t0
    print(f"{len(records)} episodes in {wall:.0f} s")
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "robustness.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    plot_survival([r for r in records if r["policy"] in HOSTILE], os.path.join(a.out,
                                                                                "survival.png"),
                  filters=filters)
    print(f"saved {a.out}/robustness.csv, {a.out}/survival.png")
    save_json(a.json, {"args": vars(a), "summary": rows, "tracking": tracking,
                       "episodes": records, "wall_s": wall})
    return 0


def _tracking_effect(records, flt="robust"):
    """robust-pid's final errors with vs without the filter ``flt`` on the seeds it holds
    unfiltered."""
    out = []
    for hand in dict.fromkeys(r["hand"] for r in records):
        base = {r["seed"]: r for r in records if r["hand"] == hand and r["policy"] == "robust-pid"
                and r["filter"] == "none"}
        filt = {r["seed"]: r for r in records if r["hand"] == hand and r["policy"] == "robust-pid"
                and r["filter"] == flt}
        seeds = [s for s, r in base.items() if r["success"] and s in filt]
        if not seeds:
            continue
        import numpy as np

        ep0 = float(np.mean([base[s]["final_pos_error"] for s in seeds]))
        ep1 = float(np.mean([filt[s]["final_pos_error"] for s in seeds]))
        eg0 = float(np.mean([base[s]["final_ori_error"] for s in seeds]))
        eg1 = float(np.mean([filt[s]["final_ori_error"] for s in seeds]))
        corr = float(np.mean([filt[s]["mean_correction"] for s in seeds]))
        nom = float(np.mean([filt[s]["mean_nominal_torque"] for s in seeds]))
        # per episode: relative change of the final position error, correction / torque
        rel = [filt[s]["final_pos_error"] / base[s]["final_pos_error"] - 1 for s in seeds
               if base[s]["final_pos_error"] > 0]
        ratio = [filt[s]["mean_correction"] / filt[s]["mean_nominal_torque"] for s in seeds
                 if filt[s]["mean_nominal_torque"] > 0]
        out.append({"hand": hand, "filter": flt, "held": len(seeds), "e_p_none": ep0, "e_p_filter": ep1,
                    "e_p_change": ep1 / ep0 - 1 if ep0 > 0 else 0.0, "e_g_none": eg0,
                    "e_g_filter": eg1, "e_g_change": eg1 / eg0 - 1 if eg0 > 0 else 0.0,
                    "correction_ratio": corr / nom if nom > 0 else 0.0,
                    "median_e_p_change": float(np.median(rel)) if rel else 0.0,
                    "median_correction_ratio": float(np.median(ratio)) if ratio else 0.0,
                    "episodes_within_10pct": int(sum(abs(x) < 0.1 for x in rel)),
                    "filter_still_holds": sum(filt[s]["success"] for s in seeds)})
    return out


if __name__ == "__main__":
    raise SystemExit(main())
