"""The ``openni2:`` backend: PrimeSense/Orbbec-class depth cameras through OpenNI2.

URI forms: ``openni2:`` (first device), ``openni2:SERIAL``, ``openni2:URI`` (an OpenNI2 device
URI such as ``1d27/0601@1/5``), ``openni2:FILE.oni`` (a recording), ``openni2:dummy`` (Debian's
DummyDevice driver, for tests); each may end in ``?depth_registered=auto|on|off``.

What comes out: depth uint16 mm (1 mm mode requested; 100 µm devices are converted), color uint8
BGR (from RGB888), device timestamps (OpenNI2 counts µs) as int ns, the depth stream's frame
index as ``seq`` (gaps counted in ``dropped``), intrinsics from the field of view. Depth is
registered to color and depth/color sync switched on where the device supports it.

Registration (``depth_registered``): ``auto`` asks the device; a recording's file device does not
answer (OpenNI2 maps no property to it), so then the recording's own records decide
(drivers/oni_file.py: an OpenNI 1.x depth node's ``AlternativeViewPoint``), else it is taken as not
registered. ``on``/``off`` override that (``on``: the depth is taken as registered to color;
``off``: registration is not asked for). Mirroring: a live device is asked to stop mirroring; a
stream that still mirrors (a recording made with mirroring on) is flipped back horizontally, so the
person's left is on the image's right as a camera sees it. The field-of-view intrinsics are
symmetric (cx = (w − 1) / 2), so the flip leaves them as they are.
A recording plays frame by frame as fast as it is read (OpenNI2's manual playback: every frame,
none dropped), or at its recorded pace with ``realtime``.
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

from drivers import oni_file, openni2_lib
from drivers.errors import (
    CaptureFormatError,
    DeviceDisconnected,
    DeviceNotFound,
    InvalidOption,
    ReadTimeout,
    SourceNotFound,
)
from drivers.registry import split_options
from drivers.source import BaseSource
from drivers.types import Frame, Intrinsics

log = logging.getLogger(__name__)

# Nominal PrimeSense Carmine/Xtion depth field of view, used when a device reports none
# (Debian's DummyDevice does not implement the FOV properties).
NOMINAL_FOV_DEG = (58.0, 45.0)
# Nominal Kinect v1 color camera field of view: the image registered depth is in, when the
# device (a Kinect recording: USB vendor 045e) reports none for its color stream.
KINECT_V1_COLOR_FOV_DEG = (62.0, 48.6)
DEPTH_REGISTERED = ("auto", "on", "off")
STOP_WAIT_S = 0.5  # longest wait at close for the driver's stream threads to end
_MANUAL_PLAYBACK = -1.0  # OpenNI2 playback speed: the next frame only when one is read
_SERIAL_PROPERTY = 3  # ONI_DEVICE_PROPERTY_SERIAL_NUMBER
_NO_DEVICE_HINT = ("checked OpenNI2's device list: USB vendors 1d27 PrimeSense, 2bc5 Orbbec; "
                   "run 'edge-app devices' to see what is on USB; is the udev rule "
                   "systemd/99-edge-app-cameras.rules installed?")


class OpenNI2Source(BaseSource):
    """Frames from one OpenNI2 device or .oni file.

    target: "" (first device), "dummy", a serial, an OpenNI2 device URI or a .oni path.
    timeout_s: longest wait for a frame before ReadTimeout. color: open the color stream if the
    device has one. register: ask for depth-to-color registration. depth_registered: "auto"
    (the device or the recording says), "on" (taken as registered), "off" (not asked for).
    realtime: a recording plays at its recorded pace (frames not read in time are dropped, as a
    camera's are) instead of one frame per read.
    nite: add NiTE2 skeletons (BackendUnavailable naming libNiTE2.so when it is not installed).
    """

    def __init__(self, uri: str, target: str, *, color: bool = True, register: bool = True,
                 timeout_s: float = 2.0, nite: bool = False,
                 depth_registered: str = "auto", realtime: bool = False) -> None:
        super().__init__(uri)
        self.realtime = realtime
        self.nite = nite
        self.depth_registered = depth_registered
        self._tracker: Any = None
        self.target = target
        self.color = color
        self.register = register
        self.timeout_s = timeout_s
        self.device_id = ""
        self.dropped = 0
        self.registered = False
        self.registered_by = ""  # what decided self.registered (for the log and tests)
        self.mirrored = {"depth": False, "color": False}  # streams flipped back horizontally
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
        self._info: oni_file.OniFileInfo | None = None

    # -- open -----------------------------------------------------------------------------
    def _open(self) -> None:
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, int | float) \
                or not 0 < self.timeout_s < 3600:
            raise InvalidOption(f"timeout_s={self.timeout_s!r}; use seconds in (0, 3600)")
        if self.depth_registered not in DEPTH_REGISTERED:
            raise InvalidOption(f"depth_registered={self.depth_registered!r} for {self.uri!r}; "
                                f"use one of {', '.join(DEPTH_REGISTERED)}")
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
        self._decide_registration(oni, dev)
        for name, stream in (("depth", self._depth), ("color", self._color)):
            if stream is not None:
                self.mirrored[name] = self._unmirror(oni, stream)
        if self._color is not None and not self._stepped():  # stepping pairs frames itself
            try:
                dev.set_depth_color_sync_enabled(True)
            except oni.OpenNIError as exc:
                log.info("%s: depth/color sync not available (%s)", self.uri, exc)
        if self.is_file and dev.playback is not None:
            dev.playback.set_repeat_enabled(False)
            dev.playback.set_speed(1.0 if self.realtime else _MANUAL_PLAYBACK)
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

    def _decide_registration(self, oni: Any, dev: Any) -> None:
        """Set self.registered (and registered_by): see the module docstring."""
        if self._color is None:
            self.registered, self.registered_by = False, "no color stream"
            return
        if not self.is_file and self.register and self.depth_registered != "off":
            mode = oni.IMAGE_REGISTRATION_DEPTH_TO_COLOR
            if dev.is_image_registration_mode_supported(mode):
                dev.set_image_registration_mode(mode)
                self.registered, self.registered_by = True, "device"
            else:
                self.registered_by = "the device does not support it"
        if self.depth_registered != "auto":
            self.registered = self.depth_registered == "on"
            self.registered_by = f"depth_registered={self.depth_registered}"
        elif self.is_file:
            self.registered, self.registered_by = self._file_registration(oni, dev)
        log.info("%s: depth %s registered to color (%s)", self.uri,
                 "is" if self.registered else "is not", self.registered_by or "device")

    def _file_registration(self, oni: Any, dev: Any) -> tuple[bool, str]:
        try:
            mode = dev.get_image_registration_mode()
            return mode == oni.IMAGE_REGISTRATION_DEPTH_TO_COLOR, "the file device"
        except oni.OpenNIError:
            pass  # OpenNI2's file device keeps no registration property
        said = oni_file.depth_registered(self._file_info())
        if said is not None:
            return said, "the recording's AlternativeViewPoint record"
        log.warning("%s: the recording does not say whether its depth is registered to color; "
                    "taken as not registered (add ?depth_registered=on to the URI, or set "
                    "source.depth_registered: on, if it is)", self.uri)
        return False, "not recorded"

    def _file_info(self) -> oni_file.OniFileInfo:
        if self._info is None:
            try:
                self._info = oni_file.read_info(self.target)
            except OSError as exc:
                log.info("%s: cannot read the recording's records (%s)", self.uri, exc)
                self._info = oni_file.OniFileInfo((0, 0, 0, 0), ())
        return self._info

    def _unmirror(self, oni: Any, stream: Any) -> bool:
        """Ask a live stream not to mirror; True when its images still come mirrored (then
        they are flipped back here)."""
        if not self.is_file:
            try:
                stream.set_mirroring_enabled(False)
            except oni.OpenNIError as exc:
                log.debug("%s: cannot switch mirroring off (%s)", self.uri, _why(exc))
        try:
            return bool(stream.get_mirroring_enabled())
        except oni.OpenNIError:
            return False  # a stream that keeps no mirroring property: taken as not mirrored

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
        """Of the color image when depth is registered to it, else of the depth image. A color
        stream with no field of view (an OpenNI 1.x recording keeps none) takes the nominal
        Kinect v1 color one for a Kinect, else the depth stream's."""
        stream = self._color if self.registered else self._depth
        mode = stream.get_video_mode()
        fov = self._fov(stream)
        if fov is None and stream is self._color:
            if self._is_kinect_v1():
                fov = _radians(KINECT_V1_COLOR_FOV_DEG)
                log.info("%s: color reports no field of view; using the nominal Kinect v1 "
                         "color %s deg", self.uri, KINECT_V1_COLOR_FOV_DEG)
            else:
                fov = self._fov(self._depth)
        if fov is None:
            fov = _radians(NOMINAL_FOV_DEG)
            log.info("%s reports no field of view; using the nominal PrimeSense %s deg",
                     self.uri, NOMINAL_FOV_DEG)
        hfov, vfov = fov
        return Intrinsics.from_fov(int(mode.resolutionX), int(mode.resolutionY), hfov, vfov)

    def _fov(self, stream: Any) -> tuple[float, float] | None:
        try:
            return float(stream.get_horizontal_fov()), float(stream.get_vertical_fov())
        except self._oni.OpenNIError:
            return None

    def _is_kinect_v1(self) -> bool:
        if self.is_file:
            return oni_file.usb_vendor(self._file_info()) == "045e"
        info = self._device.get_device_info()
        return int(getattr(info, "usbVendorId", 0)) == 0x045E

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
    def _stepped(self) -> bool:
        """A recording played one frame per read, with color: see _stepped_frames."""
        return self.is_file and not self.realtime and self._color is not None

    def _frames(self) -> Iterator[Frame]:
        return self._stepped_frames() if self._stepped() else self._streamed_frames()

    def _frame(self, seq: int, depth_us: int, t_host_ns: int,
               depth_mm: npt.NDArray[np.uint16], color_bgr: npt.NDArray[np.uint8] | None
               ) -> Frame:
        skeletons = self._tracker.read() if self._tracker is not None else ()
        return Frame(seq=seq, t_ns=depth_us * 1000, t_host_ns=t_host_ns,  # OpenNI2 counts µs
                     depth_mm=depth_mm, color_bgr=color_bgr, depth_registered=self.registered,
                     skeletons=skeletons, intrinsics=self.intrinsics,
                     device_id=self.device_id, source_kind=self.kind)

    def _stepped_frames(self) -> Iterator[Frame]:
        """Every frame of a recording, each depth frame with the first color frame not older
        than half a color frame period before it (else the newest one before it).

        In manual playback OpenNI2's waitForStreams 'pokes' the file device, which then puts
        the recording's next record (a depth or a color frame) into its stream, whenever none
        of the waited streams has a frame: waiting on one stream while the other holds an
        unread frame would let the next poke overwrite it. So both streams are waited on
        together, and every frame is read before the next poke."""
        oni = self._oni
        half_us = 500_000 // max(int(self._color_fps), 1)
        color: tuple[npt.NDArray[np.uint8], int] | None = None
        pending: tuple[int, int, int, npt.NDArray[np.uint16]] | None = None
        last_seq: int | None = None
        while self.state == "open":
            ready = oni.wait_for_any_stream([self._depth, self._color], self.timeout_s)
            if self.state != "open":
                return
            if ready is None:
                if pending is not None:
                    yield self._frame(*pending, color[0] if color is not None else None)
                if last_seq is not None and last_seq >= self._frames_in_file:
                    return
                raise ReadTimeout(f"no frame from the recording {self.target} in "
                                  f"{self.timeout_s} s after frame {last_seq} of "
                                  f"{self._frames_in_file} ({self.uri!r})")
            if ready is self._color:
                with self._color.read_frame() as frame:
                    color = (_bgr(frame, self.mirrored["color"]), int(frame.timestamp))
                if pending is not None and color[1] >= pending[1] - half_us:
                    yield self._frame(*pending, color[0])
                    pending = None
                continue
            if pending is not None:  # no fresh color came before the next depth frame
                yield self._frame(*pending, color[0] if color is not None else None)
                pending = None
            with self._depth.read_frame() as depth:
                seq, depth_us = int(depth.frameIndex), int(depth.timestamp)
                pending = (seq, depth_us, time.monotonic_ns(),
                           _depth_mm(oni, depth, self.mirrored["depth"]))
            if last_seq is not None and seq > last_seq + 1:
                self.dropped += seq - last_seq - 1
            last_seq = seq
            if color is not None and color[1] >= depth_us - half_us:
                yield self._frame(*pending, color[0])
                pending = None
            if pending is None and seq >= self._frames_in_file > 0:
                return

    def _streamed_frames(self) -> Iterator[Frame]:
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
                depth_mm = _depth_mm(oni, depth, self.mirrored["depth"])
            if last_seq is not None and seq > last_seq + 1:
                self.dropped += seq - last_seq - 1
            last_seq = seq
            color_bgr = None
            if self._color is not None:
                color_bgr, color_us = self._matching_color(oni, depth_us, color_bgr_last,
                                                           color_us)
                color_bgr_last = color_bgr
            yield self._frame(seq, depth_us, t_host_ns, depth_mm, color_bgr)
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
                img, t_us = _bgr(frame, self.mirrored["color"]), int(frame.timestamp)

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


def _radians(deg: tuple[float, float]) -> tuple[float, float]:
    return float(np.radians(deg[0])), float(np.radians(deg[1]))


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


def _depth_mm(oni: Any, frame: Any, flip: bool = False) -> npt.NDArray[np.uint16]:
    """(H, W) uint16 mm; flip: mirror it back horizontally (a copy either way)."""
    h, w = int(frame.height), int(frame.width)
    stride = int(frame.stride) // 2 if int(frame.stride) else w
    buf = np.ctypeslib.as_array(frame.get_buffer_as_uint16())
    view = buf[: h * stride].reshape(h, stride)[:, :w]
    img = np.ascontiguousarray(view[:, ::-1]) if flip else view.copy()
    if frame.videoMode.pixelFormat == oni.PIXEL_FORMAT_DEPTH_100_UM:
        img = ((img.astype(np.uint32) + 5) // 10).astype(np.uint16)
    return img


def _bgr(frame: Any, flip: bool = False) -> npt.NDArray[np.uint8]:
    """(H, W, 3) uint8 BGR; flip: mirror it back horizontally."""
    h, w = int(frame.height), int(frame.width)
    stride = int(frame.stride) if int(frame.stride) else 3 * w
    buf = np.ctypeslib.as_array(frame.get_buffer_as_uint8())
    rgb = buf[: h * stride].reshape(h, stride)[:, : 3 * w].reshape(h, w, 3)
    import cv2  # 40x faster than a numpy channel flip (0.5 ms at 320x240)

    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    return cast(npt.NDArray[np.uint8], cv2.flip(bgr, 1) if flip else bgr)


def _text(b: bytes | str) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else str(b)


def _why(exc: Exception) -> str:
    args: tuple[Any, ...] = tuple(getattr(exc, "args", ()))
    if len(args) >= 2 and isinstance(args[1], bytes):
        return args[1].decode(errors="replace").strip().splitlines()[0]
    return str(exc)


def open_openni2(uri: str, rest: str, color: bool = True, register: bool = True,
                 timeout_s: float = 2.0, nite: bool = False,
                 depth_registered: str = "auto", realtime: bool = False) -> OpenNI2Source:
    """Factory for ``openni2:[SERIAL|URI|FILE.oni|dummy][?depth_registered=auto|on|off]``
    (the URI's option wins over the keyword); returns an unopened source."""
    target, options = split_options(uri, rest, allowed=("depth_registered",))
    return OpenNI2Source(uri, target, color=color, register=register, timeout_s=timeout_s,
                         nite=nite, realtime=realtime,
                         depth_registered=options.get("depth_registered", depth_registered))
