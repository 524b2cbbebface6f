"""The ``openni2:`` backend: PrimeSense/Orbbec-class depth cameras through OpenNI2.

URI forms: ``openni2:`` (first device), ``openni2:SERIAL``, ``openni2:URI`` (an OpenNI2 device
URI such as ``1d27/0601@1/5``), ``openni2:FILE.oni`` (a recording), ``openni2:dummy`` (Debian's
DummyDevice driver, for tests).

What comes out: depth uint16 mm (1 mm mode requested; 100 µm devices are converted), color uint8
BGR (from RGB888), device timestamps (OpenNI2 counts µs) as int ns, the depth stream's frame
index as ``seq`` (gaps counted in ``dropped``), intrinsics from the field of view. Depth is
registered to color and depth/color sync switched on where the device supports it.
The OpenNI2 library is imported only when a source is opened.
"""

from __future__ import annotations

import ctypes
import logging
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from drivers import openni2_lib
from drivers.errors import (
    CaptureFormatError,
    DeviceDisconnected,
    DeviceNotFound,
    InvalidOption,
    ReadTimeout,
    SourceNotFound,
)
from drivers.source import BaseSource
from drivers.types import Frame, Intrinsics

log = logging.getLogger(__name__)

# Nominal PrimeSense Carmine/Xtion depth field of view, used when a device reports none
# (Debian's DummyDevice does not implement the FOV properties).
NOMINAL_FOV_DEG = (58.0, 45.0)
STOP_WAIT_S = 0.5  # longest wait at close for the driver's stream threads to end
_SERIAL_PROPERTY = 3  # ONI_DEVICE_PROPERTY_SERIAL_NUMBER
_NO_DEVICE_HINT = ("checked OpenNI2's device list: USB vendors 1d27 PrimeSense, 2bc5 Orbbec; "
                   "run 'edge-app devices' to see what is on USB; is the udev rule "
                   "systemd/99-edge-app-cameras.rules installed?")


