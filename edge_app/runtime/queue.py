"""A bounded latest-wins queue: ``put`` never blocks; when full, the oldest item is dropped."""

from __future__ import annotations

import collections
import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestQueue(Generic[T]):
    """Producer never waits (a camera cannot); the consumer gets items in order, and ``dropped``
    counts what it never saw. ``close()`` wakes the consumer; ``get`` then returns None once
    drained."""

    def __init__(self, maxsize: int = 4) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self._items: collections.deque[T] = collections.deque()
        self._maxsize = maxsize
        self._cond = threading.Condition()
        self._closed = False
        self._woken = False
        self.dropped = 0

    def put(self, item: T, block: bool = False, stop: threading.Event | None = None) -> None:
        """Add ``item``. ``block``: wait for room instead of dropping (lossless replay); the
        wait ends early when ``stop`` is set or the queue is closed."""
        with self._cond:
            while block and len(self._items) >= self._maxsize and not self._closed:
                if stop is not None and stop.is_set():
                    return
                self._cond.wait(0.1)
            if self._closed:
                return  # the consumer is gone: nothing more is taken (and none is "dropped")
            if len(self._items) >= self._maxsize:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def get(self, timeout: float | None = None) -> T | None:
        """The oldest item; None when closed and empty, on timeout, or after :meth:`wake`."""
        with self._cond:
            if not self._items and not self._closed and not self._woken:
                self._cond.wait(timeout)
            self._woken = False
            if self._items:
                item = self._items.popleft()
                self._cond.notify_all()
                return item
            return None

    def wake(self) -> None:
        """Make a waiting (or the next) ``get`` return at once: results are ready elsewhere."""
        with self._cond:
            self._woken = True
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        return len(self._items)
