"""Smoke tests of train.py / blindgrasp train and loading the result as an agent."""

import json

import numpy as np
import pytest

from blindgrasp_gym.cli import main
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.training import TrainConfig, load_sb3_agent, train

ALGO_KW = {"ppo": {"n_steps": 64, "batch_size": 32},
           "sac": {"learning_starts": 64, "batch_size": 32},
           "td3": {"learning_starts": 64, "batch_size": 32}}


@pytest.mark.parametrize("algo,filtered,residual", [
    ("ppo", False, None), ("sac", True, "robust-pid"), ("td3", True, None)])
def test_train_save_reload_and_evaluate(tmp_path, algo, filtered, residual):
    cfg = TrainConfig(env="BlindGrasp/HandModel1-SetPoint-v0", env_kwargs={"horizon_s": 0.2},
                      algo=algo, total_timesteps=128, safety_filter=filtered, residual=residual,
                      eval_every=64, eval_episodes=1, out=str(tmp_path), algo_kwargs=ALGO_KW[algo],
                      device="cpu")
    final = train(cfg, progress=False)
    for f in ("model.zip", "vecnormalize.pkl", "config.json", "eval.json", "learning_curve.png"):
        assert (tmp_path / f).exists(), f
    if filtered:
        assert final["interventions"] >= 0 and "fallbacks" in final
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["algo"] == algo and saved["residual"] == residual
    # The reloaded agent reproduces the saved model's actions on the same observations.
    env = BlindGraspEnv(hand="HandModel1")
    a1, a2 = load_sb3_agent(tmp_path, env), load_sb3_agent(tmp_path, env)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        u1, _ = a1.predict(obs)
        u2, _ = a2.predict(obs)
        np.testing.assert_array_equal(u1, u2)
        assert u1.shape == (9,) and np.all(np.abs(u1) <= env.u_max)
        obs, *_ = env.step(u1)
    assert main(["evaluate", "--agent", f"sb3:{tmp_path}", "--env-kwargs", '{"horizon_s": 0.1}',
                 "--no-progress"]) == 0


def test_filter_in_training_keeps_the_grasp_constraints(tmp_path):
    """Residual SAC on the robust PID, filter on: no true violation during these steps."""
    cfg = TrainConfig(env_kwargs={"horizon_s": 0.3}, algo="sac", total_timesteps=150,
                      safety_filter=True, residual="robust-pid", eval_every=10_000,
                      eval_episodes=1, out=str(tmp_path), algo_kwargs=ALGO_KW["sac"], device="cpu")
    final = train(cfg, progress=False)
    assert final["train_cost"] == 0


@pytest.mark.parametrize("argv,match", [
    (["train", "--algo", "dqn"], "unknown algo"),
    (["train", "--env", "BlindGrasp/Nope-v0"], "unknown environment"),
    (["train", "--env-kwargs", "{bad"], "not valid JSON"),
    (["train", "--n-envs", "0"], "n-envs"),
    (["train", "--residual", "magic"], "unknown residual"),
])
def test_bad_arguments_exit_2(argv, match, capsys):
    assert main(argv) == 2
    assert match in capsys.readouterr().err


def test_resume_continues_training(tmp_path):
    first = tmp_path / "a"
    cfg = TrainConfig(env_kwargs={"horizon_s": 0.2}, algo="ppo", total_timesteps=64,
                      eval_every=64, eval_episodes=1, out=str(first), algo_kwargs=ALGO_KW["ppo"],
                      device="cpu")
    train(cfg, progress=False)
    assert any((first / "checkpoints").iterdir())
    second = tmp_path / "b"
    cfg2 = TrainConfig(**{**cfg.__dict__, "out": str(second), "resume": str(first),
                          "total_timesteps": 128})
    final = train(cfg2, progress=False)
    assert final["timesteps"] == 128          # --total-timesteps is the whole run's: 64 + 64


