"""Objects the hands can touch, as ``ObjectObservation``s (name, centre and half-extents, metres,
optical frame): detector boxes lifted with registered depth, ArUco-tagged objects, static zones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.schema import Calibration
from drivers.types import Intrinsics
from edge_app.detection import Detection2D
from edge_app.detection.boxes import box_iou
from edge_app.errors import EdgeAppError

FloatArray = npt.NDArray[np.float64]


class ObjectError(EdgeAppError, ValueError):
    """Bad object input: a box outside the image, depth of the wrong type, a bad zone."""


@dataclass(frozen=True, eq=False)
class ObjectObservation:
    """An object at a time: centre_m (3,), half_extent_m (3,), both metres, optical frame."""

    name: str
    centre_m: FloatArray
    half_extent_m: FloatArray
    source: str  # "detector", "marker" or "zone"
    score: float = 1.0

    def distance_m(self, points_m: npt.ArrayLike) -> FloatArray:
        """Euclidean distance (…,) from points (…, 3) to the box (0 inside)."""
        p = np.asarray(points_m, dtype=np.float64)
        outside = np.maximum(np.abs(p - self.centre_m) - self.half_extent_m, 0.0)
        return np.linalg.norm(outside, axis=-1)


def _check_depth(depth_mm: npt.NDArray[Any]) -> None:
    if depth_mm.dtype != np.uint16 or depth_mm.ndim != 2:
        raise ObjectError(f"depth of dtype {depth_mm.dtype} and shape {depth_mm.shape}; expected "
                          "uint16 (H, W) millimetres, registered to the color image")


def lift_box(name: str, box_xyxy: Sequence[float], depth_mm: npt.NDArray[np.uint16],
             k: Intrinsics, score: float = 1.0, shrink: float = 0.5,
             percentile: float = 30.0) -> ObjectObservation | None:
    """A detector box in registered depth → a 3D observation, or None without valid depth in its
    centre (``shrink`` of its sides); depth: a low percentile (the object is before the wall)."""
    _check_depth(depth_mm)
    h, w = depth_mm.shape
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    if not (x2 > x1 and y2 > y1):
        raise ObjectError(f"box {list(box_xyxy)} of {name!r} has no area; expected x1<x2, y1<y2")
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    hw, hh = (x2 - x1) * shrink / 2, (y2 - y1) * shrink / 2
    u0, u1 = int(max(0, np.floor(cx - hw))), int(min(w, np.ceil(cx + hw)))
    v0, v1 = int(max(0, np.floor(cy - hh))), int(min(h, np.ceil(cy + hh)))
    patch = depth_mm[v0:v1, u0:u1]
    valid = patch[patch > 0]
    if valid.size == 0:
        return None
    z = float(np.percentile(valid, percentile)) / 1000.0
    centre = np.array([(cx - k.cx) * z / k.fx, (cy - k.cy) * z / k.fy, z])
    half = np.array([(x2 - x1) / 2 * z / k.fx, (y2 - y1) / 2 * z / k.fy,
                     min((x2 - x1) / 2 * z / k.fx, (y2 - y1) / 2 * z / k.fy)])
    return ObjectObservation(name, centre, half, "detector", score)


def detect_markers(color_bgr: npt.NDArray[np.uint8], k: Intrinsics,
                   tags: dict[int, tuple[str, float]], dictionary: str = "DICT_4X4_50"
                   ) -> list[ObjectObservation]:
    """ArUco-tagged objects (``tags``: id → (name, side in metres)), posed from the marker's
    corners (solvePnP, no depth); unknown ids are ignored."""
    import cv2

    if color_bgr.dtype != np.uint8 or color_bgr.ndim != 3:
        raise ObjectError(f"color of dtype {color_bgr.dtype}, shape {color_bgr.shape}; expected "
                          "uint8 (H, W, 3) BGR")
    try:
        dict_id = getattr(cv2.aruco, dictionary)
    except AttributeError:
        raise ObjectError(f"ArUco dictionary {dictionary!r} does not exist; e.g. DICT_4X4_50"
                          ) from None
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dict_id),
                                       cv2.aruco.DetectorParameters())
    corners, ids, _ = detector.detectMarkers(color_bgr)
    out: list[ObjectObservation] = []
    if ids is None:
        return out
    kmat = k.matrix()
    dist = np.array(k.distortion, dtype=np.float64) if k.distortion else np.zeros(5)
    for c, marker_id in zip(corners, ids.ravel(), strict=True):
        if int(marker_id) not in tags:
            continue
        name, side = tags[int(marker_id)]
        s = side / 2
        obj = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], dtype=np.float64)
        ok, _, tvec = cv2.solvePnP(obj, c.reshape(4, 2).astype(np.float64), kmat, dist,
                                   flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if ok:
            out.append(ObjectObservation(name, tvec.ravel().astype(np.float64),
                                         np.full(3, s), "marker"))
    return out


def zone_observations(cal: Calibration) -> list[ObjectObservation]:
    """The calibration's zones (fridge door, shelf) as boxes bounding their camera-frame corners."""
    out = []
    for zone in cal.zones:
        corners = np.asarray(cal.zone_corners_camera(zone), dtype=np.float64)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        if np.any(hi - lo <= 0):
            raise ObjectError(f"zone {zone.name!r} has a non-positive size {hi - lo}; fix it in "
                              "the calibration file (edge-calibrate --zone ...)")
        out.append(ObjectObservation(zone.name, (lo + hi) / 2, (hi - lo) / 2, "zone"))
    return out


