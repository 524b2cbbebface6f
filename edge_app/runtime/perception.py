"""Stages wrapping the perception modules: skeleton tracking (edge_app.pose) for sources without
their own skeletons, and object detection (edge_app.detection) at a configurable rate."""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.contact import (
    ContactDetector,
    ContactEvent,
    ObjectObservation,
    detect_in_regions,
    detect_markers,
    hand_regions,
    lift_box,
)
from edge_app.detection import Detection2D, Detector
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.pose import Tracker
from edge_app.runtime.stages import FrameContext
from edge_app.runtime.stats import Series, rounded

Region = tuple[int, int, int, int]


class TrackingStage:
    """Skeletons from color + registered depth when the frame carries none (a source's own
    skeletons, e.g. NiTE or a replayed capture, are kept). Frames without color/depth are
    counted, not fatal."""

    name = "tracking"

    def __init__(self, tracker: Tracker, model_name: str) -> None:
        self.tracker = tracker
        self.model_name = model_name
        self.tracked = 0
        self.skipped = 0
        self.last_error: str | None = None

    def process(self, ctx: FrameContext) -> None:
        f = ctx.frame
        if f.skeletons:
            return
        if f.color_bgr is None or f.depth_mm is None or f.intrinsics is None:
            self.skipped += 1
            return
        try:
            ctx.skeletons = self.tracker.track_frame(f)
        except EdgeAppError as exc:  # one bad frame (shape mismatch...) must not stop the loop
            self.skipped += 1
            self.last_error = str(exc)
            return
        self.tracked += 1

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        return []

    def info(self) -> dict[str, Any]:
        # frames the pose model ran on, and those that reused its keypoints (still image)
        runs = getattr(self.tracker, "model_runs", None)
        return {"model": self.model_name, "tracked": self.tracked, "skipped": self.skipped,
                "model_runs": runs, "reused": getattr(self.tracker, "reused", None),
                "error": self.last_error}