def test_tensorboard_and_csv_logs_carry_the_safety_metrics(tmp_path):
    import csv

    cfg = TrainConfig(env_kwargs={"horizon_s": 0.1}, algo="ppo", total_timesteps=128,
                      safety_filter=True, eval_every=10_000, eval_episodes=1, out=str(tmp_path),
                      algo_kwargs=ALGO_KW["ppo"], device="cpu")
    train(cfg, progress=False)
    logs = tmp_path / "logs"
    assert any(p.name.startswith("events.out.tfevents") for p in logs.iterdir())
    rows = list(csv.DictReader(open(logs / "progress.csv")))
    assert rows
    for key in ("rollout/ep_cost_mean", "rollout/success_rate", "rollout/ep_interventions_mean",
                "safety/violation_steps", "safety/filter_interventions",
                "safety/filter_fallbacks", "time/fps", "rollout/ep_rew_mean"):
        assert key in rows[-1], key
    assert float(rows[-1]["safety/filter_interventions"]) >= 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    ea = EventAccumulator(str(logs))
    ea.Reload()
    assert "safety/violation_steps" in ea.Tags()["scalars"]


def test_yaml_config_with_flags_overriding(tmp_path, capsys):
    cfg_file = tmp_path / "train.yaml"
    cfg_file.write_text("algo: ppo\ntotal_timesteps: 64\nenv_kwargs: {horizon_s: 0.1}\n"
                        "eval_every: 1000\neval_episodes: 1\nalgo_kwargs: {n_steps: 32, "
                        "batch_size: 32}\nseed: 3\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg_file), "--seed", "5", "--out", str(out),
                 "--no-progress", "--no-tensorboard", "--device", "cpu"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["algo"] == "ppo" and saved["total_timesteps"] == 64
    assert saved["seed"] == 5 and saved["tensorboard"] is False
    assert not any(p.name.startswith("events") for p in (out / "logs").iterdir())


@pytest.mark.parametrize("text,name,match", [
    ("algo: ppo\ncolour: red\n", "c.yaml", "unknown setting"),
    ("algo: [ppo\n", "c.yaml", "not valid YAML"),
    ("{\"algo\": ", "c.json", "not valid JSON"),
    ("- 1\n- 2\n", "c.yaml", "mapping"),
])
def test_bad_config_file_exits_2(tmp_path, capsys, text, name, match):
    f = tmp_path / name
    f.write_text(text)
    assert main(["train", "--config", str(f)]) == 2
    assert match in capsys.readouterr().err


def test_train_on_proposed_is_recorded(tmp_path):
    cfg = TrainConfig(env_kwargs={"horizon_s": 0.1}, algo="sac", total_timesteps=64,
                      safety_filter=True, train_on="proposed", eval_every=1000,
                      eval_episodes=1, out=str(tmp_path), algo_kwargs=ALGO_KW["sac"],
                      device="cpu", tensorboard=False)
    train(cfg, progress=False)
    assert json.loads((tmp_path / "config.json").read_text())["train_on"] == "proposed"
    with pytest.raises(ValueError, match="train_on"):
        TrainConfig(train_on="both").validate()


def test_learned_policy_runs_on_the_hardware_path(tmp_path):
    """A policy trained on the simulated Allegro runs unchanged, with the filter, through
    `blindgrasp hardware run` against the simulated Allegro device on a virtual CAN bus."""
    import itertools

    cfg = TrainConfig(env="BlindGrasp/Allegro-SetPoint-v1", env_kwargs={"horizon_s": 0.1},
                      algo="ppo", total_timesteps=64, residual="robust-pid", eval_every=10_000,
                      eval_episodes=1, out=str(tmp_path / "m"), algo_kwargs={"n_steps": 32,
                                                                             "batch_size": 32},
                      device="cpu", tensorboard=False)
    train(cfg, progress=False)
    log = tmp_path / "hw.csv"
    ch = f"bg-train-hw-{next(itertools.count())}"
    rc = main(["hardware", "run", "--interface", "virtual", "--channel", ch, "--sim-device",
               "--agent", f"sb3:{tmp_path / 'm'}", "--filter", "--duration", "0.3", "--wait", "0",
               "--log", str(log)])
    assert rc == 0
    import csv
    rows = list(csv.DictReader(open(log)))
    assert len(rows) >= 90                                   # 0.3 s at 3 ms
    u = np.array([[float(r[f"u{j}"]) for j in range(16)] for r in rows])
    assert np.all(np.isfinite(u)) and np.abs(u).max() <= 0.7 + 1e-6
    assert np.abs(u).max() > 0                               # the policy commanded torques


def test_shipped_config_files_are_valid():
    from pathlib import Path

    from blindgrasp_gym.training import load_config_file
    files = sorted((Path(__file__).parents[1] / "configs").glob("*.yaml"))
    assert files
    for f in files:
        TrainConfig(**load_config_file(f)).validate()


class _FixedActions:
    """A stand-in for an SB3 model: returns the given actions in turn."""

    def __init__(self, actions):
        self.actions = iter(actions)

    def predict(self, obs, deterministic=True):
        return next(self.actions), None


class _Applied(__import__("gymnasium").Wrapper):
    """Records the torque the wrappers above hand to the env."""

    def step(self, action):
        self.applied = np.array(action, copy=True)
        return self.env.step(action)


@pytest.mark.parametrize("residual", [None, "robust-pid"])
def test_agent_applies_the_training_wrappers_torques_bit_for_bit(residual):
    """One mapping: the torques SB3Agent gives the raw env are the ones the training stack
    (NormalizedTorque / ResidualTorque) gives it, for the same actions and observations."""
    import gymnasium as gym

    from blindgrasp_gym.training import NormalizedTorque, ResidualTorque, SB3Agent

    cfg = TrainConfig(env_kwargs={"horizon_s": 0.1}, residual=residual, residual_scale=0.3)
    raw = _Applied(gym.make(cfg.env, **cfg.env_kwargs))
    stack = (ResidualTorque(raw, residual, cfg.residual_scale) if residual else
             NormalizedTorque(raw))
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.3, 1.3, (20, 9)).astype(np.float32)     # some outside [-1, 1]
    agent = SB3Agent(_FixedActions(actions), None, cfg, gym.make(cfg.env, **cfg.env_kwargs))
    obs, _ = stack.reset(seed=3)
    agent.reset()
    for a in actions:
        u, _ = agent.predict(obs)
        obs, _, term, trunc, _ = stack.step(a)
        assert u.dtype == np.float32
        np.testing.assert_array_equal(u, raw.applied)
        if term or trunc:
            break


