"""The runtime loop. Capture runs on its own thread into a :class:`LatestQueue` (latest-wins for
a camera, lossless for a replay); the calling thread runs the stages, sends events to the sinks
(stamped ``RUN-PID-N``), emits heartbeats and pings the systemd watchdog; ``deferred`` stages run
on their own thread. An exception other than :class:`EdgeAppError` in a stage or thread is counted
in ``thread_errors``, named in the health notes, and ends the run with exit status 1."""

from __future__ import annotations

import bisect
import collections
import contextlib
import itertools
import json
import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from drivers.source import FrameSource
from drivers.types import Frame
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event, Sink
from edge_app.notify import Notifier
from edge_app.runtime.deferred import DeferredStages, Done
from edge_app.runtime.errors import WorkerFailed
from edge_app.runtime.queue import LatestQueue
from edge_app.runtime.stages import FrameContext, Stage
from edge_app.runtime.stats import RunStats, Series, rounded

log = logging.getLogger(__name__)


@contextlib.contextmanager
def _opencv_threads(n: int | None) -> Iterator[None]:
    """``cv2.setNumThreads(n)`` for the block, the previous number restored after it."""
    if n is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class _Capture(threading.Thread):
    """Owns the source's frame iterator; puts (frame, host monotonic ns) into the queue."""

    def __init__(self, source: FrameSource, queue: LatestQueue[tuple[Frame, int]],
                 lossless: bool) -> None:
        super().__init__(name="capture", daemon=True)
        self.source = source
        self.queue = queue
        self.lossless = lossless
        self.stop_event = threading.Event()
        self.error: BaseException | None = None
        self.frames = 0

    def run(self) -> None:
        try:
            for frame in self.source.frames():
                if self.stop_event.is_set():
                    break
                self.queue.put((frame, time.monotonic_ns()), block=self.lossless,
                               stop=self.stop_event)
                self.frames += 1
        except BaseException as exc:  # the source died: reported as health, the loop winds down
            self.error = exc
            log.error("source %s failed: %s", getattr(self.source, "uri", "?"), exc)
        finally:
            self.queue.close()


