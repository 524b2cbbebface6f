"""What an ``.oni`` recording says about itself, read from its own records.

OpenNI2's file driver exposes only some of the properties a recording carries: an OpenNI 1.x
recording's depth node stores ``AlternativeViewPoint`` (1: the depth was registered to the image
viewpoint when recorded), which OpenNI2 maps to no property, so the registration of such a file is
unknown to OpenNI2 (``Device.getProperty(5) failed``). This module reads the records before the
first frame: nodes (name, type) and their integer and string properties.

The layout (little-endian): a 24-byte header (``NI10``, version u8 major, u8 minor, u16
maintenance, u32 build, u64 max timestamp, u32 max node id), then records: u32 magic ``NIR\\0``,
u32 type, u32 node id, u32 fields size (header included), u32 payload size, then the undo position
(u64; u32 in files older than version 1.0.1) and the fields. A node-added record's fields start
with the node name, then its u32 type; a property record's with the property name, then u32 size
and the value. A name is u32 length (with the NUL) and the bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

_HEADER = struct.Struct("<4sBBHIQI")
_RECORD = struct.Struct("<4sIIII")
_MAGIC = b"NIR\x00"
_NODE_ADDED = (0x02, 0x0C, 0x0D)
_INT_PROPERTY, _STRING_PROPERTY, _NEW_DATA, _END = 0x03, 0x05, 0x0A, 0x0B
NODE_DEVICE, NODE_DEPTH, NODE_IMAGE = 1, 2, 3  # XnProductionNodeType
_MAX_HEADER_BYTES = 16 * 2**20  # property records come before the frames; stop looking here


@dataclass(frozen=True)
class OniNode:
    """One node of a recording: name (``Depth1``), type (NODE_*), its last recorded values."""

    name: str
    node_type: int
    ints: dict[str, int] = field(default_factory=dict)
    strings: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class OniFileInfo:
    """The nodes of a recording, in file order (empty when the file is not in this format)."""

    version: tuple[int, int, int, int]
    nodes: tuple[OniNode, ...]

    def first(self, node_type: int) -> OniNode | None:
        return next((n for n in self.nodes if n.node_type == node_type), None)


def read_info(path: str | Path) -> OniFileInfo:
    """The nodes and properties recorded before the first frame of ``path``. A file that is
    not in the layout above, or is cut short, gives what was read up to there (OpenNI2 itself
    decides whether the file plays)."""
    with open(path, "rb") as fh:
        data = fh.read(_MAX_HEADER_BYTES)
    if len(data) < _HEADER.size or data[:2] != b"NI":
        return OniFileInfo((0, 0, 0, 0), ())
    _, major, minor, maintenance, build, _, _ = _HEADER.unpack_from(data)
    version = (major, minor, maintenance, build)
    head = _RECORD.size + (4 if (major, minor, maintenance) < (1, 0, 1) else 8)
    names: dict[int, tuple[str, int]] = {}
    ints: dict[int, dict[str, int]] = {}
    strings: dict[int, dict[str, str]] = {}
    off = _HEADER.size
    while off + head <= len(data):
        magic, rtype, node_id, fields_size, payload_size = _RECORD.unpack_from(data, off)
        if magic != _MAGIC or fields_size < head or rtype in (_NEW_DATA, _END):
            break
        name, rest = _name(data[off + head: off + fields_size])
        if name is not None:
            if rtype in _NODE_ADDED and len(rest) >= 4:
                names[node_id] = (name, struct.unpack_from("<I", rest)[0])
            elif rtype == _INT_PROPERTY and len(rest) >= 12:
                ints.setdefault(node_id, {})[name] = struct.unpack_from("<q", rest, 4)[0]
            elif rtype == _STRING_PROPERTY and len(rest) >= 4:
                raw = rest[4: 4 + struct.unpack_from("<I", rest)[0]]
                strings.setdefault(node_id, {})[name] = raw.split(b"\x00", 1)[0].decode("latin-1")
        off += fields_size + payload_size
    nodes = tuple(OniNode(n, t, ints.get(i, {}), strings.get(i, {}))
                  for i, (n, t) in names.items())
    return OniFileInfo(version, nodes)


def _name(fields: bytes) -> tuple[str | None, bytes]:
    if len(fields) < 4:
        return None, b""
    n = struct.unpack_from("<I", fields)[0]
    if n < 1 or 4 + n > len(fields):
        return None, b""
    return fields[4: 3 + n].decode("latin-1"), fields[4 + n:]


def depth_registered(info: OniFileInfo) -> bool | None:
    """True/False when the recording's depth node says whether its depth was registered to the
    image viewpoint (OpenNI 1.x ``AlternativeViewPoint``), None when it says nothing."""
    depth = info.first(NODE_DEPTH)
    if depth is None or "AlternativeViewPoint" not in depth.ints:
        return None
    return depth.ints["AlternativeViewPoint"] != 0


def usb_vendor(info: OniFileInfo) -> str | None:
    """The recording device's USB vendor id (``045e`` for a Kinect v1), from its USBPath."""
    dev = info.first(NODE_DEVICE)
    path = dev.strings.get("USBPath", "") if dev is not None else ""
    vendor = path.split("/", 1)[0].lower()
    return vendor if len(vendor) == 4 else None
