"""The object-free spotters by name: each :class:`SpotterKind` names its spotter class, the
model part it runs on (what a model file's spotter section holds), how that part is read and
written, and its trainer. ``edge_app.runtime.build.make_spotter``, ``edge-app train``,
``edge-app evaluate-stream`` and ``edge_app.modelfile`` find a spotter here, never by an
if-chain of names. Two are registered: ``decoding`` (the default; its part is a stream model)
and ``voting`` (rolling windows of the recogniser itself; its part is empty — the spotter of
models of segments only until the decoding spotter on synthetic streams is measured no worse,
issue 24 item 1). (The contact segmenter is not one of them: it runs on the recogniser itself,
driven by contact onsets.)"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy.typing as npt

from edge_app.errors import ModelFormatError
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.spotting.decoding import DecodingSpotter, train_decoding
from edge_app.spotting.interface import Spotter, SpottingError
from edge_app.spotting.stream_model import StreamModel
from edge_app.spotting.voting import VotingPart, VotingSpotter

Arrays = dict[str, npt.NDArray[Any]]
# trainer(samples, recordings, joint_set, progress, **options) -> (model part, JSON summary)
Trainer = Callable[..., tuple[Any, dict[str, Any]]]


@dataclass(frozen=True)
class SpotterKind:
    """One spotter: ``name`` (``recognition.spotter``, ``train --spotter``, the model file's
    spotter ``kind``), ``version`` of its model part's payload, its spotter class, the model
    part's class with its ``read``/``write`` (arrays + JSON payload), ``make`` (the recogniser,
    the part and the config's settings block, None: the defaults → a running spotter) and
    ``train``. ``standalone``: its part is empty (it runs on the recogniser alone), so it
    runs on any model file, whichever spotter section the file carries."""

    name: str
    version: int
    spotter: type
    model_part: type
    read: Callable[[Arrays, dict[str, Any], str], Any]
    write: Callable[[Any], tuple[Arrays, dict[str, Any]]]
    make: Callable[[NBNNClassifier, Any, Any], Spotter]
    train: Trainer
    standalone: bool = False


def _make_decoding(recogniser: NBNNClassifier, part: StreamModel, settings: Any) -> Spotter:
    """The decoding spotter on ``part`` (the recogniser is not used) with the config's
    ``recognition.decoding`` block."""
    return DecodingSpotter(part, lag_s=getattr(settings, "lag_s", None))


def _make_voting(recogniser: NBNNClassifier, part: VotingPart, settings: Any) -> Spotter:
    """The voting spotter on the recogniser with the config's ``recognition.voting`` block
    (None: the spotter's defaults)."""
    if settings is None:
        return VotingSpotter(recogniser)
    return VotingSpotter(recogniser, stride_s=settings.stride_s,
                         min_confidence=settings.min_confidence, min_votes=settings.min_votes)


def _read_voting(arrays: Arrays, payload: dict[str, Any], where: str) -> VotingPart:
    """The voting part: an empty payload and no arrays (anything else is refused)."""
    if arrays or payload:
        raise ModelFormatError(f"{where}: the voting spotter's section holds nothing, got "
                            f"{sorted(payload) + sorted(arrays)}; rebuild the model with "
                            "'edge-app train --spotter voting'")
    return VotingPart()


def _write_voting(part: VotingPart) -> tuple[Arrays, dict[str, Any]]:
    """Nothing to write: the voting spotter learns nothing beyond the recogniser."""
    return {}, {}


def train_voting(samples: Any, recordings: Any, joint_set: str, progress: Any = None,
                 **options: Any) -> tuple[VotingPart, dict[str, Any]]:
    """Nothing to train (the voting spotter runs on the recogniser): the empty part at once."""
    return VotingPart(), {"trained_on": "segments"}


SPOTTERS: dict[str, SpotterKind] = {
    "decoding": SpotterKind("decoding", 2, DecodingSpotter, StreamModel,
                            read=StreamModel.from_file, write=StreamModel.to_file,
                            make=_make_decoding, train=train_decoding),
    "voting": SpotterKind("voting", 1, VotingSpotter, VotingPart, read=_read_voting,
                          write=_write_voting, make=_make_voting, train=train_voting,
                          standalone=True),
}
DEFAULT = "decoding"


def spotter_kind(name: str) -> SpotterKind:
    """The spotter named ``name``; an unknown (or retired) name is an error listing the
    spotters there are."""
    try:
        return SPOTTERS[name]
    except KeyError:
        raise SpottingError(f"spotter {name!r} is not one of {', '.join(SPOTTERS)}; the "
                            "proposal and rolling-window spotters were retired (issue 24): "
                            "use 'decoding' (or 'voting')") from None
