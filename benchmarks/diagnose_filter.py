"""Why the thesis filter loses grasps under hostile policies: its predictions against the truth.

    python benchmarks/diagnose_filter.py [--out docs/img] [--json PATH]

For each failing case of the thesis configuration (random and zero torques on the three hands, the fallback alone; thesis configuration of the filter), one episode up to the
failure, and per control step what the filter's blind model predicted at the torque it sent
against what happened over the 3 ms hold, from the next observation (touch, joint encoders)
and the privileged truth in ``info``:

* the normal force f̂_n of each contact, (6.79), against the one touch measures next;
* the joint accelerations q̈ = Q u + q0, (6.86), against the finite difference of q̇;
* the contact-coordinate rates ξ̇ of the flat-object model, (6.93)–(6.96), against the
  finite difference of the ξ touch measures;
* the smallest predicted no-slip margin (6.81) and the true β_i / μ.

Writes ``OUT/filter_diagnosis.png`` (the last 60 steps, 0.18 s, before each episode ends) and
``OUT/filter_diagnosis.json`` (every step of every case). ``docs/safety_filter.md`` reads them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import gymnasium as gym  # noqa: E402

import blindgrasp_gym  # noqa: E402,F401
from blindgrasp_gym.agents import make_agent  # noqa: E402
from blindgrasp_gym.registration import VERSIONS  # noqa: E402
from blindgrasp_gym.wrappers import GraspSafetyFilter  # noqa: E402
from blindgrasp_gym.wrappers.grasp_model import grasp_dynamics  # noqa: E402

# (label, hand, agent, agent kwargs, env kwargs, seed)
CASES = [
    ("HandModel1, random ±u_max", "HandModel1", "random", {}, {}, 3),
    ("Allegro10x, zero", "Allegro10x", "zero", {}, {}, 3),
    ("Allegro, random ±u_max", "Allegro", "random", {}, {}, 3),
    ("HandModel1, random ±0.3 u_max, 0.41 kg box", "HandModel1", "random", {"scale": 0.3},
     {"randomize": True}, 2),
]


def run_case(hand, agent, agent_kw, env_kw, seed, horizon_s=3.0, config="thesis"):
    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", horizon_s=horizon_s,
                   **env_kw)
    f = GraspSafetyFilter(env, config=config)
    flt = f.filter
    pol = make_agent(agent, env, **agent_kw)
    obs, info = f.reset(seed=seed)
    pol.reset()
    pol.seed_episode(seed)
    steps = []
    dt = env.unwrapped.control_dt
    s = flt.settings
    r_loc = flt.n_slip + 2 * flt.m
    while True:
        o = np.asarray(obs, dtype=float)
        u_nom, _ = pol.predict(obs)
        u, rep = flt.solve(o, u_nom)
        q, qd = o[flt._iq], o[flt._iqd]
        flt.nominal.update(q, qd)
        touch = o[flt._icontact] > 0.5
        p_c = flt.nominal.tip_positions() + np.einsum(
            "nij,nj->ni", flt.nominal.tip_rotations(), o[flt._ilocation]) * touch[:, None]
        dyn = grasp_dynamics(flt.nominal, q, qd, p_c, flt.object, flt.gravity, flt.order,
                             flt.damping)
        normals = o[flt._inormal]
        f_pred = (dyn.F @ u + dyn.f0).reshape(flt.n, 3)
        fn_pred = np.where(touch, np.einsum("ij,ij->i", f_pred, normals), np.nan)
        qdd_pred = dyn.Q @ u + dyn.q0
        H, B = flt._H[r_loc:], flt._B[r_loc:]
        dh_model = B - s.alpha1(H) + s.tip_rate_margin                 # per location row
        xi = o[flt._ixi]
        slip_min = [min(v[0] for k, v in rep["barriers"].items() if k.startswith(f"slip/{fg}/"))
                    if rep["barriers"] else np.nan for fg in flt.fingers]
        obs, _, term, trunc, info = f.step(u.astype(np.float32))
        o2 = np.asarray(obs, dtype=float)
        fn_meas = np.einsum("ij,ij->i", o2[flt._iforce], o2[flt._inormal])
        qdd_meas = (o2[flt._iqd] - qd) / dt
        xi_rate = (o2[flt._ixi] - xi) / dt
        dh_meas = (np.tile(flt._xi_sign, flt.n) * xi_rate[:, flt._xi_component].ravel())
        both = np.repeat(touch & (o2[flt._icontact] > 0.5), 4)
        steps.append({
            "t": float(info["time"]), "touch": touch.astype(int).tolist(),
            "fn_pred": fn_pred.tolist(), "fn_meas_next": fn_meas.tolist(),
            "slip_margin_pred": [float(x) for x in slip_min],
            "beta_over_mu": (np.asarray(info["required_friction"]) / info["friction"]).tolist(),
            "qdd_pred": qdd_pred.tolist(), "qdd_meas": qdd_meas.tolist(),
            "loc_h": np.where(both, H, np.nan).tolist(),
            "loc_dh_model": np.where(both, dh_model, np.nan).tolist(),
            "loc_dh_meas": np.where(both, dh_meas, np.nan).tolist(),
            "joint_margin": float(np.min(info["joint_margin"])),
            "contact_margin": float(np.min(info["contact_margin"])),
            "fallback": bool(rep["fallback"]), "status": rep["status"],
            "failure": info["failure"], "cost": float(info["cost"]),
        })
        if term or trunc:
            break
    return {"failure": info["failure"], "time": float(info["time"]),
            "object": info["object_name"], "mass": float(info["object_mass"]),
            "friction": float(info["friction"]), "steps": steps}


WINDOW = 60      # plot the last 60 steps (0.18 s) before the episode ends


def _plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, len(results), figsize=(4.4 * len(results), 11), squeeze=False)
    for c, (label, res) in enumerate(results.items()):
        st = res["steps"][-WINDOW:]
        t = np.array([x["t"] for x in st])
        fp, fm = np.array([x["fn_pred"] for x in st]), np.array([x["fn_meas_next"] for x in st])
        ax = axes[0][c]
        for i in range(fp.shape[1]):
            line, = ax.plot(t, fm[:, i], lw=1.2, label=f"finger {i} touch (next obs)")
            ax.plot(t, fp[:, i], "--", lw=1, color=line.get_color(), label=f"finger {i} model")
        ax.set_title(f"{label}\n{res['object']}, {res['mass']:.2f} kg, μ = {res['friction']:.2f}"
                     f"\n→ {res['failure'] or 'held'} at {res['time']:.2f} s", fontsize=9)
        ax.set_ylabel("normal force (N)")
        ax.legend(fontsize=6, ncol=2)
        ax = axes[1][c]
        sm = np.array([x["slip_margin_pred"] for x in st])
        bm = np.array([x["beta_over_mu"] for x in st])
        for i in range(sm.shape[1]):
            line, = ax.plot(t, bm[:, i], lw=1.2, label=f"β_{i}/μ (truth)")
        ax.axhline(1.0, color="k", lw=0.6)
        ax2 = ax.twinx()
        ax2.plot(t, sm.min(axis=1), "k:", lw=1, label="min predicted no-slip margin (N)")
        ax2.set_ylabel("predicted margin (N)", fontsize=8)
        ax.set_ylabel("β / μ")
        ax.legend(fontsize=6, loc="upper left")
        ax2.legend(fontsize=6, loc="upper right")
        ax = axes[2][c]
        qp, qm = np.array([x["qdd_pred"] for x in st]), np.array([x["qdd_meas"] for x in st])
        j = int(np.nanargmax(np.nanmean(np.abs(qp - qm), axis=0)))
        ax.plot(t, qm[:, j], lw=1.2, label=f"joint {j}: Δq̇/T_s (encoders)")
        ax.plot(t, qp[:, j], "--", lw=1, label=f"joint {j}: model Q u + q0")
        ax.set_ylabel("q̈ (rad/s²)")
        ax.legend(fontsize=6)
        ax = axes[3][c]
        h = np.array([x["loc_h"] for x in st])
        dm, dd = np.array([x["loc_dh_model"] for x in st]), np.array([x["loc_dh_meas"] for x in st])
        with np.errstate(invalid="ignore"):
            k = int(np.nanargmin(np.nanmin(h, axis=0)))
        ax.plot(t, dd[:, k], lw=1.2, label=f"row {k}: ḣ from touch's ξ")
        ax.plot(t, dm[:, k], "--", lw=1, label=f"row {k}: ḣ of the flat-object model")
        ax.plot(t, h[:, k], ":", lw=1, label=f"row {k}: h (rad)")
        ax.set_ylabel("contact location: ḣ (rad/s), h (rad)")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="docs/img")
    p.add_argument("--json", default=None, help="default: OUT/filter_diagnosis.json")
    a = p.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    results = {}
    for label, hand, agent, akw, ekw, seed in CASES:
        res = run_case(hand, agent, akw, ekw, seed)
        results[label] = res
        st = res["steps"]
        fp = np.array([x["fn_pred"] for x in st], dtype=float)
        fm = np.array([x["fn_meas_next"] for x in st], dtype=float)
        err = np.nanmax(np.abs(fp - fm))
        print(f"{label}: {res['failure'] or 'held'} at {res['time']:.3f} s, {len(st)} steps, "
              f"{sum(x['fallback'] for x in st)} fallbacks; max |f̂_n − f_n| {err:.3f} N; "
              f"max β/μ {np.nanmax([max(x['beta_over_mu']) for x in st]):.2f}")
    _plot(results, os.path.join(a.out, "filter_diagnosis.png"))
    path = a.json or os.path.join(a.out, "filter_diagnosis.json")
    with open(path, "w") as fh:
        json.dump(results, fh)
    print(f"saved {a.out}/filter_diagnosis.png and {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
