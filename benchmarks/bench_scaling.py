"""How the episodes scale over this machine's cores: the ceiling, ``evaluate`` on the process pool
and on Ray, and the vector envs of ``gymnasium.make_vec``, measured in one run.

    python benchmarks/bench_scaling.py [--json PATH] [--parts ceiling,evaluate,vector]
        [--episodes 32] [--horizon-s 10] [--repeat 3] [--vec-steps 4000] [--filter-steps N]
        [--filter-kwargs JSON] [--no-four]

1. **Ceiling**: ``benchmarks/bench_env.py`` (the compiled step, every hand) alone, then two copies
   side by side; the ratio is 2 x (wall time of one) / (wall time of the two): 2.0 on two free
   cores, less where the cores share caches, memory bandwidth or a hypervisor's time.
2. **evaluate**: ``blindgrasp evaluate`` (robust PID, Hand Model 1, ``--episodes`` seeded
   episodes of ``--horizon-s``) serially, with ``--workers 2`` (the spawn pool) and with
   ``--ray`` on a local Ray instance of 1 and of 2 CPUs: episodes/s over the command's wall
   time, pool start-up and the workers' imports included; the Ray instance's own start is timed
   apart (a cluster is started once for many commands). Every parallel run's per-episode
   results are checked against the serial run's (timings aside).
3. **Vector env**: ``gymnasium.make_vec(..., num_envs=2)`` in each mode -- ``sync`` and ``async``
   (Gymnasium's ``SyncVectorEnv`` / ``AsyncVectorEnv``) and the registered ``BlindGraspVectorEnv``
   on each backend, ``vector-process`` (worker processes) and ``vector-thread`` (worker
   threads) -- against one env, all stepping the hold torque (``--vec-steps`` env steps a run;
   episodes reset as they end); then the same with the safety filter on every sub-env
   (``GraspSafetyFilter``, ``--filter-steps``) against one filtered env, and 4 sub-envs of
   sync and both backends against one env (``--no-four`` leaves them out). All interleaved,
   each the best of ``--repeat`` tries, with the load average of each try and each try's ratio
   (the spread). The JSON's ``vector_entry_point`` row is the default backend's. Then timed runs
   of each plain 2-env mode (the least disturbed of ``--repeat``) for the breakdown of a step of
   the pair: wall time, CPU time of the calling thread and of each worker process or thread
   (Linux), the time inside each sub-env's ``env.step`` (a timing wrapper in whichever process
   or thread steps it), the caller's info batching and the bytes a worker pickles per step;
   and the round trip of a message to another process, and of a command to a worker thread
   (what a step-by-step exchange pays); and which long calls of a step release the GIL (a
   counting thread's speed during each). ``--parts vector`` runs this part alone.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import os
import pickle
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from _common import save_json  # benchmarks/_common.py (this folder is on sys.path)

import blindgrasp_gym  # noqa: F401  (registers the ids)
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
#: the vector envs of the breakdown; "vector_entry_point" in the results is the row of the
#: registered env's default backend (kept under that key for older readers)
VECTOR_MODES = ("sync", "async", "vector-process", "vector-thread")
FILTER_MODES = ("sync", "async", "vector-process", "vector-thread")
FOUR_MODES = ("sync", "vector-process", "vector-thread")


class StepTimer(gym.Wrapper):
    """Times ``env.step`` (wall and CPU time) in whichever process steps the env."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.timing = [0.0, 0.0, 0]

    def step(self, action):
        t, c = time.perf_counter(), time.thread_time()
        out = self.env.step(action)
        self.timing[0] += time.perf_counter() - t
        self.timing[1] += time.thread_time() - c
        self.timing[2] += 1
        return out

    def step_timing(self) -> list:
        return list(self.timing)


