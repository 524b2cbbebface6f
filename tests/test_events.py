"""The event schema and the JSONL sink: round trip, validation, flushed per event, rotation by
size, stdout, an unwritable path refused in one line; the main job writing JSONL."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from edge_app.events import EVENT_TYPES, SCHEMA_VERSION, Event, EventError
from edge_app.events.jsonl import JsonlSink

Cli = Callable[[Sequence[str]], int]


def _parsed(obj: dict[str, Any]) -> Event:
    """An event read back from its JSON object: the schema's version, no unknown fields, a
    known type (what a consumer of the events checks)."""
    assert obj.get("schema") == SCHEMA_VERSION, obj.get("schema")
    extra = set(obj) - {f.name for f in dataclasses.fields(Event)}
    assert not extra, f"unknown fields {sorted(extra)}"
    assert obj.get("type") in EVENT_TYPES, obj.get("type")
    return Event(**obj)


def test_event_round_trip_and_required_fields() -> None:
    ev = Event.new("action", label="drink", confidence=0.8, t_start_ns=1, t_end_ns=2,
                   seq_start=3, seq_end=4, track_id=1, source="replay", data={"model": "m"})
    d = json.loads(ev.to_json())
    assert d["schema"] == SCHEMA_VERSION == "edge-app.event/1"
    for key in ("id", "type", "t_wall", "t_mono_ns", "t_start_ns", "t_end_ns", "seq_start",
                "seq_end", "label", "confidence", "object", "track_id", "source", "data"):
        assert key in d
    assert d["t_wall"].endswith("Z")
    assert _parsed(d) == ev
    assert Event.new("alert").id != Event.new("alert").id
    with pytest.raises(EventError, match="event type 'jump' is not one of action, contact_start"):
        Event.new("jump")


def test_jsonl_appends_flushes_and_rotates(tmp_path: Path) -> None:
    path = tmp_path / "ev.jsonl"
    path.write_text(Event.new("heartbeat").to_json() + "\n")  # an earlier run's event is kept
    sink = JsonlSink(str(path), max_bytes=2000, keep=2)
    sink.open()
    ids = []
    for i in range(40):
        ev = Event.new("object_seen", object="cup", seq_start=i, seq_end=i)
        sink.emit(ev)
        ids.append(ev.id)
        if i == 0:  # flushed per event: readable before close
            assert ev.id in path.read_text()
    sink.close()
    files = [tmp_path / "ev.jsonl.2", tmp_path / "ev.jsonl.1", path]
    assert all(f.exists() for f in files) and not (tmp_path / "ev.jsonl.3").exists()
    assert all(f.stat().st_size <= 2000 + 400 for f in files)
    got = [json.loads(x)["id"] for f in files for x in f.read_text().splitlines()]
    assert got == [i for i in ids if i in got]  # in order, the oldest rotated away beyond keep
    assert got[-1] == ids[-1]


def test_unwritable_events_path_is_refused_in_one_line(cli: Cli, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli(["--replay", "--events", str(blocker / "ev.jsonl")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be opened for writing" in err and str(blocker) in err


def test_main_job_writes_jsonl_to_stdout(cli: Cli, capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    stats = tmp_path / "stats.json"
    from edge_app.data import sample_capture

    utk = sample_capture().with_name("sample_utkinect.mcap")  # a continuous skeleton stream
    assert cli(["run", "--source", f"replay:{utk}", "--frames", "260", "--events", "-",
                "--stats", str(stats)]) == 0
    out = capsys.readouterr().out
    evs = [_parsed(json.loads(line)) for line in out.splitlines()]  # nothing else
    actions = [e for e in evs if e.type == "action"]
    assert actions and actions[0].label == "walk" and actions[0].source == "replay"
    assert evs[-1].type == "heartbeat"
    s = json.loads(stats.read_text())
    assert s["frames"] == 260 and s["dropped"] == 0 and "recognition" in s["stages"]
