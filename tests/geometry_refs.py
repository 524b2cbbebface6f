"""Reference geometry for the calibration tests (inverses the product does not need): the
attitude and pose a transform encodes, its inverse, and a calibration's zone/tag look-ups."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.geometry import R_LEVEL

F64 = npt.NDArray[np.float64]


def up_in_camera(pitch: float, roll: float) -> F64:
    """The base +z (up) direction (3,) in the optical frame of a camera with that attitude."""
    return np.array([-math.cos(pitch) * math.sin(roll), -math.cos(pitch) * math.cos(roll),
                     -math.sin(pitch)])


def pose_from_matrix(t: npt.ArrayLike) -> dict[str, float]:
    """x, y, z (m) and yaw, pitch, roll (rad) of a T_base_camera (inverse of camera_pose)."""
    m = np.asarray(t, dtype=np.float64)
    r = m[:3, :3] @ R_LEVEL.T  # = Rz(yaw) Ry(pitch) Rx(roll)
    pitch = math.asin(float(np.clip(-r[2, 0], -1.0, 1.0)))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return {"x": float(m[0, 3]), "y": float(m[1, 3]), "z": float(m[2, 3]), "yaw": yaw,
            "pitch": pitch, "roll": roll}


def invert(t: npt.ArrayLike) -> F64:
    """The inverse (4, 4) of a rigid transform."""
    m = np.asarray(t, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def points_in_zone(cal: Any, zone: Any, points_camera_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Which camera-frame points (N, 3) lie inside ``zone`` (in whichever frame it is)."""
    p = np.asarray(points_camera_m, dtype=np.float64).reshape(-1, 3)
    return np.asarray(zone.contains(cal.camera_to_base(p) if zone.frame == "base" else p))


def zone_in_camera(cal: Any, zone: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(min_m, max_m) of the camera-frame box that encloses ``zone``."""
    c = cal.zone_corners_camera(zone)
    return tuple(float(v) for v in c.min(axis=0)), tuple(float(v) for v in c.max(axis=0))


def tag_name(cal: Any, marker_id: int) -> str | None:
    """The object name of an ArUco marker id, or None for an id not registered."""
    return next((t.name for t in cal.tagged_objects if t.marker_id == marker_id), None)
