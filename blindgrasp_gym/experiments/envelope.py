"""Where does each controller keep the grasp? A map over object mass × set-point size.

``blindgrasp reproduce envelope --hand H --agent A`` runs one set-point episode per cell of two
grids — object mass × translation size and object mass × rotation size — for every controller
and contact mode (``"physical"``: MuJoCo's frictional contacts; ``"ideal"``: Assumption 4.3's
rolling without slip or separation). A cell is *held* (no failure for the whole horizon; its
value is the final error relative to the set-point size, 0 = reached, 1 = where it started) or
*lost* (with the failure kind and time).

The setting is §4.4.1's where the hand has one: on ``Allegro10x`` the 2.0 × 0.34 × 0.34 m box
(``box_200x034x034``, grasp centred on its centre of mass), τ_e = −0.1 q̇ and translations along
§4.4.1's direction (0, −0.1, −0.2)/‖·‖ (size 1 × 0.224 m is §4.4.1's Δr). The other hands hold
their default object, masses scaled by its mass and sizes by the hand's length scale. Rotations
are about the z axis. Every episode is seed 0; the cells are independent, so ``workers > 1``
(a spawn pool) gives the same cells as a serial run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["AXES", "CONTACTS", "FAILURE_INITIALS", "REACHED_RATIO", "EnvelopeCell",
           "EnvelopeConfig", "envelope_setting", "default_grid", "envelope_config", "run_cell",
           "run_envelope", "run_config", "save_envelope", "plot_envelope", "format_envelope"]

AXES = ("translation", "rotation")
CONTACTS = ("physical", "ideal")
#: §4.4.1's set-point translation Δp = (0, −0.1, −0.2) m: the direction and the unit size
SETPOINT_TRANSLATION = (0.0, -0.1, -0.2)
TRANSLATION_UNIT = float(np.linalg.norm(SETPOINT_TRANSLATION))          # 0.224 m
ROTATION_AXIS = (0.0, 0.0, 1.0)
#: default grids: masses as multiples of the hand's reference mass (Allegro10x: the §4.4.1
#: box's 0.5 kg, so 0.1 … 1.0 kg), translations as multiples of 0.224 m × the length scale
MASS_FACTORS = (0.2, 0.5, 1.0, 1.5, 2.0)
TRANSLATION_FACTORS = (0.25, 0.5, 1.0, 1.5, 2.0)
ROTATIONS = (0.1, 0.2, 0.4, 0.6, 0.8)
#: a held cell whose final error is below this fraction of its set-point size "reached" it
REACHED_RATIO = 0.1
#: the letter a lost cell is marked with in the plot and the text table
FAILURE_INITIALS = {"contact_lost": "C", "off_fingertip": "O", "dropped": "D",
                    "unstable": "U", "no_grasp": "N"}


@dataclass(frozen=True)
class EnvelopeCell:
    hand: str
    agent: str
    contact: str        # "physical" or "ideal"
    axis: str           # "translation" or "rotation"
    mass: float         # kg
    size: float         # m (translation) or rad (rotation)
    horizon_s: float


def envelope_setting(hand: str) -> dict[str, Any]:
    """The env id, the fixed env keyword arguments and the reference mass (kg) and length
    scale of ``hand``'s envelope."""
    from ..models.hands import hand_spec
    from ..models.objects import object_spec
    from ..registration import HANDS, VERSIONS

    if hand not in HANDS:
        raise ValueError(f"unknown hand {hand!r}; choose from {list(HANDS)}")
    spec = hand_spec(hand)
    if hand == "Allegro10x":       # §4.4.1: the 2.0 × 0.34 × 0.34 m box, τ_e = −0.1 q̇
        env_kwargs: dict[str, Any] = {"object": "box_200x034x034", "joint_damping": 0.1}
    else:
        env_kwargs = {"object": spec.default_object}
    return {"env_id": f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", "env_kwargs": env_kwargs,
            "reference_mass": float(object_spec(env_kwargs["object"]).mass),
            "length_scale": float(spec.length_scale)}


def default_grid(hand: str) -> tuple[list[float], list[float], list[float]]:
    """The default masses (kg), translation sizes (m) and rotation sizes (rad) of ``hand``."""
    s = envelope_setting(hand)
    masses = [round(f * s["reference_mass"], 6) for f in MASS_FACTORS]
    translations = [f * TRANSLATION_UNIT * s["length_scale"] for f in TRANSLATION_FACTORS]
    return masses, translations, list(ROTATIONS)


