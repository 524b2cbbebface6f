"""The runtime loop: latest-wins queue, stage order and timings, stats file, a dying source, the
capture thread never blocked by slow processing."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from helpers import ListSource, make_frames

from drivers.source import BaseSource
from drivers.types import Frame
from edge_app.events.jsonl import JsonlSink
from edge_app.events.schema import Event
from edge_app.runtime import LatestQueue, Runtime
from edge_app.runtime.stages import Added, FrameContext


def test_latest_queue_drops_oldest_and_never_blocks_the_producer() -> None:
    q: LatestQueue[int] = LatestQueue(3)
    t = time.perf_counter()
    for i in range(10):
        q.put(i)
    assert time.perf_counter() - t < 0.05
    assert q.dropped == 7 and [q.get(0), q.get(0), q.get(0)] == [7, 8, 9]
    assert q.get(0.01) is None
    q.close()
    assert q.get() is None  # closed and empty: no wait
    with pytest.raises(ValueError, match="maxsize"):
        LatestQueue(0)


def test_latest_queue_wake_ends_a_wait_without_an_item() -> None:
    q: LatestQueue[int] = LatestQueue(2)
    threading.Timer(0.05, q.wake).start()
    t = time.monotonic()
    assert q.get(timeout=5.0) is None
    assert time.monotonic() - t < 2.0  # woken, not timed out
    q.wake()  # a wake with nobody waiting makes the next get return at once, once
    assert q.get(timeout=5.0) is None
    q.put(1)
    q.wake()
    assert q.get(timeout=5.0) == 1  # an item waiting is returned, wake or not
    assert q.get(timeout=0.01) is None


def test_latest_queue_lossless_mode_waits_for_room() -> None:
    q: LatestQueue[int] = LatestQueue(2)
    done = threading.Event()

    def produce() -> None:
        for i in range(50):
            q.put(i, block=True)
        done.set()

    th = threading.Thread(target=produce)
    th.start()
    got: list[int] = []
    while len(got) < 50:
        item = q.get(1.0)
        assert item is not None
        got.append(item)
    th.join(2)
    assert got == list(range(50)) and q.dropped == 0 and done.is_set()


class Recorder:
    """A stage that records what it saw and can be slow."""

    def __init__(self, name: str, delay_s: float = 0.0, emit_every: int = 0) -> None:
        self.name = name
        self.delay_s = delay_s
        self.emit_every = emit_every
        self.seen: list[int] = []

    def process(self, ctx: FrameContext) -> Added:
        self.seen.append(ctx.frame.seq)
        if self.delay_s:
            time.sleep(self.delay_s)
        if self.emit_every and ctx.frame.seq % self.emit_every == 0:
            return Added((ctx.event("object_seen", object="cup", seq_start=ctx.frame.seq,
                                    seq_end=ctx.frame.seq),))
        return Added()

    def finish(self, ctx: FrameContext | None) -> list[Event]:
        return [Event.new("action", label="finished")]

    def info(self) -> dict[str, Any]:
        return {}


class PacedSource(BaseSource):
    """A 'camera' at a fixed rate: its thread sleeps between frames, like a device."""

    def __init__(self, frames: list[Frame], period_s: float, fail_after: int | None = None) -> None:
        super().__init__("paced:")
        self._list = frames
        self.period_s = period_s
        self.fail_after = fail_after

    def _open(self) -> None:
        pass

    def _frames(self) -> Iterator[Frame]:
        for i, f in enumerate(self._list):
            if self.fail_after is not None and i == self.fail_after:
                raise OSError(5, "USB device disconnected")
            time.sleep(self.period_s)
            yield f


def test_stages_run_in_order_and_stats_file_has_the_figures(tmp_path: Path) -> None:
    a, b = Recorder("first"), Recorder("second", emit_every=5)
    stats = tmp_path / "stats.json"
    events = tmp_path / "ev.jsonl"
    rt = Runtime(ListSource(make_frames(40, skeletons=1)), [a, b], [JsonlSink(str(events))],
                 lossless=True, stats_path=str(stats))
    assert rt.run() == 0
    assert a.seen == b.seen == list(range(40))
    s = json.loads(stats.read_text())
    for key in ("frames", "dropped", "fps", "stages", "event_latency_s"):
        assert key in s
    assert s["frames"] == 40 and s["dropped"] == 0
    assert set(s["stages"]) == {"first", "second"}
    assert {"mean_ms", "p95_ms"} <= set(s["stages"]["first"])
    assert set(s["event_latency_s"]) >= {"p50", "p95"}
    lines = [json.loads(x) for x in events.read_text().splitlines()]
    types = [x["type"] for x in lines]
    assert types.count("object_seen") == 8
    # finish() results come before the final heartbeat, which says the sensor stopped
    assert types[-3:] == ["action", "action", "heartbeat"]
    assert lines[-1]["data"]["sensor"] == "stopped"


def test_slow_processing_drops_frames_but_never_blocks_capture() -> None:
    """A 30 fps source and a stage taking 3x a frame period: capture keeps its pace (all frames
    captured in about n/30 s), the loop sees the newest frames, drops are counted."""
    n = 60
    stage = Recorder("slow", delay_s=0.1)
    src = PacedSource(make_frames(n, skeletons=0, color=False, depth=False), 1 / 30)
    rt = Runtime(src, [stage], [], queue_size=2)
    t = time.monotonic()
    assert rt.run() == 0
    assert rt.capture is not None and rt.capture.frames == n
    s = rt.stats.summary()
    assert s["captured"] == n and s["dropped"] > 0
    assert s["frames"] + s["dropped"] == n
    assert stage.seen == sorted(stage.seen) and stage.seen[-1] == n - 1
    assert time.monotonic() - t < n / 30 * 3  # not n * 0.1 s


def test_run_gives_signal_handlers_back_unless_final() -> None:
    """In-process callers keep SIGTERM/SIGINT after a run (a test runner's timeout can still
    stop them); the command line's final run leaves them ignored while the process exits."""
    import signal

    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    assert Runtime(ListSource(make_frames(3, skeletons=0)), [Recorder("r")], []).run() == 0
    assert {s: signal.getsignal(s) for s in before} == before
    try:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        rt = Runtime(ListSource(make_frames(3, skeletons=0)), [Recorder("r")], [])
        assert rt.run(final=True) == 0
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_a_source_that_dies_is_reported_as_health_and_events_are_kept(tmp_path: Path) -> None:
    events = tmp_path / "ev.jsonl"
    src = PacedSource(make_frames(30, skeletons=0), 0.001, fail_after=20)
    rt = Runtime(src, [Recorder("r", emit_every=2)], [JsonlSink(str(events))])
    assert rt.run() == 1  # after flushing: non-zero so systemd's Restart=on-failure applies
    lines = [json.loads(x) for x in events.read_text().splitlines()]
    assert sum(x["type"] == "object_seen" for x in lines) >= 5
    last = lines[-1]
    assert last["type"] == "heartbeat"
    assert "USB device disconnected" in last["data"]["sensor"]
    assert last["data"]["thread_errors"] == {"capture": 1}


