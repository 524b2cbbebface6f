"""The ``dataset:`` backend: a skeleton-dataset/1 folder replayed as skeleton-only frames.

``dataset:DIR`` plays every sequence in sequences.csv order back to back; ``dataset:DIR#ID`` one
sequence. Frame i (running over all sequences played) has seq = i and t_ns = i × 1e9 / fps
(integer, exact), one Skeleton(track_id=0) with confidence 1 where the joint is finite, else 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from drivers import skeleton_dataset
from drivers.errors import InvalidOption, SourceNotFound
from drivers.source import BaseSource, Pacer
from drivers.types import Frame, Skeleton


class DatasetSource(BaseSource):
    """Skeleton-only frames of one or all sequences; fps None = the dataset's own rate;
    realtime paces frames to t_ns. t_host_ns equals t_ns (there is no receive time)."""

    kind = "replay"

    def __init__(self, uri: str, rest: str, *, fps: float | None = None,
                 realtime: bool = False) -> None:
        super().__init__(uri)
        self.rest = rest
        self.fps = fps
        self.realtime = realtime
        self._dataset: skeleton_dataset.SkeletonDataset | None = None
        self._ids: list[str] = []
        self._fps = Fraction(0)

    def _open(self) -> None:
        root, seq_id = _split(self.rest)
        if not root:
            raise SourceNotFound(f"{self.uri!r} names no folder; use dataset:DIR or "
                                 "dataset:DIR#SEQUENCE_ID")
        ds = skeleton_dataset.load(root)
        fps = ds.fps if self.fps is None else self.fps
        if isinstance(fps, bool) or not isinstance(fps, int | float) \
                or not 0 < float(fps) < math.inf:
            raise InvalidOption(f"fps={fps!r} for {self.uri!r}; use a frame rate > 0 "
                                "(or None for the dataset's own)")
        self._ids = [ds.sequence(seq_id).id] if seq_id else [s.id for s in ds.sequences]
        self._fps = Fraction(float(fps))
        self._dataset = ds

    def _frames(self) -> Iterator[Frame]:
        ds = self._dataset
        assert ds is not None
        joint_set, device_id = ds.joint_set, f"dataset:{ds.name}"
        num, den = self._fps.numerator, self._fps.denominator
        pacer = Pacer() if self.realtime else None
        i = 0
        for seq_id in self._ids:
            joints = ds.joints(seq_id)  # float32 (T, J, 3), metres
            finite = np.all(np.isfinite(joints), axis=2)  # (T, J)
            conf = np.where(finite, np.float32(1), np.float32(0)).astype(np.float32)
            for k in range(joints.shape[0]):
                t_ns = i * 1_000_000_000 * den // num
                if pacer is not None:
                    pacer.wait(t_ns)
                yield Frame(seq=i, t_ns=t_ns, t_host_ns=t_ns,
                            skeletons=(Skeleton(0, joint_set, joints[k], conf[k]),),
                            device_id=device_id, source_kind="replay",
                            meta={"sequence": seq_id, "frame": str(k)})
                i += 1


def _split(rest: str) -> tuple[str, str]:
    """``DIR#ID`` → (DIR, ID); a folder whose own name holds '#' is taken whole."""
    root, sep, seq_id = rest.rpartition("#")
    if not sep or Path(rest).is_dir():
        return rest, ""
    return root, seq_id


def open_dataset(uri: str, rest: str, fps: float | None = None,
                 realtime: bool = False) -> DatasetSource:
    """Factory for ``dataset:DIR`` / ``dataset:DIR#ID``; returns an unopened source."""
    return DatasetSource(uri, rest, fps=fps, realtime=realtime)
