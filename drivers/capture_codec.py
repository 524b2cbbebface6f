"""Message codecs of edge-app captures: the two encodings of the image and skeleton channels.

``protobuf`` (new captures): ``/camera/depth``, ``/camera/color``, ``/camera/calibration`` are
Foxglove's own protobuf messages (foxglove.RawImage, foxglove.CompressedImage,
foxglove.CameraCalibration; the schemas are foxglove-sdk's), ``/skeletons/joints`` is
edge_app.Skeletons (below: packed float32 joints, NaN kept). The raw depth bytes are the
message's ``data`` field, so decoding a frame is a protobuf parse and one copy.

``/skeletons`` is foxglove.SceneUpdate (drivers.capture_scene), protobuf in both encodings: what
Foxglove's 3D panel draws, made from ``/skeletons/joints``. Captures written before it held
edge_app.Skeletons under ``/skeletons``; :func:`role` tells the two apart by schema name.

``json`` (captures written before, and ``--encoding json``): the same fields as JSON with JSON
schemas, images base64 in ``data``, Foxglove time ``{sec, nsec}``, non-finite floats as null.

``/frame``, ``/detections`` and ``/events`` are JSON in both, with JSON schemas that have a title
(the registered schema name, also used by the live view). In memory a message of an image or
skeleton channel is the protobuf message of its schema, whatever its encoding in the file, so
transcoding and retiming (``edge-app capture concat``) go through one set of fields.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from drivers.types import Intrinsics, Skeleton

Encoding = Literal["protobuf", "json"]
ENCODINGS: Final[tuple[Encoding, ...]] = ("protobuf", "json")
DEFAULT_ENCODING: Final[Encoding] = "protobuf"

TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_DEPTH = "/camera/depth"
TOPIC_COLOR = "/camera/color"
TOPIC_SKELETONS = "/skeletons"  # foxglove.SceneUpdate (before: edge_app.Skeletons)
TOPIC_JOINTS = "/skeletons/joints"  # edge_app.Skeletons: what replay reads
TOPIC_FRAME = "/frame"
TOPIC_DETECTIONS = "/detections"
TOPIC_EVENTS = "/events"

FRAME_ID = "camera_optical"  # REP 103 optical frame: x right, y down, z forward
#: topics whose message encoding is the capture's encoding; the others are always JSON
CODED_TOPICS: Final = (TOPIC_CALIBRATION, TOPIC_DEPTH, TOPIC_COLOR, TOPIC_JOINTS)
SKELETONS_SCHEMA: Final = "edge_app.Skeletons"
SCENE_SCHEMA: Final = "foxglove.SceneUpdate"
_SCHEMA_NAMES: Final = {TOPIC_CALIBRATION: "foxglove.CameraCalibration",
                        TOPIC_DEPTH: "foxglove.RawImage", TOPIC_COLOR: "foxglove.CompressedImage",
                        TOPIC_JOINTS: SKELETONS_SCHEMA}
#: one second of log time between two /camera/calibration messages at most
CALIBRATION_PERIOD_NS: Final = 1_000_000_000
#: log times below this (2001-09-09) are stream times of a capture written before log times
#: were wall-clock, not wall-clock times
WALL_CLOCK_MIN_NS: Final = 1_000_000_000 * 1_000_000_000

_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_NUMBERS = {"type": "array", "items": {"type": "number"}}

JSON_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    TOPIC_CALIBRATION: ("foxglove.CameraCalibration", {
        "title": "foxglove.CameraCalibration", "type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "width": {"type": "integer"}, "height": {"type": "integer"},
            "distortion_model": {"type": "string"}, "D": _NUMBERS,
            "K": {**_NUMBERS, "minItems": 9, "maxItems": 9},
            "R": {**_NUMBERS, "minItems": 9, "maxItems": 9},
            "P": {**_NUMBERS, "minItems": 12, "maxItems": 12}}}),
    TOPIC_DEPTH: ("foxglove.RawImage", {
        "title": "foxglove.RawImage", "type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "width": {"type": "integer"}, "height": {"type": "integer"},
            "encoding": {"type": "string"}, "step": {"type": "integer"},
            "data": {"type": "string", "contentEncoding": "base64"}}}),
    TOPIC_COLOR: ("foxglove.CompressedImage", {
        "title": "foxglove.CompressedImage", "type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"}}}),
    TOPIC_JOINTS: (SKELETONS_SCHEMA, {
        "title": SKELETONS_SCHEMA, "type": "object", "properties": {
            "timestamp": _TIME, "t_ns": {"type": "integer"}, "frame_id": {"type": "string"},
            "skeletons": {"type": "array", "items": {"type": "object", "properties": {
                "track_id": {"type": "integer"}, "joint_set": {"type": "string"},
                "joints_m": {"type": "array", "items": {
                    "type": "array", "items": {"type": ["number", "null"]}}},
                "confidence": {"type": "array", "items": {"type": ["number", "null"]}}}}}}}),
    TOPIC_FRAME: ("edge_app.FrameIndex", {
        "title": "edge_app.FrameIndex", "type": "object", "properties": {
            "timestamp": _TIME, "seq": {"type": "integer"}, "t_ns": {"type": "integer"},
            "t_host_ns": {"type": "integer"}, "device_id": {"type": "string"},
            "source_kind": {"type": "string"}, "depth_registered": {"type": "boolean"},
            "channels": {"type": "array", "items": {"type": "string"}},
            "intrinsics": {"type": "boolean"},
            "meta": {"type": "object", "additionalProperties": {"type": "string"}}}}),
    TOPIC_DETECTIONS: ("edge_app.Detections", {
        "title": "edge_app.Detections", "type": "object", "properties": {
            "t_ns": {"type": "integer"}, "seq": {"type": "integer"},
            "objects": {"type": "array", "items": {"type": "object", "properties": {
                "label": {"type": "string"}, "score": {"type": "number"},
                "box": {**_NUMBERS, "minItems": 4, "maxItems": 4},
                "position_m": {**_NUMBERS, "minItems": 3, "maxItems": 3},
                "held_as": {"type": "string"}}}}}}),
    TOPIC_EVENTS: ("edge_app.Event", {
        "title": "edge_app.Event", "type": "object", "properties": {
            "schema": {"type": "string"}, "id": {"type": "string"}, "type": {"type": "string"},
            "t_wall": {"type": "string"}, "t_mono_ns": {"type": "integer"},
            "source": {"type": "string"}, "device_id": {"type": "string"},
            **{k: {"type": ["integer", "null"]} for k in (
                "t_start_ns", "t_end_ns", "seq_start", "seq_end", "track_id")},
            **{k: {"type": ["string", "null"]} for k in ("label", "object")},
            "confidence": {"type": ["number", "null"]}, "data": {"type": "object"}}}),
}


@dataclass(frozen=True)
class ChannelSpec:
    """What an MCAP channel of a topic declares: its schema and its message encoding."""

    schema_name: str
    schema_encoding: str  # "jsonschema" or "protobuf" (a FileDescriptorSet)
    schema_data: bytes
    message_encoding: str  # "json" or "protobuf"


def dumps(obj: object) -> bytes:
    """Compact, strict JSON (no NaN/Infinity, which Foxglove and most parsers reject)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def stamp(t_ns: int) -> dict[str, int]:
    """Foxglove time {sec, nsec} of an integer ns time."""
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def role(topic: str, schema_name: str) -> str:
    """What a channel of a capture holds, as the topic it has in today's layout: ``/skeletons``
    of schema edge_app.Skeletons (captures written before the SceneUpdate) is TOPIC_JOINTS."""
    if topic == TOPIC_SKELETONS and schema_name == SKELETONS_SCHEMA:
        return TOPIC_JOINTS
    return topic


