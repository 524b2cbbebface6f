"""Per-frame descriptors of a stream that depend on no window (each frame described once):

- ``pose``: differences of all joint pairs within the frame (fcc), J(J-1)/2 × 3;
- ``lag{L}``: each joint's displacement x(t) − x(t − L) for every lag L in seconds, J × 3 each;

divided by the body size (mean neck–hip length over ``scale_s``). A descriptor needs only the
last :attr:`FrameFeatureConfig.horizon_s` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.errors import SegmentError
from edge_app.recognition import eigenjoints as ej
from edge_app.recognition.errors import RecognitionError

FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class FrameFeatureConfig:
    """lags_s: displacement lags (s); pose_weight: the posture block's (lag blocks: 1)."""

    lags_s: tuple[float, ...] = (0.133, 0.5, 1.0)
    scale_s: float = 1.0
    pose_weight: float = 1.0

    def validate(self) -> None:
        if not self.lags_s or min(self.lags_s) <= 0:
            raise RecognitionError(
                f"lags_s={self.lags_s}: need one or more positive lags (seconds)")
        if self.scale_s <= 0 or self.pose_weight < 0:
            raise RecognitionError(f"scale_s={self.scale_s}, pose_weight={self.pose_weight}: the "
                             "scale window must be positive and the weight not negative")

    @property
    def horizon_s(self) -> float:
        """How far back a frame's descriptor looks (s)."""
        return max(*self.lags_s, self.scale_s)

    @property
    def blocks(self) -> tuple[str, ...]:
        return ("pose", *(f"lag{v:g}" for v in self.lags_s))

    def block_sizes(self, n_joints: int) -> list[int]:
        return [n_joints * (n_joints - 1) // 2 * 3] + [n_joints * 3] * len(self.lags_s)

    def to_json(self) -> dict[str, Any]:
        return {"lags_s": list(self.lags_s), "scale_s": self.scale_s,
                "pose_weight": self.pose_weight}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FrameFeatureConfig:
        return cls(tuple(float(v) for v in d["lags_s"]), float(d["scale_s"]),
                   float(d.get("pose_weight", 1.0)))


def forward_fill(joints: npt.ArrayLike) -> FloatArray:
    """(T, J, 3) joints with each missing (NaN) joint held at its last valid position (causal:
    what a live stream knows); a joint not yet seen stays NaN."""
    arr = np.asarray(joints, dtype=np.float32)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise SegmentError(f"joints of shape {arr.shape}; expected (T, J, 3) in metres")
    valid = np.all(np.isfinite(arr), axis=2)  # (T, J)
    if valid.all():
        return arr
    t = np.arange(arr.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(valid, t, -1), axis=0)  # (T, J)
    cols = np.arange(arr.shape[1])[None, :]
    out = arr[np.maximum(last, 0), cols]
    out[last < 0] = np.nan
    return out.astype(np.float32, copy=False)


def _torso_index(joint_set: str) -> tuple[int, list[int]]:
    names = joint_names(joint_set)
    if "neck" not in names:
        raise RecognitionError(f"joint set {joint_set!r} has no neck; frame features need one")
    if "hip_center" in names:
        return names.index("neck"), [names.index("hip_center")]
    if {"left_hip", "right_hip"} <= set(names):
        return names.index("neck"), [names.index("left_hip"), names.index("right_hip")]
    raise RecognitionError(f"joint set {joint_set!r} has no hips; frame features need them")


def _interp(x: FloatArray, times_s: npt.NDArray[np.float64], at_s: npt.NDArray[np.float64]
            ) -> FloatArray:
    """x (T, ...) linearly interpolated at times ``at_s`` (clamped to the first/last frame)."""
    pos = np.interp(at_s, times_s, np.arange(times_s.size, dtype=np.float64))
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, times_s.size - 1)
    w = (pos - lo).reshape(-1, *([1] * (x.ndim - 1))).astype(np.float32)
    out: FloatArray = x[lo] * (1 - w) + x[hi] * w
    return out


def frame_descriptors(joints: npt.ArrayLike, times_s: npt.ArrayLike, joint_set: str,
                      config: FrameFeatureConfig, last: int | None = None) -> FloatArray:
    """Descriptors (N, D) float32 of the last ``last`` frames of joints (T, J, 3) at
    ``times_s`` (T,) seconds (NaN rows: a joint never seen)."""
    x = forward_fill(joints)
    t = np.asarray(times_s, dtype=np.float64)
    n_joints = len(joint_names(joint_set))
    if x.shape[1] != n_joints or t.shape != (x.shape[0],):
        raise SegmentError(f"joints {x.shape} and times {t.shape} do not fit joint set "
                           f"{joint_set!r} ({n_joints} joints, one time per frame)")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise SegmentError("frame times must increase")
    neck, hips = _torso_index(joint_set)
    torso = np.linalg.norm(x[:, neck] - x[:, hips].mean(axis=1), axis=1)  # (T,)
    torso = np.nan_to_num(torso, nan=0.0)
    good = (torso > 1e-3).astype(np.float64)
    cs = np.concatenate([[0.0], np.cumsum(torso * good)])
    cn = np.concatenate([[0.0], np.cumsum(good)])
    first = 0 if last is None else max(0, t.size - last)
    idx = np.arange(first, t.size)
    lo = np.searchsorted(t, t[idx] - config.scale_s, side="left")
    n = cn[idx + 1] - cn[lo]
    scale = np.where(n > 0, (cs[idx + 1] - cs[lo]) / np.maximum(n, 1), 1.0)
    scale = np.maximum(scale, 1e-3).astype(np.float32)[:, None, None]
    cur = x[idx]
    blocks = [ej.fcc(cur / scale)]
    for lag in config.lags_s:
        before = _interp(x, t, t[idx] - lag)
        blocks.append(((cur - before) / scale).reshape(idx.size, -1))
    return np.concatenate(blocks, axis=1).astype(np.float32)
