"""Finding actions in a continuous stream: the :class:`SpottedAction` type and the
:class:`Spotter` protocol (``interface``); the spotters by name (``registry``): stream decoding of
per-frame scores (``decoding``, with the online decoder ``decoder``, its frame model
``stream_model`` and its training ``stream_training`` on continuous recordings or on synthetic
streams chained from segments, ``synthetic_streams``); and contact onsets
(``contact_segments``: the object path, run on the recogniser itself)."""

from edge_app.spotting.contact_segments import ContactSegmenter
from edge_app.spotting.decoding import DecodingSpotter
from edge_app.spotting.interface import (
    ContactSpan,
    SkeletonBuffer,
    SpottedAction,
    Spotter,
    SpottingError,
)
from edge_app.spotting.recordings import Recording

__all__ = ["ContactSegmenter", "ContactSpan", "DecodingSpotter", "Recording",
           "SkeletonBuffer", "SpottedAction", "Spotter", "SpottingError"]
