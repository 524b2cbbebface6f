"""Frame voting: rolling windows of the recogniser vote for the frames they cover — the spotter
models trained on segments only got until the decoding spotter on synthetic streams was
measured better (issue 24 item 1, ``benchmarks/segments_only_streams.py``) and retired it from
edge_app. Kept here, as it was, for the benchmarks that still measure it
(``segments_only_streams``, ``objects_streams``).

Every ``stride_s`` the last window of each scale is classified by the recogniser itself; a
window counts when its confidence (relative margin between the two best class distances)
reaches ``min_confidence`` and its length fits the predicted class's mean training duration.
Of one stride's windows the most confident wins (stretched over the others of its label) and
votes, with its confidence, for the frames it covers; a frame takes the label with the most
votes (or background below ``min_votes``), and runs of one label become actions.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.errors import SegmentError
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.spotting.interface import SkeletonBuffer, SpottedAction, SpottingError


@dataclass(frozen=True)
class _Window:
    """One stride's winning window: its label, confidence and frames seq_start..seq_end."""

    label: str
    confidence: float
    seq_start: int
    seq_end: int


def training_durations(model: NBNNClassifier) -> dict[str, float]:
    """The model's mean training duration (s) per action; a model without them is refused."""
    durations = dict(model.train_durations_s_)
    if not durations:
        raise SpottingError("the model records no training durations (it was trained without "
                            "frame rates); retrain it with 'edge-app train'")
    return durations


def default_scales_s(durations: dict[str, float]) -> tuple[float, ...]:
    """Window lengths (s): the training durations' 20/50/85 % quantiles, to 0.1 s (≤ 3)."""
    values = np.sort(np.array(list(durations.values())))
    return tuple(sorted({round(float(q), 1) for q in np.quantile(values, [0.2, 0.5, 0.85])}))


class VotingSpotter:
    """Frames in, final actions out (the ``push``/``finish`` contract of ``Spotter``).

    scales_s: window lengths (default :func:`default_scales_s`); a window of length w may only
    report classes whose mean duration d has w / d in [1 / fit, fit]. min_votes: the summed
    confidence a frame needs to leave the background; min_run: fraction of the class's mean
    training duration a run must last to be reported. A frame is final once no future window
    can cover it (the longest scale + one stride): the spotter's latency after an action ends.
    """

    def __init__(self, model: NBNNClassifier, stride_s: float = 0.5,
                 min_confidence: float = 0.3, scales_s: tuple[float, ...] | None = None,
                 fit: float = 1.6, min_frames: int = 5, min_votes: float = 1.2,
                 min_run: float = 0.3) -> None:
        if not isinstance(model, NBNNClassifier):
            raise SpottingError(f"the voting spotter runs on the recogniser (NBNNClassifier), "
                                f"got {type(model).__name__}; load the model file with "
                                "edge_app.modelfile.load and pass its recogniser")
        self.model = model
        self.durations = training_durations(model)
        self.stride_ns = int(stride_s * 1e9)
        self.min_confidence = min_confidence
        self.scales_ns = [int(s * 1e9) for s in scales_s or default_scales_s(self.durations)]
        self.fit = fit
        self.min_frames = min_frames
        self.min_votes = min_votes
        self.min_run = min_run
        self._horizon_ns = max(self.scales_ns) + self.stride_ns
        self._buf = SkeletonBuffer(model.joint_set, self._horizon_ns)
        self._classes = [str(c) for c in model.classes_]
        # seq -> (t_ns, confidence-weighted votes per class + the count of windows last)
        self._votes: collections.OrderedDict[int, tuple[int, npt.NDArray[np.float64]]] = \
            collections.OrderedDict()
        self._run: tuple[str, int, int, int, int, float] | None = None  # label t0 t1 s0 s1 c
        self._next_ns: int | None = None
        self._last_ns = 0

    def push(self, frame: Frame) -> Iterator[SpottedAction]:
        """Add a frame (every stride: classify and vote); yield the actions it made final."""
        self._last_ns = frame.t_ns
        self._buf.push(frame)
        if frame.skeletons:
            self._votes[frame.seq] = (frame.t_ns, np.zeros(len(self._classes) + 1))
        if self._next_ns is None:
            self._next_ns = frame.t_ns + self.stride_ns
        if frame.t_ns >= self._next_ns:
            self._next_ns = frame.t_ns + self.stride_ns
            window = self._best_window(frame.t_ns)
            if window is not None:
                self._cast(window)
        while self._votes:
            seq, (t_ns, _) = next(iter(self._votes.items()))
            if frame.t_ns - t_ns <= self._horizon_ns:
                break
            yield from self._finalise(seq)

    def finish(self) -> Iterator[SpottedAction]:
        """The end of the stream: every frame still waiting is final, the open run too."""
        while self._votes:
            yield from self._finalise(next(iter(self._votes)))
        yield from self._close_run()

    def _best_window(self, now_ns: int) -> _Window | None:
        """The most confident of the windows ending now that pass the confidence and duration
        checks, stretched over the others of its label (None: no window passed)."""
        times = self._buf.times_ns()
        found: list[_Window] = []
        for w in self.scales_ns:
            idx = np.flatnonzero(times >= now_ns - w)
            if idx.size < self.min_frames or now_ns - times[idx[0]] < 0.8 * w:
                continue
            try:
                label, conf = self.model.predict_with_confidence([self._buf.joints(idx)])
            except SegmentError:
                continue  # the tracker lost joints for the whole window: nothing to say
            lab = str(label[0])
            ratio = (w / 1e9) / self.durations.get(lab, w / 1e9)
            if conf[0] >= self.min_confidence and 1 / self.fit <= ratio <= self.fit:
                found.append(_Window(lab, float(conf[0]), self._buf.seq(int(idx[0])),
                                     self._buf.seq(int(idx[-1]))))
        if not found:
            return None
        best = max(found, key=lambda d: d.confidence)
        same = [d for d in found if d.label == best.label]
        return _Window(best.label, best.confidence, min(d.seq_start for d in same),
                       max(d.seq_end for d in same))

    def _cast(self, window: _Window) -> None:
        """The window's confidence as a vote for its label on each frame it covers."""
        k = self._classes.index(window.label)
        for seq in range(window.seq_start, window.seq_end + 1):
            if seq in self._votes:
                self._votes[seq][1][k] += window.confidence
                self._votes[seq][1][-1] += 1

    def _finalise(self, seq: int) -> Iterator[SpottedAction]:
        """Frame ``seq`` takes its label (or background); a change of label ends the run."""
        t_ns, tally = self._votes.pop(seq)
        votes, windows = tally[:-1], max(1.0, float(tally[-1]))
        k = int(np.argmax(votes))
        label = self._classes[k] if votes[k] >= self.min_votes else None
        mean_conf = float(votes[k]) / windows  # the frame's mean window confidence
        if self._run is not None and label != self._run[0]:
            yield from self._close_run()
        if label is None:
            return
        if self._run is None:
            self._run = (label, t_ns, t_ns, seq, seq, mean_conf)
        else:
            r = self._run
            self._run = (r[0], r[1], t_ns, r[3], seq, max(r[5], mean_conf))

    def _close_run(self) -> Iterator[SpottedAction]:
        """The open run as an action, if it lasted ``min_run`` of its class's duration."""
        if self._run is None:
            return
        label, t0, t1, s0, s1, conf = self._run
        self._run = None
        if (t1 - t0) / 1e9 >= self.min_run * self.durations.get(label, 0.0):
            yield SpottedAction(label, t0, t1, min(1.0, conf), s0, s1, t_emit_ns=self._last_ns)
