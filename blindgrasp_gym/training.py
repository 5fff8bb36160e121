"""Stable-Baselines3 training on the BlindGrasp tasks, optionally with the safety filter in the loop.

``train(config)`` builds the environments (``--n-envs`` > 1 uses ``SubprocVecEnv``), optional
residual learning on top of a thesis controller and the chapter-6 filter, normalises observations
with ``VecNormalize`` and actions to [−1, 1], trains PPO, SAC or TD3, evaluates every
``eval_every`` steps, keeps the best model and writes ``model.zip``, ``vecnormalize.pkl``,
``config.json``, ``eval.json``, ``learning_curve.png`` and ``best_model.zip`` in ``out``.

Checkpoints: every ``checkpoint_every`` steps (default: at each evaluation), at the end, and on
Ctrl-C or SIGTERM, :func:`save_checkpoint` writes ``out/checkpoints/step_<N>/`` (``model.zip``,
``vecnormalize.pkl``, for SAC/TD3 ``replay_buffer.pkl``, and ``state.json`` with the step count
and the callback's totals and curve) into a temporary folder renamed into place, so a checkpoint
folder is complete or absent. ``resume`` continues from the newest complete one
(:func:`find_resume_checkpoint`) up to ``total_timesteps`` in all; :func:`resume_config` rebuilds
the configuration from a run's ``config.json``.

One definition of each mapping, shared by training and evaluation: observations go through the
saved ``VecNormalize`` (``VecNormalize.save`` / ``VecNormalize.load`` / ``normalize_obs``), and
actions through :func:`action_to_torque` or :func:`residual_to_torque`, which the training
wrappers (:class:`NormalizedTorque`, :class:`ResidualTorque`) and :class:`SB3Agent` both call.
The progress callback is :class:`TrainingProgress`.

With the filter the agent is trained on the executed action by default (``train_on=
"executed"``): the transition stores the filter's torque mapped back into the policy's action
space; ``"proposed"`` stores what the policy sampled (see :mod:`blindgrasp_gym.executed_actions`).
``correction_penalty`` (per N·m of ‖u − u_nom‖, normalised by u_max) is subtracted from the
reward when set, so the policy learns to need the filter less; episode cost and interventions are
logged either way.

Logging: ``out/logs/progress.csv`` and, with ``tensorboard=True`` (default), TensorBoard event
files in ``out/logs`` (``tensorboard --logdir out/logs``): SB3's own (``rollout/ep_rew_mean``,
``time/fps``, losses) plus ``rollout/ep_cost_mean`` (violation steps per episode),
``rollout/success_rate``, ``rollout/ep_interventions_mean``, ``rollout/ep_fallbacks_mean`` and the
running totals ``safety/violation_steps``, ``safety/filter_interventions``,
``safety/filter_fallbacks``, ``safety/filter_backup_steps`` (steps whose nominal the filter's
backup controller drove instead of the policy).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import importlib.util
import inspect
import json
import os
import re
import shutil
import signal
import sys
import threading
import time
import warnings
import zipfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable

    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

    from .agents.base import Policy
    from .progress import ProgressBar

__all__ = ["TrainConfig", "train", "make_env", "SB3Agent", "PolicyTorques", "load_sb3_agent", "load_config_file",
           "ALGOS", "TRAIN_ON", "TRAIN_EXTRA", "action_to_torque", "torque_to_action",
           "residual_to_torque", "torque_to_residual", "require_train_extra", "cuda_warning",
           "env_hand", "check_trained_hand", "Checkpoint", "list_checkpoints", "find_resume_checkpoint",
           "save_checkpoint", "resume_config", "TrainingInterrupted", "RESUME_MAY_CHANGE"]
# ``TrainingProgress`` (an SB3 ``BaseCallback``) is public too; it is left out of ``__all__``
# because it is built on first access (see ``__getattr__`` below), so that importing this module
# does not import Stable-Baselines3 and torch.

ALGOS = ("ppo", "sac", "td3")
TRAIN_ON = ("executed", "proposed")
#: The command that installs what training and ``sb3:DIR`` need (Stable-Baselines3, PyTorch,
#: TensorBoard, PyYAML).
TRAIN_EXTRA = "pip install 'blindgrasp-gym[train]'"
# Keyword arguments of the SB3 algorithms that :func:`train` sets from other settings.
_ALGO_KWARGS_SET_BY_TRAIN = {"policy": "the MLP policy", "env": "--env", "seed": "--seed",
                             "device": "--device", "verbose": "the progress bar",
                             "_init_setup_model": "SB3 itself"}


def require_train_extra() -> None:
    """Raise ``ImportError`` with the install command when Stable-Baselines3 or PyTorch is
    missing (training and ``sb3:DIR`` agents need both)."""
    missing = [name for name in ("stable_baselines3", "torch")
               if importlib.util.find_spec(name) is None]
    if missing:
        raise ImportError(f"training and sb3:DIR agents need {' and '.join(missing)} "
                          f"(the [train] extra): {TRAIN_EXTRA}")


def cuda_warning(device: str) -> str | None:
    """Why ``device`` will not be used, when it asks for CUDA and PyTorch finds none
    (Stable-Baselines3 then runs on the CPU without a word); None otherwise."""
    if not str(device).startswith("cuda"):
        return None
    import torch

    if torch.cuda.is_available():
        return None
    return (f"--device {device}: PyTorch finds no CUDA device (torch.cuda.is_available() is "
            "False), so this runs on the CPU; install a CUDA build of PyTorch, or pass "
            "--device cpu to silence this")


def check_trained_hand(cfg: TrainConfig, env: gym.Env, what: str) -> str:
    """``ValueError`` when the run of ``cfg`` trained on another hand than ``env``'s (``what``
    names the run, e.g. "DIR holds a model"): both engines check before loading anything.
    Returns ``env``'s id, for their other messages."""
    base: Any = env.unwrapped
    env_id = env.spec.id if env.spec is not None else type(base).__name__
    trained_hand, hand = env_hand(cfg.env, cfg.env_kwargs), getattr(base.hand, "name", None)
    if trained_hand is not None and hand is not None and trained_hand != hand:
        raise ValueError(f"{what} trained on {cfg.env} (hand {trained_hand}); {env_id} is the "
                         f"{hand} hand: evaluate it on a {trained_hand} env, e.g. --env {cfg.env}")
    return env_id


def env_hand(env_id: str, env_kwargs: dict | None = None) -> str | None:
    """The hand of the registered ``env_id`` made with ``env_kwargs`` (None if unknown)."""
    import blindgrasp_gym  # noqa: F401  (registers the ids)

    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return None
    hand = {**(spec.kwargs or {}), **(env_kwargs or {})}.get("hand")
    if hand is None and env_id.endswith("AllegroHardware-v0"):
        return "Allegro"
    return None if hand is None else str(hand)
# A wrapper's step result, as Gymnasium's ``Wrapper.step`` declares it (reward SupportsFloat)
_WrapperStep = tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]


def _u_max(env: gym.Env) -> float:
    """The torque limit u_max (N·m) of the BlindGrasp env under ``env``'s wrappers."""
    base: Any = env.unwrapped     # BlindGraspEnv / AllegroHardwareEnv: not in gym.Env's type
    return float(base.u_max)


