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
    cfg2 = TrainConfig(**{**cfg.__dict__, "out": str(second), "resume": str(first)})
    final = train(cfg2, progress=False)
    assert final["timesteps"] == 128          # 64 before + 64 after resuming
