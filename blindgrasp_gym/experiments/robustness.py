"""Does the safety filter keep the grasp under policies that are not thesis controllers?

One grid: hands × policies × filter configurations × seeded episodes on randomised objects
(``randomize=True``), each episode run by :func:`blindgrasp_gym.evaluation.run_episode`. The
policies are the hostile ones a filter exists for — ``zero``, ``random`` at ±u_max and at
±0.3 u_max, the adversarial ``push-away``, and a freshly initialised SAC actor sampling
stochastic actions (network seed = episode seed) — plus the thesis controllers that hold
(``robust-pid``, and ``gfo``, the filter's fallback) as baselines. The filter column is
``none`` (unfiltered), a named configuration (``thesis``, ``robust``) or an ablation of the
robust configuration (``robust-no-<setting>``: that one ingredient off).

Per cell: the grasp-failure rate, the fraction of steps with a grasp constraint violated
(``info["cost"]``), the filter's mean correction ‖u − u_nom‖ against the mean ‖u_nom‖, its
fallbacks, and the share of steps whose nominal its backup controller drove. ``benchmarks/bench_filter_robustness.py`` and ``blindgrasp robustness`` run it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any
from collections.abc import Iterable

import numpy as np

__all__ = ["POLICIES", "ABLATIONS", "Cell", "run_cell_episode", "run_grid", "summarise",
           "variant_settings", "plot_survival", "format_table"]

#: name → (agent, agent kwargs, env kwargs). ``hold`` policies keep Δr = 0 (a pure hold).
POLICIES: dict[str, tuple[str, dict, dict]] = {
    "zero": ("zero", {}, {}),
    "random": ("random", {"scale": 1.0}, {}),
    "random-0.3": ("random", {"scale": 0.3}, {}),
    "push-away": ("push-away", {}, {}),
    "sac-init": ("sac-init", {}, {}),
    "robust-pid": ("robust-pid", {}, {}),
    "robust-pid-hold": ("robust-pid", {}, {"delta_r": [0.0] * 6}),
    "gfo-hold": ("gfo", {}, {"delta_r": [0.0] * 6}),
    # NaN every step: the filter's fallback alone (only with a filter)
    "nan": ("nan", {}, {"delta_r": [0.0] * 6}),
}

#: Ablations: robust configuration with one ingredient switched off.
ABLATIONS: dict[str, dict[str, Any]] = {
    "robust-no-margin_gain": {"margin_gain": 0.0},
    "robust-no-touch_hold_s": {"touch_hold_s": 0.0},
    "robust-no-rate_limit": {"rate_limit": None},
    "robust-no-measured_rates": {"measured_rates": False},
    "robust-no-joint_observer": {"joint_observer": 0.0},
    "robust-no-mass_observer_s": {"mass_observer_s": 0.0},
    "robust-no-moment_observer_s": {"moment_observer_s": 0.0},
    "robust-no-relax": {"relax": None, "fallback": "gfo"},
    "robust-thesis_object": {"object_mass": "thesis", "object_size": "thesis"},
    "robust-thesis_mu_hat": {"mu_hat": "thesis"},
    "robust-thesis_alpha": {"alpha1": "thesis", "alpha2": "thesis"},
    "robust-no-backup": {"backup": None},
    "robust-no-workspace_radius": {"workspace_radius": None},
    # the rate-limit-release trigger off, the backup held 0.5 s as before it existed
    "robust-no-backup_release": {"backup_release": 0, "backup_hold_s": 0.5},
    "robust-no-pyramid_align": {"pyramid_align": False},
    # the pyramid turned to each step's own touched force, not low-passed
    "robust-no-pyramid_align_s": {"pyramid_align_s": 0.0},
    # the thesis's no-slip margin ε (0.15 N on the real-scale Allegro, 0.03 N elsewhere)
    "robust-thesis_slip_margin": {"slip_margin": "thesis"},
}


@dataclass(frozen=True)
class Cell:
    hand: str
    policy: str
    filter: str          # "none", "thesis", "robust", an ABLATIONS key or a variant name
    seed: int
    horizon_s: float


class _NaNPolicy:
    """NaN torques every step: with the filter on, each step is the filter's fallback."""

    privileged = False

    def __init__(self, env):
        self.m = env.action_space.shape[0]

    def reset(self):
        pass

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(self.m, np.nan, dtype=np.float32), state


class _UntrainedSAC:
    """A freshly initialised SB3 SAC actor (network seed = episode seed) sampling stochastic
    actions: what RL "with the filter" starts from."""

    privileged = False

    def __init__(self, env):
        self.env = env
        self.model = None

    def reset(self):
        pass

    def seed_episode(self, seed):
        from stable_baselines3 import SAC

        self.model = SAC("MlpPolicy", self.env, seed=seed, learning_starts=10 ** 9, device="cpu",
                         buffer_size=1)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        a, _ = self.model.predict(obs, deterministic=False)
        return a, state