def _delta_r(axis: str, size: float) -> list[float]:
    if axis == "translation":
        d = np.asarray(SETPOINT_TRANSLATION) / TRANSLATION_UNIT * size
        return [float(v) for v in d] + [0.0, 0.0, 0.0]
    return [0.0, 0.0, 0.0] + [float(v) * size for v in ROTATION_AXIS]


def run_cell(cell: EnvelopeCell) -> dict[str, Any]:
    """One seeded episode of ``cell``: a JSON-able record."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401  (registers the ids)

    from ..agents import make_agent
    from ..evaluation import run_episode

    t0 = time.perf_counter()
    s = envelope_setting(cell.hand)
    delta_r = _delta_r(cell.axis, cell.size)
    rec: dict[str, Any] = {"contact": cell.contact, "axis": cell.axis, "mass": cell.mass,
                           "size": cell.size, "delta_r": delta_r}
    env = gym.make(s["env_id"], **s["env_kwargs"], object_mass=cell.mass, delta_r=delta_r,
                   horizon_s=cell.horizon_s, contact=cell.contact)
    try:
        r = run_episode(env, make_agent(cell.agent, env), seed=0, keep_trace=False)
    except RuntimeError as exc:              # no grasp of this object settles at reset
        rec.update(held=False, failure="no_grasp", failure_time=0.0, final_pos_error=None,
                   final_ori_error=None, error_ratio=None, steps=0, cost_steps=0,
                   max_required_friction=None, note=str(exc))
    else:
        err = r.final_pos_error if cell.axis == "translation" else r.final_ori_error
        rec.update(held=bool(r.success), failure=r.failure, failure_time=r.failure_time,
                   final_pos_error=r.final_pos_error, final_ori_error=r.final_ori_error,
                   error_ratio=float(err / cell.size), steps=r.steps, cost_steps=r.cost_steps,
                   max_required_friction=r.max_required_friction)
    finally:
        env.close()
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def _check_grid(name: str, values: Sequence[float], unit: str) -> list[float]:
    out = [float(v) for v in values]
    if not out:
        raise ValueError(f"{name}: give at least one value")
    bad = [v for v in out if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"{name} must be positive numbers of {unit}, got {bad}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has repeated values: {out}")
    return out


@dataclass(frozen=True)
class EnvelopeConfig:
    """A checked envelope setting (:func:`envelope_config`)."""

    hand: str
    agents: tuple[str, ...]
    masses: tuple[float, ...]
    grids: dict[str, tuple[float, ...]]     # axis → sizes; an axis left out has no map
    contacts: tuple[str, ...]
    horizon_s: float
    workers: int


def envelope_config(hand: str, agents: Iterable[str], masses: Sequence[float] | None = None,
                    translations: Sequence[float] | None = None,
                    rotations: Sequence[float] | None = None,
                    contacts: Sequence[str] = CONTACTS, horizon_s: float = 15.0,
                    workers: int = 1) -> EnvelopeConfig:
    """Check a setting (ValueError with the reason); ``None`` grids take
    :func:`default_grid`, an empty ``translations`` or ``rotations`` skips that map."""
    from ..agents import agent_names

    agents = [str(a) for a in agents]
    envelope_setting(hand)                   # the hand's name
    d_m, d_t, d_r = default_grid(hand)
    masses = _check_grid("masses", d_m if masses is None else masses, "kg")
    raw = {"translation": d_t if translations is None else list(translations),
           "rotation": d_r if rotations is None else list(rotations)}
    grids = {k: tuple(_check_grid(f"{k}s", v, "m" if k == "translation" else "rad"))
             for k, v in raw.items() if len(v)}
    if not grids:
        raise ValueError("no set-point sizes: give translations or rotations")
    if not agents:
        raise ValueError("give at least one agent")
    bad = [a for a in agents if a not in agent_names()]
    if bad:
        raise ValueError(f"unknown agent(s) {bad}; choose from {agent_names()}")
    if len(set(agents)) != len(agents):
        raise ValueError(f"agents repeated: {agents}")
    contacts = [str(c) for c in contacts]
    bad = [c for c in contacts if c not in CONTACTS]
    if bad or not contacts or len(set(contacts)) != len(contacts):
        raise ValueError(f"bad contact mode(s) {contacts}; choose from {list(CONTACTS)}")
    try:
        horizon_s = float(horizon_s)
    except (TypeError, ValueError):
        raise ValueError(f"horizon_s must be a number of seconds, got {horizon_s!r}") from None
    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"horizon_s must be a positive number of seconds, got {horizon_s}")
    try:
        ok = int(workers) == workers and int(workers) >= 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return EnvelopeConfig(hand, tuple(agents), tuple(masses), grids, tuple(contacts),
                          horizon_s, int(workers))


def run_envelope(hand: str, agents: Iterable[str], masses: Sequence[float] | None = None,
                 translations: Sequence[float] | None = None,
                 rotations: Sequence[float] | None = None,
                 contacts: Sequence[str] = CONTACTS, horizon_s: float = 15.0, workers: int = 1,
                 progress: bool = True) -> dict[str, dict[str, Any]]:
    """Every cell for every agent: ``{agent: report}`` (see :func:`save_envelope`). The
    setting is checked by :func:`envelope_config` before any episode runs."""
    return run_config(envelope_config(hand, agents, masses, translations, rotations, contacts,
                                      horizon_s, workers), progress=progress)


def run_config(cfg: EnvelopeConfig, progress: bool = True,
               ray_address: str | None = None) -> dict[str, dict[str, Any]]:
    """:func:`run_envelope` of a checked setting; with ``ray_address`` the cells are Ray tasks on
    that cluster (:func:`blindgrasp_gym.parallel.map_in_order`), the same cells as serial."""
    setting = envelope_setting(cfg.hand)
    cells = [EnvelopeCell(cfg.hand, a, c, axis, m, size, cfg.horizon_s)
             for a in cfg.agents for c in cfg.contacts for axis, sizes in cfg.grids.items()
             for m in cfg.masses for size in sizes]
    from ..parallel import map_in_order

    t0 = time.perf_counter()
    records: list[dict[str, Any]] = map_in_order(run_cell, cells, cfg.workers,
                                                 desc=f"envelope {cfg.hand}", unit="cell",
                                                 progress=progress, ray_address=ray_address)
    elapsed = time.perf_counter() - t0
    grids = {k: list(v) for k, v in cfg.grids.items()}
    out = {}
    for a in cfg.agents:
        mine = [r for c, r in zip(cells, records) if c.agent == a]
        out[a] = {"hand": cfg.hand, "agent": a, "env_id": setting["env_id"],
                  "env_kwargs": setting["env_kwargs"], "seed": 0, "horizon_s": cfg.horizon_s,
                  "contacts": list(cfg.contacts), "masses": list(cfg.masses),
                  "translations": grids.get("translation", []),
                  "rotations": grids.get("rotation", []),
                  "translation_direction": [float(v) / TRANSLATION_UNIT
                                            for v in SETPOINT_TRANSLATION],
                  "rotation_axis": list(ROTATION_AXIS), "reached_ratio": REACHED_RATIO,
                  "cells": mine, "summary": _summary(mine, list(cfg.contacts), grids),
                  "timing": {"workers": cfg.workers, "elapsed_s_all_agents": elapsed,
                             "cell_wall_s": float(sum(r["wall_s"] for r in mine))}}
    return out


# ------------------------------------------------------------------ `blindgrasp reproduce envelope`
#: the reproduce sub-parser's flags that belong to the envelope (argparse dest names; a study
#: with any of them set is an error)
CLI_FLAGS = ("hand", "agent", "masses", "translations", "rotations", "contact")


def _float_list(text: str, flag: str) -> list[float]:
    """A comma-separated list of numbers; "none" is the empty list."""
    if text.strip().lower() == "none":
        return []
    try:
        out = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{flag} must be comma-separated numbers, got {text!r}") from None
    if not out:
        raise ValueError(f"{flag} must be comma-separated numbers, got {text!r}")
    return out


def config_from_args(args) -> EnvelopeConfig:
    """The checked setting of ``blindgrasp reproduce envelope``'s parsed flags (ValueError
    with a one-line reason)."""
    used = [f for f, v in (("--all", args.all), ("--no-controls", args.no_controls),
                           ("--max-episodes", args.max_episodes is not None)) if v]
    if used:
        raise ValueError(f"{', '.join(used)} apply to the studies, not to `reproduce envelope`")
    grids = {k: None if getattr(args, k) is None else _float_list(getattr(args, k), "--" + k)
             for k in ("masses", "translations", "rotations")}
    if grids["masses"] == []:
        raise ValueError("--masses: give at least one mass")
    workers = "1" if args.workers is None else str(args.workers)
    if not workers.strip().isdigit() or int(workers) < 1:
        raise ValueError(f"--workers must be a positive integer, got {workers!r}")
    agents = [a.strip() for a in (args.agent or "robust-pid").split(",") if a.strip()]
    contacts = [c.strip() for c in (args.contact or ",".join(CONTACTS)).split(",") if c.strip()]
    return envelope_config(args.hand or "Allegro10x", agents, grids["masses"],
                           grids["translations"], grids["rotations"], contacts,
                           15.0 if args.horizon_s is None else args.horizon_s, int(workers))


def run_from_config(cfg: EnvelopeConfig, out: str | Path, progress: bool = True,
                    ray_address: str | None = None) -> int:
    """Run, print the text maps and save every agent's files; the exit status."""
    for report in run_config(cfg, progress=progress, ray_address=ray_address).values():
        print(format_envelope(report))
        paths = save_envelope(report, out)
        print(f"saved {paths['json']}, {paths['csv'].name} and {paths['png'].name}")
    return 0