def json_schema_spec(topic: str) -> tuple[str, bytes]:
    """(name, JSON schema bytes) of a JSON topic: what its channel registers, here and live."""
    name, schema = JSON_SCHEMAS[topic]
    return name, dumps(schema)


def channel_spec(topic: str, encoding: Encoding) -> ChannelSpec:
    """The channel of ``topic`` in a capture of ``encoding``."""
    if topic == TOPIC_SKELETONS:
        from foxglove.messages import SceneUpdate

        sdk = SceneUpdate.get_schema()
        return ChannelSpec(sdk.name, sdk.encoding, bytes(sdk.data), "protobuf")
    if encoding == "protobuf" and topic in CODED_TOPICS:
        return ChannelSpec(_SCHEMA_NAMES[topic], "protobuf", _protos().schema_data[topic],
                           "protobuf")
    name, schema = JSON_SCHEMAS[topic]
    return ChannelSpec(name, "jsonschema", dumps(schema), "json")


# --- protobuf classes ---------------------------------------------------------------------------

class _Protos:
    """Message classes of the four coded topics, built once from foxglove-sdk's schemas (the
    FileDescriptorSets it writes into MCAP files) and the edge_app.Skeletons descriptor."""

    def __init__(self) -> None:
        from foxglove.messages import CameraCalibration, CompressedImage, RawImage
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        pool = descriptor_pool.DescriptorPool()
        in_pool: set[str] = set()
        self.schema_data: dict[str, bytes] = {}

        def add(topic: str, fds: Any) -> None:
            for f in fds.file:  # google/protobuf/timestamp.proto comes with every schema
                if f.name not in in_pool:
                    pool.Add(f)
                    in_pool.add(f.name)
            self.schema_data[topic] = fds.SerializeToString()

        timestamp_file = None
        for topic, cls in ((TOPIC_DEPTH, RawImage), (TOPIC_COLOR, CompressedImage),
                           (TOPIC_CALIBRATION, CameraCalibration)):
            fds = descriptor_pb2.FileDescriptorSet.FromString(cls.get_schema().data)
            timestamp_file = timestamp_file or next(
                f for f in fds.file if f.name == "google/protobuf/timestamp.proto")
            add(topic, fds)
        skeletons = descriptor_pb2.FileDescriptorSet()
        skeletons.file.add().CopyFrom(timestamp_file)
        skeletons.file.add().CopyFrom(_skeletons_file(descriptor_pb2))
        add(TOPIC_JOINTS, skeletons)
        self.classes: dict[str, Any] = {
            topic: message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
            for topic, name in _SCHEMA_NAMES.items()}


