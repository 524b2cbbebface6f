"""The recognition thread: deferred stages see every frame in order without images, their events
reach the sinks (from the processing thread) before the final heartbeat, their errors are
counted, a bug in one stops the loop with every event produced so far kept, and a slow deferred
stage no longer makes a paced source drop frames."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

from helpers import ListSource, make_frames
from test_runtime import PacedSource, Recorder

from edge_app.errors import SegmentError
from edge_app.events.jsonl import JsonlSink
from edge_app.events.schema import Event
from edge_app.runtime import Runtime
from edge_app.runtime.deferred import DeferredStages
from edge_app.runtime.stages import Added, FrameContext


class Deferred(Recorder):
    """A deferred stage: records thread, images and the events it was shown; emits an action
    for every ``emit_every``-th frame; can fail on one frame or crash."""

    deferred = True

    def __init__(self, name: str, delay_s: float = 0.0, emit_every: int = 0,
                 fail_on: int | None = None, crash_on: int | None = None) -> None:
        super().__init__(name, delay_s)
        self.emit_every_action = emit_every
        self.fail_on = fail_on
        self.crash_on = crash_on
        self.threads: set[str] = set()
        self.had_images = False
        self.seen_types: list[str] = []

    def process(self, ctx: FrameContext) -> Added:
        super().process(ctx)
        self.threads.add(threading.current_thread().name)
        self.had_images |= ctx.frame.color_bgr is not None or ctx.frame.depth_mm is not None
        self.seen_types += [e.type for e in ctx.events]
        seq = ctx.frame.seq
        if seq == self.fail_on:
            raise SegmentError(f"frame {seq} has no usable joints")
        if seq == self.crash_on:
            raise ZeroDivisionError("a bug in a deferred stage")
        if self.emit_every_action and seq % self.emit_every_action == 0:
            return Added((ctx.event("action", label="wave", seq_start=seq, seq_end=seq,
                                    t_start_ns=ctx.frame.t_ns, t_end_ns=ctx.frame.t_ns),))
        return Added()


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_deferred_stages_see_every_frame_in_order_off_the_processing_thread(
        tmp_path: Path) -> None:
    inline = Recorder("contact", emit_every=4)  # object_seen events on frames 0, 4, ...
    rec = Deferred("recognition", delay_s=0.002, emit_every=5)
    mon = Deferred("monitor")
    events = tmp_path / "ev.jsonl"
    stats = tmp_path / "stats.json"
    n = 60
    rt = Runtime(ListSource(make_frames(n, skeletons=1)), [inline, rec, mon],
                 [JsonlSink(str(events))], lossless=True, stats_path=str(stats))
    assert rt.run() == 0
    assert inline.seen == rec.seen == mon.seen == list(range(n))
    assert rec.threads == mon.threads == {"recognition"}
    assert not rec.had_images  # the backlog holds no images
    # the monitor sees the inline stage's events and the recogniser's, once each
    assert mon.seen_types.count("object_seen") == n // 4
    assert mon.seen_types.count("action") == n // 5
    evs = _events(events)
    types = [e["type"] for e in evs]
    assert types.count("object_seen") == n // 4
    waves = [e for e in evs if e.get("label") == "wave"]
    assert [e["seq_start"] for e in waves] == list(range(0, n, 5))  # all, in frame order
    # finish() of all three stages after every frame's events, then the final heartbeat
    assert types[-4:] == ["action", "action", "action", "heartbeat"]
    s = json.loads(stats.read_text())
    assert {k: v["n"] for k, v in s["stages"].items()} == {
        "contact": n, "recognition": n, "monitor": n}
    assert s["stages"]["recognition"]["mean_ms"] >= 2.0  # its sleep is in its own timing
    assert s["event_latency_s"]["n"] == n // 5  # finish() actions carry no end time
    assert 0 <= s["recognition_backlog_max"] <= 64


def test_a_deferred_stage_error_is_counted_and_a_bug_stops_the_loop_keeping_events(
        tmp_path: Path) -> None:
    events = tmp_path / "ev.jsonl"
    rt = Runtime(ListSource(make_frames(20, skeletons=1)),
                 [Deferred("recognition", emit_every=1, fail_on=3)],
                 [JsonlSink(str(events))], lossless=True)
    assert rt.run() == 0
    last = _events(events)[-1]["data"]
    assert last["stage_errors"] == {"recognition": 1}
    assert "recognition: frame 3 has no usable joints" in last["notes"]

    events2 = tmp_path / "ev2.jsonl"
    rt = Runtime(ListSource(make_frames(200, skeletons=1)),
                 [Deferred("recognition", emit_every=1, crash_on=10)],
                 [JsonlSink(str(events2))], lossless=True)
    assert rt.run() == 1  # systemd restarts the service
    evs2 = _events(events2)
    waves = [e for e in evs2 if e.get("label") == "wave"]
    assert [e["seq_start"] for e in waves] == list(range(10))  # made before the bug: kept
    last = evs2[-1]["data"]
    assert last["thread_errors"] == {"recognition": 1}
    assert "recognition failed: ZeroDivisionError: a bug in a deferred stage" in last["notes"]
    assert last["sensor"] == "failed: recognition"


def test_a_slow_recogniser_no_longer_makes_a_paced_camera_drop_frames() -> None:
    """30 fps camera, recognition taking 20 ms with spikes of 150 ms every 15th frame and
    tracking 15 ms: inline (one thread) the spikes overflow a 2-frame queue; deferred, the
    camera's frames are all processed and recognition catches up from its backlog."""

    class Spiky(Deferred):
        def process(self, ctx: FrameContext) -> Added:
            time.sleep(0.15 if ctx.frame.seq % 15 == 0 else 0.0)
            return super().process(ctx)

    results = {}
    for deferred in (False, True):
        rec = Spiky("recognition", delay_s=0.005)
        rec.deferred = deferred  # type: ignore[misc]
        src = PacedSource(make_frames(90, skeletons=1, color=False, depth=False), 1 / 30)
        rt = Runtime(src, [Recorder("tracking", delay_s=0.015), rec], [], queue_size=2)
        assert rt.run() == 0
        results[deferred] = (rt.stats.summary()["dropped"], rec.seen)
    assert results[False][0] > 0
    assert results[True][0] == 0 and results[True][1] == list(range(90))