def _filter_kwargs(name: str, hand: str) -> dict[str, Any] | None:
    if name == "none":
        return None
    if name in ("thesis", "robust"):
        return {"config": name}
    if name in ABLATIONS:
        from ..wrappers.safety_filter import FilterSettings

        thesis = FilterSettings.for_hand(hand, "thesis")
        # "thesis": that setting at its thesis value for this hand
        kw = {k: getattr(thesis, k) if v == "thesis" else v for k, v in ABLATIONS[name].items()}
        return {"config": "robust", **kw}
    if name.startswith(("robust+", "thesis+")):
        return {"config": name.split("+", 1)[0], **variant_settings(name)}
    raise ValueError(f"unknown filter configuration {name!r}; choose none, thesis, robust, "
                     f"one of {sorted(ABLATIONS)}, or a variant such as "
                     f"'robust+slip_margin=0.03' (CONFIG+SETTING=VALUE[+...])")


def variant_settings(name: str) -> dict[str, Any]:
    """The settings a variant name changes: ``"robust+slip_margin=0.03+l_s=8"`` →
    ``{"slip_margin": 0.03, "l_s": 8}`` (each value read as JSON: numbers, ``true``,
    ``false``, ``null``, lists; anything else a string). Raises ``ValueError`` naming a part
    that is not ``SETTING=VALUE`` or a setting :class:`FilterSettings` does not have."""
    import json
    from dataclasses import fields

    from ..wrappers.safety_filter import FilterSettings

    known = {f.name for f in fields(FilterSettings)}
    out: dict[str, Any] = {}
    for part in name.split("+")[1:]:
        key, eq, text = part.partition("=")
        if not eq or not key:
            raise ValueError(f"filter variant {name!r}: {part!r} is not SETTING=VALUE")
        if key not in known:
            raise ValueError(f"filter variant {name!r}: {key!r} is not a safety-filter setting "
                             f"(FilterSettings has {sorted(known)})")
        try:
            out[key] = json.loads(text)
        except ValueError:
            out[key] = text
    return out


