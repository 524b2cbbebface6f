"""Segment clean-up before features: missing joints, body-centred normalisation, frame selection.

All functions take joints as float (T, J, 3) metres and return new arrays; none loops over frames.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from edge_app.errors import SegmentError
from edge_app.recognition.errors import RecognitionError

FloatArray = npt.NDArray[np.float32]
FrameSelection = Literal["all", "uniform", "energy"]


def fill_missing(joints: npt.ArrayLike) -> FloatArray:
    """Drop frames with no valid joint, interpolate NaN joints in time (held at the ends); a
    joint never valid, or fewer than 2 frames, is a SegmentError."""
    arr = np.asarray(joints, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise SegmentError(f"segment of shape {arr.shape}; expected (T, J, 3) joints in metres")
    valid = np.all(np.isfinite(arr), axis=2)  # (T, J)
    seen = np.any(valid, axis=1)
    arr, valid = arr[seen], valid[seen]
    if arr.shape[0] < 2:
        raise SegmentError(f"segment has {arr.shape[0]} frame(s) with tracked joints; at least 2 "
                           "are needed for motion features")
    if valid.all():
        return arr
    never = np.flatnonzero(~valid.any(axis=0))
    if never.size:
        raise SegmentError(f"joint index(es) {never.tolist()} are missing in every frame of the "
                           "segment; the tracker lost them, so the segment cannot be described")
    t = np.arange(arr.shape[0], dtype=np.float64)
    out = arr.copy()
    # Vectorised per-joint interpolation: for each (t, j) find previous/next valid frame.
    idx = np.where(valid, t[:, None], -1.0)
    prev = np.maximum.accumulate(idx, axis=0)
    nxt_src = np.where(valid, t[:, None], np.inf)[::-1]
    nxt = np.minimum.accumulate(nxt_src, axis=0)[::-1]
    prev = np.where(prev < 0, nxt, prev)
    nxt = np.where(np.isinf(nxt), prev, nxt)
    p, n = prev.astype(np.intp), nxt.astype(np.intp)
    cols = np.arange(arr.shape[1])[None, :]
    span = np.where(n > p, n - p, 1).astype(np.float32)
    w = ((t[:, None] - p) / span).astype(np.float32)[..., None]
    interp = arr[p, cols] * (1 - w) + arr[n, cols] * w
    out[~valid] = interp[~valid]
    return out


def normalise_body(joints: FloatArray, origin: FloatArray | None, size_m: float | None,
                   per_frame: bool = False) -> FloatArray:
    """Subtract an origin track (T, 3) (its first frame; every frame with ``per_frame``) and
    divide by a body size in metres (near 0: ignored)."""
    out = joints
    if origin is not None:
        out = out - (origin[:, None] if per_frame else origin[:1, None])
    if size_m is not None and size_m > 1e-6:
        out = out / size_m
    return out.astype(np.float32, copy=False)


def resample(joints: FloatArray, positions: npt.NDArray[np.float64]) -> FloatArray:
    """Linear interpolation of joints at fractional frame positions (N,) in [0, T-1]."""
    lo = np.clip(np.floor(positions).astype(np.intp), 0, joints.shape[0] - 1)
    hi = np.minimum(lo + 1, joints.shape[0] - 1)
    w = (positions - lo).astype(np.float32)[:, None, None]
    return (joints[lo] * (1 - w) + joints[hi] * w).astype(np.float32)


def select_frames(joints: FloatArray, mode: FrameSelection, n_frames: int) -> FloatArray:
    """``all`` frames, or ``n_frames`` evenly in time (``uniform``) or in accumulated motion
    (``energy``: cancels speed differences between people)."""
    t = joints.shape[0]
    if mode == "all":
        return joints
    if n_frames < 2:
        raise RecognitionError(f"n_frames={n_frames}; frame selection needs at least 2")
    if mode == "uniform":
        return resample(joints, np.linspace(0.0, t - 1, n_frames))
    if mode == "energy":
        step = np.linalg.norm(np.diff(joints, axis=0), axis=-1).sum(axis=1).astype(np.float64)
        cum = np.concatenate([[0.0], np.cumsum(step)])
        if cum[-1] <= 1e-9:
            return resample(joints, np.linspace(0.0, t - 1, n_frames))
        # Blend with time so still stretches are not skipped entirely.
        cum = 0.5 * cum / cum[-1] + 0.5 * np.arange(t) / (t - 1)
        targets = np.linspace(0.0, 1.0, n_frames)
        return resample(joints, np.interp(targets, cum, np.arange(t, dtype=np.float64)))
    raise RecognitionError(f"frame selection {mode!r}; allowed: all, uniform, energy")
