"""Re-viewing skeletons from another camera: a robot's camera at its own height, pitch and roll.

Joints are metres in the optical frame of the recording camera (x right, y down, z forward),
shape (..., J, 3). That camera is taken as level at ``source_height_m`` above the floor; the new
camera sits straight above (or below) it at ``height_m`` and is pitched (``pitch_rad`` > 0 looks
down) and rolled as in the ``calibration`` package (``geometry.up_from_attitude``). The joints
are moved by the rigid transform p' = Rᵀ (p − c), c = (0, −(height_m − source_height_m), 0) the
new camera's centre in the old frame and R = ``geometry.gravity_rotation`` of its up: the
rotation is ``geometry.tilted``'s (``geometry.gravity_rotation`` of the same attitude undoes it).

The descriptors are centred on the first frame's hips and scaled by the torso, so the height
moves nothing they see; the pitch and roll turn the body, which they do see.

**Augmentation** (``NBNNClassifier(augment_views=N)``): each training sequence is also seen from
N cameras drawn for it (``draw_views``): height 0.8-1.5 m, pitch 0-35°, roll ±5° (a robot's
camera), from a generator seeded by (seed, the sequence's content): the same sequence gets the
same views in every fold and every run, whatever else is in the training set.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.geometry import tilted

FloatArray = npt.NDArray[np.float32]

SOURCE_HEIGHT_M = 1.0  # the recording camera's assumed height (a Kinect on a table or tripod)
HEIGHT_RANGE_M = (0.8, 1.5)  # a robot's camera
PITCH_RANGE_DEG = (0.0, 35.0)
ROLL_RANGE_DEG = (-5.0, 5.0)


@dataclass(frozen=True)
class CameraView:
    """A camera's attitude and height: pitch > 0 looks down, roll > 0 turns the image
    clockwise (``calibration``'s convention), height above the floor in metres."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    height_m: float = SOURCE_HEIGHT_M

    def to_json(self) -> dict[str, float]:
        return {"pitch_deg": round(math.degrees(self.pitch_rad), 3),
                "roll_deg": round(math.degrees(self.roll_rad), 3),
                "height_m": round(self.height_m, 4)}


def seen_from(joints: npt.ArrayLike, view: CameraView,
              source_height_m: float = SOURCE_HEIGHT_M) -> FloatArray:
    """Joints (..., J, 3) of a level camera at ``source_height_m`` as ``view`` sees them (a rigid
    transform; NaN joints stay NaN)."""
    arr = np.asarray(joints, dtype=np.float32)
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise RecognitionError(f"joints of shape {arr.shape}; expected (..., J, 3) in metres")
    centre = np.array([0.0, -(view.height_m - source_height_m), 0.0], np.float32)
    return tilted(arr - centre, view.pitch_rad, view.roll_rad)


def sequence_key(joints: npt.ArrayLike) -> int:
    """A number that identifies a sequence by its content (CRC-32 of its float32 joints)."""
    return zlib.crc32(np.ascontiguousarray(joints, dtype=np.float32).tobytes())


def draw_views(n_views: int, seed: int, key: int) -> list[CameraView]:
    """``n_views`` cameras drawn uniformly from a robot's ranges (``HEIGHT_RANGE_M``,
    ``PITCH_RANGE_DEG``, ``ROLL_RANGE_DEG``) by a generator seeded with (seed, key)."""
    if n_views < 0:
        raise RecognitionError(f"augment_views={n_views}; must be >= 0 (0 = no augmentation)")
    rng = np.random.default_rng([seed, key])
    out = []
    for _ in range(n_views):
        h, p, r = rng.uniform(*HEIGHT_RANGE_M), rng.uniform(*PITCH_RANGE_DEG), \
            rng.uniform(*ROLL_RANGE_DEG)
        out.append(CameraView(math.radians(p), math.radians(r), float(h)))
    return out


def augmented_views(segment: npt.ArrayLike, n_views: int, seed: int) -> list[FloatArray]:
    """The ``n_views`` re-viewed copies (T, J, 3) of one training segment (``draw_views``
    keyed by its content)."""
    arr = np.asarray(segment, dtype=np.float32)
    return [seen_from(arr, v) for v in draw_views(n_views, seed, sequence_key(arr))]


def with_views(segments: Sequence[npt.ArrayLike], n_views: int, seed: int
               ) -> tuple[list[FloatArray], npt.NDArray[np.intp]]:
    """The training segments followed by their views (segment 0's N views, then segment 1's,
    …), and for each output the index of the segment it came from."""
    out = [np.asarray(s, dtype=np.float32) for s in segments]
    source = list(range(len(out)))
    for i, seg in enumerate(list(out)):
        views = augmented_views(seg, n_views, seed)
        out += views
        source += [i] * len(views)
    return out, np.array(source, np.intp)
