"""Episodes on a local process pool, in the order given: the one place the package fans work
out (``evaluate --workers``, the robustness grid, the envelope map)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["map_in_order"]


def map_in_order(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 1, *,
                 desc: str = "", unit: str = "ep", progress: bool = True,
                 leave: bool = True, ray_address: str | None = None) -> list[Any]:
    """``[fn(x) for x in items]`` with a progress bar (:func:`~blindgrasp_gym.progress.progress_bar`:
    tqdm on a terminal, a line every 30 s in a log); with ``workers`` > 1 on a spawn pool of
    that many processes (``fn`` and the items must pickle), the results still in the order of
    ``items``, so a pool's run equals the serial one. With ``ray_address`` they are Ray tasks
    on that cluster (``"local"``: an instance started for the call), at most ``workers`` at once
    when ``workers`` > 1 (:func:`~blindgrasp_gym.distributed.ray_map`)."""
    from .progress import progress_bar

    items = list(items)
    if ray_address is not None:     # Ray tasks instead: blindgrasp_gym/distributed.py
        from .distributed import ray_map

        return ray_map(fn, items, workers if workers > 1 else None, ray_address, desc=desc,
                       unit=unit, progress=progress, leave=leave)
    bar: dict[str, Any] = dict(total=len(items), desc=desc, unit=unit, leave=leave,
                               disable=not progress)
    if workers <= 1:
        return [fn(x) for x in progress_bar(items, **bar)]
    import multiprocessing as mp

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with mp.get_context("spawn").Pool(workers) as pool:
        return list(progress_bar(pool.imap(fn, items), **bar))
