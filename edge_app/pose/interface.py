"""What the runtime needs of a skeleton tracker."""

from __future__ import annotations

from typing import Protocol

from drivers.types import Frame, Skeleton


class Tracker(Protocol):
    """Skeletons (optical frame, metres) of a frame with color, registered depth, intrinsics."""

    def track_frame(self, frame: Frame) -> tuple[Skeleton, ...]: ...