def _summary(cells: list[dict], contacts: list[str], grids: dict[str, list[float]]) -> dict:
    """Per contact mode and axis: cells held and reached, the largest mass held per size and
    the failure kinds."""
    out: dict[str, dict] = {}
    for c in contacts:
        out[c] = {}
        for axis, sizes in grids.items():
            mine = [r for r in cells if r["contact"] == c and r["axis"] == axis]
            held = [r for r in mine if r["held"]]
            fails: dict[str, int] = {}
            for r in mine:
                if not r["held"]:
                    fails[r["failure"]] = fails.get(r["failure"], 0) + 1
            out[c][axis] = {
                "cells": len(mine), "held": len(held),
                "reached": sum(r["error_ratio"] < REACHED_RATIO for r in held),
                "max_mass_held": {str(s): max((r["mass"] for r in held if r["size"] == s),
                                              default=None) for s in sizes},
                "failures": fails}
    return out


def _csv_rows(report: dict) -> list[dict]:
    rows = []
    for r in report["cells"]:
        rows.append({"hand": report["hand"], "agent": report["agent"],
                     "horizon_s": report["horizon_s"], "contact": r["contact"],
                     "axis": r["axis"], "mass": r["mass"], "size": r["size"],
                     "delta_r": " ".join(f"{v:.6g}" for v in r["delta_r"]),
                     "held": r["held"], "failure": r["failure"] or "",
                     "failure_time": "" if r["failure_time"] is None else r["failure_time"],
                     **{k: "" if r[k] is None else r[k]
                        for k in ("final_pos_error", "final_ori_error", "error_ratio")},
                     "steps": r["steps"], "cost_steps": r["cost_steps"],
                     "max_required_friction": ("" if r["max_required_friction"] is None
                                               else r["max_required_friction"]),
                     "wall_s": r["wall_s"]})
    return rows


