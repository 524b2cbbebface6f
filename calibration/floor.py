"""The floor plane from depth (RANSAC, then least squares on the inliers) and what it gives:
camera height, pitch and roll, plane-fit RMS, inlier ratio, and the depth noise model.

Inlier threshold grows with range like the noise of a structured-light / stereo sensor:
``threshold = base_threshold_m + 3 * sigma(z)`` with ``sigma(z) = noise_at_1m * z^2``.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration.errors import FloorNotFound, NotEnoughDepth
from calibration.geometry import F64, attitude_from_up, depth_to_points
from drivers.types import Intrinsics


@dataclass(frozen=True, eq=False)
class FloorFit:
    """A plane ``normal · p + offset_m = 0`` in the optical frame, normal (3,) pointing up (to
    the camera's side), so ``offset_m`` is the camera's height above it."""

    normal: F64
    offset_m: float
    rms_m: float  # perpendicular RMS of the inliers
    inlier_ratio: float  # inliers / valid depth points used
    n_points: int
    n_inliers: int
    inlier_uv: npt.NDArray[np.intp]  # (M, 2) pixel (u, v) of the inliers (sub-sampled grid)

    @property
    def height_m(self) -> float:
        return self.offset_m

    @property
    def pitch_roll(self) -> tuple[float, float]:
        """(pitch, roll) in radians of the camera, see calibration.geometry."""
        return attitude_from_up(self.normal)


@dataclass(frozen=True)
class NoiseModel:
    """Depth noise sigma(z) = sigma_at_1m_m * z^2 (metres), measured on the floor."""

    sigma_at_1m_m: float
    z_range_m: tuple[float, float]
    n_points: int

    def sigma(self, z_m: float) -> float:
        return self.sigma_at_1m_m * z_m * z_m


def _plane_from(p: F64) -> tuple[F64, float] | None:
    n = np.cross(p[1] - p[0], p[2] - p[0])
    norm = float(np.linalg.norm(n))
    if norm < 1e-9:
        return None
    n = n / norm
    return n, float(-n @ p[0])


def _refine(points: F64) -> tuple[F64, float]:
    """Least-squares plane (total least squares via SVD) through points (N, 3)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    return n, float(-n @ c)


def fit_floor(depth_mm: npt.NDArray[np.uint16], k: Intrinsics, *, step: int = 2,
              iterations: int = 400, base_threshold_m: float = 0.01,
              noise_at_1m_m: float = 0.0025, min_points: int = 2000,
              min_valid_fraction: float = 0.10, min_inlier_ratio: float = 0.30,
              max_tilt_deg: float = 60.0, max_roll_deg: float = 45.0,
              rng: np.random.Generator | None = None, where: str = "depth") -> FloorFit:
    """Fit the floor as the dominant plane of one depth image (uint16 mm, 0 = invalid).

    Raises NotEnoughDepth (too few valid pixels) or FloorNotFound (the dominant plane is not
    a floor below the camera: tilted more than max_tilt_deg / max_roll_deg, or it holds fewer
    than min_inlier_ratio of the points).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    total = depth_mm.size
    valid = int(np.count_nonzero(depth_mm))
    if valid < max(min_points * step * step, min_valid_fraction * total):
        raise NotEnoughDepth(
            f"{where}: only {valid} of {total} depth pixels ({100 * valid / total:.1f}%) are "
            f"valid, need {100 * min_valid_fraction:.0f}%; check that the depth stream is on, the "
            "lens is clear and the floor is lit and within range")
    pts, uv = depth_to_points(depth_mm, k, step)
    z = pts[:, 2]
    thr = base_threshold_m + 3.0 * noise_at_1m_m * z * z

    best_count, best = -1, None
    n = len(pts)
    for _ in range(iterations):
        plane = _plane_from(pts[rng.choice(n, 3, replace=False)])
        if plane is None:
            continue
        normal, off = plane
        count = int(np.count_nonzero(np.abs(pts @ normal + off) < thr))
        if count > best_count:
            best_count, best = count, plane
    if best is None:
        raise FloorNotFound(f"{where}: no plane fits the depth; point the camera at the floor")
    normal, off = best
    inl = np.abs(pts @ normal + off) < thr
    for _ in range(3):  # refine, then re-select inliers with the refined plane
        normal, off = _refine(pts[inl])
        inl = np.abs(pts @ normal + off) < thr
    if off < 0:  # orient the normal towards the camera: offset = height > 0
        normal, off = -normal, -off
    ratio = float(np.count_nonzero(inl)) / n
    pitch, roll = attitude_from_up(normal)
    tilt_deg = math.degrees(math.acos(float(np.clip(-normal[1], -1.0, 1.0))))
    if abs(math.degrees(pitch)) > max_tilt_deg or abs(math.degrees(roll)) > max_roll_deg:
        raise FloorNotFound(
            f"{where}: the dominant plane ({100 * ratio:.0f}% of the depth) is tilted "
            f"{tilt_deg:.0f}° from a level floor (pitch {math.degrees(pitch):.0f}°, roll "
            f"{math.degrees(roll):.0f}°), so it is a wall or furniture, not the floor; aim the "
            "camera so that the floor fills most of the view, or clear the view")
    if ratio < min_inlier_ratio:
        raise FloorNotFound(
            f"{where}: the floor plane holds only {100 * ratio:.0f}% of the valid depth (need "
            f"{100 * min_inlier_ratio:.0f}%); the floor is not the dominant plane: clear the "
            "view or aim the camera lower")
    res = pts[inl] @ normal + off
    return FloorFit(normal=normal, offset_m=float(off), rms_m=float(np.sqrt(np.mean(res**2))),
                    inlier_ratio=ratio, n_points=n, n_inliers=int(np.count_nonzero(inl)),
                    inlier_uv=uv[inl])


def depth_noise(depth_mm: npt.NDArray[np.uint16], k: Intrinsics, floor: FloorFit, *,
                step: int = 2, bins: int = 8) -> NoiseModel:
    """Fit sigma(z) = a z^2 to the residuals of one raw depth frame against the floor plane
    (per range bin: 1.4826 * median absolute deviation of the along-ray error)."""
    pts, _ = depth_to_points(depth_mm, k, step)
    rays = pts / pts[:, 2:3]
    cos = np.abs(rays @ floor.normal) / np.linalg.norm(rays, axis=1)
    dist = pts @ floor.normal + floor.offset_m
    along = dist / np.maximum(cos * np.linalg.norm(rays, axis=1), 1e-6)  # error in z
    z = pts[:, 2]
    keep = np.abs(dist) < 0.05 + 0.01 * z * z
    z, along = z[keep], along[keep]
    if len(z) < 500:
        return NoiseModel(float("nan"), (0.0, 0.0), len(z))
    edges = np.quantile(z, np.linspace(0, 1, bins + 1))
    zs, sig = [], []
    for lo, hi in itertools.pairwise(edges):
        sel = (z >= lo) & (z <= hi)
        if np.count_nonzero(sel) < 50:
            continue
        e = along[sel]
        s = 1.4826 * float(np.median(np.abs(e - np.median(e))))
        q = 0.001 / math.sqrt(12.0)  # 1 mm quantisation of the depth
        zs.append(float(np.median(z[sel])))
        sig.append(math.sqrt(max(s * s - q * q, 0.0)))
    za, sa = np.asarray(zs), np.asarray(sig)
    a = float((sa @ za**2) / (za**4).sum())
    return NoiseModel(a, (float(z.min()), float(z.max())), len(z))


def median_depth(depths: list[npt.NDArray[np.uint16]]) -> npt.NDArray[np.uint16]:
    """Per-pixel median of the valid samples of several depth frames (0 where none is valid)."""
    stack = np.stack(depths).astype(np.float64)
    stack[stack == 0] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: no valid sample
        med = np.nanmedian(stack, axis=0)
    return np.where(np.isfinite(med), np.rint(med), 0).astype(np.uint16)


def floor_consistent_depth(depths: list[npt.NDArray[np.uint16]], k: Intrinsics, floor: FloorFit,
                           base_threshold_m: float = 0.01, noise_at_1m_m: float = 0.0025
                           ) -> npt.NDArray[np.uint16]:
    """Per-pixel median of only the samples that lie on ``floor`` (within the fit's band), the
    plain median where none does. Transient occluders (a board waved in front, a person
    walking by) are always nearer than the floor, so a pixel they cover in most frames still
    shows the floor if any frame saw it; the band is symmetric, so the plane is not biased."""
    from calibration.geometry import undistorted_rays

    h, w = depths[0].shape
    vv, uu = np.mgrid[0:h, 0:w]
    rays = undistorted_rays(k, np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64))
    along = (rays @ floor.normal).reshape(h, w)  # distance to the plane per metre of z
    stack = np.stack(depths).astype(np.float64) / 1000.0
    stack[stack == 0] = np.nan
    dist = stack * along[None] + floor.offset_m
    band = base_threshold_m + 3.0 * noise_at_1m_m * stack * stack
    on = np.where(np.abs(dist) < band, stack, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # pixels with no sample on the floor
        med_on = np.nanmedian(on, axis=0)
    out = np.where(np.isfinite(med_on), np.rint(med_on * 1000.0), median_depth(depths))
    return out.astype(np.uint16)
