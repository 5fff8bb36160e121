"""Helpers shared by the benchmark scripts (run as ``python benchmarks/NAME.py``)."""

from __future__ import annotations

import json
from typing import Any
from collections.abc import Callable


def least_disturbed(run: Callable[[], dict], repeat: int, key: str) -> dict:
    """Call ``run`` ``repeat`` times and return the result with the lowest ``key`` (as
    ``timeit`` reports its minimum: on a shared machine whole runs are sometimes 1.5× slower),
    with every run's ``key`` under ``"repeats_" + key``."""
    runs = [run() for _ in range(max(1, repeat))]
    best = min(runs, key=lambda r: r[key])
    return {**best, f"repeats_{key}": [r[key] for r in runs]}


def save_json(path: str | None, data: Any) -> None:
    """Write ``data`` to ``path`` as indented JSON (nothing when ``path`` is None)."""
    if path:
        with open(path, "w") as fh:
            json.dump(data, fh, indent=2)
        print(f"saved {path}")
