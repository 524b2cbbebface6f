"""Optional NiTE2 skeleton tracker for OpenNI2 devices (``openni2:...`` with ``nite=True``).

NiTE2 is proprietary and not in Debian: when ``libNiTE2.so`` is missing, ``load()`` raises
BackendUnavailable saying so and pointing at the pose-model tracker. NiTE gives 15 joints in
millimetres with y up; they come out in the canonical15 order (NiTE's hand/foot joints sit at the
wrist/ankle; its torso is the spine) in metres in the optical frame (y down).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from drivers import openni2_lib
from drivers.errors import BackendUnavailable
from drivers.types import Skeleton

_LIB = "libNiTE2.so"
_lock = threading.Lock()

# canonical15 row -> NiTE joint index (NITE_JOINT_*: head 0, neck 1, l/r shoulder 2/3, l/r elbow
# 4/5, l/r hand 6/7, torso 8, l/r hip 9/10, l/r knee 11/12, l/r foot 13/14)
NITE_TO_CANONICAL = (0, 1, 8, 2, 4, 6, 3, 5, 7, 9, 11, 13, 10, 12, 14)
_MM_TO_OPTICAL = np.array([1e-3, -1e-3, 1e-3], dtype=np.float32)  # NiTE: y up, mm


def search_dirs() -> list[Path]:
    """$NITE2_REDIST64, $NITE2_REDIST, then the folders OpenNI2 is looked for in."""
    dirs = [Path(d) for d in (os.environ.get("NITE2_REDIST64"), os.environ.get("NITE2_REDIST"))
            if d]
    return dirs + [d for d in openni2_lib.library_dirs() if d not in dirs]


def find_library() -> Path | None:
    for d in search_dirs():
        if (d / _LIB).is_file():
            return d / _LIB
    return None


def load() -> ModuleType:
    """The initialised ``openni.nite2`` module, or BackendUnavailable with what to do."""
    openni2_lib.load()
    lib = find_library()
    if lib is None:
        searched = ", ".join(str(d) for d in search_dirs())
        raise BackendUnavailable(
            f"NiTE2 skeleton tracking is not available: {_LIB} not found (searched {searched}). "
            "NiTE2 is proprietary and not packaged by Debian; install NiTE 2.2 and set "
            "NITE2_REDIST64 to its Redist folder, or run without nite=True to use the "
            "pose-model skeleton tracker")
    from openni import nite2

    with _lock:
        if not nite2.is_initialized():
            try:
                nite2.initialize(str(lib.parent))
            except Exception as exc:  # the bindings raise a bare InitializationError
                raise BackendUnavailable(f"{lib} could not be initialised ({exc}); is it the "
                                         "64-bit NiTE 2.2 matching OpenNI 2.2?") from None
    return nite2


class NiteTracker:
    """NiTE2's user tracker on an open ``openni.openni2.Device``; ``read()`` → skeletons."""

    def __init__(self, device: Any) -> None:
        self._nite = load()
        self._tracker = self._nite.UserTracker(device)

    def read(self) -> tuple[Skeleton, ...]:
        """Skeletons of the users NiTE tracks now (starts tracking new users)."""
        nite = self._nite
        frame = self._tracker.read_frame()
        out = []
        try:
            for user in frame.users:
                if user.is_new():
                    self._tracker.start_skeleton_tracking(user.id)
                if user.skeleton.state != nite.SkeletonState.NITE_SKELETON_TRACKED:
                    continue
                joints = np.empty((15, 3), dtype=np.float32)
                conf = np.empty(15, dtype=np.float32)
                for row, j in enumerate(NITE_TO_CANONICAL):
                    joint = user.skeleton.joints[j]
                    p = joint.position
                    joints[row] = (p.x, p.y, p.z)
                    conf[row] = joint.positionConfidence
                joints *= _MM_TO_OPTICAL
                joints[conf <= 0] = np.nan
                out.append(Skeleton(track_id=int(user.id), joint_set="canonical15",
                                    joints_m=joints, confidence=np.clip(conf, 0, 1)))
        finally:
            frame.close()
        return tuple(out)

    def close(self) -> None:
        if self._tracker is not None:
            self._tracker.close()
            self._tracker = None
