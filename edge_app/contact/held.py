"""What the hands hold, shared by the detection and contact stages: the detector's result placed
in 3D, each detection named as held, and where objects were found (for the schedule).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from drivers.joints import joint_names
from drivers.types import Frame, Skeleton
from edge_app.contact.detector import HANDS, ContactDetector
from edge_app.contact.objects import ObjectObservation, lift_box
from edge_app.detection import Detection2D
from edge_app.errors import EdgeAppError


@dataclass(frozen=True)
class Placement:
    """The detector's result on one frame, ``position_m`` and ``held_as`` filled in;
    ``observations[i]``: of detection ``index[i]``; ``held``: index → held name; ``unplaced``:
    detections without depth."""

    objects: tuple[Detection2D, ...]
    observations: tuple[ObjectObservation, ...] = ()
    index: tuple[int, ...] = ()
    held: Mapping[int, str] = field(default_factory=dict)
    unplaced: int = 0


class HeldObjects:
    """``place(frame, skeleton, objects)``, cached per frame; ``contact`` decides what is held."""

    def __init__(self, contact: ContactDetector) -> None:
        self.contact = contact
        self.renamed = 0  # detections taken for the held object under another name
        self._key: tuple[int, int] | None = None  # (seq, t_ns) of the cached placement
        self._cached: Placement | None = None
        self._result: tuple[Detection2D, ...] | None = None  # the result being placed, as
        self._first: tuple[Detection2D, ...] | None = None  # given and as first placed
        self._held_ever: set[int] = set()  # its detections held on any frame so far
        self._found: dict[str, tuple[int, np.ndarray]] = {}  # name: (t_ns, centre_m)

    def place(self, frame: Frame, skeleton: Skeleton | None,
              objects: tuple[Detection2D, ...]) -> Placement:
        """The placement of ``objects`` on ``frame``; a new result notes where its objects are."""
        same = objects is self._result or objects is self._first
        if same and self._cached is not None and self._key == (frame.seq, frame.t_ns):
            return self._cached
        if not same:
            self._result, self._first, self._held_ever = objects, None, set()
        p = self._lift(frame, objects)
        if skeleton is not None and p.observations:
            named = self.contact.held_identity(skeleton.joints_m, skeleton.joint_set,
                                               p.observations)
            held = {k: o.name for k, o, before in zip(p.index, named, p.observations, strict=True)
                    if o.name != before.name}
            self.renamed += len(held.keys() - self._held_ever)
            self._held_ever |= held.keys()
            out = tuple(replace(d, held_as=held[k]) if k in held else d
                        for k, d in enumerate(p.objects))
            p = replace(p, objects=out, observations=tuple(named), held=held)
        if self._first is None:
            self._first = p.objects
            for o in p.observations:
                self._found[o.name] = (frame.t_ns, o.centre_m)
        self._key, self._cached = (frame.seq, frame.t_ns), p
        return p

    @staticmethod
    def _lift(frame: Frame, objects: tuple[Detection2D, ...]) -> Placement:
        f = frame
        if not objects or f.depth_mm is None or f.intrinsics is None or (
                f.color_bgr is not None and f.color_bgr.shape[:2] != f.depth_mm.shape):
            return Placement(objects)  # nothing to lift with: not counted as unplaced
        obs, index, placed = [], [], list(objects)
        for k, d in enumerate(objects):
            try:
                o = lift_box(d.label, d.box_xyxy, f.depth_mm, f.intrinsics, d.score)
            except EdgeAppError:
                o = None
            if o is not None:
                obs.append(o)
                index.append(k)
                x, y, z = (round(float(v), 3) for v in o.centre_m)
                placed[k] = replace(d, position_m=(x, y, z))
        return Placement(tuple(placed), tuple(obs), tuple(index),
                         unplaced=len(objects) - len(obs))

    def ever_held(self) -> set[int]:
        """Indices of the current result's detections that were held on some frame."""
        return set(self._held_ever)

    def near(self, t_ns: int, skeleton: Skeleton | None, near_m: float, within_ns: int) -> bool:
        """Whether a wrist is within ``near_m`` of an object found in the last ``within_ns``."""
        placed = [xyz for t0, xyz in self._found.values() if t_ns - t0 <= within_ns]
        if not placed or skeleton is None:
            return False
        names = joint_names(skeleton.joint_set)
        wrists = [skeleton.joints_m[names.index(n)] for n in HANDS if n in names]
        obj = np.asarray(placed, np.float64)
        return any(bool(np.isfinite(w).all()) and float(
            np.linalg.norm(obj - w, axis=1).min()) <= near_m for w in wrists)
