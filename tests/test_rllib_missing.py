"""``--engine rllib`` and ``rllib:DIR`` without the [rllib] extra: one line naming the install,
exit 2. Runs in every environment (RLlib's import is made to fail here)."""

import sys

import pytest

from blindgrasp_gym.cli import main

INSTALL = 'pip install -e ".[rllib]"'


@pytest.fixture
def no_rllib(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray.rllib", None)    # `import ray.rllib` raises ImportError


def test_train_engine_rllib_names_the_extra(no_rllib, tmp_path, capsys):
    assert main(["train", "--engine", "rllib", "--algo", "ppo", "--total-timesteps", "64",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert INSTALL in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_evaluate_rllib_agent_names_the_extra(no_rllib, tmp_path, capsys):
    assert main(["evaluate", "--agent", f"rllib:{tmp_path}", "--env-kwargs",
                 '{"horizon_s": 0.05}', "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert INSTALL in err and err.count("\n") == 1


def test_engine_is_a_choice(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--engine", "tf"])
    assert exc.value.code == 2


def test_a_sum_no_episode_fed_counts_zero():
    """RLlib reports NaN for a summed metric no episode fed (a short run with no finished
    episode): the run's totals count it as 0 instead of failing at the checkpoint."""
    from blindgrasp_gym.training_rllib import _metric

    assert _metric({"env_runners": {"bg_episodes": float("nan")}}, "bg_episodes") == 0.0
    assert _metric({"env_runners": {"bg_episodes": 3}}, "bg_episodes") == 3.0
    assert _metric({}, "bg_episodes") == 0.0
