"""How the episodes scale over this machine's cores: the ceiling, ``evaluate`` on the process pool
and on Ray, and gymnasium's async vector env, measured in one run.

    python benchmarks/bench_scaling.py [--json PATH] [--episodes 32] [--horizon-s 10]

1. **Ceiling**: ``benchmarks/bench_env.py`` (the compiled step, every hand) alone, then two copies
   side by side; the ratio is 2 x (wall time of one) / (wall time of the two): 2.0 on two free
   cores, less where the cores share caches, memory bandwidth or a hypervisor's time.
2. **evaluate**: ``blindgrasp evaluate`` (robust PID, Hand Model 1, ``--episodes`` seeded
   episodes of ``--horizon-s``) serially, with ``--workers 2`` (the spawn pool) and with
   ``--ray`` on a local Ray instance of 1 and of 2 CPUs: episodes/s over the command's wall
   time, pool start-up and the workers' imports included; the Ray instance's own start is timed
   apart (a cluster is started once for many commands). Every parallel run's per-episode
   results are checked against the serial run's (timings aside).
3. **Vector env**: ``gymnasium.make_vec(..., num_envs=2, vectorization_mode="async")`` against one
   env, both stepping the hold torque for ``--vec-steps`` steps (env steps/s; episodes reset as
   they end), and the round trip of a message to another process (what such a vector env pays
   at every step).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import save_json  # benchmarks/_common.py (this folder is on sys.path)

from blindgrasp_gym.evaluation import without_timings

HERE = Path(__file__).resolve().parent
ENV_ID = "BlindGrasp/HandModel1-SetPoint-v0"


# ---------------------------------------------------------------------------- 1. the ceiling
def _bench_env(copies: int, steps: int, tmp: Path) -> tuple[float, list[list[dict]]]:
    """``copies`` bench_env.py processes started together: the wall time until the last one
    ends, and each one's results."""
    paths = [tmp / f"bench_env_{copies}_{k}.json" for k in range(copies)]
    cmd = [sys.executable, str(HERE / "bench_env.py"), "--steps", str(steps),
           "--backends", "compiled"]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd + ["--json", str(p)], stdout=subprocess.DEVNULL)
             for p in paths]
    for proc in procs:
        if proc.wait() != 0:
            raise SystemExit("benchmarks/bench_env.py failed")
    wall = time.perf_counter() - t0
    return wall, [json.loads(p.read_text())["results"] for p in paths]


def ceiling(steps: int, tmp: Path, repeat: int) -> dict:
    """The same bench_env.py work done once, then twice side by side (each the least disturbed
    of ``repeat`` tries): ratio = 2 x (time of one) / (time of the two), the throughput two
    processes get over one's."""
    ones = [_bench_env(1, steps, tmp) for _ in range(repeat)]
    twos = [_bench_env(2, steps, tmp) for _ in range(repeat)]
    t_one, (alone,) = min(ones, key=lambda r: r[0])
    t_two, pair = min(twos, key=lambda r: r[0])
    hands = {row["hand"]: {"alone_steps_per_s": row["env_steps_per_s"],
                           "side_by_side_steps_per_s": [run[i]["env_steps_per_s"]
                                                        for run in pair]}
             for i, row in enumerate(alone)}
    return {"steps": steps, "one_wall_s": t_one, "two_wall_s": t_two,
            "ratio": 2 * t_one / t_two, "repeats_one_wall_s": [r[0] for r in ones],
            "repeats_two_wall_s": [r[0] for r in twos], "hands": hands}


def wake_latency(n: int = 500) -> dict:
    """Round trip of a message to another process that works ``w`` µs before it answers, less
    ``w``: what a step-by-step exchange (an async vector env) pays per step on this machine."""
    import multiprocessing as mp

    a, b = mp.get_context("spawn").Pipe()
    proc = mp.get_context("spawn").Process(target=_echo, args=(b,), daemon=True)
    proc.start()
    out = {}
    for work_us in (0, 100, 1000):
        a.send(work_us)
        a.recv()
        t0 = time.perf_counter()
        for _ in range(n):
            a.send(work_us)
            a.recv()
        out[f"{work_us}us_work"] = (time.perf_counter() - t0) / n * 1e6 - work_us
    a.send(None)
    proc.join()
    return {"overhead_us": out}


