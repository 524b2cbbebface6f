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
    object: str | None = None  # the touched object, for actions segmented by a contact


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
            joints = frame.skeletons[0].joints_in(self.model.joint_set)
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


class VotingSpotter(RollingWindowSpotter):
    """Rolling windows vote for the frames they cover; frames take the label with the most
    confidence-weighted votes (or background when no window was confident), and runs of one
    label become detections.

    Localises better than merging whole windows: a boundary falls where the votes change, not
    where a window happened to start. A frame is final once no future window can cover it
    (the longest scale + one stride), which is the spotter's latency after an action ends.
    min_votes: the summed confidence a frame needs to leave the background. min_run: fraction of
    the class's mean training duration a run must last to be reported.
    """

    def __init__(self, model: NBNNClassifier, stride_s: float = 0.5,
                 min_confidence: float = 0.3, scales_s: tuple[float, ...] | None = None,
                 fit: float = 1.6, min_frames: int = 5, min_votes: float = 1.2,
                 min_run: float = 0.3) -> None:
        super().__init__(model, stride_s, min_confidence, scales_s, fit, min_frames)
        self.min_votes = min_votes
        self.min_run = min_run
        self._classes = [str(c) for c in model.classes_]
        self._votes: collections.OrderedDict[int, tuple[int, npt.NDArray[np.float64]]] = \
            collections.OrderedDict()  # seq -> (t_ns, votes per class + window count last)
        self._run: tuple[str, int, int, int, int, float] | None = None  # label, t0, t1, s0, s1, c

    def push(self, frame: Frame) -> Iterator[Detection]:
        self._last_ns = frame.t_ns
        if frame.skeletons:
            self._votes[frame.seq] = (frame.t_ns, np.zeros(len(self._classes) + 1))
        list(super().push(frame))  # windows are classified into self._pending
        self._cast_votes()
        while self._votes:
            seq, (t_ns, _) = next(iter(self._votes.items()))
            if frame.t_ns - t_ns <= self._horizon_ns:
                break
            yield from self._finalise(seq)

    def finish(self) -> Iterator[Detection]:
        self._cast_votes()
        while self._votes:
            yield from self._finalise(next(iter(self._votes)))
        yield from self._close_run()

    def _cast_votes(self) -> None:
        for d in self._pending:
            k = self._classes.index(d.label)
            for seq in range(d.seq_start, d.seq_end + 1):
                if seq in self._votes:
                    self._votes[seq][1][k] += d.confidence
                    self._votes[seq][1][-1] += 1
        self._pending = []

    def _finalise(self, seq: int) -> Iterator[Detection]:
        t_ns, tally = self._votes.pop(seq)
        votes, windows = tally[:-1], max(1.0, float(tally[-1]))
        k = int(np.argmax(votes))
        label = self._classes[k] if votes[k] >= self.min_votes else None
        mean_conf = float(votes[k]) / windows  # the frame's mean window confidence
        if self._run is not None and (label != self._run[0]):
            yield from self._close_run()
        if label is not None:
            if self._run is None:
                self._run = (label, t_ns, t_ns, seq, seq, mean_conf)
            else:
                r = self._run
                self._run = (r[0], r[1], t_ns, r[3], seq, max(r[5], mean_conf))

    def _close_run(self) -> Iterator[Detection]:
        if self._run is None:
            return
        label, t0, t1, s0, s1, conf = self._run
        self._run = None
        duration_s = (t1 - t0) / 1e9
        if duration_s >= self.min_run * self.durations.get(label, 0.0):
            yield Detection(label, t0, t1, min(1.0, conf), s0, s1, t_emit_ns=self._last_ns)


