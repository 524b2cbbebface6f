"""The object-free spotters by name: each :class:`SpotterKind` says how its model part (what a
model file's spotter section holds) is read and written, how a running spotter is made on it,
and its trainer. ``edge_app.runtime.build.make_spotter``, ``edge-app train``,
``edge-app evaluate-stream`` and ``edge_app.modelfile`` find a spotter here, never by an
if-chain of names. One is registered: ``decoding`` (its part is a stream model, trained on
continuous recordings, or on synthetic streams chained from the segments for a model of
segments only). The proposal, rolling-window and voting spotters were retired (issue 24; frame
voting is kept by the benchmarks that still measure it, ``benchmarks/voting_spotter.py``).
(The contact segmenter is not one of them: it runs on the recogniser itself, driven by contact
onsets.)"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy.typing as npt

from edge_app.recognition.ensemble import Recogniser
from edge_app.spotting.decoding import DecodingSpotter, train_decoding
from edge_app.spotting.interface import Spotter, SpottingError
from edge_app.spotting.stream_model import StreamModel

Arrays = dict[str, npt.NDArray[Any]]
# trainer(samples, recordings, joint_set, progress, **options) -> (model part, JSON summary)
Trainer = Callable[..., tuple[Any, dict[str, Any]]]


@dataclass(frozen=True)
class SpotterKind:
    """One spotter: ``name`` (``recognition.spotter``, ``train --spotter``, the model file's
    spotter ``kind``), ``version`` of its model part's payload, the model part's
    ``read``/``write`` (arrays + JSON payload), ``make`` (the recogniser, the part and the
    config's settings block, None: the defaults → a running spotter) and ``train``."""

    name: str
    version: int
    read: Callable[[Arrays, dict[str, Any], str], Any]
    write: Callable[[Any], tuple[Arrays, dict[str, Any]]]
    make: Callable[[Recogniser, Any, Any], Spotter]
    train: Trainer


def _make_decoding(recogniser: Recogniser, part: StreamModel, settings: Any) -> Spotter:
    """The decoding spotter on ``part`` (the recogniser is not used) with the config's
    ``recognition.decoding`` block."""
    return DecodingSpotter(part, lag_s=getattr(settings, "lag_s", None))


SPOTTERS: dict[str, SpotterKind] = {
    "decoding": SpotterKind("decoding", 2, read=StreamModel.from_file, write=StreamModel.to_file,
                            make=_make_decoding, train=train_decoding),
}
DEFAULT = "decoding"
# retired spotters (issue 24) and what replaced them, for the one-line refusal
RETIRED = {"proposals": "the decoding spotter replaced it",
           "windows": "the decoding spotter replaced it",
           "voting": "the decoding spotter, trained on synthetic streams chained from the "
                     "segments for a model of segments only, replaced it"}


def spotter_kind(name: str) -> SpotterKind:
    """The spotter named ``name``; a retired name is an error naming what replaced it, an
    unknown one an error listing the spotters there are."""
    if name in RETIRED:
        raise SpottingError(f"spotter {name!r} was retired (issue 24: {RETIRED[name]}); use "
                            f"{' or '.join(repr(k) for k in SPOTTERS)}")
    try:
        return SPOTTERS[name]
    except KeyError:
        raise SpottingError(f"spotter {name!r} is not one of {', '.join(SPOTTERS)}; the "
                            "proposal, rolling-window and voting spotters were retired "
                            "(issue 24): use 'decoding'") from None
