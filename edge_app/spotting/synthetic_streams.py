"""Continuous training streams chained from labelled segments.

Real continuous recordings with labels are few (UTKinect's 20); labelled segments are many
(KARD, Florence3D, MSR Action3D, UTKinect: about 1 500). A chained stream puts a subject's
segments one after another in random order, each at a random speed, with a join before each:
a stretch cut from real unlabelled recordings (background movement), a still stretch (the
last pose held, with tracker-like jitter), or a return to rest (a move to the next segment's
first pose, held). Consecutive pieces are blended over ``blend_s`` seconds (no jump in posture)
and shifted so the hips continue where the last piece left them (no jump in place). Everything
that is not a segment — joins and blends — is background, and each segment's first and last
frame in the stream are exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.recognition.preprocess import resample
from edge_app.spotting.interface import SpottingError

Joints = npt.NDArray[np.float32]
JOINS = ("background", "still", "rest")


@dataclass(frozen=True)
class Piece:
    """Joints (T, J, 3) recorded at ``fps``; ``label``: the action (None: background)."""

    joints: Joints = field(repr=False)
    fps: float
    label: str | None = None


@dataclass(frozen=True)
class ChainOptions:
    """n_actions: segments per stream (at most as many as given); speed: range of playback
    speed factors (1.2 = 20 % faster); gap_s: range of join lengths; blend_s: blend between
    pieces; joins: the kinds of join drawn from (equally likely; "background" needs
    background pieces); jitter_m: per-joint noise of a still pose; fps: the stream's rate
    (0: the caller picks, e.g. the segments' own rate)."""

    n_actions: int = 8
    speed: tuple[float, float] = (0.8, 1.25)
    gap_s: tuple[float, float] = (0.5, 4.0)
    blend_s: float = 0.4
    joins: tuple[str, ...] = JOINS
    jitter_m: float = 0.004
    fps: float = 0.0

    def validate(self) -> None:
        bad = [j for j in self.joins if j not in JOINS]
        if bad or not self.joins:
            raise SpottingError(f"joins {list(self.joins)}; allowed: {', '.join(JOINS)}")
        if not (0 < self.speed[0] <= self.speed[1]) or not (0 <= self.gap_s[0] <= self.gap_s[1]):
            raise SpottingError(f"speed={self.speed}, gap_s={self.gap_s}: need 0 < low ≤ high")
        if self.fps <= 0 or self.blend_s < 0 or self.n_actions < 1:
            raise SpottingError(f"fps={self.fps}, blend_s={self.blend_s}, n_actions="
                             f"{self.n_actions}: need positive fps and actions")


@dataclass(frozen=True)
class ChainedStream:
    """A synthetic stream: joints (T, J, 3) at the chain's ``fps``, and its actions as
    (label, first frame, last frame), inclusive, in stream order."""

    joints: Joints = field(repr=False)
    segments: list[tuple[str, int, int]]


def at_rate(joints: Joints, fps: float, out_fps: float, speed: float = 1.0) -> Joints:
    """A piece resampled from ``fps`` to ``out_fps`` and played ``speed`` times faster: frames
    every ``speed × fps / out_fps`` source frames from the first (linear interpolation; what is
    left after the last whole step is dropped; at least 2 frames)."""
    step = speed * fps / out_fps
    last = joints.shape[0] - 1
    pos = np.arange(0.0, last + 1e-9, step)
    if pos.size < 2:
        pos = np.array([0.0, float(last)])
    return resample(joints.astype(np.float32), pos)


def chain(segments: Sequence[Piece], background: Sequence[Piece], joint_set: str,
          rng: np.random.Generator, options: ChainOptions | None = None) -> ChainedStream:
    """One stream of ``options.n_actions`` of the ``segments`` (drawn without replacement) with
    joins drawn from ``options.joins`` (a background join needs ``background`` pieces: a
    random stretch of the gap's length is cut from one)."""
    opt = options or ChainOptions(fps=segments[0].fps if segments else 30.0)
    opt.validate()
    if not segments or any(p.label is None for p in segments):
        raise SpottingError("chaining needs labelled segments")
    names = joint_names(joint_set)
    hip = _hip(names)
    joins = [j for j in opt.joins if j != "background" or background]
    if not joins:
        raise SpottingError("no join possible: 'background' joins need background pieces")
    order = rng.permutation(len(segments))[:opt.n_actions]
    parts: list[Joints] = []
    out_segments: list[tuple[str, int, int]] = []
    n = 0

    def place(piece: Joints) -> Joints:
        """Shift a piece so its hips continue at the last frame's place (height kept)."""
        if not parts:
            return piece
        off = parts[-1][-1, hip].mean(axis=0) - piece[0, hip].mean(axis=0)
        off[1] = 0.0
        return (piece + off).astype(np.float32)

    def add(piece: Joints, label: str | None = None) -> None:
        nonlocal n
        if parts and opt.blend_s > 0:  # blend from the last frame to the piece's first
            k = round(opt.blend_s * opt.fps)
            if k > 0:
                w = np.linspace(0.0, 1.0, k + 2, dtype=np.float32)[1:-1, None, None]
                parts.append((parts[-1][-1][None] * (1 - w) + piece[0][None] * w)
                             .astype(np.float32))
                n += k
        if label is not None:
            out_segments.append((label, n, n + piece.shape[0] - 1))
        parts.append(piece)
        n += piece.shape[0]

    for i in order:
        seg = segments[int(i)]
        x = at_rate(seg.joints, seg.fps, opt.fps, float(rng.uniform(*opt.speed)))
        gap = round(rng.uniform(*opt.gap_s) * opt.fps)
        kind = joins[int(rng.integers(len(joins)))]
        if gap > 0:  # (before the first segment too: streams start with a join)
            if kind == "background":
                add(place(_background_join(background, gap, opt.fps, rng)))
            else:
                pose = parts[-1][-1] if kind == "still" and parts else place(x)[0]
                held = np.repeat(pose[None], gap, axis=0) + rng.normal(
                    0.0, opt.jitter_m, (gap, *pose.shape)).astype(np.float32)
                add(held.astype(np.float32))
        add(place(x), seg.label)
    joints = np.concatenate(parts).astype(np.float32)
    return ChainedStream(joints, out_segments)


def _background_join(background: Sequence[Piece], gap: int, fps: float,
                     rng: np.random.Generator) -> Joints:
    """A random stretch of ``gap`` frames (all of it when shorter) of a random background
    piece, at ``fps``."""
    b = background[int(rng.integers(len(background)))]
    bx = at_rate(b.joints, b.fps, fps)
    if bx.shape[0] > gap:
        s0 = int(rng.integers(0, bx.shape[0] - gap + 1))
        bx = bx[s0:s0 + gap]
    return bx


def _hip(names: tuple[str, ...]) -> list[int]:
    if "hip_center" in names:
        return [names.index("hip_center")]
    if {"left_hip", "right_hip"} <= set(names):
        return [names.index("left_hip"), names.index("right_hip")]
    raise SpottingError(f"joint set {names} has no hips to place pieces by")
