"""Object actions inside a contact span (issue 25 item 3).

A contact span runs from the contact's onset (or the first tracked frame, when the object is in
the hand from the start) to its end. Within it there may be zero, one or several object actions:
the object-free spotter finds them (a cup held for minutes and sipped from three times gives
three windows), and those compatible with the object are reported with it as the object cue
(:meth:`ContactSegmenter.claim`). Only when the spotter reports nothing compatible in the whole
span does the contact path fall back on its own segment: the mean length of the object's actions
from where a hand starts moving after the onset (not from the onset: a contact made while
walking in, or a cup held still before a sip, is no part of the action), classified with the
object cue. Stillness while holding is no action.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from drivers.joints import joint_names
from drivers.types import Frame
from edge_app.errors import SegmentError
from edge_app.recognition.ensemble import Recogniser
from edge_app.spotting.interface import ContactSpan, SkeletonBuffer, SpottedAction

OPEN = 2**62  # the end of a contact span that has not ended yet


@dataclass
class _Span:
    """One contact: [start_ns, end_ns] (OPEN while it lasts); ``claimed``: the object-free
    spotter reported a compatible action in it; ``fallback``: its own segment, once classified;
    ``moved_ns``: where a hand first moved after the onset (None: not yet)."""

    obj: str
    start_ns: int
    end_ns: int = OPEN
    claimed: bool = False
    moved_ns: int | None = None
    fallback: SpottedAction | None = None
    done: bool = False  # the fallback segment was cut and classified (or there was none)


class ContactSegmenter:
    """Object actions of contact spans: ``contact_started`` / ``contact_ended`` per object,
    ``claim`` for each action the object-free spotter reports, ``push`` per frame.

    ``move_m``: how far a wrist must move relative to the neck to count as the hand moving;
    ``wait_s``: how long after a span's end the object-free spotter may still report an action
    in it (the fallback is decided then); ``min_confidence``: a fallback segment whose best
    class scores lower yields nothing (a touch that was no action).
    """

    def __init__(self, model: Recogniser, min_confidence: float = 0.05,
                 default_s: float = 3.0, move_m: float = 0.08, wait_s: float = 3.0) -> None:
        self.model = model
        self.min_confidence = min_confidence
        self.move_m = move_m
        self.wait_ns = int(wait_s * 1e9)
        durations = dict(model.train_durations_s_)
        self.actions = {k: frozenset(v) for k, v in model.object_actions_.items()}
        self.length_ns: dict[str, int] = {}
        for obj, actions in self.actions.items():
            ds = [durations[a] for a in actions if a in durations]
            self.length_ns[obj] = int((float(np.mean(ds)) if ds else default_s) * 1e9)
        known = [v for k, v in self.length_ns.items() if k != "none"]
        self.unknown_ns = int(np.mean(known)) if known else int(default_s * 1e9)
        self._buf = SkeletonBuffer(model.joint_set, max([self.unknown_ns,
                                                         *self.length_ns.values()]) * 2)
        names = joint_names(model.joint_set)
        self._hands = [names.index(n) for n in ("left_wrist", "right_wrist") if n in names]
        self._ref = names.index("neck") if "neck" in names else 0
        self._spans: list[_Span] = []
        self._pose0: dict[int, np.ndarray] = {}  # id(span): wrists - neck at its first frame

    def knows(self, obj: str) -> bool:
        """Whether the model has actions with this object (else contacts are only events)."""
        return obj in self.length_ns and obj != "none"

    def contact_started(self, obj: str, t_ns: int) -> None:
        """A contact with ``obj`` opens a span (one per object at a time)."""
        if obj == "none" or any(s.obj == obj and s.end_ns == OPEN for s in self._spans):
            return
        self._spans.append(_Span(obj, t_ns))

    def contact_ended(self, obj: str, t_ns: int) -> None:
        """The open span of ``obj`` ends at ``t_ns``."""
        for s in self._spans:
            if s.obj == obj and s.end_ns == OPEN:
                s.end_ns = max(t_ns, s.start_ns)

    def claim(self, d: SpottedAction) -> tuple[bool, str | None]:
        """Whether the object-free spotter's ``d`` is an action of a contact span it overlaps:
        (True, object) for an action the model has seen with that object, (True, None) for a
        span of an object the model has no actions for (reported as it is); (False, None) when
        ``d`` is no object action of any span."""
        spans = [s for s in self._spans
                 if min(s.end_ns, d.t_end_ns) - max(s.start_ns, d.t_start_ns) > 0]
        for s in spans:
            if self.knows(s.obj) and d.label in self.actions[s.obj]:
                s.claimed = True
                return True, s.obj
        for s in spans:
            if not self.knows(s.obj):
                s.claimed = True
                return True, None
        return False, None

    def open_spans(self) -> list[ContactSpan]:
        """The fallback segments cut but not decided yet (the span may still be claimed)."""
        return [ContactSpan(s.fallback.t_start_ns, s.fallback.t_end_ns, s.fallback.object)
                for s in self._spans if s.fallback is not None and not s.claimed]

    def push(self, frame: Frame) -> Iterator[SpottedAction]:
        self._buf.push(frame)
        if frame.skeletons:
            j = frame.skeletons[0].joints_in(self.model.joint_set)
            for s in self._spans:
                self._track_movement(s, frame.t_ns, j)
                if not s.done and s.moved_ns is not None and frame.t_ns >= \
                        s.moved_ns + self._length(s):
                    s.fallback, s.done = self._classify(s, frame.t_ns), True
        keep = []
        for s in self._spans:
            if s.end_ns != OPEN and frame.t_ns >= s.end_ns + self.wait_ns and \
                    (s.done or s.moved_ns is None):
                yield from self._decide(s, frame.t_ns)
            else:
                keep.append(s)
        self._spans = keep

    def finish(self) -> Iterator[SpottedAction]:
        t_last = self._buf.t_ns(-1) if self._buf else 0
        for s in self._spans:
            if not s.done and s.moved_ns is not None and not s.claimed:
                s.fallback, s.done = self._classify(s, t_last), True
            yield from self._decide(s, t_last)
        self._spans, self._pose0 = [], {}

    def _decide(self, s: _Span, now_ns: int) -> Iterator[SpottedAction]:
        """The span is over: its fallback is reported unless the spotter claimed the span."""
        self._pose0.pop(id(s), None)
        if s.fallback is not None and not s.claimed:
            yield replace(s.fallback, t_emit_ns=now_ns)

    def _length(self, s: _Span) -> int:
        return self.length_ns.get(s.obj, self.unknown_ns)

    def _track_movement(self, s: _Span, t_ns: int, j: np.ndarray) -> None:
        """Note where a wrist first moves ``move_m`` (relative to the neck) from its place at
        the span's first frame."""
        if s.moved_ns is not None or not s.start_ns <= t_ns <= s.end_ns:
            return
        rel = j[self._hands] - j[self._ref]
        if not np.all(np.isfinite(rel)):
            return
        base = self._pose0.setdefault(id(s), rel)
        if float(np.linalg.norm(rel - base, axis=1).max()) >= self.move_m:
            back = [r for r in self._buf.between(s.start_ns, t_ns)
                    if float(np.linalg.norm((r[2][self._hands] - r[2][self._ref]) - base,
                                            axis=1).max()) < self.move_m / 4]
            s.moved_ns = back[-1][0] if back else t_ns  # the last still frame before it

    def _classify(self, s: _Span, now_ns: int) -> SpottedAction | None:
        assert s.moved_ns is not None
        rows = self._buf.between(s.moved_ns, min(s.moved_ns + self._length(s), now_ns))
        if len(rows) < 2:
            return None
        seg = np.stack([r[2] for r in rows])
        cue = s.obj if self.knows(s.obj) else None
        try:
            label, conf = self.model.predict_with_confidence([seg], [cue])
        except SegmentError:
            return None
        if conf[0] < self.min_confidence:
            return None
        return SpottedAction(str(label[0]), rows[0][0], rows[-1][0], float(conf[0]), rows[0][1],
                             rows[-1][1], t_emit_ns=now_ns, object=s.obj if cue else None)
