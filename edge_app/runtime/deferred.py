"""The stages that need only skeletons and events (recognition, the monitor) on their own thread,
so a slow search never makes tracking miss a frame. Every frame reaches it in order (a full inbox
blocks); each frame's events go back together, in frame order, to the thread that talks to the
sinks. A stage raising anything but an :class:`EdgeAppError` ends the thread (exit 1)."""

from __future__ import annotations

import collections
import dataclasses
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence

from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.runtime.stages import FrameContext, Stage

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Done:
    """One frame's events (all stages'), (stage, ms) timings and (stage, error) errors."""

    seq: int
    capture_ns: int  # host monotonic time the frame was captured
    events: list[Event]
    timings_ms: list[tuple[str, float]]
    errors: list[tuple[str, EdgeAppError]]


class DeferredStages(threading.Thread):
    """``submit(ctx)``, ``results()`` (from the processing thread), ``close()``; maxsize: frames
    waiting at most (~2 s at 30 fps); wake: called when results are ready."""

    def __init__(self, stages: Sequence[Stage], maxsize: int = 64,
                 wake: Callable[[], None] | None = None) -> None:
        super().__init__(name="recognition", daemon=True)
        self.stages = list(stages)
        self.inbox: queue.Queue[FrameContext | None] = queue.Queue(maxsize)
        self._done: collections.deque[Done] = collections.deque()
        self._wake = wake or (lambda: None)
        self.stop_event = threading.Event()  # set: give up the backlog (a thread that hangs)
        self.error: BaseException | None = None
        self.backlog_max = 0

    @staticmethod
    def slim(ctx: FrameContext) -> FrameContext:
        """The context without its images (the backlog must not hold megabytes a frame)."""
        frame = dataclasses.replace(ctx.frame, color_bgr=None, depth_mm=None,
                                    skeletons=ctx.skeletons)
        return dataclasses.replace(ctx, frame=frame)

    def submit(self, ctx: FrameContext, stop: threading.Event | None = None) -> bool:
        """Queue one frame (waits if full); False if the thread is gone or ``stop`` was set."""
        item = self.slim(ctx)
        while self.error is None and self.is_alive():
            try:
                self.inbox.put(item, timeout=0.25)
                self.backlog_max = max(self.backlog_max, self.inbox.qsize())
                return True
            except queue.Full:
                if stop is not None and stop.is_set():
                    return False
        return False

    def results(self) -> list[Done]:
        out = []
        while self._done:
            out.append(self._done.popleft())
        return out

    def run(self) -> None:
        try:
            while not self.stop_event.is_set():
                item = self.inbox.get()
                if item is None:
                    break
                self._done.append(self._process(item))
                self._wake()
        except BaseException as exc:  # not a per-frame stage error: the loop ends the run
            self.error = exc
            log.exception("recognition thread failed")
            self._wake()

    def _process(self, ctx: FrameContext) -> Done:
        timings, errors = [], []
        for stage in self.stages:
            t = time.perf_counter()
            try:
                ctx = ctx.added(stage.process(ctx))
            except EdgeAppError as exc:
                errors.append((stage.name, exc))
            timings.append((stage.name, (time.perf_counter() - t) * 1e3))
        return Done(ctx.frame.seq, ctx.capture_ns, list(ctx.events), timings, errors)

    def close(self, timeout_s: float | None) -> bool:
        """Process the backlog (within ``timeout_s``; None: all of it), then stop; False when it
        did not finish (the thread gives up)."""
        if not self.is_alive():
            return self.error is None
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            try:
                self.inbox.put(None, timeout=0.1)
                break
            except queue.Full:
                if (deadline is not None and time.monotonic() > deadline) or \
                        not self.is_alive():
                    break
        self.join(None if deadline is None else max(0.0, deadline - time.monotonic()))
        if self.is_alive():
            self.stop_event.set()
            return False
        return True
