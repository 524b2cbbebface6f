"""The calibration file: one JSON file per device serial, schema ``edge-app-calibration/1``.

Frames (metres):

* ``camera``: the optical frame of the image the depth is registered to (REP 103 optical:
  x right, y down, z forward), the frame of ``Frame.depth_mm`` back-projected with the intrinsics.
* ``base``: the robot base frame (REP 103 body: x forward, y left, z up), origin on the floor
  under the robot's reference point, so ``z`` is height above the floor.

``T_base_camera`` (4x4 float64) maps camera-frame points to the base frame:
``p_base = R @ p_camera + t``. Zones are axis-aligned boxes in the frame they name.

File layout (keys; every number finite, JSON has no NaN)::

    {
      "schema": "edge-app-calibration/1",
      "device_serial": "OAK-1844301011B5E01300",
      "created": "2026-12-12T19:40:00+00:00",      # ISO 8601 (a date alone is accepted)
      "tool_version": "edge-app 0.1.0",
      "intrinsics": {"fx": .., "fy": .., "cx": .., "cy": .., "width": 640, "height": 480,
                     "distortion": [k1, k2, p1, p2, k3], "distortion_model": "plumb_bob"},
      "T_base_camera": [[r00, r01, r02, tx], [..], [..], [0, 0, 0, 1]],
      "aruco_dictionary": "DICT_4X4_50",
      "contact_distance_m": 0.10,
      "zones": [{"name": "fridge_door", "min_m": [x, y, z], "max_m": [x, y, z],
                 "frame": "base"}],
      "tagged_objects": [{"marker_id": 7, "name": "pill_box", "size_m": 0.04}],
      "quality": {"reprojection_rms_px": .., "plane_rms_m": .., "inlier_ratio": .., ...}
    }

``quality`` is a flat object of finite numbers, strings or booleans; the tool writes at least
``reprojection_rms_px``, ``plane_rms_m`` and ``inlier_ratio`` (see calibration/README.md).

``load(path, expect_serial=...)`` validates all of this and raises ``CalibrationError`` leaves whose
message names the file, the key and the way out; ``save`` writes atomically (temp file + rename).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import date, datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import (
    CalibrationError,
    CalibrationFileError,
    CalibrationNotFound,
    DeviceMismatch,
    SchemaVersionError,
)
from drivers.types import Intrinsics

SCHEMA = "edge-app-calibration/1"
SCHEMA_FAMILY = "edge-app-calibration/"
FRAMES = ("base", "camera")
QualityValue = float | int | str | bool

__all__ = [
    "FRAMES",
    "SCHEMA",
    "Calibration",
    "CalibrationError",
    "TaggedObject",
    "Zone",
    "from_dict",
    "load",
    "save",
    "to_dict",
]

_REDO = "re-run 'edge-calibrate --source URI --out FILE' for this camera"
_ROTATION_TOL = 1e-6


@dataclass(frozen=True)
class Zone:
    """An axis-aligned box (metres) in ``frame`` ("base" or "camera"); min_m <= max_m per axis."""

    name: str
    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    frame: str = "base"

    def contains(self, points_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Which of ``points_m`` (N, 3), given in this zone's own frame, lie inside (bounds
        included). Use ``Calibration.points_in_zone`` for camera-frame points."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        return np.all((p >= lo) & (p <= hi), axis=1)

    def corners(self) -> npt.NDArray[np.float64]:
        """The 8 corners (8, 3) in the zone's frame; bit i of the row index picks max on axis i."""
        lo, hi = np.asarray(self.min_m, dtype=np.float64), np.asarray(self.max_m, dtype=np.float64)
        return np.array([[hi[a] if (i >> a) & 1 else lo[a] for a in range(3)] for i in range(8)])

    @property
    def center_m(self) -> tuple[float, float, float]:
        c = (np.asarray(self.min_m) + np.asarray(self.max_m)) / 2.0
        return (float(c[0]), float(c[1]), float(c[2]))


@dataclass(frozen=True)
class TaggedObject:
    """An object carrying ArUco marker ``marker_id`` (of ``Calibration.aruco_dictionary``);
    size_m is the marker's black square side, needed to estimate its pose."""

    marker_id: int
    name: str
    size_m: float


