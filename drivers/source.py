"""The frame-source protocol and a base class that enforces its lifecycle.

Lifecycle: ``open()`` → iterate ``frames()`` → ``close()``; or ``with source: ...``. ``close()`` is
safe twice; ``frames()`` on a source that is not open raises ``SourceStateError`` naming the state.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Iterator
from types import TracebackType
from typing import Literal, Protocol, Self, runtime_checkable

from drivers.errors import SourceStateError
from drivers.types import Frame, SourceKind

State = Literal["new", "open", "closed"]


@runtime_checkable
class FrameSource(Protocol):
    """What every backend implements."""

    uri: str
    kind: SourceKind

    def open(self) -> None: ...

    def frames(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None: ...


class BaseSource(abc.ABC):
    """Lifecycle bookkeeping shared by backends; subclasses implement ``_open/_frames/_close``."""

    kind: SourceKind = "live"

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.state: State = "new"

    def open(self) -> None:
        if self.state == "open":
            return
        if self.state == "closed":
            raise SourceStateError(f"source {self.uri!r} is closed; create a new one to reopen")
        try:
            self._open()
        except BaseException:
            self._close()  # clean up whatever was opened halfway
            self.state = "closed"
            raise
        self.state = "open"

    def frames(self) -> Iterator[Frame]:
        if self.state != "open":
            raise SourceStateError(
                f"source {self.uri!r} is {self.state}; call open() (or use 'with') first")
        return self._frames()

    def close(self) -> None:
        if self.state == "open":
            self._close()
        self.state = "closed"

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @abc.abstractmethod
    def _open(self) -> None: ...

    @abc.abstractmethod
    def _frames(self) -> Iterator[Frame]: ...

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release resources; must tolerate a half-done _open()."""


class Pacer:
    """Paces replayed frames: ``wait(t_ns)`` sleeps until start_host + (t_ns − t0) / speed
    (``time.monotonic_ns``); the first call sets the start."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = speed
        self._t0: int | None = None
        self._host0 = 0

    def wait(self, t_ns: int) -> None:
        now = time.monotonic_ns()
        if self._t0 is None:
            self._t0, self._host0 = t_ns, now
            return
        delay_ns = self._host0 + int((t_ns - self._t0) / self.speed) - now
        if delay_ns > 0:
            time.sleep(delay_ns / 1e9)
