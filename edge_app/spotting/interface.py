"""What finding actions in a stream means to the rest of the app: the :class:`SpottedAction` a
spotter reports, the :class:`Spotter` protocol the runtime and the evaluations drive (frames in
through ``push``, final actions out; ``finish`` at the end of the stream), and the one
:class:`SkeletonBuffer` every spotter keeps of the recent frames."""

from __future__ import annotations

import collections
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.errors import EdgeAppError

Joints = npt.NDArray[np.float32]


class SpottingError(EdgeAppError, ValueError):
    """A spotter cannot run with this model or these settings (no durations, no scorer, a
    window length or wait that is not allowed)."""


@dataclass(frozen=True)
class SpottedAction:
    """An action found in the stream: [t_start_ns, t_end_ns] (stream time) = frames
    seq_start..seq_end, its label and confidence in [0, 1]. ``t_emit_ns``: stream time at which it
    became final (its event time); ``object``: the touched object, for actions segmented by a
    contact."""

    label: str
    t_start_ns: int
    t_end_ns: int
    confidence: float
    seq_start: int
    seq_end: int
    t_emit_ns: int = 0
    object: str | None = None

    def iou(self, other: SpottedAction) -> float:
        """Temporal IoU of the two spans (stream time)."""
        inter = min(self.t_end_ns, other.t_end_ns) - max(self.t_start_ns, other.t_start_ns)
        union = max(self.t_end_ns, other.t_end_ns) - min(self.t_start_ns, other.t_start_ns)
        return max(0.0, inter / union) if union > 0 else 0.0


@dataclass(frozen=True)
class ContactSpan:
    """A contact segment: [t_start_ns, t_end_ns] (stream time), its object, and its label once
    classified (None while it is still open)."""

    t_start_ns: int
    t_end_ns: int
    object: str | None
    label: str | None = None

    def overlaps(self, d: SpottedAction) -> bool:
        return min(self.t_end_ns, d.t_end_ns) - max(self.t_start_ns, d.t_start_ns) > 0


class Spotter(Protocol):
    """Frames in, final actions out."""

    def push(self, frame: Frame) -> Iterator[SpottedAction]: ...

    def finish(self) -> Iterator[SpottedAction]: ...


class SkeletonBuffer:
    """The first person's joints (J, 3) of the frames of the last ``horizon_ns`` (stream time), in
    ``joint_set``, oldest first; frames without a skeleton are not kept."""

    def __init__(self, joint_set: str, horizon_ns: int) -> None:
        self.joint_set = joint_set
        self.horizon_ns = horizon_ns
        self._rows: collections.deque[tuple[int, int, Joints]] = collections.deque()

    def push(self, frame: Frame) -> None:
        """Keep this frame's skeleton (if any) and forget rows older than the horizon."""
        if frame.skeletons:
            self._rows.append((frame.t_ns, frame.seq,
                               frame.skeletons[0].joints_in(self.joint_set)))
        while self._rows and frame.t_ns - self._rows[0][0] > self.horizon_ns:
            self._rows.popleft()

    def __len__(self) -> int:
        return len(self._rows)

    def __bool__(self) -> bool:
        return bool(self._rows)

    def times_ns(self) -> npt.NDArray[np.int64]:
        """(T,) stream times of the kept rows."""
        return np.array([r[0] for r in self._rows], dtype=np.int64)

    def seq(self, i: int) -> int:
        return self._rows[i][1]

    def t_ns(self, i: int) -> int:
        return self._rows[i][0]

    def joints(self, idx: npt.NDArray[np.intp] | None = None) -> Joints:
        """(T, J, 3) joints of all rows, or of the rows ``idx``."""
        rows = self._rows if idx is None else [self._rows[i] for i in idx]
        return np.stack([r[2] for r in rows])

    def between(self, t0_ns: int, t1_ns: int) -> list[tuple[int, int, Joints]]:
        """The rows (t_ns, seq, joints) with t0_ns ≤ t_ns ≤ t1_ns."""
        return [r for r in self._rows if t0_ns <= r[0] <= t1_ns]
