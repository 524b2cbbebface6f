"""``edge-app capture concat``: captures one after another as one capture, time running on.

Each input (or the list of inputs, ``times`` over) continues after the previous one's last
frame: its device times are shifted so that its first frame comes one frame period (the previous
input's mean frame spacing; 1/30 s for an input of one frame) after the previous last frame, its
host times (t_host_ns) and log times (wall clock) the same way, and its frame numbers so that
its first seq is the previous last seq + 1 (gaps inside an input are kept). The first input
keeps its log times, unless they are stream times (a capture written before log times were wall
clock: they start near 0), which are moved to ``start_wall_ns`` (default: now). Every channel is
kept: calibration, depth, color, skeletons, detections, events, /frame, and channels of other
tools (payload untouched). Inside the payloads the Foxglove ``timestamp`` of every message (with
the log time), the skeletons' ``t_ns``, the /frame record's seq/t_ns/t_host_ns and the top-level
``t_ns``/``t_start_ns``/``t_end_ns``/
``t_host_ns``/``t_mono_ns``/``seq``/``seq_start``/``seq_end`` of /detections and /events are
shifted; image bytes are copied as they are (no re-compression), and an event ``id`` repeated by
a later pass gets ``#N`` (the pass number) appended so ids stay unique.

The output has today's layout: ``/skeletons/joints`` (an old capture's ``/skeletons``) and the
``/skeletons`` SceneUpdate made from it by the writer (an input's own is not copied), the
calibration repeated once a second. The output has one encoding: the first input's unless
``encoding`` says otherwise; inputs in the other encoding are transcoded (losslessly: the image
bytes stay the same, JSON null joints become NaN). A cut-off input contributes its complete
frames, with one TruncatedCaptureWarning naming it (as replay does); the output is complete.
Metadata records of the inputs other than ``edge_app.capture`` (which is rewritten for the
output, with ``concat_of``) are kept, once each. The output is written to ``OUT.partial`` and
renamed at the end, so a failed concat leaves no half-written OUT.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from drivers.capture import (
    DEFAULT_CHUNK_SIZE,
    METADATA_NAME,
    CaptureWriter,
    EncodedMessage,
)
from drivers.capture_codec import (
    CODED_TOPICS,
    DEFAULT_ENCODING,
    ENCODINGS,
    JSON_SCHEMAS,
    TOPIC_EVENTS,
    TOPIC_FRAME,
    TOPIC_SKELETONS,
    WALL_CLOCK_MIN_NS,
    Encoding,
    Shift,
    dumps,
    retime_coded,
    retime_json,
    role,
)
from drivers.errors import CaptureFormatError, InvalidOption, TruncatedCaptureWarning
from drivers.replay import CaptureReader, CaptureRecords, RawMessage, info

_DEFAULT_PERIOD_NS = 33_333_333  # spacing after an input of one frame (30 fps)
_DECODE_ERRORS = (KeyError, TypeError, ValueError, IndexError, UnicodeDecodeError)


@dataclass(frozen=True)
class ConcatReport:
    """What concat() wrote: frames, segments (inputs × times), encoding, device time span."""

    path: Path
    frames: int
    segments: int
    encoding: Encoding
    t_start_ns: int | None
    t_end_ns: int | None


@dataclass
class _Timeline:
    """Where the output stands: the last device time, log time, host time and seq written, and
    the frame period of the last segment (what the next segment starts after)."""

    start_wall_ns: int | None = None
    t_ns: int | None = None
    log_ns: int = 0
    host_ns: int = 0
    seq: int = 0
    period_ns: int = _DEFAULT_PERIOD_NS
    t_first_ns: int | None = None

    def shift_for(self, index: dict[str, Any], log_ns: int, suffix: str) -> Shift:
        """The shift that puts a segment whose first /frame record is ``index`` (logged at
        log_ns) next."""
        if self.t_ns is None:  # the first segment keeps its times, but stream-time log times
            if log_ns >= WALL_CLOCK_MIN_NS:
                return Shift()
            start = time.time_ns() if self.start_wall_ns is None else self.start_wall_ns
            return Shift(log_ns=start - log_ns)
        return Shift(t_ns=self.t_ns + self.period_ns - int(index["t_ns"]),
                     log_ns=self.log_ns + self.period_ns - log_ns,
                     host_ns=self.host_ns + self.period_ns - int(index["t_host_ns"]),
                     seq=self.seq + 1 - int(index["seq"]), suffix=suffix)


def concat(inputs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *,
           times: int = 1, encoding: Encoding | None = None,
           chunk_size: int = DEFAULT_CHUNK_SIZE, start_wall_ns: int | None = None
           ) -> ConcatReport:
    """Write ``inputs`` (``times`` over) one after another to ``out``; see the module doc."""
    paths = [Path(p) for p in inputs]
    out_path = Path(out)
    if not paths:
        raise InvalidOption("no input captures; name at least one IN.mcap")
    if isinstance(times, bool) or not isinstance(times, int) or times < 1:
        raise InvalidOption(f"times={times!r}; use a whole number >= 1")
    if encoding is not None and encoding not in ENCODINGS:
        raise InvalidOption(f"encoding={encoding!r}; use 'protobuf' or 'json'")
    for p in paths:
        CaptureReader(p).check()  # missing / not a capture: one line before anything is written
        if out_path.exists() and out_path.samefile(p):
            raise InvalidOption(f"--out {out_path} is also an input; write to another file")
    out_encoding = encoding or _encoding_of(paths[0])
    partial = out_path.with_name(out_path.name + ".partial")
    writer = CaptureWriter(partial, chunk_size=chunk_size, encoding=out_encoding)
    timeline = _Timeline(start_wall_ns=start_wall_ns)
    try:
        with writer:
            kept: list[tuple[str, dict[str, str]]] = []
            for segment in range(times * len(paths)):
                path = paths[segment % len(paths)]
                suffix = f"#{segment // len(paths) + 1}" if segment >= len(paths) else ""
                records = CaptureRecords(path)
                n = _append(records, writer, timeline, suffix)
                cut = records.cut_message(n)
                if cut is not None and segment < len(paths):  # once per input, not per pass
                    warnings.warn(TruncatedCaptureWarning(cut), stacklevel=2)
                for item in records.metadata:
                    if item[0] != METADATA_NAME and item not in kept:
                        kept.append(item)
                        writer.add_metadata(*item)
            writer.add_metadata(METADATA_NAME, {
                "concat_of": json.dumps([str(p) for p in paths]), "concat_times": str(times)})
        os.replace(partial, out_path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return ConcatReport(out_path, writer.frames_written, times * len(paths), out_encoding,
                        timeline.t_first_ns, timeline.t_ns)


def _encoding_of(path: Path) -> Encoding:
    found = info(path).get("encoding")
    return found if found in ENCODINGS else DEFAULT_ENCODING


def _append(records: CaptureRecords, writer: CaptureWriter, timeline: _Timeline,
            suffix: str) -> int:
    """Copy one input's messages, shifted, after what ``timeline`` says was written; returns
    its complete frames. A frame's records go out together when its /frame record is read."""
    pending: list[RawMessage] = []
    shift: Shift | None = None
    n = 0
    t_first = t_last = 0
    for m in records:
        if role(m.topic, m.spec.schema_name) == TOPIC_SKELETONS:
            continue  # a SceneUpdate: the writer makes the output's from the joints
        if m.topic != TOPIC_FRAME:
            pending.append(m)
            continue
        index = _frame_index(records.path, m)
        if shift is None:
            shift = timeline.shift_for(index, m.t_ns, suffix)
            t_first = int(index["t_ns"])
        t_last = int(index["t_ns"])
        n += 1
        _write(writer, records.path, [*pending, m], shift, (int(index["seq"]) + shift.seq))
        pending.clear()
        t_out = t_last + shift.t_ns
        timeline.t_first_ns = t_out if timeline.t_first_ns is None else timeline.t_first_ns
        timeline.t_ns = t_out if timeline.t_ns is None else max(timeline.t_ns, t_out)
        timeline.log_ns = max(timeline.log_ns, m.t_ns + shift.log_ns)
        timeline.host_ns = max(timeline.host_ns, int(index["t_host_ns"]) + shift.host_ns)
        timeline.seq = max(timeline.seq, int(index["seq"]) + shift.seq)
    # what follows the last frame: detections and events are kept, the parts of a frame whose
    # /frame record is missing (a cut-off file) are not
    trailing = [m for m in pending if role(m.topic, m.spec.schema_name) not in CODED_TOPICS]
    if trailing:
        if shift is None:  # an input without frames: its messages go after the last frame
            start = timeline.t_ns + timeline.period_ns if timeline.t_ns is not None else None
            log = timeline.log_ns + timeline.period_ns - trailing[0].t_ns
            shift = Shift(t_ns=0 if start is None else start - trailing[0].t_ns,
                          log_ns=0 if start is None else log, suffix=suffix)
        _write(writer, records.path, trailing, shift, None)
    if n:
        timeline.period_ns = (t_last - t_first) // (n - 1) if n > 1 else _DEFAULT_PERIOD_NS
    return n


