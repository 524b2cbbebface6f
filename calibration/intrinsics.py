"""Intrinsics: verify the factory values against board views, re-estimate when needed, and check
depth-to-color registration at the board corners."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from calibration.boards import BoardView
from calibration.errors import BoardNotFound, CalibrationFailed
from calibration.geometry import F64, dist_coeffs, rigid
from drivers.types import Intrinsics


@dataclass(frozen=True, eq=False)
class IntrinsicsCheck:
    """Reprojection of board views with given intrinsics: RMS over all corners (px), per view,
    and each view's board pose T_camera_board (4, 4)."""

    rms_px: float
    per_view_rms_px: tuple[float, ...]
    poses: tuple[F64, ...]
    n_views: int
    n_corners: int


def board_pose(view: BoardView, k: Intrinsics) -> tuple[F64, float]:
    """T_camera_board (4, 4) of one view by PnP with intrinsics k, and its RMS (px)."""
    import cv2

    obj = view.object_points.astype(np.float64)
    img = view.image_points.astype(np.float64)
    kmat, d = k.matrix(), dist_coeffs(k)
    flag = cv2.SOLVEPNP_IPPE if len(obj) >= 4 else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(obj, img, kmat, d, flags=flag)
    if not ok:
        raise BoardNotFound(f"frame {view.frame_index}: the board's pose cannot be solved from "
                            f"{len(obj)} corners; show more of the board")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, kmat, d, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, kmat, d)
    err = proj.reshape(-1, 2) - img
    return rigid(rvec, tvec), float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def verify(views: Sequence[BoardView], k: Intrinsics) -> IntrinsicsCheck:
    """Reprojection RMS of every view with intrinsics k (each view's pose fitted by PnP)."""
    if not views:
        raise BoardNotFound("no frame shows the calibration board; hold it in view (flat, well "
                            "lit, all of it inside the image) and check --board/--squares")
    poses, rms, sq, n = [], [], 0.0, 0
    for v in views:
        t, r = board_pose(v, k)
        poses.append(t)
        rms.append(r)
        sq += r * r * len(v.image_points)
        n += len(v.image_points)
    return IntrinsicsCheck(rms_px=math.sqrt(sq / n), per_view_rms_px=tuple(rms),
                           poses=tuple(poses), n_views=len(views), n_corners=n)


def reestimate(views: Sequence[BoardView], image_size: tuple[int, int],
               guess: Intrinsics | None = None, *, min_views: int = 5
               ) -> tuple[Intrinsics, float]:
    """cv2.calibrateCamera over the views (5 distortion coefficients, k3 fixed with fewer than
    10 views); image_size is (width, height). Returns (intrinsics, RMS px)."""
    import cv2

    if len(views) < min_views:
        raise CalibrationFailed(
            f"re-estimating intrinsics needs the board in at least {min_views} different poses "
            f"(got {len(views)}); tilt and move it across the image while frames are gathered, "
            "or pass more --frames")
    w, h = image_size
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
    flags = 0
    if guess is not None:
        kmat = guess.matrix()
        d = np.zeros(5)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    else:
        kmat = np.array([[float(w), 0.0, (w - 1) / 2], [0.0, float(w), (h - 1) / 2],
                         [0.0, 0.0, 1.0]])
        d = np.zeros(5)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    if len(views) < 10:
        flags |= cv2.CALIB_FIX_K3
    rms, k_out, d_out, _, _ = cv2.calibrateCamera(
        obj, img, (w, h), kmat, d, flags=flags,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12))
    kmat, d = np.asarray(k_out, dtype=np.float64), np.asarray(d_out, dtype=np.float64)
    dist = tuple(float(x) for x in np.asarray(d).reshape(-1)[:5])
    base = guess if guess is not None else Intrinsics(0, 0, 0, 0, w, h)
    return replace(base, fx=float(kmat[0, 0]), fy=float(kmat[1, 1]), cx=float(kmat[0, 2]),
                   cy=float(kmat[1, 2]), width=w, height=h, distortion=dist,
                   distortion_model="plumb_bob"), float(rms)


@dataclass(frozen=True)
class RegistrationCheck:
    """Depth at the board corners minus the corners' z from the color pose (mm)."""

    median_mm: float
    rms_mm: float
    relative: float  # median of (depth - z) / z
    n_corners: int


def registration(view: BoardView, t_camera_board: F64, depth_mm: npt.NDArray[np.uint16],
                 window: int = 2) -> RegistrationCheck:
    """Compare the board corners' depth (median of valid pixels in a (2w+1)^2 window) with their
    z from the color-image pose: a registered sensor agrees to within its depth noise."""
    p = view.object_points @ t_camera_board[:3, :3].T + t_camera_board[:3, 3]
    h, w = depth_mm.shape
    diffs, rel = [], []
    for (u, v), z in zip(view.image_points, p[:, 2], strict=True):
        iu, iv = round(float(u)), round(float(v))
        patch = depth_mm[max(iv - window, 0):min(iv + window + 1, h),
                         max(iu - window, 0):min(iu + window + 1, w)]
        vals = patch[patch > 0]
        if vals.size == 0:
            continue
        dz = float(np.median(vals)) - z * 1000.0
        diffs.append(dz)
        rel.append(dz / (z * 1000.0))
    if not diffs:
        return RegistrationCheck(float("nan"), float("nan"), float("nan"), 0)
    a = np.asarray(diffs)
    return RegistrationCheck(float(np.median(a)), float(np.sqrt(np.mean(a**2))),
                             float(np.median(rel)), len(a))