def _echo(conn) -> None:
    while (work_us := conn.recv()) is not None:
        t = time.perf_counter()
        while (time.perf_counter() - t) * 1e6 < work_us:     # busy: the work of a step
            pass
        conn.send(work_us)


# ---------------------------------------------------------------------------- 2. evaluate
def _evaluate(flags: list[str], episodes: int, horizon_s: float, tmp: Path,
              name: str) -> tuple[float, dict]:
    from blindgrasp_gym.cli import main

    path = tmp / f"{name}.json"
    argv = ["evaluate", "--env", ENV_ID, "--episodes", str(episodes),
            "--env-kwargs", json.dumps({"horizon_s": horizon_s}), "--no-progress",
            "--json", str(path), *flags]
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"blindgrasp {' '.join(argv)} exited {rc}")
    return wall, without_timings(json.loads(path.read_text()))


def evaluate_scaling(episodes: int, horizon_s: float, tmp: Path, ray: bool,
                     repeat: int) -> dict:
    """Wall time of each configuration, the least disturbed of ``repeat`` tries (interleaved,
    so that a busy spell of the machine spreads over all of them)."""
    configs: list[tuple[str, list[str], int | None]] = [("serial", [], None),
                                                        ("pool, 2 workers", ["--workers", "2"],
                                                         None)]
    if ray:
        configs += [("ray, 1 worker", ["--ray"], 1), ("ray, 2 workers", ["--ray"], 2)]
    walls: dict[str, list[float]] = {name: [] for name, _, _ in configs}
    starts: dict[str, list[float]] = {name: [] for name, _, _ in configs}
    same: dict[str, bool] = {name: True for name, _, _ in configs}
    serial = None
    for _ in range(repeat):
        for name, flags, cpus in configs:
            if cpus is None:
                wall, got = _evaluate(flags, episodes, horizon_s, tmp, "run")
            else:
                from blindgrasp_gym.distributed import ray_session

                t0 = time.perf_counter()
                with ray_session("local", num_cpus=cpus):
                    starts[name].append(time.perf_counter() - t0)
                    wall, got = _evaluate(flags, episodes, horizon_s, tmp, "run")
            serial = got if serial is None else serial
            same[name] &= got == serial
            walls[name].append(wall)
    rows: dict[str, dict] = {}
    for name, _, _ in configs:
        rows[name] = {"wall_s": min(walls[name]), "repeats_wall_s": walls[name],
                      "same_as_serial": same[name]}
        if starts[name]:
            rows[name]["ray_start_s"] = min(starts[name])
        rows[name]["episodes_per_s"] = episodes / rows[name]["wall_s"]
        rows[name]["speed-up"] = min(walls["serial"]) / rows[name]["wall_s"]
    return {"env": ENV_ID, "agent": "robust-pid", "episodes": episodes, "horizon_s": horizon_s,
            "runs": rows}


# ---------------------------------------------------------------------------- 3. make_vec
def vector_env(steps: int, repeat: int) -> dict:
    """Env steps/s of one env and of the async pair, each the best of ``repeat`` tries."""
    runs = [_vector_env(steps) for _ in range(repeat)]
    single = max(r[0] for r in runs)
    both = max(r[1] for r in runs)
    return {"env": ENV_ID, "steps": steps, "single_env_steps_per_s": single,
            "async_2_env_steps_per_s": both, "ratio": both / single,
            "repeats_single": [r[0] for r in runs], "repeats_async_2": [r[1] for r in runs]}


