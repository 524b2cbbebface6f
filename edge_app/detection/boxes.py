"""Box geometry in image pixels: IoU and per-class NMS. Boxes are ``(x1, y1, x2, y2)``,
continuous coordinates (area (x2 − x1)·(y2 − y1), no "+1 pixel").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x1, y1, x2, y2) boxes; 0 when both are empty."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def batched_nms(boxes_xyxy: npt.NDArray[np.floating], scores: npt.NDArray[np.floating],
                class_ids: npt.NDArray[np.integer], iou_threshold: float,
                max_keep: int | None = None) -> npt.NDArray[np.intp]:
    """Indices kept by greedy per-class NMS (IoU > ``iou_threshold`` dropped), best first, at
    most ``max_keep``; boxes_xyxy (N, 4), scores (N,), class_ids (N,). Run on the best M
    candidates, M growing until ``max_keep`` are kept (greedy NMS decides each from the better
    ones only; a full run on 10^5 candidates takes a minute)."""
    n = int(boxes_xyxy.shape[0])
    if n == 0:
        return np.zeros(0, np.intp)
    b = np.asarray(boxes_xyxy, np.float64)
    # OpenCV keeps the classes apart by shifting each box by class id × (largest coordinate + 1),
    # which only separates them when no coordinate is negative: move them all there first (a
    # translation leaves every IoU as it is).
    b = b - min(0.0, float(b.min()))
    # OpenCV takes Rect2d (x, y, width, height) as float64 (a float array keeps the Rect2d
    # overload: no rounding to int pixels) and computes the IoU without "+1".
    xywh = np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1)
    s = np.asarray(scores, np.float32)
    c = np.asarray(class_ids, np.int32)
    top = n if max_keep is None else min(n, 4 * max(max_keep, 1))
    nms: Any = cv2.dnn.NMSBoxesBatched  # typed for sequences; takes the arrays as they are
    while True:
        keep = nms(xywh, s, c, score_threshold=-np.inf, nms_threshold=float(iou_threshold),
                   top_k=0 if top >= n else top)
        kept = np.asarray(keep, np.intp).reshape(-1)
        if max_keep is None or top >= n or kept.size >= max_keep:
            return kept if max_keep is None else kept[:max_keep]
        top = min(n, top * 4)
