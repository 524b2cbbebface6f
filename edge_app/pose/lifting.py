"""Lift 2D keypoints to 3D with registered depth: metres in the camera optical frame.

Per keypoint, the nearest surface of a small depth window (the median within ``edge_mm`` of its
10th percentile: a keypoint is on the body, in front of the wall); keypoints more than
``max_behind_m`` behind the body's median fell off it. Such a keypoint, a few pixels off the
silhouette (MoveNet's shoulders and knees sit on its edge), takes the nearest surface of the body's
pixels in a wider window (``search_px``); with none there it is NaN, confidence 0. A partial
window, or few body pixels in the wider one, lowers the confidence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.types import Intrinsics

F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class LiftOptions:
    """window_px: half side of the window; search_px: half side of the wider window searched for
    the body when the first holds none (0: no search); min_confidence: of the keypoints setting
    the body's median; full_valid_fraction: valid pixels from which a window keeps full
    confidence."""

    window_px: int = 4
    search_px: int = 16
    edge_mm: float = 150.0
    max_behind_m: float = 0.5
    min_confidence: float = 0.3
    full_valid_fraction: float = 0.5


def keypoint_depths_m(xy: F32, depth_mm: npt.NDArray[np.uint16], opts: LiftOptions,
                      window_px: int | None = None, max_mm: float = np.inf) -> tuple[F32, F32]:
    """(J,) depth in metres (NaN: none) and (J,) fraction of valid pixels in each window
    (half side ``window_px``, default ``opts.window_px``; pixels beyond ``max_mm`` invalid); all
    windows at once, sorted (the 10th percentile as numpy's "linear")."""
    h, w = depth_mm.shape
    k = opts.window_px if window_px is None else window_px
    side = 2 * k + 1
    pts = np.asarray(xy, np.float64).reshape(-1, 2)
    j = len(pts)
    z = np.full(j, np.nan, np.float32)
    frac = np.zeros(j, np.float32)
    ok = np.isfinite(pts).all(axis=1)
    u = np.zeros(j, np.int64)
    v = np.zeros(j, np.int64)
    u[ok], v[ok] = np.round(pts[ok, 0]), np.round(pts[ok, 1])  # round half to even, as round()
    ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
    if not ok.any():
        return z, frac
    off = np.arange(-k, k + 1)
    uu = u[ok, None, None] + off[None, None, :]  # (n, 1, side)
    vv = v[ok, None, None] + off[None, :, None]  # (n, side, 1)
    inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
    win = depth_mm[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)].astype(np.float32)
    win[~inside | (win <= 0) | (win > max_mm)] = np.nan  # outside, no depth, too far
    vals = np.sort(win.reshape(win.shape[0], side * side), axis=1)  # NaN last
    n = np.isfinite(vals).sum(axis=1)
    frac[ok] = n / float(side * side)
    rows = np.flatnonzero(n > 0)
    if rows.size == 0:
        return z, frac
    vals, n = vals[rows], n[rows]
    pos = 0.1 * (n - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, n - 1)
    r = np.arange(rows.size)
    a, b, t = vals[r, lo].astype(np.float64), vals[r, hi].astype(np.float64), pos - lo
    near = np.where(t >= 0.5, b - (b - a) * (1 - t), a + (b - a) * t)
    m = (vals <= (near + opts.edge_mm)[:, None]).sum(axis=1)  # a sorted prefix (NaN: False)
    med = (vals[r, (m - 1) // 2].astype(np.float64) + vals[r, m // 2]) / 2.0
    z[np.flatnonzero(ok)[rows]] = med / 1000.0
    return z, frac


def lift(xy: F32, confidence: F32, depth_mm: npt.NDArray[np.uint16], intrinsics: Intrinsics,
         opts: LiftOptions | None = None) -> tuple[F32, F32]:
    """Keypoints (J, 2) px, confidence (J,) → joints float32 (J, 3) m (NaN: unknown), confidence."""
    opts = opts or LiftOptions()
    xy = np.asarray(xy, np.float32)
    conf = np.asarray(confidence, np.float32).copy()
    z, frac = keypoint_depths_m(xy, depth_mm, opts)
    body = z[np.isfinite(z) & (conf >= opts.min_confidence)]
    if body.size:
        limit_m = float(np.median(body)) + opts.max_behind_m
        z[z > limit_m] = np.nan
        lost = ~np.isfinite(z) & np.isfinite(xy).all(axis=1)
        if opts.search_px > opts.window_px and lost.any():
            z[lost], frac[lost] = keypoint_depths_m(xy[lost], depth_mm, opts, opts.search_px,
                                                    limit_m * 1000.0)
    known = np.isfinite(z)
    conf *= np.minimum(frac / opts.full_valid_fraction, 1.0)
    conf[~known] = 0.0
    joints = np.full((len(xy), 3), np.nan, np.float32)
    joints[known, 0] = (xy[known, 0] - intrinsics.cx) * z[known] / intrinsics.fx
    joints[known, 1] = (xy[known, 1] - intrinsics.cy) * z[known] / intrinsics.fy
    joints[known, 2] = z[known]
    return joints, conf.astype(np.float32)
