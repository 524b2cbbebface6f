"""NanoDet pre- and post-processing as upstream (RangiLyu/nanodet v0.x) does it: letterbox into
the square input, (BGR − mean) / std, NCHW float32; decode: per stride s, points at cell centres,
box sides the expectation of a softmax over reg_max + 1 bins × s, 1000 points a level, per-class
NMS (IoU 0.6), at most 100 boxes.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from edge_app.detection.boxes import batched_nms

FloatArray = npt.NDArray[np.float32]
Resize = Literal["letterbox", "stretch"]

MEAN_BGR = np.array([103.53, 116.28, 123.675], np.float32)
STD_BGR = np.array([57.375, 57.12, 58.395], np.float32)
# (x - mean) / std as one multiply-add per channel written straight into the NCHW planes
# (OpenCV on each split channel: ~0.4 ms at 416 instead of ~5 ms for NumPy's float HWC
# temporaries and the transposing copy).
_SCALE = [float(v) for v in 1.0 / STD_BGR.astype(np.float64)]
_SHIFT = [float(v) for v in -MEAN_BGR.astype(np.float64) / STD_BGR.astype(np.float64)]
NMS_PRE = 1000
MAX_DETECTIONS = 100


def resize_matrix(width: int, height: int, size: int, resize: Resize = "letterbox"
                  ) -> npt.NDArray[np.float64]:
    """2×3 affine from original pixels to the size×size network input."""
    if resize == "stretch":
        return np.array([[size / width, 0.0, 0.0], [0.0, size / height, 0.0]])
    r = min(size / width, size / height)
    return np.array([[r, 0.0, 0.5 * size - r * width / 2.0],
                     [0.0, r, 0.5 * size - r * height / 2.0]])


def preprocess(bgr: npt.NDArray[np.uint8], size: int, resize: Resize = "letterbox"
               ) -> tuple[FloatArray, npt.NDArray[np.float64]]:
    """(1, 3, size, size) float32 network input and the 2×3 affine that made it."""
    h, w = bgr.shape[:2]
    m = resize_matrix(w, h, size, resize)
    img = cv2.warpAffine(bgr, m, (size, size), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    x = np.empty((1, 3, size, size), np.float32)
    for c, plane in enumerate(cv2.split(img)):  # x = plane * scale + shift, as float32
        cv2.addWeighted(plane, _SCALE[c], plane, 0.0, _SHIFT[c], dst=x[0, c], dtype=cv2.CV_32F)
    return x, m


def dfl_distances(reg: FloatArray, stride: int) -> FloatArray:
    """(N, 4·(reg_max+1)) logits → (N, 4) distances in input pixels (softmax expectation × s)."""
    n, ch = reg.shape
    bins = ch // 4
    logits = reg.reshape(n, 4, bins).astype(np.float32)
    logits = logits - logits.max(axis=2, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(axis=2, keepdims=True)
    return (p @ np.arange(bins, dtype=np.float32)) * np.float32(stride)


@functools.lru_cache(maxsize=32)
def anchor_points(size: int, stride: int) -> FloatArray:
    """(N, 2) x, y of a level's anchor points, row-major (cached, read-only)."""
    cells = size // stride
    xs = (np.arange(cells, dtype=np.float32) + 0.5) * stride
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    pts.flags.writeable = False
    return pts


def decode(levels: Sequence[tuple[int, FloatArray, FloatArray]], size: int,
           class_ids: npt.NDArray[np.intp], score_threshold: float, iou_threshold: float = 0.6
           ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.intp]]:
    """Boxes (K, 4) xyxy in input pixels, scores (K,), class ids (K,), best first, of
    ``levels`` (stride, scores (N, C), box logits (N, 4·(reg_max+1))); only ``class_ids``."""
    all_boxes, all_scores, all_cls = [], [], []
    for stride, cls, reg in levels:
        cls = cls[:, class_ids]
        pts = anchor_points(size, stride)
        best = cls.max(axis=1) if cls.shape[1] else np.zeros(cls.shape[0], np.float32)
        above = np.flatnonzero(best > score_threshold)
        if above.size > NMS_PRE:
            # Upstream keeps the NMS_PRE best points before thresholding; when no more than
            # NMS_PRE points pass the threshold they are all among those, so the sort is needed
            # only here.
            above = np.sort(np.argsort(-best, kind="stable")[:NMS_PRE])
            above = above[best[above] > score_threshold]
        cls, reg, pts = cls[above], reg[above], pts[above]
        rows, cols = np.nonzero(cls > score_threshold)
        if rows.size == 0:
            continue
        d = dfl_distances(reg[rows], stride)
        p = pts[rows]
        boxes = np.concatenate([p - d[:, :2], p + d[:, 2:]], axis=1).clip(0, size)
        all_boxes.append(boxes)
        all_scores.append(cls[rows, cols])
        all_cls.append(class_ids[cols])
    if not all_boxes:
        return (np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.intp))
    boxes = np.concatenate(all_boxes).astype(np.float32)
    scores = np.concatenate(all_scores).astype(np.float32)
    cls_ids = np.concatenate(all_cls).astype(np.intp)
    # per-class NMS first, then at most MAX_DETECTIONS (not OpenCV's top_k: boxes.py)
    keep = batched_nms(boxes, scores, cls_ids, iou_threshold, MAX_DETECTIONS)
    return boxes[keep], scores[keep], cls_ids[keep]


def to_original(boxes: FloatArray, m: npt.NDArray[np.float64], width: int, height: int
                ) -> FloatArray:
    """Boxes from network-input pixels back to the original image's pixels (clipped)."""
    sx, tx, sy, ty = m[0, 0], m[0, 2], m[1, 1], m[1, 2]
    out = np.empty_like(boxes)
    out[:, [0, 2]] = ((boxes[:, [0, 2]] - tx) / sx).clip(0, width)
    out[:, [1, 3]] = ((boxes[:, [1, 3]] - ty) / sy).clip(0, height)
    return out
