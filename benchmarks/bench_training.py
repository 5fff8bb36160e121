"""Environment steps per second during training, 1 and 2 envs, with and without the filter.

    python benchmarks/bench_training.py [--steps 1000] [--algo ppo] [--residual-scale 0.02]
                                        [--repeat 3] [--json PATH]

Residual PPO on the robust PID, 2 s episodes. The residual range is small by default so that
the grasp holds with and without the filter: both runs then step through the same number of
resets (printed), and the throughput difference is the filter's per-step cost rather than the
~25 ms grasp settling of each reset after a dropped object. ``--residual-scale 0.2`` gives the
exploratory setting where, without the filter, episodes end within a few steps. Each
configuration runs ``--repeat`` times, interleaved with the others (so that a slow spell of the
shared machine hits all of them), and the fastest run is reported; every run's step time is in
the JSON.
"""

from __future__ import annotations

import argparse
import tempfile

from blindgrasp_gym.training import TrainConfig, train
from _common import least_disturbed, save_json  # benchmarks/_common.py (on sys.path)


def run(n_envs: int, filtered: bool, steps: int, algo: str, scale: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = TrainConfig(env_kwargs={"horizon_s": 2.0}, algo=algo, total_timesteps=steps,
                          n_envs=n_envs, safety_filter=filtered, residual="robust-pid",
                          residual_scale=scale, tensorboard=False,
                          eval_every=10 ** 9, eval_episodes=1, out=d, device="cpu",
                          algo_kwargs={"n_steps": 128, "batch_size": 64} if algo == "ppo" else {})
        final = train(cfg, progress=False)
    # steps per second of model.learn alone (collection + updates), without the evaluations
    return {"n_envs": n_envs, "filter": filtered, "steps_per_s": final["train_steps_per_s"],
            "step_time_s": 1.0 / final["train_steps_per_s"],
            "episodes": final["train_episodes"], "violation_steps": final["train_cost"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--algo", default="ppo")
    ap.add_argument("--residual-scale", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    configs = [(n, f) for n in (1, 2) for f in (False, True)]
    runs = {c: [] for c in configs}
    for _ in range(max(1, args.repeat)):
        for c in configs:
            runs[c].append(run(*c, args.steps, args.algo, args.residual_scale))
    rows = [least_disturbed(iter(runs[c]).__next__, len(runs[c]), "step_time_s")
            for c in configs]
    print(f"{'n_envs':>6} {'filter':>6} {'steps/s':>8} {'episodes':>8} {'violations':>10}")
    for r in rows:
        print(f"{r['n_envs']:>6} {str(r['filter']):>6} {r['steps_per_s']:>8.0f} "
              f"{r['episodes']:>8} {r['violation_steps']:>10.0f}")
    for n in (1, 2):
        a = next(r for r in rows if r["n_envs"] == n and not r["filter"])["steps_per_s"]
        b = next(r for r in rows if r["n_envs"] == n and r["filter"])["steps_per_s"]
        print(f"{n} env(s): the filter costs {100 * (1 - b / a):.0f} % of throughput")
    save_json(args.json, rows)


if __name__ == "__main__":
    main()