@dataclass(frozen=True, eq=False)
class Calibration:
    """One device's calibration; see the module docstring for frames and the file layout.

    T_base_camera: float64 (4, 4), camera optical frame → robot base frame.
    """

    device_serial: str
    intrinsics: Intrinsics
    T_base_camera: npt.NDArray[np.float64]
    zones: tuple[Zone, ...] = ()
    tagged_objects: tuple[TaggedObject, ...] = ()
    aruco_dictionary: str = "DICT_4X4_50"
    contact_distance_m: float = 0.10
    quality: dict[str, QualityValue] = field(default_factory=dict)
    created: str = ""
    tool_version: str = ""

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        return (to_dict(self) == to_dict(other))

    __hash__ = None  # type: ignore[assignment]

    # -- frames -------------------------------------------------------------------------------
    @property
    def T_camera_base(self) -> npt.NDArray[np.float64]:
        """Inverse of T_base_camera (base frame → camera optical frame)."""
        t = np.asarray(self.T_base_camera, dtype=np.float64)
        inv = np.eye(4)
        inv[:3, :3] = t[:3, :3].T
        inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
        return inv

    def camera_to_base(self, points_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Camera-frame points (..., 3) in metres → base frame (..., 3)."""
        return _apply(np.asarray(self.T_base_camera, dtype=np.float64), points_m)

    def base_to_camera(self, points_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Base-frame points (..., 3) in metres → camera frame (..., 3)."""
        return _apply(self.T_camera_base, points_m)

    @property
    def up_camera(self) -> npt.NDArray[np.float64]:
        """Up (3,), the base frame's +z, in the camera optical frame (level: (0, -1, 0))."""
        return np.asarray(self.T_base_camera, dtype=np.float64)[2, :3].copy()

    @property
    def camera_height_m(self) -> float:
        """Height of the camera's optical centre above the floor (base z)."""
        return float(np.asarray(self.T_base_camera)[2, 3])

    # -- zones and tags -----------------------------------------------------------------------
    def zone(self, name: str) -> Zone:
        for z in self.zones:
            if z.name == name:
                return z
        raise KeyError(f"no zone {name!r} in the calibration of {self.device_serial!r}; "
                       f"zones: {', '.join(z.name for z in self.zones) or 'none'}")

    def zone_corners_camera(self, zone: Zone) -> npt.NDArray[np.float64]:
        """The zone's 8 corners (8, 3) in the camera frame (for drawing it into an image)."""
        c = zone.corners()
        return self.base_to_camera(c) if zone.frame == "base" else c

def _apply(t: npt.NDArray[np.float64], points_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    p = np.asarray(points_m, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points have shape {p.shape}; expected (..., 3) metres")
    out: npt.NDArray[np.float64] = p @ t[:3, :3].T + t[:3, 3]
    return out


# -- (de)serialisation ------------------------------------------------------------------------
def to_dict(cal: Calibration) -> dict[str, Any]:
    """The JSON object of a calibration (plain Python types)."""
    k = cal.intrinsics
    return {
        "schema": SCHEMA,
        "device_serial": cal.device_serial,
        "created": cal.created,
        "tool_version": cal.tool_version,
        "intrinsics": {"fx": float(k.fx), "fy": float(k.fy), "cx": float(k.cx),
                       "cy": float(k.cy), "width": int(k.width), "height": int(k.height),
                       "distortion": [float(d) for d in k.distortion],
                       "distortion_model": k.distortion_model},
        "T_base_camera": np.asarray(cal.T_base_camera, dtype=np.float64).tolist(),
        "aruco_dictionary": cal.aruco_dictionary,
        "contact_distance_m": float(cal.contact_distance_m),
        "zones": [{"name": z.name, "min_m": [float(v) for v in z.min_m],
                   "max_m": [float(v) for v in z.max_m], "frame": z.frame} for z in cal.zones],
        "tagged_objects": [{"marker_id": int(t.marker_id), "name": t.name,
                            "size_m": float(t.size_m)} for t in cal.tagged_objects],
        "quality": {str(key): _plain(v) for key, v in cal.quality.items()},
    }


def _plain(v: Any) -> QualityValue:
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v)
    return str(v)


class _Reader:
    """Typed access to one JSON object that raises CalibrationFileError naming file and key."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, key: str, problem: str, way_out: str = _REDO) -> CalibrationFileError:
        return CalibrationFileError(f"{self.where}: {key} {problem}; {way_out}")

    def get(self, obj: Mapping[str, Any], key: str, path: str) -> Any:
        if not isinstance(obj, Mapping):
            raise self.fail(path, f"is a {type(obj).__name__}, expected an object")
        if key not in obj:
            raise self.fail(f"{path}.{key}".lstrip("."), "is missing")
        return obj[key]

    def num(self, obj: Mapping[str, Any], key: str, path: str = "", *,
            positive: bool = False) -> float:
        v = self.get(obj, key, path)
        return self.as_num(v, f"{path}.{key}".lstrip("."), positive=positive)

    def as_num(self, v: Any, name: str, *, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.fail(name, f"= {v!r} is not a number")
        if not math.isfinite(v):
            raise self.fail(name, f"= {v!r} is not finite")
        if positive and v <= 0:
            raise self.fail(name, f"= {v!r} must be > 0")
        return float(v)

    def int_(self, obj: Mapping[str, Any], key: str, path: str = "", *,
             positive: bool = False) -> int:
        v = self.get(obj, key, path)
        name = f"{path}.{key}".lstrip(".")
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(name, f"= {v!r} is not an integer")
        if positive and v <= 0:
            raise self.fail(name, f"= {v!r} must be > 0")
        return v

    def str_(self, obj: Mapping[str, Any], key: str, path: str = "", *,
             nonempty: bool = True) -> str:
        v = self.get(obj, key, path)
        name = f"{path}.{key}".lstrip(".")
        if not isinstance(v, str):
            raise self.fail(name, f"= {v!r} is not a string")
        if nonempty and not v.strip():
            raise self.fail(name, "is empty")
        return v

    def list_(self, obj: Mapping[str, Any], key: str, path: str = "") -> list[Any]:
        v = self.get(obj, key, path)
        if not isinstance(v, list):
            raise self.fail(f"{path}.{key}".lstrip("."), f"= {v!r} is not a list")
        return v

    def vec3(self, obj: Mapping[str, Any], key: str, path: str) -> tuple[float, float, float]:
        v = self.list_(obj, key, path)
        name = f"{path}.{key}"
        if len(v) != 3:
            raise self.fail(name, f"has {len(v)} values, expected 3 (x, y, z metres)")
        a, b, c = (self.as_num(x, f"{name}[{i}]") for i, x in enumerate(v))
        return (a, b, c)


def from_dict(obj: Any, where: str = "<calibration>", expect_serial: str | None = None
              ) -> Calibration:
    """Validate a decoded calibration JSON object (``where`` names it in messages)."""
    r = _Reader(where)
    if not isinstance(obj, Mapping):
        raise r.fail("the file", f"holds a {type(obj).__name__}, not a JSON object")
    schema = r.get(obj, "schema", "")
    if schema != SCHEMA:
        if isinstance(schema, str) and schema.startswith(SCHEMA_FAMILY):
            raise SchemaVersionError(
                f"{where}: schema {schema!r} is not the version this edge-app reads ({SCHEMA!r}); "
                f"{_REDO} (the calibration tool of this version writes {SCHEMA!r})")
        raise SchemaVersionError(f"{where}: schema = {schema!r} is not an edge-app calibration "
                                 f"file (expected {SCHEMA!r}); {_REDO}")
    serial = r.str_(obj, "device_serial")
    if expect_serial is not None and serial != expect_serial:
        raise DeviceMismatch(
            f"{where}: device_serial = {serial!r} but the camera is {expect_serial!r}; pass this "
            f"camera's calibration file, or {_REDO}")
    created = r.str_(obj, "created")
    try:
        datetime.fromisoformat(created)
    except ValueError:
        try:
            date.fromisoformat(created)
        except ValueError:
            raise r.fail("created", f"= {created!r} is not an ISO 8601 date") from None
    tool_version = r.str_(obj, "tool_version")

    ki = r.get(obj, "intrinsics", "")
    distortion = tuple(r.as_num(d, f"intrinsics.distortion[{i}]")
                       for i, d in enumerate(r.list_(ki, "distortion", "intrinsics")))
    if len(distortion) not in (0, 4, 5, 8, 12, 14):
        raise r.fail("intrinsics.distortion", f"has {len(distortion)} coefficients; OpenCV "
                     "takes 0, 4, 5, 8, 12 or 14")
    k = Intrinsics(fx=r.num(ki, "fx", "intrinsics", positive=True),
                   fy=r.num(ki, "fy", "intrinsics", positive=True),
                   cx=r.num(ki, "cx", "intrinsics"), cy=r.num(ki, "cy", "intrinsics"),
                   width=r.int_(ki, "width", "intrinsics", positive=True),
                   height=r.int_(ki, "height", "intrinsics", positive=True),
                   distortion=distortion,
                   distortion_model=r.str_(ki, "distortion_model", "intrinsics"))

    t = _read_transform(r, r.get(obj, "T_base_camera", ""))

    zones = []
    for i, zo in enumerate(r.list_(obj, "zones")):
        p = f"zones[{i}]"
        z = Zone(name=r.str_(zo, "name", p), min_m=r.vec3(zo, "min_m", p),
                 max_m=r.vec3(zo, "max_m", p), frame=r.str_(zo, "frame", p))
        if z.frame not in FRAMES:
            raise r.fail(f"{p}.frame", f"= {z.frame!r}; use one of {', '.join(FRAMES)}")
        if any(a > b for a, b in zip(z.min_m, z.max_m, strict=True)):
            raise r.fail(f"{p}", f"({z.name!r}) has min_m {list(z.min_m)} above max_m "
                         f"{list(z.max_m)} on some axis")
        zones.append(z)
    _unique(r, "zones", [z.name for z in zones], "name")

    tags = []
    for i, to in enumerate(r.list_(obj, "tagged_objects")):
        p = f"tagged_objects[{i}]"
        marker_id = r.int_(to, "marker_id", p)
        if marker_id < 0:
            raise r.fail(f"{p}.marker_id", f"= {marker_id} must be >= 0")
        tags.append(TaggedObject(marker_id=marker_id, name=r.str_(to, "name", p),
                                 size_m=r.num(to, "size_m", p, positive=True)))
    _unique(r, "tagged_objects", [t.marker_id for t in tags], "marker_id")

    quality_obj = r.get(obj, "quality", "")
    if not isinstance(quality_obj, Mapping):
        raise r.fail("quality", f"= {quality_obj!r} is not an object")
    quality: dict[str, QualityValue] = {}
    for key, v in quality_obj.items():
        if isinstance(v, bool | str):
            quality[key] = v
        else:
            quality[key] = r.as_num(v, f"quality.{key}")
            if isinstance(v, int):
                quality[key] = v

    return Calibration(
        device_serial=serial, intrinsics=k, T_base_camera=t, zones=tuple(zones),
        tagged_objects=tuple(tags), aruco_dictionary=r.str_(obj, "aruco_dictionary"),
        contact_distance_m=r.num(obj, "contact_distance_m", positive=True), quality=quality,
        created=created, tool_version=tool_version)


def _read_transform(r: _Reader, v: Any) -> npt.NDArray[np.float64]:
    if not (isinstance(v, list) and len(v) == 4
            and all(isinstance(row, list) and len(row) == 4 for row in v)):
        raise r.fail("T_base_camera", "is not a 4x4 list of rows")
    t = np.array([[r.as_num(x, f"T_base_camera[{i}][{j}]") for j, x in enumerate(row)]
                  for i, row in enumerate(v)], dtype=np.float64)
    if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise r.fail("T_base_camera", f"last row = {t[3].tolist()}, expected [0, 0, 0, 1]")
    rot = t[:3, :3]
    err = float(np.abs(rot.T @ rot - np.eye(3)).max())
    if err > _ROTATION_TOL or np.linalg.det(rot) <= 0:
        raise r.fail("T_base_camera", f"rotation part is not a proper rotation (|RᵀR − I| = "
                     f"{err:.2g}, det = {np.linalg.det(rot):.6g})")
    return t


def _unique(r: _Reader, key: str, values: Iterable[Any], what: str) -> None:
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            raise r.fail(key, f"has {what} {v!r} twice", "keep one entry per " + what)
        seen.add(v)


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name}")


def load(path: str | os.PathLike[str], expect_serial: str | None = None) -> Calibration:
    """Read and validate a calibration file; with ``expect_serial``, it must be that device's.

    Raises CalibrationNotFound, SchemaVersionError, DeviceMismatch or CalibrationFileError.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationNotFound(f"{p}: no such calibration file; run 'edge-calibrate --source "
                                  f"URI --out {p}' to write one") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise CalibrationFileError(f"{p}: cannot be read as a calibration file ({exc}); "
                                   f"{_REDO}") from None
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        raise CalibrationFileError(f"{p}: not valid JSON ({exc}); {_REDO}") from None
    return from_dict(obj, str(p), expect_serial)


def save(cal: Calibration, path: str | os.PathLike[str]) -> Path:
    """Validate ``cal`` and write it as JSON atomically (temp file in the same folder, fsync,
    rename), so a reader never sees half a file. Returns the path."""
    p = Path(path)
    obj = to_dict(cal)
    from_dict(obj, f"calibration for {cal.device_serial!r} (not written to {p})")
    try:
        data = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise CalibrationFileError(f"calibration for {cal.device_serial!r}: {exc}; not written "
                                   f"to {p}") from None
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