def _cpu_s(pid: int, tid: int | None = None) -> float | None:
    """User + system CPU seconds of process ``pid`` or of its thread ``tid`` (Linux's /proc;
    None elsewhere)."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: the safety filter's settings of the filtered rows (``--filter-kwargs``)
FILTER_KWARGS: dict = {}


def _wrappers(timed: bool, filtered: bool) -> list:
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    flt = functools.partial(GraspSafetyFilter, **FILTER_KWARGS) if FILTER_KWARGS \
        else GraspSafetyFilter
    return ([flt] if filtered else []) + ([StepTimer] if timed else [])


def _make_vec(mode: str, timed: bool, num_envs: int = 2, filtered: bool = False):
    wrappers = _wrappers(timed, filtered)
    if mode.startswith("vector"):
        return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            env_wrappers=wrappers, backend=mode.split("-")[1])
    return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode=mode, wrappers=wrappers)


def _single_env(steps: int, timed: bool = False, filtered: bool = False) -> dict:
    env = gym.make(ENV_ID)
    for wrap in _wrappers(timed, filtered):
        env = wrap(env)
    _, info = env.reset(seed=0)
    u = np.asarray(info["hold_torque"], dtype=np.float32)
    env.step(u)
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(u)
        if term or trunc:
            env.reset()
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    out = {"steps_per_s": steps / wall, "wall_us": wall / steps * 1e6,
           "main_cpu_us": cpu / steps * 1e6}
    if timed:
        w, c, n = env.get_wrapper_attr("step_timing")()
        out["env_step_us"] = [w / n * 1e6]
    env.close()
    return out


def _vector(mode: str, steps: int, timed: bool = False, num_envs: int = 2,
            filtered: bool = False) -> dict:
    """Env steps/s of ``num_envs`` sub-envs in ``mode`` (hold torque; episodes reset as they
    end; ``steps`` env steps in all). Timed: also the CPU time per vector step of the calling
    thread and of each worker (process or thread), the time inside each sub-env's ``env.step``
    and in the caller's info batching, and the bytes a worker pickles per step (Gymnasium's
    async worker sends ``(obs, reward, flags, info)`` with the observation in shared
    memory)."""
    vec = _make_vec(mode, timed, num_envs, filtered)
    _, infos = vec.reset(seed=0)
    us = np.asarray(infos["hold_torque"], dtype=np.float32)
    for _ in range(3):
        vec.step(us)                         # the vector entry point's info layout is set
    batching = [0.0]
    if timed:
        base = vec.unwrapped
        name = "_stack" if mode.startswith("vector") else "_add_info"
        inner = getattr(base, name)

        def timed_batching(*args, **kwargs):
            t = time.perf_counter()
            out = inner(*args, **kwargs)
            batching[0] += time.perf_counter() - t
            return out
        setattr(base, name, timed_batching)
        before = vec.call("step_timing")
    workers = [(p.pid, None) for p in getattr(vec.unwrapped, "processes", [])]
    workers += [(os.getpid(), t.native_id) for t in getattr(vec.unwrapped, "threads", [])]
    cpu0 = [_cpu_s(*w) for w in workers]
    n_steps = max(1, steps // num_envs)
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(n_steps):
        vec.step(us)                           # next-step autoreset: episodes restart by themselves
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    out = {"steps_per_s": num_envs * n_steps / wall, "wall_us": wall / n_steps * 1e6,
           "main_cpu_us": cpu / n_steps * 1e6}
    if timed:
        after = vec.call("step_timing")
        cpu1 = [_cpu_s(*w) for w in workers]
        out["worker_cpu_us"] = [None if a is None or b is None else (b - a) / n_steps * 1e6
                                for a, b in zip(cpu0, cpu1)]
        out["env_step_us"] = [(a[0] - b[0]) / (a[2] - b[2]) * 1e6 for a, b in zip(after, before)]
        out["env_step_cpu_us"] = [(a[1] - b[1]) / (a[2] - b[2]) * 1e6
                                  for a, b in zip(after, before)]
        out["info_batching_us"] = batching[0] / n_steps * 1e6
        out["pickled_bytes_per_worker_step"] = _async_message_bytes(us[0]) if mode == "async" \
            else 0
    vec.close()
    return out


def _async_message_bytes(u: np.ndarray) -> int:
    """Bytes of what Gymnasium's async worker sends the caller after a step of this env
    (the observation goes through shared memory)."""
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, reward, term, trunc, info = env.step(u)
    env.close()
    return len(pickle.dumps(((None, reward, term, trunc, info), True),
                            protocol=pickle.HIGHEST_PROTOCOL))


def _configs(four: bool) -> list[tuple[str, str, int, bool]]:
    """(row name, mode, sub-envs, with the filter) of the throughput table; "single" rows are
    one env. Each row's ratio is to the one-env row with the same filter setting."""
    rows = [("single", "single", 1, False), *[(m, m, 2, False) for m in VECTOR_MODES],
            ("single+filter", "single", 1, True),
            *[(f"{m}+filter", m, 2, True) for m in FILTER_MODES]]
    if four:
        rows += [(f"{m}, 4 envs", m, 4, False) for m in FOUR_MODES]
    return rows


