"""Finding actions in a continuous stream: the :class:`SpottedAction` type and the
:class:`Spotter` protocol (``interface``), one module per spotter — rolling windows
(``windows``), frame voting (``voting``), scored multi-scale proposals (``proposals``), contact
onsets (``contact_segments``), stream decoding of per-frame scores (``decoding``, with the
online decoder ``decoder``) — the proposal scorer's training (``training``), the decoding
spotter's (``stream_training``) and the synthetic streams it can learn from
(``synthetic_streams``)."""

from edge_app.spotting.contact_segments import ContactSegmenter
from edge_app.spotting.decoding import DecodingSpotter
from edge_app.spotting.interface import (
    ContactSpan,
    ContactSpotter,
    SkeletonBuffer,
    SpottedAction,
    Spotter,
    SpottingError,
)
from edge_app.spotting.proposals import ProposalSpotter
from edge_app.spotting.training import Recording, train_spotting_model
from edge_app.spotting.voting import VotingSpotter
from edge_app.spotting.windows import RollingWindowSpotter

__all__ = ["ContactSegmenter", "ContactSpan", "ContactSpotter", "DecodingSpotter",
           "ProposalSpotter", "Recording",
           "RollingWindowSpotter", "SkeletonBuffer", "SpottedAction", "Spotter", "SpottingError",
           "VotingSpotter", "train_spotting_model"]