def test_close_gives_up_on_a_hung_stage_and_says_so() -> None:
    class Hung(Deferred):
        def process(self, ctx: FrameContext) -> Added:
            time.sleep(5.0)
            return Added()

    d = DeferredStages([Hung("recognition")])
    d.start()
    ctx = FrameContext(frame=make_frames(1)[0], capture_ns=0)
    d.submit(ctx)
    t = time.monotonic()
    assert d.close(0.3) is False
    assert time.monotonic() - t < 1.0
    assert d.results() == []


def test_results_keep_frame_order_and_events_are_not_repeated() -> None:
    rec = Deferred("recognition", emit_every=1)
    d = DeferredStages([rec])
    d.start()
    frames = make_frames(30, skeletons=1)
    for f in frames:
        ctx = FrameContext(frame=f, capture_ns=1,  # an inline stage's event
                           events=(Event.new("contact_start", object="cup"),))
        d.submit(ctx)
    assert d.close(5.0)
    done = d.results()
    assert [x.seq for x in done] == list(range(30))
    # each frame's events together: the inline stage's, then the deferred stage's, once each
    assert all([e.type for e in x.events] == ["contact_start", "action"] for x in done)


def test_a_hung_recogniser_stops_the_watchdog_pings(tmp_path: Path) -> None:
    """The claim systemd's restart rests on: once the hung thread's backlog is full, the
    processing thread waits and pings no more (WATCHDOG=1 every 0.1 s until then)."""
    import os
    import socket

    from edge_app.notify import Notifier

    release = threading.Event()

    class Hung(Deferred):
        def process(self, ctx: FrameContext) -> Added:
            release.wait(30.0)
            return Added()

    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.05)
    notifier = Notifier({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "200000",
                         "WATCHDOG_PID": str(os.getpid())})
    src = PacedSource(make_frames(600, skeletons=1, color=False, depth=False), 1 / 200)
    rt = Runtime(src, [Hung("recognition")], [], notifier=notifier, drain_timeout_s=0.2)
    th = threading.Thread(target=rt.run)
    th.start()
    pings: list[float] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.5:
        try:
            if sock.recv(1024) == b"WATCHDOG=1":
                pings.append(time.monotonic() - t0)
        except TimeoutError:
            pass
    rt.stop()
    release.set()
    th.join(10.0)
    sock.close()
    assert not th.is_alive()
    assert pings and pings[0] < 0.5  # pinging while the backlog fills (64 frames, 0.3 s)
    assert pings[-1] < 1.5  # then silence: systemd would restart the service
