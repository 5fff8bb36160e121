"""Progress for long commands, on a terminal and in a log file alike.

:func:`progress_bar` is the one way the package shows progress (training, evaluation episodes,
the studies, ``demo``). When the stream (stderr by default) is a terminal it is a tqdm bar.
Otherwise (output redirected to a file, a pipe, a batch job's log) tqdm would print nothing
useful, so it is a :class:`LineProgress` with the same interface that prints one plain line
every ``BLINDGRASP_PROGRESS_EVERY`` seconds (30 by default)::

    train ppo: 4096/20000 step (20%), 812 step/s, elapsed 0:00:05, left 0:00:19

and a final line when it closes (``leave=True``)::

    train ppo: done, 20000/20000 step in 0:00:24 (833 step/s)

``disable=True`` (the commands' ``--no-progress``) prints nothing either way.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from collections.abc import Iterable, Iterator
from typing import IO, Any, Protocol

__all__ = ["progress_bar", "LineProgress", "ProgressBar", "progress_interval",
           "PROGRESS_EVERY_ENV", "DEFAULT_EVERY_S"]

#: The environment variable that sets the seconds between two lines in a log.
PROGRESS_EVERY_ENV = "BLINDGRASP_PROGRESS_EVERY"
#: Seconds between two progress lines when the output is not a terminal.
DEFAULT_EVERY_S = 30.0

class ProgressBar(Protocol):
    """What callers use of a bar (tqdm's names): both tqdm and :class:`LineProgress` have it."""

    n: float

    def update(self, n: float = 1) -> Any: ...

    def close(self) -> None: ...

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True,
                    **kwargs: Any) -> None: ...

    def write(self, s: str) -> None: ...

    def __enter__(self) -> Any: ...

    def __exit__(self, *exc: object) -> Any: ...

    def __iter__(self) -> Iterator[Any]: ...


def progress_interval() -> float:
    """Seconds between two progress lines: ``$BLINDGRASP_PROGRESS_EVERY`` or 30. A value that
    is not a number ≥ 0 warns and gives 30 (a log setting never stops a run); 0 prints a line
    at every update."""
    text = os.environ.get(PROGRESS_EVERY_ENV, "").strip()
    if not text:
        return DEFAULT_EVERY_S
    try:
        every = float(text)
    except ValueError:
        every = -1.0
    if not every >= 0:       # also NaN
        warnings.warn(f"{PROGRESS_EVERY_ENV}={text!r} is not a number of seconds ≥ 0; using "
                      f"{DEFAULT_EVERY_S:g} (set it to e.g. 10, or unset it)", RuntimeWarning,
                      stacklevel=3)
        return DEFAULT_EVERY_S
    return every


