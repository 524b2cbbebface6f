"""What flows through the driver layer: frozen dataclasses, one coordinate convention.

Joints are metres in the camera optical frame (x right, y down, z forward, ROS REP 103). Depth is
uint16 millimetres (0 = invalid). Color is uint8 BGR. Times are integer nanoseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

SourceKind = Literal["live", "replay"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the image the depth is registered to (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()
    distortion_model: str = "plumb_bob"

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_rad: float, vfov_rad: float) -> Intrinsics:
        """Intrinsics from a field of view (OpenNI2 gives FOV, not K): fx = w / (2 tan(hfov/2))."""
        fx = width / (2.0 * math.tan(hfov_rad / 2.0))
        fy = height / (2.0 * math.tan(vfov_rad / 2.0))
        return cls(fx=fx, fy=fy, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
                   width=width, height=height)

    def matrix(self) -> npt.NDArray[np.float64]:
        """3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class Skeleton:
    """One tracked person.

    joints_m: float32 (J, 3), metres, optical frame; NaN rows mark joints not tracked.
    confidence: float32 (J,) in [0, 1].
    """

    track_id: int
    joint_set: str
    joints_m: npt.NDArray[np.float32]
    confidence: npt.NDArray[np.float32]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (self.track_id == other.track_id and self.joint_set == other.joint_set
                and np.array_equal(self.joints_m, other.joints_m, equal_nan=True)
                and np.array_equal(self.confidence, other.confidence, equal_nan=True))

    __hash__ = None  # type: ignore[assignment]

    def joints_in(self, joint_set: str) -> npt.NDArray[np.float32]:
        """Joints (J', 3) in ``joint_set`` (drivers.joints.adapt); the array itself if the same."""
        if joint_set == self.joint_set:
            return self.joints_m
        from drivers.joints import adapt

        return adapt(self.joints_m, self.joint_set, joint_set)


@dataclass(frozen=True, eq=False)
class Frame:
    """One synchronised sample from a source.

    seq: device frame number (gaps mean drops); t_ns: device time; t_host_ns: host monotonic
    receive time. depth_mm: uint16 (H, W) or None; color_bgr: uint8 (H, W, 3) or None.
    """

    seq: int
    t_ns: int
    t_host_ns: int
    depth_mm: npt.NDArray[np.uint16] | None = None
    color_bgr: npt.NDArray[np.uint8] | None = None
    depth_registered: bool = False
    intrinsics: Intrinsics | None = None
    skeletons: tuple[Skeleton, ...] = ()
    device_id: str = ""
    source_kind: SourceKind = "live"
    meta: dict[str, str] = field(default_factory=dict)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Frame):
            return NotImplemented

        def same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
            if a is None or b is None:
                return a is b
            return a.dtype == b.dtype and np.array_equal(a, b)

        return (self.seq == other.seq and self.t_ns == other.t_ns
                and self.t_host_ns == other.t_host_ns
                and same(self.depth_mm, other.depth_mm) and same(self.color_bgr, other.color_bgr)
                and self.depth_registered == other.depth_registered
                and self.intrinsics == other.intrinsics and self.skeletons == other.skeletons
                and self.device_id == other.device_id and self.source_kind == other.source_kind
                and self.meta == other.meta)

    __hash__ = None  # type: ignore[assignment]

    @property
    def channels(self) -> tuple[str, ...]:
        """Names of the data this frame carries: depth, color, skeletons."""
        out = []
        if self.depth_mm is not None:
            out.append("depth")
        if self.color_bgr is not None:
            out.append("color")
        if self.skeletons:
            out.append("skeletons")
        return tuple(out)