@dataclass
class TrainConfig:
    env: str = "BlindGrasp/HandModel1-SetPoint-v0"
    env_kwargs: dict = field(default_factory=dict)
    algo: str = "sac"
    total_timesteps: int = 20_000
    n_envs: int = 1
    safety_filter: bool = False
    filter_kwargs: dict = field(default_factory=dict)
    correction_penalty: float = 0.0
    train_on: str = "executed"           # "executed" or "proposed" action in the transitions
    tensorboard: bool = True
    residual: str | None = None
    residual_scale: float = 0.2          # residual torque range as a fraction of u_max
    seed: int = 0
    out: str = "runs/train"
    eval_every: int = 5_000
    eval_episodes: int = 3
    device: str = "auto"
    resume: str | None = None
    algo_kwargs: dict = field(default_factory=dict)
    checkpoint_every: int | None = None  # steps between checkpoints; None: at each evaluation
    save_replay_buffer: bool = True      # SAC/TD3: checkpoints carry the replay buffer

    @property
    def checkpoint_interval(self) -> int:
        """Steps between two checkpoints (``checkpoint_every``, else ``eval_every``)."""
        return int(self.checkpoint_every or self.eval_every)

    def validate(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {list(ALGOS)}")
        if self.train_on not in TRAIN_ON:
            raise ValueError(f"unknown train_on {self.train_on!r}; choose one of {list(TRAIN_ON)}")
        if self.n_envs < 1:
            raise ValueError(f"--n-envs must be ≥ 1, got {self.n_envs}")
        if self.total_timesteps < 1:
            raise ValueError("--total-timesteps must be ≥ 1")
        if self.env not in gym.registry:
            import blindgrasp_gym  # noqa: F401
            if self.env not in gym.registry:
                raise ValueError(f"unknown environment {self.env!r}; see `blindgrasp list`")
        if self.residual is not None:
            from .agents import agent_names
            if self.residual not in agent_names():
                raise ValueError(f"unknown residual agent {self.residual!r}; choose from "
                                 f"{agent_names()}")
        if self.eval_every < 1:
            raise ValueError(f"--eval-every must be ≥ 1 step, got {self.eval_every} (a value "
                             "above --total-timesteps evaluates only at the end)")
        if self.eval_episodes < 1:
            raise ValueError(f"--eval-episodes must be ≥ 1, got {self.eval_episodes}")
        if self.checkpoint_every is not None and self.checkpoint_every < 1:
            raise ValueError(f"--checkpoint-every must be ≥ 1 step, got {self.checkpoint_every} "
                             "(leave it out to save a checkpoint at each evaluation)")
        if Path(self.out).exists() and not Path(self.out).is_dir():
            raise ValueError(f"--out {self.out} is a file, not a folder: choose another --out")
        if self.tensorboard and importlib.util.find_spec("tensorboard") is None:
            raise ValueError("TensorBoard logging needs the tensorboard package: "
                             f"{TRAIN_EXTRA} (or pip install tensorboard), or pass "
                             "--no-tensorboard")
        require_train_extra()
        if self.algo_kwargs:
            self._validate_algo_kwargs()
        if self.resume is not None:
            self._validate_resume()

    def _validate_algo_kwargs(self) -> None:
        """Every key of ``algo_kwargs`` is a keyword argument of the algorithm's constructor."""
        params = inspect.signature(_algo_class(self.algo).__init__).parameters
        accepted = sorted(k for k in params if k != "self" and k not in _ALGO_KWARGS_SET_BY_TRAIN)
        fixed = sorted(k for k in self.algo_kwargs if k in _ALGO_KWARGS_SET_BY_TRAIN)
        if fixed:
            raise ValueError(f"--algo-kwargs cannot set {fixed}: "
                             + ", ".join(f"{k} comes from {_ALGO_KWARGS_SET_BY_TRAIN[k]}"
                                         for k in fixed))
        unknown = sorted(set(self.algo_kwargs) - set(accepted))
        if unknown:
            raise ValueError(f"unknown --algo-kwargs key(s) {unknown} for {self.algo}; "
                             f"accepted: {accepted}")

    def _validate_resume(self) -> None:
        """``resume`` is the ``out`` folder of a run of the same algorithm on the same hand, with
        a complete checkpoint short of ``total_timesteps``."""
        d = Path(str(self.resume))
        saved = _saved_config(d, need_config=False)
        if saved:
            if saved.get("algo", self.algo) != self.algo:
                raise ValueError(f"--resume {d} holds a {saved['algo']} model; pass --algo "
                                 f"{saved['algo']} or leave --algo out (got {self.algo})")
            hand, was = env_hand(self.env, self.env_kwargs), env_hand(
                saved.get("env", self.env), saved.get("env_kwargs"))
            if hand != was:
                raise ValueError(f"--resume {d} was trained on {saved.get('env')} ({was}); "
                                 f"{self.env} is {hand}: resume on a {was} env")
        start = find_resume_checkpoint(d)
        if start.step >= self.total_timesteps:
            raise ValueError(f"--resume {d}: its newest checkpoint ({start.path}) is already at "
                             f"step {start.step} of --total-timesteps {self.total_timesteps}: "
                             f"pass --total-timesteps above {start.step} to train further")


#: The settings a resumed run may change (the flags given beside ``--resume``); any other flag
#: that differs from the run's ``config.json`` is refused by :func:`resume_config`.
RESUME_MAY_CHANGE = ("total_timesteps", "eval_every", "eval_episodes", "checkpoint_every",
                     "save_replay_buffer", "device", "tensorboard", "out")


def _saved_config(d: Path, need_config: bool = True) -> dict[str, Any]:
    """The settings in ``d/config.json`` ({} when there is none and ``need_config`` is False);
    ``ValueError`` with the fix when ``d`` is no folder or the file is no configuration."""
    if not d.is_dir():
        raise ValueError(f"--resume {d}: no such folder; pass the --out folder of a previous "
                         "run (it holds config.json and checkpoints/)")
    f = d / "config.json"
    if not f.is_file():
        if not need_config:
            return {}
        raise ValueError(f"--resume {d} has no config.json: pass the --out folder of a previous "
                         "training run (it holds config.json and checkpoints/)")
    try:
        saved = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"--resume {d}: config.json is not valid JSON: {exc}") from None
    if not isinstance(saved, dict):
        raise ValueError(f"--resume {d}: config.json holds no mapping of settings; pass the "
                         "--out folder of a training run")
    unknown = sorted(set(saved) - set(TrainConfig.__dataclass_fields__))
    if unknown:
        raise ValueError(f"--resume {d}: config.json has unknown setting(s) {unknown} (written by "
                         "another version of blindgrasp-gym?); remove them to resume")
    return saved


def _flag(name: str) -> str:
    return "--no-tensorboard" if name == "tensorboard" else "--" + name.replace("_", "-")


