"""``blindgrasp train --engine rllib`` (Ray RLlib's PPO) and ``--agent rllib:DIR``.

Needs the [rllib] extra (Ray RLlib, which pins its own gymnasium); without it the module skips.
The message of a missing extra is tested in test_rllib_missing.py, which runs everywhere."""

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="the [rllib] extra is not installed: "
                                        'pip install -e ".[rllib]"')

from blindgrasp_gym.cli import main  # noqa: E402
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv  # noqa: E402
from blindgrasp_gym.training import TrainConfig, action_to_torque  # noqa: E402
from blindgrasp_gym.training_rllib import (_gaussian_logp, list_rllib_checkpoints,  # noqa: E402
                                           load_rllib_agent)

ENV_KW = '{"horizon_s": 0.2}'
# a tiny PPO: two iterations of 128 steps, 2 epochs of minibatches of 64
ALGO_KW = '{"train_batch_size_per_learner": 128, "num_epochs": 2}'


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 256-step RLlib PPO run with the safety filter in the loop (sampling in the driver)."""
    out = tmp_path_factory.mktemp("rllib") / "run"
    rc = main(["train", "--engine", "rllib", "--algo", "ppo", "--safety-filter",
               "--total-timesteps", "256", "--out", str(out), "--env-kwargs", ENV_KW,
               "--algo-kwargs", ALGO_KW, "--eval-every", "128", "--eval-episodes", "1",
               "--no-progress", "--no-tensorboard"])
    assert rc == 0
    return out


def test_run_writes_config_checkpoints_and_eval(run):
    saved = json.loads((run / "config.json").read_text())
    assert saved.pop("engine") == "rllib"
    assert set(saved) == set(TrainConfig.__dataclass_fields__)   # the SB3 engine's schema
    assert saved["algo"] == "ppo" and saved["safety_filter"] is True
    steps = [c.step for c in list_rllib_checkpoints(run)]
    assert steps == [128, 256]
    assert (run / "checkpoints" / "step_256" / "rllib_checkpoint.json").is_file()
    ev = json.loads((run / "eval.json").read_text())
    assert ev["final"]["timesteps"] == 256 and ev["final"]["engine"] == "rllib"
    assert ev["final"]["checkpoint"].endswith("step_256")
    assert ev["final"]["interventions"] >= 0 and "fallbacks" in ev["final"]
    assert ev["final"]["backup_steps"] >= 0
    with (run / "logs" / "progress.csv").open() as fh:
        header = fh.readline().strip().split(",")
    assert "filter_backup_steps" in header
    assert [c["timesteps"] for c in ev["curve"]] == [128, 256]
    assert ev["final"]["best_checkpoint"].rsplit("/", 1)[-1] in ("step_128", "step_256")
    assert (run / "learning_curve.png").is_file() and (run / "logs" / "progress.csv").is_file()


def test_evaluate_loads_the_run_as_an_agent(run, tmp_path):
    out = tmp_path / "episodes.json"
    assert main(["evaluate", "--agent", f"rllib:{run}", "--env-kwargs", ENV_KW, "--filter",
                 "--json", str(out), "--no-progress"]) == 0
    episodes = json.loads(out.read_text())["agents"][f"rllib:{run}"]
    assert episodes["summary"]["episodes"] == 1
    # a checkpoint folder loads too, with the run's config.json
    assert main(["evaluate", "--agent", f"rllib:{run}/checkpoints/step_128", "--env-kwargs",
                 ENV_KW, "--no-progress"]) == 0


def test_agent_maps_actions_as_training_did(run):
    env = BlindGraspEnv(hand="HandModel1", horizon_s=0.2)
    agent = load_rllib_agent(run, env)
    again = load_rllib_agent(run / "checkpoints" / "step_256", env)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        u, _ = agent.predict(obs)
        np.testing.assert_array_equal(u, again.predict(obs)[0])
        np.testing.assert_array_equal(u, action_to_torque(agent.action(obs), env.u_max))
        x = agent.normalize(obs)
        assert x.shape == obs.shape and np.all(np.abs(x) <= 10.0)
        assert u.shape == (9,) and np.all(np.abs(u) <= env.u_max)
        obs, *_ = env.step(u)


def test_agent_refuses_another_hand(run, capsys):
    assert main(["evaluate", "--agent", f"rllib:{run}", "--env",
                 "BlindGrasp/Allegro10x-SetPoint-v0", "--no-progress"]) == 2
    assert "HandModel1" in capsys.readouterr().err
    assert main(["evaluate", "--agent", f"rllib:{run}/nope", "--no-progress"]) == 2
    capsys.readouterr()
    assert main(["evaluate", "--agent", f"sb3:{run}", "--no-progress"]) == 2
    assert f"load it as rllib:{run}" in capsys.readouterr().err


def test_resume_continues_from_the_newest_checkpoint(run, tmp_path, capsys):
    d = tmp_path / "run"
    shutil.copytree(run, d)
    assert main(["train", "--resume", str(d), "--total-timesteps", "384", "--no-progress"]) == 0
    assert [c.step for c in list_rllib_checkpoints(d)] == [128, 256, 384]
    assert "resuming from" in capsys.readouterr().out
    assert json.loads((d / "eval.json").read_text())["final"]["resumed_from"].endswith("step_256")
    # the SB3 engine does not take an RLlib run, nor another algorithm
    assert main(["train", "--resume", str(d), "--engine", "sb3", "--total-timesteps", "512"]) == 2
    assert "--engine rllib" in capsys.readouterr().err
    assert main(["train", "--resume", str(d), "--total-timesteps", "384"]) == 2
    assert "already at step 384" in capsys.readouterr().err


@pytest.mark.parametrize("argv,match", [
    (["--algo", "sac"], "ppo only"),
    (["--algo-kwargs", '{"n_steps": 64}'], "unknown --algo-kwargs"),
    (["--algo-kwargs", '{"model_config": {}}'], "cannot set"),
])
def test_rllib_flag_errors_are_one_line(tmp_path, capsys, argv, match):
    assert main(["train", "--engine", "rllib", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1


def test_gaussian_logp_is_rllibs():
    import torch
    from ray.rllib.models.torch.torch_distributions import TorchDiagGaussian

    rng = np.random.default_rng(0)
    inputs = rng.normal(size=18).astype(np.float32)
    x = rng.uniform(-1, 1, 9).astype(np.float32)
    want = TorchDiagGaussian.from_logits(torch.as_tensor(inputs[None])).logp(
        torch.as_tensor(x[None])).item()
    assert _gaussian_logp(x, inputs.astype(np.float64)) == pytest.approx(want, rel=1e-5)


def test_two_env_runners(tmp_path):
    """--n-envs 2: two env runners (Ray actors) sample; the filter's counts come back."""
    out = tmp_path / "run"
    assert main(["train", "--engine", "rllib", "--n-envs", "2", "--safety-filter",
                 "--total-timesteps", "128", "--out", str(out), "--env-kwargs", ENV_KW,
                 "--algo-kwargs", '{"train_batch_size_per_learner": 128, "num_epochs": 1}',
                 "--eval-episodes", "1", "--no-progress", "--no-tensorboard"]) == 0
    final = json.loads((out / "eval.json").read_text())["final"]
    assert final["timesteps"] == 128 and final["interventions"] > 0


