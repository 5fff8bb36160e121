"""The hardware control loop against the simulated Allegro, in this process or in its own.

    python benchmarks/bench_hardware_loop.py [--transport virtual|socketcand|virtual,socketcand]
        [--seconds 60]
        [--agent robust-pid] [--variants sleep,absolute,spin,...] [--json PATH]

Achieved period, jitter (p50, p99 of the period), deadline-miss rate (period > 1.5 T_s), time in
policy + filter per period and filter fallbacks, without and with the filter, beside the floor
of the same run: a loop that does nothing but pace itself to its 3 ms deadlines, whose misses
are the operating system's wake-up latency alone.

* ``--transport virtual`` (the default): the simulated device runs in this process on
  python-can's virtual bus, so it competes for the same cores and the GIL.
* ``--transport socketcand``: the device runs in its own process
  (``python -m blindgrasp_gym.cli hardware sim-device --interface socketcand --port 0``, a
  fresh one per run) and the env talks to it over TCP on 127.0.0.1 with python-can's socketcand
  client, as to a real hand behind a socketcand server.
* ``--transport virtual,socketcand``: both, one after the other in each variant, beside one floor.

Each variant is ``PACING[+pin][+fifo]``, run in turn (floor, without, with filter):
``PACING`` is how the device (and the floor) wait for each deadline (``sleep``, ``absolute``,
``spin``: ``blindgrasp_gym.hardware.sim_device.pace``); ``+pin`` puts the device's threads on
the last CPU and the loop on the first (``os.sched_setaffinity``); ``+fifo`` runs both under
``SCHED_FIFO`` (``os.sched_setscheduler``). Settings the system refuses are reported and the
variant runs without them. The figures are from one run: on a shared machine the load changes
from one run to the next, so compare rows of the same run, and each row with its floor.
"""

from __future__ import annotations

import argparse
import os
import queue
import re
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.allegro_hardware import AllegroHardwareEnv
from blindgrasp_gym.hardware.bus import bus_options, socketcand_options
from blindgrasp_gym.hardware.sim_device import PACINGS, SimulatedAllegro, pace
from blindgrasp_gym.wrappers import GraspSafetyFilter
from _common import save_json  # benchmarks/_common.py (this folder is on sys.path)

PERIOD = 0.003
HOST = "127.0.0.1"
FIFO_PRIORITY = 50


# ---------------------------------------------------------------------------- variants
def parse_variant(text: str) -> dict:
    pacing, *extra = text.split("+")
    if pacing not in PACINGS or not set(extra) <= {"pin", "fifo"}:
        raise SystemExit(f"variant {text!r}: PACING[+pin][+fifo] with PACING one of {PACINGS}")
    return {"name": text, "pacing": pacing, "pin": "pin" in extra, "fifo": "fifo" in extra}


def _cpus() -> list[int]:
    return sorted(os.sched_getaffinity(0))


def apply_realtime(tids: list[int], variant: dict, cpu: int) -> list[str]:
    """Pin ``tids`` to ``cpu`` and/or give them SCHED_FIFO, as the variant asks; what was
    refused, as text (nothing is required)."""
    refused = []
    for tid in tids:
        if variant["pin"]:
            try:
                os.sched_setaffinity(tid, {cpu})
            except OSError as exc:
                refused.append(f"affinity of {tid}: {exc.strerror}")
        if variant["fifo"]:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            except OSError as exc:
                refused.append(f"SCHED_FIFO of {tid}: {exc.strerror}")
    return refused


@contextmanager
def realtime_here(variant: dict):
    """This thread pinned to the first CPU and/or SCHED_FIFO for the block, then as before."""
    cpus = set(os.sched_getaffinity(0))
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    refused = apply_realtime([0], variant, _cpus()[0])
    try:
        yield refused
    finally:
        os.sched_setscheduler(0, policy, param)
        os.sched_setaffinity(0, cpus)


