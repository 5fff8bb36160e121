"""The default filter's step alone, with one of its compiled paths on and off, in one run.

    python benchmarks/bench_fused_qp.py [--toggle fuse_qp|nominal_twin] [--hands Allegro]
        [--nominal robust-pid,random0.3] [--steps 1000] [--rounds 4] [--json PATH]

``--toggle fuse_qp`` (the default): ``GraspConstraintFilter.fuse_qp`` (True by default) runs
the QP half of a step, the rate-limited box, the skip test, GI over the tightened then the full
box, the clip, the slack, the active set and the next step's predictions, as one call
(``CompiledRobustTerms.qp_pass``); False runs the same kernels one by one, with the same bits.
``--toggle nominal_twin``: ``GraspConstraintFilter.nominal_twin`` (True by default) computes the
nominal hand's terms (kinematics, site Jacobians and their rates, M⁻¹, the bias force) with the
compiled twin of MuJoCo's calls (``models.tree_dynamics``); False makes MuJoCo's 13 calls. The
twin's terms are MuJoCo's to rounding, not bit for bit, so its torques are compared to a
tolerance (the largest difference is printed).

One filter per env, as a user runs it (no other backend's filter between its steps, unlike
``bench_filter.py``), in two settings:

* ``closed loop``: the env steps with the filter's torque between two filter steps, as in
  training or on the hand, so each filter step starts after MuJoCo's physics step;
* ``warm``: the (observation, nominal) sequence of that loop replayed back to back through a
  fresh filter.

Each round times both, in alternating order; the median step per round, the best round of
each and their ratio (off / on) are printed, and the torques of the two are compared (bit for
bit for ``fuse_qp``; for ``nominal_twin`` the largest |Δu| / u_max of the warm replays, on the
same inputs). The nominal is the robust PID's torque (``robust-pid``), the reset's hold
torque (``hold``) or uniform ±0.3 u_max (``random0.3``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter
from _common import save_json  # benchmarks/_common.py (this folder is on sys.path)

NOMINALS = ("hold", "robust-pid", "random0.3")
TOGGLES = ("fuse_qp", "nominal_twin")


def _filter(env: BlindGraspEnv, hold: np.ndarray, toggle: str, on: bool
            ) -> GraspConstraintFilter:
    flt = GraspConstraintFilter(env)
    setattr(flt, toggle, on)
    flt.reset(initial_torque=hold)
    return flt


def closed_loop(hand: str, nominal: str, steps: int, toggle: str, on: bool
                ) -> tuple[list[float], list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """(step times in s, the (observation, nominal) sequence, the torques) of one closed loop
    from seed 0 (a new episode, seed + 1, if the grasp ends)."""
    env = BlindGraspEnv(hand=hand)
    obs, info = env.reset(seed=0)
    hold = np.asarray(info["hold_torque"], dtype=float)
    flt = _filter(env, hold, toggle, on)
    policy = make_agent("robust-pid", env) if nominal == "robust-pid" else None
    rng = np.random.default_rng(0)
    times, seq, us = [], [], []
    seed = 0
    for _ in range(steps):
        if nominal == "random0.3":
            u_nom = rng.uniform(-0.3, 0.3, env.n_joints) * env.u_max
        else:
            u_nom = np.asarray(policy.act(obs) if policy is not None else hold, dtype=float)
        seq.append((obs.copy(), u_nom.copy()))
        t0 = time.perf_counter()
        u, _ = flt.solve(obs, u_nom)
        times.append(time.perf_counter() - t0)
        us.append(u)
        obs, _, term, trunc, info = env.step(np.asarray(u, dtype=np.float32))
        if term or trunc:
            seed += 1
            obs, info = env.reset(seed=seed)
            hold = np.asarray(info["hold_torque"], dtype=float)
            flt.reset(initial_torque=hold)
            if policy is not None:
                policy.reset()
    return times, seq, np.array(us)


def replay(hand: str, seq: list[tuple[np.ndarray, np.ndarray]], hold: np.ndarray, toggle: str,
           on: bool) -> tuple[list[float], np.ndarray]:
    """(step times in s, torques) of a fresh filter on the recorded sequence, back to back."""
    env = BlindGraspEnv(hand=hand)
    env.reset(seed=0)
    flt = _filter(env, hold, toggle, on)
    times, us = [], []
    for obs, u_nom in seq:
        t0 = time.perf_counter()
        u, _ = flt.solve(obs, u_nom)
        times.append(time.perf_counter() - t0)
        us.append(u)
    return times, np.array(us)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--toggle", default="fuse_qp", choices=TOGGLES,
                    help="the filter property compared on and off")
    ap.add_argument("--hands", default="Allegro")
    ap.add_argument("--nominal", default="robust-pid,random0.3")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    exact = args.toggle == "fuse_qp"        # the same bits; the twin: the same to rounding
    nominals = args.nominal.split(",")
    bad = [n for n in nominals if n not in NOMINALS]
    if bad:
        ap.error(f"--nominal {','.join(bad)}: choose from {', '.join(NOMINALS)}")
    rows = []
    cells = [(h, n) for h in args.hands.split(",") for n in nominals]
    bar = tqdm(total=len(cells) * args.rounds, desc="rounds", unit="round")
    for hand, nominal in cells:
        med: dict[str, list[float]] = {f"{k}_{m}": [] for k in ("loop", "warm")
                                        for m in ("on", "off")}
        same, du = True, 0.0
        for r in range(args.rounds):
            order = (True, False) if r % 2 == 0 else (False, True)
            loops = {}
            for fused in order:
                loops[fused] = closed_loop(hand, nominal, args.steps, args.toggle, fused)
            same &= bool(np.array_equal(loops[True][2], loops[False][2]))
            seq = loops[True][1]
            env = BlindGraspEnv(hand=hand)
            _, info = env.reset(seed=0)
            hold = np.asarray(info["hold_torque"], dtype=float)
            warm = {}
            for fused in order:
                warm[fused] = replay(hand, seq, hold, args.toggle, fused)
            same &= bool(np.array_equal(warm[True][1], warm[False][1]))
            du = max(du, float(np.max(np.abs(warm[True][1] - warm[False][1]))) / env.u_max)
            for fused in (True, False):
                m = "on" if fused else "off"
                med[f"loop_{m}"].append(1e6 * float(np.median(loops[fused][0])))
                med[f"warm_{m}"].append(1e6 * float(np.median(warm[fused][0])))
            bar.update()
        best = {k: min(v) for k, v in med.items()}
        rows.append(dict(hand=hand, nominal=nominal, toggle=args.toggle, steps=args.steps,
                         rounds=args.rounds, same_torques=same, warm_max_du_over_u_max=du,
                         per_round_median_us=med,
                         best_round_median_us=best,
                         loop_ratio=best["loop_off"] / best["loop_on"],
                         warm_ratio=best["warm_off"] / best["warm_on"]))
    bar.close()
    print(f"median µs per filter step, {args.toggle} on / off, best round of", args.rounds,
          "(each round's in the JSON)")
    check = "same torques" if exact else "warm max |du|/u_max"
    print(f"{'hand':<11} {'nominal':<10} | {'closed loop: on':>15} {'off':>6} "
          f"{'ratio':>6} | {'warm: on':>8} {'off':>6} {'ratio':>6} | {check}")
    for row in rows:
        b = row["best_round_median_us"]
        print(f"{row['hand']:<11} {row['nominal']:<10} | {b['loop_on']:15.1f} "
              f"{b['loop_off']:6.1f} {row['loop_ratio']:6.2f} | {b['warm_on']:8.1f} "
              f"{b['warm_off']:6.1f} {row['warm_ratio']:6.2f} | "
              + (f"{row['same_torques']}" if exact else f"{row['warm_max_du_over_u_max']:.1e}"))
    save_json(args.json, rows)


if __name__ == "__main__":
    main()