def test_executed_action_relabels_the_episode():
    """With the filter, the episode keeps the executed action and its log-probability under the
    sampling policy's Gaussian (what PPO's likelihood ratio then divides by)."""
    import gymnasium as gym
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    from blindgrasp_gym.training_rllib import _callbacks_class

    box = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    inputs = np.array([0.1, -0.2, 0.3, -1.0, -0.5, 0.0], np.float32)
    sampled, executed = np.array([0.9, -0.9, 0.5], np.float32), np.array([0.2, -0.1, 0.5],
                                                                           np.float32)
    for relabel, want in ((True, executed), (False, sampled)):
        ep = SingleAgentEpisode(observation_space=box, action_space=box)
        ep.add_env_reset(observation=np.zeros(3, np.float32), infos={})
        ep.add_env_step(observation=np.zeros(3, np.float32), action=sampled, reward=0.0,
                        infos={"executed_action": executed, "cost": 0.0},
                        extra_model_outputs={"action_dist_inputs": inputs,
                                             "action_logp": np.float32(_gaussian_logp(
                                                 sampled, inputs.astype(np.float64)))})
        _callbacks_class(relabel)().on_episode_step(episode=ep, env_index=0)
        np.testing.assert_array_equal(ep.get_actions(-1), want)
        assert float(ep.get_extra_model_outputs("action_logp", -1)) == pytest.approx(
            _gaussian_logp(want, inputs.astype(np.float64)), rel=1e-6)
