"""The ``blindgrasp`` command."""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

from .distributed import with_ray_scope

__all__ = ["main"]

#: Said wherever a command loads a model folder: model.zip and vecnormalize.pkl are pickles.
TRUST_NOTE = ("loading a model folder unpickles model.zip and vecnormalize.pkl, which can run "
              "any code: load only model folders you trust")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``ArgumentDefaultsHelpFormatter`` that leaves out what says nothing: the default of an
    on/off flag, and a default of None (no value, or one set elsewhere)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.nargs == 0 or action.default is None:
            return action.help or ""
        return super()._get_help_string(action) or ""


def _make_policy(name: str, env, **kwargs):
    """A baseline agent by name, or a trained model with ``sb3:DIR`` / ``rllib:DIR``."""
    if name.startswith("sb3:"):
        from .training import load_sb3_agent
        from .training_rllib import saved_engine

        if saved_engine(name[4:]) == "rllib":
            raise ValueError(f"{name[4:]} was trained with --engine rllib: load it as "
                             f"rllib:{name[4:]}")
        return load_sb3_agent(name[4:], env)
    if name.startswith("rllib:"):
        from .training_rllib import load_rllib_agent

        return load_rllib_agent(name[6:], env)
    from .agents import make_agent

    return make_agent(name, env, **kwargs)


def _agents_help() -> str:
    """Every agent of the registry, and sb3:DIR, for the --agent help."""
    from .agents import agent_names

    return (", ".join(agent_names()) + ", or sb3:DIR / rllib:DIR for a model trained with "
            "--engine sb3 / rllib (" + TRUST_NOTE + "; an RLlib checkpoint is pickled too)")


def _folder_problem(p: Path) -> str | None:
    """Why ``p`` cannot be a folder this process writes into (None if it can; made, with its
    parents, if missing)."""
    if p.exists() and not p.is_dir():
        return f"{p} is a file, not a folder"
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create the folder {p}: {exc.strerror or exc}"
    if not os.access(p, os.W_OK | os.X_OK):
        return f"the folder {p} is not writable"
    return None


def _writable_folder(path: str | Path, flag: str) -> str | None:
    """None when the output folder ``path`` can be written into, else the error: checked before
    a run, so that the run does not fail at its end."""
    why = _folder_problem(Path(path))
    return None if why is None else f"{flag} {path}: {why}"


def _writable_file(path: str | Path, flag: str) -> str | None:
    """None when the output file ``path`` can be written (its folder made if missing), else the
    error."""
    p = Path(path)
    if p.is_dir():
        return f"{flag} {p} is a folder: give a file name"
    why = _folder_problem(p.parent)
    if why is None and p.exists() and not os.access(p, os.W_OK):
        why = "the file is not writable"
    return None if why is None else f"{flag} {p}: {why}"


def _check_positive(**values) -> str | None:
    """Why the first of ``flag=value`` that is not > 0 is refused (None if all are)."""
    for flag, value in values.items():
        if value is not None and not value > 0:
            return f"--{flag.replace('_', '-')} must be > 0, got {value}"
    return None


def _check_seed(seed: int) -> str | None:
    return None if seed >= 0 else f"--seed must be ≥ 0, got {seed}"


def _cmd_list(args: argparse.Namespace) -> int:
    from .registration import HARDWARE_ID, env_ids, legacy_env_ids

    for env_id in env_ids():
        print(env_id)
    print(f"{HARDWARE_ID}  (hardware: a real Allegro Hand over CAN; see `blindgrasp hardware`)")
    for env_id in legacy_env_ids():
        print(f"{env_id}  (legacy: the old behaviour, kept for old results; see "
              f"blindgrasp_gym.registration)")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    """Versions and the compiled kernels in use: what a bug report needs."""
    import platform
    from importlib import metadata

    import mujoco
    import numpy

    from .compiled import import_extension
    from .sensing.snapshot import load_kernel
    from .wrappers.cbf_rows import load_rows_kernel

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    print(f"blindgrasp-gym {version('blindgrasp-gym')}")
    print(f"python {platform.python_version()} ({platform.machine()}, {platform.system()})")
    print(f"mujoco {mujoco.__version__}, numpy {numpy.__version__}, "
          f"gymnasium {version('gymnasium')}, piqp {version('piqp')}")
    ok = True
    for label, (kernel, why) in (
            ("env step snapshot (_snapshot)", load_kernel()),
            ("safety-filter rows (_cbf_rows)", load_rows_kernel()),
            ("safety-filter QP solver (_gi_qp)", import_extension("_gi_qp")),
            ("safety-filter nominal terms (_tree_dynamics)", import_extension("_tree_dynamics")),
            ("safety-filter backup law (_robust_pid)", import_extension("_robust_pid"))):
        ok &= kernel is not None
        print(f"{label}: " + ("compiled" if kernel is not None else f"Python path — {why}"))
    return 0 if ok or not args.require_compiled else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401  (registers the ids)

    from .agents import SqueezeHoldPolicy
    from .progress import progress_bar

    why = (_check_positive(seconds=args.seconds, print_every=args.print_every)
           or _check_seed(args.seed) or _writable_folder(args.out, "--out"))
    if why:
        return _fail(why)
    try:
        env_kwargs = _parse_json(args.env_kwargs, "--env-kwargs")
        env = gym.make(args.env, **env_kwargs)
    except (gym.error.Error, ValueError, TypeError) as exc:
        return _fail(f"cannot make {args.env!r}: {exc}")
    base = env.unwrapped
    steps = int(round(args.seconds / base.control_dt))
    if steps < 1:
        env.close()
        return _fail(f"--seconds {args.seconds:g} is less than one control period "
                     f"({base.control_dt:g} s)")
    policy = SqueezeHoldPolicy(env, k_f=args.k_f)
    obs, info = env.reset(seed=args.seed)
    every = max(1, int(round(args.print_every / base.control_dt)))
    rows = []
    print(f"{args.env}: {base.hand.name} holding {info['object_name']} "
          f"({info['object_mass']:.3f} kg, mu={info['friction']:.2f}) with the centroid squeeze "
          f"(4.21), k_f={policy.k_f:g} N/m, for {args.seconds:g} s")
    print(f"{'t [s]':>7} {'|e_p| [m]':>10} {'|e_g| [rad]':>11} {'sag [m]':>9} "
          f"{'f_n [N]':>22} {'max beta':>8} {'cost':>4}")
    z0 = info["object_com"].copy()
    failure = None
    bar = progress_bar(range(steps), desc="demo", unit="step", leave=False,
                       disable=not args.progress)
    for k in bar:
        u, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(u)
        e = obs[base.obs_layout["e"]]
        fn = np.array([info["contact_forces"][i] @ info["contact_normals"][i]
                       for i in range(len(base.fingers))])
        row = {"t": info["time"], "e_p": float(np.linalg.norm(e[:3])),
               "e_gamma": float(np.linalg.norm(e[3:])),
               "sag": float(z0[2] - info["object_com"][2]),
               "max_beta": float(np.max(info["required_friction"])), "cost": info["cost"],
               "reward": float(reward)}
        for i, f in enumerate(base.fingers):
            row[f"f_n_{f}"] = float(fn[i])
            row[f"beta_{f}"] = float(info["required_friction"][i])
        rows.append(row)
        if (k + 1) % every == 0 or terminated or truncated:
            fns = " ".join(f"{v:6.2f}" for v in fn)
            bar.write(f"{row['t']:7.3f} {row['e_p']:10.4f} {row['e_gamma']:11.4f} "
                      f"{row['sag']:9.4f} {fns:>22} {row['max_beta']:8.3f} {int(row['cost']):4d}")
        if terminated or truncated:
            failure = info["failure"]
            break
    bar.close()
    env.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "demo.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    png = out / "demo.png"
    _plot_demo(rows, base.fingers, base.object_base.friction, png, args.env)
    summary = {"env": args.env, "steps": len(rows), "failure": failure,
               "final_sag_m": rows[-1]["sag"], "max_required_friction":
                   max(r["max_beta"] for r in rows), "cost_steps": int(sum(r["cost"] for r in rows))}
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"{'failure: ' + failure if failure else 'grasp held'}; "
          f"final sag {summary['final_sag_m']:.4f} m, max beta {summary['max_required_friction']:.3f}")
    print(f"saved {png}, {csv_path} and {out / 'demo.json'}")
    return 0


