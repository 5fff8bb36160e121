"""progress_bar: tqdm on a terminal; in a log (not a terminal) a plain line every N seconds and a
final one; nothing with disable=True (--no-progress)."""

import io
import re

import pytest

from blindgrasp_gym import progress
from blindgrasp_gym.progress import LineProgress, progress_bar


class Terminal(io.StringIO):
    def isatty(self):
        return True


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr(progress.time, "monotonic", c)
    return c


def test_a_terminal_gets_tqdm():
    from tqdm import tqdm

    bar = progress_bar(total=3, desc="x", file=Terminal())
    assert isinstance(bar, tqdm)
    bar.close()


def test_a_log_gets_a_line_every_interval_and_a_final_line(clock):
    log = io.StringIO()
    bar = progress_bar(total=1000, desc="train ppo", unit="step", file=log, every=30)
    assert isinstance(bar, LineProgress)
    clock.t += 10
    bar.update(100)
    assert log.getvalue() == ""                      # 10 s < 30 s: nothing yet
    clock.t += 25
    bar.update(200)                                  # 35 s after the start: a line
    clock.t += 5
    bar.update(100)                                  # 5 s after that line: none
    clock.t += 40
    bar.update(600)
    bar.set_postfix(loss=0.5)
    bar.close()
    bar.close()                                      # closing twice prints once
    lines = log.getvalue().splitlines()
    assert lines == [
        "train ppo: 300/1000 step (30%), 8.57 step/s, elapsed 0:00:35, left 0:01:21",
        "train ppo: 1000/1000 step (100%), 12.5 step/s, elapsed 0:01:20",
        "train ppo: done, 1000/1000 step in 0:01:20 (12.5 step/s), loss=0.5"]


def test_the_interval_comes_from_the_environment(monkeypatch, clock):
    monkeypatch.setenv("BLINDGRASP_PROGRESS_EVERY", "2")
    log = io.StringIO()
    bar = progress_bar(total=None, desc="study", unit="run", file=log)
    for _ in range(4):
        clock.t += 1.0
        bar.update()
    bar.close()
    assert log.getvalue().splitlines() == [
        "study: 2 run, 1 run/s, elapsed 0:00:02",
        "study: 4 run, 1 run/s, elapsed 0:00:04",
        "study: done, 4 run in 0:00:04 (1 run/s)"]


@pytest.mark.parametrize("value", ["soon", "-1", "nan"])
def test_a_bad_interval_warns_and_keeps_30_s(monkeypatch, value):
    monkeypatch.setenv("BLINDGRASP_PROGRESS_EVERY", value)
    with pytest.warns(RuntimeWarning, match="BLINDGRASP_PROGRESS_EVERY"):
        assert progress.progress_interval() == 30.0


def test_wrapping_an_iterable_counts_it_and_closes_at_the_end(clock):
    log = io.StringIO()
    seen = []
    for x in progress_bar(range(5), desc="episodes", unit="ep", file=log, every=0):
        clock.t += 0.5
        seen.append(x)
    assert seen == list(range(5))
    lines = log.getvalue().splitlines()
    assert len(lines) == 6                           # every=0: each update, then the final line
    assert lines[0].startswith("episodes: 1/5 ep (20%)")
    assert lines[-1] == "episodes: done, 5/5 ep in 0:00:02 (2 ep/s)"


def test_leave_false_prints_no_final_line_and_disable_prints_nothing(clock):
    log = io.StringIO()
    with progress_bar(total=2, desc="a", file=log, leave=False, every=100) as bar:
        bar.update(2)
    assert log.getvalue() == ""
    for stream in (io.StringIO(), Terminal()):
        with progress_bar(total=2, desc="a", file=stream, disable=True, every=0) as bar:
            clock.t += 1
            bar.update(2)
        assert stream.getvalue() == ""


def test_a_bar_closed_short_of_its_total_says_stopped(clock):
    log = io.StringIO()
    bar = progress_bar(total=10, desc="train", unit="step", file=log, every=100)
    clock.t += 2
    bar.update(4)
    bar.close()
    assert log.getvalue() == "train: stopped, 4/10 step in 0:00:02 (2 step/s)\n"


def test_a_resumed_count_starts_at_initial(clock):
    log = io.StringIO()
    bar = progress_bar(total=100, initial=60, desc="train", unit="step", file=log, every=0)
    clock.t += 2
    bar.update(20)
    assert log.getvalue().splitlines() == [
        "train: 80/100 step (80%), 10 step/s, elapsed 0:00:02, left 0:00:02"]


def test_map_in_order_reports_progress_in_a_log(capsys, monkeypatch):
    """capsys's stderr is no terminal: map_in_order prints the final line (leave=True)."""
    from blindgrasp_gym.parallel import map_in_order

    assert map_in_order(abs, [-1, 2, -3], desc="items", unit="it") == [1, 2, 3]
    err = capsys.readouterr().err
    assert re.search(r"^items: done, 3/3 it in 0:00:00", err, re.M), err
    assert map_in_order(abs, [-1], desc="items", progress=False) == [1]
    assert capsys.readouterr().err == ""


def test_demo_progress_in_a_log_and_no_progress(tmp_path, capsys, monkeypatch):
    from blindgrasp_gym.cli import main

    monkeypatch.setenv("BLINDGRASP_PROGRESS_EVERY", "0")
    argv = ["demo", "--seconds", "0.03", "--print-every", "0.03", "--out", str(tmp_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert re.search(r"^demo: \d+/10 step", err, re.M), err
    assert main([*argv, "--no-progress"]) == 0
    assert "demo:" not in capsys.readouterr().err

