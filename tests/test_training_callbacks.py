"""TrainingProgress, the callback of `train()`: counting, logging, evaluation schedule, saving."""

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv

from blindgrasp_gym.training import TrainConfig, TrainingProgress, make_env


class FakeLogger:
    def __init__(self):
        self.values = {}
        self.dumps = []

    def record(self, key, value, exclude=None):
        self.values[key] = value

    def dump(self, step=0):
        self.dumps.append(step)


class FakeModel:
    """What the callback uses of an SB3 model: logger, num_timesteps, save."""

    def __init__(self):
        self.logger = FakeLogger()
        self.num_timesteps = 0
        self.saved = []

    def get_env(self):
        return None

    def save(self, path):
        self.saved.append(path.relative_to(self.out).as_posix())


def _info(cost=0.0, intervened=None, fallback=False, failure=None, backup=False):
    info = {"cost": cost, "failure": failure}
    if intervened is not None:
        info["safety_filter"] = {"intervened": intervened, "fallback": fallback}
        if backup:                       # the filter's report has the key only when it is on
            info["safety_filter"]["backup"] = True
    return info


def _drive(cb, model, steps, n_envs):
    """Feed (infos, dones) per vectorised step the way SB3's collect_rollouts does."""
    cb.init_callback(model)
    cb.on_training_start({}, {})
    for infos, dones in steps:
        model.num_timesteps += n_envs
        cb.update_locals({"infos": infos, "dones": np.array(dones)})
        assert cb.on_step() is True
    cb.on_training_end()


def _callback(tmp_path, evaluate=None, **cfg_kw):
    cfg = TrainConfig(out=str(tmp_path), **cfg_kw)
    calls = []

    def fake_evaluate(model):
        calls.append(model.num_timesteps)
        return evaluate(len(calls)) if evaluate else {"success_rate": 1.0, "mean_steps": 10.0,
                                                      "rms_pos_error": 0.0}
    model = FakeModel()
    model.out = tmp_path
    return TrainingProgress(cfg, tmp_path, fake_evaluate, progress=False), model, calls


def test_is_an_sb3_callback():
    assert issubclass(TrainingProgress, BaseCallback)
    assert TrainingProgress.__module__ == "blindgrasp_gym.training"


def test_counts_cost_interventions_and_episodes_per_env(tmp_path):
    cb, model, calls = _callback(tmp_path, n_envs=2, eval_every=10_000)
    steps = [
        ([_info(1.0, True), _info(0.0, False)], [False, False]),
        ([_info(0.0, True, True), _info(1.0, True)], [True, False]),     # env 0 ends: success
        ([_info(1.0, False), _info(0.0, True, True, failure="contact_lost")], [False, True]),
        ([_info(0.0), _info(1.0)], [True, False]),                        # env 0 ends again
        ([_info(0.0, True, backup=True), _info(0.0, False)], [False, False]),
    ]
    _drive(cb, model, steps, n_envs=2)
    assert cb.cost == 4.0
    assert cb.interventions == 5 and cb.fallbacks == 2 and cb.backup_steps == 1
    assert cb.episodes == 3
    # finished episodes: (cost, interventions, fallbacks, success)
    assert [tuple(map(float, e)) for e in cb.finished] == [
        (1.0, 2.0, 1.0, 1.0), (1.0, 2.0, 1.0, 0.0), (1.0, 0.0, 0.0, 1.0)]
    np.testing.assert_array_equal(cb.episode, [[0, 1, 0], [1, 0, 0]])   # open episodes
    v = model.logger.values
    assert v["rollout/ep_cost_mean"] == 1.0
    assert v["rollout/ep_interventions_mean"] == pytest.approx(4 / 3)
    assert v["rollout/ep_fallbacks_mean"] == pytest.approx(2 / 3)
    assert v["rollout/success_rate"] == pytest.approx(2 / 3)
    assert (v["safety/violation_steps"], v["safety/filter_interventions"],
            v["safety/filter_fallbacks"], v["safety/filter_backup_steps"]) == (4.0, 5, 2, 1)
    assert calls == [] and model.saved == []


def test_no_rollout_means_before_the_first_episode_ends(tmp_path):
    cb, model, _ = _callback(tmp_path, eval_every=10_000)
    _drive(cb, model, [([_info(1.0)], [False])], n_envs=1)
    assert "rollout/ep_cost_mean" not in model.logger.values
    assert model.logger.values["safety/violation_steps"] == 1.0


def test_evaluates_every_eval_every_steps_and_keeps_the_best(tmp_path):
    scores = {1: (10.0, 0.01), 2: (10.0, 0.05), 3: (12.0, 0.0)}   # mean_steps, rms_pos_error

    def evaluate(k):
        return {"success_rate": 0.5, "mean_steps": scores[k][0], "rms_pos_error": scores[k][1]}
    cb, model, calls = _callback(tmp_path, evaluate, n_envs=2, eval_every=4)
    _drive(cb, model, [([_info(1.0), _info()], [False, False])] * 6, n_envs=2)
    assert calls == [4, 8, 12]
    assert model.saved == ["best_model.zip", "checkpoints/model_4.zip",
                           "checkpoints/model_8.zip",                      # score 5 < 9: not best
                           "best_model.zip", "checkpoints/model_12.zip"]
    assert cb.best_score == 12.0
    assert [r["timesteps"] for r in cb.curve] == [4, 8, 12]
    assert [r["train_cost"] for r in cb.curve] == [2.0, 4.0, 6.0]
    assert cb.curve[1]["mean_steps"] == 10.0 and cb.curve[1]["rms_pos_error"] == 0.05
    assert model.logger.values["eval/mean_steps"] == 12.0
    assert model.logger.dumps == [4, 8, 12]        # a log row at every evaluation
    assert (tmp_path / "checkpoints").is_dir()


def test_counts_what_a_real_filtered_ppo_run_reports(tmp_path):
    """Driven by SB3 itself: the totals match the infos the envs returned."""
    class Record(BaseCallback):
        def __init__(self):
            super().__init__()
            self.cost = self.interventions = self.dones = 0

        def _on_step(self):
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                self.cost += info["cost"]
                self.interventions += int(info["safety_filter"]["intervened"])
                self.dones += int(done)
            return True

    cfg = TrainConfig(env_kwargs={"horizon_s": 0.05}, safety_filter=True, n_envs=2,
                      eval_every=32, total_timesteps=64, out=str(tmp_path))
    venv = DummyVecEnv([make_env(cfg, k) for k in range(2)])
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, seed=0, device="cpu")
    evaluated = []
    cb = TrainingProgress(cfg, tmp_path, lambda m: evaluated.append(m.num_timesteps) or
                          {"success_rate": 1.0, "mean_steps": 1.0, "rms_pos_error": 0.0},
                          progress=False)
    rec = Record()
    model.learn(64, callback=CallbackList([cb, rec]))
    assert rec.dones > 0 and rec.interventions > 0
    assert (cb.cost, cb.interventions, cb.episodes) == (rec.cost, rec.interventions, rec.dones)
    assert evaluated == [32]          # the last step's evaluation is train()'s final one
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "model_32.zip", "model_64.zip"]
    assert (tmp_path / "best_model.zip").exists()
