"""A strip of frames of one episode, without and with the safety filter: the picture in README.md.

    python benchmarks/video_strip.py [--hand HandModel1] [--agent random] [--seed 0]
                                     [--seconds 3] [--frames 5] [--out docs/img/filtered_grasp_strip.png]
                                     [--video runs/video_strip]

The same policy (by default ``random``: uniform torques within ±u_max, the same sequence in
both rows) drives the hand twice from the same reset: once straight into the env, once through
``GraspSafetyFilter`` (the default, ``robust`` configuration). Each row shows ``--frames``
offscreen frames evenly spaced over ``--seconds``, rendered with ``render_mode="rgb_array"``
(EGL or OSMesa without a display, chosen by ``blindgrasp_gym.rendering``). When the grasp is
lost, the row's later panels say when; the env is not stepped past the end of its episode.
``--video FOLDER`` also writes both episodes as MP4s with ``blindgrasp_gym.video.EpisodeVideo``
(needs the ``[video]`` extra). About 1 min on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from blindgrasp_gym.rendering import choose_offscreen_backend  # noqa: E402

choose_offscreen_backend()           # before anything imports mujoco

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import blindgrasp_gym  # noqa: E402,F401
from blindgrasp_gym.agents import make_agent  # noqa: E402
from blindgrasp_gym.registration import VERSIONS  # noqa: E402
from blindgrasp_gym.wrappers import GraspSafetyFilter  # noqa: E402


def run(hand: str, agent: str, seed: int, seconds: float, frames: int, filtered: bool,
        size: tuple[int, int], video: str | None, grace_s: float | None = None) -> dict:
    """Frames at ``frames`` evenly spaced times (None after the episode ended), the failure."""
    extra = {} if grace_s is None else {"contact_grace_s": grace_s}
    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", render_mode="rgb_array",
                   horizon_s=seconds + 0.01, width=size[0], height=size[1], **extra)
    if filtered:
        env = GraspSafetyFilter(env)
    if video:
        from blindgrasp_gym.video import EpisodeVideo, video_name

        env = EpisodeVideo(env, video, name=video_name(env.spec.id if env.spec else hand,
                                                       agent, seed, filtered))
    base = env.unwrapped
    policy = make_agent(agent, env)
    obs, info = env.reset(seed=seed)
    policy.reset()
    if hasattr(policy, "seed_episode"):
        policy.seed_episode(seed)
    steps = [int(round(t / base.control_dt)) for t in np.linspace(0.0, seconds, frames)]
    shots: list = [None] * frames
    failure, t_fail = None, None
    for k in range(steps[-1] + 1):
        if k in steps:
            shots[steps.index(k)] = env.render()
        if k == steps[-1]:
            break
        u, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(u)
        if terminated or truncated:
            failure, t_fail = (info["failure"], info["time"]) if terminated else (None, None)
            if terminated:
                shots[min(i for i, s in enumerate(shots) if s is None)] = env.render()
            break
    env.close()
    return {"shots": shots, "times": [s * base.control_dt for s in steps], "failure": failure,
            "t_fail": t_fail}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hand", default="HandModel1")
    ap.add_argument("--agent", default="random")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--out", default="docs/img/filtered_grasp_strip.png")
    ap.add_argument("--video", default=None, help="also write both episodes as videos here")
    ap.add_argument("--grace-s", type=float, default=10.0,
                    help="contact_grace_s of the unfiltered run: how long a fingertip may be "
                         "out of contact before the episode ends (default 10 s, so that it "
                         "ends when the object is dropped; the env's default is 0.05 s)")
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [("no filter", run(args.hand, args.agent, args.seed, args.seconds, args.frames,
                              False, (args.width, args.height), args.video, args.grace_s)),
            ("GraspSafetyFilter", run(args.hand, args.agent, args.seed, args.seconds,
                                      args.frames, True, (args.width, args.height), args.video))]
    shots = [s for _, res in rows for s in res["shots"] if s is not None]
    lit = np.any(np.stack(shots) > 8, axis=(0, 3))            # not the black background
    ys, xs = np.flatnonzero(lit.any(axis=1)), np.flatnonzero(lit.any(axis=0))
    pad = 6
    y0, y1 = max(0, ys[0] - pad), min(args.height, ys[-1] + 1 + pad)
    x0, x1 = max(0, xs[0] - pad), min(args.width, xs[-1] + 1 + pad)
    for _, res in rows:
        res["shots"] = [None if s is None else s[y0:y1, x0:x1] for s in res["shots"]]
    width, height = x1 - x0, y1 - y0
    scale = width / 100
    fig, axes = plt.subplots(2, args.frames, figsize=(args.frames * scale,
                                                      2 * scale * height / width + 0.8),
                             squeeze=False)
    for r, (label, res) in enumerate(rows):
        lost_shown = False
        for c in range(args.frames):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            shot = res["shots"][c]
            if shot is None:
                ax.imshow(np.zeros((height, width, 3), np.uint8))
                ax.text(0.5, 0.5, "episode over", color="w", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8)
                ax.set_title("", fontsize=8)
                continue
            ax.imshow(shot)
            if res["failure"] and not lost_shown and (c + 1 == args.frames or
                                                      res["shots"][c + 1] is None):
                ax.set_title(f"t = {res['t_fail']:.2f} s: {res['failure']}", fontsize=8,
                             color="C3")
                lost_shown = True
            else:
                ax.set_title(f"t = {res['times'][c]:.2f} s", fontsize=8)
            if c == 0:
                verdict = (f"{res['failure']} at {res['t_fail']:.2f} s" if res["failure"]
                           else f"held for {args.seconds:g} s")
                ax.set_ylabel(f"{label}\n({verdict})", fontsize=8)
    fig.suptitle(f"{args.hand}, {args.agent} torques within ±u_max, seed {args.seed}",
                 fontsize=9)
    fig.tight_layout(pad=0.3)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"saved {args.out} ({os.path.getsize(args.out) / 1024:.0f} KB)")
    for label, res in rows:
        print(f"{label}: " + (f"{res['failure']} at {res['t_fail']:.2f} s" if res["failure"]
                              else "held"))


if __name__ == "__main__":
    main()