def test_action_mappings_and_their_inverses():
    from blindgrasp_gym.training import (action_to_torque, residual_to_torque, torque_to_action,
                                         torque_to_residual)

    a = np.array([-2.0, -1.0, -0.25, 0.0, 0.5, 1.0, 3.0], np.float32)
    u = action_to_torque(a, 0.7)
    assert u.dtype == np.float32
    np.testing.assert_array_equal(u, np.float32(0.7) * np.clip(a, -1, 1))
    np.testing.assert_array_equal(torque_to_action(u, 0.7), np.clip(a, -1, 1))
    u0 = np.full(7, 0.6, np.float32)
    ur = residual_to_torque(a, u0, 0.7, 0.2)
    np.testing.assert_allclose(ur, np.clip(0.6 + 0.14 * np.clip(a, -1, 1), -0.7, 0.7), atol=1e-7)
    assert ur.max() == np.float32(0.7)                                 # clipped to u_max
    back = torque_to_residual(ur, u0, 0.7, 0.2)
    np.testing.assert_allclose(back[:4], np.clip(a, -1, 1)[:4], atol=1e-6)
    assert back.max() <= 1.0


def test_rescale_action_is_within_one_float32_ulp_of_action_to_torque():
    """Why NormalizedTorque is not gymnasium's RescaleAction (docs/training.md)."""
    from gymnasium.wrappers import RescaleAction

    from blindgrasp_gym.training import action_to_torque

    rng = np.random.default_rng(0)
    for hand in ("HandModel1", "Allegro", "Allegro10x"):
        env = BlindGraspEnv(hand=hand)
        a = rng.uniform(-1, 1, (20_000, env.action_space.shape[0])).astype(np.float32)
        ours = action_to_torque(a, env.u_max)
        theirs = RescaleAction(env, np.float32(-1), np.float32(1)).action(a)
        ulp = np.spacing(np.abs(ours))
        assert np.all(np.abs(theirs.astype(np.float64) - ours) <= ulp)


