"""Environment steps per second during training, 1 and 2 envs, with and without the filter.

    python benchmarks/bench_training.py [--steps 1000] [--algo ppo] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

from blindgrasp_gym.training import TrainConfig, train


def run(n_envs: int, filtered: bool, steps: int, algo: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = TrainConfig(env_kwargs={"horizon_s": 2.0}, algo=algo, total_timesteps=steps,
                          n_envs=n_envs, safety_filter=filtered, residual="robust-pid",
                          eval_every=10 ** 9, eval_episodes=1, out=d, device="cpu",
                          algo_kwargs={"n_steps": 128, "batch_size": 64} if algo == "ppo" else {})
        t0 = time.perf_counter()
        train(cfg, progress=False)
        dt = time.perf_counter() - t0
    return {"n_envs": n_envs, "filter": filtered, "steps_per_s": steps / dt}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--algo", default="ppo")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = [run(n, f, args.steps, args.algo) for n in (1, 2) for f in (False, True)]
    print(f"{'n_envs':>6} {'filter':>6} {'steps/s':>8}")
    for r in rows:
        print(f"{r['n_envs']:>6} {str(r['filter']):>6} {r['steps_per_s']:>8.0f}")
    for n in (1, 2):
        a = next(r for r in rows if r["n_envs"] == n and not r["filter"])["steps_per_s"]
        b = next(r for r in rows if r["n_envs"] == n and r["filter"])["steps_per_s"]
        print(f"{n} env(s): the filter costs {100 * (1 - b / a):.0f} % of throughput")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