def vector_env(steps: int, repeat: int, filter_steps: int | None = None,
               four: bool = True) -> dict:
    """One env, then 2 sub-envs in each mode (and 4 in some), with and without the safety
    filter, interleaved ``repeat`` times (so that a busy spell of the machine spreads over all
    of them), each the best of its tries; then as many timed runs of each plain 2-env mode for
    the breakdown (the one of least wall time)."""
    from blindgrasp_gym.vector import DEFAULT_BACKEND

    filter_steps = filter_steps or max(1, steps // 4)
    configs = _configs(four)
    tries: dict[str, list[dict]] = {name: [] for name, *_ in configs}
    loads = []
    for _ in range(repeat):
        loads.append(os.getloadavg()[0])
        for name, mode, n, filtered in configs:
            k = filter_steps if filtered else steps
            tries[name].append(_single_env(k, filtered=filtered) if mode == "single"
                               else _vector(mode, k, num_envs=n, filtered=filtered))
    best = {k: max(v, key=lambda r: r["steps_per_s"]) for k, v in tries.items()}
    runs: dict[str, dict] = {}
    for name, _mode, n, filtered in configs:
        one = best["single+filter" if filtered else "single"]["steps_per_s"]
        runs[name] = {**best[name], "num_envs": n, "filter": filtered,
                      "ratio_to_one_env": best[name]["steps_per_s"] / one,
                      "repeats_steps_per_s": [r["steps_per_s"] for r in tries[name]],
                      "repeats_ratio_to_one_env": [
                          r["steps_per_s"] / o["steps_per_s"] for r, o in
                          zip(tries[name], tries["single+filter" if filtered else "single"])]}
    runs["vector_entry_point"] = {**runs[f"vector-{DEFAULT_BACKEND}"],
                                  "backend": DEFAULT_BACKEND}
    load_before = os.getloadavg()[0]
    timed: dict[str, list[dict]] = {k: [] for k in ("single", *VECTOR_MODES)}
    for _ in range(repeat):
        timed["single"].append(_single_env(steps, timed=True))
        for mode in VECTOR_MODES:
            timed[mode].append(_vector(mode, steps, timed=True))
    breakdown = {k: min(v, key=lambda r: r["wall_us"]) for k, v in timed.items()}
    one_cpu = breakdown["single"]["main_cpu_us"]
    for mode in VECTOR_MODES:          # the ratio if every process had a CPU of its own
        if mode == "vector-thread":
            continue                   # threads share the GIL: no such bound
        busiest = max([breakdown[mode]["main_cpu_us"],
                       *[x for x in breakdown[mode]["worker_cpu_us"] if x is not None]])
        breakdown[mode]["cpu_bound_ratio"] = 2 * one_cpu / busiest
    breakdown["vector_entry_point"] = breakdown[f"vector-{DEFAULT_BACKEND}"]
    return {"env": ENV_ID, "steps": steps, "filter_steps": filter_steps,
            "default_backend": DEFAULT_BACKEND, "load_average_per_try": loads, "runs": runs,
            "ratio": runs["async"]["ratio_to_one_env"],
            "ratio_vector_entry_point": runs["vector_entry_point"]["ratio_to_one_env"],
            "ratio_vector_thread": runs["vector-thread"]["ratio_to_one_env"],
            "ratio_vector_process": runs["vector-process"]["ratio_to_one_env"],
            "breakdown": breakdown, "breakdown_load_average": [load_before,
                                                               os.getloadavg()[0]]}


def thread_wake_latency(n: int = 2000) -> dict:
    """Round trip of a bare command to a worker thread on the thread backend's semaphores
    (release one, acquire the other: two wake-ups and two GIL hand-overs), in µs."""
    import threading

    from blindgrasp_gym.vector import _ThreadSemaphore

    go, done = _ThreadSemaphore(), _ThreadSemaphore()
    stop = [False]

    def echo() -> None:
        while True:
            go.acquire()
            if stop[0]:
                return
            done.release()
    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    for _ in range(100):
        go.release()
        done.acquire()
    t0 = time.perf_counter()
    for _ in range(n):
        go.release()
        done.acquire()
    out = (time.perf_counter() - t0) / n * 1e6
    stop[0] = True
    go.release()
    thread.join()
    return {"round_trip_us": out}


def gil_release() -> dict:
    """Which of a step's long calls let another Python thread run: a thread counting in a loop
    beside one call of each, its rate during the call over its rate alone (about 1 where the
    call releases the GIL and a CPU is free, 0 where it holds the GIL). The compiled snapshot
    and filter kernels are not in it: their C (``_snapshot.c``, ``_cbf_rows.c``) never releases
    the GIL, and one call is too short to time this way."""
    import threading

    import mujoco

    from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
    from blindgrasp_gym.models.scene import build_scene

    env = BlindGraspEnv()
    env.reset(seed=0)
    count, stop = [0], [False]

    def spin() -> None:
        while not stop[0]:
            count[0] += 1
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    time.sleep(0.02)
    c0, t0 = count[0], time.perf_counter()
    time.sleep(0.1)
    alone = (count[0] - c0) / (time.perf_counter() - t0)
    bodies = "".join(f'<body pos="{0.1 * i} 0 1"><freejoint/><geom type="box" size=".05 .05 .05"/>'
                     '</body>' for i in range(400))
    spec = mujoco.MjSpec.from_string(f"<mujoco><worldbody>{bodies}</worldbody></mujoco>")
    calls = {"mj_step, 3000 substeps": lambda: mujoco.mj_step(env.model, env.data, nstep=3000),
             "MjSpec.compile, 400 bodies": spec.compile,
             "build_scene (Python spec building, then compile)":
                 lambda: build_scene(env.hand, env.object_base, env.options),
             "env.reset (settling: mj_step, mj_forward and Python)": lambda: env.reset(seed=1)}
    out = {}
    for name, call in calls.items():
        c0, t0 = count[0], time.perf_counter()
        call()
        dt = time.perf_counter() - t0
        out[name] = {"call_ms": dt * 1e3, "other_thread_rate": (count[0] - c0) / dt / alone}
    stop[0] = True
    thread.join()
    env.close()
    return out


def _print_vector(vec: dict) -> None:
    runs = vec["runs"]
    print(f"make_vec / one env ({vec['steps']} env steps a run, {vec['filter_steps']} with the "
          "filter; load average per try " + ", ".join(f"{x:.2f}" for x in
                                                      vec["load_average_per_try"])
          + f"; default backend {vec['default_backend']}):")
    print(f"  {'':<24} {'env steps/s':>11} {'ratio':>6}   ratio per try")
    for name, r in runs.items():
        if name == "vector_entry_point":
            continue
        print(f"  {name:<24} {r['steps_per_s']:>11.0f} {r['ratio_to_one_env']:>5.2f}x   "
              + " ".join(f"{x:.2f}" for x in r["repeats_ratio_to_one_env"]))
    print("  breakdown per step of the pair (least disturbed timed run, load average "
          + " -> ".join(f"{x:.2f}" for x in vec["breakdown_load_average"]) + "), us:")
    print(f"  {'mode':<19} {'wall':>6} {'caller CPU':>11} {'worker CPU':>13} "
          f"{'in env.step':>13} {'info batching':>14} {'pickled B':>10} {'CPU-bound':>10}")
    for name, b in vec["breakdown"].items():
        if name == "vector_entry_point":
            continue
        workers = "/".join(f"{x:.0f}" for x in b.get("worker_cpu_us", []) if x is not None)
        inside = "/".join(f"{x:.0f}" for x in b.get("env_step_us", []))
        print(f"  {name:<19} {b['wall_us']:>6.0f} {b['main_cpu_us']:>11.0f} {workers or '-':>13} "
              f"{inside:>13} {b.get('info_batching_us', 0.0):>14.1f} "
              f"{b.get('pickled_bytes_per_worker_step', 0):>10}"
              + (f" {b['cpu_bound_ratio']:>9.2f}x" if "cpu_bound_ratio" in b else ""))
    print("  (CPU-bound: 2 x one env's CPU per step / the busiest process's CPU per step of the "
          "pair, the ratio if each process had a CPU of its own and waking cost nothing; none "
          "for threads, which share the GIL)")
    lat = vec["pipe_round_trip"]["overhead_us"]
    print("  pipe round trip to a process, less its work: "
          + ", ".join(f"{v:.0f} us with {k.replace('us_work', '')} us of work"
                      for k, v in lat.items()))
    print(f"  semaphore round trip to a worker thread: "
          f"{vec['thread_round_trip']['round_trip_us']:.0f} us")
    print("  another Python thread's speed during a call, over its speed alone (1: the call "
          "releases the GIL, 0: it holds it):")
    for name, r in vec["gil_release"].items():
        print(f"    {name:<54} {r['other_thread_rate']:.2f}  ({r['call_ms']:.1f} ms)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--parts", default="ceiling,evaluate,vector",
                   help="which parts to run (comma-separated: ceiling, evaluate, vector)")
    p.add_argument("--episodes", type=int, default=32, help="evaluate's episodes per run")
    p.add_argument("--horizon-s", type=float, default=10.0, help="simulated seconds an episode")
    p.add_argument("--env-steps", type=int, default=4000, help="bench_env.py --steps")
    p.add_argument("--vec-steps", type=int, default=4000,
                   help="env steps of each run of the vector-env part")
    p.add_argument("--filter-steps", type=int, default=None,
                   help="env steps of each run with the safety filter (default: a quarter of "
                        "--vec-steps)")
    p.add_argument("--filter-kwargs", default="{}",
                   help="the safety filter's settings in the filtered rows, as JSON (e.g. "
                        "'{\"report_barriers\": false}': no barrier values in its report)")
    p.add_argument("--no-four", dest="four", action="store_false",
                   help="leave out the 4-env rows of the vector-env part")
    p.add_argument("--repeat", type=int, default=3,
                   help="tries of each measurement; the least disturbed one counts (on a shared "
                        "machine whole runs are sometimes much slower)")
    p.add_argument("--no-ray", dest="ray", action="store_false",
                   help="leave Ray out (it is the optional [distributed] extra)")
    args = p.parse_args()
    FILTER_KWARGS.update(json.loads(args.filter_kwargs))
    parts = set(args.parts.split(","))
    if parts - {"ceiling", "evaluate", "vector"}:
        raise SystemExit(f"--parts: unknown {sorted(parts - {'ceiling', 'evaluate', 'vector'})}")
    if args.ray and "evaluate" in parts:
        from blindgrasp_gym.distributed import missing_ray

        why = missing_ray()
        if why:
            raise SystemExit(f"{why} (or pass --no-ray)")
    load = os.getloadavg()
    results: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "ceiling" in parts:
            results["ceiling"] = ceiling(args.env_steps, tmp, args.repeat)
        if "evaluate" in parts:
            results["evaluate"] = evaluate_scaling(args.episodes, args.horizon_s, tmp, args.ray,
                                                   args.repeat)
    if "vector" in parts:
        results["vector_env"] = vec = vector_env(args.vec_steps, args.repeat, args.filter_steps,
                                                 args.four)
        vec["pipe_round_trip"] = wake_latency()
        vec["thread_round_trip"] = thread_wake_latency()
        vec["gil_release"] = gil_release()

    print(f"machine: {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}; load "
          f"average {load[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end; best of "
          f"{args.repeat}")
    if "ceiling" in results:
        top = results["ceiling"]
        print(f"ceiling: bench_env.py twice side by side does {top['ratio']:.2f}x the work of "
              f"once per second ({top['two_wall_s']:.1f} s for two, {top['one_wall_s']:.1f} s "
              "for one)")
    if "evaluate" in results:
        ev = results["evaluate"]
        print(f"evaluate, {ev['episodes']} episodes of {ev['horizon_s']:g} s ({ENV_ID}, "
              "robust-pid):")
        print(f"  {'run':<18} {'wall [s]':>9} {'episodes/s':>11} {'speed-up':>9} {'same':>5}")
        for name, r in ev["runs"].items():
            start = f"  (Ray instance start {r['ray_start_s']:.1f} s apart)" \
                if "ray_start_s" in r else ""
            print(f"  {name:<18} {r['wall_s']:>9.1f} {r['episodes_per_s']:>11.2f} "
                  f"{r['speed-up']:>8.2f}x {str(r['same_as_serial']):>5}{start}")
    if "vector_env" in results:
        _print_vector(results["vector_env"])
    if "evaluate" in results and not all(r["same_as_serial"]
                                         for r in results["evaluate"]["runs"].values()):
        raise SystemExit("a parallel run's episodes differ from the serial run's")
    if args.json:
        import mujoco

        meta = {"python": platform.python_version(), "mujoco": mujoco.__version__,
                "gymnasium": gym.__version__, "cpus": os.cpu_count(),
                "machine": platform.machine(), "processor": platform.processor(),
                "load_average_start": load[0], "load_average_end": os.getloadavg()[0],
                "repeat": args.repeat, "argv": sys.argv[1:]}
        if args.ray and "evaluate" in parts:
            import ray

            meta["ray"] = ray.__version__
        save_json(args.json, {"meta": meta, **results})


if __name__ == "__main__":
    main()
