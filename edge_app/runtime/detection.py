"""Object detection in the loop: :class:`Schedule` (when, on what crop), :class:`DetectionWorker`
(the detector, on its own thread or in lockstep with a file's frames), :class:`ObjectSeenEmitter`,
joined by :class:`DetectionStage`; what is held comes from the shared :class:`HeldObjects`."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app.contact import HeldObjects, detect_in_regions, hand_regions
from edge_app.detection import Detection2D, Detector
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.runtime.errors import WorkerFailed
from edge_app.runtime.stages import NOTHING, Added, FrameContext
from edge_app.runtime.stats import Series, rounded

log = logging.getLogger(__name__)
Region = tuple[int, int, int, int]
Job = tuple[int, int, npt.NDArray[np.uint8], list[Region]]  # t_ns, seq, image, crops
Result = tuple[int, int, tuple[Detection2D, ...]]  # t_ns, seq, detections


class Schedule:
    """Slots at most ``rate_hz`` a second of stream time (``idle_rate_hz`` while no wrist is near
    an object); with ``regions="hands"`` each slot takes one hand's crop, in turn."""

    def __init__(self, rate_hz: float, idle_rate_hz: float | None = None,
                 regions: str = "full") -> None:
        self.period_ns = int(1e9 / rate_hz)
        self.idle_ns = int(1e9 / idle_rate_hz) if idle_rate_hz else None
        self.regions = regions
        self.idle_slots = 0  # slots taken at the idle rate
        self._next_ns: int | None = None
        self._slot_ns: int | None = None  # stream time of the last slot taken
        self._turn = -1

    def due(self, t_ns: int, near: bool) -> bool:
        """Whether a slot is due (``near``: at rate_hz, else at idle_rate_hz)."""
        if self._next_ns is not None and t_ns < self._next_ns:
            return False
        if self.idle_ns is not None and self._slot_ns is not None and not near:
            if t_ns - self._slot_ns < self.idle_ns:
                return False
            self.idle_slots += 1
        self._slot_ns = t_ns
        return True

    def take(self, t_ns: int, lockstep: bool) -> None:
        """A slot was taken at ``t_ns``; the next counts from the last (busy: half a period on)."""
        nxt = (self._next_ns or t_ns) + self.period_ns
        self._next_ns = nxt if nxt > t_ns else t_ns + (
            self.period_ns if lockstep else self.period_ns // 2)

    def crops(self, ctx: FrameContext) -> list[Region]:
        """The crop of this slot (none: the whole image)."""
        f = ctx.frame
        if self.regions != "hands" or not ctx.skeletons or f.intrinsics is None:
            return []
        if f.color_bgr is None or f.color_bgr.shape[:2] != (f.intrinsics.height,
                                                            f.intrinsics.width):
            return []
        joints = ctx.skeletons[0].joints_in("canonical15")
        regions = hand_regions(joints, "canonical15", f.intrinsics)
        if len(regions) < 2:
            return regions
        self._turn += 1
        return [regions[self._turn % len(regions)]]


class DetectionWorker:
    """The detector: ``run(job)`` in the caller's thread, or ``submit(job)`` / ``take()`` on a
    worker thread. An :class:`EdgeAppError` is a failed run; any other exception ends the thread
    (counted in ``crashes``), restarted by the next ``submit`` up to ``max_restarts``, then
    :class:`WorkerFailed` (exit 1)."""

    def __init__(self, detector: Detector, crop_detector: Detector, full_min_score: float,
                 hand_min_score: float, join_timeout_s: float = 3.0,
                 max_restarts: int = 3) -> None:
        self.detector, self.crop_detector = detector, crop_detector
        self.full_min_score, self.hand_min_score = full_min_score, hand_min_score
        self.join_timeout_s = join_timeout_s
        self.max_restarts = max_restarts
        self.runs = self.errors = self.crashes = self.restarts = 0
        self.last_error: str | None = None
        self.last_crash: str | None = None
        self.infer_ms = Series()
        self.cpu_ms = Series()  # the worker's CPU time per run (wall time: infer_ms)
        self._job: Job | None = None
        self._result: Result | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def run(self, img: npt.NDArray[np.uint8], regions: list[Region]
            ) -> tuple[Detection2D, ...]:
        t, c = time.perf_counter(), time.thread_time()
        try:
            if regions:
                found = [d for d in detect_in_regions(self.crop_detector.detect, img, regions)
                         if d.score >= self.hand_min_score]
            else:
                found = [d for d in self.detector.detect(img) if d.score >= self.full_min_score]
            dets = tuple(d.rounded() for d in found)
        except EdgeAppError as exc:
            self.errors += 1
            self.last_error = str(exc)
            dets = ()
        self.infer_ms.add((time.perf_counter() - t) * 1e3)
        self.cpu_ms.add((time.thread_time() - c) * 1e3)
        self.runs += 1
        return dets

    @property
    def idle(self) -> bool:
        return self._job is None

    def submit(self, job: Job) -> None:
        """Hand ``job`` to the thread (call when idle); (re)starts the thread."""
        if self._thread is None or not self._thread.is_alive():
            self._start()
        with self._cond:
            self._job = job
            self._cond.notify()

    def _start(self) -> None:
        if self._thread is not None:  # it died of an unexpected exception
            if self.restarts >= self.max_restarts:
                raise WorkerFailed(f"detection worker failed {self.crashes} times, last with "
                                   f"{self.last_crash}; see the log for its traceback")
            self.restarts += 1
            log.warning("restarting the detection worker (%d of %d) after %s",
                        self.restarts, self.max_restarts, self.last_crash)
        self._thread = threading.Thread(target=self._loop, name="detection", daemon=True)
        self._thread.start()

    def take(self) -> Result | None:
        """The result of the last job, once (None: none finished since)."""
        with self._cond:
            result, self._result = self._result, None
        return result

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                with self._cond:
                    while self._job is None and not self._stop.is_set():
                        self._cond.wait(0.2)
                    job = self._job
                if job is None:
                    continue
                t_ns, seq, img, regions = job
                dets = self.run(img, regions)
                with self._cond:
                    self._result = (t_ns, seq, dets)
                    self._job = None
        except BaseException as exc:  # any bug: counted and named; the stage restarts the thread
            self.crashes += 1
            self.last_crash = f"{type(exc).__name__}: {exc}"
            log.exception("detection worker failed")
            with self._cond:
                self._job = None

    def stop(self) -> Result | None:
        """Stop the thread (waiting for a detection in progress); its last result."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(self.join_timeout_s)
            if self._thread.is_alive():
                log.error("detection thread did not stop within %.1f s", self.join_timeout_s)
        return self.take()


class ObjectSeenEmitter:
    """``object_seen`` for a class not seen in the last ``repeat_s`` of stream time; a detection
    taken for the held object (the held cup called a bowl) does not count."""

    def __init__(self, model_name: str, repeat_s: float = 30.0) -> None:
        self.model_name = model_name
        self.repeat_ns = int(repeat_s * 1e9)
        self._seen: dict[str, int] = {}  # class: stream time last seen
        self._last: tuple[Detection2D, ...] = ()
        self._last_t_ns = 0

    def publish(self, ctx: FrameContext | None, t_ns: int, seq: int,
                dets: tuple[Detection2D, ...], held: set[int],
                previous_held: set[int]) -> list[Event]:
        """Events for ``dets`` at (``t_ns``, ``seq``); ``held``/``previous_held``: indices of
        those (and the previous result's) taken for a held object."""
        for k, d in enumerate(self._last):
            if k not in previous_held:
                self._seen[d.label] = self._last_t_ns
        self._last, self._last_t_ns = dets, t_ns
        out: list[Event] = []
        for k, d in enumerate(dets):
            last = self._seen.get(d.label)
            if k in held or d.label in {e.object for e in out} or (
                    last is not None and t_ns - last <= self.repeat_ns):
                continue
            fields: dict[str, Any] = dict(
                object=d.label, confidence=d.score, t_start_ns=t_ns, t_end_ns=t_ns,
                seq_start=seq, seq_end=seq,
                data={"box": list(d.box_xyxy), "model": self.model_name})
            if ctx is not None and ctx.skeletons:
                fields["track_id"] = ctx.skeletons[0].track_id
            out.append(ctx.event("object_seen", **fields) if ctx is not None
                       else Event.new("object_seen", **fields))
        return out


class DetectionStage:
    """Object detection at most ``rate_hz`` a second of stream time: ``lockstep`` in the loop
    (a file: the same objects at any pace), else on the worker, its result picked up by a later
    frame. Every frame carries the latest result; ``held`` is shared with the contact stage."""

    name = "detection"

    def __init__(self, detector: Detector, model_name: str, rate_hz: float,
                 repeat_s: float = 30.0, join_timeout_s: float = 3.0, regions: str = "full",
                 full_min_score: float = 0.0, hand_min_score: float = 0.0,
                 lockstep: bool = False, crop_detector: Detector | None = None,
                 idle_rate_hz: float | None = None, near_m: float = 0.3,
                 hold_s: float = 1.0, held: HeldObjects | None = None) -> None:
        self.lockstep = lockstep
        self.model_name = model_name
        self.near_m, self.hold_ns = near_m, int(hold_s * 1e9)
        self.held = held
        self.schedule = Schedule(rate_hz, idle_rate_hz, regions)
        self.worker = DetectionWorker(detector, crop_detector or detector, full_min_score,
                                      hand_min_score, join_timeout_s)
        self.emitter = ObjectSeenEmitter(model_name, repeat_s)
        self.no_color = 0
        self._last: tuple[Detection2D, ...] = ()

    def _due(self, ctx: FrameContext) -> bool:
        f = ctx.frame
        near = self.schedule.idle_ns is not None and self.held is not None and self.held.near(
            f.t_ns, ctx.skeletons[0] if ctx.skeletons else None, self.near_m, self.hold_ns)
        return self.schedule.due(f.t_ns, near)

    def process(self, ctx: FrameContext) -> Added:
        f = ctx.frame
        if f.color_bgr is None:
            self.no_color += 1
        if self.lockstep:
            result = None
            if f.color_bgr is not None and self._due(ctx):
                self.schedule.take(f.t_ns, lockstep=True)
                assert f.color_bgr is not None
                result = (f.t_ns, f.seq, self.worker.run(f.color_bgr, self.schedule.crops(ctx)))
        else:
            result = self.worker.take()
            if f.color_bgr is not None and self.worker.idle and self._due(ctx):
                self.schedule.take(f.t_ns, lockstep=False)
                assert f.color_bgr is not None
                self.worker.submit((f.t_ns, f.seq, f.color_bgr, self.schedule.crops(ctx)))
        if result is None:
            return Added(objects=self._last) if self._last else NOTHING
        return Added(tuple(self._publish(ctx, *result)), objects=self._last)

    def _publish(self, ctx: FrameContext | None, t_ns: int, seq: int,
                 dets: tuple[Detection2D, ...]) -> list[Event]:
        held: set[int] = set()
        previous = self.held.ever_held() if self.held is not None else set()
        if self.held is not None and ctx is not None:
            p = self.held.place(ctx.frame, ctx.skeletons[0] if ctx.skeletons else None, dets)
            dets, held = p.objects, set(p.held)
        self._last = dets
        return self.emitter.publish(ctx, t_ns, seq, dets, held, previous)

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        """Stop the worker (waiting for a detection in progress) and report its result."""
        result = self.worker.stop()
        return self._publish(ctx, *result) if result is not None else []

    def info(self) -> dict[str, Any]:
        w = self.worker
        return {"model": self.model_name, "runs": w.runs, "frames_without_color": self.no_color,
                "infer_mean_ms": rounded(w.infer_ms.mean()),
                "infer_p95_ms": rounded(w.infer_ms.quantile(0.95)),
                "cpu_mean_ms": rounded(w.cpu_ms.mean()), "idle_slots": self.schedule.idle_slots,
                "errors": w.errors, "error": w.last_error, "crashes": w.crashes,
                "restarts": w.restarts, "crash": w.last_crash}
