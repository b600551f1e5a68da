"""Progress of a long loop: a tqdm bar on a terminal, a few plain lines anywhere else.

A tqdm bar redraws itself with carriage returns; written to a log file or a CI console (anything that is
not a terminal) that becomes hundreds of lines. :func:`progress_bar` gives the bar only when its stream is a
terminal; otherwise it writes one line when the loop ends and, for a loop that runs longer than
``quiet_s``, a line at each quarter of its total (or every ``interval_s`` when the total is unknown).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import IO, Any, Generic, TypeVar

T = TypeVar("T")

QUIET_S = 2.0  # loops shorter than this write only their final line
INTERVAL_S = 30.0  # unknown total: a line this often
MILESTONES = (0.25, 0.5, 0.75)


def is_terminal(stream: IO[str] | None) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if callable(isatty) else False
    except (OSError, ValueError):  # a closed stream
        return False


class PlainProgress(Generic[T]):
    """The subset of tqdm's interface mucaslam uses (iterate, update, set_postfix, close, with), as plain lines."""

    def __init__(
        self,
        iterable: Iterable[T] | None = None,
        *,
        total: float | None = None,
        initial: float = 0,
        desc: str = "",
        unit: str = "it",
        file: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        quiet_s: float = QUIET_S,
        interval_s: float = INTERVAL_S,
    ) -> None:
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.iterable = iterable
        self.total = total
        self.n = initial
        self.desc = desc
        self.unit = unit
        self.file = file
        self.clock = clock
        self.quiet_s = quiet_s
        self.interval_s = interval_s
        self.postfix = ""
        self._start = clock()
        self._last_line = self._start
        self._next_milestone = 0
        self._closed = False
        while self._next_milestone < len(MILESTONES) and self._fraction() >= MILESTONES[self._next_milestone]:
            self._next_milestone += 1  # resumed work: milestones already passed are not reported

    def _fraction(self) -> float:
        return self.n / self.total if self.total else 0.0

    def _write(self, final: bool) -> None:
        stream = self.file if self.file is not None else sys.stderr
        elapsed = self.clock() - self._start
        done = f"{self.n:g}/{self.total:g}" if self.total else f"{self.n:g}"
        pct = f" ({100 * self._fraction():.0f}%)" if self.total and not final else ""
        tail = f", {self.postfix}" if self.postfix else ""
        verb = "done in" if final else "after"
        print(f"{self.desc or 'progress'}: {done} {self.unit}{pct} {verb} {elapsed:.1f} s{tail}", file=stream,
              flush=True)
        self._last_line = self.clock()

    def update(self, n: float = 1) -> None:
        self.n += n
        now = self.clock()
        if now - self._start < self.quiet_s:
            return
        if self.total:
            passed = False
            while self._next_milestone < len(MILESTONES) and self._fraction() >= MILESTONES[self._next_milestone]:
                self._next_milestone += 1
                passed = True
            if passed and self._fraction() < 1:
                self._write(final=False)
        elif now - self._last_line >= self.interval_s:
            self._write(final=False)

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._write(final=True)

    def __iter__(self) -> Iterator[T]:
        if self.iterable is None:
            raise TypeError("this progress has no iterable; call update() instead")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> PlainProgress[T]:
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class _Silent(PlainProgress[T]):
    """``disable=True``: counts, writes nothing."""

    def _write(self, final: bool) -> None:
        return


def progress_bar(
    iterable: Iterable[T] | None = None,
    *,
    total: float | None = None,
    initial: float = 0,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
    file: IO[str] | None = None,
    **bar_options: Any,
) -> Any:
    """A tqdm bar when ``file`` (default stderr) is a terminal, else a :class:`PlainProgress` (few lines).

    ``bar_options`` (``leave``, ``unit_scale``, ...) go to tqdm only. Use it like tqdm: iterate over it, or
    ``with progress(total=n) as bar: bar.update(k)``.
    """
    stream = file if file is not None else sys.stderr
    if disable:
        return _Silent(iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream)
    if is_terminal(stream):
        from tqdm import tqdm

        return tqdm(iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream, **bar_options)
    return PlainProgress(iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream)
