"""Progress that reads well wherever it goes: a tqdm bar on a terminal, and plain
periodic lines (no carriage returns, no escape codes) when stderr is a log file or a
pipe, as under ``make ... > log`` or CI.

``bar(total=..., desc=...)`` takes tqdm's common arguments (``total``, ``desc``,
``unit``, ``disable``, ``leave``, ``initial``, ``unit_scale``) and returns an object
with ``update(n)``, ``set_postfix(**kw)``, ``close()``, ``n`` / ``refresh()``; pass an
iterable as the first argument to iterate with progress.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable

EVERY_S = 15.0
"""Seconds between plain progress lines."""


def is_terminal(stream=None) -> bool:
    stream = stream if stream is not None else sys.stderr
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class PlainProgress:
    """tqdm's interface as plain lines: ``desc: 3/10 item (30 %), 12 s, about 28 s
    left`` every :data:`EVERY_S` seconds and once at the end."""

    def __init__(self, iterable: Iterable | None = None, total: int | None = None,
                 desc: str = "", unit: str = "it", disable: bool = False, initial: int = 0,
                 every_s: float = EVERY_S, stream=None, **_):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)
        self.total, self.desc, self.unit, self.disable = total, desc, unit, disable
        self.n = initial
        self.every_s, self.stream = every_s, stream if stream is not None else sys.stderr
        self.start = self.last = time.monotonic()
        self.postfix = ""
        self.closed = False

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def set_postfix(self, refresh: bool = True, **kw) -> None:
        self.postfix = ", ".join(f"{k} {v}" for k, v in kw.items())

    def refresh(self) -> None:
        if time.monotonic() - self.last >= self.every_s:
            self._line()

    def update(self, n: int = 1) -> None:
        self.n += n
        self.refresh()

    def _line(self, final: bool = False) -> None:
        if self.disable:
            return
        self.last = time.monotonic()
        spent = self.last - self.start
        text = f"{self.desc}: {self.n}"
        if self.total:
            text += f"/{self.total} {self.unit} ({100 * self.n / self.total:.0f} %)"
        else:
            text += f" {self.unit}"
        text += f", {spent:.0f} s"
        if self.total and 0 < self.n < self.total and not final:
            text += f", about {spent / self.n * (self.total - self.n):.0f} s left"
        if self.postfix:
            text += f", {self.postfix}"
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._line(final=True)


def bar(iterable: Iterable | None = None, **kw):
    """A tqdm bar on a terminal, :class:`PlainProgress` otherwise."""
    if is_terminal():
        from tqdm import tqdm

        return tqdm(iterable, **kw)
    return PlainProgress(iterable, **kw)
