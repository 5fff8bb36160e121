"""Environment steps per second during training, 1 and 2 envs, with and without the filter.

    python benchmarks/bench_training.py [--steps 1000] [--algo ppo] [--residual-scale 0.02]
                                        [--repeat 3] [--engine sb3[,rllib]] [--json PATH]

Residual PPO on the robust PID, 2 s episodes. The residual range is small by default so that
the grasp holds with and without the filter: both runs then step through the same number of
resets (printed), and the throughput difference is the filter's per-step cost rather than the
~25 ms grasp settling of each reset after a dropped object. ``--residual-scale 0.2`` gives the
exploratory setting where, without the filter, episodes end within a few steps. Each
configuration runs ``--repeat`` times, interleaved with the others (so that a slow spell of the
shared machine hits all of them), and the fastest run is reported; every run's step time is in
the JSON. The filter's cost is also given per round (the filtered run against the unfiltered
one of the same round, which shared the machine's state): the median over the rounds and
their spread (``filter_cost`` in the JSON). On a machine whose cores other jobs keep busy, run
it with ``OMP_NUM_THREADS=1``: torch's default threads then spin against those jobs and every
configuration runs ~20x slower (33-45 steps/s), which hides the filter's cost. ``--engine sb3,rllib`` runs RLlib's PPO (``train --engine rllib``: 1 or 2 env
runners) beside SB3's (``DummyVecEnv`` / ``SubprocVecEnv``) on the same settings and prints the
ratio; it needs the ``[rllib]`` extra, in its own environment (gymnasium 1.2.2).
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from blindgrasp_gym.training import TrainConfig, train
from _common import least_disturbed, save_json  # benchmarks/_common.py (on sys.path)


def run(n_envs: int, filtered: bool, steps: int, algo: str, scale: float,
        engine: str = "sb3") -> dict:
    with tempfile.TemporaryDirectory() as d:
        cfg = TrainConfig(env_kwargs={"horizon_s": 2.0}, algo=algo, total_timesteps=steps,
                          n_envs=n_envs, safety_filter=filtered, residual="robust-pid",
                          residual_scale=scale, tensorboard=False,
                          eval_every=10 ** 9, eval_episodes=1, out=d, device="cpu",
                          algo_kwargs=_algo_kwargs(algo, engine))
        if engine == "rllib":
            from blindgrasp_gym.training_rllib import train_rllib

            final = train_rllib(cfg, progress=False)
        else:
            final = train(cfg, progress=False)
    # steps per second of learning alone (collection + updates), without the evaluations
    return {"engine": engine, "n_envs": n_envs, "filter": filtered,
            "steps_per_s": final["train_steps_per_s"],
            "step_time_s": 1.0 / final["train_steps_per_s"],
            "episodes": final["train_episodes"], "violation_steps": final["train_cost"]}


def _algo_kwargs(algo: str, engine: str) -> dict:
    """PPO's rollout of 128 steps in minibatches of 64, in each engine's names."""
    if algo != "ppo":
        return {}
    if engine == "rllib":
        return {"train_batch_size_per_learner": 128, "minibatch_size": 64}
    return {"n_steps": 128, "batch_size": 64}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--algo", default="ppo")
    ap.add_argument("--residual-scale", type=float, default=0.02)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--engine", default="sb3", help="sb3, rllib or sb3,rllib")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    engines = [e.strip() for e in args.engine.split(",") if e.strip()]
    if not engines or any(e not in ("sb3", "rllib") for e in engines):
        ap.error(f"--engine {args.engine!r}: give sb3, rllib or sb3,rllib")
    if "rllib" in engines:
        from blindgrasp_gym.training_rllib import require_rllib_extra

        require_rllib_extra()
    configs = [(n, f, e) for e in engines for n in (1, 2) for f in (False, True)]
    runs: dict = {c: [] for c in configs}
    for _ in range(max(1, args.repeat)):
        for n, f, e in configs:
            runs[(n, f, e)].append(run(n, f, args.steps, args.algo, args.residual_scale, e))
    rows = [least_disturbed(iter(runs[c]).__next__, len(runs[c]), "step_time_s")
            for c in configs]
    print(f"{'engine':>6} {'n_envs':>6} {'filter':>6} {'steps/s':>8} {'episodes':>8} "
          f"{'violations':>10}")
    for r in rows:
        print(f"{r['engine']:>6} {r['n_envs']:>6} {str(r['filter']):>6} "
              f"{r['steps_per_s']:>8.0f} {r['episodes']:>8} {r['violation_steps']:>10.0f}")

    def rate(e: str, n: int, f: bool) -> float:
        return next(r for r in rows if (r["engine"], r["n_envs"], r["filter"]) == (e, n, f))[
            "steps_per_s"]

    costs = []
    for e in engines:
        for n in (1, 2):
            a, b = rate(e, n, False), rate(e, n, True)
            per_round = sorted(100 * (1 - f["steps_per_s"] / u["steps_per_s"])
                               for u, f in zip(runs[(n, False, e)], runs[(n, True, e)]))
            med = float(np.median(per_round))
            costs.append({"engine": e, "n_envs": n, "fastest_runs": 100 * (1 - b / a),
                          "per_round": per_round, "median": med})
            print(f"{e}, {n} env(s): the filter costs {100 * (1 - b / a):.0f} % of throughput "
                  f"(fastest runs); per round: median {med:.0f} %, spread "
                  f"{per_round[0]:.0f}–{per_round[-1]:.0f} % over {len(per_round)} rounds")
    if len(engines) == 2:
        for n in (1, 2):
            for f in (False, True):
                print(f"{n} env(s), filter {f}: RLlib / SB3 = "
                      f"{rate('rllib', n, f) / rate('sb3', n, f):.2f}")
    save_json(args.json, {"runs": rows, "filter_cost": costs})


if __name__ == "__main__":
    main()