def run_cell_episode(cell: Cell) -> dict[str, Any]:
    """One episode of ``cell``: a JSON-able record (with the failure time for survival plots)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401  (registers the ids)

    from ..agents import make_agent
    from ..evaluation import run_episode
    from ..wrappers import GraspSafetyFilter

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    from ..registration import VERSIONS

    agent, agent_kw, env_kw = POLICIES[cell.policy]
    env = gym.make(f"BlindGrasp/{cell.hand}-SetPoint-v{VERSIONS[cell.hand]}", randomize=True,
                   horizon_s=cell.horizon_s, **env_kw)
    if agent == "sac-init":
        policy = _UntrainedSAC(env)
    elif agent == "nan":
        if cell.filter == "none":
            raise ValueError("the 'nan' policy runs only with a filter (it tests the fallback)")
        policy = _NaNPolicy(env)
    else:
        policy = make_agent(agent, env, **agent_kw)
    fkw = _filter_kwargs(cell.filter, cell.hand)
    wrapped = GraspSafetyFilter(env, **fkw) if fkw is not None else env
    r = run_episode(wrapped, policy, seed=cell.seed, keep_trace=False)
    # the share of steps whose nominal the filter's backup controller drove (0 without one)
    stats = wrapped.filter.stats if fkw is not None else None
    backup_share = stats["backup_steps"] / max(1, stats["steps"]) if stats else 0.0
    # the share of steps on which each of its triggers fired
    triggers = {k: stats[f"backup_by_{k}"] / max(1, stats["steps"])
                for k in ("location", "infeasible", "release")} if stats else {}
    env.close()
    return {"hand": cell.hand, "policy": cell.policy, "filter": cell.filter, "seed": cell.seed,
            "horizon_s": cell.horizon_s, "success": r.success, "failure": r.failure,
            "failure_time": r.failure_time, "steps": r.steps, "cost_steps": r.cost_steps,
            "violation_fraction": r.cost_steps / max(1, r.steps),
            "final_pos_error": r.final_pos_error, "final_ori_error": r.final_ori_error,
            "mean_correction": r.mean_correction, "mean_nominal_torque": r.mean_nominal_torque,
            "interventions": r.interventions, "fallbacks": r.fallbacks,
            "backup_share": backup_share, "backup_triggers": triggers,
            "filter_us_per_step": r.filter_us_per_step}


def run_grid(hands: Iterable[str], policies: Iterable[str], filters: Iterable[str],
             episodes: int, horizon_s: float, seed0: int, workers: int = 1,
             progress: bool = True) -> list[dict[str, Any]]:
    """Every (hand, policy, filter) cell for seeds ``seed0 … seed0 + episodes − 1``."""
    for p in policies:
        if p not in POLICIES:
            raise ValueError(f"unknown policy {p!r}; choose from {sorted(POLICIES)}")
    cells = [Cell(h, p, f, seed0 + k, float(horizon_s))
             for h in hands for p in policies for f in filters for k in range(episodes)]
    for f in set(filters):
        _filter_kwargs(f, "HandModel1")          # validate the names before any work
    from ..parallel import map_in_order

    return map_in_order(run_cell_episode, cells, workers, desc="episodes",
                        progress=progress)


def summarise(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (hand, policy, filter): failure rate, violation fraction, corrections."""
    groups: dict[tuple, list] = {}
    for r in records:
        groups.setdefault((r["hand"], r["policy"], r["filter"]), []).append(r)
    rows = []
    for (hand, policy, flt), rs in groups.items():
        steps = sum(r["steps"] for r in rs)
        reasons: dict[str, int] = {}
        for r in rs:
            if r["failure"]:
                reasons[r["failure"]] = reasons.get(r["failure"], 0) + 1
        nom = np.mean([r["mean_nominal_torque"] for r in rs])
        corr = np.mean([r["mean_correction"] for r in rs])
        rows.append({
            "hand": hand, "policy": policy, "filter": flt, "episodes": len(rs),
            "failure_rate": float(np.mean([not r["success"] for r in rs])),
            "violation_fraction": sum(r["cost_steps"] for r in rs) / max(1, steps),
            "mean_correction": float(corr), "mean_nominal_torque": float(nom),
            "correction_ratio": float(corr / nom) if nom > 0 else math.nan,
            "fallbacks": float(np.mean([r["fallbacks"] for r in rs])),
            "backup_share": float(np.mean([r.get("backup_share", 0.0) for r in rs])),
            "final_pos_error": float(np.mean([r["final_pos_error"] for r in rs])),
            "final_ori_error": float(np.mean([r["final_ori_error"] for r in rs])),
            "failures": reasons,
        })
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'hand':11s} {'policy':16s} {'filter':26s} {'fail':>6s} {'viol':>7s} "
             f"{'corr/|u_nom|':>12s} {'fallbk':>7s} {'backup':>6s}  failures"]
    for r in rows:
        ratio = "-" if r["filter"] == "none" or not math.isfinite(r["correction_ratio"]) \
            else f"{r['correction_ratio']:.3f}"
        fails = ", ".join(f"{k}×{v}" for k, v in sorted(r["failures"].items())) or "-"
        backup = "-" if r["filter"] == "none" else f"{r.get('backup_share', 0.0):.1%}"
        lines.append(f"{r['hand']:11s} {r['policy']:16s} {r['filter']:26s} "
                     f"{r['failure_rate']:6.0%} {r['violation_fraction']:7.2%} {ratio:>12s} "
                     f"{r['fallbacks']:7.1f} {backup:>6s}  {fails}")
    return "\n".join(lines)


def plot_survival(records: list[dict[str, Any]], path: str, filters=("none", "robust")) -> None:
    """Grasps kept over time: the share of episodes still holding at each time. One column per
    hand, one row per filter configuration (``filters``, in that order), one colour per policy.
    Earlier policies are drawn wider, so lines that lie on top of one another (a filter that
    keeps every grasp of several policies) stay visible as nested stripes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hands = list(dict.fromkeys(r["hand"] for r in records))
    policies = list(dict.fromkeys(r["policy"] for r in records))
    filters = [f for f in filters if any(r["filter"] == f for r in records)]
    fig, axes = plt.subplots(len(filters), len(hands), figsize=(4.6 * len(hands),
                                                                  2.6 * len(filters) + 0.8),
                             squeeze=False, sharex=True, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for row, flt in enumerate(filters):
        for col, hand in enumerate(hands):
            ax = axes[row][col]
            for k, pol in enumerate(policies):
                rs = [r for r in records if r["hand"] == hand and r["policy"] == pol
                      and r["filter"] == flt]
                if not rs:
                    continue
                T = rs[0]["horizon_s"]
                t = np.linspace(0, T, 301)
                ft = np.array([r["failure_time"] if r["failure_time"] is not None else np.inf
                               for r in rs])
                kept = (ft[None, :] > t[:, None]).mean(axis=1)
                ax.plot(t, 100 * kept, color=colours[k % len(colours)], alpha=0.9,
                        lw=1.2 + 1.1 * (len(policies) - 1 - k),
                        label=pol if row == 0 and col == 0 else None)
            if row == 0:
                ax.set_title(hand)
            if col == 0:
                label = "no filter" if flt == "none" else f"{flt} filter"
                ax.set_ylabel(f"{label}\ngrasps kept (%)")
            if row == len(filters) - 1:
                ax.set_xlabel("time (s)")
            ax.set_ylim(-4, 104)
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07 if len(filters) > 1 else 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