def _frame_index(path: Path, m: RawMessage) -> dict[str, Any]:
    try:
        index = json.loads(m.data)
        for key in ("t_ns", "t_host_ns", "seq"):
            int(index[key])
    except _DECODE_ERRORS as exc:
        raise CaptureFormatError(f"{path}: a {TOPIC_FRAME} record at log time {m.t_ns} is "
                                 f"malformed ({exc!r}); the file is corrupt") from None
    return dict(index)


def _write(writer: CaptureWriter, path: Path, messages: list[RawMessage], shift: Shift,
           frame_seq: int | None) -> None:
    """Shift and (if needed) transcode ``messages`` into ``writer``'s encoding and write them
    together; frame records get the MCAP sequence of the frame's new seq."""
    encoded: list[EncodedMessage] = []
    for m in messages:
        t = m.t_ns + shift.log_ns
        topic = role(m.topic, m.spec.schema_name)
        if topic not in JSON_SCHEMAS or m.spec.schema_name != JSON_SCHEMAS[topic][0]:
            writer.write_encoded(encoded)  # what came before it, then it, as it is
            encoded = []
            writer.write_foreign(m.topic, m.spec, t, m.data, m.sequence)
            continue
        sequence = m.sequence
        if frame_seq is not None and (topic in CODED_TOPICS or topic == TOPIC_FRAME):
            sequence = frame_seq % 2**32
        try:
            if topic in CODED_TOPICS:
                data = retime_coded(topic, m.data, m.spec.message_encoding, shift,
                                    writer.encoding)
            else:
                data = dumps(retime_json(json.loads(m.data), shift if topic == TOPIC_EVENTS
                                         else replace(shift, suffix="")))
        except _DECODE_ERRORS as exc:
            raise CaptureFormatError(f"{path}: the {m.topic} message at log time {m.t_ns} is "
                                     f"malformed ({exc!r}); the file is corrupt") from None
        encoded.append(EncodedMessage(topic, t, data, sequence))
    writer.write_encoded(encoded)
