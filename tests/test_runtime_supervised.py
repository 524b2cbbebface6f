"""Live sources run through the supervisor in the loop: an unplug mid-stream is survived (the
frames after the reconnect reach the loop), and when the camera is gone for good the service
exits 1 for systemd to restart it, with the events produced so far on disk."""

from __future__ import annotations

import json
from pathlib import Path

from test_supervisor import PLANS, Plan, faulty  # noqa: F401  (faulty: autouse fixture)

from drivers.supervised import SupervisedSource
from edge_app.config import from_dict
from edge_app.runtime.build import Overrides, build


def test_loop_survives_an_unplug_through_the_supervisor(tmp_path: Path) -> None:
    PLANS.extend([Plan(serial="CAM1", seqs=list(range(10)), then="disconnect"),
                  Plan(serial="CAM1", seqs=list(range(20, 30)), then="disconnect")])
    events = tmp_path / "ev.jsonl"
    cfg = from_dict({"tracking": {"enabled": "off"}, "detection": {"enabled": "off"},
                     "contact": {"enabled": "off"}})
    built = build(cfg, Overrides(uri="faulty:CAM1", events=str(events)))
    assert isinstance(built.runtime.source, SupervisedSource)  # live URIs are supervised
    # the same, with a short give-up so the test does not wait for ten backoffs
    src = SupervisedSource("faulty:CAM1", max_attempts=2, backoff_s=0.01, read_timeout_s=0.5)
    built.runtime.source = src
    rc = built.runtime.run()
    sup = src.supervisor
    assert sup is not None and sup.reconnects >= 1
    assert sup.frames_seen == 20  # both connections' frames came through
    assert built.runtime.stats.frames >= 2  # (latest-wins: a burst may be thinned)
    assert rc == 1  # gone for good: exit for Restart=on-failure, after flushing
    lines = [json.loads(x) for x in events.read_text().splitlines()]
    assert lines and lines[-1]["type"] == "heartbeat"
