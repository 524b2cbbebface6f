"""Reading edge-app captures (see drivers.capture for the format; both message encodings, see
drivers.capture_codec) and the ``replay:`` backend.

The reader is sequential (mcap StreamReader): it never needs the summary or footer, so a file cut
off by a crash replays every frame whose records all precede the cut, with one
TruncatedCaptureWarning naming the file and the byte offset. ``info()`` of a complete file comes
from its summary section (mcap's SeekingReader) and the edge_app.capture metadata instead.
"""

from __future__ import annotations

import binascii
import dataclasses
import json
import math
import os
import struct
import warnings
import zlib
from collections.abc import Generator, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from drivers.capture import (
    CODED_TOPICS,
    METADATA_NAME,
    PROFILE,
    TOPIC_CALIBRATION,
    TOPIC_COLOR,
    TOPIC_DEPTH,
    TOPIC_FRAME,
    TOPIC_JOINTS,
)
from drivers.capture_codec import (
    ChannelSpec,
    color_of,
    depth_of,
    intrinsics_of,
    json_form,
    parse,
    role,
    skeletons_of,
)
from drivers.errors import (
    CaptureFormatError,
    InvalidOption,
    SourceNotFound,
    TruncatedCaptureWarning,
)
from drivers.source import BaseSource, Pacer
from drivers.types import Frame, Intrinsics

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
_DEFAULT_PERIOD_NS = 33_333_333  # loop spacing of a one-frame capture (30 fps)
_PARTS = (TOPIC_DEPTH, TOPIC_COLOR, TOPIC_JOINTS)


class _ShortRead(Exception):
    """The file ended inside a record."""


