"""Hand–object contact per (hand, object): it starts after ``min_duration_s`` within ``enter_m``
of the box and ends after ``release_s`` beyond ``exit_m`` (hysteresis) or ``lost_s`` unseen; a
detected object held by a tracked hand survives ``hold_s`` unseen (the cup at the mouth).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.joints import adapt, joint_names
from edge_app.contact.objects import ObjectObservation
from edge_app.errors import UsageError

HANDS = ("left_wrist", "right_wrist")


@dataclass(frozen=True)
class ContactEvent:
    kind: str  # "start" or "end"
    hand: str
    object: str
    t_ns: int  # start: when the hand first came near; end: when it last was near
    t_emit_ns: int  # stream time at which the event became certain
    distance_m: float
    hands: tuple[str, ...] = ()  # per object (ObjectContacts): every hand in the contact


@dataclass
class _Open:
    first: ContactEvent
    now: set[str]  # hands in contact now
    every: list[str]  # every hand of this contact, in the order they came
    last_near_ns: int = 0
    min_d: float = float("inf")


class ObjectContacts:
    """Per-hand contacts merged per object (first hand's start to last hand's end)."""

    def __init__(self) -> None:
        self._open: dict[str, _Open] = {}

    def feed(self, events: Iterable[ContactEvent]) -> Iterator[ContactEvent]:
        """The per-object events for these per-hand ones."""
        for ev in events:
            cur = self._open.get(ev.object)
            if ev.kind == "start":
                if cur is None:
                    self._open[ev.object] = _Open(ev, {ev.hand}, [ev.hand], ev.t_ns,
                                                  ev.distance_m)
                    yield replace(ev, hands=(ev.hand,))
                else:
                    cur.now.add(ev.hand)
                    cur.every += [] if ev.hand in cur.every else [ev.hand]
                    cur.min_d = min(cur.min_d, ev.distance_m)
                continue
            if cur is None:
                continue
            cur.now.discard(ev.hand)
            cur.last_near_ns = max(cur.last_near_ns, ev.t_ns)
            cur.min_d = min(cur.min_d, ev.distance_m)
            if not cur.now:
                del self._open[ev.object]
                yield ContactEvent("end", cur.first.hand, ev.object, cur.last_near_ns,
                                   ev.t_emit_ns, cur.min_d, tuple(cur.every))


@dataclass
class _Pair:
    near_since_ns: int | None = None
    far_since_ns: int | None = None
    active: bool = False
    last_near_ns: int = 0
    last_seen_ns: int = 0
    start_ns: int = 0
    min_d: float = field(default=float("inf"))
    from_detector: bool = False  # the object's name comes from the detector (may flicker)


class ContactDetector:
    """Feed ``update(t_ns, joints_m, joint_set, observations)``; yields ContactEvents."""

    def __init__(self, enter_m: float = 0.10, exit_m: float = 0.15, min_duration_s: float = 0.3,
                 release_s: float = 0.3, lost_s: float = 1.0, hands: tuple[str, ...] = HANDS,
                 hold_s: float = 3.0, gap_s: float = 0.25) -> None:
        if not 0 < enter_m <= exit_m:
            raise UsageError(f"contact distances enter={enter_m} m, exit={exit_m} m; need "
                             "0 < enter <= exit")
        if min(min_duration_s, release_s, lost_s, hold_s, gap_s) < 0:
            raise UsageError("contact durations must be >= 0 s")
        self.enter_m, self.exit_m = enter_m, exit_m
        self.min_ns, self.release_ns = int(min_duration_s * 1e9), int(release_s * 1e9)
        self.lost_ns = int(lost_s * 1e9)
        self.hold_ns = max(int(hold_s * 1e9), self.lost_ns)
        self.gap_ns = int(gap_s * 1e9)
        self.hands = hands
        self._pairs: dict[tuple[str, str], _Pair] = {}
        self.starts = 0
        self.ends = 0
        self.gaps_bridged = 0  # sightings of a held object after it was lost for > gap_s

    @property
    def active(self) -> list[tuple[str, str]]:
        """(hand, object) pairs in contact now."""
        return [k for k, p in self._pairs.items() if p.active]

    def held_identity(self, joints_m: np.ndarray, joint_set: str,
                      observations: Iterable[ObjectObservation]) -> list[ObjectObservation]:
        """Observations with a held object's name kept: a detection within ``exit_m`` of a hand
        holding an object not seen by name in this frame takes that name (the held cup the
        detector calls a bowl)."""
        obs = list(observations)
        held = [(h, o) for h, o in self.active if self._pairs[(h, o)].from_detector]
        if not held:
            return obs
        if joint_set != "canonical15":
            joints_m = adapt(joints_m, joint_set, "canonical15")
        names = joint_names("canonical15")
        seen = {o.name for o in obs if o.source == "detector"}
        out = []
        for o in obs:
            if o.source == "detector" and o.name not in {name for _, name in held}:
                for hand, name in held:
                    p = joints_m[names.index(hand)]
                    if name not in seen and np.all(np.isfinite(p)) and \
                            float(o.distance_m(p)) <= self.exit_m:
                        o = ObjectObservation(name, o.centre_m, o.half_extent_m, o.source,
                                              o.score)
                        break
            out.append(o)
        return out

    def update(self, t_ns: int, joints_m: np.ndarray | None, joint_set: str,
               observations: Iterable[ObjectObservation]) -> Iterator[ContactEvent]:
        obs = list(observations)
        if joints_m is not None and joint_set != "canonical15":  # hands named alike everywhere
            joints_m = adapt(joints_m, joint_set, "canonical15")
            joint_set = "canonical15"
        names = joint_names(joint_set)
        seen: set[tuple[str, str]] = set()
        tracked: set[str] = set()
        if joints_m is not None:
            for hand in self.hands:
                if hand not in names:
                    continue
                p = joints_m[names.index(hand)]
                if not np.all(np.isfinite(p)):
                    continue
                tracked.add(hand)
                for o in obs:
                    key = (hand, o.name)
                    seen.add(key)
                    yield from self._step(key, t_ns, float(o.distance_m(p)),
                                          o.source == "detector")
        for key, pair in list(self._pairs.items()):
            if key in seen or not pair.active:
                continue
            held = pair.from_detector and key[0] in tracked  # it moves with the hand
            if t_ns - pair.last_seen_ns > (self.hold_ns if held else self.lost_ns):
                yield self._end(key, pair, t_ns)

    def finish(self, t_ns: int) -> Iterator[ContactEvent]:
        """End every open contact (stream over)."""
        for key, pair in self._pairs.items():
            if pair.active:
                yield self._end(key, pair, t_ns)

    def _end(self, key: tuple[str, str], pair: _Pair, t_ns: int) -> ContactEvent:
        """The contact of ``pair`` is over; the next one starts from scratch."""
        pair.active = False
        pair.near_since_ns = pair.far_since_ns = None
        self.ends += 1
        return ContactEvent("end", key[0], key[1], pair.last_near_ns, t_ns, pair.min_d)

    def _step(self, key: tuple[str, str], t_ns: int, d: float, from_detector: bool = False
              ) -> Iterator[ContactEvent]:
        pair = self._pairs.setdefault(key, _Pair())
        pair.from_detector = from_detector
        if t_ns - pair.last_seen_ns > self.gap_ns:
            if pair.active:
                self.gaps_bridged += 1
            else:  # an approach seen long ago is no part of this one
                pair.near_since_ns = None
        pair.last_seen_ns = t_ns
        if d <= self.enter_m:
            pair.far_since_ns = None
            pair.last_near_ns = t_ns
            if pair.near_since_ns is None:
                pair.near_since_ns = t_ns
                pair.min_d = d
            pair.min_d = min(pair.min_d, d)
            if not pair.active and t_ns - pair.near_since_ns >= self.min_ns:
                pair.active = True
                pair.start_ns = pair.near_since_ns
                self.starts += 1
                yield ContactEvent("start", key[0], key[1], pair.near_since_ns, t_ns, pair.min_d)
        elif d > self.exit_m or not pair.active:
            pair.near_since_ns = None if not pair.active or d > self.exit_m else pair.near_since_ns
            if pair.active:
                if pair.far_since_ns is None:
                    pair.far_since_ns = t_ns
                if t_ns - pair.far_since_ns >= self.release_ns:
                    yield self._end(key, pair, t_ns)
        else:  # between enter and exit while active: still in contact (hysteresis)
            pair.far_since_ns = None
