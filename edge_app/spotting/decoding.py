"""Decoding spotter: object-free actions found by decoding the whole stream, not one window at
a time.

Each frame is described once (``edge_app.recognition.frame_features``, from the frames of the
last second or so), projected, and searched once against the model's frame pools (one nearest
neighbour per action and for the background); the online semi-Markov decoder
(``edge_app.spotting.decoder``) cuts the stream into actions and background from those costs
with each action's duration model, and reports an action ``lag_s`` after its decoded end.
:func:`train_decoding` trains its :class:`StreamModel` (continuous recordings when the data
has them, else synthetic streams chained from the segments alone).
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.parallel import SERIAL, Engine
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import frame_descriptors
from edge_app.spotting.decoder import OnlineDecoder
from edge_app.spotting.interface import SpottedAction, SpottingError
from edge_app.spotting.recordings import Recording
from edge_app.spotting.stream_model import StreamModel, min_gap_ns
from edge_app.spotting.synthetic_streams import Piece


class DecodingSpotter:
    """Frames in, final actions out (the ``push``/``finish`` contract of ``Spotter``).

    lag_s overrides the model's (seconds after an action's decoded end before it is final).
    Constructing one builds the model's search index (about 3 s of CPU for the shipped model's
    hnsw graphs over 37k pool rows, once per model).
    """

    def __init__(self, model: StreamModel, *, lag_s: float | None = None) -> None:
        if not isinstance(model, StreamModel):
            raise SpottingError(f"the decoding spotter runs on a stream model, got "
                                f"{type(model).__name__}; load the model file with "
                                "edge_app.modelfile.load and pass its spotter part")
        self.model = model
        self.decoder = OnlineDecoder(self.model.classes, self.model.decoder, lag_s)
        # the search index (hnsw graphs: seconds for the shipped model's pools) is built here,
        # at start-up, not at the first skeleton in the running loop
        self.model.index()
        self._horizon_ns = int((self.model.features.horizon_s + 0.5) * 1e9)
        self._rows: collections.deque[tuple[int, npt.NDArray[np.float32]]] = \
            collections.deque()
        self._last_ns: int | None = None
        self._kept_ns: int | None = None
        self._min_gap_ns = min_gap_ns(model.rate_hz)

    @property
    def lag_s(self) -> float:
        """Seconds after an action's decoded end before it is final."""
        return self.decoder.lag_ns / 1e9

    def push(self, frame: Frame) -> Iterator[SpottedAction]:
        """Score this frame against the pools and yield the actions it made final."""
        if self._last_ns is not None and frame.t_ns <= self._last_ns:
            return  # a repeated timestamp: nothing new to decode
        self._last_ns = frame.t_ns
        m = self.model
        if frame.skeletons:  # every frame's joints describe the kept ones
            self._rows.append((frame.t_ns, frame.skeletons[0].joints_in(m.joint_set)))
            while frame.t_ns - self._rows[0][0] > self._horizon_ns:
                self._rows.popleft()
        if self._kept_ns is not None and frame.t_ns - self._kept_ns < self._min_gap_ns:
            return  # between the internal rate's frames (stream_model.keep_frames)
        self._kept_ns = frame.t_ns
        costs = np.full(len(m.classes), np.nan)
        if frame.skeletons:
            times = np.array([r[0] for r in self._rows], np.float64) / 1e9
            desc = frame_descriptors(np.stack([r[1] for r in self._rows]), times,
                                     m.joint_set, m.features, last=1)
            costs = m.costs(desc)[0]
        yield from self.decoder.push(frame.t_ns, frame.seq, costs)

    def finish(self) -> Iterator[SpottedAction]:
        """The end of the stream: the actions still open become final."""
        yield from self.decoder.finish()


# a model of segments only (no continuous recordings): its pools and tuning set capped as the
# shipped build's (random subsets of 3000 frames per class, 60 synthetic streams to tune on),
# which keeps its training in minutes (benchmarks/segments_only_streams.py)
SEGMENTS_ONLY: dict[str, Any] = {"pools": {"class_rows": 3000, "background_rows": 3000,
                                           "compress": "random"}, "tune_synthetic": 60}


def train_decoding(samples: Sequence[Sample], recordings: Sequence[Recording], joint_set: str,
                   progress: Callable[[str], None] | None = None, *,
                   settings: Mapping[str, Any] | None = None,
                   distractors: Sequence[Piece] = (), isolated: Sequence[Sample] = (),
                   engine: Engine = SERIAL) -> tuple[StreamModel, dict[str, Any]]:
    """The stream model with the validated settings (``stream_training.CHOSEN``, with
    ``settings`` — e.g. a recipe's — on top): pools and decoder settings from the continuous
    ``recordings`` of two or more subjects, or — data of segments only — from synthetic
    streams chained from the training subjects' own segments (``synthetic_streams``; still and
    return-to-rest joins; :data:`SEGMENTS_ONLY` caps). ``distractors``: background movement for
    the pools' synthetic joins; ``isolated``: samples whose frames are in no recording;
    ``engine``: where the tuner's decodings run (the same model wherever). Returns
    the model and a summary (inner F1 on the held-out real, else synthetic, streams)."""
    from dataclasses import fields, replace

    from edge_app.spotting.stream_training import (
        CHOSEN,
        PoolOptions,
        StreamTraining,
        deployed_f1,
        from_recording,
        train_stream_model,
    )

    subjects = {r.subject for r in recordings}
    if recordings and len(subjects) < 2:
        raise SpottingError(f"the decoding spotter's training needs continuous recordings of "
                            f"two or more subjects, or none (synthetic streams); got "
                            f"{sorted(subjects)}: add recordings or train on segments only")
    given = {**({} if recordings else SEGMENTS_ONLY), **(settings or {})}
    known = {f.name for f in fields(StreamTraining)}
    pool_known = {f.name for f in fields(PoolOptions)}
    unknown = sorted(set(given) - known) + sorted(
        f"pools.{k}" for k in dict(given.get("pools", {})) if k not in pool_known)
    if unknown:
        raise SpottingError(f"decoding spotter settings {unknown} unknown; allowed: "
                            f"{', '.join(sorted(known))} (pools: {', '.join(sorted(pool_known))})")
    pools = replace(CHOSEN.pools, **dict(given.get("pools", {})))
    options = replace(CHOSEN, **{**given, "pools": pools})
    streams = [from_recording(r, joint_set, name=f"recording of {r.subject}")
               for r in recordings]
    if progress is not None:
        progress("stream training")
    model, report = train_stream_model(samples, streams, joint_set, options,
                                       isolated=isolated, distractors=distractors,
                                       progress=progress is not None, engine=engine)
    f1 = deployed_f1(report) if streams else float(report.inner["synthetic"]["f1"])
    return model, {"trained_on": "recordings" if streams else "synthetic streams",
                   "n_recordings": len(streams), "settings": given,
                   "inner_f1": round(f1, 4), "report": report.to_json()}
