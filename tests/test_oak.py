"""The ``oak:`` backend's host side against the real depthai (3.12), with no device attached:
a host-only pipeline (``createImplicitDevice=False``) with a ReplayVideo node feeds real
ImgFrames through the backend's conversion; the "no device" path raises DeviceNotFound."""

from __future__ import annotations

import datetime
import itertools
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers import create_source
from drivers.errors import CaptureFormatError, DeviceNotFound, InvalidOption, ReadTimeout
from drivers.oak_frames import OakFrames, intrinsics_from_calibration, timedelta_ns

dai = pytest.importorskip("depthai", reason="depthai is not installed: pip install "
                                            "edge-app[oak] (depthai==3.12.0)")


def img(kind: str, seq: int, t: datetime.timedelta, shape: tuple[int, int] = (3, 4),
        t_device: datetime.timedelta | None = None) -> Any:
    """A real depthai ImgFrame: "depth" RAW16 mm or "color" BGR888i."""
    f = dai.ImgFrame()
    h, w = shape
    if kind == "depth":
        data = (np.arange(h * w, dtype=np.uint16) * 250).reshape(h, w)
        f.setType(dai.ImgFrame.Type.RAW16)
        f.setWidth(w)
        f.setHeight(h)
        f.setData(data.view(np.uint8).ravel())
    else:
        bgr = np.zeros((h, w, 3), np.uint8)
        bgr[..., 0] = 200  # blue
        f.setCvFrame(bgr, dai.ImgFrame.Type.BGR888i)
    f.setSequenceNum(seq)
    f.setTimestamp(t)
    f.setTimestampDevice(t_device if t_device is not None else t)
    return f


def test_timedelta_ns_is_exact() -> None:
    td = datetime.timedelta(days=1, seconds=2, microseconds=345_678)
    assert timedelta_ns(td) == 86_402_345_678_000
    assert isinstance(timedelta_ns(td), int)


def test_message_group_becomes_a_frame_with_depth_mm_and_bgr() -> None:
    conv = OakFrames("18443010C1E4F31200", depth_aligned=True)
    group = dai.MessageGroup()
    t = datetime.timedelta(seconds=5, microseconds=123_456)
    group["color"] = img("color", 41, t)
    group["depth"] = img("depth", 42, t, t_device=datetime.timedelta(seconds=1))
    f = conv.convert(group)
    assert f.seq == 42 and f.t_ns == 5_123_456_000
    assert f.meta["t_device_ns"] == str(1_000_000_000)
    assert f.depth_mm is not None and f.depth_mm.dtype == np.uint16
    assert f.depth_mm.shape == (3, 4) and int(f.depth_mm[2, 3]) == 11 * 250
    assert f.color_bgr is not None and f.color_bgr.shape == (3, 4, 3)
    assert f.color_bgr.dtype == np.uint8 and tuple(f.color_bgr[0, 0]) == (200, 0, 0)
    assert f.depth_registered and f.device_id == "18443010C1E4F31200"
    assert f.source_kind == "live" and abs(f.t_host_ns - time.monotonic_ns()) < 5e9


def test_sequence_gaps_are_drops() -> None:
    conv = OakFrames()
    t = datetime.timedelta(seconds=1)
    for seq in (10, 11, 14, 15, 20):
        conv.convert(img("depth", seq, t))
    assert conv.dropped == 2 + 4 and conv.frames == 5


def test_wrong_depth_type_is_named() -> None:
    f = dai.ImgFrame()
    f.setCvFrame(np.zeros((2, 2), np.uint8), dai.ImgFrame.Type.GRAY8)
    group = dai.MessageGroup()
    group["depth"] = f
    with pytest.raises(CaptureFormatError, match="GRAY8, expected RAW16"):
        OakFrames().convert(group)


def test_intrinsics_from_a_real_calibration_handler() -> None:
    calib = dai.CalibrationHandler()
    socket = dai.CameraBoardSocket.CAM_A
    calib.setCameraIntrinsics(socket, [[1000.0, 0, 640], [0, 1001.0, 400], [0, 0, 1]],
                              1280, 800)
    calib.setDistortionCoefficients(socket, [0.1, -0.2, 0.001, 0.002, 0.05] + [0.0] * 9)
    k = intrinsics_from_calibration(calib, socket, 640, 400)
    assert (k.width, k.height) == (640, 400)
    assert k.fx == pytest.approx(500.0) and k.fy == pytest.approx(500.5)
    assert k.cx == pytest.approx(320.0) and k.cy == pytest.approx(200.0)
    assert len(k.distortion) == 14 and k.distortion[0] == pytest.approx(0.1)
    assert k.distortion_model == "rational_polynomial"


def make_video(path: Path, n: int, size: tuple[int, int] = (64, 48)) -> Path:
    import cv2

    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (w, h))
    for i in range(n):
        writer.write(np.full((h, w, 3), (i * 20, 100, 50), np.uint8))
    writer.release()
    return path


def test_host_only_replay_pipeline_through_the_reader(tmp_path: Path) -> None:
    video = make_video(tmp_path / "clip.avi", 8)
    pipeline = dai.Pipeline(createImplicitDevice=False)
    replay = pipeline.create(dai.node.ReplayVideo)
    replay.setReplayVideoFile(video)
    replay.setOutFrameType(dai.ImgFrame.Type.BGR888i)
    replay.setLoop(False)
    queue = replay.out.createOutputQueue(maxSize=16, blocking=True)
    conv = OakFrames("host")
    pipeline.start()
    try:
        frames = list(conv.read(queue, timeout_s=5.0, is_running=pipeline.isRunning))
    finally:
        pipeline.stop()
    assert len(frames) == 8
    assert [f.seq for f in frames] == list(range(8)) and conv.dropped == 0
    assert all(f.depth_mm is None and f.color_bgr is not None for f in frames)
    assert frames[0].color_bgr is not None and frames[0].color_bgr.shape == (48, 64, 3)
    blue = [int(f.color_bgr[10, 10, 0]) for f in frames if f.color_bgr is not None]
    assert blue == sorted(blue) and blue[-1] - blue[0] > 100  # frames in order, BGR kept
    t = [f.t_ns for f in frames]
    assert all(b > a for a, b in itertools.pairwise(t))
    assert not frames[0].depth_registered


def test_reader_times_out_on_a_silent_queue() -> None:
    pipeline = dai.Pipeline(createImplicitDevice=False)
    replay = pipeline.create(dai.node.ReplayVideo)  # never started: its queue stays empty
    queue = replay.out.createOutputQueue()
    with pytest.raises(ReadTimeout, match=r"no frame from OAK .* in 0.2 s"):
        next(OakFrames("X").read(queue, timeout_s=0.2))


def test_no_device_is_a_clear_device_not_found() -> None:
    assert dai.Device.getAllAvailableDevices() == []
    src = create_source("oak:")
    with pytest.raises(DeviceNotFound, match=r"no OAK device found .*03e7.*udev") as exc:
        src.open()
    assert isinstance(exc.value, LookupError) and src.state == "closed"
    with pytest.raises(DeviceNotFound):
        create_source("oak:18443010C1E4F31200").open()


def test_bad_options_are_named() -> None:
    with pytest.raises(InvalidOption, match=r"size=\(640,\)"):
        create_source("oak:", size=(640,)).open()
    with pytest.raises(InvalidOption, match="fps=0"):
        create_source("oak:", fps=0).open()
