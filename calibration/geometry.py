"""Rotations and the camera-on-robot pose convention (see calibration.schema for the frames).

The pose of the camera is ``x, y, z`` (metres, base frame; z = height above the floor) and
``yaw, pitch, roll`` (radians, applied as ``Rz(yaw) @ Ry(pitch) @ Rx(roll) @ R_LEVEL``):

* ``R_LEVEL`` maps the optical frame of a level camera looking along base +x into the base frame
  (optical z → base x, optical x → base −y, optical y → base −z);
* pitch > 0 tilts the camera down toward the floor, roll > 0 turns its image clockwise as the
  camera sees it (its right side goes down), yaw > 0 turns it to the left.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from drivers.types import Intrinsics

F64 = npt.NDArray[np.float64]

R_LEVEL: F64 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rot_x(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_pose(x: float, y: float, z: float, yaw: float, pitch: float, roll: float) -> F64:
    """T_base_camera (4, 4) of a camera at (x, y, z) m with yaw/pitch/roll in radians."""
    t = np.eye(4)
    t[:3, :3] = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll) @ R_LEVEL
    t[:3, 3] = (x, y, z)
    return t


def attitude_from_up(up_cam: npt.ArrayLike) -> tuple[float, float]:
    """(pitch, roll) in radians from the up direction (3,) in the optical frame."""
    u = np.asarray(up_cam, dtype=np.float64)
    u = u / np.linalg.norm(u)
    pitch = math.asin(float(np.clip(-u[2], -1.0, 1.0)))
    roll = math.atan2(float(-u[0]), float(-u[1]))
    return pitch, roll


def rigid(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> F64:
    """4x4 transform of a 3x3 rotation (or Rodrigues 3-vector) and a translation (3,)."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        import cv2

        r = np.asarray(cv2.Rodrigues(r.reshape(3, 1))[0], dtype=np.float64)
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return t


def wrap_angle(a: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def dist_coeffs(k: Intrinsics) -> F64:
    return np.asarray(k.distortion, dtype=np.float64).reshape(-1)


def undistorted_rays(k: Intrinsics, uv: npt.ArrayLike) -> F64:
    """Normalised rays (N, 3) with z = 1 through pixels uv (N, 2), distortion removed."""
    import cv2

    p = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    d = dist_coeffs(k)
    if d.size and np.any(d != 0):
        xy = cv2.undistortPoints(p, k.matrix(), d, None, None,
                                     criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                                 40, 1e-10))
        xy = xy.reshape(-1, 2)
    else:
        xy = (p.reshape(-1, 2) - (k.cx, k.cy)) / (k.fx, k.fy)
    return np.column_stack([xy, np.ones(len(xy))])


def depth_to_points(depth_mm: npt.NDArray[np.uint16], k: Intrinsics, step: int = 1
                    ) -> tuple[F64, npt.NDArray[np.intp]]:
    """Back-project valid depth pixels (every ``step``-th row and column) to optical-frame points
    (N, 3) in metres; also returns their pixel coordinates (N, 2) as (u, v)."""
    d = depth_mm[::step, ::step]
    v, u = np.nonzero(d)
    z = d[v, u].astype(np.float64) / 1000.0
    u, v = u * step, v * step
    uv = np.column_stack([u, v])
    rays = undistorted_rays(k, uv.astype(np.float64))
    return rays * z[:, None], uv


def project(k: Intrinsics, points_cam: npt.ArrayLike) -> F64:
    """Pixels (N, 2) of optical-frame points (N, 3) (with distortion); z must be > 0."""
    import cv2

    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), k.matrix(), dist_coeffs(k))
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)