def hand_regions(joints_m: npt.ArrayLike, joint_set: str, k: Intrinsics, size_m: float = 0.5,
                 min_px: int = 96, hands: Sequence[str] = ("left_wrist", "right_wrist")
                 ) -> list[tuple[int, int, int, int]]:
    """Square pixel boxes (x0, y0, x1, y1) around the hands, ``size_m`` wide at the hand's depth
    (≥ ``min_px``), clipped to the image: a held object too small in the full frame."""
    from drivers.joints import joint_names

    names = joint_names(joint_set)
    j = np.asarray(joints_m, dtype=np.float64)
    out = []
    for hand in hands:
        if hand not in names:
            continue
        p = j[names.index(hand)]
        if not (np.all(np.isfinite(p)) and p[2] > 0.1):
            continue
        u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
        half = max(min_px, int(k.fx * size_m / p[2])) // 2
        x0, y0 = int(max(0, u - half)), int(max(0, v - half))
        x1, y1 = int(min(k.width, u + half)), int(min(k.height, v + half))
        if x1 - x0 >= 16 and y1 - y0 >= 16:
            out.append((x0, y0, x1, y1))
    return out


def detect_in_regions(detect: Callable[[npt.NDArray[np.uint8]], list[Detection2D]],
                      color_bgr: npt.NDArray[np.uint8],
                      regions: Sequence[tuple[int, int, int, int]], per_region: int = 1
                      ) -> list[Detection2D]:
    """``detect`` on each region, boxes in full-frame pixels: the ``per_region`` best of each,
    boxes cut by the crop's edge dropped, same-label boxes overlapping by IoU > 0.5 merged."""
    h, w = color_bgr.shape[:2]
    found = []
    for x0, y0, x1, y1 in regions:
        def whole(d: Detection2D, x0: int = x0, y0: int = y0, x1: int = x1, y1: int = y1) -> bool:
            bx = d.box_xyxy
            return not ((x0 > 0 and bx[0] <= 1) or (y0 > 0 and bx[1] <= 1)
                        or (x1 < w and bx[2] >= x1 - x0 - 2) or (y1 < h and bx[3] >= y1 - y0 - 2))

        best = sorted((d for d in detect(np.ascontiguousarray(color_bgr[y0:y1, x0:x1]))
                       if whole(d)), key=lambda d: -d.score)[:per_region]
        for d in best:
            bx = d.box_xyxy
            found.append(replace(d, box_xyxy=(bx[0] + x0, bx[1] + y0, bx[2] + x0, bx[3] + y0)))
    found.sort(key=lambda d: -d.score)
    kept: list[Detection2D] = []
    for d in found:
        if all(k.label != d.label or box_iou(k.box_xyxy, d.box_xyxy) <= 0.5 for k in kept):
            kept.append(d)
    return kept