class Runtime:
    """``Runtime(source, stages, sinks).run()`` → exit status; ``stop()`` from any thread."""

    def __init__(self, source: FrameSource, stages: Sequence[Stage], sinks: Sequence[Sink], *,
                 lossless: bool = False, queue_size: int = 4, heartbeat_s: float = 30.0,
                 max_frames: int | None = None, stats_path: str | None = None,
                 notifier: Notifier | None = None, health_notes: Sequence[str] = (),
                 on_first_frame: Callable[[Frame], None] | None = None,
                 join_timeout_s: float = 3.0, stall_s: float = 5.0,
                 drain_timeout_s: float = 10.0, blas_threads: int | None = 1,
                 opencv_threads: int | None = 1) -> None:
        self.source = source
        self.stages = list(stages)
        self.inline: list[Stage] = []  # split from self.stages when run() starts
        self.drain_timeout_s = drain_timeout_s
        self.blas_threads = blas_threads
        self.opencv_threads = opencv_threads
        self.deferred: DeferredStages | None = None
        self.sinks = list(sinks)
        self.lossless = lossless
        self.queue_size = queue_size
        self.heartbeat_s = heartbeat_s
        self.max_frames = max_frames
        self.stats_path = stats_path
        self.notifier = notifier or Notifier()
        self.health_notes = list(health_notes)
        self.on_first_frame = on_first_frame
        self.join_timeout_s = join_timeout_s
        self.stall_s = stall_s
        self.stats = RunStats()
        # CPU time per inline stage (wall time: self.stats): they differ by waits for a core
        self.stage_cpu_ms: dict[str, Series] = collections.defaultdict(Series)
        self.stop_event = threading.Event()
        self.sink_errors: collections.Counter[str] = collections.Counter()
        self.stage_errors: collections.Counter[str] = collections.Counter()
        # exceptions that ended a thread or a stage of the loop (not a bad frame), by name
        self.thread_errors: collections.Counter[str] = collections.Counter()
        self.failed = False  # one of them ends the run with exit 1
        self._run_id = f"{uuid.uuid4().hex[:8]}-{os.getpid()}"
        self._event_n = itertools.count(1)
        self._captured: collections.deque[tuple[int, int]] = collections.deque(maxlen=4096)
        self._last_seq: int | None = None
        self._last_frame: Frame | None = None
        self.capture: _Capture | None = None

    def stop(self, *_: object) -> None:
        self.stop_event.set()

    # -- events -------------------------------------------------------------------------------
    def _emit(self, ev: Event) -> None:
        f = self._last_frame
        ev = ev.for_run(f"{self._run_id}-{next(self._event_n)}",
                        f.source_kind if f is not None else self.source.kind,
                        f.device_id if f is not None else "")
        self.stats.events[ev.type] += 1
        if ev.type == "action" and ev.t_end_ns is not None:
            cap = self._capture_time(ev.t_end_ns)
            if cap is not None:  # to the moment the sinks get it (not when it was made)
                self.stats.latency_s.add((time.monotonic_ns() - cap) / 1e9)
        for sink in self.sinks:
            try:
                sink.emit(ev)
            except (EdgeAppError, OSError) as exc:  # one broken sink must not stop the others
                self.sink_errors[sink.name] += 1
                if self.sink_errors[sink.name] == 1:
                    log.error("sink %s failed: %s", sink.name, exc)

    def _capture_time(self, t_ns: int) -> int | None:
        """Host time the frame at stream time ``t_ns`` (or the first after it) was captured."""
        keys = [t for t, _ in self._captured]
        i = bisect.bisect_left(keys, t_ns)
        if i < len(keys):
            return self._captured[i][1]
        return None

    def heartbeat(self, sensor: str) -> Event:
        data: dict[str, Any] = {
            "sensor": sensor, "fps": round(self.stats.current_fps(), 2),
            "frames": self.stats.frames, "dropped": self.stats.dropped,
            "seq_gaps": self.stats.seq_gaps, "stages": {s.name: s.info() for s in self.stages},
            "sinks": [s.health() for s in self.sinks], "sink_errors": dict(self.sink_errors),
            "recognition_backlog": self.deferred.inbox.qsize() if self.deferred else 0,
            "stage_errors": dict(self.stage_errors), "thread_errors": dict(self.thread_errors),
            "notes": self.health_notes,
        }
        return Event.new("heartbeat", data=data)  # source and device: stamped by _emit

    # -- the loop -----------------------------------------------------------------------------
    def run(self, *, final: bool = False) -> int:
        """Run until the source ends or stop(); SIGTERM/SIGINT stop it (main thread only), their
        handlers restored after (``final``: ignored, the process exits next)."""
        handlers: dict[signal.Signals, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                handlers[sig] = signal.signal(sig, self._on_signal)
        try:
            # OpenBLAS's and OpenCV's pools are process-wide: set for the run (None: as they are)
            from threadpoolctl import threadpool_limits

            with threadpool_limits(self.blas_threads, user_api="blas"), \
                    _opencv_threads(self.opencv_threads):
                return self._run()
        finally:
            # final: a late SIGTERM (systemd stopping us as we finish) must not turn a clean end
            # into "killed"
            for sig, h in handlers.items():
                signal.signal(sig, signal.SIG_IGN if final and h is signal.SIG_DFL else h)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        self.stop()

    def _run(self) -> int:
        opened: list[Sink] = []
        try:
            for sink in self.sinks:
                sink.open()
                opened.append(sink)
            self.source.open()
        except BaseException:  # refuse to start, closing whatever was opened halfway
            for sink in opened:
                with contextlib.suppress(Exception):
                    sink.close()
            raise
        queue: LatestQueue[tuple[Frame, int]] = LatestQueue(self.queue_size)
        self.inline = [s for s in self.stages if not getattr(s, "deferred", False)]
        deferred = [s for s in self.stages if getattr(s, "deferred", False)]
        if deferred:
            self.deferred = DeferredStages(deferred, wake=queue.wake)
            self.deferred.start()
        self.capture = _Capture(self.source, queue, self.lossless)
        self.capture.start()
        next_beat = time.monotonic() + self.heartbeat_s
        last_frame = time.monotonic()
        status = 0
        try:
            while not self.stop_event.is_set() and not self.failed:
                self.notifier.watchdog()
                item = queue.get(timeout=0.25)
                if item is None and queue.closed and len(queue) == 0:
                    break
                if item is not None:
                    self._process(*item)
                    last_frame = time.monotonic()
                    self.stats.captured = self.capture.frames
                    self.stats.dropped = queue.dropped
                self._drain()
                if time.monotonic() >= next_beat:  # also while the source delivers nothing
                    next_beat = time.monotonic() + self.heartbeat_s
                    quiet_s = time.monotonic() - last_frame
                    self._emit(self.heartbeat("ok" if quiet_s < self.stall_s else
                                              f"stalled: no frame for {quiet_s:.0f} s"))
                if self.max_frames is not None and self.stats.frames >= self.max_frames:
                    break
        finally:
            status = self._shutdown(queue)
        return status

    def _process(self, frame: Frame, capture_ns: int) -> None:
        t_loop = time.perf_counter()
        if self._last_frame is None and self.on_first_frame is not None:
            self.on_first_frame(frame)
        if self._last_seq is not None and frame.seq > self._last_seq + 1:
            self.stats.seq_gaps += frame.seq - self._last_seq - 1
        self._last_seq = frame.seq
        self._last_frame = frame
        self._captured.append((frame.t_ns, capture_ns))
        ctx = FrameContext(frame=frame, capture_ns=capture_ns, skeletons=frame.skeletons)
        for stage in self.inline:  # the deferred ones get the frame from submit() below
            t, c = time.perf_counter(), time.thread_time()
            try:
                ctx = ctx.added(stage.process(ctx))
            except WorkerFailed as exc:
                self._fail(stage.name, exc)
            except EdgeAppError as exc:  # a bad frame for one stage: counted, reported, go on
                self._stage_error(stage.name, frame.seq, exc)
            except Exception as exc:  # a bug: the run ends with exit 1
                log.exception("stage %s failed on frame %d", stage.name, frame.seq)
                self._fail(stage.name, exc)
            self.stage_cpu_ms[stage.name].add((time.thread_time() - c) * 1e3)
            self.stats.stage(stage.name, (time.perf_counter() - t) * 1e3)
        self.stats.frame(frame.t_ns, len(ctx.skeletons))
        if self.deferred is None:
            self._emit_all(ctx.events, capture_ns)
        elif not self.deferred.submit(ctx, self.stop_event) and not self.stop_event.is_set():
            self._fail("recognition", self.deferred.error)
        self.stats.loop_ms.add((time.perf_counter() - t_loop) * 1e3)
        if not self.notifier.ready_sent:
            self.notifier.ready(f"processing {getattr(self.source, 'uri', '')}")

    def _fail(self, name: str, exc: BaseException | None) -> None:
        """A stage or thread of the loop ended for good: counted, named, the run ends (exit 1)."""
        self.thread_errors[name] += 1
        if not self.failed:
            why = f"{type(exc).__name__}: {exc}" if exc is not None else "stopped"
            log.error("%s failed (%s): the run ends with exit 1", name, why)
            self.health_notes.append(f"{name} failed: {why}")
        self.failed = True

    def _stage_error(self, name: str, seq: int, exc: EdgeAppError) -> None:
        self.stage_errors[name] += 1
        if self.stage_errors[name] == 1:
            log.error("stage %s failed on frame %d: %s", name, seq, exc)
            self.health_notes.append(f"{name}: {exc}")

    def _emit_all(self, events: Sequence[Event], capture_ns: int) -> None:
        now = time.monotonic_ns()
        for ev in events:
            self.stats.loop_latency_s.add((now - capture_ns) / 1e9)
            self._emit(ev)

    def _drain(self) -> None:
        """Emit what the deferred stages finished (in frame order) and count their times."""
        if self.deferred is None:
            return
        for done in self.deferred.results():
            self._apply(done)
        if self.deferred.error is not None and not self.failed:
            self._fail("recognition", self.deferred.error)

    def _apply(self, done: Done) -> None:
        for name, ms in done.timings_ms:
            self.stats.stage(name, ms)
        for name, exc in done.errors:
            self._stage_error(name, done.seq, exc)
        self._emit_all(done.events, done.capture_ns)

    def _shutdown(self, queue: LatestQueue[tuple[Frame, int]]) -> int:
        self.notifier.stopping()
        status = 0
        cap = self.capture
        if cap is not None:
            cap.stop_event.set()
            queue.close()
            cap.join(self.join_timeout_s)
            if cap.is_alive():
                log.error("capture thread did not stop within %.1f s", self.join_timeout_s)
            self.stats.captured = cap.frames
            self.stats.dropped = queue.dropped
        with contextlib.suppress(Exception):
            self.source.close()
        if self.deferred is not None:  # the backlog becomes events before the sinks close
            # a replay that reached its end gets every result; a stop request drain_timeout_s
            ended = self.lossless and not self.stop_event.is_set() and not self.failed
            finished = self.deferred.close(None if ended else self.drain_timeout_s)
            if not finished and self.deferred.error is None:
                log.error("recognition thread did not finish its backlog within %.1f s",
                          self.drain_timeout_s)
                status = 1
            self._drain()
        self._finish_stages()
        sensor = "stopped"
        if cap is not None and cap.error is not None:  # exit 1 so systemd restarts us
            sensor = f"failed: {cap.error}"
            self.health_notes.append(f"source: {cap.error}")
            self.thread_errors["capture"] += 1
            status = 1
        if self.failed:  # exit 1 so systemd restarts us
            sensor = f"failed: {', '.join(self.thread_errors)}"
            status = 1
        self._emit(self.heartbeat(sensor))
        for sink in self.sinks:
            try:
                sink.close()
            except (EdgeAppError, OSError) as exc:
                log.error("closing sink %s: %s", sink.name, exc)
                status = 1
        if self.stats_path:
            self.write_stats(self.stats_path)
        self.notifier.close()
        return status

    def _finish_stages(self) -> None:
        """Every stage's pending results become events (in stage order) before sinks close."""
        for stage in self.stages:
            try:
                events = stage.finish(None)
            except Exception as exc:  # one stage's bug must not lose the others' events
                log.exception("stage %s failed to finish", stage.name)
                self._fail(stage.name, exc)
                continue
            for ev in events:
                self._emit(ev)

    def stage_cpu(self) -> dict[str, dict[str, float | None]]:
        """Per inline stage: mean and p95 CPU ms of the processing thread per frame."""
        return {k: {"mean_ms": rounded(v.mean()), "p95_ms": rounded(v.quantile(0.95))}
                for k, v in self.stage_cpu_ms.items()}

    def write_stats(self, path: str) -> None:
        summary = self.stats.summary()
        summary["stage_cpu"] = self.stage_cpu()
        summary["health_notes"] = self.health_notes
        summary["stage_errors"] = dict(self.stage_errors)
        summary["thread_errors"] = dict(self.thread_errors)
        summary["stage_info"] = {s.name: s.info() for s in self.stages}
        # frames the recognition thread fell behind at worst (64: the loop waited for it)
        summary["recognition_backlog_max"] = self.deferred.backlog_max if self.deferred else 0
        text = json.dumps(summary, indent=2) + "\n"
        if path == "-":
            print(text, end="")
        else:
            Path(path).write_text(text)
