"""Nothing is lost when a training run dies: checkpoints (model, VecNormalize statistics, replay
buffer, step count) written atomically, `train --resume DIR` alone continues the same run from
the newest complete one, and Ctrl-C / SIGTERM save one before exiting."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from blindgrasp_gym.cli import main
from blindgrasp_gym.training import (Checkpoint, find_resume_checkpoint, list_checkpoints,
                                     save_checkpoint)

TOTAL = 4096
# PPO on 0.1 s episodes with the filter in the loop: ~500 steps/s on one core
RUN = ["train", "--algo", "ppo", "--total-timesteps", str(TOTAL),
       "--env-kwargs", '{"horizon_s": 0.1}', "--safety-filter",
       "--filter-kwargs", '{"config": "thesis"}', "--train-on", "proposed",
       "--algo-kwargs", '{"n_steps": 128, "batch_size": 64, "n_epochs": 1}',
       "--eval-every", "100000", "--checkpoint-every", "512", "--eval-episodes", "1",
       "--no-tensorboard", "--device", "cpu", "--seed", "3"]
TINY = ["--env-kwargs", '{"horizon_s": 0.05}', "--eval-every", "64", "--eval-episodes", "1",
        "--no-tensorboard", "--device", "cpu", "--no-progress"]


@pytest.fixture
def one_thread():
    """PyTorch on one thread for the in-process runs (two threads on two busy cores are
    several times slower for these small networks)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "BLINDGRASP_PROGRESS_EVERY": "0.5",
            "PYTHONUNBUFFERED": "1"}


def _start(out: Path, log: Path) -> subprocess.Popen:
    with log.open("w") as fh:
        return subprocess.Popen([sys.executable, "-m", "blindgrasp_gym.cli", *RUN,
                                 "--out", str(out)], stdout=fh, stderr=subprocess.STDOUT,
                                env=_env())


def _wait_for_a_checkpoint(proc: subprocess.Popen, out: Path, timeout: float = 90) -> None:
    t0 = time.monotonic()
    while not list_checkpoints(out):
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.monotonic() - t0 < timeout, "no checkpoint appeared"
        time.sleep(0.05)


def _timesteps_of(model_zip: Path) -> int:
    import zipfile

    with zipfile.ZipFile(model_zip) as z:
        return json.loads(z.read("data"))["num_timesteps"]