def _skeletons_file(d: Any) -> Any:
    """edge_app/Skeletons.proto: a frame's skeletons; joints_m is J×3 float32 metres in the
    camera optical frame, row-major, NaN for a joint not tracked; confidence J float32."""
    f = d.FileDescriptorProto(name="edge_app/Skeletons.proto", package="edge_app",
                              syntax="proto3", dependency=["google/protobuf/timestamp.proto"])
    fd = d.FieldDescriptorProto
    one, many = fd.LABEL_OPTIONAL, fd.LABEL_REPEATED
    s = f.message_type.add(name="Skeleton")
    s.field.add(name="track_id", number=1, type=fd.TYPE_INT64, label=one)
    s.field.add(name="joint_set", number=2, type=fd.TYPE_STRING, label=one)
    s.field.add(name="joints_m", number=3, type=fd.TYPE_FLOAT, label=many)
    s.field.add(name="confidence", number=4, type=fd.TYPE_FLOAT, label=many)
    m = f.message_type.add(name="Skeletons")
    m.field.add(name="timestamp", number=1, type=fd.TYPE_MESSAGE, label=one,
                type_name=".google.protobuf.Timestamp")
    m.field.add(name="t_ns", number=2, type=fd.TYPE_UINT64, label=one)
    m.field.add(name="frame_id", number=3, type=fd.TYPE_STRING, label=one)
    m.field.add(name="skeletons", number=4, type=fd.TYPE_MESSAGE, label=many,
                type_name=".edge_app.Skeleton")
    return f


_PROTOS: _Protos | None = None


def _protos() -> _Protos:
    global _PROTOS
    if _PROTOS is None:
        _PROTOS = _Protos()
    return _PROTOS


def new_message(topic: str) -> Any:
    """An empty protobuf message of a coded topic."""
    return _protos().classes[topic]()