def _vector_env(steps: int) -> tuple[float, float]:
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401  (registers the ids)

    env = gym.make(ENV_ID)
    _, info = env.reset(seed=0)
    u = np.asarray(info["hold_torque"], dtype=np.float32)
    env.step(u)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(u)
        if term or trunc:
            env.reset()
    single = steps / (time.perf_counter() - t0)
    env.close()
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async")
    _, infos = vec.reset(seed=0)
    us = np.asarray(infos["hold_torque"], dtype=np.float32)
    vec.step(us)
    t0 = time.perf_counter()
    for _ in range(steps):
        vec.step(us)                          # next-step autoreset: episodes restart by themselves
    both = 2 * steps / (time.perf_counter() - t0)
    vec.close()
    return single, both


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--episodes", type=int, default=32, help="evaluate's episodes per run")
    p.add_argument("--horizon-s", type=float, default=10.0, help="simulated seconds an episode")
    p.add_argument("--env-steps", type=int, default=4000, help="bench_env.py --steps")
    p.add_argument("--vec-steps", type=int, default=4000, help="steps of the vector-env part")
    p.add_argument("--repeat", type=int, default=3,
                   help="tries of each measurement; the least disturbed one counts (on a shared "
                        "machine whole runs are sometimes much slower)")
    p.add_argument("--no-ray", dest="ray", action="store_false",
                   help="leave Ray out (it is the optional [distributed] extra)")
    args = p.parse_args()
    if args.ray:
        from blindgrasp_gym.distributed import missing_ray

        why = missing_ray()
        if why:
            raise SystemExit(f"{why} (or pass --no-ray)")
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        top = ceiling(args.env_steps, tmp, args.repeat)
        ev = evaluate_scaling(args.episodes, args.horizon_s, tmp, args.ray, args.repeat)
    vec = vector_env(args.vec_steps, args.repeat)
    vec["pipe_round_trip"] = wake_latency()

    print(f"machine: {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}; load "
          f"average {load[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end; best of "
          f"{args.repeat}")
    print(f"ceiling: bench_env.py twice side by side does {top['ratio']:.2f}x the work of "
          f"once per second ({top['two_wall_s']:.1f} s for two, {top['one_wall_s']:.1f} s for one)")
    print(f"evaluate, {ev['episodes']} episodes of {ev['horizon_s']:g} s ({ENV_ID}, robust-pid):")
    print(f"  {'run':<18} {'wall [s]':>9} {'episodes/s':>11} {'speed-up':>9} {'same':>5}")
    for name, r in ev["runs"].items():
        start = f"  (Ray instance start {r['ray_start_s']:.1f} s apart)" if "ray_start_s" in r \
            else ""
        print(f"  {name:<18} {r['wall_s']:>9.1f} {r['episodes_per_s']:>11.2f} "
              f"{r['speed-up']:>8.2f}x {str(r['same_as_serial']):>5}{start}")
    print(f"make_vec async, 2 envs / one env: {vec['ratio']:.2f}x  "
          f"({vec['async_2_env_steps_per_s']:.0f} vs {vec['single_env_steps_per_s']:.0f} "
          "env steps/s)")
    lat = vec["pipe_round_trip"]["overhead_us"]
    print("  pipe round trip to a process, less its work: "
          + ", ".join(f"{v:.0f} us with {k.replace('us_work', '')} us of work"
                      for k, v in lat.items()))
    if not all(r["same_as_serial"] for r in ev["runs"].values()):
        raise SystemExit("a parallel run's episodes differ from the serial run's")
    if args.json:
        import gymnasium
        import mujoco

        meta = {"python": platform.python_version(), "mujoco": mujoco.__version__,
                "gymnasium": gymnasium.__version__, "cpus": os.cpu_count(),
                "machine": platform.machine(), "processor": platform.processor(),
                "load_average_start": load[0], "load_average_end": os.getloadavg()[0],
                "repeat": args.repeat, "argv": sys.argv[1:]}
        if args.ray:
            import ray

            meta["ray"] = ray.__version__
        save_json(args.json, {"meta": meta, "ceiling": top, "evaluate": ev, "vector_env": vec})


if __name__ == "__main__":
    main()
