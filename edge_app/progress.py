"""Progress of long commands on stderr: a tqdm bar on a terminal, else a plain line every few
seconds; :func:`bar` for a counted stage, :func:`stage` to announce one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")

LINE_EVERY_S = 5.0  # the period of the plain progress line when stderr is not a terminal


class PlainBar:
    """The tqdm subset the commands use, printing ``desc: n/total unit (pct %) elapsed`` at most
    every ``every_s`` seconds, and at the end."""

    def __init__(self, total: int | None, desc: str, unit: str, stream: TextIO,
                 every_s: float = LINE_EVERY_S) -> None:
        self.total, self.desc, self.unit, self.stream = total, desc, unit, stream
        self.every_s = every_s
        self.n = 0
        self.postfix = ""
        self._t0 = self._last = time.monotonic()
        self._closed = False

    def _line(self) -> None:
        elapsed = time.monotonic() - self._t0
        count = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        post = f" {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {count} {self.unit}{pct}, {elapsed:.0f} s{post}",
              file=self.stream, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            self._line()

    def set_postfix_str(self, s: str, refresh: bool = True) -> None:
        self.postfix = s

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._line()

    def __enter__(self) -> PlainBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(total: int | None, desc: str, unit: str = "it", enabled: bool = True,
        stream: TextIO | None = None) -> tqdm | PlainBar:
    """A bar over ``total`` items: tqdm on a terminal, else :class:`PlainBar`; silent unless
    ``enabled``."""
    out = stream if stream is not None else sys.stderr
    if not enabled:
        return tqdm(total=total, disable=True)
    if out.isatty():
        return tqdm(total=total, desc=desc, unit=unit, file=out, leave=False,
                    dynamic_ncols=True)
    return PlainBar(total, desc, unit, out)


def track(items: Iterable[T], total: int | None, desc: str, unit: str = "it",
          enabled: bool = True) -> Iterator[T]:
    """Iterate ``items`` with a :func:`bar` around them."""
    with bar(total, desc, unit, enabled) as b:
        for item in items:
            yield item
            b.update(1)


def stage(message: str, enabled: bool = True) -> None:
    """Announce an uncounted stage (``train: fitting the stream model``) on stderr."""
    if enabled:
        print(message, file=sys.stderr, flush=True)
