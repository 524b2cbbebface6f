"""Activity monitor rules on a controlled clock, state persisted atomically across a restart,
and the monitor inside the loop."""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from helpers import ListSource, make_frames

from edge_app.config import RuleConfig
from edge_app.events.jsonl import JsonlSink
from edge_app.events.schema import Event
from edge_app.monitor import ActivityMonitor
from edge_app.monitor.state import StateError
from edge_app.runtime import Runtime
from edge_app.runtime.stages import Added, FrameContext, MonitorStage


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


FRIDGE = RuleConfig(name="fridge_left_open", kind="counterpart",
                    match="contact_start:refrigerator", then="contact_end:refrigerator",
                    within_s=120)


def _contact(kind: str) -> Event:
    return Event.new(kind, object="refrigerator")


def _action(label: str, dur_s: float = 2.0) -> Event:
    return Event.new("action", label=label, t_start_ns=0, t_end_ns=int(dur_s * 1e9))


def test_counterpart_rule_alerts_once_when_not_closed_in_time(tmp_path: Path) -> None:
    clock = Clock(1_000_000.0)
    m = ActivityMonitor([FRIDGE], str(tmp_path / "s.json"), clock=clock, tick_s=0).load()
    assert m.observe(_contact("contact_start")) == []
    clock.t += 60
    assert m.tick() == []
    m.observe(_contact("contact_end"))  # closed in time
    clock.t += 200
    assert m.tick() == []
    m.observe(_contact("contact_start"))
    clock.t += 121
    alerts = m.tick()
    assert [a["label"] for a in alerts] == ["fridge_left_open"]
    assert "not followed by contact_end:refrigerator within 120 s" in alerts[0]["data"]["message"]
    clock.t += 100
    assert m.tick() == []  # once per occurrence


def test_counterpart_state_survives_a_restart(tmp_path: Path) -> None:
    """The fridge is opened, the service restarts, it is still open 2 minutes later: alert."""
    state = tmp_path / "state" / "monitor.json"
    clock = Clock(1_000_000.0)
    m = ActivityMonitor([FRIDGE], str(state), clock=clock, tick_s=0).load()
    m.observe(_contact("contact_start"))
    del m  # the process ends without any shutdown hook
    saved = json.loads(state.read_text())
    assert saved["rules"]["fridge_left_open"]["pending"] == 1_000_000.0
    assert [p.name for p in state.parent.iterdir()] == ["monitor.json"]  # no temp files left
    clock.t += 130
    again = ActivityMonitor([FRIDGE], str(state), clock=clock, tick_s=0).load()
    assert [a["label"] for a in again.tick()] == ["fridge_left_open"]
    # and the "already alerted" state survives too
    third = ActivityMonitor([FRIDGE], str(state), clock=clock, tick_s=0).load()
    assert third.tick() == []


def test_absent_rule_inside_a_daily_window(tmp_path: Path) -> None:
    rule = RuleConfig(name="pill", kind="absent", match="take_pill", within_s=3 * 3600,
                      between=("08:00", "12:00"))
    day = dt.date(2026, 12, 10)
    at = lambda h, m=0: dt.datetime.combine(day, dt.time(h, m)).timestamp()  # noqa: E731
    clock = Clock(at(7))
    m = ActivityMonitor([rule], str(tmp_path / "s.json"), clock=clock, tick_s=0).load()
    assert m.tick() == []
    clock.t = at(10, 59)
    assert m.tick() == []
    clock.t = at(11, 1)
    alerts = m.tick()
    assert alerts and alerts[0]["data"]["message"] == "no take_pill for 181 min"
    assert m.tick() == []
    m.observe(_action("take_pill"))
    clock.t = at(11, 30)
    assert m.tick() == []
    # the next day: alert again at 11:01 when no pill was taken
    day = dt.date(2026, 12, 11)
    clock.t = at(11, 1)
    assert len(m.tick()) == 1


def test_trend_rule_compares_today_with_previous_days(tmp_path: Path) -> None:
    rule = RuleConfig(name="search", kind="trend", match="open_cupboard", measure="duration",
                      factor=1.5, days=3)
    clock = Clock(dt.datetime(2026, 12, 1, 10).timestamp())
    m = ActivityMonitor([rule], str(tmp_path / "s.json"), clock=clock).load()
    for _day in range(3):  # 3 days of 10 s a day
        for _ in range(5):
            assert m.observe(_action("open_cupboard", 2.0)) == []
        clock.t += 86400
    alerts = []
    for _ in range(10):
        alerts += m.observe(_action("open_cupboard", 2.0))
    assert len(alerts) == 1 and alerts[0]["data"]["mean_previous"] == 10.0
    assert "16 s today vs 10.0 a day" in alerts[0]["data"]["message"]
    assert len(m.state("search")["per_day"]) <= 4


