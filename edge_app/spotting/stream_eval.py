"""Continuous-stream evaluation (PKU-MMD style): spot actions in whole recordings and match them
to the labelled segments.

A detection is a true positive when its label matches a not-yet-matched ground-truth interval
with temporal IoU ≥ θ (detections taken in order of confidence); precision is over detections,
recall over ground truth. Latency: from a matched ground-truth action's end to the detection's
event (the stream time at which it became final).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.registry import create_source
from drivers.skeleton_dataset import Segment, SkeletonDataset
from drivers.types import Frame
from edge_app.spotting.interface import SpottedAction, SpottingError
from edge_app.spotting.prf import prf


@dataclass
class StreamScore:
    precision: float
    recall: float
    f1: float
    latency_s: float
    n_detections: int
    n_ground_truth: int
    per_iou: dict[str, float] = field(default_factory=dict)
    per_class: dict[str, dict[str, float]] = field(default_factory=dict)
    latency_max_s: float = float("nan")

    def to_json(self) -> dict[str, Any]:
        return {"precision": self.precision, "recall": self.recall, "f1": self.f1,
                "latency_s": self.latency_s, "latency_max_s": self.latency_max_s,
                "n_detections": self.n_detections,
                "n_ground_truth": self.n_ground_truth, "f1_at_iou": self.per_iou,
                "per_class": self.per_class}


def interval_iou(a: tuple[int, int], b: tuple[int, int]) -> float:
    """IoU of two inclusive frame intervals."""
    inter = min(a[1], b[1]) - max(a[0], b[0]) + 1
    union = max(a[1], b[1]) - min(a[0], b[0]) + 1
    return max(0, inter) / union if union > 0 else 0.0


def match(dets: Sequence[tuple[str, int, int, float]], truth: Sequence[tuple[str, int, int]],
          theta: float) -> list[tuple[int, int]]:
    """Greedy PKU-MMD matching: (detection index, truth index) pairs."""
    used: set[int] = set()
    pairs = []
    for i in sorted(range(len(dets)), key=lambda k: -dets[k][3]):
        label, s, e, _ = dets[i]
        best, best_iou = -1, theta
        for j, (tl, ts, te) in enumerate(truth):
            if j in used or tl != label:
                continue
            iou = interval_iou((s, e), (ts, te))
            if iou >= best_iou:
                best, best_iou = j, iou
        if best >= 0:
            used.add(best)
            pairs.append((i, best))
    return pairs


def read_frames(ds: SkeletonDataset, seq_id: str) -> list[Frame]:
    """Every frame of one recording, as the dataset source replays it."""
    with create_source(f"dataset:{ds.root}#{seq_id}") as src:
        return list(src.frames())


def score(results: Sequence[tuple[list[SpottedAction], list[Segment]]], fps: float,
          theta: float = 0.5) -> StreamScore:
    """Pool detections and ground truth over recordings."""
    counts: dict[str, list[int]] = {}  # label -> [tp, detections, ground truth] at theta

    def at(th: float, per_class: bool = False) -> tuple[int, int, int, list[float]]:
        tp = n_det = n_gt = 0
        lat: list[float] = []
        for dets, segs in results:
            d = [(x.label, x.seq_start, x.seq_end, x.confidence) for x in dets]
            t = [(g.label, g.start, g.end) for g in segs]
            pairs = match(d, t, th)
            tp += len(pairs)
            n_det += len(d)
            n_gt += len(t)
            lat += [dets[i].t_emit_ns / 1e9 - (segs[j].end / fps) for i, j in pairs]
            if per_class:
                for x in d:
                    counts.setdefault(x[0], [0, 0, 0])[1] += 1
                for g in t:
                    counts.setdefault(g[0], [0, 0, 0])[2] += 1
                for i, _ in pairs:
                    counts[d[i][0]][0] += 1
        return tp, n_det, n_gt, lat

    tp, n_det, n_gt, lat = at(theta, per_class=True)
    p, r, f = prf(tp, n_det, n_gt)
    per = {f"{th:.1f}": round(prf(*at(th)[:3]).f1, 4) for th in (0.1, 0.3, 0.5, 0.7)}
    classes = {k: {name: round(v, 4) for name, v in prf(*c)._asdict().items()}
               | {"n_detections": c[1], "n_ground_truth": c[2]}
               for k, c in sorted(counts.items())}
    return StreamScore(p, r, f, float(np.mean(lat)) if lat else float("nan"), n_det, n_gt, per,
                       classes, float(np.max(lat)) if lat else float("nan"))


def recordings(ds: SkeletonDataset) -> dict[str, list[Segment]]:
    """Continuous recordings (empty label) with their labelled segments."""
    recs: dict[str, list[Segment]] = {s.id: [] for s in ds.sequences if not s.label}
    for seg in ds.segments:
        if seg.id in recs:
            recs[seg.id].append(seg)
    recs = {k: v for k, v in recs.items() if v}
    if not recs:
        raise SpottingError(f"{ds.root} has no continuous recordings with segments.csv; "
                         "evaluate-stream needs e.g. the UTKinect import")
    return recs