def test_stop_from_another_thread_ends_the_loop_quickly() -> None:
    src = PacedSource(make_frames(1000, skeletons=0, color=False, depth=False), 0.01)
    rt = Runtime(src, [Recorder("r")], [])
    threading.Timer(0.3, rt.stop).start()
    t = time.monotonic()
    assert rt.run() == 0
    assert time.monotonic() - t < 2.0
    assert 0 < rt.stats.frames < 1000


def test_heartbeats_carry_health(tmp_path: Path) -> None:
    events = tmp_path / "ev.jsonl"
    src = PacedSource(make_frames(40, skeletons=0, color=False, depth=False), 0.01)
    rt = Runtime(src, [Recorder("r")], [JsonlSink(str(events))], heartbeat_s=0.1,
                 health_notes=["detection: not available (test)"])
    assert rt.run() == 0
    beats = [json.loads(x) for x in events.read_text().splitlines()]
    beats = [b for b in beats if b["type"] == "heartbeat"]
    assert len(beats) >= 3
    d = beats[0]["data"]
    assert d["sensor"] == "ok" and "fps" in d and "dropped" in d
    assert d["notes"] == ["detection: not available (test)"]
    assert d["sinks"][0]["sink"] == "jsonl"


class SilentSource(BaseSource):
    """A camera that opens and then delivers nothing (a stuck USB stream)."""

    def _open(self) -> None:
        pass

    def _frames(self) -> Iterator[Frame]:
        time.sleep(1.5)
        return
        yield


def test_a_silent_source_still_gets_heartbeats_saying_so(tmp_path: Path) -> None:
    events = tmp_path / "ev.jsonl"
    rt = Runtime(SilentSource("silent:"), [Recorder("r")], [JsonlSink(str(events))],
                 heartbeat_s=0.3, stall_s=0.5)
    assert rt.run() == 0
    evs = [json.loads(x) for x in events.read_text().splitlines()]
    beats = [e["data"]["sensor"] for e in evs if e["type"] == "heartbeat"]
    assert any(b.startswith("stalled: no frame for") for b in beats)
    assert beats[-1] == "stopped"


class Flaky(Recorder):
    """Fails on frame 3 with the app's own error type (a bad frame, not a bug)."""

    def process(self, ctx: FrameContext) -> Added:
        out = super().process(ctx)
        if ctx.frame.seq == 3:
            from edge_app.errors import SegmentError

            raise SegmentError("frame 3 has no usable joints")
        return out


class BrokenSink:
    name = "broken"

    def open(self) -> None:
        pass

    def emit(self, event: Event) -> None:
        from edge_app.events import EventError

        raise EventError("disk full")

    def health(self) -> dict[str, Any]:
        return {"sink": self.name}

    def close(self) -> None:
        pass


def test_a_failing_stage_or_sink_degrades_and_is_reported(tmp_path: Path) -> None:
    events = tmp_path / "ev.jsonl"
    rt = Runtime(ListSource(make_frames(10, skeletons=0)), [Flaky("flaky", emit_every=1)],
                 [BrokenSink(), JsonlSink(str(events))], lossless=True)
    assert rt.run() == 0
    evs = [json.loads(x) for x in events.read_text().splitlines()]
    # every frame's event but frame 3's: a stage that fails on a frame adds nothing to it
    assert [e["seq_start"] for e in evs if e["type"] == "object_seen"] == [0, 1, 2, *range(4, 10)]
    last = evs[-1]["data"]
    assert last["stage_errors"] == {"flaky": 1} and last["sink_errors"]["broken"] == len(evs) - 1
    assert "flaky: frame 3 has no usable joints" in last["notes"]
