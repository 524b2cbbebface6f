"""Decoding spotter: object-free actions found by decoding the whole stream, not one window at
a time.

Each frame is described once (``edge_app.recognition.frame_features``, from the frames of the
last second or so), projected, and searched once against the model's frame pools (one nearest
neighbour per action and for the background); the online semi-Markov decoder
(``edge_app.spotting.decoder``) cuts the stream into actions and background from those costs
with each action's duration model, and reports an action ``lag_s`` after its decoded end.
"""

from __future__ import annotations

import collections
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.recognition.frame_features import frame_descriptors
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.stream_model import StreamModel
from edge_app.spotting.decoder import OnlineDecoder
from edge_app.spotting.interface import SpottedAction, SpottingError


def stream_model_of(model: NBNNClassifier | StreamModel) -> StreamModel:
    """The stream model a recogniser carries (an error naming the way out if none)."""
    if isinstance(model, StreamModel):
        return model
    sm = getattr(model, "stream_model_", None)
    if sm is None:
        raise SpottingError("the model has no stream model (it predates the decoding "
                            "spotter); rebuild it with 'python tools/build_recogniser.py' or "
                            "use the proposal spotter")
    assert isinstance(sm, StreamModel)
    return sm


class DecodingSpotter:
    """Frames in, final actions out (the ``push``/``finish`` contract of the other spotters).

    lag_s overrides the model's (seconds after an action's decoded end before it is final).
    Constructing one builds the model's search index (about 3 s of CPU for the shipped model's
    hnsw graphs over 37k pool rows, once per model).
    """

    def __init__(self, model: NBNNClassifier | StreamModel, *, lag_s: float | None = None
                 ) -> None:
        self.model = stream_model_of(model)
        self.decoder = OnlineDecoder(self.model.classes, self.model.decoder, lag_s)
        # the search index (hnsw graphs: seconds for the shipped model's pools) is built here,
        # at start-up, not at the first skeleton in the running loop
        self.model.index()
        self._horizon_ns = int((self.model.features.horizon_s + 0.5) * 1e9)
        self._rows: collections.deque[tuple[int, npt.NDArray[np.float32]]] = \
            collections.deque()
        self._last_ns: int | None = None

    @property
    def lag_s(self) -> float:
        return self.decoder.lag_ns / 1e9

    def push(self, frame: Frame) -> Iterator[SpottedAction]:
        if self._last_ns is not None and frame.t_ns <= self._last_ns:
            return  # a repeated timestamp: nothing new to decode
        self._last_ns = frame.t_ns
        m = self.model
        costs = np.full(len(m.classes), np.nan)
        if frame.skeletons:
            self._rows.append((frame.t_ns, frame.skeletons[0].joints_in(m.joint_set)))
            while frame.t_ns - self._rows[0][0] > self._horizon_ns:
                self._rows.popleft()
            times = np.array([r[0] for r in self._rows], np.float64) / 1e9
            desc = frame_descriptors(np.stack([r[1] for r in self._rows]), times,
                                     m.joint_set, m.features, last=1)
            costs = m.costs(desc)[0]
        yield from self.decoder.push(frame.t_ns, frame.seq, costs)

    def finish(self) -> Iterator[SpottedAction]:
        yield from self.decoder.finish()