class DetectionStage:
    """Object detection off the processing thread: a frame is handed to the detector's worker
    when it is idle and at most ``rate_hz`` times a second (stream time); its result is picked
    up by a later frame (so the loop keeps the camera's pace on two cores). An ``object_seen``
    event is emitted when a class appears that was not seen in the last ``repeat_s`` seconds;
    every frame's context carries the latest result (score and box rounded as events carry
    them). The result travels on from frame to frame through the contexts, so what the contact
    stage learns of a detection comes back with it: one it marks ``held_as`` (the held cup
    called a bowl for a moment) does not count as seeing its class.

    Hand crops go to ``crop_detector`` (default ``detector``: e.g. the same model at a smaller
    input size). With ``idle_rate_hz``, ``rate_hz`` holds only while a wrist is within
    ``near_m`` of an object the detector found in the last ``hold_s`` seconds (where the contact
    stage lifted it to 3D), and ``idle_rate_hz`` otherwise: the detector runs as often as the
    contact stage needs it (a slot on the other hand's crop, which finds nothing, does not
    make the held cup far away)."""

    name = "detection"

    def __init__(self, detector: Detector, model_name: str, rate_hz: float,
                 repeat_s: float = 30.0, join_timeout_s: float = 3.0, regions: str = "full",
                 full_min_score: float = 0.0, hand_min_score: float = 0.0,
                 synchronous: bool = False, crop_detector: Detector | None = None,
                 idle_rate_hz: float | None = None, near_m: float = 0.3,
                 hold_s: float = 1.0) -> None:
        self.synchronous = synchronous  # detect in the loop, in step with stream time
        self.detector = detector
        self.crop_detector = crop_detector or detector
        self.idle_ns = int(1e9 / idle_rate_hz) if idle_rate_hz else None
        self.near_m = near_m
        self.hold_ns = int(hold_s * 1e9)
        self._placed: dict[str, tuple[int, tuple[float, float, float]]] = {}  # label: t, xyz
        self._slot_ns: int | None = None  # stream time of the last slot taken
        self.idle_slots = 0  # slots taken at the idle rate
        self.regions = regions  # "hands": crops around the tracked hands when there are any
        self.full_min_score = full_min_score
        self.hand_min_score = hand_min_score
        self.model_name = model_name
        self.period_ns = int(1e9 / rate_hz)
        self.repeat_ns = int(repeat_s * 1e9)
        self.join_timeout_s = join_timeout_s
        self._next_ns: int | None = None
        self._last: tuple[Detection2D, ...] = ()
        self._last_t_ns = 0
        self._prev: FrameContext | None = None  # the context the latest result went out in
        self._seen: dict[str, int] = {}
        self._job: tuple[int, int, npt.NDArray[np.uint8], list[Region]] | None = None
        self._result: tuple[int, int, tuple[Detection2D, ...]] | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.runs = 0
        self.no_color = 0
        self.errors = 0
        self.last_error: str | None = None
        self.infer_ms = Series()
        self.cpu_ms = Series()  # the worker's CPU time per run (wall time: infer_ms)

    def _worker(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                while self._job is None and not self._stop.is_set():
                    self._cond.wait(0.2)
                job = self._job
            if job is None:
                continue
            t_ns, seq, img, regions = job
            dets = self._run(img, regions)
            with self._cond:
                self._result = (t_ns, seq, dets)
                self._job = None

    def _run(self, img: npt.NDArray[np.uint8], regions: list[Region]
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

    def _near(self, ctx: FrameContext) -> bool:
        """Whether a wrist of the first person is within near_m of an object of the latest
        result (its 3D position, as the contact stage lifted it)."""
        t = ctx.frame.t_ns
        for d in self._last:
            if d.position_m is not None:
                self._placed[d.held_as or d.label] = (self._last_t_ns, d.position_m)
        placed = [xyz for t0, xyz in self._placed.values() if t - t0 <= self.hold_ns]
        if not placed or not ctx.skeletons:
            return False
        from drivers.joints import joint_names

        s = ctx.skeletons[0]
        names = joint_names(s.joint_set)
        wrists = [s.joints_m[names.index(n)] for n in ("left_wrist", "right_wrist")
                  if n in names]
        obj = np.asarray(placed, np.float64)
        return any(bool(np.isfinite(w).all()) and float(
            np.linalg.norm(obj - w, axis=1).min()) <= self.near_m for w in wrists)

    def _due(self, ctx: FrameContext) -> bool:
        """A slot at rate_hz is due, and (with idle_rate_hz) a wrist is near an object or the
        idle period has passed since the last slot."""
        t = ctx.frame.t_ns
        if self._next_ns is not None and t < self._next_ns:
            return False
        if self.idle_ns is not None and self._slot_ns is not None and not self._near(ctx):
            if t - self._slot_ns < self.idle_ns:
                return False
            self.idle_slots += 1
        self._slot_ns = t
        return True

    def process(self, ctx: FrameContext) -> None:
        f = ctx.frame
        self._take_back()
        self._prev = ctx
        if self.synchronous:
            if f.color_bgr is None:
                self.no_color += 1
            elif self._due(ctx):
                self._next_ns = (self._next_ns or f.t_ns) + self.period_ns
                if self._next_ns <= f.t_ns:
                    self._next_ns = f.t_ns + self.period_ns
                self._publish(ctx, f.t_ns, f.seq, self._run(f.color_bgr, self._hand_regions(ctx)))
            ctx.objects = self._last
            return
        if self._thread is None:
            self._thread = threading.Thread(target=self._worker, name="detection", daemon=True)
            self._thread.start()
        with self._cond:
            result, self._result = self._result, None
            if f.color_bgr is None:
                self.no_color += 1
            elif self._job is None and self._due(ctx):
                # keep the cadence: the next slot counts from this one, not from this frame
                nxt = (self._next_ns or f.t_ns) + self.period_ns
                self._next_ns = nxt if nxt > f.t_ns else f.t_ns + self.period_ns // 2
                self._job = (f.t_ns, f.seq, f.color_bgr, self._hand_regions(ctx))
                self._cond.notify()
        if result is not None:
            self._publish(ctx, *result)
        ctx.objects = self._last

    def _take_back(self) -> None:
        """The latest result as the later stages left it in the previous frame's context (the
        same detections, with what they learned of them)."""
        prev = self._prev
        if prev is not None and len(prev.objects) == len(self._last) and all(
                a.label == b.label and a.box_xyxy == b.box_xyxy
                for a, b in zip(prev.objects, self._last, strict=True)):
            self._last = prev.objects

    def _hand_regions(self, ctx: FrameContext) -> list[Region]:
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
        # One crop per slot, the hands in turn: the detector keeps rate_hz (each hand is seen
        # at rate_hz / 2) instead of halving its rate on two cores.
        self._turn = getattr(self, "_turn", -1) + 1
        return [regions[self._turn % len(regions)]]

    def _publish(self, ctx: FrameContext | None, t_ns: int, seq: int,
                 dets: tuple[Detection2D, ...]) -> list[Event]:
        for d in self._last:  # the previous result, as the later stages left it
            if d.held_as is None:
                self._seen[d.label] = self._last_t_ns
        self._last, self._last_t_ns = dets, t_ns
        out: list[Event] = []
        for d in dets:
            last = self._seen.get(d.label)
            if (last is None or t_ns - last > self.repeat_ns) and d.label not in {
                    e.object for e in out}:
                fields: dict[str, Any] = dict(
                    object=d.label, confidence=d.score, t_start_ns=t_ns, t_end_ns=t_ns,
                    seq_start=seq, seq_end=seq,
                    data={"box": list(d.box_xyxy), "model": self.model_name})
                out.append(ctx.event("object_seen", **fields) if ctx is not None
                           else Event.new("object_seen", **fields))
        return out

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        """Stop the worker (waiting for a detection in progress) and report its result."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(self.join_timeout_s)
            if self._thread.is_alive():
                logging.getLogger(__name__).error(
                    "detection thread did not stop within %.1f s", self.join_timeout_s)
        result, self._result = self._result, None
        return self._publish(ctx, *result) if result is not None else []

    def info(self) -> dict[str, Any]:
        return {"model": self.model_name, "runs": self.runs, "frames_without_color": self.no_color,
                "infer_mean_ms": rounded(self.infer_ms.mean()),
                "infer_p95_ms": rounded(self.infer_ms.quantile(0.95)),
                "cpu_mean_ms": rounded(self.cpu_ms.mean()), "idle_slots": self.idle_slots,
                "errors": self.errors,
                "error": self.last_error}


class ContactStage:
    """Hand-object contact (edge_app.contact) between the first person's wrists and the objects
    of this frame: detector boxes lifted with the registered depth (edge_app.contact.lift_box),
    ArUco-tagged objects of the calibration file (posed from the marker alone, looked for every
    ``marker_every_s`` on the color image and kept until the next look) and its static zones.
    Emits ``contact_start`` / ``contact_end``.

    tags: marker id → (object name, marker side in metres); dictionary: the ArUco dictionary.
    """

    name = "contact"

    def __init__(self, detector: ContactDetector, zones: list[ObjectObservation] | None = None,
                 tags: dict[int, tuple[str, float]] | None = None,
                 dictionary: str = "DICT_4X4_50", marker_every_s: float = 0.1) -> None:
        self.detector = detector
        self.zones = list(zones or [])
        self.tags = dict(tags or {})
        self.dictionary = dictionary
        self.marker_every_ns = int(marker_every_s * 1e9)
        self.starts = 0
        self.unplaced = 0
        self.renamed = 0  # detections taken as the held object under another name
        self.markers_seen = 0
        self._last_t: int | None = None
        self._marker_t: int | None = None
        self._markers: list[ObjectObservation] = []

    def _tagged(self, f: Frame) -> list[ObjectObservation]:
        """The tagged objects in view (looked for at most every marker_every_s)."""
        if not self.tags or f.color_bgr is None or f.intrinsics is None:
            return []
        if self._marker_t is None or f.t_ns - self._marker_t >= self.marker_every_ns:
            self._marker_t = f.t_ns
            self._markers = detect_markers(f.color_bgr, f.intrinsics, self.tags,
                                           self.dictionary)
            self.markers_seen += len(self._markers)
        return self._markers

    def _observations(self, ctx: FrameContext
                      ) -> tuple[list[ObjectObservation], list[tuple[int, int]]]:
        """Observations, and (index in them, index in ctx.objects) for the detector's ones."""
        f = ctx.frame
        obs = list(self.zones) + self._tagged(f)
        lifted: list[tuple[int, int]] = []
        if ctx.objects and f.depth_mm is not None and f.intrinsics is not None and (
                f.color_bgr is None or f.color_bgr.shape[:2] == f.depth_mm.shape):
            for i, d in enumerate(ctx.objects):
                try:
                    o = lift_box(d.label, d.box_xyxy, f.depth_mm, f.intrinsics, d.score)
                except EdgeAppError:
                    o = None
                if o is None:
                    self.unplaced += 1
                else:
                    lifted.append((len(obs), i))
                    obs.append(o)
        return obs, lifted

    def _emit(self, ctx: FrameContext | None, ev: ContactEvent, track: int | None) -> Event:
        fields: dict[str, Any] = dict(
            object=ev.object, track_id=track, t_start_ns=ev.t_ns, t_end_ns=ev.t_emit_ns,
            data={"hand": ev.hand, "distance_m": round(float(ev.distance_m), 3)})
        kind = "contact_start" if ev.kind == "start" else "contact_end"
        if kind == "contact_start":
            self.starts += 1
        return ctx.event(kind, **fields) if ctx is not None else Event.new(kind, **fields)

    def process(self, ctx: FrameContext) -> None:
        s = ctx.skeletons[0] if ctx.skeletons else None
        self._last_t = ctx.frame.t_ns
        obs, lifted = self._observations(ctx)
        if s is not None:  # a held cup seen as a bowl for a moment stays the cup
            obs = self.detector.held_identity(s.joints_m, s.joint_set, obs)
            for i, k in lifted:
                if obs[i].name != ctx.objects[k].label:
                    self._held_as(ctx, k, obs[i].name)
        for ev in self.detector.update(ctx.frame.t_ns, s.joints_m if s else None,
                                       s.joint_set if s else "canonical15", obs):
            self._emit(ctx, ev, s.track_id if s else None)

    def _held_as(self, ctx: FrameContext, k: int, name: str) -> None:
        """Mark detection ``ctx.objects[k]`` as the held ``name`` (a new context tuple; the
        detection stage takes it back on the next frame) and take back this frame's
        object_seen for it: the robot must not hear of a bowl that is the cup at the person's
        mouth."""
        d = ctx.objects[k]
        if d.held_as is not None:  # the same result again on a later frame: counted already
            return
        ctx.objects = (*ctx.objects[:k], replace(d, held_as=name), *ctx.objects[k + 1:])
        self.renamed += 1
        box = list(d.box_xyxy)
        ctx.events[:] = [e for e in ctx.events if not (
            e.type == "object_seen" and e.object == d.label and e.data.get("box") == box)]

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        if self._last_t is None:
            return []
        return [self._emit(ctx, ev, None) for ev in self.detector.finish(self._last_t)]

    def info(self) -> dict[str, Any]:
        return {"zones": len(self.zones), "tags": len(self.tags), "starts": self.starts,
                "ends": self.detector.ends, "gaps_bridged": self.detector.gaps_bridged,
                "held_renamed": self.renamed,
                "unplaced_objects": self.unplaced, "markers_seen": self.markers_seen}