def resume_config(resume: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """The configuration of the run in ``resume`` (its ``config.json``) to continue it:
    ``resume`` set, ``out`` the same folder unless ``overrides`` names another. ``overrides``
    (the flags given beside ``--resume``) may change only :data:`RESUME_MAY_CHANGE`; another
    setting that differs from the saved one is a ``ValueError`` naming both values."""
    d = Path(resume)
    saved = _saved_config(d)
    defaults = asdict(TrainConfig())
    given = {k: v for k, v in (overrides or {}).items() if k != "resume"}
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; accepted: {sorted(defaults)}")
    for k, v in given.items():
        was = saved.get(k, defaults[k])
        if k in RESUME_MAY_CHANGE or json.dumps(v, sort_keys=True) == json.dumps(
                was, sort_keys=True):
            continue
        if k == "algo":
            raise ValueError(f"--resume {d} holds a {was} model; pass --algo {was} or leave "
                             f"--algo out (got {v})")
        raise ValueError(f"--resume {d} was trained with {k}={json.dumps(was)} (its config.json) "
                         f"and {_flag(k)} gives {json.dumps(v)}: leave {_flag(k)} out to resume, "
                         f"or start a new run in another --out; a resumed run may change only "
                         f"{', '.join(_flag(n) for n in RESUME_MAY_CHANGE)}")
    values = {**saved, **given, "resume": str(d)}
    values["out"] = str(given.get("out", d))
    return TrainConfig(**values)


_CHECKPOINT_NAME = re.compile(r"step_(\d+)(?:\.(\d+))?")
_CHECKPOINT_FILES = ("model.zip", "vecnormalize.pkl", "state.json")


@dataclass(frozen=True)
class Checkpoint:
    """A saved training state: ``path`` holds ``model.zip`` and ``vecnormalize.pkl`` (and,
    for SAC/TD3, ``replay_buffer.pkl``); ``state`` is ``state.json`` ({} for the ``model.zip``
    of a finished run written before checkpoints carried one)."""

    path: Path
    step: int
    seq: int = 0                   # step_<N>.<seq>: a second checkpoint at the same step
    state: dict = field(default_factory=dict, compare=False)

    @property
    def model(self) -> Path:
        return self.path / "model.zip"

    @property
    def vecnormalize(self) -> Path:
        return self.path / "vecnormalize.pkl"

    @property
    def replay_buffer(self) -> Path | None:
        p = self.path / "replay_buffer.pkl"
        return p if p.is_file() else None


def checkpoint_folders(folder: str | Path, files: tuple[str, ...]
                       ) -> list[tuple[Path, int, int, dict]]:
    """``(path, step, seq, state)`` of each complete ``folder/checkpoints/step_<N>[.<seq>]``,
    oldest first (by step, then by seq), for every engine: complete means it holds ``files``
    and a readable ``state.json``. A folder being written (``.tmp-*``) is not one."""
    ck = Path(folder) / "checkpoints"
    found = []
    if ck.is_dir():
        for p in ck.iterdir():
            m = _CHECKPOINT_NAME.fullmatch(p.name)
            if not m or not all((p / f).is_file() for f in files):
                continue
            try:
                state = json.loads((p / "state.json").read_text())
            except (OSError, json.JSONDecodeError):
                continue
            found.append((p, int(m[1]), int(m[2] or 0), state))
    return sorted(found, key=lambda c: (c[1], c[2]))


def list_checkpoints(folder: str | Path) -> list[Checkpoint]:
    """The complete checkpoints in ``folder/checkpoints``, oldest first (by step, then by
    ``.<seq>``). A folder being written (``.tmp-*``) or missing a file is not one."""
    return [Checkpoint(*c) for c in checkpoint_folders(folder, _CHECKPOINT_FILES)]


def _model_timesteps(path: Path) -> int:
    """``num_timesteps`` of an SB3 ``model.zip``, read from its JSON ``data`` without
    unpickling anything."""
    try:
        with zipfile.ZipFile(path) as z:
            return int(json.loads(z.read("data"))["num_timesteps"])
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ValueError(f"{path} is not a model saved by Stable-Baselines3 ({exc}): resume from "
                         "another folder or start a new run") from None


def find_resume_checkpoint(folder: str | Path) -> Checkpoint:
    """The newest complete checkpoint of ``folder`` (``checkpoints/step_<N>/``), else the
    finished run's ``model.zip`` and ``vecnormalize.pkl``; ``ValueError`` when it has neither."""
    d = Path(folder)
    found = list_checkpoints(d)
    if found:
        return found[-1]
    missing = [f for f in ("model.zip", "vecnormalize.pkl") if not (d / f).is_file()]
    if missing:
        raise ValueError(f"--resume {d} has no {' or '.join(missing)} and no complete checkpoint "
                         "(checkpoints/step_<N>/): pass the --out folder of a run that saved one")
    return Checkpoint(d, _model_timesteps(d / "model.zip"), -1)


def _save_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it to ``path``."""
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _save_replay_buffer(model: OffPolicyAlgorithm, path: Path) -> None:
    """Pickle ``model``'s replay buffer with only its filled rows (SB3's ``save_replay_buffer``
    writes all ``buffer_size`` of them, 0.7 GB by default here, however few are filled);
    :func:`_load_replay_buffer` gives it back its full size. A full buffer, or one of another
    kind than SB3's ``ReplayBuffer``, is saved as SB3 saves it."""
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.save_util import save_to_pkl

    rb = model.replay_buffer
    if type(rb) is not ReplayBuffer or rb.full or rb.optimize_memory_usage:
        model.save_replay_buffer(path)
        return
    trimmed = copy.copy(rb)
    for name in _BUFFER_ARRAYS:
        a = getattr(rb, name, None)
        if isinstance(a, np.ndarray) and a.shape[:1] == (rb.buffer_size,):
            setattr(trimmed, name, a[:rb.pos])
    trimmed.blindgrasp_capacity = rb.buffer_size  # type: ignore[attr-defined]
    save_to_pkl(path, trimmed)


def _load_replay_buffer(model: OffPolicyAlgorithm, path: Path) -> None:
    """``model.load_replay_buffer(path)``, and a buffer saved by :func:`_save_replay_buffer`
    back at its full size (the filled rows first, as they were)."""
    model.load_replay_buffer(path)
    rb: Any = model.replay_buffer
    capacity = getattr(rb, "blindgrasp_capacity", None)
    if capacity is None:
        return
    for name in _BUFFER_ARRAYS:
        a = getattr(rb, name, None)
        if isinstance(a, np.ndarray) and a.shape[0] < capacity:
            full = np.zeros((capacity, *a.shape[1:]), dtype=a.dtype)
            full[:len(a)] = a
            setattr(rb, name, full)
    del rb.blindgrasp_capacity


