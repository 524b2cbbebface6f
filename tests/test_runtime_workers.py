"""A bug (an exception that is no EdgeAppError) in a worker thread or a stage of the loop is
never a stage silently dead: the detection worker is restarted and its crash counted and named
in health and stats; when it keeps failing, or a stage of the processing thread has a bug, the
run ends with exit status 1 and the health notes say which and why."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from helpers import ListSource, make_frames

from edge_app.detection.detector import Detection2D
from edge_app.events.jsonl import JsonlSink
from edge_app.events.schema import Event
from edge_app.runtime import Runtime
from edge_app.runtime.detection import DetectionStage
from edge_app.runtime.stages import Added, FrameContext


class Bomb:
    """A detector with a bug: it raises ZeroDivisionError on the calls in ``fail_on``."""

    def __init__(self, fail_on: set[int] | None = None, always: bool = False) -> None:
        self.fail_on = fail_on or set()
        self.always = always
        self.calls = 0

    def detect(self, img: np.ndarray) -> list[Detection2D]:
        self.calls += 1
        if self.always or self.calls in self.fail_on:
            raise ZeroDivisionError("a bug in the detector")
        return [Detection2D("cup", 0.9, (1.0, 1.0, 5.0, 5.0))]


def _run(tmp_path: Path, stage: Any, n: int = 120) -> tuple[int, list[dict[str, Any]],
                                                           dict[str, Any]]:
    events, stats = tmp_path / "ev.jsonl", tmp_path / "stats.json"
    rt = Runtime(ListSource(make_frames(n, skeletons=1)), [stage], [JsonlSink(str(events))],
                 lossless=True, stats_path=str(stats))
    status = rt.run()
    evs = [json.loads(x) for x in events.read_text().splitlines()]
    return status, evs, json.loads(stats.read_text())


def test_a_detection_worker_bug_is_counted_named_and_the_worker_restarted(
        tmp_path: Path) -> None:
    bomb = Bomb(fail_on={2})
    stage = DetectionStage(bomb, "bomb", rate_hz=1000.0, lockstep=False)
    status, evs, stats = _run(tmp_path, stage)
    assert status == 0
    info = evs[-1]["data"]["stages"]["detection"]  # the final heartbeat
    assert info["crashes"] == 1 and info["restarts"] == 1
    assert info["crash"] == "ZeroDivisionError: a bug in the detector"
    assert stats["stage_info"]["detection"]["restarts"] == 1
    assert bomb.calls > 2  # the restarted worker went on detecting
    assert info["runs"] == bomb.calls - 1  # every call but the one that crashed
    assert [e["object"] for e in evs if e["type"] == "object_seen"] == ["cup"]


def test_a_detection_worker_that_keeps_failing_ends_the_run_with_exit_1(
        tmp_path: Path) -> None:
    stage = DetectionStage(Bomb(always=True), "bomb", rate_hz=1000.0, lockstep=False)
    status, evs, stats = _run(tmp_path, stage, n=400)
    assert status == 1
    last = evs[-1]["data"]
    assert last["sensor"] == "failed: detection"
    assert last["thread_errors"] == stats["thread_errors"] == {"detection": 1}
    assert stats["stage_info"]["detection"]["restarts"] == 3
    assert any(n.startswith("detection failed: WorkerFailed: detection worker failed 4 times, "
                            "last with ZeroDivisionError: a bug in the detector")
               for n in last["notes"])
    assert stats["frames"] < 400  # the run ended there


def test_a_bug_in_a_stage_of_the_processing_thread_ends_the_run_with_exit_1(
        tmp_path: Path) -> None:
    class Buggy:
        name = "buggy"

        def process(self, ctx: FrameContext) -> Added:
            if ctx.frame.seq == 5:
                raise KeyError("left_wrist")
            return Added((ctx.event("object_seen", object="cup"),))

        def finish(self, ctx: FrameContext | None) -> list[Event]:
            return []

        def info(self) -> dict[str, Any]:
            return {}

    status, evs, stats = _run(tmp_path, Buggy(), n=50)
    assert status == 1
    assert stats["frames"] == 6 and stats["thread_errors"] == {"buggy": 1}
    assert "buggy failed: KeyError: 'left_wrist'" in evs[-1]["data"]["notes"]
    assert sum(e["type"] == "object_seen" for e in evs) == 5  # those before the bug: kept
