"""The skeleton-tracking and hand-object contact stages (detection: edge_app.runtime.detection)."""

from __future__ import annotations

from typing import Any

from drivers.types import Frame
from edge_app.contact import (
    ContactDetector,
    ContactEvent,
    HeldObjects,
    ObjectContacts,
    ObjectObservation,
    detect_markers,
)
from edge_app.errors import EdgeAppError
from edge_app.events.schema import Event
from edge_app.pose import Tracker
from edge_app.runtime.stages import NOTHING, Added, FrameContext


class TrackingStage:
    """Skeletons from color + registered depth for frames that carry none."""

    name = "tracking"

    def __init__(self, tracker: Tracker, model_name: str) -> None:
        self.tracker = tracker
        self.model_name = model_name
        self.tracked = 0
        self.skipped = 0
        self.last_error: str | None = None

    def process(self, ctx: FrameContext) -> Added:
        f = ctx.frame
        if f.skeletons:
            return NOTHING
        if f.color_bgr is None or f.depth_mm is None or f.intrinsics is None:
            self.skipped += 1
            return NOTHING
        try:
            skeletons = self.tracker.track_frame(f)
        except EdgeAppError as exc:  # one bad frame (shape mismatch...) must not stop the loop
            self.skipped += 1
            self.last_error = str(exc)
            return NOTHING
        self.tracked += 1
        return Added(skeletons=tuple(skeletons))

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        return []

    def info(self) -> dict[str, Any]:
        runs = getattr(self.tracker, "model_runs", None)
        return {"model": self.model_name, "tracked": self.tracked, "skipped": self.skipped,
                "model_runs": runs, "reused": getattr(self.tracker, "reused", None),
                "error": self.last_error}


class ContactStage:
    """``contact_start``/``contact_end`` per object between the first person's wrists and the
    frame's objects: detections placed by ``held`` (shared with detection), ArUco-tagged objects
    (looked for every ``marker_every_s``; tags: id → (name, side in metres)) and static zones."""

    name = "contact"

    def __init__(self, detector: ContactDetector, zones: list[ObjectObservation] | None = None,
                 tags: dict[int, tuple[str, float]] | None = None,
                 dictionary: str = "DICT_4X4_50", marker_every_s: float = 0.1,
                 held: HeldObjects | None = None) -> None:
        self.detector = detector
        self.held = held if held is not None else HeldObjects(detector)
        self.zones = list(zones or [])
        self.tags = dict(tags or {})
        self.dictionary = dictionary
        self.marker_every_ns = int(marker_every_s * 1e9)
        self.starts = 0
        self.unplaced = 0
        self.markers_seen = 0
        self._last_t: int | None = None
        self._marker_t: int | None = None
        self._markers: list[ObjectObservation] = []
        self.per_object = ObjectContacts()
        self._tracks: dict[str, int | None] = {}  # object: track at start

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

    def _emit(self, ctx: FrameContext | None, ev: ContactEvent, track: int | None) -> Event:
        key = ev.object
        if ev.kind == "start":
            self.starts += 1
            self._tracks[key] = track
        else:
            track = self._tracks.pop(key, track)
        fields: dict[str, Any] = dict(
            object=ev.object, track_id=track, t_start_ns=ev.t_ns, t_end_ns=ev.t_emit_ns,
            data={"hand": ev.hand, "hands": list(ev.hands),
                  "distance_m": round(float(ev.distance_m), 3)})
        kind = "contact_start" if ev.kind == "start" else "contact_end"
        return ctx.event(kind, **fields) if ctx is not None else Event.new(kind, **fields)

    def process(self, ctx: FrameContext) -> Added:
        f = ctx.frame
        s = ctx.skeletons[0] if ctx.skeletons else None
        self._last_t = f.t_ns
        placed = self.held.place(f, s, ctx.objects)
        self.unplaced += placed.unplaced
        obs = [*self.zones, *self._tagged(f), *placed.observations]
        per_hand = self.detector.update(f.t_ns, s.joints_m if s else None,
                                        s.joint_set if s else "canonical15", obs)
        out = tuple(self._emit(ctx, ev, s.track_id if s else None)
                    for ev in self.per_object.feed(per_hand))
        return Added(out) if out else NOTHING

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        if self._last_t is None:
            return []
        return [self._emit(ctx, ev, None)
                for ev in self.per_object.feed(self.detector.finish(self._last_t))]

    def info(self) -> dict[str, Any]:
        return {"zones": len(self.zones), "tags": len(self.tags), "starts": self.starts,
                "ends": self.detector.ends, "gaps_bridged": self.detector.gaps_bridged,
                "held_renamed": self.held.renamed,
                "unplaced_objects": self.unplaced, "markers_seen": self.markers_seen}
