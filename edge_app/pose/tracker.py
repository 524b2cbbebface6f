"""Skeleton tracking from RGB-D: 2D pose → depth lifting → One Euro → a stable track id.
Joints are COCO-17, metres, optical frame. While the image is still the model's keypoints are
reused (:class:`StillOptions`); every frame is still lifted with its own depth."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from drivers.types import Frame, Skeleton
from edge_app.pose.errors import PoseInputError
from edge_app.pose.estimator import Person2D, PoseEstimator2D, Square
from edge_app.pose.lifting import LiftOptions, lift
from edge_app.pose.one_euro import OneEuroFilter

JOINT_SET = "coco17"


class TrackId:
    """Single-person track ids: a new id after more than ``lost_timeout_ns`` unseen."""

    def __init__(self, lost_timeout_ns: int = 1_000_000_000, first_id: int = 1) -> None:
        self.lost_timeout_ns = lost_timeout_ns
        self._next = first_id
        self.current: int | None = None
        self._last_seen_ns: int | None = None

    def seen(self, t_ns: int) -> tuple[int, bool]:
        """The id for a sighting at ``t_ns`` and whether it is a new track."""
        new = (self.current is None or self._last_seen_ns is None
               or t_ns - self._last_seen_ns > self.lost_timeout_ns)
        if new:
            self.current, self._next = self._next, self._next + 1
        self._last_seen_ns = t_ns
        assert self.current is not None
        return self.current, new

    def missed(self, t_ns: int) -> None:
        """No person at ``t_ns``: the track ends once the timeout has passed."""
        if self._last_seen_ns is not None and t_ns - self._last_seen_ns > self.lost_timeout_ns:
            self.current = None


@dataclass(frozen=True)
class StillOptions:
    """When the model's previous result is reused: while no ``cell_px`` cell of its input has
    changed its mean colour by more than ``change`` grey levels (0: never), for at most
    ``max_age_s`` of stream time."""

    change: float = 3.0
    max_age_s: float = 0.5
    cell_px: int = 8


def _near(a: Square | None, b: Square | None, tolerance: float = 0.1) -> bool:
    """Whether two model squares (None: the whole frame) agree within ``tolerance`` × side."""
    if a is None or b is None:
        return a is b
    side = max(a[2], b[2])
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]), abs(a[2] - b[2])) <= tolerance * side


def cell_means(img: npt.NDArray[np.uint8], cell_px: int) -> npt.NDArray[np.int16]:
    """(size / cell_px, size / cell_px, 3) mean colour of each cell of a square image."""
    n = max(1, img.shape[0] // cell_px)
    return np.asarray(cv2.resize(img, (n, n), interpolation=cv2.INTER_AREA), np.int16)


class SkeletonTracker:
    """One person's 3D skeleton per RGB-D frame; min_cutoff_hz/beta: One Euro's; crop: a square
    around the previous keypoints (MoveNet's cropping); still: reuse (None: run every frame)."""

    def __init__(self, estimator: PoseEstimator2D | None = None, *,
                 lift_options: LiftOptions | None = None, lost_timeout_ns: int = 1_000_000_000,
                 min_cutoff_hz: float = 1.0, beta: float = 0.5, crop: bool = True,
                 still: StillOptions | None = None) -> None:
        self.estimator = estimator or PoseEstimator2D()
        self.lift_options = lift_options or LiftOptions()
        self.track = TrackId(lost_timeout_ns)
        self.filter = OneEuroFilter(min_cutoff_hz, beta)
        self.crop = crop
        self.still = still
        self._region: Square | None = None
        self.last_person: Person2D | None = None
        # the model's last run: its input's cell means, the affine, stream time, result
        self._key: tuple[npt.NDArray[np.int16], npt.NDArray[np.float64], int,
                         list[Person2D], Square | None] | None = None
        self.model_runs = 0
        self.reused = 0

    def _people(self, color: npt.NDArray[np.uint8], t_ns: int) -> list[Person2D]:
        """The model's people, or its last result while its input is still."""
        st = self.still
        key = self._key
        want = self._region if self.crop else None
        if st is not None and st.change > 0 and key is not None and (
                0 <= t_ns - key[2] <= st.max_age_s * 1e9) and _near(key[4], want):
            seen = cell_means(self.estimator.warp(color, key[1]), st.cell_px)
            if int(np.abs(seen - key[0]).max()) <= st.change:
                self.reused += 1
                return key[3]
        img, m = self.estimator.model_input(color, want)
        people = self.estimator.estimate_input(img, m)
        self.model_runs += 1
        if st is not None and st.change > 0:
            self._key = (cell_means(img, st.cell_px), m, t_ns, people, want)
        return people

    def track_frame(self, frame: Frame) -> tuple[Skeleton, ...]:
        """Skeletons (zero or one) of a frame with color_bgr, registered depth_mm, intrinsics."""
        color, depth, k = frame.color_bgr, frame.depth_mm, frame.intrinsics
        if color is None or depth is None or k is None:
            missing = [n for n, v in (("color", color), ("depth", depth), ("intrinsics", k))
                       if v is None]
            raise PoseInputError(f"frame {frame.seq} has no {', '.join(missing)}: the skeleton "
                                 "tracker needs color, depth registered to it, and intrinsics")
        if not frame.depth_registered:
            raise PoseInputError(f"frame {frame.seq}: depth is not registered to color, so "
                                 "keypoints cannot take depth from it; enable the source's "
                                 "depth-to-color registration (an openni2: recording whose "
                                 "depth is registered: add ?depth_registered=on to the URI "
                                 "or set source.depth_registered: 'on')")
        if depth.shape != color.shape[:2] or (k.height, k.width) != depth.shape:
            raise PoseInputError(
                f"frame {frame.seq}: depth {depth.shape}, color {color.shape[:2]}, intrinsics "
                f"{k.height}x{k.width} differ; register depth to color at the same resolution")
        people = self._people(color, frame.t_ns)
        if not people:
            self.last_person = None
            self._region = None
            self.track.missed(frame.t_ns)
            return ()
        person = people[0]
        self.last_person = person
        self._region = crop_region(person, color.shape[1], color.shape[0])
        joints, conf = lift(person.xy, person.confidence, depth, k, self.lift_options)
        track_id, new = self.track.seen(frame.t_ns)
        if new:
            self.filter.reset()
        smooth = self.filter(joints, frame.t_ns / 1e9).astype(np.float32)
        return (Skeleton(track_id, JOINT_SET, smooth, conf),)

    def __call__(self, frame: Frame) -> Frame:
        """The frame with the tracked skeletons (a source's own skeletons are kept as they are)."""
        if frame.skeletons:
            return frame
        return dataclasses.replace(frame, skeletons=self.track_frame(frame))


# MoveNet's cropping: around the hips, holding the torso ×1.9 and the confident body ×1.2
_TORSO = (5, 6, 11, 12)  # shoulders, hips (COCO-17 indices)
_MIN_CONF = 0.2


def crop_region(person: Person2D, width: int, height: int) -> Square | None:
    """The square to feed the model on the next frame, or None for the whole frame."""
    ok = person.confidence > _MIN_CONF
    if not (ok[11] or ok[12]) or not (ok[5] or ok[6]):
        return None
    hips = person.xy[[i for i in (11, 12) if ok[i]]].mean(axis=0)
    cx, cy = float(hips[0]), float(hips[1])
    torso = person.xy[[i for i in _TORSO if ok[i]]]
    body = person.xy[ok]
    half = max(1.9 * float(np.abs(torso - (cx, cy)).max()),
               1.2 * float(np.abs(body - (cx, cy)).max()))
    half = min(half, max(cx, width - cx, cy, height - cy))
    if half * 2 >= max(width, height) or half < 8:
        return None
    return (cx - half, cy - half, 2.0 * half)