def save_envelope(report: dict, out: str | Path) -> dict[str, Path]:
    """``OUT/envelope_<hand>_<agent>.json`` (the report), ``.csv`` (one row per cell) and
    ``.png`` (:func:`plot_envelope`)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"envelope_{report['hand']}_{report['agent']}"
    paths = {k: stem.with_suffix("." + k) for k in ("json", "csv", "png")}
    paths["json"].write_text(json.dumps(report, indent=2))
    rows = _csv_rows(report)
    with paths["csv"].open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_envelope(report, paths["png"])
    return paths


def _fmt_size(axis: str, s: float) -> str:
    return f"{s:.3g} m" if axis == "translation" else f"{s:.3g} rad"


def plot_envelope(report: dict, path: str | Path) -> None:
    """Rows = contact modes, columns = the translation / rotation maps; y = mass, x = size.
    Held cells are coloured by final error / set-point size (log scale, the value printed);
    lost cells are grey, hatched and marked ✗ with the failure's initial and time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    contacts = report["contacts"]
    axes_ = [a for a in AXES if report[a + "s"]]
    masses = report["masses"]
    norm = LogNorm(vmin=3e-3, vmax=3.0)
    cmap = plt.get_cmap("RdYlGn_r")
    fig, ax = plt.subplots(len(contacts), len(axes_), squeeze=False, layout="constrained",
                           figsize=(1.4 + 4.4 * len(axes_),
                                    0.8 + (1.3 + 0.5 * len(masses)) * len(contacts)))
    cells = {(r["contact"], r["axis"], r["mass"], r["size"]): r for r in report["cells"]}
    for i, c in enumerate(contacts):
        for j, axis in enumerate(axes_):
            a = ax[i][j]
            sizes = report[axis + "s"]
            for yi, m in enumerate(masses):
                for xi, s in enumerate(sizes):
                    r = cells[(c, axis, m, s)]
                    if r["held"]:
                        v = r["error_ratio"]
                        rgb = cmap(norm(np.clip(v, 1e-9, None)))
                        dark = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2] < 0.45
                        a.add_patch(Rectangle((xi - 0.5, yi - 0.5), 1, 1, edgecolor="white",
                                              lw=1.5, facecolor=rgb))
                        a.text(xi, yi, f"{v:.2g}", ha="center", va="center", fontsize=8,
                               color="white" if dark else "black")
                    else:
                        a.add_patch(Rectangle((xi - 0.5, yi - 0.5), 1, 1, facecolor="0.85",
                                              edgecolor="0.6", hatch="///", lw=0))
                        a.add_patch(Rectangle((xi - 0.5, yi - 0.5), 1, 1, fill=False,
                                              edgecolor="white", lw=1.5))
                        kind = FAILURE_INITIALS.get(r["failure"], "?")
                        a.text(xi, yi, f"✗{kind}\n{r['failure_time']:.2f}s", ha="center",
                               va="center", fontsize=7, color="0.1",
                               bbox=dict(facecolor="white", edgecolor="none", alpha=0.7,
                                         pad=0.6))
            a.set_xlim(-0.5, len(sizes) - 0.5)
            a.set_ylim(-0.5, len(masses) - 0.5)
            a.set_xticks(range(len(sizes)), [f"{s:.3g}" for s in sizes])
            a.set_yticks(range(len(masses)), [f"{m:g}" for m in masses])
            a.set_xlabel("translation size ‖Δp‖ [m]" if axis == "translation"
                         else "rotation about z [rad]")
            a.set_ylabel("object mass [kg]")
            sm = report["summary"][c][axis]
            a.set_title(f"{c} contact, {axis}: {sm['held']}/{sm['cells']} held, "
                        f"{sm['reached']} reached", fontsize=9.5)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=ax.ravel().tolist(), shrink=0.8, extend="both")
    cb.set_label("held: final error / set-point size")
    legend = ", ".join(f"{v} {k}" for k, v in FAILURE_INITIALS.items())
    fig.suptitle(f"{report['agent']} on {report['hand']}, {report['horizon_s']:g} s set point "
                 f"(seed {report['seed']}); reached: ratio < {REACHED_RATIO:g}\n"
                 f"✗ lost at the time shown — {legend}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_envelope(report: dict) -> str:
    """A text table per contact mode and axis: the error ratio of held cells, ✗ + the failure's
    initial for lost ones."""
    lines = [f"{report['agent']} on {report['hand']} ({report['horizon_s']:g} s):"]
    cells = {(r["contact"], r["axis"], r["mass"], r["size"]): r for r in report["cells"]}
    for c in report["contacts"]:
        for axis in AXES:
            sizes = report[axis + "s"]
            if not sizes:
                continue
            sm = report["summary"][c][axis]
            lines.append(f"  {c} contact, mass × {axis} ({sm['held']}/{sm['cells']} held, "
                         f"{sm['reached']} reached):")
            lines.append("    " + f"{'mass [kg]':>10} " + " ".join(
                f"{_fmt_size(axis, s):>10}" for s in sizes))
            for m in report["masses"]:
                row = []
                for s in sizes:
                    r = cells[(c, axis, m, s)]
                    row.append(f"{r['error_ratio']:.3g}" if r["held"]
                               else "✗" + FAILURE_INITIALS.get(r["failure"], "?"))
                lines.append("    " + f"{m:>10g} " + " ".join(f"{v:>10}" for v in row))
    return "\n".join(lines)