class _StrictFile:
    """Counts bytes read and turns a short read into _ShortRead (mcap would parse a short record
    silently and fail later, or not at all)."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.pos += len(data)
        if n > 0 and len(data) < n:
            raise _ShortRead(f"the file ends inside a record ({len(data)} of {n} bytes left)")
        return data


# What reading a cut-off or corrupt file can raise: end of data, bad lengths or opcodes, zstd
# errors, chunk CRC mismatches (ValueError), undecodable strings (UnicodeDecodeError).
_READ_ERRORS = (_ShortRead, McapError, struct.error, zstandard.ZstdError, ValueError, EOFError)


@dataclass
class _Scan:
    """Where a sequential read of one file got to."""

    path: Path
    size: int
    pos: int = 0  # end of the last intact record (bytes)
    complete: bool = False  # footer and closing magic read
    cut_reason: str | None = None
    header: Header | None = None
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)

    def has_topic(self, topic: str) -> bool:
        return any(c.topic == topic for c in self.channels.values())

    def role(self, channel: Channel) -> str:
        """The channel's topic in today's layout (old /skeletons: /skeletons/joints)."""
        schema = self.schemas.get(channel.schema_id)
        return role(channel.topic, schema.name if schema else "")

    def cut_message(self, frames: int) -> str:
        return (f"{self.path}: capture is cut off at byte {self.pos} of {self.size}: "
                f"{self.cut_reason}; kept {frames} complete frames (was the recorder killed?)")


def _not_capture(path: Path, why: str) -> CaptureFormatError:
    return CaptureFormatError(f"{path} is not an edge-app capture ({why}); record one with "
                              "'edge-app record --source URI --out FILE.mcap'")


def _open(path: Path) -> BinaryIO:
    if path.is_dir():
        raise _not_capture(path, "it is a directory")
    try:
        return open(path, "rb")
    except FileNotFoundError:
        raise SourceNotFound(f"{path}: no such capture file; record one with "
                             "'edge-app record --source URI --out FILE.mcap'") from None


def _header(path: Path, f: BinaryIO, size: int) -> tuple[_StrictFile, Iterator[Any], Header]:
    """Check magic and header (profile 'edge-app'); returns the record iterator after it."""
    if f.read(len(MAGIC)) != MAGIC:
        raise _not_capture(path, "no MCAP magic at byte 0")
    raw = _StrictFile(f)
    raw.pos = len(MAGIC)
    records = StreamReader(cast(IO[bytes], raw), skip_magic=True, emit_chunks=True,
                           record_size_limit=max(size, 1)).records
    try:
        header = next(records)
    except _READ_ERRORS as exc:
        raise _not_capture(path, f"MCAP, but cut off inside its header: {exc}") from None
    if not isinstance(header, Header) or header.profile != PROFILE:
        got = header.profile if isinstance(header, Header) else type(header).__name__
        raise _not_capture(path, f"MCAP profile {got!r}, expected {PROFILE!r}")
    return raw, records, header


def _scan_messages(scan: _Scan, f: BinaryIO) -> Iterator[tuple[Channel, Message]]:
    """(channel, message) in file order; on a cut or corrupt record sets scan.cut_reason and
    stops. Schemas, channels and metadata records read on the way are kept in ``scan``."""
    raw, records, scan.header = _header(scan.path, f, scan.size)
    scan.pos = raw.pos
    footer = False
    while True:
        try:
            record = next(records, None)
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) \
                else [record]
        except _READ_ERRORS as exc:
            scan.cut_reason = ("the closing magic after the footer is missing" if footer
                               else str(exc) or type(exc).__name__)
            return
        if record is None:
            scan.complete = footer
            if not footer:
                scan.cut_reason = "no footer"
            return
        scan.pos = raw.pos
        for r in inner:
            if isinstance(r, Message):
                channel = scan.channels.get(r.channel_id)
                if channel is not None:
                    yield channel, r
            elif isinstance(r, Channel):
                scan.channels[r.id] = r
            elif isinstance(r, Schema):
                scan.schemas[r.id] = r
            elif isinstance(r, Metadata):
                scan.metadata.append(r)
            elif isinstance(r, Footer):
                footer = True


def _decode_json(scan: _Scan, topic: str, msg: Message) -> Any:
    try:
        return json.loads(msg.data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise CaptureFormatError(f"{scan.path}: {topic} message before byte {scan.pos} is not "
                                 f"JSON ({exc}); the file is corrupt") from None


# What decoding a malformed message can raise (protobuf's DecodeError comes as ValueError).
_DECODE_ERRORS = (KeyError, TypeError, ValueError, IndexError, binascii.Error,
                  UnicodeDecodeError)


def _assemble(scan: _Scan, index: dict[str, Any], parts: dict[str, tuple[str, bytes]],
              intrinsics: Intrinsics | None) -> Frame:
    """One Frame from its /frame index record and the part messages (message encoding, bytes)
    that preceded it."""
    channels = set(index["channels"])
    decoded: dict[str, Any] = {}
    for name, topic in (("depth", TOPIC_DEPTH), ("color", TOPIC_COLOR),
                        ("skeletons", TOPIC_JOINTS)):
        if name not in channels:
            continue
        if topic not in parts:
            raise CaptureFormatError(f"{scan.path}: frame seq {index['seq']} lists {name} but "
                                     f"no {topic} message precedes it (before byte {scan.pos}); "
                                     "the file is corrupt")
        encoding, data = parts[topic]
        decoded[topic] = parse(topic, data, encoding)
    return Frame(
        seq=int(index["seq"]), t_ns=int(index["t_ns"]), t_host_ns=int(index["t_host_ns"]),
        depth_mm=depth_of(decoded[TOPIC_DEPTH]) if TOPIC_DEPTH in decoded else None,
        color_bgr=color_of(decoded[TOPIC_COLOR]) if TOPIC_COLOR in decoded else None,
        depth_registered=bool(index["depth_registered"]),
        intrinsics=intrinsics if index["intrinsics"] else None,
        skeletons=skeletons_of(decoded[TOPIC_JOINTS]) if TOPIC_JOINTS in decoded else (),
        device_id=str(index["device_id"]), source_kind="replay",
        meta={str(k): str(v) for k, v in index["meta"].items()})


@dataclass(frozen=True)
class CaptureMessage:
    """One message of a capture: topic, log time (ns) and its JSON form (an image or skeleton
    message of a protobuf capture as the JSON a JSON capture holds; bytes for a foreign
    channel that is not JSON)."""

    topic: str
    t_ns: int
    data: Any


class CaptureReader:
    """Reads one capture file; every call re-reads the file from the start (no state kept)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def check(self) -> Header:
        """Raise SourceNotFound / CaptureFormatError unless the file starts as a capture."""
        with _open(self.path) as f:
            return _header(self.path, f, os.fstat(f.fileno()).st_size)[2]

    def frames(self, *, warn: bool = True) -> Iterator[Frame]:
        """Every complete frame in file order (source_kind "replay")."""
        with _open(self.path) as f:
            scan = _Scan(self.path, os.fstat(f.fileno()).st_size)
            parts: dict[str, tuple[str, bytes]] = {}
            intrinsics: Intrinsics | None = None
            count = 0
            for channel, msg in _scan_messages(scan, f):
                topic = scan.role(channel)
                if topic in _PARTS:
                    parts[topic] = (channel.message_encoding, msg.data)
                elif topic == TOPIC_CALIBRATION:
                    intrinsics = self._intrinsics(scan, channel, msg)
                elif topic == TOPIC_FRAME:
                    index = _decode_json(scan, topic, msg)
                    try:
                        frame = _assemble(scan, index, parts, intrinsics)
                    except _DECODE_ERRORS as exc:
                        raise CaptureFormatError(f"{scan.path}: frame before byte {scan.pos} "
                                                 f"is malformed ({exc!r}); the file is corrupt"
                                                 ) from None
                    parts.clear()
                    count += 1
                    yield frame
            self._finish(scan, count, warn)

    def messages(self, topics: Iterable[str] | None = None, *, warn: bool = True
                 ) -> Iterator[CaptureMessage]:
        """Messages of ``topics`` (default all) in file order, e.g. /events, in JSON form."""
        wanted = None if topics is None else set(topics)
        with _open(self.path) as f:
            scan = _Scan(self.path, os.fstat(f.fileno()).st_size)
            frames = 0
            for channel, msg in _scan_messages(scan, f):
                topic = channel.topic
                frames += topic == TOPIC_FRAME
                if wanted is None or topic in wanted:
                    yield CaptureMessage(topic, msg.log_time, self._json_form(scan, channel, msg))
            self._finish(scan, frames, warn)

    def info(self, *, scan: bool = False) -> dict[str, Any]:
        """Summary of the file; a complete file is summarised from its footer unless scan."""
        with _open(self.path) as f:
            size = os.fstat(f.fileno()).st_size
            fast = None if scan else _info_from_summary(self.path, f, size)
            if fast is not None:
                return fast
            f.seek(0)
            return _info_by_scan(_Scan(self.path, size), f)

    def _finish(self, scan: _Scan, frames: int, warn: bool) -> None:
        if scan.complete and not scan.has_topic(TOPIC_FRAME):
            raise _not_capture(self.path, f"MCAP without a {TOPIC_FRAME} channel")
        if scan.cut_reason is not None and warn:
            warnings.warn(TruncatedCaptureWarning(scan.cut_message(frames)), stacklevel=3)

    @staticmethod
    def _intrinsics(scan: _Scan, channel: Channel, msg: Message) -> Intrinsics:
        try:
            return intrinsics_of(parse(channel.topic, msg.data, channel.message_encoding))
        except _DECODE_ERRORS as exc:
            raise CaptureFormatError(f"{scan.path}: {channel.topic} message before byte "
                                     f"{scan.pos} is malformed ({exc!r}); the file is corrupt"
                                     ) from None

    @staticmethod
    def _json_form(scan: _Scan, channel: Channel, msg: Message) -> Any:
        topic = scan.role(channel)
        if topic in CODED_TOPICS:
            try:
                return json_form(topic, msg.data, channel.message_encoding)
            except _DECODE_ERRORS as exc:
                raise CaptureFormatError(f"{scan.path}: {channel.topic} message before byte "
                                         f"{scan.pos} is malformed ({exc!r}); the file is "
                                         "corrupt") from None
        if channel.message_encoding == "json":
            return _decode_json(scan, channel.topic, msg)
        return bytes(msg.data)


