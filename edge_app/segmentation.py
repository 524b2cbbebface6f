"""Rolling-window action spotting on a continuous skeleton stream.

Every ``stride_s`` the last window of each scale is classified; a window is kept when its
confidence (relative margin between the two best class distances) reaches ``min_confidence``
and its length fits the predicted class's mean training duration; overlapping detections are
suppressed (highest confidence wins) and consecutive windows of the same label are merged.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from drivers.joints import adapt
from drivers.types import Frame
from edge_app.errors import SegmentError
from edge_app.recognition.nbnn import NBNNClassifier


@dataclass(frozen=True)
class Detection:
    """An action found in the stream: [t_start_ns, t_end_ns] with its label and confidence."""

    label: str
    t_start_ns: int
    t_end_ns: int
    confidence: float
    seq_start: int
    seq_end: int
    t_emit_ns: int = 0  # stream time at which the detection became final (its event time)


def _iou(a: Detection, b: Detection) -> float:
    inter = min(a.t_end_ns, b.t_end_ns) - max(a.t_start_ns, b.t_start_ns)
    union = max(a.t_end_ns, b.t_end_ns) - min(a.t_start_ns, b.t_start_ns)
    return max(0.0, inter / union) if union > 0 else 0.0


class RollingWindowSpotter:
    """Feeds on frames, yields finished detections (emitted once no later window can beat them).

    scales_s: window lengths in seconds (default: the model's mean training durations,
    clustered into at most three). A window of length w may only report classes whose mean
    duration d has w / d in [1 / fit, fit].
    """

    def __init__(self, model: NBNNClassifier, stride_s: float = 0.5,
                 min_confidence: float = 0.1, scales_s: tuple[float, ...] | None = None,
                 fit: float = 1.6, min_frames: int = 5) -> None:
        self.model = model
        self.stride_ns = int(stride_s * 1e9)
        self.min_confidence = min_confidence
        durations = dict(model.extra_.get("train_durations_s", {}))
        if not durations:
            raise SegmentError("the model records no training durations; retrain it with "
                               "models/build_recogniser.py or pass scales_s")
        self.durations = durations
        if scales_s is None:
            values = np.sort(np.array(list(durations.values())))
            scales_s = tuple(sorted({round(float(q), 1) for q in
                                     np.quantile(values, [0.2, 0.5, 0.85])}))
        self.scales_ns = [int(s * 1e9) for s in scales_s]
        self.fit = fit
        self.min_frames = min_frames
        horizon = max(self.scales_ns) + self.stride_ns
        self._horizon_ns = horizon
        self._buf: collections.deque[tuple[int, int, npt.NDArray[np.float32]]] = \
            collections.deque()
        self._next_ns: int | None = None
        self._pending: list[Detection] = []
        self._last_ns = 0

    def push(self, frame: Frame) -> Iterator[Detection]:
        """Add a frame; yield detections that are final."""
        self._last_ns = frame.t_ns
        if frame.skeletons:
            s = frame.skeletons[0]
            joints = (s.joints_m if s.joint_set == self.model.joint_set
                      else adapt(s.joints_m, s.joint_set, self.model.joint_set))
            self._buf.append((frame.t_ns, frame.seq, joints))
        while self._buf and frame.t_ns - self._buf[0][0] > self._horizon_ns:
            self._buf.popleft()
        if self._next_ns is None:
            self._next_ns = frame.t_ns + self.stride_ns
        if frame.t_ns >= self._next_ns:
            self._next_ns = frame.t_ns + self.stride_ns
            self._classify(frame.t_ns)
        yield from self._flush(frame.t_ns)

    def finish(self) -> Iterator[Detection]:
        yield from self._flush(None)

    def _classify(self, now_ns: int) -> None:
        times = np.array([b[0] for b in self._buf], dtype=np.int64)
        for w in self.scales_ns:
            idx = np.flatnonzero(times >= now_ns - w)
            if idx.size < self.min_frames or now_ns - times[idx[0]] < 0.8 * w:
                continue
            seg = np.stack([self._buf[i][2] for i in idx])
            try:
                label, conf = self.model.predict_with_confidence([seg])
            except SegmentError:
                continue  # tracker lost joints for the whole window: nothing to say
            lab = str(label[0])
            ratio = (w / 1e9) / self.durations.get(lab, w / 1e9)
            if conf[0] < self.min_confidence or not (1 / self.fit <= ratio <= self.fit):
                continue
            self._pending.append(Detection(lab, int(times[idx[0]]), now_ns, float(conf[0]),
                                           self._buf[idx[0]][1], self._buf[idx[-1]][1]))

    def _flush(self, now_ns: int | None) -> Iterator[Detection]:
        """Merge same-label overlaps, suppress other overlaps, emit those that are settled."""
        if not self._pending:
            return
        dets = sorted(self._pending, key=lambda d: -d.confidence)
        kept: list[Detection] = []
        for d in dets:
            clash = next((k for k in kept if _iou(k, d) > 0.0), None)
            if clash is None:
                kept.append(d)
            elif clash.label == d.label:  # extend the stronger one over the same action
                kept[kept.index(clash)] = Detection(
                    clash.label, min(clash.t_start_ns, d.t_start_ns),
                    max(clash.t_end_ns, d.t_end_ns), clash.confidence,
                    min(clash.seq_start, d.seq_start), max(clash.seq_end, d.seq_end))
        settled = [k for k in kept if now_ns is None or now_ns - k.t_end_ns > self._horizon_ns]
        self._pending = [k for k in kept if k not in settled]
        t_emit = self._last_ns if now_ns is None else now_ns
        yield from sorted((replace(k, t_emit_ns=t_emit) for k in settled),
                          key=lambda d: d.t_start_ns)