class ContactSegmenter:
    """Object actions from contact onsets (the paper's segmentation for object actions).

    A contact start with object ``o`` opens a candidate segment at the onset whose length is the
    mean training duration of the actions seen with ``o``; once the stream passes its end, the
    frames in it are classified with ``o`` as the object cue. A candidate whose best class falls
    below ``min_confidence`` yields nothing (a touch that was no action).
    """

    def __init__(self, model: NBNNClassifier, min_confidence: float = 0.05,
                 default_s: float = 3.0) -> None:
        self.model = model
        self.min_confidence = min_confidence
        durations = dict(model.extra_.get("train_durations_s", {}))
        objects = getattr(model, "object_actions_", {}) or {}
        self.length_ns: dict[str, int] = {}
        for obj, actions in objects.items():
            ds = [durations[a] for a in actions if a in durations]
            self.length_ns[obj] = int((float(np.mean(ds)) if ds else default_s) * 1e9)
        self.default_ns = int(default_s * 1e9)
        self._buf: collections.deque[tuple[int, int, npt.NDArray[np.float32]]] = \
            collections.deque()
        self._open: list[tuple[str, int, int]] = []  # object, t_start_ns, t_end_ns
        self._done: collections.deque[tuple[str, int, int]] = collections.deque(maxlen=8)

    def knows(self, obj: str) -> bool:
        """Whether the model has actions with this object (else contacts are only events)."""
        return obj in self.length_ns and obj != "none"

    def contact_started(self, obj: str, t_ns: int) -> None:
        """Open a candidate segment, unless one is already open: a person does one object
        action at a time (a cup seen as a bowl for a moment is the same action). An object
        the model has no action for still opens one (the onset is the information), of the
        mean length of all object actions, classified without an object cue."""
        if obj == "none":
            return
        if obj in self.length_ns:
            length = self.length_ns[obj]
        else:
            known = [v for k, v in self.length_ns.items() if k != "none"]
            length = int(np.mean(known)) if known else self.default_ns
        end = t_ns + length
        if any(s < end and t_ns < e for _, s, e in self._done):
            return
        clash = [c for c in self._open if c[1] < end and t_ns < c[2]]
        if clash:
            # one action at a time; a known object replaces a guess at an unknown one
            old = clash[0]
            if self.knows(obj) and not self.knows(old[0]):
                start = min(old[1], t_ns)
                self._open[self._open.index(old)] = (obj, start, start + length)
            return
        self._open.append((obj, t_ns, end))

    def covers(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether a candidate segment still open overlaps [t0_ns, t1_ns]."""
        return any(s < t1_ns and t0_ns < e for _, s, e in self._open)

    def push(self, frame: Frame) -> Iterator[Detection]:
        if frame.skeletons:
            joints = frame.skeletons[0].joints_in(self.model.joint_set)
            self._buf.append((frame.t_ns, frame.seq, joints))
        horizon = max([self.default_ns, *self.length_ns.values()]) * 2
        while self._buf and frame.t_ns - self._buf[0][0] > horizon:
            self._buf.popleft()
        due = [c for c in self._open if frame.t_ns >= c[2]]
        self._open = [c for c in self._open if frame.t_ns < c[2]]
        self._done.extend(due)
        for obj, t0, t1 in due:
            det = self._classify(obj, t0, t1, frame.t_ns)
            if det is not None:
                yield det

    def finish(self) -> Iterator[Detection]:
        t_last = self._buf[-1][0] if self._buf else 0
        for obj, t0, t1 in self._open:
            det = self._classify(obj, t0, min(t1, t_last), t_last)
            if det is not None:
                yield det
        self._open = []

    def _classify(self, obj: str, t0: int, t1: int, now_ns: int) -> Detection | None:
        rows = [b for b in self._buf if t0 <= b[0] <= t1]
        if len(rows) < 2:
            return None
        seg = np.stack([r[2] for r in rows])
        cue = obj if self.knows(obj) else None
        try:
            label, conf = self.model.predict_with_confidence([seg], [cue])
        except SegmentError:
            return None
        if conf[0] < self.min_confidence:
            return None
        return Detection(str(label[0]), rows[0][0], rows[-1][0], float(conf[0]), rows[0][1],
                         rows[-1][1], t_emit_ns=now_ns, object=obj if cue else None)
