"""JSONL sink: one event per line, appended, flushed per event, rotated by size; ``-`` is stdout."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import IO, Any

from edge_app.events.schema import Event, EventError
from edge_app.files import make_folder


class JsonlSink:
    """Append events to ``path`` (``-``: stdout), rotated at ``max_bytes`` to ``path.1..keep``."""

    name = "jsonl"

    def __init__(self, path: str, *, max_bytes: int = 50 * 2**20, keep: int = 5) -> None:
        self.path = path
        self.max_bytes = max_bytes
        self.keep = keep
        self._f: IO[str] | None = None
        self.written = 0

    def open(self) -> None:
        if self._f is not None:
            return
        if self.path == "-":
            self._f = sys.stdout
            return
        path = Path(self.path)
        try:
            make_folder(path.parent, f"events file {path.name}")
            self._f = path.open("a", encoding="utf-8")
        except OSError as exc:
            raise EventError(f"events file {self.path} cannot be opened for writing "
                             f"({exc.strerror or exc}); pass another --events PATH or fix its "
                             "permissions") from None

    def emit(self, event: Event) -> None:
        if self._f is None:
            raise EventError(f"JSONL sink {self.path} is not open; call open() first")
        self._f.write(event.to_json() + "\n")
        self._f.flush()
        self.written += 1
        if self._f is not sys.stdout and self._f.tell() >= self.max_bytes:
            self._rotate()

    def _rotate(self) -> None:
        assert self._f is not None
        self._f.close()
        for i in range(self.keep - 1, 0, -1):
            older = Path(f"{self.path}.{i}")
            if older.exists():
                os.replace(older, f"{self.path}.{i + 1}")
        os.replace(self.path, f"{self.path}.1")
        self._f = Path(self.path).open("a", encoding="utf-8")  # noqa: SIM115 - kept open

    def health(self) -> dict[str, Any]:
        return {"sink": self.name, "path": self.path, "written": self.written}

    def close(self) -> None:
        if self._f is not None:
            if self._f is sys.stdout:
                self._f.flush()
            else:
                self._f.close()
        self._f = None


class ConsoleSink:
    """Human-readable lines on stdout (the main job's output), heartbeats left out."""

    name = "console"

    def __init__(self) -> None:
        self.t0_ns = 0
        self.printed = 0

    def open(self) -> None:
        pass

    def emit(self, event: Event) -> None:
        if event.type == "heartbeat":  # health goes to the other sinks, not to a person
            return
        print(event.human(self.t0_ns), flush=True)
        self.printed += 1

    def health(self) -> dict[str, Any]:
        return {"sink": self.name, "printed": self.printed}

    def close(self) -> None:
        sys.stdout.flush()