class OpenNI2Source(BaseSource):
    """Frames from one OpenNI2 device or .oni file.

    target: "" (first device), "dummy", a serial, an OpenNI2 device URI or a .oni path.
    timeout_s: longest wait for a frame before ReadTimeout. color: open the color stream if the
    device has one. register: ask for depth-to-color registration. nite: add NiTE2 skeletons
    (BackendUnavailable naming libNiTE2.so when it is not installed).
    """

    def __init__(self, uri: str, target: str, *, color: bool = True, register: bool = True,
                 timeout_s: float = 2.0, nite: bool = False) -> None:
        super().__init__(uri)
        self.nite = nite
        self._tracker: Any = None
        self.target = target
        self.color = color
        self.register = register
        self.timeout_s = timeout_s
        self.device_id = ""
        self.dropped = 0
        self.registered = False
        self.intrinsics: Intrinsics | None = None
        self.is_file = False
        self._oni: Any = None
        self._device: Any = None
        self._depth: Any = None
        self._color: Any = None
        self._listener: Any = None
        self._unplugged = threading.Event()
        self._frames_in_file = 0
        self._color_fps = 30
        self._stream_threads: set[int] = set()

    # -- open -----------------------------------------------------------------------------
    def _open(self) -> None:
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, int | float) \
                or not 0 < self.timeout_s < 3600:
            raise InvalidOption(f"timeout_s={self.timeout_s!r}; use seconds in (0, 3600)")
        self._oni = oni = openni2_lib.load()
        self._device = self._open_device(oni)
        dev = self._device
        if self.nite:
            from drivers.nite import NiteTracker  # optional, proprietary library

            self._tracker = NiteTracker(dev)
        self.is_file = bool(dev.is_file())
        self.kind = "replay" if self.is_file else "live"
        info = dev.get_device_info()
        self.device_id = self._serial(dev) or _text(info.uri)
        if not dev.has_sensor(oni.SENSOR_DEPTH):
            raise DeviceNotFound(f"OpenNI2 device {self.device_id!r} ({self.uri!r}) has no "
                                 "depth sensor")
        self._depth = dev.create_depth_stream()
        if not self.is_file:
            self._pick_depth_mode(oni)
        if self.color and dev.has_sensor(oni.SENSOR_COLOR):
            self._color = dev.create_color_stream()
            if not self.is_file:
                self._pick_color_mode(oni)
        if self._color is not None and self.register and not self.is_file:
            mode = oni.IMAGE_REGISTRATION_DEPTH_TO_COLOR
            if dev.is_image_registration_mode_supported(mode):
                dev.set_image_registration_mode(mode)
                self.registered = True
            else:
                log.info("%s: device does not support depth-to-color registration", self.uri)
        if self._color is not None:
            try:
                dev.set_depth_color_sync_enabled(True)
            except oni.OpenNIError as exc:
                log.info("%s: depth/color sync not available (%s)", self.uri, exc)
        if self.is_file and dev.playback is not None:
            dev.playback.set_repeat_enabled(False)
            self._frames_in_file = int(self._depth.get_number_of_frames())
        before = _thread_ids()
        self._depth.start()
        if self._color is not None:
            self._color.start()
            self._color_fps = int(self._color.get_video_mode().fps)
        self._stream_threads = _thread_ids() - before  # the driver's, if it starts any
        self.intrinsics = self._intrinsics()
        if not self.is_file:
            self._listen_for_unplug(oni, info.uri)

    def _open_device(self, oni: Any) -> Any:
        target = self.target
        if target.lower() == "dummy":
            return self._device_or_error(oni, b"Dummy", "Debian's DummyDevice driver")
        if target.lower().endswith(".oni"):
            path = Path(target)
            if not path.is_file():
                raise SourceNotFound(f"{path}: no such .oni recording (from {self.uri!r})")
            try:
                return oni.Device.open_file(str(path).encode())
            except oni.OpenNIError as exc:
                raise CaptureFormatError(f"{path} is not an OpenNI2 recording ({_why(exc)}); "
                                         "record one with OpenNI2's Recorder or NiViewer"
                                         ) from None
        uris: list[bytes] = list(oni.Device.enumerate_uris())
        if not uris:
            raise DeviceNotFound(f"no OpenNI2 device found for {self.uri!r} ({_NO_DEVICE_HINT})")
        if not target:
            return self._device_or_error(oni, uris[0], "the first OpenNI2 device")
        if target.encode() in uris:
            return self._device_or_error(oni, target.encode(), "OpenNI2 device URI")
        seen = []
        for u in uris:  # a serial: only readable from an open device
            dev = self._device_or_error(oni, u, "OpenNI2 device")
            serial = self._serial(dev)
            if serial == target:
                return dev
            seen.append(serial or _text(u))
            dev.close()
        raise DeviceNotFound(f"no OpenNI2 device with serial {target!r}; connected: "
                             f"{', '.join(seen)} (use 'openni2:' for the first one)")

    def _device_or_error(self, oni: Any, uri: bytes, what: str) -> Any:
        try:
            return oni.Device(uri)
        except oni.OpenNIError as exc:
            drivers = openni2_lib.drivers_dir()
            raise DeviceNotFound(f"{what} {_text(uri)!r} could not be opened ({_why(exc)}); "
                                 f"drivers are looked for in {drivers}; a USB camera may need "
                                 "the udev rule systemd/99-edge-app-cameras.rules") from None

    def _serial(self, dev: Any) -> str:
        try:
            raw = dev.get_property(_SERIAL_PROPERTY, ctypes.c_char * 64)
        except self._oni.OpenNIError:
            return ""  # DummyDevice and .oni files have none
        return str(raw.value.decode(errors="replace"))

    def _pick_depth_mode(self, oni: Any) -> None:
        """Prefer 1 mm depth at 640x480 (else the largest), 30 fps."""
        modes = list(self._depth.get_sensor_info().videoModes)
        wanted = [m for m in modes if m.pixelFormat in (oni.PIXEL_FORMAT_DEPTH_1_MM,
                                                        oni.PIXEL_FORMAT_DEPTH_100_UM)]
        if wanted:
            self._set_mode(oni, self._depth, _best(wanted, oni.PIXEL_FORMAT_DEPTH_1_MM))

    def _pick_color_mode(self, oni: Any) -> None:
        modes = [m for m in self._color.get_sensor_info().videoModes
                 if m.pixelFormat == oni.PIXEL_FORMAT_RGB888]
        if modes:
            self._set_mode(oni, self._color, _best(modes, oni.PIXEL_FORMAT_RGB888))

    def _set_mode(self, oni: Any, stream: Any, mode: Any) -> None:
        cur = stream.get_video_mode()
        key = (mode.pixelFormat, mode.resolutionX, mode.resolutionY, mode.fps)
        if (cur.pixelFormat, cur.resolutionX, cur.resolutionY, cur.fps) == key:
            return
        try:
            stream.set_video_mode(mode)
        except oni.OpenNIError as exc:  # e.g. DummyDevice: fixed mode
            log.info("%s: keeping video mode %s (cannot set %s: %s)", self.uri, cur, mode,
                     _why(exc))

    def _intrinsics(self) -> Intrinsics:
        """Of the color image when depth is registered to it, else of the depth image."""
        stream = self._color if self.registered else self._depth
        mode = stream.get_video_mode()
        try:
            hfov, vfov = float(stream.get_horizontal_fov()), float(stream.get_vertical_fov())
        except self._oni.OpenNIError:
            hfov, vfov = (float(np.radians(a)) for a in NOMINAL_FOV_DEG)
            log.info("%s reports no field of view; using the nominal PrimeSense %s deg",
                     self.uri, NOMINAL_FOV_DEG)
        return Intrinsics.from_fov(int(mode.resolutionX), int(mode.resolutionY), hfov, vfov)

    def _listen_for_unplug(self, oni: Any, device_uri: bytes) -> None:
        unplugged = self._unplugged

        class _Listener(oni.DeviceListener):
            def on_disconnected(self, devinfo: Any) -> None:
                if devinfo.uri == device_uri:
                    unplugged.set()

        try:
            self._listener = _Listener()
        except oni.OpenNIError as exc:
            log.info("%s: no hot-unplug notification (%s)", self.uri, exc)

    # -- frames ---------------------------------------------------------------------------
    def _frames(self) -> Iterator[Frame]:
        oni = self._oni
        last_seq: int | None = None
        color_bgr_last: npt.NDArray[np.uint8] | None = None
        color_us = -1
        while self.state == "open":
            if self._unplugged.is_set():
                raise DeviceDisconnected(f"OpenNI2 device {self.device_id!r} was unplugged "
                                         f"({self.uri!r}); check the cable")
            ready = oni.wait_for_any_stream([self._depth], self.timeout_s)
            if self.state != "open":
                return
            if ready is None:
                if self.is_file and last_seq is not None and last_seq >= self._frames_in_file:
                    return
                if self._unplugged.is_set():
                    continue
                raise ReadTimeout(f"no depth frame from OpenNI2 device {self.device_id!r} in "
                                  f"{self.timeout_s} s ({self.uri!r})")
            with self._depth.read_frame() as depth:
                t_host_ns = time.monotonic_ns()
                seq, depth_us = int(depth.frameIndex), int(depth.timestamp)
                depth_mm = _depth_mm(oni, depth)
            if last_seq is not None and seq > last_seq + 1:
                self.dropped += seq - last_seq - 1
            last_seq = seq
            t_ns = depth_us * 1000  # OpenNI2 timestamps are µs
            color_bgr = None
            if self._color is not None:
                color_bgr, color_us = self._matching_color(oni, depth_us, color_bgr_last,
                                                           color_us)
                color_bgr_last = color_bgr
            skeletons = self._tracker.read() if self._tracker is not None else ()
            yield Frame(seq=seq, t_ns=t_ns, t_host_ns=t_host_ns, depth_mm=depth_mm,
                        color_bgr=color_bgr, depth_registered=self.registered,
                        skeletons=skeletons,
                        intrinsics=self.intrinsics, device_id=self.device_id,
                        source_kind=self.kind)
            if self.is_file and seq >= self._frames_in_file > 0:
                return

    def _matching_color(self, oni: Any, depth_us: int, last: npt.NDArray[np.uint8] | None,
                        last_us: int) -> tuple[npt.NDArray[np.uint8] | None, int]:
        """The newest color image and its time (µs), waiting (up to timeout_s) for one not
        older than half a frame period before the depth frame."""
        half_us = 500_000 // max(int(self._color_fps), 1)
        img, t_us = last, last_us
        deadline = time.monotonic() + self.timeout_s
        while True:
            fresh = img is not None and t_us >= depth_us - half_us
            wait = 0.0 if fresh else max(deadline - time.monotonic(), 0.0)
            if oni.wait_for_any_stream([self._color], wait) is None:
                return img, t_us
            with self._color.read_frame() as frame:
                img, t_us = _bgr(frame), int(frame.timestamp)

    def _close(self) -> None:
        for name in ("_tracker", "_listener"):
            self._close_one(name)
        # Stop both streams, wait for the threads their start() made to end, then destroy:
        # Debian's DummyDevice driver only flags its frame thread in stop() (it ends 20-30 ms
        # later, longer under load), and destroying the stream before then is a use-after-free
        # in that thread (a segfault once in ~100-300 closes under load). Bounded: a driver
        # whose threads outlive stop() costs STOP_WAIT_S per close.
        stopped = False
        for stream in (self._color, self._depth):
            if stream is not None:
                try:
                    stream.stop()
                    stopped = True
                except Exception as exc:  # closing must go on; logged
                    log.warning("%s: stopping a stream failed: %s", self.uri, exc)
        deadline = time.monotonic() + STOP_WAIT_S
        while stopped and self._stream_threads & _thread_ids() and time.monotonic() < deadline:
            time.sleep(0.005)
        for name in ("_color", "_depth"):
            self._close_one(name)
        if self._device is not None:
            try:
                self._device.close()
            except Exception as exc:  # closing must go on; logged
                log.warning("%s: closing the device failed: %s", self.uri, exc)
            self._device = None

    def _close_one(self, name: str) -> None:
        obj = getattr(self, name)
        if obj is None:
            return
        try:
            obj.close()
        except Exception as exc:  # closing must go on; logged
            log.warning("%s: closing the %s failed: %s", self.uri, name[1:], exc)
        setattr(self, name, None)