def test_a_killed_run_resumes_from_its_newest_checkpoint_with_its_own_settings(tmp_path):
    out = tmp_path / "run"
    proc = _start(out, tmp_path / "first.log")
    _wait_for_a_checkpoint(proc, out)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(30) == -signal.SIGKILL          # killed mid-run, not finished
    before = list_checkpoints(out)
    assert before and before[-1].step < TOTAL
    assert not (out / "model.zip").exists()          # the end was never reached
    newest = before[-1]
    assert newest.state["timesteps"] == newest.step
    assert _timesteps_of(newest.model) == newest.step
    config_before = json.loads((out / "config.json").read_text())

    res = subprocess.run([sys.executable, "-m", "blindgrasp_gym.cli", "train", "--resume",
                          str(out)], capture_output=True, text=True, env=_env(), timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"resuming from {newest.path} (the newest complete checkpoint, step {newest.step} " \
           f"of {TOTAL})" in res.stdout
    # progress in a log: the output is a pipe, not a terminal
    assert f"train ppo: done, {TOTAL}/{TOTAL} step" in res.stderr, res.stderr
    assert "final evaluation: done, 1/1 ep" in res.stderr
    # the same configuration, read back from config.json; only `resume` is new
    config_after = json.loads((out / "config.json").read_text())
    assert config_after == {**config_before, "resume": str(out)}
    assert (config_after["algo"], config_after["safety_filter"], config_after["filter_kwargs"],
            config_after["train_on"], config_after["env_kwargs"]) == (
        "ppo", True, {"config": "thesis"}, "proposed", {"horizon_s": 0.1})
    final = json.loads((out / "eval.json").read_text())["final"]
    assert final["timesteps"] == TOTAL and final["resumed_from"] == str(newest.path)
    assert final["interventions"] > 0                # the filter was in the loop after resuming
    assert _timesteps_of(out / "model.zip") == TOTAL
    after = list_checkpoints(out)
    assert {c.path for c in before} <= {c.path for c in after}   # nothing lost or overwritten
    for c in before:
        assert _timesteps_of(c.model) == c.step
    assert after[-1].step == TOTAL and after[-1].state["timesteps"] == TOTAL
    # the training totals continue from the checkpoint's
    assert after[-1].state["interventions"] > newest.state["interventions"]
    logs = sorted(p.name for p in (out / "logs").iterdir())
    assert logs == ["progress.csv", f"progress_from_{newest.step}.csv"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_save_a_checkpoint_before_exiting(tmp_path, sig):
    out = tmp_path / "run"
    log = tmp_path / "run.log"
    proc = _start(out, log)
    _wait_for_a_checkpoint(proc, out)
    first = list_checkpoints(out)[-1]
    time.sleep(0.3)                                   # into the next stretch of steps
    proc.send_signal(sig)
    assert proc.wait(60) == 128 + sig
    text = log.read_text()
    newest = list_checkpoints(out)[-1]
    assert newest.step > first.step, text             # saved at the signal
    assert (f"training interrupted ({signal.Signals(sig).name}) at step {newest.step}: saved "
            f"{newest.path}; continue with: blindgrasp train --resume {out}") in text
    assert newest.state["timesteps"] == _timesteps_of(newest.model) == newest.step
    assert "Traceback" not in text
    assert not list((out / "checkpoints").glob(".tmp-*"))


def test_resuming_a_finished_run_without_algo_loads_its_algo(tmp_path, capsys, one_thread):
    d = tmp_path / "ppo-run"
    assert main(["train", "--algo", "ppo", "--total-timesteps", "64", "--algo-kwargs",
                 '{"n_steps": 32, "batch_size": 32}', *TINY, "--out", str(d)]) == 0
    assert "train ppo" not in capsys.readouterr().err          # --no-progress: no lines
    assert main(["train", "--resume", str(d), "--total-timesteps", "128", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"resuming from {d / 'checkpoints' / 'step_64'}" in out, out
    assert "trained ppo for 128 steps" in out
    assert json.loads((d / "eval.json").read_text())["final"]["timesteps"] == 128
    # a checkpoint is an agent too, with its run's config.json
    assert main(["evaluate", "--agent", f"sb3:{d / 'checkpoints' / 'step_64'}", "--env-kwargs",
                 '{"horizon_s": 0.05}', "--no-progress"]) == 0
    # finished at 128 of 128: nothing to do, said in one line
    assert main(["train", "--resume", str(d), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already at step 128 of --total-timesteps 128" in err
    assert "pass --total-timesteps above 128" in err


@pytest.mark.parametrize("flags,needle", [
    (["--algo", "sac"], "holds a ppo model; pass --algo ppo or leave --algo out"),
    (["--seed", "4"], "trained with seed=0 (its config.json) and --seed gives 4"),
    (["--env-kwargs", '{"horizon_s": 1}'], "--env-kwargs gives {\"horizon_s\": 1}"),
    (["--safety-filter"], "safety_filter=false"),
    (["--config", "x.yaml"], "--config with --resume"),
])
def test_resume_refuses_settings_that_change_the_run(tmp_path, capsys, flags, needle,
                                                    monkeypatch):
    import blindgrasp_gym.training as tr

    monkeypatch.setattr(tr, "train", lambda *a, **k: pytest.fail("trained anyway"))
    d = tmp_path / "run"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"algo": "ppo", "env_kwargs": {"horizon_s": 0.1},
                                               "seed": 0}))
    assert main(["train", "--resume", str(d), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err, err
    assert needle in err, err


@pytest.mark.parametrize("make,needle", [
    (lambda d: None, "no such folder; pass the --out folder of a previous run"),
    (lambda d: d.mkdir(), "has no config.json: pass the --out folder"),
    (lambda d: (d.mkdir(), (d / "config.json").write_text('{"algo": "ppo"}')),
     "has no model.zip or vecnormalize.pkl and no complete checkpoint"),
    (lambda d: (d.mkdir(), (d / "config.json").write_text("[1, 2]")),
     "config.json holds no mapping of settings"),
])
def test_resume_of_a_missing_or_empty_folder_is_one_line_exit_2(tmp_path, capsys, make,
                                                                 needle):
    d = tmp_path / "nothing"
    make(d)
    assert main(["train", "--resume", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    assert needle in err, err


def _fake_checkpoint(ck: Path, name: str, files=("model.zip", "vecnormalize.pkl", "state.json")):
    p = ck / name
    p.mkdir(parents=True)
    for f in files:
        (p / f).write_text("{}")
    return p


def test_the_newest_complete_checkpoint_is_chosen(tmp_path):
    ck = tmp_path / "checkpoints"
    _fake_checkpoint(ck, "step_64")
    _fake_checkpoint(ck, "step_128")
    second = _fake_checkpoint(ck, "step_128.1")                 # saved later at the same step
    _fake_checkpoint(ck, "step_256", files=("model.zip",))      # incomplete
    _fake_checkpoint(ck, ".tmp-99-step_512")                    # being written when killed
    _fake_checkpoint(ck, "model_1024.zip.d")                    # not a checkpoint name
    assert [(c.step, c.seq) for c in list_checkpoints(tmp_path)] == [(64, 0), (128, 0), (128, 1)]
    assert find_resume_checkpoint(tmp_path) == Checkpoint(second, 128, 1)


class _FakeModel:
    def __init__(self, n):
        self.num_timesteps = n

    def save(self, path):
        Path(path).write_text(f"model at {self.num_timesteps}")


class _FakeNormaliser:
    def save(self, path):
        Path(path).write_text("statistics")


def test_save_checkpoint_never_overwrites_and_leaves_no_temporary_folder(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / ".tmp-1-step_8").mkdir()        # a killed save's leftovers
    a = save_checkpoint(tmp_path, _FakeModel(8), _FakeNormaliser(), {"cost": 1.0})
    b = save_checkpoint(tmp_path, _FakeModel(8), _FakeNormaliser(), {"cost": 2.0})
    assert (a.name, b.name) == ("step_8", "step_8.1")
    assert json.loads((a / "state.json").read_text())["cost"] == 1.0
    assert json.loads((b / "state.json").read_text())["timesteps"] == 8
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["step_8", "step_8.1"]


def test_a_failed_save_leaves_no_checkpoint(tmp_path):
    class Broken(_FakeNormaliser):
        def save(self, path):
            raise OSError("disk full")
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(tmp_path, _FakeModel(8), Broken())
    assert list((tmp_path / "checkpoints").iterdir()) == []
    assert list_checkpoints(tmp_path) == []


def test_sac_checkpoints_carry_the_replay_buffer_in_the_newest_only(tmp_path, capsys,
                                                                   one_thread):
    from stable_baselines3 import SAC

    from blindgrasp_gym.training import _load_replay_buffer

    def buffer_of(c):
        model = SAC.load(c.model, device="cpu")
        _load_replay_buffer(model, c.replay_buffer)
        return model.replay_buffer

    d = tmp_path / "sac"
    kw = '{"learning_starts": 32, "batch_size": 32, "buffer_size": 1000}'
    assert main(["train", "--algo", "sac", "--total-timesteps", "96", "--algo-kwargs", kw,
                 "--checkpoint-every", "32", *TINY, "--out", str(d)]) == 0
    cks = list_checkpoints(d)
    assert [c.step for c in cks] == [32, 64, 96]
    assert [c.replay_buffer is not None for c in cks] == [False, False, True]
    # only the 96 filled rows of 1000 are written (~0.7 kB each)
    assert cks[-1].replay_buffer.stat().st_size < 96_000
    first = buffer_of(cks[-1])
    assert (first.buffer_size, first.pos, first.observations.shape[0]) == (1000, 96, 1000)
    capsys.readouterr()
    assert main(["train", "--resume", str(d), "--total-timesteps", "128", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "resuming from" in captured.out and "replay buffer" not in captured.err
    rb = buffer_of(list_checkpoints(d)[-1])
    assert (rb.buffer_size, rb.size()) == (1000, 128)   # the 96 saved transitions, 32 new ones
    np.testing.assert_array_equal(rb.observations[:96], first.observations[:96])
    np.testing.assert_array_equal(rb.actions[:96], first.actions[:96])
    assert not rb.observations[128:].any()
