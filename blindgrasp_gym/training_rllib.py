"""Ray RLlib training on the BlindGrasp tasks: ``blindgrasp train --engine rllib``.

The same run as the Stable-Baselines3 engine of :mod:`blindgrasp_gym.training`, with RLlib's PPO
(its new API stack: ``RLModule``, ``Learner``, ``EnvRunner`` and connectors, on the CPU or a GPU):

* the environment is built by the same wrappers (the filter with ``safety_filter``, the
  correction penalty, then :class:`~blindgrasp_gym.training.NormalizedTorque` or
  :class:`~blindgrasp_gym.training.ResidualTorque`), registered with
  ``ray.tune.registry.register_env``; actions are in [−1, 1] and map to torques through
  :func:`~blindgrasp_gym.training.action_to_torque` / ``residual_to_torque`` as with SB3, so
  policies of both engines act on the same scale;
* observations are normalised by RLlib's ``MeanStdFilter`` connector (running mean and
  standard deviation, clipped to ±10, as SB3's ``VecNormalize`` does here);
* with the filter and ``train_on="executed"`` the episodes store the executed action
  (``info["executed_action"]``) and its log-probability under the policy that sampled, as
  :class:`~blindgrasp_gym.executed_actions.ExecutedActionRolloutBuffer` does for SB3's PPO;
* ``n_envs`` > 1 samples with that many env runners (Ray actors); 1 samples in the driver.
  Ray is started locally (127.0.0.1, no dashboard) for the run and shut down at its end,
  unless the process already had a Ray session.

``out`` gets ``config.json`` (the :class:`~blindgrasp_gym.training.TrainConfig` fields plus
``"engine": "rllib"``), ``checkpoints/step_<N>/`` (RLlib's algorithm checkpoint and
``state.json``; written in a temporary folder renamed into place), ``eval.json``
(``{"final", "curve"}`` as the SB3 engine writes; ``final["best_checkpoint"]`` is the checkpoint
of the best evaluation, by the score of SB3's ``best_model.zip``), ``learning_curve.png`` and ``logs/progress.csv``
(plus TensorBoard event files with ``tensorboard``). The final evaluation runs
:func:`blindgrasp_gym.evaluation.run_episode` with the policy loaded back from the last checkpoint
(:func:`load_rllib_agent`, also ``blindgrasp evaluate --agent rllib:DIR``).

``resume`` continues a run from its newest checkpoint (``Algorithm.restore_from_path``: the
module, optimizer, connector statistics and step counters) up to ``total_timesteps`` in all.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import inspect
import json
import math
import os
import re
import shutil
import signal
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from .agents.base import Policy
from .training import (RESUME_MAY_CHANGE, CorrectionPenalty, NormalizedTorque, PolicyTorques,
                       checkpoint_folders,
                       ResidualTorque, TrainConfig, TrainingInterrupted, _flag, _plot_curve,
                       _save_atomically, _signals_held, _sigterm_interrupts, _spaces_text,
                       check_trained_hand, cuda_warning, training_filter_kwargs)

if TYPE_CHECKING:
    from ray.rllib.algorithms.algorithm import Algorithm

__all__ = ["ENGINES", "RLLIB_EXTRA", "RLLIB_ALGOS", "require_rllib_extra", "validate_rllib",
           "resume_config_rllib", "saved_engine", "train_rllib", "RLlibAgent",
           "load_rllib_agent", "list_rllib_checkpoints", "save_rllib_checkpoint"]

ENGINES = ("sb3", "rllib")
RLLIB_ALGOS = ("ppo",)
#: The install command of what ``--engine rllib`` and ``rllib:DIR`` agents need.
RLLIB_EXTRA = 'pip install -e ".[rllib]"'
ENV_NAME = "blindgrasp-train"
_CHECKPOINT_NAME = re.compile(r"step_(\d+)(?:\.(\d+))?")
# SB3's PPO defaults (n_steps 2048 per env, batch 64, 10 epochs, λ 0.95, clip 0.2, lr 3e-4,
# 64×64 tanh networks), so that the two engines start from the same hyperparameters
_PPO_DEFAULTS: dict[str, Any] = {"lr": 3e-4, "gamma": 0.99, "lambda_": 0.95, "clip_param": 0.2,
                                 "num_epochs": 10, "minibatch_size": 64, "use_kl_loss": False,
                                 "entropy_coeff": 0.0, "vf_loss_coeff": 0.5,
                                 "vf_clip_param": float("inf"), "grad_clip": 0.5}
_ALGO_KWARGS_SET_BY_TRAIN = {"model_config": "the 64×64 tanh MLP", "learner_class": "RLlib",
                             "learner_connector": "the executed-action relabelling"}


@contextlib.contextmanager
def _quiet_rllib() -> Iterator[None]:
    """RLlib's deprecation and "new API stack" notices (logged as warnings by its loggers, and
    as ``DeprecationWarning``) left out inside the block; its errors still show."""
    import logging

    loggers = [logging.getLogger(n) for n in ("ray.rllib", "ray.tune")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def require_rllib_extra() -> None:
    """``ImportError`` with the install command when Ray RLlib or PyTorch cannot be imported
    (Ray core alone, the [distributed] extra, has no RLlib dependencies)."""
    from .distributed import LOCAL, RayError, import_ray

    need = "--engine rllib and rllib:DIR agents need Ray RLlib and PyTorch"
    try:     # imports Ray as --ray does: a local instance then stays on 127.0.0.1
        import_ray(LOCAL)
    except RayError:
        raise ImportError(f"{need} (Ray is not installed): {RLLIB_EXTRA}") from None
    try:
        import ray.rllib  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"{need} ({exc}): {RLLIB_EXTRA}") from None


def saved_engine(folder: str | Path) -> str | None:
    """The ``engine`` in ``folder/config.json`` ("sb3" for a file without one; None when there
    is no readable configuration)."""
    f = Path(folder) / "config.json"
    try:
        saved = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return str(saved.get("engine", "sb3")) if isinstance(saved, dict) else None


def _ppo_training_params() -> list[str]:
    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
    from ray.rllib.algorithms.ppo import PPOConfig

    params = {**inspect.signature(AlgorithmConfig.training).parameters,
              **inspect.signature(PPOConfig.training).parameters}
    return sorted(k for k in params if k not in ("self", "kwargs")
                  and k not in _ALGO_KWARGS_SET_BY_TRAIN)


def validate_rllib(cfg: TrainConfig) -> None:
    """:meth:`TrainConfig.validate` for the RLlib engine: the same checks of the settings,
    PPO only, RLlib's names in ``algo_kwargs`` (``PPOConfig.training``'s keywords, e.g.
    ``train_batch_size_per_learner``, ``minibatch_size``, ``num_epochs``, ``lr``), and a
    ``resume`` folder written by this engine."""
    require_rllib_extra()
    if cfg.algo not in RLLIB_ALGOS:
        raise ValueError(f"--engine rllib trains {' or '.join(RLLIB_ALGOS)} only, got --algo "
                         f"{cfg.algo}; use --engine sb3 for {cfg.algo}")
    try:     # the shared checks; the Stable-Baselines3 ones (extra, kwargs, resume) are not ours
        replace(cfg, algo_kwargs={}, resume=None, tensorboard=False).validate()
    except ImportError:
        pass     # require_train_extra: the SB3 engine's packages, not needed here
    if cfg.tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise ValueError("TensorBoard logging needs the tensorboard package (pip install "
                         "tensorboard), or pass --no-tensorboard")
    if cfg.algo_kwargs:
        accepted = _ppo_training_params()
        fixed = sorted(k for k in cfg.algo_kwargs if k in _ALGO_KWARGS_SET_BY_TRAIN)
        if fixed:
            raise ValueError(f"--algo-kwargs cannot set {fixed}: " + ", ".join(
                f"{k} comes from {_ALGO_KWARGS_SET_BY_TRAIN[k]}" for k in fixed))
        unknown = sorted(set(cfg.algo_kwargs) - set(accepted))
        if unknown:
            raise ValueError(f"unknown --algo-kwargs key(s) {unknown} for RLlib's PPO "
                             f"(PPOConfig.training and AlgorithmConfig.training); accepted: {accepted}")
    if cfg.resume is not None:
        start = _newest_checkpoint(Path(cfg.resume))
        if start.step >= cfg.total_timesteps:
            raise ValueError(f"--resume {cfg.resume}: its newest checkpoint ({start.path}) is "
                             f"already at step {start.step} of --total-timesteps "
                             f"{cfg.total_timesteps}: pass --total-timesteps above "
                             f"{start.step} to train further")


def _read_config(d: Path, flag: str) -> TrainConfig:
    """The :class:`TrainConfig` of ``d/config.json`` written by this engine."""
    f = d / "config.json"
    if not f.is_file():
        raise ValueError(f"{flag} {d} has no config.json (the settings the run was trained with)")
    try:
        saved = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} {d}: config.json is not valid JSON: {exc}") from None
    if not isinstance(saved, dict):
        raise ValueError(f"{flag} {d}: config.json holds no mapping of settings")
    engine = saved.pop("engine", "sb3")
    if engine != "rllib":
        raise ValueError(f"{flag} {d} was trained with --engine {engine}, not rllib"
                         + (f": load it as sb3:{d}" if flag == "rllib:" else ""))
    unknown = sorted(set(saved) - set(TrainConfig.__dataclass_fields__))
    if unknown:
        raise ValueError(f"{flag} {d}: config.json has unknown setting(s) {unknown} (written by "
                         "another version of blindgrasp-gym?)")
    return TrainConfig(**saved)


def resume_config_rllib(resume: str | Path, overrides: dict[str, Any] | None = None
                        ) -> TrainConfig:
    """:func:`blindgrasp_gym.training.resume_config` for a run of this engine: the settings of
    ``resume/config.json``; ``overrides`` may change only
    :data:`~blindgrasp_gym.training.RESUME_MAY_CHANGE`."""
    d = Path(resume)
    if not d.is_dir():
        raise ValueError(f"--resume {d}: no such folder; pass the --out folder of a previous "
                         "run (it holds config.json and checkpoints/)")
    saved = asdict(_read_config(d, "--resume"))
    for k, v in (overrides or {}).items():
        if k == "resume" or k in RESUME_MAY_CHANGE or json.dumps(v, sort_keys=True) == \
                json.dumps(saved.get(k), sort_keys=True):
            continue
        raise ValueError(f"--resume {d} was trained with {k}={json.dumps(saved.get(k))} (its "
                         f"config.json) and {_flag(k)} gives {json.dumps(v)}: leave {_flag(k)} "
                         f"out to resume; a resumed run may change only "
                         f"{', '.join(_flag(n) for n in RESUME_MAY_CHANGE)}")
    given = {k: v for k, v in (overrides or {}).items() if k in RESUME_MAY_CHANGE}
    values = {**saved, **given, "resume": str(d)}
    values["out"] = str(given.get("out", d))
    return TrainConfig(**values)


# --------------------------------------------------------------------------------------------
# checkpoints

@dataclass(frozen=True)
class RLlibCheckpoint:
    """``path`` (``checkpoints/step_<N>[.<seq>]``) holds RLlib's algorithm checkpoint and
    ``state.json`` (the step count, the training totals and the curve)."""

    path: Path
    step: int
    seq: int = 0
    state: dict = field(default_factory=dict, compare=False)


def list_rllib_checkpoints(folder: str | Path) -> list[RLlibCheckpoint]:
    """The complete checkpoints in ``folder/checkpoints``, oldest first."""
    return [RLlibCheckpoint(*c) for c in checkpoint_folders(folder, ("rllib_checkpoint.json",))]


def _newest_checkpoint(d: Path) -> RLlibCheckpoint:
    found = list_rllib_checkpoints(d)
    if not found:
        raise ValueError(f"{d} has no complete RLlib checkpoint (checkpoints/step_<N>/ with "
                         "rllib_checkpoint.json and state.json): pass the --out folder of a "
                         "`blindgrasp train --engine rllib` run")
    return found[-1]


def save_rllib_checkpoint(out: str | Path, algo: Algorithm, step: int,
                          state: dict[str, Any]) -> Path:
    """``algo.save_to_path`` and ``state.json`` into ``out/checkpoints/step_<step>/`` through a
    temporary folder renamed into place (a checkpoint folder is complete or absent)."""
    ck = Path(out).resolve() / "checkpoints"
    ck.mkdir(parents=True, exist_ok=True)
    for stale in ck.glob(".tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    name, seq = f"step_{step}", 0
    while (ck / name).exists():
        seq += 1
        name = f"step_{step}.{seq}"
    tmp = ck / f".tmp-{os.getpid()}-{name}"
    try:
        algo.save_to_path(str(tmp))
        (tmp / "state.json").write_text(json.dumps(
            {**state, "timesteps": step, "engine": "rllib",
             "saved": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=2, default=float))
        os.replace(tmp, ck / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ck / name


# --------------------------------------------------------------------------------------------
# the environment and the callbacks (they run in the env runners)

def _make_train_env(env_config: dict[str, Any]) -> gym.Env:
    """The training env of ``env_config["cfg"]`` (a :class:`TrainConfig` as a dict): the base env,
    the filter (and correction penalty), then the [−1, 1] action wrapper of the SB3 engine."""
    import blindgrasp_gym  # noqa: F401  (registers the ids in the env runners)

    from .wrappers import GraspSafetyFilter

    cfg = TrainConfig(**env_config["cfg"])
    env: gym.Env = gym.make(cfg.env, **cfg.env_kwargs)
    if cfg.safety_filter:
        env = GraspSafetyFilter(env, **training_filter_kwargs(cfg))
        if cfg.correction_penalty:
            env = CorrectionPenalty(env, cfg.correction_penalty)
    if cfg.residual is not None:
        return ResidualTorque(env, cfg.residual, cfg.residual_scale)
    return NormalizedTorque(env)


def _gaussian_logp(x: np.ndarray, dist_inputs: np.ndarray) -> float:
    """log N(x; μ, diag σ²) with ``dist_inputs`` = [μ, log σ] (RLlib's ``TorchDiagGaussian``)."""
    m = x.shape[-1]
    mu, log_std = dist_inputs[:m], dist_inputs[m:]
    z = (x - mu) / np.exp(log_std)
    return float(np.sum(-0.5 * z * z - log_std - 0.5 * np.log(2 * np.pi)))


def _callbacks_class(relabel: bool) -> type:
    """An ``RLlibCallback`` that sums the safety counts of each episode (violation steps
    ``info["cost"]``, filter interventions, fallbacks and backup steps, success) into the env runners'
    metrics and, with ``relabel``, stores the executed action and its log-probability."""
    from ray.rllib.callbacks.callbacks import RLlibCallback
    from ray.rllib.core.columns import Columns

    class SafetyMetrics(RLlibCallback):
        def on_episode_step(self, *, episode: Any, metrics_logger: Any = None,
                            **kwargs: Any) -> None:
            info = episode.get_infos(-1)
            sf = info.get("safety_filter")
            if metrics_logger is not None:
                metrics_logger.log_value("bg_cost", float(info.get("cost", 0.0)), reduce="sum")
                metrics_logger.log_value("bg_steps", 1, reduce="sum")
                if sf is not None:
                    metrics_logger.log_value("bg_interventions", int(sf["intervened"]),
                                             reduce="sum")
                    metrics_logger.log_value("bg_fallbacks", int(sf["fallback"]), reduce="sum")
                    metrics_logger.log_value("bg_backup_steps", int(bool(sf.get("backup"))),
                                             reduce="sum")
            executed = info.get("executed_action")
            if relabel and executed is not None:
                a = np.asarray(executed, dtype=np.float32)
                inputs = np.asarray(episode.get_extra_model_outputs(
                    Columns.ACTION_DIST_INPUTS, -1), dtype=np.float64)
                episode.set_actions(new_data=a, at_indices=-1)
                episode.set_extra_model_outputs(key=Columns.ACTION_LOGP,
                                                new_data=np.float32(_gaussian_logp(a, inputs)),
                                                at_indices=-1)

        def on_episode_end(self, *, episode: Any, metrics_logger: Any = None,
                           **kwargs: Any) -> None:
            if metrics_logger is None:
                return
            info = episode.get_infos(-1)
            metrics_logger.log_value("bg_episodes", 1, reduce="sum")
            metrics_logger.log_value("bg_held", int(info.get("failure") is None), reduce="sum")

    return SafetyMetrics


# --------------------------------------------------------------------------------------------
# the agent

class RLlibAgent(Policy):
    """A PPO ``RLModule`` trained by :func:`train_rllib` as a BlindGrasp policy on the raw env.

    The observation is normalised with the run's ``MeanStdFilter`` statistics (``mean``,
    ``std``, clipped to ±``clip``), the module's deterministic action (the Gaussian's mean) is
    mapped to torques by :func:`~blindgrasp_gym.training.action_to_torque`, or
    :func:`~blindgrasp_gym.training.residual_to_torque` on ``cfg.residual``'s controller."""

    def __init__(self, env: gym.Env, module: Any, mean: np.ndarray, std: np.ndarray,
                 clip: float | None, cfg: TrainConfig) -> None:
        super().__init__(env)
        self.module, self.cfg = module, cfg
        self.mean, self.std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
        self.clip = clip
        self.torques = PolicyTorques(cfg, env)

    def reset(self) -> None:
        self.torques.reset()

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the module saw it in training (RLlib's ``MeanStdFilter``)."""
        x = (np.asarray(obs, np.float64) - self.mean) / (self.std + 1e-6)     # RLlib's SMALL_NUMBER
        if self.clip:
            x = np.clip(x, -self.clip, self.clip)
        return x.astype(np.float32)

    def action(self, obs: np.ndarray) -> np.ndarray:
        """The module's deterministic action in [−1, 1]^m (before the torque mapping)."""
        import torch
        from ray.rllib.core.columns import Columns

        with torch.no_grad():
            out = self.module.forward_inference(
                {Columns.OBS: torch.as_tensor(self.normalize(obs)[None])})
        inputs = out[Columns.ACTION_DIST_INPUTS][0].cpu().numpy()
        return np.clip(inputs[:self.n_joints], -1, 1).astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.torques(self.action(obs), obs)


def _checkpoint_of(path: Path) -> tuple[Path, Path]:
    """(checkpoint folder, run folder) of ``path``: a run's ``--out`` (its newest checkpoint)
    or one ``RUN/checkpoints/step_<N>``."""
    if (path / "rllib_checkpoint.json").is_file():
        return path, path.parent.parent if path.parent.name == "checkpoints" else path
    return _newest_checkpoint(path).path, path


def _load_normalizer(ck: Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(mean, std, clip) of the ``MeanStdFilter`` saved in the checkpoint ``ck``."""
    import pickle

    from ray.rllib.utils.filter import RunningStat

    f = ck / "env_runner" / "env_to_module_connector" / "MeanStdFilter" / "state.pkl"
    if not f.is_file():
        raise ValueError(f"{ck} has no MeanStdFilter state ({f.relative_to(ck)}): not a "
                         "checkpoint of `blindgrasp train --engine rllib`")
    with f.open("rb") as fh:
        state = pickle.load(fh)
    agent = next(iter(state.values()))
    rs = RunningStat.from_state(agent["running_stats"][0])
    clip = agent.get("clip_by_value")
    return np.asarray(rs.mean), np.asarray(rs.std), None if clip is None else float(clip)


def load_rllib_agent(path: str | Path, env: gym.Env) -> RLlibAgent:
    """Load ``DIR`` (a ``--engine rllib`` run: its newest checkpoint, or one
    ``checkpoints/step_<N>``) with the run's ``config.json`` as a policy for ``env``. A module of
    another hand, or of other observation or action sizes, is refused with a ``ValueError``.

    Loading unpickles the checkpoint, which can run arbitrary code: load only folders you
    trust."""
    d = Path(path).resolve()
    if not d.is_dir():
        raise ValueError(f"rllib:{path}: no such folder; train one with `blindgrasp train "
                         f"--engine rllib --out {path}`")
    require_rllib_extra()
    ck, run = _checkpoint_of(d)
    cfg = _read_config(run, "rllib:")
    env_id = check_trained_hand(cfg, env, f"rllib:{path} holds a module")
    from ray.rllib.core.rl_module.rl_module import RLModule

    module_dir = ck / "learner_group" / "learner" / "rl_module" / "default_policy"
    if not module_dir.is_dir():
        raise ValueError(f"{ck} has no RLModule (learner_group/learner/rl_module/"
                         "default_policy): not a checkpoint of `blindgrasp train --engine rllib`")
    with _quiet_rllib():
        module: Any = RLModule.from_checkpoint(str(module_dir))   # a TorchRLModule
    module.eval()
    want = (module.observation_space.shape, module.action_space.shape)
    have = (env.observation_space.shape, env.action_space.shape)
    if want != have:
        raise ValueError(f"rllib:{path} holds a module trained on {cfg.env} with env_kwargs "
                         f"{cfg.env_kwargs} ({_spaces_text(*want)}); {env_id} has "
                         f"{_spaces_text(*have)}: evaluate it on the env it was trained on")
    mean, std, clip = _load_normalizer(ck)
    if mean.shape != have[0]:
        raise ValueError(f"{ck} normalises observations of shape {mean.shape}; {env_id} has "
                         f"{have[0]}")
    return RLlibAgent(env, module, mean, std, clip, cfg)


def _evaluate(checkpoint: Path, cfg: TrainConfig, episodes: int) -> dict[str, Any]:
    """``episodes`` episodes (seeds 10 000, 10 001, …) of the policy loaded from ``checkpoint``
    (the filter in the loop when the run trained with it), summarised as the SB3 engine does."""
    from .evaluation import run_episode, summarise
    from .wrappers import GraspSafetyFilter

    env = gym.make(cfg.env, **cfg.env_kwargs)
    agent = load_rllib_agent(checkpoint, env)
    wrapped = (GraspSafetyFilter(env, **training_filter_kwargs(cfg)) if cfg.safety_filter
               else env)
    res = [run_episode(wrapped, agent, seed=10_000 + k, keep_trace=False)
           for k in range(episodes)]
    env.close()
    s = summarise(res)
    s["mean_steps"] = float(np.mean([r.steps for r in res]))
    return s


# --------------------------------------------------------------------------------------------
# training

def _mean_std_filter(env: Any, spaces: Any = None, device: Any = None) -> Any:
    """The env-to-module connector of the runs: RLlib's ``MeanStdFilter`` (clip ±10)."""
    from ray.rllib.connectors.env_to_module import MeanStdFilter

    return MeanStdFilter()


def _algo_config(cfg: TrainConfig) -> Any:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    runners = cfg.n_envs if cfg.n_envs > 1 else 0
    training = {**_PPO_DEFAULTS,
                "train_batch_size_per_learner": min(2048 * cfg.n_envs, cfg.total_timesteps),
                **cfg.algo_kwargs}
    training["minibatch_size"] = min(int(training["minibatch_size"]),
                                     int(training["train_batch_size_per_learner"]))
    gpus = 0
    if cfg.device != "cpu":
        import torch
        gpus = 1 if torch.cuda.is_available() else 0
    relabel = cfg.safety_filter and cfg.train_on == "executed"
    return (PPOConfig()
            .environment(ENV_NAME, env_config={"cfg": asdict(cfg)})
            .framework("torch")
            .env_runners(num_env_runners=runners, num_envs_per_env_runner=1,
                         rollout_fragment_length="auto",
                         env_to_module_connector=_mean_std_filter)
            .training(**training)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64],
                                                       fcnet_activation="tanh"))
            .learners(num_learners=0, num_gpus_per_learner=gpus)
            .callbacks(_callbacks_class(relabel))
            .reporting(metrics_num_episodes_for_smoothing=100)
            .debugging(seed=cfg.seed, log_level="ERROR"))


