"""Processing stages: each reads the frozen frame context and returns what it adds (:class:`Added`);
no stage edits what another made."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from drivers.types import Frame, Skeleton
from edge_app.detection import Detection2D
from edge_app.events.schema import Event
from edge_app.monitor import ActivityMonitor
from edge_app.recognition.geometry import levelled
from edge_app.spotting import ContactSegmenter, SpottedAction, Spotter
from edge_app.spotting.arbitration import Arbiter


@dataclass(frozen=True)
class Added:
    """What one stage adds to a frame (``skeletons``, ``objects``: None: unchanged)."""

    events: tuple[Event, ...] = ()
    skeletons: tuple[Skeleton, ...] | None = None
    objects: tuple[Detection2D, ...] | None = None


NOTHING = Added()


@dataclass(frozen=True)
class FrameContext:
    """One frame between stages; ``capture_ns``: host monotonic time; ``events``: added so far."""

    frame: Frame
    capture_ns: int
    skeletons: tuple[Skeleton, ...] = ()
    objects: tuple[Detection2D, ...] = ()
    events: tuple[Event, ...] = field(default=())

    def event(self, type: str, **fields: Any) -> Event:
        """A new event of this frame (the stage returns it in its :class:`Added`)."""
        return Event.new(type, source=self.frame.source_kind, device_id=self.frame.device_id,
                         **fields)

    def added(self, out: Added) -> FrameContext:
        """The context the next stage sees: this one with ``out`` added."""
        if out is NOTHING:
            return self
        return replace(self, skeletons=self.skeletons if out.skeletons is None else out.skeletons,
                       objects=self.objects if out.objects is None else out.objects,
                       events=self.events + out.events)


class Stage(Protocol):
    """One step of the loop: ``process`` per frame, ``finish`` at the end, ``info``."""

    name: str

    def process(self, ctx: FrameContext) -> Added: ...

    def finish(self, ctx: FrameContext | None) -> list[Event]: ...

    def info(self) -> dict[str, Any]: ...


class SegmentationStage:
    """A :class:`Spotter` for object-free actions, a :class:`ContactSegmenter` for the actions of
    contact spans (a spotted action of the contact's object takes the object; the contact's own
    segment only when none did); the :class:`Arbiter` decides which others are reported."""

    name = "recognition"
    deferred = True  # runs on the loop's recognition thread (edge_app.runtime.deferred)

    def __init__(self, spotter: Spotter, model_name: str = "",
                 contact_segmenter: ContactSegmenter | None = None,
                 arbiter: Arbiter | None = None, up_camera: npt.ArrayLike | None = None
                 ) -> None:
        """``up_camera``: up (3,) in the camera frame (the calibration's); given, skeletons are
        levelled (``geometry.levelled``) before the spotter and the contact segmenter see them."""
        self.spotter = spotter
        self.model_name = model_name
        self.up_camera = None if up_camera is None else np.asarray(up_camera, np.float64)
        self.contact_segmenter = contact_segmenter  # object actions of contact spans
        self.arbiter = arbiter or Arbiter({})
        self._track: int | None = None  # the person of the latest frame (for finish())

    def _event(self, d: SpottedAction, ctx: FrameContext | None, track: int | None,
               obj: str | None = None, by_contact: bool = False) -> Event:
        fields: dict[str, Any] = dict(label=d.label, confidence=round(d.confidence, 4),
                                      t_start_ns=d.t_start_ns, t_end_ns=d.t_end_ns,
                                      seq_start=d.seq_start, seq_end=d.seq_end, track_id=track,
                                      data={"model": self.model_name,
                                            "segmented_by": "contact" if by_contact
                                            else "window"})
        if obj is not None:
            fields["object"] = obj
        return ctx.event("action", **fields) if ctx is not None else Event.new("action", **fields)

    def process(self, ctx: FrameContext) -> Added:
        frame = ctx.frame
        if ctx.skeletons is not frame.skeletons:  # a tracker stage supplied them
            frame = replace(frame, skeletons=ctx.skeletons)
        if self.up_camera is not None and frame.skeletons:
            frame = replace(frame, skeletons=tuple(
                replace(s, joints_m=levelled(s.joints_m, self.up_camera))
                for s in frame.skeletons))
        track = ctx.skeletons[0].track_id if ctx.skeletons else self._track
        self._track = track
        out: list[Event] = []
        cs = self.contact_segmenter
        if cs is not None:
            for ev in ctx.events:
                if ev.type == "contact_start" and ev.object:
                    cs.contact_started(ev.object, ev.t_start_ns or frame.t_ns)
                elif ev.type == "contact_end" and ev.object:
                    cs.contact_ended(ev.object, ev.t_start_ns or frame.t_ns)
            out += [self._contact_event(d, ctx, track) for d in cs.push(frame)]
        out += [e for d in self.spotter.push(frame)
                if (e := self._spotted_event(d, ctx, track)) is not None]
        return Added(tuple(out)) if out else NOTHING

    def _spotted_event(self, d: SpottedAction, ctx: FrameContext | None, track: int | None
                       ) -> Event | None:
        """A spotted action's event: with its contact's object, as it is, or none."""
        cs = self.contact_segmenter
        if cs is not None:
            claimed, obj = cs.claim(d)
            if claimed:
                self.arbiter.counts["in_contact"] += 1
                return self._event(d, ctx, track, obj)
        return self._event(d, ctx, track) if self._reported(d) else None

    def _contact_event(self, d: SpottedAction, ctx: FrameContext | None, track: int | None
                       ) -> Event:
        self.arbiter.contact_action(d)
        return self._event(d, ctx, track, d.object, by_contact=True)

    def _reported(self, d: SpottedAction) -> bool:
        """Whether a window-spotted action is reported (edge_app.spotting.arbitration)."""
        cs = self.contact_segmenter
        return self.arbiter.decide(d, cs.open_spans() if cs is not None else ()) == "report"

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        out: list[Event] = []
        out += [e for d in self.spotter.finish()
                if (e := self._spotted_event(d, ctx, self._track)) is not None]
        if self.contact_segmenter is not None:  # spans the spotter's last actions did not claim
            out += [self._contact_event(d, ctx, self._track)
                    for d in self.contact_segmenter.finish()]
        return out

    def info(self) -> dict[str, Any]:
        return {"model": self.model_name, "levelled": self.up_camera is not None,
                "windows": {k: self.arbiter.counts[k]
                             for k in ("report", "merged", "straddles", "in_contact")}}


class MonitorStage:
    """The frame's events so far to the activity monitor; its alerts are events too."""

    name = "monitor"
    deferred = True  # after recognition, on its thread: it must see the actions

    def __init__(self, monitor: ActivityMonitor) -> None:
        self.monitor = monitor

    def process(self, ctx: FrameContext) -> Added:
        alerts = [a for ev in ctx.events for a in self.monitor.observe(ev)]
        alerts += self.monitor.tick()
        return Added(tuple(ctx.event("alert", **a) for a in alerts)) if alerts else NOTHING

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        self.monitor.save()
        return []

    def info(self) -> dict[str, Any]:
        return {"rules": len(self.monitor.rules)}
