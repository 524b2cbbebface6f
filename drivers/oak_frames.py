"""Host side of the ``oak:`` backend: depthai messages → ``Frame``; testable without a device.

Takes duck-typed depthai objects (``ImgFrame``, ``MessageGroup``, ``CalibrationHandler``, an
output queue), so this module never imports depthai itself.

Conventions: ``t_ns`` is the capture time that depthai has already mapped onto the host's steady
clock (``getTimestamp()``; it survives a reconnect, unlike the device's raw boot clock, which is
kept in ``meta["t_device_ns"]``); ``seq`` is the depthai sequence number of the depth frame (of
the color frame when there is no depth); depth is StereoDepth's uint16 mm, 0 = invalid; color is
``getCvFrame()``'s BGR.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.errors import CaptureFormatError, DeviceDisconnected, ReadTimeout
from drivers.types import Frame, Intrinsics

COLOR = "color"
DEPTH = "depth"
_RAW16 = "RAW16"


def timedelta_ns(td: datetime.timedelta) -> int:
    """A depthai timestamp (timedelta, µs resolution) as exact integer nanoseconds."""
    return (td.days * 86_400 + td.seconds) * 1_000_000_000 + td.microseconds * 1_000


def _type_name(img: Any) -> str:
    return str(getattr(img.getType(), "name", img.getType()))


def depth_mm(img: Any) -> npt.NDArray[np.uint16]:
    """StereoDepth's RAW16 ImgFrame as uint16 (H, W) millimetres."""
    if _type_name(img) != _RAW16:
        raise CaptureFormatError(f"OAK depth frame has type {_type_name(img)}, expected RAW16 "
                                 "(StereoDepth's depth output in mm)")
    arr = np.asarray(img.getFrame())
    h, w = int(img.getHeight()), int(img.getWidth())
    if arr.dtype != np.uint16 or arr.shape != (h, w):
        arr = np.frombuffer(np.asarray(img.getData()).tobytes(), dtype="<u2")[: h * w]
        arr = arr.reshape(h, w)
    return np.ascontiguousarray(arr, dtype=np.uint16)


def color_bgr(img: Any) -> npt.NDArray[np.uint8]:
    """A color ImgFrame (BGR888i/p, NV12, ...) as uint8 (H, W, 3) BGR."""
    arr = np.asarray(img.getCvFrame())
    if arr.ndim == 2:  # GRAY8 / mono
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise CaptureFormatError(f"OAK color frame of type {_type_name(img)} converts to "
                                 f"{arr.dtype} {arr.shape}, expected uint8 (H, W, 3)")
    return np.ascontiguousarray(arr)


def intrinsics_from_calibration(calib: Any, socket: Any, width: int, height: int
                                ) -> Intrinsics:
    """Intrinsics of camera ``socket`` scaled to width×height from a CalibrationHandler."""
    k = calib.getCameraIntrinsics(socket, width, height)
    dist = tuple(float(d) for d in calib.getDistortionCoefficients(socket))
    model = str(getattr(calib.getDistortionModel(socket), "name", "Perspective"))
    # depthai's Perspective model is OpenCV's rational polynomial (14 coefficients)
    name = {"Perspective": "rational_polynomial", "Fisheye": "equidistant"}.get(model, model)
    return Intrinsics(fx=float(k[0][0]), fy=float(k[1][1]), cx=float(k[0][2]),
                      cy=float(k[1][2]), width=int(width), height=int(height),
                      distortion=dist, distortion_model=name if dist else "plumb_bob")


class OakFrames:
    """Turns depthai messages into Frames and counts sequence-number gaps as drops.

    device_id: the MXID; intrinsics: of the image depth is aligned to (color).
    """

    def __init__(self, device_id: str = "", intrinsics: Intrinsics | None = None,
                 depth_aligned: bool = True) -> None:
        self.device_id = device_id
        self.intrinsics = intrinsics
        self.depth_aligned = depth_aligned
        self.dropped = 0
        self.frames = 0
        self._last_seq: int | None = None

    def convert(self, message: Any) -> Frame:
        """One Frame from a MessageGroup (names "color", "depth") or a single ImgFrame (color
        unless its type is RAW16)."""
        t_host_ns = time.monotonic_ns()
        color = depth = None
        if hasattr(message, "getMessageNames"):
            names = set(message.getMessageNames())
            color = message[COLOR] if COLOR in names else None
            depth = message[DEPTH] if DEPTH in names else None
        elif _type_name(message) == _RAW16:
            depth = message
        else:
            color = message
        lead = depth if depth is not None else color
        if lead is None:
            raise CaptureFormatError("OAK message group holds neither 'color' nor 'depth'")
        seq = int(lead.getSequenceNum())
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.dropped += seq - self._last_seq - 1
        self._last_seq = seq
        self.frames += 1
        return Frame(
            seq=seq, t_ns=timedelta_ns(lead.getTimestamp()), t_host_ns=t_host_ns,
            depth_mm=depth_mm(depth) if depth is not None else None,
            color_bgr=color_bgr(color) if color is not None else None,
            depth_registered=depth is not None and color is not None and self.depth_aligned,
            intrinsics=self.intrinsics, device_id=self.device_id, source_kind="live",
            meta={"t_device_ns": str(timedelta_ns(lead.getTimestampDevice()))})

    def read(self, out_queue: Any, timeout_s: float, is_running: Any = None
             ) -> Iterator[Frame]:
        """Frames from a depthai output queue until ``is_running()`` turns false; ReadTimeout
        when nothing arrives within timeout_s."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                msg = out_queue.tryGet()
            except Exception as exc:  # depthai's MessageQueue.QueueException: queue closed
                if type(exc).__name__ != "QueueException":
                    raise
                if is_running is not None and not is_running():
                    return  # the pipeline ended (a replay ran out, or it was stopped)
                raise DeviceDisconnected(f"OAK {self.device_id or '(host pipeline)'}: its "
                                         f"output queue closed ({exc}); was it unplugged?"
                                         ) from None
            if msg is not None:
                deadline = time.monotonic() + timeout_s
                yield self.convert(msg)
                continue
            if is_running is not None and not is_running():
                msg = out_queue.tryGet()  # one that arrived while the pipeline stopped
                if msg is not None:
                    yield self.convert(msg)
                return
            if time.monotonic() > deadline:
                raise ReadTimeout(f"no frame from OAK {self.device_id or '(host pipeline)'} "
                                  f"in {timeout_s} s")
            time.sleep(0.002)