def save_checkpoint(out: str | Path, model: BaseAlgorithm, venv: VecNormalize,
                    state: dict[str, Any] | None = None, replay_buffer: bool = True) -> Path:
    """Save ``model``, the ``venv`` normaliser, the replay buffer (off-policy models, with
    ``replay_buffer``) and ``state`` (plus the step count) as ``out/checkpoints/step_<N>/``, via a
    temporary folder renamed into place: a checkpoint folder is complete or absent. An existing
    checkpoint is never overwritten (a second one at step N is ``step_<N>.1``). The replay
    buffer is written with its filled rows only (:func:`_save_replay_buffer`). Only the newest
    checkpoint keeps a replay buffer: this removes the older ones' (they are large)."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    ck = Path(out) / "checkpoints"
    ck.mkdir(parents=True, exist_ok=True)
    for stale in ck.glob(".tmp-*"):        # left by a save that was killed
        shutil.rmtree(stale, ignore_errors=True)
    step = int(model.num_timesteps)
    name, seq = f"step_{step}", 0
    while (ck / name).exists():
        seq += 1
        name = f"step_{step}.{seq}"
    tmp = ck / f".tmp-{os.getpid()}-{name}"
    tmp.mkdir()
    try:
        model.save(tmp / "model.zip")
        venv.save(str(tmp / "vecnormalize.pkl"))
        with_buffer = False
        if (replay_buffer and isinstance(model, OffPolicyAlgorithm)
                and model.replay_buffer is not None):
            _save_replay_buffer(model, tmp / "replay_buffer.pkl")
            with_buffer = True
        (tmp / "state.json").write_text(json.dumps(
            {**(state or {}), "timesteps": step, "replay_buffer": bool(with_buffer),
             "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=2, default=float))
        os.replace(tmp, ck / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    final = ck / name
    if with_buffer:
        for older in list_checkpoints(out):
            if older.path != final and older.replay_buffer is not None:
                older.replay_buffer.unlink(missing_ok=True)
    return final


class TrainingInterrupted(KeyboardInterrupt):
    """Training stopped by Ctrl-C (SIGINT) or SIGTERM after :func:`train` saved a checkpoint;
    ``checkpoint`` is its folder (None if none could be saved), ``signum`` the signal."""

    def __init__(self, signum: int, checkpoint: Path | None, out: Path, step: int) -> None:
        self.signum, self.checkpoint, self.out, self.step = signum, checkpoint, out, step
        name = signal.Signals(signum).name
        saved = (f"saved {checkpoint}; continue with: blindgrasp train --resume {out}"
                 if checkpoint is not None else "no checkpoint could be saved")
        super().__init__(f"training interrupted ({name}) at step {step}: {saved}")


class _Signalled(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like SIGINT's KeyboardInterrupt."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises :class:`_Signalled` (a ``KeyboardInterrupt``) inside the block, so that
    it saves a checkpoint as Ctrl-C does (main thread only: elsewhere signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_(signum: int, frame: object) -> None:
        raise _Signalled(signum)
    old = signal.signal(signal.SIGTERM, raise_)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ignore SIGINT and SIGTERM inside the block (while the interrupt's checkpoint is saved)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def action_to_torque(action: ArrayLike, u_max: float) -> np.ndarray:
    """Joint torques u = u_max · a (float32) from a policy action a ∈ [−1, 1]^m, clipped to
    [−1, 1] first. The one definition of this mapping: :class:`NormalizedTorque` applies it in
    training, :class:`SB3Agent` in evaluation.

    The product is taken in float32 (``u_max`` rounded to float32). Gymnasium's ``RescaleAction``
    computes (a − c)/g with g = float32(1/u_max) instead, up to one float32 ulp away in 7–15 % of
    the components, which changes trained models; docs/training.md has the measurement."""
    a = np.clip(np.asarray(action, dtype=np.float32), -1, 1)
    return (float(u_max) * a).astype(np.float32)


def torque_to_action(u: ArrayLike, u_max: float) -> np.ndarray:
    """The inverse of :func:`action_to_torque`: a torque (the filter's u*) in the policy's action
    space, clip(u / u_max, −1, 1), float32."""
    return np.clip(np.asarray(u) / float(u_max), -1, 1).astype(np.float32)


def residual_to_torque(action: ArrayLike, u0: np.ndarray, u_max: float, scale: float) -> np.ndarray:
    """u = u0 + scale · u_max · a (float32, clipped to ±u_max): the policy's residual
    a ∈ [−1, 1]^m (clipped first) on a base controller's torque u0. Used by
    :class:`ResidualTorque` in training and :class:`SB3Agent` in evaluation."""
    u_max = float(u_max)
    a = np.clip(np.asarray(action, dtype=np.float32), -1, 1)
    u = u0 + float(scale) * u_max * a
    return np.clip(u, -u_max, u_max).astype(np.float32)


def torque_to_residual(u: ArrayLike, u0: np.ndarray, u_max: float, scale: float) -> np.ndarray:
    """The inverse of :func:`residual_to_torque`: a torque (the filter's u*) as a residual on u0,
    clipped to the residual range [−1, 1], float32."""
    return np.clip((np.asarray(u) - u0) / (float(scale) * float(u_max)), -1, 1).astype(
        np.float32)


class ResidualTorque(gym.ActionWrapper):
    """u = u_base(obs) + scale · u_max · a with a ∈ [−1, 1]^m (:func:`residual_to_torque`): the
    policy learns a residual on a thesis controller's torque. With the filter inside,
    ``info["executed_action"]`` is the applied torque as a residual (:func:`torque_to_residual`)."""

    def __init__(self, env: gym.Env, base_agent: str, scale: float) -> None:
        super().__init__(env)
        from .agents import make_agent

        self.base = make_agent(base_agent, env)
        self.scale = float(scale)
        self.u_max = _u_max(env)
        shape = env.action_space.shape
        assert shape is not None, "a BlindGrasp env's actions are a Box"
        m = shape[0]
        self.action_space = gym.spaces.Box(-1.0, 1.0, (m,), np.float32)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.base.reset()
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray) -> _WrapperStep:
        obs, r, term, trunc, info = super().step(action)
        self._obs = obs
        sf = info.get("safety_filter")
        if sf is not None:   # the filter's torque as a residual (clipped to the residual range)
            info["executed_action"] = torque_to_residual(sf["u"], self._u0, self.u_max, self.scale)
        return obs, r, term, trunc, info

    def action(self, action: np.ndarray) -> np.ndarray:
        assert self._obs is not None, "reset() gives the base controller its first observation"
        u0, _ = self.base.predict(self._obs)
        self._u0 = u0
        return residual_to_torque(action, u0, self.u_max, self.scale)


class NormalizedTorque(gym.ActionWrapper):
    """u = u_max · a with a ∈ [−1, 1]^m (:func:`action_to_torque`); with the filter inside,
    ``info["executed_action"]`` is the applied torque u*/u_max (:func:`torque_to_action`).

    Not Gymnasium's ``RescaleAction``: that rounds differently in float32 (see
    :func:`action_to_torque`), and this wrapper also reports the executed action."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.u_max = _u_max(env)
        self.action_space = gym.spaces.Box(-1.0, 1.0, env.action_space.shape, np.float32)

    def action(self, action: np.ndarray) -> np.ndarray:
        return action_to_torque(action, self.u_max)

    def step(self, action: np.ndarray) -> _WrapperStep:
        obs, r, term, trunc, info = super().step(action)
        sf = info.get("safety_filter")
        if sf is not None:
            info["executed_action"] = torque_to_action(sf["u"], self.u_max)
        return obs, r, term, trunc, info


class CorrectionPenalty(gym.Wrapper):
    """Subtract ``k · ‖u − u_nom‖ / u_max`` from the reward of a filtered env."""

    def __init__(self, env: gym.Env, k: float) -> None:
        super().__init__(env)
        self.k = float(k)

    def step(self, action: np.ndarray) -> _WrapperStep:
        obs, r, term, trunc, info = self.env.step(action)
        sf = info.get("safety_filter")
        if sf is not None and np.isfinite(sf["correction"]):
            base: Any = self.env.unwrapped  # a BlindGrasp env; u_max is read at each step
            r = float(r) - self.k * sf["correction"] / base.u_max  # r: the env's float reward
        return obs, r, term, trunc, info


#: What training sets in the safety filter before ``TrainConfig.filter_kwargs``: no barrier
#: values in the per-step report (``report_barriers``), which nothing in training reads and a
#: vector env (RLlib's env runners, ``SubprocVecEnv``'s pickling) pays for at every step.
TRAINING_FILTER_DEFAULTS: dict[str, Any] = {"report_barriers": False}


def training_filter_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The safety filter's settings of a training run: :data:`TRAINING_FILTER_DEFAULTS` under
    ``cfg.filter_kwargs`` (which may set ``report_barriers=True`` again)."""
    return {**TRAINING_FILTER_DEFAULTS, **cfg.filter_kwargs}


def make_env(cfg: TrainConfig, rank: int = 0, seed_offset: int = 0) -> Callable[[], gym.Env]:
    """A thunk building one training env: base env → filter → residual → [−1, 1] actions,
    reset with seed ``cfg.seed + rank + seed_offset`` (a resumed run offsets by its step count,
    so that it does not replay the first episodes)."""
    def thunk() -> gym.Env:
        import blindgrasp_gym  # noqa: F401  (registers the ids in subprocesses)
        from stable_baselines3.common.monitor import Monitor

        from .wrappers import GraspSafetyFilter

        env = gym.make(cfg.env, **cfg.env_kwargs)
        if cfg.safety_filter:
            env = GraspSafetyFilter(env, **training_filter_kwargs(cfg))
            if cfg.correction_penalty:
                env = CorrectionPenalty(env, cfg.correction_penalty)
        if cfg.residual is not None:
            env = ResidualTorque(env, cfg.residual, cfg.residual_scale)
        else:
            env = NormalizedTorque(env)
        env = Monitor(env, info_keywords=("cost",))
        env.reset(seed=cfg.seed + rank + seed_offset)
        return env
    return thunk


class PolicyTorques:
    """How a trained policy's action in [−1, 1]^m becomes torques, as in training, for every
    engine's agent: :func:`action_to_torque`, or :func:`residual_to_torque` around
    ``cfg.residual``'s controller (its own state reset with :meth:`reset`)."""

    def __init__(self, cfg: TrainConfig, env: gym.Env) -> None:
        from .agents import make_agent

        self.u_max = _u_max(env)
        self.scale = float(cfg.residual_scale)
        self.base: Policy | None = (make_agent(cfg.residual, env) if cfg.residual is not None
                                    else None)

    def reset(self) -> None:
        if self.base is not None:
            self.base.reset()

    def __call__(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        if self.base is None:
            return action_to_torque(action, self.u_max)
        u0, _ = self.base.predict(obs)
        return residual_to_torque(action, u0, self.u_max, self.scale)


class SB3Agent:
    """A trained model as a BlindGrasp policy (``predict`` / ``reset``) on the raw env.

    It maps observations and actions as training did, with the same code: ``vecnorm`` (the
    training ``VecNormalize``, or the one :func:`load_sb3_agent` restores with
    ``VecNormalize.load``; None for none) normalises the observation with ``normalize_obs``, and
    the model's action becomes torques through :func:`action_to_torque`, or
    :func:`residual_to_torque` on ``cfg.residual``'s controller."""

    privileged = False

    def __init__(self, model: BaseAlgorithm, vecnorm: VecNormalize | None, cfg: TrainConfig,
                 env: gym.Env) -> None:
        self.model, self.vecnorm, self.cfg = model, vecnorm, cfg
        self.torques = PolicyTorques(cfg, env)

    def reset(self) -> None:
        self.torques.reset()

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the policy saw it in training (``VecNormalize.normalize_obs``)."""
        if self.vecnorm is None:
            return obs
        # SB3 declares ndarray | dict for argument and result alike; an array comes back an array
        return self.vecnorm.normalize_obs(obs)  # type: ignore[return-value]

    def predict(self, observation: ArrayLike, state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        obs = np.asarray(observation, dtype=np.float32)
        a, _ = self.model.predict(self.normalize(obs), deterministic=deterministic)
        return self.torques(a, obs), state


def _algo_class(name: str) -> type[PPO] | type[SAC] | type[TD3]:
    from stable_baselines3 import PPO, SAC, TD3

    algos: dict[str, type[PPO] | type[SAC] | type[TD3]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
    return algos[name]


def _load_vecnormalize(path: str | Path, env: gym.Env) -> VecNormalize:
    """The ``VecNormalize`` saved at ``path`` (``VecNormalize.load``) over ``env``, frozen for
    evaluation (``training = False``). Model folders written before :func:`train` used
    ``VecNormalize.save`` hold a ``pickle.dump`` of the same object, the bytes ``VecNormalize.save``
    writes, and load the same way."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    try:
        vn = VecNormalize.load(str(path), DummyVecEnv([lambda: env]))
    except AssertionError as exc:     # SB3's check of the observation space's shape
        raise ValueError(f"{path} normalises observations of another shape than this env's "
                         f"{env.observation_space.shape}: {exc}") from None
    vn.training = False
    return vn


def _spaces_text(obs_shape: Any, act_shape: Any) -> str:
    n_obs = "?" if not obs_shape else obs_shape[0]
    n_act = "?" if not act_shape else act_shape[0]
    return f"{n_obs} observations, {n_act} torques"


def load_sb3_agent(path: str | Path, env: gym.Env) -> SB3Agent:
    """Load ``DIR`` (``model.zip``, ``vecnormalize.pkl``, ``config.json``) as a policy for ``env``;
    a checkpoint ``RUN/checkpoints/step_<N>`` is loaded with ``RUN/config.json``.

    ``config.json`` names the env the model was trained on; a model of another hand, or of
    other observation or action sizes, is refused with a ``ValueError`` that says so.

    Loading unpickles ``model.zip`` and ``vecnormalize.pkl``, which can run arbitrary code: load
    only model folders you trust."""
    d = Path(path)
    if not d.is_dir():
        raise ValueError(f"sb3:{d}: no such folder; train one with `blindgrasp train --out {d}`")
    if not (d / "model.zip").exists():
        raise ValueError(f"{d} has no model.zip; train one with `blindgrasp train --out {d}`")
    config = d / "config.json"
    if not config.exists() and d.parent.name == "checkpoints":     # a checkpoint of a run
        config = d.parent.parent / "config.json"
    if not config.exists():
        raise ValueError(f"{d} has no config.json (the settings the model was trained with)")
    try:
        cfg = TrainConfig(**json.loads(config.read_text()))
    except (json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{config} is not a training configuration: {exc}") from None
    require_train_extra()
    env_id = check_trained_hand(cfg, env, f"{d} holds a model")
    model = _algo_class(cfg.algo).load(d / "model.zip", device="cpu")
    want = (model.observation_space.shape, model.action_space.shape)
    have = (env.observation_space.shape, env.action_space.shape)
    if want != have:
        raise ValueError(f"{d} holds a model trained on {cfg.env} with env_kwargs "
                         f"{cfg.env_kwargs} ({_spaces_text(*want)}); {env_id} has "
                         f"{_spaces_text(*have)}: evaluate it on the env it was trained on")
    vecnorm = None
    if (d / "vecnormalize.pkl").exists():
        vecnorm = _load_vecnormalize(d / "vecnormalize.pkl", env)
    return SB3Agent(model, vecnorm, cfg, env)


def _evaluate(model: BaseAlgorithm, vecnorm: VecNormalize | None, cfg: TrainConfig,
              episodes: int, progress: bool = False) -> dict:
    """``episodes`` episodes (seeds 10 000, 10 001, …) of ``model`` as an :class:`SB3Agent` with
    the training normaliser ``vecnorm`` (its current statistics; not updated); ``progress``
    shows a bar over the episodes."""
    from .evaluation import run_episode, summarise
    from .progress import progress_bar
    from .wrappers import GraspSafetyFilter

    env = gym.make(cfg.env, **cfg.env_kwargs)
    agent = SB3Agent(model, vecnorm, cfg, env)
    wrapped = (GraspSafetyFilter(env, **training_filter_kwargs(cfg)) if cfg.safety_filter
               else env)
    res = [run_episode(wrapped, agent, seed=10_000 + k, keep_trace=False)
           for k in progress_bar(range(episodes), desc="final evaluation", unit="ep",
                                 disable=not progress)]
    env.close()
    s = summarise(res)
    s["mean_steps"] = float(np.mean([r.steps for r in res]))
    return s


@functools.cache
def _training_progress_class() -> Any:
    """Build :class:`TrainingProgress` (once). Typed ``Any``: the class exists only once built
    (a ``BaseCallback`` subclass), so no annotation can name it."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TrainingProgress(BaseCallback):
        """The callback of :func:`train`: safety metrics, a progress bar and periodic evaluation.

        Each step adds up ``info["cost"]`` and the filter's interventions and fallbacks
        (``info["safety_filter"]``) into running totals (:attr:`cost`, :attr:`interventions`,
        :attr:`fallbacks`, :attr:`backup_steps`) and per episode; the last 100 finished episodes give
        ``rollout/ep_cost_mean``, ``rollout/ep_interventions_mean``,
        ``rollout/ep_fallbacks_mean`` and ``rollout/success_rate`` (no ``info["failure"]`` at the
        end), and the totals are logged as ``safety/*``. Every ``cfg.eval_every`` steps it calls
        ``evaluate(model)`` (a summary as from :func:`blindgrasp_gym.evaluation.summarise` with
        ``mean_steps``), appends a row to :attr:`curve` and saves ``out/best_model.zip`` when the
        score ``mean_steps − 100 · rms_pos_error`` beats :attr:`best_score`. Every
        ``cfg.checkpoint_interval`` steps it calls ``save_checkpoint()`` (:func:`train` passes
        one that writes a complete checkpoint with :func:`save_checkpoint` and :meth:`state`);
        without one it saves the model alone as ``out/checkpoints/model_<timesteps>.zip``.
        A resumed run :meth:`restore` s the totals, the curve and the best score first; the
        schedules continue from the model's step count."""

        def __init__(self, cfg: TrainConfig, out: str | Path,
                     evaluate: Callable[[BaseAlgorithm], dict[str, Any]],
                     progress: bool = True,
                     save_checkpoint: Callable[[], object] | None = None) -> None:
            super().__init__()
            from collections import deque

            self.cfg, self.out, self.evaluate, self.progress = cfg, Path(out), evaluate, progress
            self.save_checkpoint = save_checkpoint
            self.cost = 0.0
            self.interventions = 0
            self.fallbacks = 0
            self.backup_steps = 0
            self.episode: np.ndarray | None = None  # (n_envs, 3) per-episode totals
            self.episodes = 0
            self.finished: deque[tuple[float, ...]] = deque(maxlen=100)
            self.curve: list[dict] = []
            self.best_score = -np.inf
            self.t0 = time.perf_counter()
            self.start_timesteps = 0
            self.next_eval = cfg.eval_every
            self.next_checkpoint = cfg.checkpoint_interval
            self.bar: ProgressBar | None = None

        def state(self) -> dict[str, Any]:
            """What a checkpoint keeps of this callback (JSON), for :meth:`restore`."""
            return {"algo": self.cfg.algo, "cost": self.cost,
                    "interventions": self.interventions, "fallbacks": self.fallbacks,
                    "backup_steps": self.backup_steps, "episodes": self.episodes, "curve": self.curve,
                    "best_score": None if not np.isfinite(self.best_score) else self.best_score}

        def restore(self, state: dict[str, Any]) -> None:
            """Continue from a checkpoint's :meth:`state` (missing keys keep their start)."""
            self.cost = float(state.get("cost", self.cost))
            self.interventions = int(state.get("interventions", self.interventions))
            self.fallbacks = int(state.get("fallbacks", self.fallbacks))
            self.backup_steps = int(state.get("backup_steps", self.backup_steps))
            self.episodes = int(state.get("episodes", self.episodes))
            self.curve = list(state.get("curve", self.curve))
            best = state.get("best_score")
            self.best_score = -np.inf if best is None else float(best)

        def _on_training_start(self) -> None:
            from .progress import progress_bar

            self.reward_sum, self.reward_steps = 0.0, 0

            n = int(self.model.num_timesteps)
            self.start_timesteps, self.t0 = n, time.perf_counter()
            self.next_eval = (n // self.cfg.eval_every + 1) * self.cfg.eval_every
            every = self.cfg.checkpoint_interval
            self.next_checkpoint = (n // every + 1) * every
            self.bar = progress_bar(total=self.cfg.total_timesteps, initial=n, unit="step",
                                    desc=f"train {self.cfg.algo}", disable=not self.progress)

        def close_bar(self) -> None:
            if self.bar is not None:
                self.bar.close()
                self.bar = None

        def _on_step(self) -> bool:
            infos = self.locals.get("infos", [])
            dones = self.locals.get("dones", np.zeros(len(infos), bool))
            rewards = self.locals.get("rewards")
            if rewards is not None:       # per-step reward, logged at each evaluation
                self.reward_sum += float(np.sum(rewards))
                self.reward_steps += len(rewards)
            if self.episode is None:
                self.episode = np.zeros((len(infos), 3))     # cost, interventions, fallbacks
            for k, info in enumerate(infos):
                c = float(info.get("cost", 0.0))
                self.cost += c
                self.episode[k, 0] += c
                sf = info.get("safety_filter")
                if sf is not None:
                    self.interventions += int(sf["intervened"])
                    self.fallbacks += int(sf["fallback"])
                    self.backup_steps += int(bool(sf.get("backup")))
                    self.episode[k, 1] += int(sf["intervened"])
                    self.episode[k, 2] += int(sf["fallback"])
                if dones[k]:
                    self.episodes += 1
                    self.finished.append((*self.episode[k], info.get("failure") is None))
                    self.episode[k] = 0.0
            log = self.logger.record
            if self.finished:
                ep = np.array(self.finished, dtype=float)
                log("rollout/ep_cost_mean", float(ep[:, 0].mean()))
                log("rollout/ep_interventions_mean", float(ep[:, 1].mean()))
                log("rollout/ep_fallbacks_mean", float(ep[:, 2].mean()))
                log("rollout/success_rate", float(ep[:, 3].mean()))
            log("safety/violation_steps", self.cost)
            log("safety/filter_interventions", self.interventions)
            log("safety/filter_fallbacks", self.fallbacks)
            log("safety/filter_backup_steps", self.backup_steps)
            if self.bar is not None:
                self.bar.update(self.cfg.n_envs)
            if self.num_timesteps >= self.next_eval:
                self.next_eval = (self.num_timesteps // self.cfg.eval_every + 1) * \
                    self.cfg.eval_every
                if self.num_timesteps < self.cfg.total_timesteps:  # the last one: train's
                    self._eval()
            if self.num_timesteps >= self.next_checkpoint:
                every = self.cfg.checkpoint_interval
                self.next_checkpoint = (self.num_timesteps // every + 1) * every
                if self.save_checkpoint is not None:
                    if self.num_timesteps < self.cfg.total_timesteps:  # else: train's last one
                        self.save_checkpoint()
                else:
                    ck = self.out / "checkpoints"
                    ck.mkdir(exist_ok=True)
                    self.model.save(ck / f"model_{self.num_timesteps}.zip")
            return True

        def _eval(self) -> None:
            s = self.evaluate(self.model)
            row = {"timesteps": int(self.num_timesteps), "eval_reward_tracking": None,
                   "success_rate": s["success_rate"], "reached_rate": s.get("reached_rate"),
                   "mean_steps": s["mean_steps"],
                   "rms_pos_error": s["rms_pos_error"], "train_cost": self.cost,
                   "interventions": self.interventions, "fallbacks": self.fallbacks,
                   "backup_steps": self.backup_steps, "fps": (self.num_timesteps - self.start_timesteps)
                   / max(time.perf_counter() - self.t0, 1e-9)}
            self.curve.append(row)
            self.logger.record("eval/success_rate", s["success_rate"])
            self.logger.record("eval/mean_steps", s["mean_steps"])
            self.logger.record("train/episode_cost", self.cost)
            self.logger.record("train/filter_interventions", self.interventions)
            self.logger.record("train/filter_fallbacks", self.fallbacks)
            # SB3 logs reward and fps when episodes end (SAC/TD3: only then): these rows come
            # at every evaluation, so a run whose episodes never end still has both
            if self.reward_steps:
                self.logger.record("train/step_reward_mean", self.reward_sum / self.reward_steps)
            self.logger.record("time/fps_since_start", row["fps"])
            self.logger.dump(self.num_timesteps)
            self.reward_sum, self.reward_steps = 0.0, 0
            score = s["mean_steps"] - 100 * s["rms_pos_error"]
            if score > self.best_score:
                self.best_score = score
                self.model.save(self.out / "best_model.zip")

        def _on_training_end(self) -> None:
            self.logger.record("safety/violation_steps", self.cost)
            self.logger.record("safety/filter_interventions", self.interventions)
            self.logger.record("safety/filter_fallbacks", self.fallbacks)
            self.logger.record("safety/filter_backup_steps", self.backup_steps)
            self.close_bar()

    TrainingProgress.__module__ = __name__
    TrainingProgress.__qualname__ = "TrainingProgress"
    return TrainingProgress


def __getattr__(name: str) -> Any:
    # PEP 562: ``TrainingProgress`` subclasses SB3's BaseCallback, so it is built when first used
    # rather than when this module is imported (SB3 imports torch, about a second).
    if name == "TrainingProgress":
        return _training_progress_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def train(cfg: TrainConfig, progress: bool = True) -> dict:
    """Train, evaluate, save; returns the final evaluation summary.

    With ``cfg.resume`` it continues from that folder's newest complete checkpoint
    (:func:`find_resume_checkpoint`; printed) up to ``cfg.total_timesteps`` steps in all.
    Checkpoints go to ``cfg.out/checkpoints`` (see :func:`save_checkpoint`); Ctrl-C or SIGTERM
    saves one and raises :class:`TrainingInterrupted`.

    Warns (``RuntimeWarning``) when ``cfg.device`` asks for CUDA that PyTorch does not find
    (:func:`cuda_warning`): Stable-Baselines3 then trains on the CPU."""
    cfg.validate()
    device_note = cuda_warning(cfg.device)
    if device_note is not None:
        warnings.warn(device_note, RuntimeWarning, stacklevel=2)
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    start = find_resume_checkpoint(cfg.resume) if cfg.resume else None
    _save_atomically(out / "config.json",
                     lambda p: p.write_text(json.dumps(asdict(cfg), indent=2)))
    if start is not None:
        which = "the newest complete checkpoint" if start.seq >= 0 else "the finished run's model"
        print(f"resuming from {start.path} ({which}, step {start.step} of "
              f"{cfg.total_timesteps})", flush=True)
    offset = 0 if start is None else start.step
    thunks = [make_env(cfg, k, offset) for k in range(cfg.n_envs)]
    envs = SubprocVecEnv(thunks) if cfg.n_envs > 1 else DummyVecEnv(thunks)
    if start is not None:     # the saved normaliser, statistics and settings, on the new envs
        venv = VecNormalize.load(str(start.vecnormalize), envs)
    else:
        venv = VecNormalize(envs, norm_obs=True, norm_reward=False, clip_obs=10.0)
    algo = _algo_class(cfg.algo)
    kwargs = dict(cfg.algo_kwargs)
    relabel = cfg.safety_filter and cfg.train_on == "executed"
    custom: dict[str, Any] = {}
    if relabel:
        from .executed_actions import ExecutedActionRolloutBuffer, executed_action_algorithm
        if cfg.algo == "ppo":
            kwargs["rollout_buffer_class"] = ExecutedActionRolloutBuffer
            custom["rollout_buffer_class"] = ExecutedActionRolloutBuffer
        else:
            algo = executed_action_algorithm(algo)
    if start is not None:
        model = algo.load(start.model, env=venv, device=cfg.device,
                          custom_objects=custom or None)
        if isinstance(model, OffPolicyAlgorithm):
            if start.replay_buffer is not None:
                _load_replay_buffer(model, start.replay_buffer)
            else:
                warnings.warn(f"{start.path} holds no replay buffer (only the newest checkpoint "
                              f"keeps one, and none with --no-replay-buffer): {cfg.algo} "
                              "continues with an empty one", RuntimeWarning, stacklevel=2)
    else:
        model = algo("MlpPolicy", venv, seed=cfg.seed, device=cfg.device, verbose=0, **kwargs)
    model.set_logger(_make_logger(out / "logs", cfg.tensorboard,
                                  _csv_suffix(out / "logs", None if start is None else start.step)))

    cb: Any = _training_progress_class()(
        cfg, out, lambda m: _evaluate(m, venv, cfg, cfg.eval_episodes), progress=progress)
    cb.save_checkpoint = lambda: save_checkpoint(out, model, venv, cb.state(),
                                                 cfg.save_replay_buffer)
    if start is not None:
        cb.restore(start.state)
    callbacks = [cb]
    if relabel and cfg.algo == "ppo":
        from .executed_actions import ExecutedActionCallback
        callbacks.append(ExecutedActionCallback())
    steps_before = int(model.num_timesteps)
    t_learn = time.perf_counter()
    try:
        with _sigterm_interrupts():
            model.learn(total_timesteps=cfg.total_timesteps - steps_before,
                        callback=CallbackList(callbacks), reset_num_timesteps=start is None)
    except KeyboardInterrupt as exc:
        cb.close_bar()
        signum = getattr(exc, "signum", signal.SIGINT)
        saved: Path | None = None
        with _signals_held():
            try:
                saved = save_checkpoint(out, model, venv, cb.state(), cfg.save_replay_buffer)
            except Exception as save_exc:  # noqa: BLE001  (report it; the interrupt goes on)
                print(f"warning: could not save a checkpoint: {save_exc}", file=sys.stderr)
            with contextlib.suppress(Exception):
                model.logger.dump(model.num_timesteps)
                venv.close()
        raise TrainingInterrupted(signum, saved, out, int(model.num_timesteps)) from None
    t_learn = time.perf_counter() - t_learn
    model.logger.dump(model.num_timesteps)       # the last values, whatever SB3's log interval
    with _signals_held():
        last = save_checkpoint(out, model, venv, cb.state(), cfg.save_replay_buffer)
        _save_atomically(out / "model.zip", lambda p: model.save(p))
        _save_atomically(out / "vecnormalize.pkl", lambda p: venv.save(str(p)))
    try:
        with _sigterm_interrupts():
            final = _evaluate(model, venv, cfg, cfg.eval_episodes, progress=progress)
    except KeyboardInterrupt as exc:
        raise TrainingInterrupted(getattr(exc, "signum", signal.SIGINT), last, out,
                                  int(model.num_timesteps)) from None
    final.update(train_cost=cb.cost, interventions=cb.interventions, fallbacks=cb.fallbacks,
                 backup_steps=cb.backup_steps, timesteps=int(model.num_timesteps), train_episodes=cb.episodes,
                 train_steps_per_s=(model.num_timesteps - steps_before) / t_learn,
                 checkpoint=str(last), resumed_from=None if start is None else str(start.path))
    # the final evaluation competes for best_model.zip like the ones during training
    score = final["mean_steps"] - 100 * final["rms_pos_error"]
    if score > cb.best_score:
        cb.best_score = score
        _save_atomically(out / "best_model.zip", lambda p: model.save(p))
    curve = cb.curve
    curve.append({"timesteps": int(model.num_timesteps), "success_rate": final["success_rate"],
                  "reached_rate": final["reached_rate"], "mean_steps": final["mean_steps"], "rms_pos_error": final["rms_pos_error"],
                  "train_cost": cb.cost, "interventions": cb.interventions,
                  "fallbacks": cb.fallbacks, "backup_steps": cb.backup_steps})
    text = json.dumps({"final": final, "curve": curve}, indent=2, default=float)
    _save_atomically(out / "eval.json", lambda p: p.write_text(text))
    _plot_curve(curve, out / "learning_curve.png", cfg)
    venv.close()
    return final


def _csv_suffix(folder: Path, resumed_at: int | None) -> str:
    """"" for ``progress.csv``; a resumed run keeps an earlier one and writes
    ``progress_from_<N>.csv`` (``_from_<N>.<k>`` if that is taken too)."""
    if resumed_at is None or not (folder / "progress.csv").exists():
        return ""
    suffix, k = f"_from_{resumed_at}", 0
    while (folder / f"progress{suffix}.csv").exists():
        k += 1
        suffix = f"_from_{resumed_at}.{k}"
    return suffix


def _make_logger(folder: Path, tensorboard: bool, csv_suffix: str = "") -> Logger:
    """SB3 logger writing ``progress<csv_suffix>.csv`` and, if asked, TensorBoard event files."""
    from stable_baselines3.common.logger import Logger, make_output_format

    folder.mkdir(parents=True, exist_ok=True)
    formats = ["csv"]
    if tensorboard:
        try:
            import tensorboard as _tensorboard  # noqa: F401  (not the flag of the same name)
        except ImportError:
            raise ValueError("TensorBoard logging needs the tensorboard package: "
                             f"{TRAIN_EXTRA} (or pip install tensorboard), or pass "
                             "--no-tensorboard") from None
        formats.append("tensorboard")
    return Logger(str(folder), [make_output_format(f, str(folder), csv_suffix) for f in formats])


def _plot_curve(curve: list[dict], path: Path, cfg: TrainConfig) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [c["timesteps"] for c in curve]
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.7))
    ax[0].plot(t, [c["success_rate"] for c in curve], "o-", label="held (grasp kept)")
    ax[0].plot(t, [np.nan if c.get("reached_rate") is None else c["reached_rate"]
                   for c in curve], "s--",
               label="reached (held, and at the reference at the end)")
    ax[0].set_ylim(-0.05, 1.05)
    ax[0].set_ylabel("share of evaluation episodes")
    ax[0].legend(fontsize=7)
    ax[1].plot(t, [c["rms_pos_error"] for c in curve], "o-")
    ax[1].set_ylabel("evaluation RMS ‖e_p‖ [m]")
    ax[2].plot(t, [c["mean_steps"] for c in curve], "o-")
    ax[2].set_ylabel("evaluation episode length [steps]")
    ax[3].plot(t, [c["train_cost"] for c in curve], "o-", label="violation steps")
    ax[3].plot(t, [c["interventions"] for c in curve], "s-", label="filter interventions")
    if any(c.get("backup_steps") for c in curve):   # the filter's backup drove the nominal
        ax[3].plot(t, [c.get("backup_steps", 0) for c in curve], "^-", label="backup steps")
    ax[3].set_ylabel("cumulative count in training\n(all steps so far)")
    ax[3].legend(fontsize=7)
    for a in ax:
        a.set_xlabel("timesteps")
    if len(curve) == 1:
        ax[0].annotate("one evaluation (the final one): pass --eval-every N\nfor points "
                       "during training", (0.02, 0.04), xycoords="axes fraction", fontsize=7)
    fig.suptitle(f"{cfg.algo} on {cfg.env}" + (" with the safety filter" if cfg.safety_filter
                                               else "") + (f", residual on {cfg.residual}"
                                                           if cfg.residual else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Settings from a YAML (``.yaml``/``.yml``) or JSON file: a mapping with
    :class:`TrainConfig`'s field names (the flags with ``_``)."""
    p = Path(path)
    text = p.read_text()
    if p.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ValueError("YAML config files need PyYAML: pip install 'blindgrasp-gym[train]' "
                             "(or pyyaml), or use a .json file") from None
        try:
            values = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"--config {p} is not valid YAML: {exc}") from None
    else:
        try:
            values = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--config {p} is not valid JSON: {exc}") from None
    if not isinstance(values, dict):
        raise ValueError(f"--config {p} must hold a mapping of settings, got "
                         f"{type(values).__name__}")
    return values


def config_from_args(args: argparse.Namespace, base: dict[str, Any] | None = None) -> TrainConfig:
    """Merge a config file's values (``base``) with the command-line flags that were given."""
    values = dict(base or {})
    unknown = sorted(set(values) - set(TrainConfig.__dataclass_fields__))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown} in the config file; accepted: "
                         f"{sorted(TrainConfig.__dataclass_fields__)}")
    for k, v in vars(args).items():
        if k in TrainConfig.__dataclass_fields__ and v is not None:
            values[k] = v
    return TrainConfig(**values)