# ---------------------------------------------------------------------------- device process
class DeviceProcess:
    """The simulated hand as a socketcand server in a subprocess on a free port."""

    def __init__(self, pacing: str, spin_us: float):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "blindgrasp_gym.cli", "hardware", "sim-device",
             "--interface", "socketcand", "--host", HOST, "--port", "0", "--pacing", pacing,
             "--spin-us", str(spin_us)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        try:
            line = self.expect(r"socketcand 127\.0\.0\.1:\d+ channel", 60.0)
        except Exception:
            self.close()
            raise
        self.port = int(re.search(r":(\d+) channel", line).group(1))

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)

    def expect(self, pattern: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise RuntimeError(f"the device process did not print {pattern!r}") from None
            if re.search(pattern, line):
                return line

    def tids(self) -> list[int]:
        return [int(t) for t in os.listdir(f"/proc/{self.proc.pid}/task")]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.reader.join(10)
        self.proc.stdout.close()


# ---------------------------------------------------------------------------- runs
def _stats(periods: list[float]) -> dict:
    p = np.array(periods[1:]) * 1e3
    return {"periods": len(p), "period_ms_mean": float(p.mean()),
            "period_ms_p50": float(np.median(p)), "period_ms_p99": float(np.percentile(p, 99)),
            "period_ms_max": float(p.max()),
            "deadline_miss_rate": float(np.mean(p > 1.5 * PERIOD * 1e3))}


def _loop(env, wrapped, pol, seconds: float, filtered: bool) -> dict:
    obs, _ = wrapped.reset(seed=0)
    periods, compute = [], []
    fallbacks = resets = 0
    t_last = time.perf_counter()
    t_end = t_last + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        u, _ = pol.predict(obs)
        if filtered:
            u, rep = wrapped.solve(obs, u)
            fallbacks += rep["fallback"]
            t1 = time.perf_counter()
            obs, _, term, _, info = env.step(u.astype(np.float32))
        else:
            t1 = time.perf_counter()
            obs, _, term, _, info = env.step(u)
        compute.append(t1 - t0)
        now = time.perf_counter()
        periods.append(now - t_last)
        t_last = now
        if term:
            print(f"  episode ended: {info['failure']}; reset", flush=True)
            resets += 1
            obs, _ = wrapped.reset(seed=0)
            t_last = time.perf_counter()
    return {**_stats(periods), "policy_filter_us_median": float(np.median(compute) * 1e6),
            "policy_filter_us_p99": float(np.percentile(compute, 99) * 1e6),
            "filter_fallbacks": fallbacks, "resets": resets}


def run(transport: str, variant: dict, seconds: float, agent: str, filtered: bool,
        spin_us: float) -> dict:
    row = {"transport": transport, "variant": variant["name"], "agent": agent,
           "filter": filtered}
    if transport == "virtual":
        ch = f"bench-{agent}-{filtered}-{variant['name']}"
        dev = SimulatedAllegro(channel=ch, pacing=variant["pacing"], spin_s=spin_us * 1e-6)
        dev.start()
        # the device's thread in this process: the last CPU (the loop takes the first)
        refused = apply_realtime([dev._thread.native_id], variant, _cpus()[-1])
        with realtime_here(variant) as here:
            env = AllegroHardwareEnv(channel=ch, horizon_s=seconds + 1)
            wrapped = GraspSafetyFilter(env) if filtered else env
            try:
                row.update(_loop(env, wrapped, make_agent(agent, env), seconds, filtered))
                row["held"] = not dev.grasp_state()["dropped"]
            finally:
                env.close()
                dev.stop()
        row["refused"] = refused + here
        return row
    dev = DeviceProcess(variant["pacing"], spin_us)
    try:
        refused = apply_realtime(dev.tids(), variant, _cpus()[-1])
        with realtime_here(variant) as here, bus_options(**socketcand_options(HOST, dev.port)):
            env = AllegroHardwareEnv(interface="socketcand", channel="can0",
                                     horizon_s=seconds + 1)
            wrapped = GraspSafetyFilter(env) if filtered else env
            try:
                row.update(_loop(env, wrapped, make_agent(agent, env), seconds, filtered))
            finally:
                env.close()
        left = dev.expect(r"client .* left", 10.0)
        row["held"] = "dropped False" in left
        row["refused"] = refused + here
    finally:
        dev.close()
    return row


def floor(variant: dict, seconds: float, spin_us: float) -> dict:
    """Misses of a loop that only paces itself to 3 ms deadlines, the device's way."""
    with realtime_here(variant) as refused:
        periods = []
        t = t_last = time.perf_counter()
        t_end = t_last + seconds
        while t_last < t_end:
            t = pace(t + PERIOD, PERIOD, variant["pacing"], spin_us * 1e-6)
            now = time.perf_counter()
            periods.append(now - t_last)
            t_last = now
    return {"variant": variant["name"], "agent": "(pacing only)", "filter": None,
            **_stats(periods), "policy_filter_us_median": 0.0, "policy_filter_us_p99": 0.0,
            "filter_fallbacks": 0, "resets": 0, "held": None, "refused": refused}


# ---------------------------------------------------------------------------- report
def _print(rows: list[dict]) -> None:
    print(f"{'variant':<16} {'transport':<10} {'agent':<14} {'filter':>6} {'periods':>7} "
          f"{'mean':>6} {'p50':>6} "
          f"{'p99':>6} {'max':>6} [ms] {'misses':>7} {'policy+filter med/p99 [us]':>26} "
          f"{'fallbacks':>9} {'held':>5}")
    for r in rows:
        print(f"{r['variant']:<16} {r.get('transport', '–'):<10} {r['agent']:<14} "
              f"{str(r['filter']):>6} {r['periods']:>7} "
              f"{r['period_ms_mean']:>6.3f} {r['period_ms_p50']:>6.3f} {r['period_ms_p99']:>6.3f} "
              f"{r['period_ms_max']:>6.1f}      {100 * r['deadline_miss_rate']:>6.2f}% "
              f"{r['policy_filter_us_median']:>14.0f} / {r['policy_filter_us_p99']:<9.0f} "
              f"{r['filter_fallbacks']:>9} {str(r['held']):>5}")
        if r.get("refused"):
            print(f"{'':<16} refused: {'; '.join(r['refused'])}")


def _ratios(rows: list[dict], transports: list[str]) -> list[dict]:
    """Per variant and transport: the miss rates and their ratios to the floor (and to the
    first variant's)."""
    floors = {r["variant"]: r["deadline_miss_rate"] for r in rows if r["filter"] is None}
    by: dict = {}
    for r in rows:
        if r["filter"] is not None:
            by.setdefault((r["variant"], r["transport"]), {})[r["filter"]] = r
    out = []
    for tr in transports:
        first = None
        for (name, t), v in by.items():
            if t != tr:
                continue
            f = floors[name]
            a, b = v[False]["deadline_miss_rate"], v[True]["deadline_miss_rate"]
            o = {"variant": name, "transport": tr, "floor": f, "without_filter": a,
                 "with_filter": b, "without_over_floor": a / f if f else None,
                 "with_over_floor": b / f if f else None}
            first = first or o
            for k in ("floor", "without_filter", "with_filter"):
                o[f"{k}_over_first"] = o[k] / first[k] if first[k] else None
            out.append(o)
    return out


def _fmt(x) -> str:
    return "  –  " if x is None else f"{x:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--transport", default="virtual",
                    help="virtual, socketcand, or both comma-separated (default virtual)")
    ap.add_argument("--seconds", type=float, default=60.0, help="per run (default 60)")
    ap.add_argument("--agent", default="robust-pid")
    ap.add_argument("--variants", default="sleep",
                    help="comma-separated PACING[+pin][+fifo], PACING one of "
                         f"{', '.join(PACINGS)} (default sleep, the device's pacing); e.g. "
                         "sleep,absolute,spin,spin+pin,spin+fifo,spin+pin+fifo")
    ap.add_argument("--spin-us", type=float, default=200.0,
                    help="spin pacing: busy-wait this long before each deadline (default 200)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    variants = [parse_variant(v.strip()) for v in args.variants.split(",") if v.strip()]
    transports = [t.strip() for t in args.transport.split(",") if t.strip()]
    if not transports or not set(transports) <= {"virtual", "socketcand"}:
        raise SystemExit(f"--transport {args.transport!r}: virtual, socketcand or both")
    meta = {"transport": args.transport, "seconds": args.seconds, "agent": args.agent,
            "spin_us": args.spin_us, "cpus": _cpus(), "loadavg_start": list(os.getloadavg()),
            "command": " ".join([os.path.basename(sys.executable), *sys.argv])}
    rows = []
    for v in variants:
        print(f"{v['name']}: floor, without filter, with filter ({args.seconds:g} s each)",
              flush=True)
        rows.append(floor(v, args.seconds, args.spin_us))
        for tr in transports:
            for filtered in (False, True):
                rows.append(run(tr, v, args.seconds, args.agent, filtered, args.spin_us))
    meta["loadavg_end"] = list(os.getloadavg())
    _print(rows)
    ratios = _ratios(rows, transports)
    print(f"\ndeadline misses (period > {1.5 * PERIOD * 1e3:.1f} ms), one run; load average "
          f"{meta['loadavg_start'][0]:.2f} → {meta['loadavg_end'][0]:.2f}")
    print(f"{'variant':<16} {'transport':<10} {'floor':>7} {'without':>8} {'with':>7}   "
          f"{'without/floor':>13} {'with/floor':>10}   "
          f"{'÷ ' + variants[0]['name'] + ': floor, without, with':>34}")
    for o in ratios:
        print(f"{o['variant']:<16} {o['transport']:<10} {100 * o['floor']:>6.2f}% "
              f"{100 * o['without_filter']:>7.2f}% {100 * o['with_filter']:>6.2f}%   "
              f"{_fmt(o['without_over_floor']):>13} {_fmt(o['with_over_floor']):>10}   "
              f"{_fmt(o['floor_over_first'])}, {_fmt(o['without_filter_over_first'])}, "
              f"{_fmt(o['with_filter_over_first'])}")
    save_json(args.json, {"meta": meta, "rows": rows, "ratios": ratios})


if __name__ == "__main__":
    main()
