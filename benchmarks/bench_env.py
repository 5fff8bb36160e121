"""Env step cost against the bare ``mj_step`` calls it makes, per hand, measured in one run.

    python benchmarks/bench_env.py [--steps 2000] [--json PATH] [--backends compiled,python]

For each hand and step backend: env steps per second and ratio = (time of one ``env.step``) /
(time of ``mj_step(model, data, nstep=frame_skip)`` on the same model and state). Both are timed
in the same process in blocks; each block times the env and the bare physics back to back (in
alternating order), and the ratio is the median of the blocks' ratios. Backends: ``compiled`` (the
default env, blindgrasp_gym/_snapshot.c) and ``python`` (the reference path the env falls back
to without the extension, ``BLINDGRASP_PURE_PYTHON=1``).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco
import numpy as np

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from _common import save_json  # benchmarks/_common.py (this folder is on sys.path)

HANDS = ("HandModel1", "Allegro10x", "Allegro")


def make_env(hand: str, backend: str) -> BlindGraspEnv:
    old = os.environ.pop("BLINDGRASP_PURE_PYTHON", None)
    if backend == "python":
        os.environ["BLINDGRASP_PURE_PYTHON"] = "1"
    try:
        env = BlindGraspEnv(hand=hand)
    finally:
        os.environ.pop("BLINDGRASP_PURE_PYTHON", None)
        if old is not None:
            os.environ["BLINDGRASP_PURE_PYTHON"] = old
    if env.snapshot_backend != backend:
        raise SystemExit(f"backend {backend!r} unavailable: {env.snapshot_backend_reason}")
    return env


def bench(hand: str, backend: str, steps: int, blocks: int = 20) -> dict:
    env = make_env(hand, backend)
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    per = max(1, steps // blocks)

    def time_env() -> tuple[float, int]:
        env.reset(seed=0)
        t0 = time.perf_counter()
        n = 0
        for _ in range(per):
            _, _, term, trunc, _ = env.step(u)
            n += 1
            if term or trunc:
                break
        return (time.perf_counter() - t0) / n, n

    def time_bare(n: int) -> float:
        # Bare physics from the same reset state, same control, same substeps.
        env.reset(seed=0)
        m, d = env.model, env.data
        d.ctrl[:] = u
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, d, nstep=env.frame_skip)
        return (time.perf_counter() - t0) / n

    t_env, t_mj = [], []
    for k in range(blocks):
        # Each block times both back to back, in alternating order, so that the machine's
        # speed drifting between blocks cancels in the block's ratio.
        if k % 2 == 0:
            te, n = time_env()
            tm = time_bare(n)
        else:
            tm = time_bare(per)
            te, n = time_env()
            if n < per:
                tm = time_bare(n)
        t_env.append(te)
        t_mj.append(tm)
    s_env, s_mj = float(np.median(t_env)), float(np.median(t_mj))
    ratio = float(np.median(np.array(t_env) / np.array(t_mj)))
    t_reset = []
    for seed in range(5):           # a settled grasp from scratch (IK, placement, settling)
        t0 = time.perf_counter()
        env.reset(seed=seed)
        t_reset.append(time.perf_counter() - t0)
    return {"hand": hand, "backend": backend, "frame_skip": env.frame_skip,
            "env_step_us": s_env * 1e6, "mj_step_us": s_mj * 1e6, "ratio": ratio,
            "env_steps_per_s": 1.0 / s_env, "realtime_factor": env.control_dt / s_env,
            "reset_ms": float(np.median(t_reset)) * 1e3}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--backends", default="compiled,python",
                   help="comma-separated: compiled (default env), python (reference path)")
    args = p.parse_args()
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    bad = set(backends) - {"compiled", "python"}
    if bad:
        p.error(f"unknown backend(s) {sorted(bad)}; use compiled and/or python")
    rows = [bench(h, b, args.steps) for b in backends for h in HANDS]
    print(f"{'hand':<11} {'backend':<9} {'substeps':>8} {'env.step [us]':>14} "
          f"{'mj_step x N [us]':>17} {'ratio':>6} {'steps/s':>8} {'x realtime':>10} "
          f"{'reset [ms]':>10}")
    for r in rows:
        print(f"{r['hand']:<11} {r['backend']:<9} {r['frame_skip']:>8} {r['env_step_us']:>14.1f} "
              f"{r['mj_step_us']:>17.1f} {r['ratio']:>6.2f} {r['env_steps_per_s']:>8.0f} "
              f"{r['realtime_factor']:>10.1f} {r['reset_ms']:>10.1f}")
    if args.json:
        meta = {"python": platform.python_version(), "mujoco": mujoco.__version__,
                "machine": platform.machine()}
        save_json(args.json, {"meta": meta, "results": rows})


if __name__ == "__main__":
    main()