def _set_time(msg: Any, t_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(int(t_ns), 1_000_000_000)


def message_time(msg: Any) -> int:
    """The ``timestamp`` of a coded message, integer ns."""
    return int(msg.timestamp.seconds) * 1_000_000_000 + int(msg.timestamp.nanos)


# --- Frame parts → messages ---------------------------------------------------------------------

def depth_message(depth_mm: npt.NDArray[np.uint16], t_ns: int) -> Any:
    """foxglove.RawImage "16UC1" of uint16 (H, W) millimetres (little-endian rows)."""
    h, w = depth_mm.shape
    msg = new_message(TOPIC_DEPTH)
    _set_time(msg, t_ns)
    msg.frame_id, msg.width, msg.height, msg.encoding, msg.step = FRAME_ID, w, h, "16UC1", 2 * w
    msg.data = np.ascontiguousarray(depth_mm, dtype="<u2").tobytes()
    return msg


def color_message(data: bytes, image_format: str, t_ns: int) -> Any:
    """foxglove.CompressedImage of already compressed image bytes ("png" or "jpeg")."""
    msg = new_message(TOPIC_COLOR)
    _set_time(msg, t_ns)
    msg.frame_id, msg.format, msg.data = FRAME_ID, image_format, data
    return msg


def calibration_message(k: Intrinsics, t_ns: int) -> Any:
    """foxglove.CameraCalibration of pinhole intrinsics (monocular: R = I, P = [K | 0])."""
    fx, fy, cx, cy = float(k.fx), float(k.fy), float(k.cx), float(k.cy)
    msg = new_message(TOPIC_CALIBRATION)
    _set_time(msg, t_ns)
    msg.frame_id, msg.width, msg.height = FRAME_ID, int(k.width), int(k.height)
    msg.distortion_model = k.distortion_model
    msg.D.extend(float(d) for d in k.distortion)
    msg.K.extend([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
    msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    msg.P.extend([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    return msg


def skeletons_message(skeletons: tuple[Skeleton, ...], t_ns: int, log_ns: int) -> Any:
    """edge_app.Skeletons: joints float32 (exact), NaN for a joint not tracked; t_ns the stream
    time, the timestamp log_ns."""
    msg = new_message(TOPIC_JOINTS)
    _set_time(msg, log_ns)
    msg.t_ns, msg.frame_id = int(t_ns), FRAME_ID
    for s in skeletons:
        m = msg.skeletons.add()
        m.track_id, m.joint_set = int(s.track_id), s.joint_set
        m.joints_m.extend(np.asarray(s.joints_m, dtype=np.float32).reshape(-1).tolist())
        m.confidence.extend(np.asarray(s.confidence, dtype=np.float32).reshape(-1).tolist())
    return msg


# --- messages → Frame parts ---------------------------------------------------------------------

def depth_of(msg: Any) -> npt.NDArray[np.uint16]:
    """uint16 (H, W) millimetres of a "16UC1" RawImage (a writable array)."""
    if msg.encoding != "16UC1":
        raise ValueError(f"depth encoding {msg.encoding!r}, expected '16UC1'")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    rows = np.frombuffer(bytearray(msg.data), dtype="<u2").reshape(h, step // 2)
    return rows[:, :w].astype(np.uint16, copy=False)


def color_of(msg: Any) -> npt.NDArray[np.uint8]:
    """uint8 (H, W, 3) BGR of a CompressedImage (OpenCV decodes PNG and JPEG)."""
    import cv2  # only readers of color import OpenCV

    flag = cv2.IMREAD_UNCHANGED if msg.format == "png" else cv2.IMREAD_COLOR
    img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), flag)
    if img is None:
        raise ValueError(f"OpenCV could not decode the {msg.format!r} color image")
    return np.asarray(img, dtype=np.uint8)


def intrinsics_of(msg: Any) -> Intrinsics:
    k = msg.K
    return Intrinsics(fx=k[0], fy=k[4], cx=k[2], cy=k[5], width=int(msg.width),
                      height=int(msg.height), distortion=tuple(msg.D),
                      distortion_model=str(msg.distortion_model))


def skeletons_of(msg: Any) -> tuple[Skeleton, ...]:
    out = []
    for s in msg.skeletons:
        joints = np.array(s.joints_m, dtype=np.float32)
        if joints.size % 3:
            raise ValueError(f"skeleton {s.track_id}: {joints.size} joint values, not J×3")
        out.append(Skeleton(track_id=int(s.track_id), joint_set=str(s.joint_set),
                            joints_m=joints.reshape(-1, 3),
                            confidence=np.array(s.confidence, dtype=np.float32)))
    return tuple(out)


# --- bytes ↔ messages in either encoding --------------------------------------------------------

def parse(topic: str, data: bytes, encoding: str) -> Any:
    """The protobuf message of a coded topic's record, from ``encoding`` ("protobuf" or
    "json"). Raises ValueError (also for protobuf's DecodeError), KeyError or TypeError."""
    if encoding == "protobuf":
        from google.protobuf.message import DecodeError

        try:
            return _protos().classes[topic].FromString(data)
        except DecodeError as exc:
            raise ValueError(f"not a {_SCHEMA_NAMES[topic]} protobuf message ({exc})") from None
    if encoding != "json":
        raise ValueError(f"message encoding {encoding!r}; expected 'protobuf' or 'json'")
    return _FROM_JSON[topic](json.loads(data))


def json_form(topic: str, data: bytes, encoding: str) -> Any:
    """A coded topic's record as the JSON object a JSON capture holds for it."""
    if encoding == "json":
        return json.loads(data)
    return _TO_JSON[topic](parse(topic, data, encoding))


def serialize(topic: str, msg: Any, encoding: Encoding) -> bytes:
    """A coded topic's message as record bytes in ``encoding``."""
    if encoding == "protobuf":
        return bytes(msg.SerializeToString())
    return dumps(_TO_JSON[topic](msg))


def _time_from_json(msg: Any, obj: dict[str, Any]) -> None:
    t = obj["timestamp"]
    msg.timestamp.seconds, msg.timestamp.nanos = int(t["sec"]), int(t["nsec"])


def _time_to_json(msg: Any) -> dict[str, int]:
    return {"sec": int(msg.timestamp.seconds), "nsec": int(msg.timestamp.nanos)}


def _depth_from_json(obj: dict[str, Any]) -> Any:
    msg = new_message(TOPIC_DEPTH)
    _time_from_json(msg, obj)
    msg.frame_id = str(obj.get("frame_id", ""))
    msg.width, msg.height, msg.step = int(obj["width"]), int(obj["height"]), int(obj["step"])
    msg.encoding = str(obj["encoding"])
    msg.data = base64.b64decode(obj["data"], validate=True)
    return msg


def _depth_to_json(msg: Any) -> dict[str, Any]:
    return {"timestamp": _time_to_json(msg), "frame_id": msg.frame_id, "width": msg.width,
            "height": msg.height, "encoding": msg.encoding, "step": msg.step,
            "data": base64.b64encode(msg.data).decode("ascii")}


def _color_from_json(obj: dict[str, Any]) -> Any:
    msg = new_message(TOPIC_COLOR)
    _time_from_json(msg, obj)
    msg.frame_id, msg.format = str(obj.get("frame_id", "")), str(obj.get("format", ""))
    msg.data = base64.b64decode(obj["data"], validate=True)
    return msg


def _color_to_json(msg: Any) -> dict[str, Any]:
    return {"timestamp": _time_to_json(msg), "frame_id": msg.frame_id, "format": msg.format,
            "data": base64.b64encode(msg.data).decode("ascii")}


def _calibration_from_json(obj: dict[str, Any]) -> Any:
    msg = new_message(TOPIC_CALIBRATION)
    _time_from_json(msg, obj)
    msg.frame_id = str(obj.get("frame_id", ""))
    msg.width, msg.height = int(obj["width"]), int(obj["height"])
    msg.distortion_model = str(obj["distortion_model"])
    for name in ("D", "K", "R", "P"):
        getattr(msg, name).extend(float(v) for v in obj.get(name, ()))
    if len(msg.K) != 9:
        raise ValueError(f"K has {len(msg.K)} values, expected 9")
    return msg


def _calibration_to_json(msg: Any) -> dict[str, Any]:
    return {"timestamp": _time_to_json(msg), "frame_id": msg.frame_id, "width": msg.width,
            "height": msg.height, "distortion_model": msg.distortion_model,
            "D": list(msg.D), "K": list(msg.K), "R": list(msg.R), "P": list(msg.P)}


def _nan_for_null(values: list[Any]) -> list[float]:
    return [math.nan if v is None else float(v) for v in values]


def _null_for_nonfinite(values: list[float]) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in values]


def _skeletons_from_json(obj: dict[str, Any]) -> Any:
    msg = new_message(TOPIC_JOINTS)
    _time_from_json(msg, obj)
    msg.t_ns, msg.frame_id = int(obj["t_ns"]), str(obj.get("frame_id", ""))
    for s in obj["skeletons"]:
        m = msg.skeletons.add()
        m.track_id, m.joint_set = int(s["track_id"]), str(s["joint_set"])
        for row in s["joints_m"]:
            if len(row) != 3:
                raise ValueError(f"a joint of skeleton {m.track_id} has {len(row)} values, not 3")
            m.joints_m.extend(_nan_for_null(row))
        m.confidence.extend(_nan_for_null(s["confidence"]))
    return msg


def _skeletons_to_json(msg: Any) -> dict[str, Any]:
    skeletons = []
    for s in msg.skeletons:
        joints = np.array(s.joints_m, dtype=np.float32).reshape(-1, 3).tolist()
        conf = np.array(s.confidence, dtype=np.float32).tolist()
        skeletons.append({"track_id": int(s.track_id), "joint_set": s.joint_set,
                          "joints_m": [_null_for_nonfinite(row) for row in joints],
                          "confidence": _null_for_nonfinite(conf)})
    return {"timestamp": _time_to_json(msg), "t_ns": int(msg.t_ns), "frame_id": msg.frame_id,
            "skeletons": skeletons}


_FROM_JSON = {TOPIC_DEPTH: _depth_from_json, TOPIC_COLOR: _color_from_json,
              TOPIC_CALIBRATION: _calibration_from_json, TOPIC_JOINTS: _skeletons_from_json}
_TO_JSON = {TOPIC_DEPTH: _depth_to_json, TOPIC_COLOR: _color_to_json,
            TOPIC_CALIBRATION: _calibration_to_json, TOPIC_JOINTS: _skeletons_to_json}


# --- retiming (capture concat) ------------------------------------------------------------------

@dataclass(frozen=True)
class Shift:
    """What is added to one input's times and frame numbers when it is appended to another.

    t_ns: device (stream) time (t_ns, t_start_ns/t_end_ns); log_ns: log times and the Foxglove
    ``timestamp`` of the messages (wall clock in today's captures); host_ns: host monotonic time
    (t_host_ns, t_mono_ns); seq: frame numbers (seq, seq_start/seq_end); suffix: appended to
    event ids so that a repeated pass does not repeat an id ('' for the first pass)."""

    t_ns: int = 0
    log_ns: int = 0
    host_ns: int = 0
    seq: int = 0
    suffix: str = ""


def retime_coded(topic: str, data: bytes, encoding: str, shift: Shift,
                 out_encoding: Encoding) -> bytes:
    """A coded topic's record with its timestamp (and t_ns) shifted, in ``out_encoding``; the
    image bytes are carried over unchanged."""
    if encoding == out_encoding == "json":  # no detour through protobuf (and base64)
        obj = json.loads(data)
        t = obj["timestamp"]
        obj["timestamp"] = stamp(int(t["sec"]) * 1_000_000_000 + int(t["nsec"]) + shift.log_ns)
        if topic == TOPIC_JOINTS:
            obj["t_ns"] = int(obj["t_ns"]) + shift.t_ns
        return dumps(obj)
    msg = parse(topic, data, encoding)
    _set_time(msg, message_time(msg) + shift.log_ns)
    if topic == TOPIC_JOINTS:
        msg.t_ns = int(msg.t_ns) + shift.t_ns
    return serialize(topic, msg, out_encoding)


_DEVICE_TIMES: Final = ("t_ns", "t_start_ns", "t_end_ns")
_HOST_TIMES: Final = ("t_host_ns", "t_mono_ns")
_SEQS: Final = ("seq", "seq_start", "seq_end")


def retime_json(obj: dict[str, Any], shift: Shift) -> dict[str, Any]:
    """A /frame, /detections or /events object with its top-level times, frame numbers and
    Foxglove ``timestamp`` (by shift.log_ns) shifted (integer fields only) and its ``id``
    suffixed."""
    out = dict(obj)
    for keys, delta in ((_DEVICE_TIMES, shift.t_ns), (_HOST_TIMES, shift.host_ns),
                        (_SEQS, shift.seq)):
        for key in keys:
            value = out.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                out[key] = value + delta
    t = out.get("timestamp")
    if isinstance(t, dict) and isinstance(t.get("sec"), int) and isinstance(t.get("nsec"), int):
        out["timestamp"] = stamp(t["sec"] * 1_000_000_000 + t["nsec"] + shift.log_ns)
    if shift.suffix and isinstance(out.get("id"), str):
        out["id"] = out["id"] + shift.suffix
    return out
