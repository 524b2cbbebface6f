"""The process's one thread budget (config section ``threads``, issue 16): validated together,
the older keys still read, and the configured numbers reach ONNX Runtime's sessions (and their
real worker threads), OpenBLAS through threadpoolctl and OpenCV while the loop runs."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from threadpoolctl import threadpool_info

import models
from edge_app.config import ConfigError, ThreadsConfig, from_dict, thread_budget
from edge_app.data import sample_capture
from edge_app.onnx_models import make_session
from edge_app.runtime.build import Overrides, build
from edge_app.runtime.stages import Added, FrameContext


def test_defaults_are_one_thread_per_pool() -> None:
    t = from_dict({}).threads
    assert (t.pose, t.detector, t.blas, t.opencv) == (1, 1, 1, 1)
    assert t.cores is None  # the CPUs the process may run on
    assert thread_budget(t).cores == len(os.sched_getaffinity(0))


def test_pools_beyond_the_loops_threads_need_cores() -> None:
    # two cores: the loop's four threads (capture, processing, detection, recognition) already
    # outnumber them, so no pool may add threads
    with pytest.raises(ConfigError, match=r"threads: pose 2 add 1 pool threads .* on 2 cores, "
                                          r"room for 0; lower them"):
        from_dict({"threads": {"cores": 2, "pose": 2}})
    with pytest.raises(ConfigError, match=r"threads.detector: 3 threads on 2 cores"):
        from_dict({"threads": {"cores": 2, "detector": 3}})
    # six cores: room for two pool threads beyond the loop's four
    t = from_dict({"threads": {"cores": 6, "pose": 2, "opencv": 2}}).threads
    assert (t.pose, t.opencv, t.cores) == (2, 2, 6)
    with pytest.raises(ConfigError, match="add 3 pool threads"):
        from_dict({"threads": {"cores": 6, "pose": 2, "opencv": 2, "blas": 2}})


def test_older_keys_still_set_the_budget() -> None:
    cfg = from_dict({"threads": {"cores": 8}, "tracking": {"threads": 2},
                     "detection": {"threads": 2}, "recognition": {"blas_threads": 1}})
    assert (cfg.threads.pose, cfg.threads.detector, cfg.threads.blas) == (2, 2, 1)
    # the same number under both names is fine; different numbers name both keys
    from_dict({"threads": {"cores": 8, "pose": 2}, "tracking": {"threads": 2}})
    with pytest.raises(ConfigError, match=r"tracking.threads: 2 and threads.pose: 1 disagree; "
                                          r"tracking.threads is the older name of threads.pose"):
        from_dict({"threads": {"cores": 8, "pose": 1}, "tracking": {"threads": 2}})
    # and the old keys fall under the budget's check like the new ones
    with pytest.raises(ConfigError, match="threads: pose 2"):
        from_dict({"threads": {"cores": 2}, "tracking": {"threads": 2}})


def test_the_example_config_documents_every_threads_key() -> None:
    text = (Path(__file__).resolve().parents[1] / "config" / "edge-app.example.yaml").read_text()
    section = text.split("\nthreads:", 1)[1].split("\n\n", 1)[0]
    for name in ThreadsConfig.__dataclass_fields__:
        assert f"\n  {name}:" in section, name


def _tasks() -> set[int]:
    return {int(t) for t in os.listdir("/proc/self/task")}


def test_ort_intra_op_threads_are_real_threads() -> None:
    """A session of n intra-op threads starts n - 1 worker threads (the caller is the n-th)."""
    path = models.path("movenet_lightning")
    first = make_session(path, 1)  # the process's first session also starts ORT's own thread
    before = _tasks()
    one = make_session(path, 1)
    assert len(_tasks() - before) == 0
    three = make_session(path, 3)
    assert len(_tasks() - before) == 2
    assert one.get_session_options().intra_op_num_threads == 1
    assert three.get_session_options().inter_op_num_threads == 1
    del first, one, three


class Probe:
    """An inline stage that records the BLAS and OpenCV thread numbers inside the loop."""

    name = "probe"

    def __init__(self) -> None:
        self.seen: list[tuple[set[int], int]] = []

    def process(self, ctx: FrameContext) -> Added:
        blas = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
        self.seen.append((blas, cv2.getNumThreads()))
        return Added()

    def finish(self, ctx: FrameContext | None) -> list[Any]:
        return []

    def info(self) -> dict[str, Any]:
        return {}


def test_configured_numbers_reach_onnx_runtime_openblas_and_opencv() -> None:
    cfg = from_dict({"threads": {"cores": 12, "pose": 3, "detector": 2, "blas": 2,
                                 "opencv": 3},
                     "tracking": {"enabled": "on"}, "detection": {"enabled": "on"},
                     "events": {"console": False}})
    b = build(cfg, Overrides(uri=f"replay:{sample_capture()}", max_frames=3, console=False))
    stages: dict[str, Any] = {s.name: s for s in b.runtime.stages}
    tracker: Any = stages["tracking"].tracker
    detector: Any = stages["detection"].worker.detector
    assert tracker.estimator._session.get_session_options().intra_op_num_threads == 3
    assert detector._session.get_session_options().intra_op_num_threads == 2
    crop: Any = stages["detection"].worker.crop_detector
    assert crop._session is detector._session and crop.input_size_ == 256
    probe = Probe()
    b.runtime.stages.insert(0, probe)
    opencv_before = cv2.getNumThreads()
    blas_before = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
    assert b.runtime.run() == 0
    assert probe.seen and all(s == ({2}, 3) for s in probe.seen), probe.seen
    # process-wide settings are restored after the run
    assert cv2.getNumThreads() == opencv_before
    assert {p["num_threads"] for p in threadpool_info()
            if p["user_api"] == "blas"} == blas_before
    assert np.isfinite(b.runtime.stage_cpu()["tracking"]["mean_ms"] or np.nan)


def test_an_older_key_is_a_health_note() -> None:
    cfg = from_dict({"tracking": {"enabled": "off"}, "detection": {"enabled": "off",
                                                                   "threads": 1},
                     "events": {"console": False}})
    b = build(cfg, Overrides(uri=f"replay:{sample_capture()}", max_frames=1, console=False))
    assert "config: detection.threads -> threads.detector (older key, still read)" in b.notes