def _thread_ids() -> set[int]:
    """This process's OS thread ids (Linux /proc; empty elsewhere: no wait)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def _best(modes: list[Any], preferred_format: Any) -> Any:
    def score(m: Any) -> tuple[int, int, int, int]:
        return (m.pixelFormat == preferred_format, (m.resolutionX, m.resolutionY) == (640, 480),
                m.fps == 30, m.resolutionX * m.resolutionY)

    return max(modes, key=score)


def _depth_mm(oni: Any, frame: Any) -> npt.NDArray[np.uint16]:
    h, w = int(frame.height), int(frame.width)
    stride = int(frame.stride) // 2 if int(frame.stride) else w
    buf = np.ctypeslib.as_array(frame.get_buffer_as_uint16())
    img = buf[: h * stride].reshape(h, stride)[:, :w].copy()
    if frame.videoMode.pixelFormat == oni.PIXEL_FORMAT_DEPTH_100_UM:
        img = ((img.astype(np.uint32) + 5) // 10).astype(np.uint16)
    return img


def _bgr(frame: Any) -> npt.NDArray[np.uint8]:
    h, w = int(frame.height), int(frame.width)
    stride = int(frame.stride) if int(frame.stride) else 3 * w
    buf = np.ctypeslib.as_array(frame.get_buffer_as_uint8())
    rgb = buf[: h * stride].reshape(h, stride)[:, : 3 * w].reshape(h, w, 3)
    import cv2  # 40x faster than a numpy channel flip (0.5 ms at 320x240)

    return cast(npt.NDArray[np.uint8], cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _text(b: bytes | str) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else str(b)


def _why(exc: Exception) -> str:
    args: tuple[Any, ...] = tuple(getattr(exc, "args", ()))
    if len(args) >= 2 and isinstance(args[1], bytes):
        return args[1].decode(errors="replace").strip().splitlines()[0]
    return str(exc)


def open_openni2(uri: str, rest: str, color: bool = True, register: bool = True,
                 timeout_s: float = 2.0, nite: bool = False) -> OpenNI2Source:
    """Factory for ``openni2:[SERIAL|URI|FILE.oni|dummy]``; returns an unopened source."""
    return OpenNI2Source(uri, rest, color=color, register=register, timeout_s=timeout_s,
                         nite=nite)