def _plot_demo(rows, fingers, mu, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t"] for r in rows])
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    ax[0].plot(t, [r["e_p"] for r in rows], label="‖e_p‖ [m]")
    ax[0].plot(t, [r["sag"] for r in rows], label="object sag [m]")
    ax[0].set_ylabel("m")
    ax[0].legend()
    ax[0].set_title(f"{title}: centroid squeeze (4.21)")
    for f in fingers:
        ax[1].plot(t, [r[f"f_n_{f}"] for r in rows], label=f)
        ax[2].plot(t, [r[f"beta_{f}"] for r in rows], label=f)
    ax[1].set_ylabel("normal force f_n [N]")
    ax[1].legend()
    ax[2].axhline(mu, color="k", ls="--", lw=1, label="μ")
    ax[2].set_ylabel("required friction\nβ_i = ‖f_t‖ / f_n (slips at μ)")
    ax[2].set_xlabel("t [s]")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _parse_json(text: str, flag: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} is not valid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{flag} must be a JSON object, got {text!r}")
    return value


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` for the command line: ``warning: MESSAGE`` on stderr."""
    print(f"warning: {message}", file=sys.stderr if file is None else file)


@with_ray_scope      # --ray: one Ray session for the command (blindgrasp_gym/distributed.py)
def _cmd_evaluate(args: argparse.Namespace) -> int:
    if args.video:       # before anything imports mujoco: the backend is chosen at its import
        from .rendering import choose_offscreen_backend
        from .video import VideoDependencyError, require_video

        try:
            require_video()
        except VideoDependencyError as exc:
            return _fail(f"--video: {exc}")
        choose_offscreen_backend()
    import gymnasium as gym

    import blindgrasp_gym  # noqa: F401  (registers the ids)

    from .agents import agent_names
    from .evaluation import run_episode, summarise
    from .parallel import map_in_order

    try:
        env_kwargs = _parse_json(args.env_kwargs, "--env-kwargs")
        agent_kwargs = _parse_json(args.agent_kwargs, "--agent-kwargs")
        filter_kwargs = _parse_json(args.filter_kwargs, "--filter-kwargs")
    except ValueError as exc:
        return _fail(str(exc))
    agents = [a.strip() for a in args.agent.split(",") if a.strip()]
    unknown = [a for a in agents
               if a not in agent_names() and not a.startswith(("sb3:", "rllib:"))]
    if unknown:
        return _fail(f"unknown agent(s) {unknown}; choose from {agent_names()}, sb3:DIR or "
                     "rllib:DIR")
    if not agents:
        return _fail("--agent names no agent")
    why = (_check_positive(episodes=args.episodes, max_steps=args.max_steps, workers=args.workers,
                           video_fps=args.video_fps, video_episodes=args.video_episodes)
           or _check_seed(args.seed)
           or (_writable_folder(args.out, "--out") if args.out else None)
           or (_writable_folder(args.video, "--video") if args.video else None)
           or (_writable_file(args.json, "--json") if args.json else None))
    if why:
        return _fail(why)
    if args.video and env_kwargs.get("render_mode", "rgb_array") != "rgb_array":
        return _fail(f"--video renders offscreen (render_mode 'rgb_array'); drop render_mode="
                     f"{env_kwargs['render_mode']!r} from --env-kwargs")
    make_kwargs = {**env_kwargs, "render_mode": "rgb_array"} if args.video else env_kwargs
    try:
        env = gym.make(args.env, **make_kwargs)
    except (gym.error.Error, ValueError, TypeError) as exc:
        return _fail(f"cannot make {args.env!r}: {exc}")
    if args.video:
        from .video import probe_render

        why = probe_render(env, args.seed)
        if why:
            env.close()
            return _fail(f"--video: {why}")
    if args.filter:
        from .wrappers import GraspSafetyFilter

        try:
            env = GraspSafetyFilter(env, **{"config": args.filter_config, **filter_kwargs})
        except (TypeError, ValueError) as exc:
            env.close()
            return _fail(f"cannot build the safety filter: {exc}")
    out = {"env": args.env, "env_kwargs": env_kwargs,
           "filter": {"config": args.filter_config, **filter_kwargs} if args.filter else None,
           "agents": {}}
    rows = []
    policies = {}
    for name in agents:      # every agent is built (every model loaded) before any episode runs
        try:
            policies[name] = _make_policy(name, env, **agent_kwargs)
        except (ValueError, TypeError, OSError, ImportError) as exc:
            env.close()
            return _fail(str(exc))
    recorder = None
    if args.video:
        from .video import EpisodeVideo, video_file, video_name

        if args.workers <= 1 and not getattr(args, "ray", None):   # else each worker records
            recorder = EpisodeVideo(env, args.video, fps=args.video_fps)
    videos: list[str] = []
    for name, policy in policies.items():
        seeds = [args.seed + ep for ep in range(args.episodes)]
        recorded = seeds[:args.video_episodes] if args.video else []
        if args.workers > 1 or args.ray:
            job = _EvalJob(args.env, env_kwargs, ({"config": args.filter_config, **filter_kwargs}
                                                  if args.filter else None),
                           name, agent_kwargs, args.max_steps,
                           video=(args.video, args.video_fps, recorded) if args.video else None)
            results = map_in_order(job, seeds, args.workers, desc=name, leave=False,
                                   progress=args.progress, ray_address=args.ray)
        else:
            def episode(sd: int, p=policy, name=name, recorded=recorded):
                if recorder is None or sd not in recorded:
                    return run_episode(env, p, sd, max_steps=args.max_steps)
                recorder.name = video_name(args.env, name, sd, args.filter)
                try:
                    return run_episode(recorder, p, sd, max_steps=args.max_steps)
                finally:
                    recorder.finish()

            results = map_in_order(episode, seeds, desc=name, leave=False,
                                   progress=args.progress)
        summary = summarise(results)
        out["agents"][name] = {"summary": summary, "episodes": [r.to_json() for r in results]}
        if args.video:
            paths = [video_file(args.video, video_name(args.env, name, sd, args.filter))
                     for sd in recorded]
            out["agents"][name]["videos"] = paths
            videos += paths
        rows.append((name, summary))
        if args.out:
            _plot_episode(results[0], name, Path(args.out), env.unwrapped)
    (env if recorder is None else recorder).close()
    _print_table(rows, filtered=args.filter)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2))
        print(f"saved {args.json}")
    if args.out:
        print(f"saved plots in {args.out}")
    if args.video:
        missing = [v for v in videos if not Path(v).is_file()]
        if missing:
            return _fail(f"--video: {len(missing)} of {len(videos)} videos were not written "
                         f"(first: {missing[0]})")
        print(f"saved {len(videos)} video(s) in {args.video}")
    return 0


class _EvalJob:
    """One evaluate episode in a worker process: the env, filter and agent rebuilt from their
    arguments (a picklable description), so a pool's results equal the serial run's."""

    def __init__(self, env_id, env_kwargs, filter_kwargs, agent, agent_kwargs, max_steps,
                 video=None):
        self.args = (env_id, env_kwargs, filter_kwargs, agent, agent_kwargs, max_steps)
        #: (folder, fps, seeds to record) for --video: the worker renders and writes its files
        self.video = video

    def __call__(self, seed: int):
        record = self.video is not None and seed in self.video[2]
        if record:       # the parent chose MUJOCO_GL; a spawned worker inherits it
            from .rendering import choose_offscreen_backend

            choose_offscreen_backend()
        import gymnasium as gym

        import blindgrasp_gym  # noqa: F401  (registers the ids in the worker)

        from .evaluation import run_episode

        env_id, env_kwargs, filter_kwargs, agent, agent_kwargs, max_steps = self.args
        env = gym.make(env_id, **({**env_kwargs, "render_mode": "rgb_array"} if record
                                  else env_kwargs))
        if filter_kwargs is not None:
            from .wrappers import GraspSafetyFilter

            env = GraspSafetyFilter(env, **filter_kwargs)
        if record:
            from .video import EpisodeVideo, video_name

            env = EpisodeVideo(env, self.video[0], fps=self.video[1],
                               name=video_name(env_id, agent, seed, filter_kwargs is not None))
        try:
            return run_episode(env, _make_policy(agent, env, **agent_kwargs), seed,
                               max_steps=max_steps)
        finally:
            env.close()


def _print_table(rows, filtered: bool = False) -> None:
    head = (f"{'agent':<22} {'held':>5} {'reached':>7} {'|e_p| [m]':>10} {'|e_g| [rad]':>11} "
            f"{'rms e_p':>8} "
            f"{'settle [s]':>10} {'max beta':>8} {'mu':>5} {'cost':>6} {'sat':>5} "
            f"{'us/step':>8}  failures")
    print(head)
    print("held: the grasp kept for the whole run; reached: held and, at the end, within "
          "0.08 L m and 0.06 rad of the reference (§4.4.2's tolerances, L the hand's length scale)")
    for name, s in rows:
        settle = f"{s['settling_time']:.2f}" if s["settling_time"] is not None else "-"
        fails = ", ".join(f"{k}×{v}" for k, v in s["failures"].items()) or "-"
        print(f"{name:<22} {s['success_rate']:>5.2f} {s['reached_rate']:>7.2f} "
              f"{s['final_pos_error']:>10.4f} "
              f"{s['final_ori_error']:>11.4f} {s['rms_pos_error']:>8.4f} {settle:>10} {s['max_required_friction']:>8.3f} "
              f"{s['friction']:>5.2f} {s['cost_steps']:>6.0f} {s['saturation_fraction']:>5.2f} "
              f"{s['compute_us_per_step']:>8.0f}  {fails}"
              + (f"  | interventions {s['interventions']:.0f}, fallbacks {s['fallbacks']:.0f}, "
                 f"filter {s['filter_us_per_step']:.0f} us/step" if filtered else ""))


def _plot_episode(result, name: str, out: Path, base) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    tr = result.trace
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    ax[0].plot(tr["t"], tr["e_p"], label="‖e_p‖ [m]")
    ax[0].plot(tr["t"], tr["e_gamma"], label="‖e_γ‖ [rad]")
    ax[0].set_ylabel("error to the reference")
    ax[0].legend()
    ax[0].set_title(f"{name} (seed {result.seed})"
                    + (f": {result.failure} at {result.failure_time:.2f} s" if result.failure
                       else ""))
    if len(tr["torque"]):
        torque = np.asarray(tr["torque"])
        t = tr["t"][:len(torque)]
        k = 0
        for i, f in enumerate(base.hand.fingers):        # one colour per finger, joints dashed
            for j in range(len(f.joints)):
                ax[1].plot(t, torque[:, k], color=f"C{i}", ls=("-", "--", ":", "-.")[j % 4],
                           lw=1, label=f.name if j == 0 else None)
                k += 1
        ax[1].legend(fontsize=7, ncol=4, title="finger (joint 0 solid, 1 dashed, 2 dotted, "
                     "3 dash-dot)", title_fontsize=7)
    ax[1].set_ylabel(f"applied torque [N·m]\n(limit ±{base.u_max:g})")
    for i, f in enumerate(base.fingers):
        ax[2].plot(tr["t"][:len(tr["beta"])], tr["beta"][:, i], label=f)
    ax[2].axhline(result.friction, color="k", ls="--", lw=1, label="μ")
    ax[2].set_ylabel("required friction\nβ_i = ‖f_t‖ / f_n (slips at μ)")
    ax[2].set_xlabel("t [s]")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=110)
    plt.close(fig)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .distributed import LOCAL
    from .experiments import STUDIES

    if args.study is None and args.ray in (*STUDIES, "envelope"):
        # `reproduce --ray ch5-slip`: argparse gave the study to --ray's optional ADDRESS
        args.study, args.ray = args.ray, LOCAL
    return _reproduce(args)


@with_ray_scope      # --ray: one Ray session for every study of the command
def _reproduce(args: argparse.Namespace) -> int:
    from .experiments import STUDIES, envelope, run_study

    if args.study != "envelope":
        used = ["--" + f for f in envelope.CLI_FLAGS if getattr(args, f, None) is not None]
        if used:
            return _fail(f"{', '.join(used)} apply only to `blindgrasp reproduce envelope`")
    if args.list or not (args.study or args.all):
        for name, st in STUDIES.items():
            print(f"{name:<16} {st.section:<22} {st.description}")
        return 0
    if args.study == "envelope":          # not a study: the mass × set-point map
        try:
            config = envelope.config_from_args(args)
        except ValueError as exc:
            return _fail(str(exc))
        return envelope.run_from_config(config, Path(args.out), progress=args.progress,
                                        ray_address=args.ray)
    names = list(STUDIES) if args.all else [args.study]
    if args.study and args.study not in STUDIES:
        return _fail(f"unknown study {args.study!r}; see `blindgrasp reproduce --list`")
    workers = "1" if args.workers is None else str(args.workers).strip()
    if not workers.isdigit() or int(workers) < 1:
        return _fail(f"--workers must be a positive integer, got {args.workers!r}")
    why = (_check_positive(horizon_s=args.horizon_s, max_episodes=args.max_episodes)
           or _writable_folder(args.out, "--out"))
    if why:
        return _fail(why)
    held = total = vacuous = 0
    for name in names:
        report = run_study(name, Path(args.out), progress=args.progress,
                           horizon_s=args.horizon_s, max_episodes=args.max_episodes,
                           controls=not args.no_controls, workers=int(workers),
                           ray_address=args.ray)
        print(f"{report['study']} ({report['section']}, {report['contact']} contact): "
              f"{report['description']}")
        for c in report["claims"]:
            note = ("" if not c.get("control_holds") else
                    "  — a control satisfies it too: no evidence")
            print(f"  [{'holds' if c['holds'] else 'FAILS'}] {c['claim']}{note}\n"
                  f"          {c['evidence']}")
            total += 1
            held += bool(c["holds"]) and not c.get("control_holds", False)
            vacuous += bool(c.get("control_holds", False))
        if report.get("physical"):
            ph = report["physical"]["claims"]
            print(f"  physical contact beside it: {sum(c['holds'] for c in ph)}/{len(ph)} "
                  "claims hold — " + "; ".join(
                      f"{'holds' if c['holds'] else 'FAILS'}: {c['claim'][:60]}" for c in ph))
        print(f"saved {Path(args.out) / (name + '.json')} and {name}.png")
    print(f"{held}/{total} claims hold" + (f" ({vacuous} also hold for a control and do not "
                                           "count)" if vacuous else ""))
    return 0


def _add_ray_argument(s: argparse.ArgumentParser, what: str) -> None:
    """``--ray [ADDRESS]`` of ``evaluate`` and ``reproduce``."""
    s.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help=f"run the {what} as tasks on a Ray cluster, with the serial run's "
                        "results in its order: at ADDRESS (HOST:PORT of `ray start --head`, or "
                        "auto) or, without one, on a Ray instance started on 127.0.0.1 for this "
                        "command (dashboard off) and stopped at its end; at most --workers at "
                        "once when it is > 1, else one per CPU of the cluster. Needs the "
                        "[distributed] extra: pip install -e \".[distributed]\" "
                        "(docs/scaling.md)")


def _hardware_check(args: argparse.Namespace, options: dict) -> int:
    """`hardware check`: ask the device for its info and serial frames, print them."""
    import time

    from .hardware import protocol as P
    from .hardware.bus import from_message, open_bus, to_message

    try:
        bus = open_bus(args.interface, args.channel, **options)
    except Exception as exc:  # noqa: BLE001 - any bus problem is reported the same way
        return _fail(f"cannot open {args.interface}:{args.channel}: {exc}")
    try:
        bus.send(to_message(P.info_request(args.device_id)))
        bus.send(to_message(P.serial_request(args.device_id)))
        got: dict = {}
        deadline = time.time() + 1.0
        while time.time() < deadline and len(got) < 2:
            m = bus.recv(0.1)
            if m is None or m.is_remote_frame:
                continue
            try:
                kind = P.decode(from_message(m))
            except P.ProtocolError:
                continue
            if kind[0] in ("info", "serial"):
                got[kind[0]] = kind[1]
    finally:
        bus.shutdown()
    if "info" not in got:
        return _fail(f"no reply from device {args.device_id} on {args.interface}:"
                     f"{args.channel}: check power, wiring, bitrate (1 Mbit/s) and device id")
    info = got["info"]
    print(f"hardware {info.hardware_version:#06x}, firmware {info.firmware_version:#06x}, "
          f"{'left' if info.left_hand else 'right'} hand, {info.temperature_c} °C, "
          f"status {P.decode_status(info.status, args.status_convention)}, "
          f"serial {got.get('serial', '?')}")
    return 0


def _cmd_hardware(args: argparse.Namespace) -> int:
    import contextlib

    from .hardware.bus import socketcand_options

    socketcand = args.interface == "socketcand"
    # python-can's socketcand client needs host and port; the env opens its bus from interface
    # and channel alone, so they go through python-can's runtime configuration.
    options = socketcand_options(args.host, args.port) if socketcand else {}
    if args.action == "sim-device":
        import signal
        import threading

        from .hardware.sim_device import SimulatedAllegro

        try:
            dev = SimulatedAllegro(interface=args.interface, channel=args.channel,
                                   device_id=args.device_id, host=args.host, port=args.port,
                                   pacing=args.pacing, spin_s=args.spin_us * 1e-6,
                                   log=lambda text: print(text, flush=True))
        except (ValueError, OSError) as exc:
            return _fail(f"cannot serve the simulated Allegro: {exc}")
        stop = threading.Event()
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
        dev.start()
        where = (f"socketcand {dev.address[0]}:{dev.address[1]} channel {args.channel}"
                 if socketcand else f"{args.interface}:{args.channel}")
        print(f"simulated Allegro on {where} (device {args.device_id}, {args.pacing} pacing); "
              "Ctrl-C to stop", flush=True)
        try:
            while not stop.wait(0.1) and dev.running:
                pass
        except KeyboardInterrupt:
            pass
        finally:
            dev.stop()
            signal.signal(signal.SIGTERM, previous)
        return 0
    device = None
    if args.sim_device:
        from .hardware.sim_device import SimulatedAllegro

        try:
            device = SimulatedAllegro(interface=args.interface, channel=args.channel,
                                      device_id=args.device_id, host=args.host, port=args.port,
                                      pacing=args.pacing, spin_s=args.spin_us * 1e-6).start()
        except (ValueError, OSError) as exc:
            return _fail(f"cannot serve the simulated Allegro: {exc}")
        if socketcand:
            options = socketcand_options(*device.address)
    if args.action == "check":
        try:
            return _hardware_check(args, options)
        finally:
            if device is not None:
                device.stop()
    # run
    from .envs.allegro_hardware import AllegroHardwareEnv, HardwareFault
    from .wrappers import GraspSafetyFilter

    wait = args.wait if args.wait == "key" else float(args.wait)
    if wait == "key" and not sys.stdin.isatty():
        if device is not None:
            device.stop()
        return _fail("--wait key needs a terminal to press Enter in (stdin is not one); "
                     "pass --wait SECONDS to wait that long for the object instead")
    env = AllegroHardwareEnv(interface=args.interface, channel=args.channel,
                             device_id=args.device_id, wait_for_object=wait,
                             horizon_s=args.duration, bus_kwargs=options or None)
    try:
        filter_kwargs = _parse_json(args.filter_kwargs, "--filter-kwargs")
        wrapped = (GraspSafetyFilter(env, **{"config": args.filter_config, **filter_kwargs})
                   if args.filter else env)
    except (TypeError, ValueError) as exc:
        env.close()
        if device is not None:
            device.stop()
        return _fail(f"cannot build the safety filter: {exc}")
    rows = []                  # log rows, built only with --log (off the 3 ms path otherwise)
    periods = 0
    config = contextlib.ExitStack()
    try:
        policy = _make_policy(args.agent, env)
    except (ImportError, ValueError, TypeError) as exc:
        env.close()
        if device is not None:
            device.stop()
        return _fail(f"cannot make the policy {args.agent!r}: {exc}")
    try:
        obs, info = wrapped.reset(seed=0)
        while True:
            u, _ = policy.predict(obs)
            obs, _, term, trunc, info = wrapped.step(u)
            periods += 1
            if args.log:
                rows.append(_hardware_log_row(env, u, info))
            if term or trunc:
                break
    except KeyboardInterrupt:
        print("interrupted: zero torque, servo off")
        info = {"failure": "interrupted", "timing": env.timing}
    except HardwareFault as exc:
        env.close()
        if device is not None:
            device.stop()
        return _fail(f"{exc} (zero torque and servo off were sent)")
    finally:
        env.close()
        if device is not None:
            device.stop()
        config.close()
    if args.log and rows:
        with open(args.log, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        print(f"saved {args.log}")
    print(f"{periods} periods, failure: {info.get('failure')}, timing: {info.get('timing')}")
    return 0 if info.get("failure") is None else 1


def _add_filter_arguments(s, flag: bool = True) -> None:
    """--filter-config and --filter-kwargs (and --filter unless ``flag`` is False)."""
    from .wrappers.safety_filter import DEFAULT_CONFIG, FILTER_CONFIGS

    if flag:
        s.add_argument("--filter", action="store_true",
                       help="pass every action through the chapter-6 safety filter")
    s.add_argument("--filter-config", default=DEFAULT_CONFIG, choices=sorted(FILTER_CONFIGS),
                   help="named filter configuration (default %(default)r: the thesis "
                        "rows with the robustness ingredients; 'thesis': §6.5.2 / §6.5.3 as "
                        "published)")
    from .wrappers.safety_filter import FilterSettings

    names = [f for f in FilterSettings.__dataclass_fields__ if f != "config"]
    s.add_argument("--filter-kwargs", default="{}",
                   help=f"JSON settings over the configuration ({', '.join(names)}; "
                        f"docs/safety_filter.md says what each does)")


def _cmd_robustness(args: argparse.Namespace) -> int:
    """Hostile and thesis policies with and without the filter on randomised objects."""
    from .experiments.robustness import (POLICIES, format_table, plot_survival, run_grid,
                                         summarise)
    from .registration import HANDS

    hands = [h.strip() for h in args.hand.split(",") if h.strip()]
    policies = [x.strip() for x in args.policies.split(",") if x.strip()]
    filters = [x.strip() for x in args.filters.split(",") if x.strip()]
    bad = [h for h in hands if h not in HANDS]
    if bad:
        return _fail(f"unknown hand(s) {bad}; choose from {list(HANDS)}")
    bad = [x for x in policies if x not in POLICIES]
    if bad:
        return _fail(f"unknown policy(ies) {bad}; choose from {sorted(POLICIES)}")
    empty = [f for f, v in (("--hand", hands), ("--policies", policies), ("--filters", filters))
             if not v]
    why = ((f"{empty[0]} names nothing" if empty else None)
           or _check_positive(episodes=args.episodes, horizon_s=args.horizon_s,
                              workers=args.workers)
           or _check_seed(args.seed) or _writable_folder(args.out, "--out"))
    if why:
        return _fail(why)
    try:
        records = run_grid(hands, policies, filters, args.episodes, args.horizon_s, args.seed,
                           workers=args.workers, progress=args.progress)
    except ValueError as exc:
        return _fail(str(exc))
    rows = summarise(records)
    print(format_table(rows))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "robustness.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    (out / "robustness.json").write_text(json.dumps({"summary": rows, "episodes": records},
                                                    indent=2))
    plot_survival(records, str(out / "survival.png"), filters=filters)
    print(f"saved {out}/robustness.csv, robustness.json and survival.png (grasps kept over time)")
    return 0


def _hardware_log_row(env, u_policy, info: dict) -> dict:
    """One CSV row of `hardware run --log`: time, q, q̇ (the loop's estimate), the policy's
    torque and the torque sent, the loop timing and the filter report."""
    sf = info.get("safety_filter") or {}
    sent = sf.get("u", u_policy)
    t = info.get("timing", {})
    return {"t": info["time"],
            **{f"q{j}": float(v) for j, v in enumerate(env.q)},
            **{f"qd{j}": float(v) for j, v in enumerate(env.qd)},
            **{f"u_nom{j}": float(v) for j, v in enumerate(u_policy)},
            **{f"u{j}": float(v) for j, v in enumerate(sent)},
            "periods": t.get("periods", 0), "deadline_misses": t.get("deadline_misses", 0),
            "max_period_s": t.get("max_period_s", 0.0),
            "filter_intervened": bool(sf.get("intervened", False)),
            "filter_fallback": bool(sf.get("fallback", False)),
            "filter_correction": float(sf.get("correction", 0.0)),
            "filter_status": sf.get("status", ""),
            "filter_solve_time_s": float(sf.get("solve_time_s", 0.0)),
            "filter_active": " ".join(sf.get("active", [])),
            "failure": info.get("failure") or ""}


def _cmd_train(args: argparse.Namespace) -> int:
    from .training import (TrainConfig, TrainingInterrupted, config_from_args,
                           load_config_file, resume_config, train)

    base = {}
    engine = args.engine
    try:
        for flag in ("env_kwargs", "filter_kwargs", "algo_kwargs"):
            if getattr(args, flag) is not None:
                setattr(args, flag, _parse_json(getattr(args, flag), "--" + flag.replace("_", "-")))
        if args.resume is not None:
            if args.config:
                return _fail(f"--config with --resume: a resumed run takes its settings from "
                             f"{args.resume}/config.json; drop --config")
            from .training_rllib import saved_engine

            was = saved_engine(args.resume)
            if engine is not None and was is not None and engine != was:
                return _fail(f"--resume {args.resume} was trained with --engine {was}: pass "
                             f"--engine {was} or leave --engine out (got {engine})")
            engine = engine or was or "sb3"
            given = {k: v for k, v in vars(args).items()
                     if k in TrainConfig.__dataclass_fields__ and v is not None}
            if engine == "rllib":
                from .training_rllib import require_rllib_extra, resume_config_rllib

                require_rllib_extra()
                cfg = resume_config_rllib(args.resume, given)
            else:
                cfg = resume_config(args.resume, given)
        else:
            if args.config:
                base = load_config_file(args.config)
                file_engine = base.pop("engine", None)
                engine = engine or file_engine
            engine = engine or "sb3"
            if engine not in ("sb3", "rllib"):
                return _fail(f"unknown engine {engine!r}; choose sb3 or rllib")
            if engine == "rllib":
                from .training_rllib import require_rllib_extra

                require_rllib_extra()
                if args.algo is None and "algo" not in base:
                    args.algo = "ppo"       # RLlib's engine trains PPO (TrainConfig's: sac)
            cfg = config_from_args(args, base)
        if engine == "rllib":
            from .training_rllib import train_rllib, validate_rllib

            validate_rllib(cfg)
            train = train_rllib
        else:
            cfg.validate()
    except (ValueError, TypeError, OSError, ImportError) as exc:
        return _fail(str(exc))
    why = _writable_folder(cfg.out, "--out")
    if why:
        return _fail(why)
    import warnings

    try:
        with warnings.catch_warnings():      # a warning is one line, "warning: ...", on stderr
            warnings.showwarning = _show_warning
            final = train(cfg, progress=args.progress)
    except TrainingInterrupted as exc:
        print(str(exc), file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("training interrupted before it started: nothing to save", file=sys.stderr)
        return 130
    print(f"trained {cfg.algo}{' (RLlib)' if engine == 'rllib' else ''} for "
          f"{final['timesteps']} steps on {cfg.env}"
          f"{' with the safety filter' if cfg.safety_filter else ''}: evaluation success "
          f"{final['success_rate']:.2f}, mean episode {final['mean_steps']:.0f} steps, "
          f"violation steps during training {final['train_cost']:.0f}, filter interventions "
          f"{final['interventions']}, fallbacks {final['fallbacks']}, backup steps "
          f"{final.get('backup_steps', 0)}")
    saved = "" if engine == "rllib" else "model.zip, "
    print(f"saved {cfg.out}/{saved}config.json, eval.json, learning_curve.png and the "
          f"checkpoint {final['checkpoint']}")
    return 0


def add_train_arguments(s: argparse.ArgumentParser) -> None:
    """The flags of ``blindgrasp train``. Their argparse default is None (so that a --config
    file's values stand unless a flag is given); the help shows :class:`TrainConfig`'s."""
    from .training import ALGOS, TRAIN_ON, TrainConfig

    d = TrainConfig()

    def default(name: str) -> str:
        return f" (default: {getattr(d, name)})"

    s.add_argument("--config", default=None, help="YAML (.yaml/.yml) or JSON file of settings, "
                                                  "keys as the flags with _ (flags override it)")
    s.add_argument("--engine", default=None, choices=["sb3", "rllib"],
                   help="sb3: Stable-Baselines3 (default); rllib: Ray RLlib's PPO (new API "
                        "stack; --n-envs > 1 gives that many env runners; checkpoints are "
                        "RLlib's, the model loads as rllib:DIR; needs the [rllib] extra: pip "
                        "install -e \".[rllib]\", see docs/scaling.md)")
    s.add_argument("--env", default=None, help="environment id; see `blindgrasp list`"
                                               + default("env"))
    s.add_argument("--env-kwargs", default=None, help="JSON keyword arguments for the env")
    s.add_argument("--algo", default=None, help=" | ".join(ALGOS) + default("algo")
                   + "; --engine rllib: ppo only, its default")
    s.add_argument("--total-timesteps", type=int, default=None,
                   help="environment steps to train" + default("total_timesteps"))
    s.add_argument("--n-envs", type=int, default=None,
                   help="parallel envs (SubprocVecEnv > 1; --engine rllib: env runners, 1 "
                        "samples in the main process)" + default("n_envs"))
    s.add_argument("--safety-filter", action="store_true", default=None,
                   help="train with the chapter-6 filter in the loop")
    s.add_argument("--filter-kwargs", default=None, help="JSON settings of the filter")
    s.add_argument("--correction-penalty", type=float, default=None,
                   help="reward penalty per normalised filter correction"
                        + default("correction_penalty"))
    s.add_argument("--train-on", default=None, choices=list(TRAIN_ON),
                   help="with the filter: store the executed (filtered) action in the "
                        "transitions or the proposed one" + default("train_on"))
    s.add_argument("--no-tensorboard", dest="tensorboard", action="store_false", default=None,
                   help="log only to logs/progress.csv, not TensorBoard")
    s.add_argument("--residual", default=None, help="learn a residual on this agent, e.g. "
                                                    "robust-pid")
    s.add_argument("--residual-scale", type=float, default=None,
                   help="residual torque range as a fraction of u_max" + default("residual_scale"))
    s.add_argument("--seed", type=int, default=None, help="seed" + default("seed"))
    s.add_argument("--out", default=None, help="output folder" + default("out"))
    s.add_argument("--eval-every", type=int, default=None,
                   help="evaluate every this many steps" + default("eval_every"))
    s.add_argument("--checkpoint-every", type=int, default=None,
                   help="save a checkpoint (model, VecNormalize statistics, SAC/TD3 replay "
                        "buffer, step count) in checkpoints/step_<N>/ every this many steps; "
                        "also at the end and on Ctrl-C/SIGTERM (default: at each evaluation)")
    s.add_argument("--no-replay-buffer", dest="save_replay_buffer", action="store_false",
                   default=None, help="SAC/TD3: checkpoints without the replay buffer (it is "
                                      "large; only the newest checkpoint keeps one anyway)")
    s.add_argument("--eval-episodes", type=int, default=None,
                   help="episodes per evaluation" + default("eval_episodes"))
    s.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"],
                   help="PyTorch device; cuda without a CUDA device warns and runs on the CPU"
                        + default("device"))
    s.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR (its --out) from its newest complete "
                        "checkpoint, with the settings of DIR/config.json, up to "
                        "--total-timesteps in all; beside it only --total-timesteps, "
                        "--eval-every, --eval-episodes, --checkpoint-every, --no-replay-buffer, "
                        "--device, --no-tensorboard and --out may change (" + TRUST_NOTE + ")")
    s.add_argument("--algo-kwargs", default=None,
                   help="JSON keyword arguments for the algorithm (SB3's names, e.g. "
                        '\'{"learning_rate": 1e-4, "batch_size": 64}\'; --engine rllib: '
                        'PPOConfig.training\'s, e.g. \'{"lr": 1e-4, '
                        '"train_batch_size_per_learner": 512}\'; unknown keys are refused)')
    s.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress (a bar on a terminal, else a line every "
                        "$BLINDGRASP_PROGRESS_EVERY seconds, 30 by default)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="blindgrasp",
        description="blindgrasp-gym: tactile-based blind grasping environments (MuJoCo).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    fmt = {"formatter_class": _HelpFormatter}   # every sub-command below shows its defaults
    s = sub.add_parser("list", help="list the registered environment ids", **fmt)
    s.set_defaults(func=_cmd_list)
    s = sub.add_parser("info", help="print versions and whether the compiled kernels are in use",
                       **fmt)
    s.add_argument("--require-compiled", action="store_true",
                   help="exit 1 unless both C kernels are in use")
    s.set_defaults(func=_cmd_info)
    s = sub.add_parser("demo", help="hold an object with the centroid squeeze (4.21), print a "
                                    "per-step summary and save a plot/CSV", **fmt)
    s.add_argument("--env", default="BlindGrasp/HandModel1-SetPoint-v0",
                   help="environment id (default: %(default)s); see `blindgrasp list`")
    s.add_argument("--env-kwargs", default="{}", help="JSON keyword arguments for gymnasium.make")
    s.add_argument("--seconds", type=float, default=3.0, help="simulated seconds")
    s.add_argument("--k-f", type=float, default=None,
                   help="squeeze gain k_f in N/m (default: the hand's value)")
    s.add_argument("--seed", type=int, default=0, help="seed of the reset")
    s.add_argument("--print-every", type=float, default=0.25, help="seconds between rows")
    s.add_argument("--out", default="runs/demo", help="output folder (default: %(default)s)")
    s.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")
    s.set_defaults(func=_cmd_demo)
    # evaluate --video renders offscreen, and the agents' help below imports mujoco, which
    # fixes its OpenGL backend at import: on a headless Linux machine (GLFW cannot work there),
    # with MUJOCO_GL unset, choose EGL or OSMesa now (rendering.choose_offscreen_backend).
    from .rendering import choose_offscreen_backend

    choose_offscreen_backend()
    s = sub.add_parser("evaluate", help="run baseline policies and print a comparison table",
                       description="Run each agent for N seeded episodes; print success rate, "
                                   "final errors, settling time, failures, max required "
                                   "friction, constraint-violation steps, torque saturation "
                                   "and compute time per step.", **fmt)
    s.add_argument("--env", default="BlindGrasp/HandModel1-SetPoint-v0",
                   help="environment id; see `blindgrasp list`")
    s.add_argument("--env-kwargs", default="{}", help="JSON keyword arguments for gymnasium.make")
    s.add_argument("--agent", default="robust-pid",
                   help="agent name or comma-separated names: " + _agents_help())
    s.add_argument("--agent-kwargs", default="{}", help="JSON keyword arguments for the agent")
    s.add_argument("--episodes", type=int, default=1, help="seeded episodes per agent")
    s.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    s.add_argument("--workers", type=int, default=1,
                   help="processes for the episodes (a local spawn pool; the results equal the "
                        "serial run's, timings aside)")
    _add_ray_argument(s, "episodes")
    s.add_argument("--max-steps", type=int, default=None,
                   help="cap on steps per episode (default: the env's horizon)")
    _add_filter_arguments(s)
    s.add_argument("--out", default=None, help="folder for error/torque/β plots (PNG)")
    s.add_argument("--json", default=None, help="write per-episode results here")
    s.add_argument("--video", default=None, metavar="FOLDER",
                   help="write a video of each episode here, one per agent and seed, named "
                        "<task>_<agent>_<filtered|unfiltered>_seed<N>.mp4 (GIF where no ffmpeg "
                        "is found); rendered offscreen (EGL or OSMesa without a display), in "
                        "each worker with --workers or --ray (with a Ray cluster, on the node "
                        "that runs the episode: give a folder they share). Needs the [video] "
                        "extra: pip install -e \".[video]\"")
    s.add_argument("--video-fps", type=int, default=30,
                   help="frames per second of the videos: one frame every "
                        "round(1 / (fps · control_dt)) steps, so they play in real time")
    s.add_argument("--video-episodes", type=int, default=None,
                   help="record only the first N episodes of each agent (default: all)")
    s.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")
    s.set_defaults(func=_cmd_evaluate)
    s = sub.add_parser("robustness", help="hostile policies with and without the safety filter",
                       description="Run policies (default: the robust PID, random torques and "
                                   "the adversarial push-away) on randomised objects with and "
                                   "without the safety filter; print grasp failures and "
                                   "violation steps per cell, save robustness.{csv,json} and a "
                                   "plot of grasps kept over time.", **fmt)
    s.add_argument("--hand", default="HandModel1", help="hand or comma-separated hands")
    s.add_argument("--policies", default="robust-pid,random,push-away",
                   help="comma-separated: zero, random, random-0.3, push-away, sac-init, "
                        "robust-pid, robust-pid-hold, gfo-hold")
    s.add_argument("--filters", default="none,robust",
                   help="comma-separated: none, thesis, robust (or robust-no-<setting>, or a "
                        "variant such as robust+slip_margin=0.03)")
    s.add_argument("--episodes", type=int, default=4, help="episodes per cell")
    s.add_argument("--horizon-s", type=float, default=3.0, help="simulated seconds per episode")
    s.add_argument("--seed", type=int, default=1000, help="first episode seed")
    s.add_argument("--workers", type=int, default=1, help="processes")
    s.add_argument("--out", default="runs/robustness", help="output folder")
    s.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar")
    s.set_defaults(func=_cmd_robustness)
    s = sub.add_parser("reproduce", help="run a thesis simulation study and check its claims",
                       description="Run a thesis study, print its claims with holds/FAILS and "
                                   "the evidence, save STUDY.json and STUDY.png in --out.", **fmt)
    s.add_argument("study", nargs="?", help="study name (see --list), or `envelope`: the map of "
                                            "where each controller holds over object mass × "
                                            "set-point size (its flags below)")
    s.add_argument("--list", action="store_true", help="list the studies")
    s.add_argument("--all", action="store_true", help="run every thesis study, then print "
                                                      "the summary line 'N/M claims hold'")
    s.add_argument("--no-controls", action="store_true",
                   help="skip the control runs (zero / hold agent, no filter) of each claim")
    s.add_argument("--out", default="runs/reproduce", help="output folder")
    s.add_argument("--horizon-s", type=float, default=None,
                   help="override the simulated time (s) of every run (default: the study's)")
    s.add_argument("--max-episodes", type=int, default=None,
                   help="cap the episodes of multi-episode runs (ch6-random has 100)")
    s.add_argument("--workers", default=None,
                   help="processes for the episodes of the runs (a spawn pool) or the cells of "
                        "the envelope; the results are the serial run's (default 1)")
    _add_ray_argument(s, "episodes of the runs (the cells of the envelope)")
    s.add_argument("--no-progress", dest="progress", action="store_false")
    g = s.add_argument_group(
        "envelope", "`blindgrasp reproduce envelope`: one set-point episode per cell of object "
                    "mass × translation and mass × rotation, per controller and contact mode; "
                    "saves envelope_<hand>_<agent>.{json,csv,png} in --out (--horizon-s "
                    "default 15)")
    g.add_argument("--hand", default=None, help="HandModel1 | Allegro10x (default) | Allegro")
    g.add_argument("--agent", default=None,
                   help="agent or comma-separated agents (default robust-pid)")
    g.add_argument("--masses", default=None,
                   help="comma-separated object masses in kg (default: 0.2, 0.5, 1, 1.5, 2 × "
                        "the reference mass; Allegro10x: 0.1, 0.25, 0.5, 0.75, 1.0)")
    g.add_argument("--translations", default=None,
                   help="comma-separated translation sizes in m along (0, −0.1, −0.2)/‖·‖ "
                        "(default: 0.25, 0.5, 1, 1.5, 2 × 0.224 m × the hand's length scale; "
                        "'none': no translation map)")
    g.add_argument("--rotations", default=None,
                   help="comma-separated rotations about z in rad (default 0.1, 0.2, 0.4, 0.6, "
                        "0.8; 'none': no rotation map)")
    g.add_argument("--contact", default=None,
                   help="comma-separated contact modes: physical, ideal (default both)")
    s.set_defaults(func=_cmd_reproduce)
    s = sub.add_parser("hardware", help="run on an Allegro Hand over CAN, or simulate one",
                       description="check: print the hand's info/serial/status (no motor moves); "
                                   "run: a policy on the hand; sim-device: a simulated Allegro on "
                                   "a python-can bus for a manual session, or in its own process "
                                   "as a socketcand server on 127.0.0.1 (--interface socketcand).",
                       **fmt)
    s.add_argument("action", choices=["check", "run", "sim-device"])
    s.add_argument("--interface", default="socketcan", help="python-can interface (default "
                   "socketcan; 'virtual' for the simulated device in this process, "
                   "'socketcand' for a socketcand server at --host/--port)")
    s.add_argument("--channel", default="can0", help="python-can channel (SocketCAN interface "
                   "name, virtual bus name, or the socketcand server's CAN channel)")
    s.add_argument("--host", default="127.0.0.1",
                   help="socketcand server (default 127.0.0.1; sim-device serves 127.0.0.1 only)")
    s.add_argument("--port", type=int, default=29536,
                   help="socketcand port (default 29536; sim-device --port 0 picks a free one "
                        "and prints it)")
    s.add_argument("--pacing", default="sleep", choices=["sleep", "absolute", "spin"],
                   help="sim-device: how a period waits for its deadline (default sleep)")
    s.add_argument("--spin-us", type=float, default=200.0,
                   help="sim-device --pacing spin: busy-wait this long before each deadline")
    s.add_argument("--device-id", type=int, default=0,
                   help="the hand's CAN device id (the id bits of its frames)")
    s.add_argument("--agent", default="robust-pid",
                   help="policy to run: an agent name (see `blindgrasp evaluate --help`) or "
                        "sb3:DIR")
    s.add_argument("--filter", action="store_true", help="run through the safety filter")
    _add_filter_arguments(s, flag=False)
    s.add_argument("--duration", type=float, default=10.0, help="seconds (run)")
    s.add_argument("--wait", default="key",
                   help="before running: 'key' (Enter), or seconds to wait for the object")
    s.add_argument("--log", default=None, help="CSV per period: q, q̇, policy and sent torques, timing, filter report")
    s.add_argument("--status-convention", default="w4", choices=["w4", "fb"],
                   help="how the status byte's bits are read (docs/can_protocol.md)")
    s.add_argument("--sim-device", action="store_true",
                   help="run against a simulated Allegro started in this process (use with "
                        "--interface virtual; python-can's virtual bus does not cross processes; "
                        "for another process: sim-device --interface socketcand)")
    s.set_defaults(func=_cmd_hardware)
    s = sub.add_parser("train", help="train a Stable-Baselines3 policy (optionally filtered)",
                       description="Train PPO/SAC/TD3 on a BlindGrasp task, optionally with the "
                                   "safety filter in the loop and/or as a residual on a thesis "
                                   "controller; writes model.zip, config.json, eval.json and a "
                                   "learning curve. Needs the [train] extra: pip install "
                                   "'blindgrasp-gym[train]'.", **fmt)
    add_train_arguments(s)
    s.set_defaults(func=_cmd_train)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