def _metric(result: dict[str, Any], key: str) -> float:
    """A summed env-runner metric of one iteration; 0 where RLlib has none (it reports NaN for a
    sum no episode or step fed)."""
    v = result.get("env_runners", {}).get(key, 0.0)
    try:
        x = float(v)
    except (TypeError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0


class _Log:
    """``logs/progress.csv`` (one row per RLlib iteration) and, if asked, TensorBoard."""

    FIELDS = ("timesteps", "iteration", "episode_return_mean", "episode_len_mean",
              "ep_cost_mean", "success_rate", "violation_steps", "filter_interventions",
              "filter_fallbacks", "filter_backup_steps", "policy_loss", "vf_loss", "entropy",
              "fps")

    def __init__(self, folder: Path, tensorboard: bool, resumed_at: int | None) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        name = "progress.csv"
        if resumed_at is not None and (folder / name).exists():
            name = f"progress_from_{resumed_at}.csv"
        self.file = (folder / name).open("w", newline="")
        self.csv = csv.DictWriter(self.file, self.FIELDS)
        self.csv.writeheader()
        self.tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter
            self.tb = SummaryWriter(str(folder))

    def write(self, row: dict[str, Any]) -> None:
        self.csv.writerow({k: row.get(k) for k in self.FIELDS})
        self.file.flush()
        if self.tb is not None:
            step = int(row["timesteps"])
            for k, v in row.items():
                if k != "timesteps" and v is not None and np.isfinite(v):
                    self.tb.add_scalar(f"rllib/{k}", v, step)

    def close(self) -> None:
        self.file.close()
        if self.tb is not None:
            self.tb.close()


def train_rllib(cfg: TrainConfig, progress: bool = True) -> dict[str, Any]:
    """Train RLlib's PPO as configured, checkpoint, evaluate; returns the final summary (the
    keys of :func:`blindgrasp_gym.training.train`'s). Ctrl-C or SIGTERM saves a checkpoint and
    raises :class:`~blindgrasp_gym.training.TrainingInterrupted`."""
    validate_rllib(cfg)
    device_note = cuda_warning(cfg.device)
    if device_note is not None:
        warnings.warn(device_note.replace("Stable-Baselines3", "RLlib"), RuntimeWarning,
                      stacklevel=2)
    from ray.tune.registry import register_env

    from .progress import progress_bar

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    start = _newest_checkpoint(Path(cfg.resume)) if cfg.resume else None
    text = json.dumps({**asdict(cfg), "engine": "rllib"}, indent=2)
    _save_atomically(out / "config.json", lambda p: p.write_text(text))
    if start is not None:
        print(f"resuming from {start.path} (the newest complete checkpoint, step {start.step} "
              f"of {cfg.total_timesteps})", flush=True)
    st = dict(start.state) if start is not None else {}
    totals = {k: float(st.get(k, 0)) for k in ("cost", "interventions", "fallbacks",
                                               "backup_steps", "episodes")}
    curve: list[dict[str, Any]] = list(st.get("curve", []))
    best = st.get("best_score")
    best_score = -np.inf if best is None else float(best)
    best_checkpoint: str | None = st.get("best_checkpoint")

    def state() -> dict[str, Any]:
        return {"algo": cfg.algo, "cost": totals["cost"],
                "interventions": int(totals["interventions"]),
                "fallbacks": int(totals["fallbacks"]),
                "backup_steps": int(totals["backup_steps"]), "episodes": int(totals["episodes"]),
                "curve": curve, "best_score": best_score if np.isfinite(best_score) else None,
                "best_checkpoint": best_checkpoint}

    register_env(ENV_NAME, _make_train_env)
    steps = 0 if start is None else start.step
    steps_before = steps
    log = _Log(out / "logs", cfg.tensorboard, None if start is None else start.step)
    bar = progress_bar(total=cfg.total_timesteps, initial=steps, unit="step",
                       desc=f"train {cfg.algo} (rllib)", disable=not progress)
    last: Path | None = None
    from .distributed import LOCAL, ray_session

    # a local Ray instance on 127.0.0.1, dashboard off, shut down at the end (as --ray starts
    # one); one CPU for the driver and one per env runner
    with ray_session(LOCAL, num_cpus=max(cfg.n_envs, 1) + 1):
        with _quiet_rllib():
            algo = _algo_config(cfg).build_algo()
        try:
            if start is not None:
                algo.restore_from_path(str(start.path.resolve()))
            next_eval = (steps // cfg.eval_every + 1) * cfg.eval_every
            every = cfg.checkpoint_interval
            next_ck = (steps // every + 1) * every
            t_learn = time.perf_counter()
            try:
                with _sigterm_interrupts():
                    while steps < cfg.total_timesteps:
                        result = algo.train()
                        now = int(_metric(result, "num_env_steps_sampled_lifetime")) or \
                            int(result.get("num_env_steps_sampled_lifetime", steps))
                        bar.update(now - steps)
                        steps = now
                        episodes = _metric(result, "bg_episodes")
                        for k, key in (("cost", "bg_cost"), ("interventions", "bg_interventions"),
                                       ("fallbacks", "bg_fallbacks"),
                                       ("backup_steps", "bg_backup_steps"),
                                       ("episodes", "bg_episodes")):
                            totals[k] += _metric(result, key)
                        learner = result.get("learners", {}).get("default_policy", {})
                        log.write({
                            "timesteps": steps, "iteration": result.get("training_iteration"),
                            "episode_return_mean": _metric(result, "episode_return_mean"),
                            "episode_len_mean": _metric(result, "episode_len_mean"),
                            "ep_cost_mean": (_metric(result, "bg_cost") / episodes
                                             if episodes else None),
                            "success_rate": (_metric(result, "bg_held") / episodes
                                             if episodes else None),
                            "violation_steps": totals["cost"],
                            "filter_interventions": totals["interventions"],
                            "filter_fallbacks": totals["fallbacks"],
                            "filter_backup_steps": totals["backup_steps"],
                            "policy_loss": float(learner.get("policy_loss", np.nan)),
                            "vf_loss": float(learner.get("vf_loss", np.nan)),
                            "entropy": float(learner.get("entropy", np.nan)),
                            "fps": (steps - steps_before) / max(time.perf_counter() - t_learn,
                                                                1e-9)})
                        if steps >= cfg.total_timesteps:
                            break
                        if steps >= next_ck:
                            next_ck = (steps // every + 1) * every
                            last = save_rllib_checkpoint(out, algo, steps, state())
                        if steps >= next_eval:
                            next_eval = (steps // cfg.eval_every + 1) * cfg.eval_every
                            ck = last if last is not None and last.name.startswith(
                                f"step_{steps}") else save_rllib_checkpoint(out, algo, steps,
                                                                            state())
                            s = _evaluate(ck, cfg, cfg.eval_episodes)
                            curve.append(_curve_row(steps, s, totals))
                            score = s["mean_steps"] - 100 * s["rms_pos_error"]
                            if score > best_score:
                                best_score, best_checkpoint = score, str(ck)
            except KeyboardInterrupt as exc:
                bar.close()
                saved: Path | None = None
                with _signals_held():
                    try:
                        saved = save_rllib_checkpoint(out, algo, steps, state())
                    except Exception as save_exc:  # noqa: BLE001  (report it; go on)
                        print(f"warning: could not save a checkpoint: {save_exc}", file=sys.stderr)
                raise TrainingInterrupted(getattr(exc, "signum", signal.SIGINT), saved, out,
                                          steps) from None
            t_learn = time.perf_counter() - t_learn
            bar.close()
            with _signals_held():
                last = save_rllib_checkpoint(out, algo, steps, state())
        finally:
            log.close()
            algo.stop()
    final = _evaluate(last, cfg, cfg.eval_episodes)
    final.update(train_cost=totals["cost"], interventions=int(totals["interventions"]),
                 fallbacks=int(totals["fallbacks"]),
                 backup_steps=int(totals["backup_steps"]), timesteps=steps,
                 train_episodes=int(totals["episodes"]),
                 train_steps_per_s=(steps - steps_before) / max(t_learn, 1e-9),
                 checkpoint=str(last), resumed_from=None if start is None else str(start.path),
                 engine="rllib")
    # the final evaluation competes for the best checkpoint like the ones during training
    score = final["mean_steps"] - 100 * final["rms_pos_error"]
    if score > best_score:
        best_score, best_checkpoint = score, str(last)
    final["best_checkpoint"] = best_checkpoint
    curve.append(_curve_row(steps, final, totals))
    text = json.dumps({"final": final, "curve": curve}, indent=2, default=float)
    _save_atomically(out / "eval.json", lambda p: p.write_text(text))
    _plot_curve(curve, out / "learning_curve.png", cfg)
    return final


def _curve_row(steps: int, s: dict[str, Any], totals: dict[str, float]) -> dict[str, Any]:
    return {"timesteps": int(steps), "success_rate": s["success_rate"],
            "reached_rate": s.get("reached_rate"), "mean_steps": s["mean_steps"],
            "rms_pos_error": s["rms_pos_error"], "train_cost": totals["cost"],
            "interventions": int(totals["interventions"]), "fallbacks": int(totals["fallbacks"]),
            "backup_steps": int(totals["backup_steps"])}
