"""A supervised live source as a plain FrameSource, so the loop can use it like any other:
frames come through drivers.supervisor.Supervisor (read timeouts, backoff, re-enumerate by
serial, reopen) and each state change is reported.

A camera that cannot be opened at all is not retried here: ``open()`` fails at once with the
backend's own one-line error (no such device, no permission, no SDK), which is what a technician
needs to see; systemd's Restart= retries the service. Supervision starts with the first frame.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from typing import Any

from drivers.errors import DeviceNotFound, DriverError
from drivers.source import BaseSource
from drivers.supervisor import Health, Supervisor
from drivers.types import Frame, SourceKind


class _FirstConnectFailed(Exception):
    def __init__(self, health: Health) -> None:
        super().__init__(health.error)
        self.health = health


def _message(error: str | None, uri: str) -> str:
    """The backend's message without the "TypeName: " prefix the health record adds."""
    if not error:
        return f"{uri} could not be opened"
    head, sep, rest = error.partition(": ")
    return rest if sep and head.isidentifier() and head[:1].isupper() else error


class SupervisedSource(BaseSource):
    """Frames of ``uri`` through a Supervisor; ``health`` is its latest record."""

    kind: SourceKind = "live"

    def __init__(self, uri: str, on_health: Callable[[Health], None] | None = None,
                 **supervisor_options: Any) -> None:
        super().__init__(uri)
        self.on_health = on_health
        self.options = supervisor_options
        self.health: Health | None = None
        self.supervisor: Supervisor | None = None
        self._it: Iterator[Frame] | None = None
        self._first: Frame | None = None
        self._streaming = False

    def _record(self, h: Health) -> None:
        self.health = h
        if not self._streaming:
            if h.state in ("reconnecting", "failed"):
                raise _FirstConnectFailed(h)
            return
        if self.on_health is not None:
            self.on_health(h)

    def _open(self) -> None:
        self.supervisor = Supervisor(self.uri, on_health=self._record, **self.options)
        self._it = self.supervisor.frames()
        quiet = logging.getLogger("drivers.supervisor")
        level = quiet.level
        quiet.setLevel(logging.ERROR)  # the first attempt's outcome is the one line that counts
        try:
            self._first = next(self._it)
        except _FirstConnectFailed as exc:
            self.supervisor.close()
            raise DeviceNotFound(_message(exc.health.error, self.uri)) from None
        except StopIteration:
            raise DriverError(f"{self.uri} ended before its first frame") from None
        finally:
            quiet.setLevel(level)
        self._streaming = True

    def _frames(self) -> Iterator[Frame]:
        assert self._it is not None
        if self._first is not None:
            first, self._first = self._first, None
            yield first
        yield from self._it

    def _close(self) -> None:
        if self.supervisor is not None:
            self.supervisor.close()
