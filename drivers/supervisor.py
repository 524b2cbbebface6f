"""Keeps a live source streaming: read timeouts, reconnects with backoff, health records.

State machine (each change is one ``Health`` record, passed to ``on_health``)::

    connecting ──first frame──► streaming ──no frame in read_timeout_s──► stalled ─┐
        ▲  │                        │                                             │
        │  └─open fails / wrong serial / DriverError / live stream ends ──────────┤
        │                                                                          ▼
        └────────────── backoff (backoff_s · 2^k, ≤ backoff_max_s) ◄──────── reconnecting
                                                    max_attempts failed in a row ──► failed
    close() or the consumer stops ──► stopped;  a replay source that ends ──► stopped

A reader thread per connection pulls frames into a small queue, so a source that blocks inside a
C call is noticed as a stall; the thread owns a stop event and is joined with a timeout (a
thread that does not stop is named in a warning). After the first connection the device's serial
(``Frame.device_id``) is pinned: reconnects open ``scheme:SERIAL`` when the URI named no device,
and a different serial is refused (retried) unless ``accept_serial_change``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass
from typing import Any, Literal

from drivers.errors import DeviceDisconnected, DriverError, InvalidOption, ReadTimeout
from drivers.registry import create_source, split_uri
from drivers.source import FrameSource
from drivers.types import Frame

log = logging.getLogger(__name__)

SupervisorState = Literal["new", "connecting", "streaming", "stalled", "reconnecting",
                          "failed", "stopped"]
SourceFactory = Callable[..., FrameSource]


@dataclass(frozen=True)
class Health:
    """One state change: counters so far and, for failures, what went wrong."""

    state: SupervisorState
    uri: str
    serial: str
    frames: int
    drops: int  # frames missing by seq gaps, summed over connections
    reconnects: int  # successful reopen after a failure
    attempt: int  # failed connection attempts in a row
    error: str | None
    t_host_ns: int


class _Reader:
    """One connection: opens the source and iterates it on its own thread into a queue."""

    def __init__(self, source: FrameSource, name: str, depth: int) -> None:
        self.source = source
        self.stop = threading.Event()
        self.items: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=depth)
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._closed = threading.Lock()
        self._done = False

    def _put(self, item: tuple[str, Any]) -> None:
        while not self.stop.is_set():
            try:
                self.items.put(item, timeout=0.05)
                return
            except queue.Full:
                continue

    def _run(self) -> None:
        try:
            self.source.open()
            for frame in self.source.frames():
                if self.stop.is_set():
                    break
                self._put(("frame", frame))
            else:
                self._put(("end", None))
        except BaseException as exc:  # handed to the supervisor, not swallowed
            self._put(("error", exc))
        finally:
            self.close_source()

    def close_source(self) -> None:
        with self._closed:
            if self._done:
                return
            self._done = True
        try:
            self.source.close()
        except (DriverError, ValueError, OSError) as exc:  # a generator still running, etc.
            log.warning("closing %s failed: %s", self.source.uri, exc)

    def shutdown(self, join_timeout_s: float) -> bool:
        """Stop the thread; True when it ended within join_timeout_s."""
        self.stop.set()
        # The reader closes its own source after its current read (closing a C library's
        # stream from another thread while it reads can crash it); only a reader still stuck
        # after half the timeout gets its source closed from here, to unblock it.
        self.thread.join(join_timeout_s / 2)
        if self.thread.is_alive():
            self.close_source()
            self.thread.join(join_timeout_s / 2)
        if self.thread.is_alive():
            log.warning("reader thread %r did not stop within %.1f s (source %s); leaving it "
                        "as a daemon", self.thread.name, join_timeout_s, self.source.uri)
            return False
        return True


class Supervisor:
    """Frames from ``uri`` that survive stalls and unplugs; ``with Supervisor(...) as s:
    for f in s.frames(): ...``. Options go to the backend's factory unchanged."""

    def __init__(self, uri: str, *, options: dict[str, Any] | None = None,
                 read_timeout_s: float = 2.0, open_timeout_s: float = 10.0,
                 backoff_s: float = 0.5, backoff_max_s: float = 8.0, max_attempts: int = 10,
                 accept_serial_change: bool = False, pin_serial: bool = True,
                 on_health: Callable[[Health], None] | None = None,
                 factory: SourceFactory = create_source, join_timeout_s: float = 2.0,
                 queue_depth: int = 4) -> None:
        self.uri = uri
        self.options = dict(options or {})
        self.read_timeout_s = read_timeout_s
        self.open_timeout_s = open_timeout_s
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.max_attempts = max_attempts
        self.accept_serial_change = accept_serial_change
        self.pin_serial = pin_serial
        self.on_health = on_health
        self.factory = factory
        self.join_timeout_s = join_timeout_s
        self.queue_depth = queue_depth
        self.state: SupervisorState = "new"
        self.serial = ""
        self.frames_seen = 0
        self.drops = 0
        self.reconnects = 0
        self.attempt = 0
        self.history: list[Health] = []
        self._stop = threading.Event()
        self._reader: _Reader | None = None
        self._connections = 0

    def _validate(self) -> None:
        for name in ("read_timeout_s", "open_timeout_s", "join_timeout_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
                raise InvalidOption(f"{name}={v!r}; use seconds > 0")
        if not 0 <= self.backoff_s <= self.backoff_max_s:
            raise InvalidOption(f"backoff_s={self.backoff_s!r}, backoff_max_s="
                                f"{self.backoff_max_s!r}; need 0 <= backoff_s <= backoff_max_s")
        if not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise InvalidOption(f"max_attempts={self.max_attempts!r}; use an int >= 1")
        if not isinstance(self.queue_depth, int) or self.queue_depth < 1:
            raise InvalidOption(f"queue_depth={self.queue_depth!r}; use an int >= 1")

    def health(self, error: str | None = None) -> Health:
        return Health(self.state, self.uri, self.serial, self.frames_seen, self.drops,
                      self.reconnects, self.attempt, error, time.monotonic_ns())

    def _set(self, state: SupervisorState, error: str | None = None) -> None:
        self.state = state
        record = self.health(error)
        self.history.append(record)
        log.log(logging.WARNING if error else logging.INFO, "%s: %s%s", self.uri, state,
                f" ({error})" if error else "")
        if self.on_health is not None:
            self.on_health(record)

    def _connect_uri(self) -> str:
        scheme, rest = split_uri(self.uri)
        if self.pin_serial and self.serial and not rest:
            return f"{scheme}:{self.serial}"
        return self.uri

    def frames(self) -> Iterator[Frame]:
        """Frames across reconnects; raises DeviceDisconnected after max_attempts failures."""
        self._validate()
        self._stop.clear()
        try:
            yield from self._run()
        finally:
            self._drop_reader()
            if self.state != "failed":
                self._set("stopped")

    def _run(self) -> Iterator[Frame]:
        last_error = ""
        while not self._stop.is_set():
            if self.attempt:
                if self.attempt >= self.max_attempts:
                    self._set("failed", last_error)
                    raise DeviceDisconnected(
                        f"{self.uri}: gave up after {self.attempt} failed connection attempts; "
                        f"last error: {last_error}; check the cable and run 'edge-app devices'")
                self._set("reconnecting", last_error)
                delay = min(self.backoff_s * 2 ** (self.attempt - 1), self.backoff_max_s)
                if self._stop.wait(delay):
                    return
            self._set("connecting")
            uri = self._connect_uri()
            try:
                source = self.factory(uri, **self.options)
            except DriverError as exc:
                last_error = str(exc)
                self.attempt += 1
                continue
            self._connections += 1
            reader = _Reader(source, f"supervisor-reader-{self._connections}", self.queue_depth)
            self._reader = reader
            reader.thread.start()
            outcome = yield from self._stream(reader)
            self._drop_reader()
            if outcome is None:  # replay ended or stop requested
                return
            last_error = outcome
            self.attempt += 1

    def _stream(self, reader: _Reader) -> Generator[Frame, None, str | None]:
        """Frames of one connection; returns None (clean end) or why the connection failed."""
        timeout = self.open_timeout_s
        last_seq: int | None = None
        streaming = False
        while not self._stop.is_set():
            try:
                kind, item = self._next_item(reader, timeout)
            except queue.Empty:
                if self._stop.is_set():
                    return None
                what = "first frame" if not streaming else "frame"
                msg = f"no {what} in {timeout:g} s"
                if streaming:
                    self._set("stalled", msg)
                return str(ReadTimeout(f"{self.uri}: {msg}"))
            if kind == "error":
                if not isinstance(item, DriverError | OSError):
                    raise item
                return f"{type(item).__name__}: {item}"
            if kind == "end":
                if reader.source.kind == "replay":
                    return None
                return "the live stream ended"
            frame: Frame = item
            if not streaming:
                if self.serial and frame.device_id != self.serial:
                    if not self.accept_serial_change:
                        return (f"device serial {frame.device_id!r} is not the expected "
                                f"{self.serial!r} (refused; pass accept_serial_change=True "
                                "to follow a replaced camera)")
                    log.warning("%s: camera replaced: serial %s → %s", self.uri, self.serial,
                                frame.device_id)
                if self.frames_seen and self.attempt:
                    self.reconnects += 1
                self.serial = frame.device_id
                self.attempt = 0
                streaming = True
                timeout = self.read_timeout_s
                self._set("streaming")
            if last_seq is not None and frame.seq > last_seq + 1:
                self.drops += frame.seq - last_seq - 1
            last_seq = frame.seq
            self.frames_seen += 1
            yield frame
        return None

    def _next_item(self, reader: _Reader, timeout: float) -> tuple[str, Any]:
        """The reader's next item; queue.Empty after timeout s or as soon as close() is called."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or self._stop.is_set():
                raise queue.Empty
            try:
                return reader.items.get(timeout=min(left, 0.05))
            except queue.Empty:
                continue

    def _drop_reader(self) -> None:
        if self._reader is not None:
            self._reader.shutdown(self.join_timeout_s)
            self._reader = None

    def close(self) -> None:
        """Stop streaming and join the reader thread; safe twice."""
        self._stop.set()
        self._drop_reader()

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