def _duration(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _number(x: float) -> str:
    return f"{int(x)}" if float(x).is_integer() else f"{x:.1f}"


class LineProgress:
    """A progress "bar" for a stream that is not a terminal: a plain line every ``every``
    seconds (``desc: n/total unit (pct), rate, elapsed, left``) and, with ``leave``, a final
    line at :meth:`close`. It has the parts of tqdm's interface the package uses: ``update``,
    ``close``, ``set_postfix``, ``set_postfix_str``, ``write``, ``n``, iteration over the
    wrapped iterable and use as a context manager. ``disable=True`` prints nothing."""

    def __init__(self, iterable: Iterable[Any] | None = None, *, total: float | None = None,
                 desc: str = "", unit: str = "it", leave: bool = True, initial: float = 0,
                 disable: bool = False, file: IO[str] | None = None,
                 every: float | None = None) -> None:
        if total is None and iterable is not None:
            try:
                total = len(iterable)  # type: ignore[arg-type]
            except TypeError:
                total = None
        self.iterable = iterable
        self.total, self.desc, self.unit, self.leave = total, desc, unit, leave
        self.n = self.initial = initial
        self.disable = disable
        self.file = file
        self.every = progress_interval() if every is None else float(every)
        self.postfix = ""
        self.start = self.last = time.monotonic()
        self.closed = False

    # -- what is printed
    def _stream(self) -> IO[str]:
        return sys.stderr if self.file is None else self.file

    def _print(self, line: str) -> None:
        stream = self._stream()
        print(line, file=stream)
        stream.flush()

    def _rate(self, elapsed: float) -> float | None:
        done = self.n - self.initial
        return done / elapsed if elapsed > 0 and done > 0 else None

    def line(self) -> str:
        """The progress line for now (what every ``every`` seconds prints)."""
        elapsed = time.monotonic() - self.start
        rate = self._rate(elapsed)
        count = f"{_number(self.n)} {self.unit}"
        if self.total:
            count = (f"{_number(self.n)}/{_number(self.total)} {self.unit} "
                     f"({100 * self.n / self.total:.0f}%)")
        parts = [count, "?" if rate is None else f"{rate:.3g} {self.unit}/s",
                 f"elapsed {_duration(elapsed)}"]
        if self.total and rate and self.n < self.total:
            parts.append(f"left {_duration(max(self.total - self.n, 0) / rate)}")
        if self.postfix:
            parts.append(self.postfix)
        return f"{self.desc}: " * bool(self.desc) + ", ".join(parts)

    def final_line(self) -> str:
        """The line :meth:`close` prints ("stopped" instead of "done" short of ``total``)."""
        elapsed = time.monotonic() - self.start
        rate = self._rate(elapsed)
        count = f"{_number(self.n)}" + (f"/{_number(self.total)}" if self.total else "")
        word = "stopped" if self.total and self.n < self.total else "done"
        text = (f"{word}, {count} {self.unit} in {_duration(elapsed)}"
                + ("" if rate is None else f" ({rate:.3g} {self.unit}/s)")
                + (f", {self.postfix}" if self.postfix else ""))
        return f"{self.desc}: " * bool(self.desc) + text

    # -- tqdm's interface
    def update(self, n: float = 1) -> bool:
        """Add ``n``; print a line when ``every`` seconds have passed since the last one."""
        self.n += n
        if self.disable or self.closed:
            return False
        now = time.monotonic()
        if now - self.last >= self.every:
            self.last = now
            self._print(self.line())
            return True
        return False

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True,
                    **kwargs: Any) -> None:
        items = {**dict(ordered_dict or {}), **kwargs}
        self.postfix = ", ".join(f"{k}={v}" for k, v in items.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        self.desc = desc or ""

    def write(self, s: str) -> None:
        """Print ``s`` on its own line (tqdm's ``write``: stdout)."""
        print(s, flush=True)

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.leave and not self.disable:
            self._print(self.final_line())

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Any]:
        if self.iterable is None:
            raise TypeError("this progress bar wraps no iterable: use update()")
        try:
            for x in self.iterable:
                yield x
                self.update()
        finally:
            self.close()

    def __len__(self) -> int:
        return int(self.total or 0)


def _is_terminal(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):     # no isatty, or a closed stream
        return False


def progress_bar(iterable: Iterable[Any] | None = None, *, total: float | None = None,
                 desc: str = "", unit: str = "it", leave: bool = True, initial: float = 0,
                 disable: bool = False, file: IO[str] | None = None,
                 every: float | None = None) -> ProgressBar:
    """A progress bar over ``iterable`` (or fed by ``update``): tqdm when ``file`` (stderr by
    default) is a terminal, else a :class:`LineProgress` printing a line every ``every`` seconds
    (default ``$BLINDGRASP_PROGRESS_EVERY`` or 30) and a final one. ``disable=True`` shows
    nothing."""
    stream = sys.stderr if file is None else file
    if not disable and _is_terminal(stream):
        from tqdm import tqdm

        bar: ProgressBar = tqdm(iterable, total=total, desc=desc, unit=unit, leave=leave,
                                initial=initial, file=file)
        return bar
    return LineProgress(iterable, total=total, desc=desc, unit=unit, leave=leave,
                        initial=initial, disable=disable, file=file, every=every)
