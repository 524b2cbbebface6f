"""Whole-skeleton transforms: the left/right mirror and the gravity-aligned body frame.

Joints: metres, optical frame (x right, y down, z forward), (..., J, 3).

- ``mirror``: x negated, ``left_*`` and ``right_*`` joints swapped (a right-handed drink becomes a
  left-handed one).
- ``gravity_rotation``: rows are the frame's axes in camera coordinates: y down (−``up_cam``), x
  the heading made horizontal (default the camera's x), z = x × y; a level camera: identity.
- ``tilted``: a level camera's skeletons as a pitched and rolled one would see them (benchmarks);
  ``levelled``: the inverse, a camera's skeletons as the level camera at its place would see them
  (the runtime, with the calibration's up direction).
- ``to_body_frame``: a segment in its own frame (``body_up``, ``body_heading``), so any camera
  tilt, roll or yaw gives the same features.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.errors import SegmentError

FloatArray = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@cache
def mirror_permutation(joint_set: str) -> npt.NDArray[np.intp]:
    """Index array (J,): joint j of the mirrored skeleton is joint perm[j] of the original."""
    names = joint_names(joint_set)
    index = {n: i for i, n in enumerate(names)}
    perm = []
    for n in names:
        if n.startswith("left_"):
            other = "right_" + n[5:]
        elif n.startswith("right_"):
            other = "left_" + n[6:]
        else:
            other = n
        # A joint set with a left joint but no right one keeps it in place.
        perm.append(index.get(other, index[n]))
    out = np.array(perm, dtype=np.intp)
    out.setflags(write=False)
    return out


def mirror(joints: npt.ArrayLike, joint_set: str) -> FloatArray:
    """Left/right mirror image (..., J, 3): x negated, left and right joints swapped by name.
    Mirroring twice gives the input back exactly."""
    arr = np.asarray(joints, dtype=np.float32)
    perm = mirror_permutation(joint_set)
    if arr.ndim < 2 or arr.shape[-2:] != (perm.size, 3):
        raise SegmentError(f"joints of shape {arr.shape} do not fit joint set {joint_set!r} "
                           f"(expected (..., {perm.size}, 3))")
    out = arr[..., perm, :].copy()
    out[..., 0] *= -1.0
    return out


def up_from_attitude(pitch_rad: float, roll_rad: float) -> F64:
    """Up (3,) in the optical frame of a camera with this pitch and roll (``calibration``'s
    convention: ``Ry(pitch) @ Rx(roll)`` on a level camera; pitch > 0 looks down)."""
    cp = math.cos(pitch_rad)
    return np.array([-cp * math.sin(roll_rad), -cp * math.cos(roll_rad), -math.sin(pitch_rad)])


def gravity_rotation(up_cam: npt.ArrayLike, heading_cam: npt.ArrayLike | None = None) -> F64:
    """Rotation (3, 3) camera → gravity frame (``p_body = R @ p_cam``); ``heading_cam`` None (or
    parallel to up): the camera's x axis made horizontal, then its z axis."""
    up = np.asarray(up_cam, dtype=np.float64)
    norm = float(np.linalg.norm(up))
    if up.shape != (3,) or not math.isfinite(norm) or norm < 1e-9:
        raise SegmentError(f"up direction {up.tolist()} is not a non-zero 3-vector")
    down = -up / norm
    candidates = [] if heading_cam is None else [np.asarray(heading_cam, dtype=np.float64)]
    # The optical axis's horizontal part, turned to the camera's right (x = y × z). A camera
    # looking straight down has none: then the camera's x axis, made horizontal.
    candidates += [np.cross(down, (0.0, 0.0, 1.0)), np.array([1.0, 0.0, 0.0])]
    for h in candidates:
        x = h - float(h @ down) * down
        n = float(np.linalg.norm(x))
        if n > 1e-6 * max(1.0, float(np.linalg.norm(h))):
            x /= n
            break
    z = np.cross(x, down)
    return np.stack([x, down, z])


def tilted(joints: npt.ArrayLike, pitch_rad: float, roll_rad: float = 0.0) -> FloatArray:
    """Joints (..., J, 3) of a level camera's view as the same camera pitched and rolled would
    see them (the inverse of its ``gravity_rotation``), for the tilted-camera benchmark."""
    arr = np.asarray(joints, dtype=np.float32)
    r = gravity_rotation(up_from_attitude(pitch_rad, roll_rad)).astype(np.float32)
    return (arr @ r).astype(np.float32)


def levelled(joints: npt.ArrayLike, up_cam: npt.ArrayLike) -> FloatArray:
    """Joints (..., J, 3) of a camera whose up direction is ``up_cam`` (3,) as a level camera at
    the same place, facing the same way, would see them (pitch and roll removed; the body's own
    lean kept; NaN joints stay NaN). ``levelled(tilted(j, p, r), up_from_attitude(p, r)) == j``."""
    arr = np.asarray(joints, dtype=np.float32)
    r = gravity_rotation(up_cam).astype(np.float32)
    return (arr @ r.T).astype(np.float32)


def _track(joints: FloatArray, names: tuple[str, ...], *wanted: str) -> FloatArray | None:
    """(T, 3) mean track of the named joints, or None if any is missing from the set."""
    if not all(w in names for w in wanted):
        return None
    return joints[:, [names.index(w) for w in wanted]].mean(axis=1)


def body_up(joints: FloatArray, joint_set: str) -> F64:
    """The vertical of a segment (T, J, 3): the mean hips-centre → neck vector (vectors, not
    directions, are averaged: rotation-equivariant). The trunk axis, not gravity: a bow's mean
    lean is removed too. Chosen by LOSO on MSR Action3D's training subjects (benchmarks)."""
    names = joint_names(joint_set)
    hips = _track(joints, names, "left_hip", "right_hip")
    if hips is None:
        hips = _track(joints, names, "hip_center")
    neck = _track(joints, names, "neck")
    if neck is None:
        neck = _track(joints, names, "left_shoulder", "right_shoulder")
    if hips is None or neck is None:
        raise SegmentError(f"joint set {joint_set!r} has no hips or neck to estimate the "
                           "vertical from; use a variant without /body")
    up = (neck - hips).astype(np.float64).mean(axis=0)
    if not np.all(np.isfinite(up)) or float(np.linalg.norm(up)) < 1e-6:
        return np.array([0.0, -1.0, 0.0])  # a level camera's up (optical y points down)
    return up


def body_heading(joints: FloatArray, joint_set: str) -> F64 | None:
    """The body's right → left axis: the mean of (left − right) hips and shoulders over the
    segment (the camera's +x for a person facing it), or None if the set has neither pair."""
    names = joint_names(joint_set)
    parts = [joints[:, names.index(a)] - joints[:, names.index(b)]
             for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"))
             if a in names and b in names]
    if not parts:
        return None
    return np.mean(np.concatenate(parts), axis=0).astype(np.float64)


def to_body_frame(joints: FloatArray, joint_set: str, up_cam: npt.ArrayLike | None = None,
                  heading: str = "body") -> FloatArray:
    """A segment (T, J, 3) in its body frame (``FeatureConfig.body_frame``): up ``up_cam`` or
    ``body_up``; heading "body" (the person's yaw removed too) or "camera"."""
    if heading not in ("body", "camera"):
        raise SegmentError(f"heading={heading!r}; allowed: body, camera")
    up = body_up(joints, joint_set) if up_cam is None else np.asarray(up_cam, np.float64)
    head = body_heading(joints, joint_set) if heading == "body" else None
    r = gravity_rotation(up, head).astype(np.float32)
    return (joints @ r.T).astype(np.float32)
