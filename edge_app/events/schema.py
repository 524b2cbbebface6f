"""The event schema, version ``edge-app.event/1``.

One JSON object per event. Fields (None where not applicable):

- ``schema``: ``"edge-app.event/1"``; ``id``: ``<run>-<pid>-<n>``, n = 1, 2, 3… in emission
  order (a gap: a lost event; a repeat: a QoS 1 duplicate);
- ``type``: one of :data:`EVENT_TYPES`;
- ``t_wall``: ISO 8601 UTC wall time of emission; ``t_mono_ns``: host monotonic time of emission;
- ``t_start_ns`` / ``t_end_ns``: stream (device) time span the event covers;
- ``seq_start`` / ``seq_end``: frame range; ``label``; ``confidence``; ``object``; ``track_id``;
- ``source``: ``"live"`` or ``"replay"``; ``device_id``;
- ``data``: type-specific extras (alert rule and message, heartbeat health figures).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import itertools
import json
import os
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Protocol

from edge_app.errors import EdgeAppError

SCHEMA_VERSION = "edge-app.event/1"
EVENT_TYPES = ("action", "contact_start", "contact_end", "object_seen", "alert", "heartbeat")


class EventError(EdgeAppError, ValueError):
    """An event does not follow the schema, or a sink cannot take it."""


@dataclass(frozen=True)
class Event:
    """One event; build with :func:`Event.new` so ids and times are filled in."""

    type: str
    id: str
    t_wall: str
    t_mono_ns: int
    source: str = "live"
    device_id: str = ""
    t_start_ns: int | None = None
    t_end_ns: int | None = None
    seq_start: int | None = None
    seq_end: int | None = None
    label: str | None = None
    confidence: float | None = None
    object: str | None = None
    track_id: int | None = None
    data: dict[str, Any] = field(default_factory=dict)
    schema: str = SCHEMA_VERSION

    _counter = itertools.count(1)
    _run = uuid.uuid4().hex[:8]

    @classmethod
    def new(cls, type: str, **fields: Any) -> Event:
        if type not in EVENT_TYPES:
            raise EventError(f"event type {type!r} is not one of {', '.join(EVENT_TYPES)}")
        now = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        return cls(type=type, id=f"{cls._run}-{os.getpid()}-{next(cls._counter)}", t_wall=now,
                   t_mono_ns=time.monotonic_ns(), **fields)

    def for_run(self, id: str, source: str, device_id: str) -> Event:
        """This event as the runtime emits it: the run's id, source and device."""
        return dataclasses.replace(self, id=id, source=source, device_id=device_id)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {"schema": d.pop("schema"), **d}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False)

    def human(self, t0_ns: int = 0) -> str:
        """One line for a person reading the console; stream times relative to ``t0_ns``."""
        if self.type == "action":
            span = ""
            if self.t_start_ns is not None and self.t_end_ns is not None:
                span = f"{_clock(self.t_start_ns - t0_ns)} – {_clock(self.t_end_ns - t0_ns)}  "
            with_obj = f", with {self.object}" if self.object else ""
            return (f"  {span}{self.label:<14} (confidence {self.confidence or 0:.2f}, "
                    f"frames {self.seq_start}-{self.seq_end}{with_obj})")
        if self.type == "alert":
            return f"  ALERT {self.label}: {self.data.get('message', '')}"
        what = self.object or self.label or ""
        return f"  {self.type.replace('_', ' ')}: {what} (track {self.track_id})"


def _clock(t_ns: int) -> str:
    s = t_ns / 1e9
    return f"{int(s // 60):02d}:{s % 60:04.1f}"


class Sink(Protocol):
    """Where events go. ``emit`` must not lose an event once it returns; ``close`` flushes."""

    name: str

    def open(self) -> None: ...

    def emit(self, event: Event) -> None: ...

    def health(self) -> dict[str, Any]: ...

    def close(self) -> None: ...
