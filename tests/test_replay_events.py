"""Both shipped samples, replayed through the whole app as ``edge-app --replay`` builds it, as fast
as possible and paced (``--realtime``), twice each: the same events (labels, objects, frames,
confidences, tracks, in the same order) every time, what the host's clock decides aside; and
every field of every event as the README's event table says."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from drivers.replay import CaptureReader
from edge_app.config import from_dict
from edge_app.data import sample_capture
from edge_app.runtime.build import Overrides, build

ROOT = Path(__file__).resolve().parents[1]
HOST_FIELDS = ("t_wall", "t_mono_ns")  # when this host emitted it
SAMPLES = ("sample.mcap", "sample_utkinect.mcap")


# paced at the recorded speed, but the 126 s UTKinect stream at 8x (16 s a run)
SPEED = {"sample.mcap": 1.0, "sample_utkinect.mcap": 8.0}


def _replay(name: str, realtime: bool, tmp_path: Path) -> list[dict[str, Any]]:
    out = tmp_path / f"{name}-{realtime}-{len(list(tmp_path.iterdir()))}.jsonl"
    cfg = from_dict({"source": {"speed": SPEED[name]}})
    b = build(cfg, Overrides(uri=f"replay:{sample_capture(name)}", realtime=realtime,
                             events=str(out), console=False))
    assert b.runtime.lossless  # a file-backed source: every frame, in either pace
    assert b.runtime.run() == 0
    return [json.loads(x) for x in out.read_text().splitlines()]


def _comparable(evs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The events in order without what the host decides: heartbeats (sent every
    ``events.heartbeat_s`` of wall time, so a paced run has more of them, which also moves the
    later ids on), the emission clock fields and ids (checked for gaps on their own)."""
    return [{k: v for k, v in e.items() if k not in (*HOST_FIELDS, "id")}
            for e in evs if e["type"] != "heartbeat"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], list[list[Any]]]:
    tmp = tmp_path_factory.mktemp("replays")
    return {(name, realtime): [_replay(name, realtime, tmp) for _ in range(2)]
            for name in SAMPLES for realtime in (False, True)}


def test_a_replay_gives_the_same_events_every_time_at_any_pace(
        runs: dict[tuple[str, bool], list[list[dict[str, Any]]]]) -> None:
    for name in SAMPLES:
        first = _comparable(runs[(name, False)][0])
        assert sum(e["type"] != "heartbeat" for e in first) >= 2, name
        for realtime in (False, True):
            for evs in runs[(name, realtime)]:
                assert _comparable(evs) == first, (name, realtime)
    drink = [e for e in runs[("sample.mcap", True)][1] if e["type"] == "action"]
    assert [(e["label"], e["object"]) for e in drink] == [("drink", "cup")]


def _readme_table() -> dict[str, str]:
    """field → meaning, from the README's event table (a row may name two fields)."""
    text = (ROOT / "README.md").read_text()
    start = text.index("| field | meaning |")
    rows: dict[str, str] = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        names, meaning = (c.strip() for c in line.strip("|").split("|", 1))
        for n in names.split(","):
            rows[n.strip().strip("`")] = meaning.strip()
    return rows


def _check_event(e: dict[str, Any], table: dict[str, str], device: str) -> None:
    assert set(e) == set(table), set(e) ^ set(table)
    types = re.findall(r"`(\w+)`", table["type"])
    assert e["type"] in types
    assert e["schema"] == "edge-app.event/1" and f'`"{e["schema"]}"`' == table["schema"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z", e["t_wall"])
    assert isinstance(e["t_mono_ns"], int) and e["t_mono_ns"] > 0
    assert e["source"] == "replay" and e["device_id"] == device  # the run's, on every event
    assert isinstance(e["data"], dict)
    if e["type"] == "heartbeat":
        for key in ("sensor", "fps", "frames", "dropped", "stages", "sinks", "sink_errors",
                    "stage_errors", "recognition_backlog", "notes"):
            assert f"`{key}`" in table["data"] and key in e["data"]
        assert e["track_id"] is None and e["label"] is None
        return
    assert isinstance(e["track_id"], int)  # the person the event is about, every time
    assert isinstance(e["t_start_ns"], int) and e["t_start_ns"] <= e["t_end_ns"]
    if e["type"] in ("action", "object_seen"):
        assert 0.0 <= e["confidence"] <= 1.0 and "model" in e["data"]
        assert 0 <= e["seq_start"] <= e["seq_end"]
    if e["type"] == "action":
        assert isinstance(e["label"], str) and e["label"]
        assert e["data"]["segmented_by"] in ("contact", "window")
    else:
        assert e["label"] is None
    if e["type"] in ("object_seen", "contact_start", "contact_end"):
        assert isinstance(e["object"], str) and e["object"]
    if e["type"].startswith("contact"):
        assert e["confidence"] is None and e["data"]["hand"] in ("left_wrist", "right_wrist")


def test_every_field_of_every_event_is_as_the_readme_table_says(
        runs: dict[tuple[str, bool], list[list[dict[str, Any]]]]) -> None:
    table = _readme_table()
    assert "no gap" in table["id"]
    for name in SAMPLES:
        device = next(iter(CaptureReader(sample_capture(name)).frames())).device_id
        assert device
        for evs in runs[(name, False)] + runs[(name, True)]:
            run, pid = evs[0]["id"].rsplit("-", 2)[:2]
            assert [e["id"] for e in evs] == [f"{run}-{pid}-{n}"
                                               for n in range(1, len(evs) + 1)]  # no gaps
            assert evs[-1]["type"] == "heartbeat"
            for e in evs:
                _check_event(e, table, device)