def test_corrupt_state_is_an_error_naming_the_file(tmp_path: Path) -> None:
    state = tmp_path / "s.json"
    state.write_text("{half")
    with pytest.raises(StateError, match=f"{state} is corrupt"):
        ActivityMonitor([FRIDGE], str(state)).load()


class Contacts:
    """A stage producing a fridge contact start on frame 2 and nothing after."""

    name = "contacts"

    def process(self, ctx: FrameContext) -> Added:
        if ctx.frame.seq == 2:
            return Added((ctx.event("contact_start", object="refrigerator"),))
        return Added()

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        return []

    def info(self) -> dict[str, object]:
        return {}


def test_monitor_alerts_become_events_in_the_loop(tmp_path: Path) -> None:
    rule = RuleConfig(name="fridge", kind="counterpart", match="contact_start:refrigerator",
                      then="contact_end:refrigerator", within_s=0.01)
    clock = Clock(5000.0)
    mon = ActivityMonitor([rule], str(tmp_path / "s.json"), clock=clock, tick_s=0).load()

    class Tick:
        name = "clock"
        deferred = True  # on the recognition thread, in step with the monitor that reads it

        def process(self, ctx: FrameContext) -> Added:
            clock.t += 0.005
            return Added()

        def finish(self, ctx: FrameContext | None) -> list[Event]:
            return []

        def info(self) -> dict[str, object]:
            return {}

    out = tmp_path / "ev.jsonl"
    rt = Runtime(ListSource(make_frames(10, skeletons=0)), [Tick(), Contacts(), MonitorStage(mon)],
                 [JsonlSink(str(out))], lossless=True)
    assert rt.run() == 0
    evs = [json.loads(x) for x in out.read_text().splitlines()]
    alerts = [e for e in evs if e["type"] == "alert"]
    assert len(alerts) == 1 and alerts[0]["label"] == "fridge"
    assert alerts[0]["data"]["kind"] == "counterpart"


# --- issue 28: monitor state per source -----------------------------------------------------------

def test_state_file_follows_the_source() -> None:
    """Hand cases of edge_app.commands.run.monitor_state_for: a live source keeps the config's
    file, a recording none, unless --monitor-state names one."""
    from edge_app.commands.run import monitor_state_for
    from edge_app.config import from_dict

    cfg = from_dict({"monitor": {"state_file": "svc.json", "rules": [
        {"name": "d", "kind": "absent", "match": "drink", "within_s": 60}]}})

    def state(uri: str, given: str | None = None) -> str | None:
        m = monitor_state_for(cfg, uri, given).monitor
        assert m is not None and m.rules == cfg.monitor.rules  # type: ignore[union-attr]
        return m.state_file

    assert state("oak:") == "svc.json" and state("openni2:") == "svc.json"
    assert state("replay:/x.mcap") is None and state("dataset:/d#1") is None
    assert state("openni2:rec.ONI?depth_registered=on") is None
    assert state("replay:/x.mcap", "svc.json") == "svc.json"
    assert state("oak:", "other.json") == "other.json"
    assert monitor_state_for(from_dict({}), "replay:/x.mcap", None).monitor is None


def test_a_replay_neither_reads_nor_writes_the_services_state(
        cli: Callable[[Sequence[str]], int], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The sample's drink leaves a 'counterpart' rule pending: with the config's state file a
    replay would write it there (and the next replay would start from it)."""
    service = tmp_path / "service-state.json"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"monitor:\n  state_file: {service}\n  rules:\n"
                   "    - {name: drink_then_walk, kind: counterpart, match: drink, then: walk, "
                   "within_s: 3600}\n")
    assert cli(["--replay", "--config", str(cfg)]) == 0
    assert not service.exists()
    kept = tmp_path / "replay-state.json"
    assert cli(["--replay", "--config", str(cfg), "--monitor-state", str(kept)]) == 0
    state = json.loads(kept.read_text())
    assert state["rules"]["drink_then_walk"]["pending"], state
    assert not service.exists()
    capsys.readouterr()
