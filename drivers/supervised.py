"""A supervised live source as a plain FrameSource, so the loop can use it like any other:
``create_supervised(uri, on_health=...)`` opens through drivers.supervisor.Supervisor (read
timeouts, backoff, re-enumerate by serial, reopen) and reports each state change."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from drivers.source import BaseSource
from drivers.supervisor import Health, Supervisor
from drivers.types import Frame, SourceKind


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

    def _record(self, h: Health) -> None:
        self.health = h
        if self.on_health is not None:
            self.on_health(h)

    def _open(self) -> None:
        self.supervisor = Supervisor(self.uri, on_health=self._record, **self.options)

    def _frames(self) -> Iterator[Frame]:
        assert self.supervisor is not None
        yield from self.supervisor.frames()

    def _close(self) -> None:
        if self.supervisor is not None:
            self.supervisor.close()
