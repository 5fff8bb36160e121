"""What a new user gets wrong on the command line ends in one line on stderr and exit code 2,
before anything runs: no traceback, no run that fails at its end."""

import argparse
import contextlib
import io
import json
import sys

import pytest

from blindgrasp_gym import cli
from blindgrasp_gym.agents import agent_names
from blindgrasp_gym.cli import main


def _one_error_line(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


@pytest.fixture
def no_episode(monkeypatch):
    """Fail the test if a command runs an episode or resets an env (the check comes first)."""
    import blindgrasp_gym.evaluation as ev
    # imported before the patch: a module that does ``from ..evaluation import run_episode``
    # on its first import would otherwise keep the patched function for the whole session
    import blindgrasp_gym.experiments  # noqa: F401
    import blindgrasp_gym.experiments.studies  # noqa: F401

    def boom(*a, **k):
        raise AssertionError("an episode ran before the arguments were checked")

    monkeypatch.setattr(ev, "run_episode", boom)
    import blindgrasp_gym.experiments.robustness as rb
    monkeypatch.setattr(rb, "run_grid", boom)


@pytest.mark.parametrize("argv,needle", [
    (["evaluate", "--episodes", "0"], "--episodes must be > 0, got 0"),
    (["evaluate", "--episodes", "-3"], "--episodes must be > 0, got -3"),
    (["evaluate", "--max-steps", "0"], "--max-steps must be > 0"),
    (["evaluate", "--seed", "-1"], "--seed must be ≥ 0"),
    (["evaluate", "--agent", ","], "names no agent"),
    (["evaluate", "--agent", "pid"], "sb3:DIR"),
    (["demo", "--seconds", "0"], "--seconds must be > 0"),
    (["demo", "--seconds", "0.001"], "less than one control period"),
    (["demo", "--print-every", "0"], "--print-every must be > 0"),
    (["robustness", "--episodes", "0"], "--episodes must be > 0"),
    (["robustness", "--horizon-s", "-1"], "--horizon-s must be > 0"),
    (["robustness", "--workers", "0"], "--workers must be > 0"),
])
def test_bad_counts_and_durations(argv, needle, capsys, no_episode, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    _one_error_line(capsys, needle)


@pytest.mark.parametrize("command", ["evaluate", "demo", "train", "robustness"])
def test_out_naming_a_file(command, tmp_path, capsys, no_episode):
    f = tmp_path / "taken"
    f.write_text("not a folder")
    assert main([command, "--out", str(f)]) == 2
    _one_error_line(capsys, str(f), "is a file, not a folder")
    assert f.read_text() == "not a folder"


@pytest.mark.parametrize("command", ["evaluate", "demo"])
def test_out_below_a_file(command, tmp_path, capsys, no_episode):
    (tmp_path / "taken").write_text("")
    assert main([command, "--out", str(tmp_path / "taken" / "sub")]) == 2
    _one_error_line(capsys, "cannot create the folder")


def test_json_that_cannot_be_written_fails_before_the_run(tmp_path, capsys, no_episode):
    (tmp_path / "taken").write_text("")
    assert main(["evaluate", "--json", str(tmp_path / "taken" / "x.json")]) == 2
    _one_error_line(capsys, "--json", "is a file, not a folder")
    assert main(["evaluate", "--json", str(tmp_path / "taken" / "d" / "x.json")]) == 2
    _one_error_line(capsys, "cannot create the folder")
    assert main(["evaluate", "--json", str(tmp_path)]) == 2
    _one_error_line(capsys, "is a folder: give a file name")


def test_json_in_a_new_folder_is_written(tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "r.json"
    assert main(["evaluate", "--agent", "zero", "--max-steps", "2", "--json", str(out),
                 "--no-progress"]) == 0
    assert json.loads(out.read_text())["agents"]["zero"]["summary"]


@pytest.mark.parametrize("argv,needles", [
    (["--resume", "runs/nope"], ["--resume runs/nope: no such folder", "--out folder"]),
    (["--algo-kwargs", '{"learning_rat": 1}'], ["unknown --algo-kwargs key(s) ['learning_rat']",
                                                "learning_rate", "batch_size"]),
    (["--algo", "ppo", "--algo-kwargs", '{"seed": 1}'], ["cannot set ['seed']", "--seed"]),
    (["--eval-episodes", "0"], ["--eval-episodes must be ≥ 1"]),
    (["--eval-every", "0"], ["--eval-every must be ≥ 1"]),
])
def test_bad_train_settings_exit_2_before_training(argv, needles, capsys, monkeypatch):
    import blindgrasp_gym.training as tr

    monkeypatch.setattr(tr, "train", lambda *a, **k: pytest.fail("trained anyway"))
    assert main(["train", *argv]) == 2
    _one_error_line(capsys, *needles)


def _fake_model_folder(d, env="BlindGrasp/HandModel1-SetPoint-v0", algo="ppo"):
    """A model folder whose files are not loaded by the checks below (only config.json)."""
    d.mkdir(parents=True, exist_ok=True)
    for f in ("model.zip", "vecnormalize.pkl"):
        (d / f).write_bytes(b"")
    (d / "config.json").write_text(json.dumps({"env": env, "algo": algo}))
    return d


def test_resume_of_another_algo_or_hand(tmp_path, capsys):
    d = _fake_model_folder(tmp_path / "m")
    assert main(["train", "--resume", str(d), "--algo", "sac"]) == 2
    _one_error_line(capsys, "holds a ppo model; pass --algo ppo")
    assert main(["train", "--resume", str(d), "--algo", "ppo",
                 "--env", "BlindGrasp/Allegro10x-SetPoint-v0"]) == 2
    _one_error_line(capsys, "HandModel1", "Allegro10x")
    (d / "model.zip").unlink()
    assert main(["train", "--resume", str(d), "--algo", "ppo"]) == 2
    _one_error_line(capsys, "has no model.zip")


def test_model_of_another_hand_is_refused_before_it_is_unpickled(tmp_path, capsys):
    d = _fake_model_folder(tmp_path / "hm1")      # an empty model.zip: loading it would fail
    assert main(["evaluate", "--agent", f"sb3:{d}", "--env",
                 "BlindGrasp/Allegro10x-SetPoint-v0"]) == 2
    _one_error_line(capsys, "trained on BlindGrasp/HandModel1-SetPoint-v0",
                    "--env BlindGrasp/HandModel1-SetPoint-v0")


def test_missing_model_folder(tmp_path, capsys, no_episode):
    assert main(["evaluate", "--agent", f"robust-pid,sb3:{tmp_path / 'none'}"]) == 2
    _one_error_line(capsys, "no such folder")
    assert main(["evaluate", "--agent", f"sb3:{tmp_path}"]) == 2
    _one_error_line(capsys, "has no model.zip")


def test_without_the_train_extra_the_install_command_is_printed(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)   # as if not installed
    assert main(["train", "--out", str(tmp_path / "t")]) == 2
    _one_error_line(capsys, "stable_baselines3", "pip install 'blindgrasp-gym[train]'")
    d = _fake_model_folder(tmp_path / "m")
    assert main(["evaluate", "--agent", f"sb3:{d}"]) == 2
    _one_error_line(capsys, "pip install 'blindgrasp-gym[train]'")


@pytest.fixture(scope="module")
def cuda_run(tmp_path_factory):
    """A tiny PPO run asked for --device cuda while PyTorch finds no CUDA device: its folder and
    what it printed on stderr."""
    import torch

    out = tmp_path_factory.mktemp("cuda-run")
    err = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(io.StringIO()):
        mp.setattr(torch.cuda, "is_available", lambda: False)
        rc = main(["train", "--algo", "ppo", "--total-timesteps", "64", "--algo-kwargs",
                   '{"n_steps": 64, "batch_size": 32}', "--env-kwargs", '{"horizon_s": 0.05}',
                   "--eval-every", "64", "--eval-episodes", "1", "--device", "cuda",
                   "--no-tensorboard", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out, err.getvalue()


def test_cuda_without_cuda_warns(cuda_run):
    _, err = cuda_run
    lines = [x for x in err.splitlines() if "cuda" in x.lower()]
    assert len(lines) == 1 and lines[0].startswith("warning: --device cuda"), err
    assert "runs on the CPU" in lines[0] and "Traceback" not in err


def test_model_of_other_observation_size_is_refused(cuda_run, capsys):
    out, _ = cuda_run
    assert main(["evaluate", "--agent", f"sb3:{out}", "--env-kwargs",
                 '{"tactile": false}']) == 2
    _one_error_line(capsys, "81 observations", "36 observations")
    assert main(["evaluate", "--agent", f"sb3:{out}", "--env-kwargs", '{"horizon_s": 0.01}',
                 "--no-progress"]) == 0


def _subparsers():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


OWNED = ["list", "info", "demo", "evaluate", "robustness", "train"]


def test_help_shows_defaults_and_every_agent():
    subs = _subparsers()
    for name in OWNED:
        assert subs[name].formatter_class is cli._HelpFormatter, name
    text = subs["evaluate"].format_help().replace("\n", " ")
    text = " ".join(text.split())
    for agent in agent_names():
        assert agent in text.replace("- ", "-"), agent
    assert "sb3:DIR" in text and "model folders you trust" in text
    assert "(default: 1)" in text                      # --episodes
    train = " ".join(subs["train"].format_help().split())
    assert "(default: 20000)" in train and "(default: runs/train)" in train
    assert "default: None" not in train and "pip install 'blindgrasp-gym[train]'" in train
    assert "model folders you trust" in train                      # --resume
    demo = " ".join(subs["demo"].format_help().split())
    assert demo.count("(default") == demo.count("(default:") and "(default: 3.0)" in demo


def test_readme_says_model_folders_are_unpickled():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "load only model folders you trust" in " ".join(readme.lower().split())


def test_hardware_run_wait_key_without_a_terminal_is_one_line(capsys, monkeypatch):
    """The default --wait key reads Enter from stdin; without a terminal that was an EOFError."""
    import io

    from blindgrasp_gym.cli import main

    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    code = main(["hardware", "run", "--interface", "virtual", "--channel", "no-stdin-test",
                 "--sim-device", "--agent", "zero", "--duration", "0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--wait SECONDS" in err[0]
