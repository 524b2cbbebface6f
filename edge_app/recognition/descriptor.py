"""Per-frame descriptors of a segment from a ``FeatureConfig``: clean-up, normalisation, frame
selection, then the chosen channels side by side. Block boundaries are kept so the classifier can
scale each channel to unit total variance."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.errors import SegmentError
from edge_app.recognition import eigenjoints as ej
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.geometry import to_body_frame
from edge_app.recognition.preprocess import (
    FrameSelection,
    fill_missing,
    normalise_body,
    select_frames,
)

CHANNELS = ("fcc", "fcp", "fci", "fcn", "td")
FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class FeatureConfig:
    """Every knob of the descriptor (recorded in model files). channels: of fcc, fcp, fci, fcn,
    td; co: corresponding joints only; center: joint subtracted (None: none; per frame with
    center_per_frame); scale "torso": by the neck–hip length; weights: per channel after block
    normalisation; body_frame: each segment in its body frame first (``to_body_frame``)."""

    channels: tuple[str, ...] = ("fcc", "fcp", "fci")
    co: bool = False
    center: str | None = None
    center_per_frame: bool = False
    scale: str | None = None
    frames: FrameSelection = "all"
    n_frames: int = 20
    td_relative: bool = True
    weights: dict[str, float] = field(default_factory=dict)
    body_frame: bool = False

    def validate(self) -> None:
        bad = [c for c in self.channels if c not in CHANNELS]
        if bad or not self.channels:
            raise RecognitionError(
                f"channels {list(self.channels)}; allowed: {', '.join(CHANNELS)}")
        if self.frames not in ("all", "uniform", "energy"):
            raise RecognitionError(f"frames={self.frames!r}; allowed: all, uniform, energy")
        if self.scale not in (None, "torso"):
            raise RecognitionError(f"scale={self.scale!r}; allowed: None, 'torso'")
        unknown = set(self.weights) - set(self.channels)
        if unknown:
            raise RecognitionError(f"weights for channels not used: {sorted(unknown)}")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FeatureConfig:
        d = dict(d)
        d["channels"] = tuple(d["channels"])
        return cls(**d)


def _joint(joints: FloatArray, names: tuple[str, ...], name: str) -> FloatArray:
    """(T, 3) track of a named joint; hip_center is synthesised from the hips when absent."""
    if name in names:
        return joints[:, names.index(name)]
    if name == "hip_center" and {"left_hip", "right_hip"} <= set(names):
        hips = joints[:, names.index("left_hip")] + joints[:, names.index("right_hip")]
        return (hips * 0.5).astype(np.float32)
    raise RecognitionError(f"joint {name!r} is not in this joint set ({', '.join(names)})")


def prepare(joints: npt.ArrayLike, joint_set: str, config: FeatureConfig) -> FloatArray:
    """Cleaned, normalised, frame-selected joints (N, J, 3)."""
    arr = fill_missing(joints)
    names = joint_names(joint_set)
    if arr.shape[1] != len(names):
        raise SegmentError(f"segment has {arr.shape[1]} joints; joint set {joint_set!r} has "
                           f"{len(names)}")
    if config.body_frame:
        arr = to_body_frame(arr, joint_set)
    origin = None if config.center is None else _joint(arr, names, config.center)
    size = None
    if config.scale == "torso":
        torso = _joint(arr, names, "neck") - _joint(arr, names, "hip_center")
        size = float(np.linalg.norm(torso, axis=-1).mean())
    out = normalise_body(arr, origin, size, per_frame=config.center_per_frame)
    return select_frames(out, config.frames, config.n_frames)


def block_sizes(config: FeatureConfig, n_joints: int) -> list[int]:
    return [ej.channel_dims(c, n_joints, config.co) for c in config.channels]


def describe(joints: npt.ArrayLike, joint_set: str, config: FeatureConfig) -> FloatArray:
    """Descriptors (N, D) float32 of one segment; channels in ``config.channels`` order."""
    prepared = prepare(joints, joint_set, config)
    return describe_prepared(prepared, config)


def describe_prepared(p: FloatArray, config: FeatureConfig) -> FloatArray:
    blocks = []
    for c in config.channels:
        if c == "fcc":
            blocks.append(ej.fcc(p))
        elif c == "fcp":
            blocks.append(ej.fcp(p, config.co))
        elif c == "fcn":
            blocks.append(ej.fcn(p, config.co))
        elif c == "fci":
            blocks.append(ej.fci(p, config.co))
        else:
            blocks.append(ej.td(p, config.td_relative))
    return np.concatenate(blocks, axis=1).astype(np.float32)
