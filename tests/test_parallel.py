"""``evaluate --workers N``: the episodes on a local process pool give the serial run's results,
in the same order (timings aside)."""

import json

from blindgrasp_gym.cli import main
from blindgrasp_gym.evaluation import without_timings



def test_evaluate_workers_equal_the_serial_run(tmp_path, capsys):
    base = ["evaluate", "--agent", "random,robust-pid", "--episodes", "3", "--seed", "4",
            "--env-kwargs", '{"horizon_s": 0.2, "randomize": true}', "--filter",
            "--no-progress"]
    assert main(base + ["--json", str(tmp_path / "serial.json")]) == 0
    assert main(base + ["--workers", "2", "--json", str(tmp_path / "pool.json")]) == 0
    serial = json.loads((tmp_path / "serial.json").read_text())
    pool = json.loads((tmp_path / "pool.json").read_text())
    assert without_timings(serial) == without_timings(pool)
    assert [e["seed"] for e in pool["agents"]["random"]["episodes"]] == [4, 5, 6]


def test_evaluate_workers_must_be_positive(capsys):
    assert main(["evaluate", "--workers", "0"]) == 2
    assert "--workers must be > 0" in capsys.readouterr().err


def test_map_in_order_keeps_the_order_of_its_items_on_a_pool():
    from blindgrasp_gym.parallel import map_in_order

    items = [5, 1, 4, 2, 3, 0]
    assert map_in_order(_slow_square, items, 2, progress=False) == [x * x for x in items]
    assert map_in_order(_slow_square, items, 1, progress=False) == [x * x for x in items]


def _slow_square(x):
    import time

    time.sleep(0.02 * x)      # later items finish first on the pool
    return x * x