@dataclass(frozen=True)
class RawMessage:
    """One message as it is in the file: topic, its channel's schema and encoding, log time
    (ns), MCAP sequence number, bytes."""

    topic: str
    spec: ChannelSpec
    t_ns: int
    sequence: int
    data: bytes


class CaptureRecords:
    """The messages of one capture in file order, undecoded, for tools that copy them
    (``capture concat``). After iterating: ``complete``, ``cut_message(frames)`` (None unless
    the file is cut off or corrupt) and ``metadata`` (name, key-value) records read."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.complete = False
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self._scan: _Scan | None = None

    def __iter__(self) -> Iterator[RawMessage]:
        with _open(self.path) as f:
            scan = self._scan = _Scan(self.path, os.fstat(f.fileno()).st_size)
            specs: dict[int, ChannelSpec] = {}
            for channel, msg in _scan_messages(scan, f):
                spec = specs.get(channel.id)
                if spec is None:
                    schema = scan.schemas.get(channel.schema_id)
                    spec = specs[channel.id] = ChannelSpec(
                        schema.name if schema else "", schema.encoding if schema else "",
                        bytes(schema.data) if schema else b"", channel.message_encoding)
                yield RawMessage(channel.topic, spec, msg.log_time, msg.sequence,
                                 bytes(msg.data))
            if scan.complete and not scan.has_topic(TOPIC_FRAME):
                raise _not_capture(self.path, f"MCAP without a {TOPIC_FRAME} channel")
            self.complete = scan.complete
            self.metadata = [(m.name, dict(m.metadata)) for m in scan.metadata]

    def cut_message(self, frames: int) -> str | None:
        scan = self._scan
        return None if scan is None or scan.cut_reason is None else scan.cut_message(frames)


def info(path: str | os.PathLike[str], *, scan: bool = False) -> dict[str, Any]:
    """frames, duration_s, channels (topics with messages), messages (count per topic),
    complete, t_start_ns, t_end_ns, device_ids, bytes, cut_at (byte offset or None), encoding
    ("protobuf", "json", "mixed", or None for a capture without image or skeleton channels
    that does not say), method ("summary": from the footer of a complete file, or "scan":
    every chunk read)."""
    return CaptureReader(path).info(scan=scan)


def _info_dict(path: Path, size: int, complete: bool, counts: dict[str, int], frames: int,
               t_range: tuple[int, int] | None, device_ids: Iterable[str], header: Header,
               cut_at: int | None, cut_reason: str | None, encoding: str | None,
               from_summary: bool = False) -> dict[str, Any]:
    t0, t1 = t_range if t_range else (None, None)
    return {"path": str(path), "bytes": size, "complete": complete, "frames": frames,
            "duration_s": (t1 - t0) / 1e9 if t0 is not None and t1 is not None else 0.0,
            "t_start_ns": t0, "t_end_ns": t1, "device_ids": sorted(set(device_ids)),
            "channels": [t for t, n in counts.items() if n > 0], "messages": counts,
            "profile": header.profile, "library": header.library,
            "cut_at": cut_at, "cut_reason": cut_reason, "encoding": encoding,
            "method": "summary" if from_summary else "scan"}


def _encoding(channels: Iterable[Channel], schemas: dict[int, Schema],
              metadata: dict[str, str] | None) -> str | None:
    """The capture's encoding: that of its image, calibration and joints channels (what replay
    decodes by), else what its edge_app.capture metadata says (a capture of /frame records
    only)."""
    found = {c.message_encoding for c in channels
             if role(c.topic, schemas[c.schema_id].name if c.schema_id in schemas else "")
             in CODED_TOPICS}
    if len(found) > 1:
        return "mixed"
    if found:
        return found.pop()
    return metadata.get("encoding") if metadata else None


def _info_by_scan(scan: _Scan, f: BinaryIO) -> dict[str, Any]:
    counts: dict[str, int] = {}
    frames = 0
    t_range: tuple[int, int] | None = None
    devices: set[str] = set()
    for channel, msg in _scan_messages(scan, f):
        topic = channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic == TOPIC_FRAME:
            index = _decode_json(scan, topic, msg)
            try:
                t, device_id = int(index["t_ns"]), str(index["device_id"])
            except (KeyError, TypeError, ValueError) as exc:
                raise CaptureFormatError(f"{scan.path}: frame before byte {scan.pos} is "
                                         f"malformed ({exc!r}); the file is corrupt") from None
            t_range = (min(t_range[0], t), max(t_range[1], t)) if t_range else (t, t)
            devices.add(device_id)
            frames += 1
    if scan.complete and not scan.has_topic(TOPIC_FRAME):
        raise _not_capture(scan.path, f"MCAP without a {TOPIC_FRAME} channel")
    for c in scan.channels.values():
        counts.setdefault(c.topic, 0)
    assert scan.header is not None
    meta = next((m.metadata for m in scan.metadata if m.name == METADATA_NAME), None)
    return _info_dict(scan.path, scan.size, scan.complete, counts, frames, t_range, devices,
                      scan.header, None if scan.complete else scan.pos, scan.cut_reason,
                      _encoding(scan.channels.values(), scan.schemas, meta))


def _info_from_summary(path: Path, f: BinaryIO, size: int) -> dict[str, Any] | None:
    """info() from the summary section (mcap's reader) and the edge_app.capture metadata; None
    unless the file ends in footer and closing magic, the summary CRC matches and statistics,
    a /frame channel and the metadata are there (then the caller scans)."""
    _, _, header = _header(path, f, size)
    if size < 2 * len(MAGIC) + _FOOTER_SIZE:
        return None
    f.seek(size - len(MAGIC))
    if f.read() != MAGIC:  # cut off (mcap's get_summary does not look for the closing magic)
        return None
    try:
        if not _summary_crc_ok(f, size):
            return None
        f.seek(0)
        reader = make_reader(cast(IO[bytes], f))
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        topics = {c.id: c.topic for c in summary.channels.values()}
        if TOPIC_FRAME not in topics.values() or not any(
                m.name == METADATA_NAME for m in summary.metadata_indexes):
            return None
        m = next(r for r in reader.iter_metadata() if r.name == METADATA_NAME).metadata
        frames = int(m["frames"])
        t_range = (int(m["t_start_ns"]), int(m["t_end_ns"])) if frames else None
        devices = [str(d) for d in json.loads(m["device_ids"])]
    except (*_READ_ERRORS, KeyError, StopIteration):
        return None
    counts: dict[str, int] = {}
    for c, n in summary.statistics.channel_message_counts.items():
        if c in topics:
            counts[topics[c]] = counts.get(topics[c], 0) + n
    for topic in topics.values():
        counts.setdefault(topic, 0)
    return _info_dict(path, size, True, counts, frames, t_range, devices, header, None, None,
                      _encoding(summary.channels.values(), summary.schemas, m),
                      from_summary=True)


def _summary_crc_ok(f: BinaryIO, size: int) -> bool:
    """Whether the footer's summary CRC matches (mcap's reader does not check it; a flipped bit
    in the summary must not pass for a complete file). A CRC of 0 means none was written."""
    footer_at = size - len(MAGIC) - _FOOTER_SIZE
    f.seek(footer_at)
    footer = next(StreamReader(cast(IO[bytes], f), skip_magic=True,
                               record_size_limit=_FOOTER_SIZE).records)
    if not isinstance(footer, Footer) or not len(MAGIC) < footer.summary_start < footer_at:
        return False
    if footer.summary_crc == 0:
        return True
    f.seek(footer.summary_start)
    covered = f.read(size - len(MAGIC) - 4 - footer.summary_start)  # up to the CRC field
    return zlib.crc32(covered) == footer.summary_crc


class ReplaySource(BaseSource):
    """Frames of a capture file: as fast as possible, or paced to t_ns (realtime, /speed);
    ``loop`` restarts at the end with t_ns and seq shifted so they keep increasing;
    ``seek_s`` skips frames before t0 + seek_s on the first pass."""

    kind = "replay"

    def __init__(self, uri: str, path: str | os.PathLike[str], *, realtime: bool = False,
                 loop: bool = False, seek_s: float = 0.0, speed: float = 1.0) -> None:
        super().__init__(uri)
        self.path = Path(path)
        self.realtime = realtime
        self.loop = loop
        self.seek_s = seek_s
        self.speed = speed
        self._iterators: list[Generator[Frame, None, None]] = []

    def _open(self) -> None:
        if not _is_number(self.speed) or not 0 < float(self.speed) < math.inf:
            raise InvalidOption(f"speed={self.speed!r}; use a finite number > 0 "
                                "(1 = recorded pace)")
        if not _is_number(self.seek_s) or not 0 <= float(self.seek_s) < math.inf:
            raise InvalidOption(f"seek_s={self.seek_s!r}; use seconds >= 0 from the first frame")
        if not self.path.exists():
            raise SourceNotFound(f"{self.path}: no such capture file (from {self.uri!r}); "
                                 "record one with 'edge-app record --source URI --out FILE.mcap'")
        CaptureReader(self.path).check()

    def _frames(self) -> Iterator[Frame]:
        it = self._iterate()
        self._iterators.append(it)
        return it

    def _close(self) -> None:
        for it in self._iterators:
            it.close()
        self._iterators.clear()

    def _iterate(self) -> Generator[Frame, None, None]:
        reader = CaptureReader(self.path)
        pacer = Pacer(float(self.speed)) if self.realtime else None
        seek_ns = round(float(self.seek_s) * 1e9)
        shift_t = shift_seq = 0
        first_pass = True
        while True:
            n = 0
            t_first = t_last = s_first = s_last = 0
            for frame in reader.frames(warn=first_pass):
                if n == 0:
                    t_first, s_first = frame.t_ns, frame.seq
                t_last, s_last = frame.t_ns, frame.seq
                n += 1
                if first_pass and frame.t_ns < t_first + seek_ns:
                    continue
                if shift_t or shift_seq:
                    frame = dataclasses.replace(frame, t_ns=frame.t_ns + shift_t,
                                                seq=frame.seq + shift_seq)
                if pacer is not None:
                    pacer.wait(frame.t_ns)
                yield frame
            if not self.loop or n == 0:
                return
            period = (t_last - t_first) // (n - 1) if n > 1 else _DEFAULT_PERIOD_NS
            shift_t += t_last - t_first + period
            shift_seq += s_last - s_first + 1  # the frame count when seq has no gaps
            first_pass = False


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def open_replay(uri: str, rest: str, realtime: bool = False, loop: bool = False,
                seek_s: float = 0.0, speed: float = 1.0) -> ReplaySource:
    """Factory for ``replay:PATH`` (or a bare ``PATH.mcap``); returns an unopened source."""
    if not rest:
        raise SourceNotFound(f"{uri!r} names no file; use replay:PATH.mcap")
    return ReplaySource(uri, rest, realtime=realtime, loop=loop, seek_s=seek_s, speed=speed)
