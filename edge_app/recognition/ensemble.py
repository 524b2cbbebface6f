"""``auto``'s top-k ensemble (issue 26, lever 1): several NBNN variants fitted on the same data,
their per-query class costs each divided by its mean over the classes (scale-free across
feature spaces) and averaged; the lowest wins. ``selection.select_variant`` chooses the members
(the top k of its inner ranking, k by the same inner folds); one member is the plain variant.

The ensemble has the classifier's interface (fit, describe, fit_descriptors, decision_scores,
scores_from_descriptors, predict, predict_with_confidence, classes_, object_actions_,
train_durations_s_); a "descriptor" of one segment is the tuple of its members' descriptors.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.nbnn import NBNNClassifier, best_actions, margin_confidence

FloatArray = npt.NDArray[np.float32]
Descriptors = tuple[FloatArray, ...]  # one per member


def combine(scores: Sequence[FloatArray]) -> FloatArray:
    """(n, C) costs of each member → their mean after dividing each row by its mean."""
    out = np.zeros_like(np.asarray(scores[0], np.float64))
    for s in scores:
        s64 = np.asarray(s, np.float64)
        out += s64 / np.maximum(s64.mean(axis=1, keepdims=True), 1e-12)
    return (out / len(scores)).astype(np.float32)


class EnsembleClassifier:
    """members: unfitted (or fitted) classifiers of one joint set; variants: their names."""

    def __init__(self, members: Sequence[NBNNClassifier], variants: Sequence[str]) -> None:
        if not members or len(members) != len(variants):
            raise RecognitionError(f"an ensemble of {len(members)} members named by "
                                   f"{len(variants)} variants; give one name per member")
        if len({m.joint_set for m in members}) != 1:
            raise RecognitionError("the ensemble's members work in different joint sets "
                                   f"{sorted({m.joint_set for m in members})}")
        self.members = list(members)
        self.variants = list(variants)

    @property
    def joint_set(self) -> str:
        return self.members[0].joint_set

    @property
    def mirror(self) -> bool:
        """Whether any member trains on mirror images (their descriptors are then needed)."""
        return any(m.mirror for m in self.members)

    @property
    def augment_views(self) -> int:
        return max(m.augment_views for m in self.members)

    def get_params(self) -> dict[str, Any]:
        return {"variants": list(self.variants)}

    def fit(self, segments: Sequence[npt.ArrayLike], labels: Sequence[str],
            objects: Sequence[str | None] | None = None, *, fps: Any = None
            ) -> EnsembleClassifier:
        """Every member on the same segments (see ``NBNNClassifier.fit``)."""
        for m in self.members:
            m.fit(segments, labels, objects, fps=fps)
        return self

    def describe(self, segment: npt.ArrayLike) -> Descriptors:
        return tuple(m.describe(segment) for m in self.members)

    def fit_descriptors(self, descs: Sequence[Descriptors], labels: Sequence[str],
                        lengths: Sequence[int] | None = None,
                        objects: Sequence[str | None] | None = None, *, fps: Any = None,
                        mirrored: Sequence[Descriptors] | None = None,
                        augmented: bool = False) -> EnsembleClassifier:
        """Every member from its part of :meth:`describe`'s tuples (``mirrored``: those of the
        mirror images, used by the members that train on them)."""
        for i, m in enumerate(self.members):
            m.fit_descriptors([d[i] for d in descs], labels, lengths, objects, fps=fps,
                              mirrored=[d[i] for d in mirrored]
                              if m.mirror and mirrored is not None else None,
                              augmented=augmented)
        return self

    def __getattr__(self, name: str) -> Any:
        """What ``fit`` learned that every member shares (``classes_``, ``object_actions_``,
        ``train_durations_s_``, ``train_lengths_``, ``n_train_segments_``, ``object_penalty``):
        the first member's."""
        if name in ("classes_", "object_actions_", "train_durations_s_", "train_lengths_",
                    "n_train_segments_", "n_background_", "object_penalty"):
            return getattr(self.__dict__["members"][0], name)
        raise AttributeError(name)

    def decision_scores(self, segments: Sequence[npt.ArrayLike],
                        objects: Sequence[str | None] | None = None) -> FloatArray:
        """(n_segments, n_classes) combined costs (lower is better), object cue applied."""
        return combine([m.decision_scores(segments, objects) for m in self.members])

    def scores_from_descriptors(self, descs: Sequence[Descriptors],
                                objects: Sequence[str | None] | None = None) -> FloatArray:
        return combine([m.scores_from_descriptors([d[i] for d in descs], objects)
                        for i, m in enumerate(self.members)])

    def predict(self, segments: Sequence[npt.ArrayLike],
                objects: Sequence[str | None] | None = None) -> npt.NDArray[np.str_]:
        return best_actions(self.classes_, self.decision_scores(segments, objects))[0]

    def predict_with_confidence(self, segments: Sequence[npt.ArrayLike],
                                objects: Sequence[str | None] | None = None
                                ) -> tuple[npt.NDArray[np.str_], FloatArray]:
        """Labels and the margin (d2 − d1) / d2 of the combined costs."""
        labels, scores = best_actions(self.classes_, self.decision_scores(segments, objects))
        return labels, margin_confidence(scores)


def ensemble_name(variants: Sequence[str]) -> str:
    """What a fold's ``chosen_variant`` says: the variant, or the members joined by " | "."""
    return " | ".join(variants)


def make_recogniser(variants: Sequence[str], joint_set: str, **overrides: Any
                    ) -> NBNNClassifier | EnsembleClassifier:
    """The variant's classifier, or (several) their ensemble, each with ``overrides``."""
    from edge_app.recognition.variants import make_classifier

    if len(variants) == 1:
        return make_classifier(variants[0], joint_set, **overrides)
    return EnsembleClassifier([make_classifier(v, joint_set, **overrides) for v in variants],
                              variants)


Recogniser = NBNNClassifier | EnsembleClassifier  # what a model file's recogniser section holds
