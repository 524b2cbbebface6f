"""The camera's pose on the robot (T_base_camera) from the floor plus a target at a known place,
and marker positions for zones.

The floor gives height, pitch and roll. Yaw and x/y need a reference: a ChArUco board lying face
up on the floor with its origin (outer top-left corner as printed) at base (x, y) and its x axis
(along the columns) at base angle ``yaw``. Without one the camera is taken to sit at x = y = 0
looking along base +x (yaw 0), and the quality figures say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration.boards import MarkerDetection
from calibration.floor import FloorFit
from calibration.geometry import (
    F64,
    R_LEVEL,
    camera_pose,
    dist_coeffs,
    rigid,
    rot_x,
    rot_y,
    rot_z,
    wrap_angle,
)
from drivers.types import Intrinsics


@dataclass(frozen=True)
class BoardPlacement:
    """Where the reference board lies: origin at base (x_m, y_m), x axis at yaw_rad."""

    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True, eq=False)
class PoseResult:
    T_base_camera: F64
    height_m: float
    pitch_rad: float
    roll_rad: float
    yaw_rad: float
    reference: str  # "board" or "assumed"
    board_height_residual_m: float  # the board origin's base z (0 when it lies on the floor)


def pose_from_floor(floor: FloorFit, placement: BoardPlacement | None = None,
                    t_camera_board: F64 | None = None) -> PoseResult:
    """T_base_camera from the floor (height, pitch, roll) and, if given, the board's placement
    and its pose in the camera (yaw, x, y)."""
    pitch, roll = floor.pitch_roll
    h = floor.height_m
    if placement is None or t_camera_board is None:
        t = camera_pose(0.0, 0.0, h, 0.0, pitch, roll)
        return PoseResult(t, h, pitch, roll, 0.0, "assumed", float("nan"))
    level = rot_y(pitch) @ rot_x(roll) @ R_LEVEL  # optical → base without yaw
    ax = level @ t_camera_board[:3, 0]  # the board's x axis, yaw not applied
    yaw = wrap_angle(placement.yaw_rad - math.atan2(float(ax[1]), float(ax[0])))
    origin = rot_z(yaw) @ level @ t_camera_board[:3, 3]
    x = placement.x_m - float(origin[0])
    y = placement.y_m - float(origin[1])
    t = camera_pose(x, y, h, yaw, pitch, roll)
    return PoseResult(t, h, pitch, roll, yaw, "board", float(origin[2] + h))


def marker_pose(det: MarkerDetection, size_m: float, k: Intrinsics) -> F64:
    """T_camera_marker (4, 4) of one ArUco marker of side size_m (IPPE square PnP); the marker
    frame has its origin at the marker's centre, x right, y up on the marker, z out of it."""
    import cv2

    s = size_m / 2.0
    obj = np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])
    ok, rvec, tvec = cv2.solvePnP(obj, det.corners.astype(np.float64), k.matrix(),
                                  dist_coeffs(k), flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise ValueError(f"marker {det.marker_id}: pose cannot be solved")
    return rigid(rvec, tvec)


def depth_at(depth_mm: npt.NDArray[np.uint16], u: float, v: float, window: int = 3
             ) -> float | None:
    """Median valid depth (m) in a (2w+1)^2 window at pixel (u, v), or None."""
    h, w = depth_mm.shape
    iu, iv = round(u), round(v)
    if not (0 <= iu < w and 0 <= iv < h):
        return None
    patch = depth_mm[max(iv - window, 0):iv + window + 1, max(iu - window, 0):iu + window + 1]
    vals = patch[patch > 0]
    return float(np.median(vals)) / 1000.0 if vals.size else None
