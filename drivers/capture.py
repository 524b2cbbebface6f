"""Writing edge-app capture files: MCAP with Foxglove schemas (opens in Foxglove).

Topics, in the order one frame writes them (``/frame`` last: a frame is complete on replay only
once its ``/frame`` record was read)::

    /camera/calibration  foxglove.CameraCalibration  first frame, on a change, and at least once
                                                     a second (any slice of a file has it)
    /camera/depth        foxglove.RawImage           "16UC1", little-endian uint16 (H, W) mm
    /camera/color        foxglove.CompressedImage    "png" (lossless, default) or "jpeg"
    /skeletons/joints    edge_app.Skeletons          float32 joints in metres, NaN: not tracked
    /skeletons           foxglove.SceneUpdate        the same people drawn (drivers.capture_scene)
    /frame               edge_app.FrameIndex         seq, t_ns, t_host_ns, device, channels, meta
    /detections, /events edge_app.Detections / edge_app.Event, JSON objects

The calibration, image and joints channels are protobuf (``encoding="protobuf"``, the default)
or JSON with base64 images (``encoding="json"``); see drivers.capture_codec. ``/skeletons`` is
protobuf, ``/frame``, ``/detections`` and ``/events`` JSON in both. The encoding is also recorded
in the edge_app.capture metadata.

Times: every message's log time, publish time and Foxglove ``timestamp`` is wall-clock time
(integer ns since 1970): the first frame's is when it was received (``start_wall_ns`` if given),
the others follow by the host receive time (t_host_ns, monotonic) for a live source, by the
stream time for a source without a clock of its own (dataset, replay). The stream (device) time
stays in the payload: ``/frame``'s t_ns and t_host_ns, ``/skeletons/joints``' t_ns, the
SceneUpdate entities' ``stream_t_ns``; replay reads and paces by those. /detections and /events
written with a stream time get the log time of the last frame's offset. Chunks are
zstd-compressed and each is flushed to the OS as soon as it is written, so a killed recorder
loses at most the open chunk.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Any, BinaryIO, Literal, Self, cast

import numpy as np
from mcap.writer import CompressionType, Writer

from drivers.capture_codec import (
    CALIBRATION_PERIOD_NS,
    CODED_TOPICS,
    DEFAULT_ENCODING,
    ENCODINGS,
    FRAME_ID,
    JSON_SCHEMAS,
    TOPIC_CALIBRATION,
    TOPIC_COLOR,
    TOPIC_DEPTH,
    TOPIC_DETECTIONS,
    TOPIC_EVENTS,
    TOPIC_FRAME,
    TOPIC_JOINTS,
    TOPIC_SKELETONS,
    ChannelSpec,
    Encoding,
    calibration_message,
    channel_spec,
    color_message,
    depth_message,
    dumps,
    parse,
    serialize,
    skeletons_message,
    skeletons_of,
    stamp,
)
from drivers.capture_scene import skeleton_scene
from drivers.errors import InvalidOption, SourceStateError, UnrecordableFrame
from drivers.source import FrameSource
from drivers.types import Frame, Intrinsics

__all__ = ["CODED_TOPICS", "DEFAULT_CHUNK_SIZE", "ENCODINGS", "FRAME_ID", "JSON_SCHEMAS",
           "METADATA_NAME", "PROFILE", "TOPIC_CALIBRATION", "TOPIC_COLOR", "TOPIC_DEPTH",
           "TOPIC_DETECTIONS", "TOPIC_EVENTS", "TOPIC_FRAME", "TOPIC_JOINTS", "TOPIC_SKELETONS",
           "CaptureWriter", "ColorFormat", "EncodedMessage", "Encoding", "Recorder", "dumps",
           "record", "stamp"]

PROFILE = "edge-app"
METADATA_NAME = "edge_app.capture"
DEFAULT_CHUNK_SIZE = 512 * 1024  # bytes of uncompressed records per chunk

ColorFormat = Literal["png", "jpeg"]

try:
    _VERSION = version("edge-app")
except PackageNotFoundError:  # a source tree that was not installed
    _VERSION = "0.0.0+source"
LIBRARY = f"edge-app {_VERSION}"


@dataclass(frozen=True)
class EncodedMessage:
    """One record as it goes into the file: topic, log time (ns), bytes in the writer's
    encoding, MCAP sequence number."""

    topic: str
    t_ns: int
    data: bytes
    sequence: int = 0


class _FlushingStream:
    """What mcap's Writer writes to. It writes to its stream only at chunk boundaries (a chunk,
    its message index, the header, the summary), so flushing after every write costs a few
    syscalls per chunk and leaves at most the open chunk in memory."""

    def __init__(self, f: BinaryIO, fsync: bool) -> None:
        self._f = f
        self._fsync = fsync

    def write(self, data: bytes) -> int:
        n = self._f.write(data)
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.fileno())
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()


class CaptureWriter:
    """Writes one capture: ``open()`` → ``write_frame()``… → ``close()``, or ``with``.

    chunk_size: bytes of uncompressed records per zstd chunk (what a crash can lose).
    color_format: "png" (lossless) or "jpeg" (``jpeg_quality`` 1–100). encoding: "protobuf"
    (default) or "json" for the image, calibration and joints channels. fsync: also fsync each
    chunk (survives power loss, costs latency on SD cards). start_wall_ns: the wall-clock time
    of the first frame of a source without a clock (default: when it is written).
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 color_format: ColorFormat = "png", jpeg_quality: int = 90,
                 encoding: Encoding = DEFAULT_ENCODING, fsync: bool = False,
                 start_wall_ns: int | None = None) -> None:
        self.path = Path(path)
        self.start_wall_ns = start_wall_ns
        self.chunk_size = chunk_size
        self.color_format = color_format
        self.jpeg_quality = jpeg_quality
        self.encoding = encoding
        self.fsync = fsync
        self.state: Literal["new", "open", "closed"] = "new"
        self.frames_written = 0
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._extra_channels: dict[tuple[str, ChannelSpec], int] = {}
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._capture_metadata: dict[str, str] = {}
        self._last_intrinsics: Intrinsics | None = None
        self._t_range: tuple[int, int] | None = None
        self._device_ids: set[str] = set()
        self._clock_to_log_ns: int | None = None  # log − frame clock (t_host_ns or t_ns)
        self._log_minus_stream_ns: int | None = None  # of the last frame written
        self._calibration: Any = None  # the last calibration written (protobuf form)
        self._calibration_log_ns = 0
        self._scene_shown = False  # the last /skeletons update had people in it
        self._log_range: tuple[int, int] | None = None
        self._lock = threading.Lock()  # one frame's records stay together across threads

    def open(self) -> None:
        if self.state != "new":
            raise SourceStateError(f"capture writer {self.path} is {self.state}; "
                                   "create a new CaptureWriter for another file")
        if self.color_format not in ("png", "jpeg"):
            raise InvalidOption(f"color_format={self.color_format!r}; use 'png' or 'jpeg'")
        if self.encoding not in ENCODINGS:
            raise InvalidOption(f"encoding={self.encoding!r}; use 'protobuf' or 'json'")
        if self.chunk_size < 1:
            raise InvalidOption(f"chunk_size={self.chunk_size}; use a positive byte count")
        if not 1 <= self.jpeg_quality <= 100:
            raise InvalidOption(f"jpeg_quality={self.jpeg_quality}; use 1..100")
        if self.start_wall_ns is not None:
            _check_time(self.start_wall_ns, "start_wall_ns")
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        try:
            stream = cast(IO[bytes], _FlushingStream(self._file, self.fsync))
            self._writer = Writer(stream, chunk_size=self.chunk_size,
                                  compression=CompressionType.ZSTD)
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._channel(TOPIC_FRAME)  # present even in a capture of zero frames
        except BaseException:
            self._file.close()
            self.state = "closed"
            raise
        self.state = "open"

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Write the metadata, summary and footer (the file is then complete); safe twice."""
        if self.state != "open":
            self.state = "closed"
            return
        self.state = "closed"
        assert self._writer is not None and self._file is not None
        with self._lock, self._file:
            t0, t1 = self._t_range or (0, 0)
            l0, l1 = self._log_range or (0, 0)
            for name, data in self._metadata:
                self._writer.add_metadata(name, data)
            self._writer.add_metadata(METADATA_NAME, {
                **self._capture_metadata,
                "frames": str(self.frames_written), "t_start_ns": str(t0), "t_end_ns": str(t1),
                "log_start_ns": str(l0), "log_end_ns": str(l1),
                "device_ids": json.dumps(sorted(self._device_ids)), "encoding": self.encoding})
            self._writer.finish()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record, written at close(); for ``edge_app.capture`` (written by
        close() itself) the keys are added to it (frames, t_start_ns, ... cannot be set)."""
        self._open_writer()
        items = {str(k): str(v) for k, v in data.items()}
        if name == METADATA_NAME:
            self._capture_metadata = {**self._capture_metadata, **items}
        else:
            self._metadata.append((name, items))

    def write_frame(self, frame: Frame) -> None:
        """Append one frame; its parts first, then its ``/frame`` index record."""
        w = self._open_writer()
        t = _check_time(frame.t_ns, f"frame seq {frame.seq}")
        log = _check_time(self._log_time(frame), f"frame seq {frame.seq} (log time)")
        messages: list[tuple[str, Any]] = []  # encoded first, so a bad part writes nothing
        k = frame.intrinsics
        if k is not None and (k != self._last_intrinsics or self._calibration_due(log)):
            messages.append((TOPIC_CALIBRATION, calibration_message(k, log)))
        if frame.depth_mm is not None:
            messages.append((TOPIC_DEPTH, depth_message(self._checked_depth(frame), log)))
        if frame.color_bgr is not None:
            messages.append((TOPIC_COLOR, color_message(self._compressed_color(frame),
                                                        self.color_format, log)))
        if frame.skeletons:
            messages.append((TOPIC_JOINTS, skeletons_message(frame.skeletons, t, log)))
        parts = [EncodedMessage(topic, log, serialize(topic, m, self.encoding),
                                frame.seq % 2**32) for topic, m in messages]
        parts.append(EncodedMessage(TOPIC_FRAME, log, dumps({
            "timestamp": stamp(log), "seq": int(frame.seq), "t_ns": t,
            "t_host_ns": int(frame.t_host_ns), "device_id": frame.device_id,
            "source_kind": frame.source_kind, "depth_registered": bool(frame.depth_registered),
            "channels": list(frame.channels), "intrinsics": frame.intrinsics is not None,
            "meta": dict(frame.meta)}), frame.seq % 2**32))
        with self._lock:
            self._write_frame_records(w, parts, t, log, frame.device_id, frame.skeletons)
            if k is not None:
                self._last_intrinsics = k

    def write_encoded(self, messages: Sequence[EncodedMessage]) -> None:
        """Append records already encoded in this writer's encoding (``capture concat``), in
        order and together: one frame's records ending in its ``/frame`` record, or records
        of no frame. The ``/skeletons`` scene is made here from ``/skeletons/joints`` (pass
        none), and the calibration is repeated when it is due."""
        w = self._open_writer()
        frame: tuple[int, int, str] | None = None  # stream time, log time, device
        skeletons: tuple[Any, ...] = ()
        for m in messages:
            _check_time(m.t_ns, f"{m.topic} message")
            if m.topic not in JSON_SCHEMAS:
                raise UnrecordableFrame(f"{m.topic}: not a capture topic; use write_foreign()")
            try:
                if m.topic == TOPIC_FRAME:
                    index = json.loads(m.data)
                    frame = (_check_time(index["t_ns"], "frame"), m.t_ns,
                             str(index["device_id"]))
                elif m.topic == TOPIC_JOINTS:
                    skeletons = skeletons_of(parse(m.topic, m.data, self.encoding))
            except (ValueError, KeyError, TypeError) as exc:
                raise UnrecordableFrame(f"{m.topic} record at t_ns={m.t_ns} is not what its "
                                        f"channel holds ({exc!r})") from None
        with self._lock:
            if frame is None:
                for m in messages:
                    self._add(w, m.topic, m.t_ns, m.data, m.sequence)
                return
            self._write_frame_records(w, list(messages), *frame, skeletons)

    def _write_frame_records(self, w: Writer, parts: list[EncodedMessage], t_ns: int,
                             log_ns: int, device_id: str, skeletons: Sequence[Any]) -> None:
        """One frame's records (its /frame record last), with the calibration repeated when it
        is due and the /skeletons scene before the /frame record (under the lock)."""
        seq = parts[-1].sequence
        parts = [p for p in parts if p.topic != TOPIC_CALIBRATION or self._new_calibration(p)]
        topics = {p.topic for p in parts}
        if TOPIC_CALIBRATION not in topics and self._calibration is not None \
                and self._calibration_due(log_ns):
            parts.insert(0, EncodedMessage(TOPIC_CALIBRATION, log_ns,
                                           self._restamped_calibration(log_ns), seq))
            topics.add(TOPIC_CALIBRATION)
        if TOPIC_CALIBRATION in topics:
            self._calibration_log_ns = log_ns
        if skeletons or self._scene_shown:  # an empty update clears who left
            scene = skeleton_scene(skeletons, log_ns, t_ns).encode()
            parts.insert(len(parts) - 1, EncodedMessage(TOPIC_SKELETONS, log_ns, scene, seq))
            self._scene_shown = bool(skeletons)
        for p in parts:
            if p.topic == TOPIC_CALIBRATION:
                self._calibration = parse(p.topic, p.data, self.encoding)
            self._add(w, p.topic, p.t_ns, p.data, p.sequence)
        self._count_frame(t_ns, log_ns, device_id)

    def _new_calibration(self, p: EncodedMessage) -> bool:
        """Whether a calibration record is to be written: due, or not the last one written
        (the same one again, e.g. at the start of each input of a concat, is left out)."""
        if self._calibration is None or self._calibration_due(p.t_ns):
            return True
        a, b = parse(p.topic, p.data, self.encoding), type(self._calibration)()
        b.CopyFrom(self._calibration)
        a.ClearField("timestamp")
        b.ClearField("timestamp")
        return bool(a != b)

    def _restamped_calibration(self, log_ns: int) -> bytes:
        msg = type(self._calibration)()
        msg.CopyFrom(self._calibration)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(log_ns, 1_000_000_000)
        return serialize(TOPIC_CALIBRATION, msg, self.encoding)

    def _calibration_due(self, log_ns: int) -> bool:
        return (self._calibration is None
                or log_ns - self._calibration_log_ns >= CALIBRATION_PERIOD_NS)

    def _log_time(self, frame: Frame) -> int:
        """A frame's log time: wall clock (see the module doc)."""
        live = frame.source_kind == "live"
        clock = int(frame.t_host_ns if live else frame.t_ns)
        if self._clock_to_log_ns is None:
            start = self.start_wall_ns
            if start is None:  # now, less how long ago a live frame was received
                late = time.monotonic_ns() - clock if live else 0
                start = time.time_ns() - (late if 0 <= late < 60_000_000_000 else 0)
            self._clock_to_log_ns = int(start) - clock
        log = clock + self._clock_to_log_ns
        self._log_minus_stream_ns = log - int(frame.t_ns)
        return log

    def _log_offset(self, t_ns: int) -> int:
        """log − stream time: the last frame's, or that of a first frame at t_ns."""
        if self._log_minus_stream_ns is None:
            start = time.time_ns() if self.start_wall_ns is None else int(self.start_wall_ns)
            return start - t_ns
        return self._log_minus_stream_ns

    def write_foreign(self, topic: str, spec: ChannelSpec, t_ns: int, data: bytes,
                      sequence: int = 0) -> None:
        """Append a message of a channel that is not one of the capture's own (kept as it is by
        ``capture concat``; replay ignores it)."""
        w = self._open_writer()
        t = _check_time(t_ns, f"{topic} message")
        with self._lock:
            key = (topic, spec)
            if key not in self._extra_channels:
                sid = w.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
                self._extra_channels[key] = w.register_channel(topic, spec.message_encoding, sid)
            w.add_message(self._extra_channels[key], log_time=t, data=data, publish_time=t,
                          sequence=sequence)

    def write_detections(self, t_ns: int, obj: Mapping[str, Any]) -> None:
        """Append one ``/detections`` message (a JSON-able dict) of stream time t_ns (logged at
        the wall-clock time the last frame's offset gives it)."""
        self._write_json(TOPIC_DETECTIONS, t_ns, obj)

    def write_event(self, t_ns: int, obj: Mapping[str, Any]) -> None:
        """Append one ``/events`` message (a JSON-able dict) of stream time t_ns (logged as
        write_detections)."""
        self._write_json(TOPIC_EVENTS, t_ns, obj)

    def _count_frame(self, t_ns: int, log_ns: int, device_id: str) -> None:
        self.frames_written += 1
        self._device_ids.add(device_id)
        lo, hi = self._t_range or (t_ns, t_ns)
        self._t_range = (min(lo, t_ns), max(hi, t_ns))
        lo, hi = self._log_range or (log_ns, log_ns)
        self._log_range = (min(lo, log_ns), max(hi, log_ns))

    def _write_json(self, topic: str, t_ns: int, obj: Mapping[str, Any]) -> None:
        w = self._open_writer()
        t = _check_time(t_ns, f"{topic} message")
        t = _check_time(t + self._log_offset(t), f"{topic} message (log time)")
        if not isinstance(obj, Mapping):
            raise UnrecordableFrame(f"{topic} message is a {type(obj).__name__}; pass a dict")
        try:
            data = dumps(dict(obj))
        except (TypeError, ValueError) as exc:
            raise UnrecordableFrame(f"{topic} message is not JSON ({exc}); use str, int, float "
                                    "(finite), bool, None, lists and dicts") from None
        with self._lock:
            self._add(w, topic, t, data, 0)

    def _open_writer(self) -> Writer:
        if self.state != "open" or self._writer is None:
            raise SourceStateError(f"capture writer {self.path} is {self.state}; "
                                   "call open() (or use 'with') first")
        return self._writer

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            assert self._writer is not None
            spec = channel_spec(topic, self.encoding)
            schema_id = self._writer.register_schema(spec.schema_name, spec.schema_encoding,
                                                     spec.schema_data)
            self._channels[topic] = self._writer.register_channel(
                topic, spec.message_encoding, schema_id)
        return self._channels[topic]

    def _add(self, w: Writer, topic: str, t_ns: int, data: bytes, seq: int) -> None:
        w.add_message(self._channel(topic), log_time=t_ns, data=data, publish_time=t_ns,
                      sequence=seq)

    @staticmethod
    def _checked_depth(frame: Frame) -> np.ndarray:
        d = frame.depth_mm
        assert d is not None
        if d.dtype != np.uint16 or d.ndim != 2:
            raise UnrecordableFrame(f"frame seq {frame.seq}: depth_mm is {d.dtype} {d.shape}; "
                                    "expected uint16 (H, W) millimetres")
        return d

    def _compressed_color(self, frame: Frame) -> bytes:
        import cv2  # only writers of color import OpenCV

        c = frame.color_bgr
        assert c is not None
        if c.dtype != np.uint8 or c.ndim != 3 or c.shape[2] != 3:
            raise UnrecordableFrame(f"frame seq {frame.seq}: color_bgr is {c.dtype} {c.shape}; "
                                    "expected uint8 (H, W, 3) BGR")
        if self.color_format == "png":
            ok, buf = cv2.imencode(".png", c, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        else:
            ok, buf = cv2.imencode(".jpg", c, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise UnrecordableFrame(f"frame seq {frame.seq}: OpenCV could not encode the color "
                                    f"image as {self.color_format}")
        return bytes(buf.tobytes())


Recorder = CaptureWriter


def _check_time(t_ns: int, what: str) -> int:
    t = int(t_ns)
    if t < 0 or t >= 2**64:
        raise UnrecordableFrame(f"{what}: t_ns={t_ns} is outside 0..2**64-1 (MCAP log times are "
                                "unsigned ns); shift the source's clock")
    return t


def record(source: FrameSource, path: str | os.PathLike[str], max_frames: int | None = None,
           progress: bool = True, *, color_format: ColorFormat = "png",
           chunk_size: int = DEFAULT_CHUNK_SIZE, encoding: Encoding = DEFAULT_ENCODING,
           stop_on_interrupt: bool = False, stop: threading.Event | None = None) -> int:
    """Record ``source`` (opened here if needed, closed at the end) to ``path``; returns the
    number of frames written. Stops after max_frames, at the end of the source, when ``stop``
    is set (checked between frames, e.g. by a SIGTERM handler), or on Ctrl-C when
    stop_on_interrupt; the capture is complete in every case."""
    from tqdm import tqdm

    if max_frames is not None and max_frames < 0:
        raise InvalidOption(f"max_frames={max_frames}; use None (no limit) or a count >= 0")
    with source, CaptureWriter(path, chunk_size=chunk_size, color_format=color_format,
                               encoding=encoding) as out, \
            tqdm(total=max_frames, unit="frame", disable=not progress, desc=str(path)) as bar:
        frames = source.frames()
        try:
            while max_frames is None or out.frames_written < max_frames:
                if stop is not None and stop.is_set():
                    break
                frame = next(frames, None)
                if frame is None:
                    break
                out.write_frame(frame)
                bar.update(1)
        except KeyboardInterrupt:
            if not stop_on_interrupt:
                raise
    return out.frames_written
