"""The rules. Times are wall-clock seconds (``clock()``, default ``time.time``): alerts are about
the person's day, not the stream.

- ``counterpart``: ``match`` not followed by ``then`` within ``within_s`` (fridge opened, not
  closed) → one alert per occurrence.
- ``absent``: no ``match`` for ``within_s`` (inside the daily window ``between`` if given; e.g.
  no drink for 3 h, pill not taken by noon) → one alert until the action is seen again.
- ``trend``: today's count (or total duration) of ``match`` exceeds ``factor`` × the mean of the
  previous ``days`` days → one alert per day.

``match`` / ``then`` are an action label (``drink``) or ``TYPE:OBJECT`` (``contact_start:fridge``).
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from edge_app.config import RuleConfig
from edge_app.events.schema import EVENT_TYPES, Event
from edge_app.monitor.state import StateFile


def matches(pattern: str, ev: Event) -> bool:
    if ":" in pattern:
        typ, what = pattern.split(":", 1)
        return ev.type == typ and what in (ev.object, ev.label)
    return ev.type == "action" and ev.label == pattern


@dataclass(frozen=True)
class Producible:
    """What a configured app can emit (action labels, contact and ``object_seen`` objects, alert
    labels), to check rule patterns against; ``model``: its name, for messages."""

    model: str
    actions: frozenset[str]
    contact_objects: frozenset[str]
    seen_objects: frozenset[str]
    alerts: frozenset[str]


def _listed(names: frozenset[str]) -> str:
    return ", ".join(sorted(names)) or "none"


def unmatchable(pattern: str, can: Producible) -> str | None:
    """Why ``pattern`` can never match what ``can`` lists, with the way out; None if it can."""
    if ":" not in pattern:
        if pattern in can.actions:
            return None
        return (f"{pattern!r} is not an action of the model {can.model} (its actions: "
                f"{_listed(can.actions)}); use one of them or TYPE:OBJECT, e.g. "
                "contact_start:refrigerator")
    typ, what = pattern.split(":", 1)
    if typ not in EVENT_TYPES or typ == "heartbeat":
        return (f"{pattern!r}: {typ!r} is not an event type a rule can match; use action, "
                "contact_start, contact_end, object_seen or alert")
    known = {"action": can.actions | can.contact_objects, "contact_start": can.contact_objects,
             "contact_end": can.contact_objects, "object_seen": can.seen_objects,
             "alert": can.alerts}[typ]
    if what in known:
        return None
    if typ == "alert":
        return f"{pattern!r}: no rule is named {what!r} (rules: {_listed(can.alerts)})"
    if typ == "object_seen":
        return (f"{pattern!r}: {what!r} is not a class the detector reports (detection.classes:"
                f" {_listed(can.seen_objects)}); add it to detection.classes")
    where = ("an action of the model or an object of a contact" if typ == "action"
             else "an object of a contact")
    return (f"{pattern!r}: {what!r} is not {where} (actions: {_listed(can.actions)}; contact "
            f"objects: {_listed(can.contact_objects)}); add the object to detection.classes "
            "or as a zone or tagged object to the calibration file")


def _hhmm(day: dt.date, text: str) -> float:
    h, m = (int(x) for x in text.split(":"))
    return dt.datetime.combine(day, dt.time(h, m)).timestamp()


class ActivityMonitor:
    """``observe(event)`` and ``tick()`` return alert fields; state saved on every change."""

    def __init__(self, rules: Sequence[RuleConfig], state_file: str | None = None,
                 clock: Callable[[], float] = time.time, tick_s: float = 1.0) -> None:
        self.rules = list(rules)
        self.clock = clock
        self.tick_s = tick_s
        self._store = StateFile(state_file) if state_file else None
        self._state: dict[str, dict[str, Any]] = {}
        self._next_tick = 0.0
        self._loaded = False

    def load(self) -> ActivityMonitor:
        saved = self._store.load() if self._store else {}
        now = self.clock()
        for r in self.rules:
            st = saved.get(r.name)
            if not isinstance(st, dict) or st.get("kind") != r.kind:
                st = {"kind": r.kind, "since": now}
            self._state[r.name] = st
        self._loaded = True
        return self

    def save(self) -> None:
        if self._store is not None and self._loaded:
            self._store.save(self._state)

    def state(self, rule: str) -> dict[str, Any]:
        return self._state[rule]

    def _alert(self, r: RuleConfig, message: str, **extra: Any) -> dict[str, Any]:
        return {"label": r.name, "data": {"rule": r.name, "kind": r.kind, "message": message,
                                          **extra}}

    def observe(self, ev: Event) -> list[dict[str, Any]]:
        if not self._loaded:
            self.load()
        if ev.type in ("alert", "heartbeat"):
            return []
        now = self.clock()
        out: list[dict[str, Any]] = []
        changed = False
        for r in self.rules:
            st = self._state[r.name]
            if r.kind == "counterpart":
                if r.then is not None and matches(r.then, ev) and st.get("pending") is not None:
                    st.pop("pending", None)
                    st.pop("alerted", None)
                    changed = True
                elif matches(r.match, ev) and st.get("pending") is None:
                    st["pending"] = now
                    st["pending_event"] = ev.id
                    changed = True
            elif matches(r.match, ev):
                changed = True
                if r.kind == "absent":
                    st["last"] = now
                else:
                    out.extend(self._trend(r, st, ev, now))
        if changed:
            self.save()
        return out

    def _trend(self, r: RuleConfig, st: dict[str, Any], ev: Event,
               now: float) -> list[dict[str, Any]]:
        today = dt.date.fromtimestamp(now)
        per_day: dict[str, float] = st.setdefault("per_day", {})
        amount = 1.0
        if r.measure == "duration":
            if ev.t_start_ns is None or ev.t_end_ns is None:
                return []
            amount = (ev.t_end_ns - ev.t_start_ns) / 1e9
        key = today.isoformat()
        per_day[key] = per_day.get(key, 0.0) + amount
        previous = [per_day[d] for d in sorted(per_day) if d < key][-r.days:]
        keep = {d for d in sorted(per_day)[-(r.days + 1):]}
        for d in list(per_day):
            if d not in keep:
                del per_day[d]
        if not previous or st.get("alerted_day") == key:
            return []
        mean = sum(previous) / len(previous)
        if per_day[key] > r.factor * mean:
            st["alerted_day"] = key
            unit = "times" if r.measure == "count" else "s"
            return [self._alert(r, f"{r.match}: {per_day[key]:.0f} {unit} today vs "
                                   f"{mean:.1f} a day over the last {len(previous)} days",
                                today=per_day[key], mean_previous=mean)]
        return []

    def tick(self, force: bool = False) -> list[dict[str, Any]]:
        """Clock-driven checks (overdue counterparts, absent actions), about once a second."""
        if not self._loaded:
            self.load()
        now = self.clock()
        if not force and now < self._next_tick:
            return []
        self._next_tick = now + self.tick_s
        out: list[dict[str, Any]] = []
        for r in self.rules:
            st = self._state[r.name]
            assert r.within_s is not None or r.kind == "trend"
            if r.kind == "counterpart" and st.get("pending") is not None \
                    and not st.get("alerted") and now - st["pending"] > (r.within_s or 0):
                st["alerted"] = True
                out.append(self._alert(
                    r, f"{r.match} not followed by {r.then} within {r.within_s:.0f} s",
                    since=st["pending"], event_id=st.get("pending_event")))
            elif r.kind == "absent":
                ref = max(st.get("last", st["since"]), st["since"])
                if r.between is not None:
                    today = dt.date.fromtimestamp(now)
                    start, end = (_hhmm(today, t) for t in r.between)
                    if not start <= now <= end:
                        continue
                    ref = max(ref, start)
                if now - ref > (r.within_s or 0) and st.get("alerted_ref") != ref:
                    st["alerted_ref"] = ref
                    out.append(self._alert(r, f"no {r.match} for {(now - ref) / 60:.0f} min",
                                           since=ref))
        if out:
            self.save()
        return out
