"""The ``oak:`` backend: Luxonis OAK cameras through depthai v3 (pinned 3.12, ``[oak]`` extra).

URI forms: ``oak:`` (first available device), ``oak:MXID`` (device id), ``oak:NAME`` (USB port
name or IP address, as depthai's ``DeviceInfo(name)`` takes it).

Pipeline: color camera CAM_A (BGR, ``size`` at ``fps``) + StereoDepth from CAM_B/CAM_C aligned to
CAM_A and scaled to the same size, paired by a Sync node; intrinsics of CAM_A from the device's
own calibration. depthai reconnects a dropped device itself (``setMaxReconnectionAttempts``);
when that fails the stream raises and the supervisor takes over. Conversion to ``Frame`` lives in
``drivers.oak_frames`` (tested without a device). depthai is imported only when a source opens.
Nothing is ever downloaded (no model zoo).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from drivers.errors import BackendUnavailable, DeviceNotFound, InvalidOption
from drivers.oak_frames import COLOR, DEPTH, OakFrames, intrinsics_from_calibration
from drivers.source import BaseSource
from drivers.types import Frame

log = logging.getLogger(__name__)

OAK_USB_VENDOR = 0x03E7
_SYNC_THRESHOLD_NS = 10_000_000  # color/depth pairs further apart are not grouped


def import_depthai() -> Any:
    """The depthai module, or BackendUnavailable with the remedy."""
    try:
        import depthai
    except ImportError as exc:
        raise BackendUnavailable(f"depthai is not installed ({exc}); install it with "
                                 "'pip install edge-app[oak]' (depthai==3.12.0)") from None
    return depthai


def find_device(dai: Any, target: str) -> Any:
    """The DeviceInfo of the first available OAK, or of the one whose MXID or name is target;
    DeviceNotFound naming what was checked and what to do."""
    devices = list(dai.Device.getAllAvailableDevices())
    if not devices:
        raise DeviceNotFound(f"no OAK device found (checked USB vendor {OAK_USB_VENDOR:04x} and "
                             "the network via depthai); is the udev rule "
                             "systemd/99-edge-app-cameras.rules installed? "
                             "run 'edge-app devices' to see what is on USB")
    if not target:
        return devices[0]
    for info in devices:
        if target in (info.getDeviceId(), info.name):
            return info
    seen = ", ".join(f"{i.getDeviceId()} ({i.name})" for i in devices)
    raise DeviceNotFound(f"no OAK device with id or name {target!r}; available: {seen} "
                         "(use 'oak:' for the first one)")


class OakSource(BaseSource):
    """Color + aligned depth from one OAK device.

    size: (width, height) of color and depth; fps; depth: run StereoDepth (False: color only);
    timeout_s: longest wait for a frame; reconnect_attempts: depthai's own reconnect tries.
    """

    def __init__(self, uri: str, target: str, *, size: tuple[int, int] = (640, 400),
                 fps: float = 30.0, depth: bool = True, timeout_s: float = 3.0,
                 reconnect_attempts: int = 3) -> None:
        super().__init__(uri)
        self.target = target
        self.size = size
        self.fps = fps
        self.depth = depth
        self.timeout_s = timeout_s
        self.reconnect_attempts = reconnect_attempts
        self.device_id = ""
        self._device: Any = None
        self._pipeline: Any = None
        self._queue: Any = None
        self._convert: OakFrames | None = None

    @property
    def dropped(self) -> int:
        return self._convert.dropped if self._convert is not None else 0

    def _validate(self) -> None:
        ok = (isinstance(self.size, tuple | list) and len(self.size) == 2
              and all(isinstance(v, int) and 0 < v <= 4096 for v in self.size))
        if not ok:
            raise InvalidOption(f"size={self.size!r}; use (width, height) in pixels")
        if isinstance(self.fps, bool) or not isinstance(self.fps, int | float) \
                or not 0 < self.fps <= 120:
            raise InvalidOption(f"fps={self.fps!r}; use 0 < fps <= 120")
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, int | float) \
                or not self.timeout_s > 0:
            raise InvalidOption(f"timeout_s={self.timeout_s!r}; use seconds > 0")

    def _open(self) -> None:
        self._validate()
        dai = import_depthai()
        info = find_device(dai, self.target)
        try:
            self._device = dai.Device(info)
        except RuntimeError as exc:  # depthai raises RuntimeError for every XLink failure
            hint = (" (no permission: install systemd/99-edge-app-cameras.rules)"
                    if "PERMISSION" in str(exc).upper() else "")
            raise DeviceNotFound(f"OAK {info.getDeviceId()} was found but could not be "
                                 f"opened: {exc}{hint}; is another process using it?") from None
        self.device_id = str(self._device.getDeviceId())
        try:
            self._build(dai)
        except RuntimeError as exc:
            raise InvalidOption(f"OAK {self.device_id} could not run the color+depth "
                                     f"pipeline ({exc}); for a camera without stereo pass "
                                     "depth=False") from None

    def _build(self, dai: Any) -> None:
        self._device.setMaxReconnectionAttempts(int(self.reconnect_attempts), self._on_reconnect)
        self._pipeline = pipeline = dai.Pipeline(self._device)
        w, h = int(self.size[0]), int(self.size[1])
        cam = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
        color_out = cam.requestOutput((w, h), dai.ImgFrame.Type.BGR888i, fps=float(self.fps))
        if self.depth:
            left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
            right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
            stereo = pipeline.create(dai.node.StereoDepth).build(
                left.requestOutput((640, 400), fps=float(self.fps)),
                right.requestOutput((640, 400), fps=float(self.fps)),
                presetMode=dai.node.StereoDepth.PresetMode.DEFAULT)
            stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
            stereo.setOutputSize(w, h)
            sync = pipeline.create(dai.node.Sync)
            sync.setSyncThreshold(_timedelta(_SYNC_THRESHOLD_NS))
            color_out.link(sync.inputs[COLOR])
            stereo.depth.link(sync.inputs[DEPTH])
            self._queue = sync.out.createOutputQueue(maxSize=4, blocking=False)
        else:
            self._queue = color_out.createOutputQueue(maxSize=4, blocking=False)
        try:
            intrinsics = intrinsics_from_calibration(self._device.readCalibration(),
                                                     dai.CameraBoardSocket.CAM_A, w, h)
        except RuntimeError as exc:  # "old calibration which doesn't include Intrinsic data"
            log.warning("OAK %s has no usable factory intrinsics (%s); frames carry none: "
                        "calibrate it with edge-calibrate", self.device_id, exc)
            intrinsics = None
        self._convert = OakFrames(self.device_id, intrinsics, depth_aligned=self.depth)
        pipeline.start()

    def _on_reconnect(self, status: Any) -> None:
        log.warning("OAK %s: depthai reconnection status %s", self.device_id, status)

    def _frames(self) -> Iterator[Frame]:
        assert self._convert is not None
        return self._convert.read(self._queue, float(self.timeout_s),
                                  self._pipeline.isRunning)

    def _close(self) -> None:
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            except RuntimeError as exc:
                log.warning("OAK %s: stopping the pipeline failed: %s", self.device_id, exc)
            self._pipeline = None
        if self._device is not None:
            try:
                self._device.close()
            except RuntimeError as exc:
                log.warning("OAK %s: closing the device failed: %s", self.device_id, exc)
            self._device = None
        self._queue = None


def _timedelta(ns: int) -> Any:
    import datetime

    return datetime.timedelta(microseconds=ns / 1000)


def open_oak(uri: str, rest: str, size: tuple[int, int] = (640, 400), fps: float = 30.0,
             depth: bool = True, timeout_s: float = 3.0, reconnect_attempts: int = 3
             ) -> OakSource:
    """Factory for ``oak:[MXID|NAME]``; returns an unopened source."""
    return OakSource(uri, rest, size=size, fps=fps, depth=depth, timeout_s=timeout_s,
                     reconnect_attempts=reconnect_attempts)