def test_normaliser_saved_by_pickle_dump_loads_and_matches_the_old_formula(tmp_path):
    """Model folders from before VecNormalize.save (a pickle.dump of the VecNormalize) load, and
    normalize_obs gives what SB3Agent.normalize computed by hand (epsilon 1e-8, clip 10)."""
    import pickle

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from blindgrasp_gym.training import SB3Agent, _load_vecnormalize

    env = BlindGraspEnv(hand="HandModel1")
    vn = VecNormalize(DummyVecEnv([lambda: BlindGraspEnv(hand="HandModel1")]), norm_reward=False,
                      clip_obs=10.0)
    rng = np.random.default_rng(0)
    n = env.observation_space.shape[0]
    vn.obs_rms.mean, vn.obs_rms.var = rng.normal(size=n), rng.uniform(1e-9, 2.0, n)
    with open(tmp_path / "old.pkl", "wb") as fh:
        pickle.dump(vn, fh)
    vn.save(str(tmp_path / "new.pkl"))
    obs = np.stack([env.reset(seed=s)[0] for s in range(3)] + [rng.normal(0, 50, n)]).astype(
        np.float32)
    old = np.clip((obs - vn.obs_rms.mean) / np.sqrt(vn.obs_rms.var + 1e-8), -10, 10).astype(
        np.float32)
    for f in ("old.pkl", "new.pkl"):
        loaded = _load_vecnormalize(tmp_path / f, env)
        assert loaded.training is False
        agent = SB3Agent(None, loaded, TrainConfig(), env)
        for o, ref in zip(obs, old):
            np.testing.assert_array_equal(agent.normalize(o), ref)
    with pytest.raises(ValueError, match="another shape"):
        _load_vecnormalize(tmp_path / "new.pkl", BlindGraspEnv(hand="Allegro"))


def test_the_last_step_is_evaluated_once_and_competes_for_the_best_model(tmp_path):
    """eval_every dividing the total: evaluations at 64 and 128 steps, not 128 twice; the final
    evaluation (which holds held and reached rates) is in the curve and best_model.zip exists."""
    cfg = TrainConfig(env_kwargs={"horizon_s": 0.1}, algo="ppo", total_timesteps=128,
                      eval_every=64, eval_episodes=1, out=str(tmp_path), tensorboard=False,
                      algo_kwargs={"n_steps": 64, "batch_size": 32, "n_epochs": 1})
    train(cfg, progress=False)
    curve = json.loads((tmp_path / "eval.json").read_text())["curve"]
    assert [c["timesteps"] for c in curve] == [64, 128]
    assert all(0.0 <= c["reached_rate"] <= c["success_rate"] for c in curve)
    assert (tmp_path / "best_model.zip").exists() and (tmp_path / "learning_curve.png").exists()
    # the final row carries every cumulative count the rows before it do (the plot reads them)
    assert set(curve[0]) - {"eval_reward_tracking", "fps"} <= set(curve[-1])
    final = json.loads((tmp_path / "eval.json").read_text())["final"]
    assert curve[-1]["backup_steps"] == final["backup_steps"]


def test_progress_csv_has_reward_and_fps_when_no_episode_ends(tmp_path):
    """SAC with episodes longer than the run: SB3 itself logs reward and fps only at episode
    ends; the evaluation rows give both."""
    import csv

    cfg = TrainConfig(env_kwargs={"horizon_s": 0.5}, algo="sac", total_timesteps=120,
                      eval_every=40, eval_episodes=1, out=str(tmp_path), tensorboard=False,
                      residual="robust-pid", residual_scale=0.02, safety_filter=True,
                      algo_kwargs={"learning_starts": 20})
    train(cfg, progress=False)
    rows = list(csv.DictReader(open(tmp_path / "logs" / "progress.csv")))
    assert rows
    filled = [r for r in rows if r.get("train/step_reward_mean")]
    assert len(filled) >= 2                          # at 40 and 80 steps
    assert all(float(r["time/fps_since_start"]) > 0 for r in filled)
    assert not any(r.get("rollout/ep_rew_mean") for r in rows)   # no episode ended
