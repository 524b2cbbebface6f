"""EigenJoints channels (Yang & Tian) and the PETRA 2017 extensions, for a whole segment at once.

Input: joints float32 (T, J, 3). Each channel returns float32 (T, D):

- ``fcc``: differences of all joint pairs i < j within the frame, J(J-1)/2 × 3.
- ``fcp``: joint i of frame t minus joint j of frame t-1, all pairs, J² × 3 (``co``: i = j only,
  J × 3). Frame 0 is compared with itself.
- ``fcn`` (NF): the same against frame t+1 (the motion trend); the last frame with itself.
- ``fci``: against the segment's initial frame, J² × 3 (``co``: J × 3).
- ``td`` (TD): each joint's travelled distance accumulated up to frame t, J; ``relative`` divides
  by the joint's total over the segment (a per-joint progress in [0, 1]).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float32]


@cache
def _pairs(n_joints: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    return np.triu_indices(n_joints, k=1)


def fcc(joints: FloatArray) -> FloatArray:
    i, j = _pairs(joints.shape[1])
    return (joints[:, i] - joints[:, j]).reshape(joints.shape[0], -1)


def _cross(a: FloatArray, b: FloatArray, co: bool) -> FloatArray:
    """a[t, i] - b[t, j] for all (i, j), or i = j only with ``co``; (T, D)."""
    if co:
        return (a - b).reshape(a.shape[0], -1)
    return (a[:, :, None, :] - b[:, None, :, :]).reshape(a.shape[0], -1)


def fcp(joints: FloatArray, co: bool = False) -> FloatArray:
    prev = np.concatenate([joints[:1], joints[:-1]], axis=0)
    return _cross(joints, prev, co)


def fcn(joints: FloatArray, co: bool = False) -> FloatArray:
    nxt = np.concatenate([joints[1:], joints[-1:]], axis=0)
    return _cross(joints, nxt, co)


def fci(joints: FloatArray, co: bool = False) -> FloatArray:
    first = np.broadcast_to(joints[:1], joints.shape)
    return _cross(joints, first, co)


def td(joints: FloatArray, relative: bool = False) -> FloatArray:
    step = np.linalg.norm(np.diff(joints, axis=0), axis=-1)  # (T-1, J)
    dist = np.concatenate([np.zeros((1, joints.shape[1]), np.float32), np.cumsum(step, axis=0)])
    if relative:
        total = dist[-1:]
        dist = np.divide(dist, total, out=np.zeros_like(dist), where=total > 1e-9)
    return dist.astype(np.float32)


def channel_dims(channel: str, n_joints: int, co: bool) -> int:
    """Width of a channel for ``n_joints`` joints."""
    if channel == "fcc":
        return n_joints * (n_joints - 1) // 2 * 3
    if channel in ("fcp", "fcn", "fci"):
        return n_joints * 3 if co else n_joints * n_joints * 3
    if channel == "td":
        return n_joints
    raise ValueError(channel)
