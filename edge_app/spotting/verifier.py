"""A verifier of decoded segments (fitted by ``stream_training``, run by the decoder as
``DecoderParams.verifier``): a logistic model of whether a final segment is a whole true action
(IoU ≥ 0.5 with one of its label), from what the decoder knew about it. Validated nested: fitted
on the detections of the other subject groups and scored on each group's own recordings, with
one threshold for all (the feature set and threshold chosen by the tuner on that nested F1);
the deployed one is fitted on every group's detections.

Features of a segment of action c over frames j..i (costs d per frame and class,
``verifier_feature_names``): its confidence (relative margin of the mean costs), the mean of
(d_bg − d_c) / d_bg over its frames, its duration's z-score under c's duration model and that
z-score's magnitude, ln of its duration (s), the share of its frames c won, the gap from the
last final segment and whether that was c too, and c itself (one indicator per action). The
decoder computes them from running sums (``tests/test_decoding.py`` checks them against the
costs directly). :data:`FEATURE_SETS` are the subsets training chooses from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.prf import PRF, prf
from edge_app.spotting.stream_eval import match
from edge_app.spotting.stream_model import (
    VERIFIER_FEATURES,
    SegmentVerifier,
    verifier_feature_names,
)
from edge_app.spotting.tuner import tune

N_FEATURES = len(VERIFIER_FEATURES)  # before the per-action indicators
THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6)
Row = tuple[str, bool, npt.NDArray[np.float64], npt.NDArray[np.bool_], int]
# name: how many of the leading features (None: all, the action indicators too)
FEATURE_SETS: dict[str, int | None] = {"margin and duration": 5, "+ context": N_FEATURES,
                                       "+ action": None}


def columns(name: str, n_actions: int) -> list[int]:
    """The feature columns of :data:`FEATURE_SETS` entry ``name``."""
    n = FEATURE_SETS[name]
    return list(range(N_FEATURES + n_actions if n is None else n))


def hits(dets: Sequence[SpottedAction], truth: Sequence[tuple[str, int, int]]
         ) -> npt.NDArray[np.bool_]:
    """Which detections match a true action at IoU 0.5."""
    d = [(x.label, x.seq_start, x.seq_end, x.confidence) for x in dets]
    out = np.zeros(len(d), bool)
    for i, _ in match(d, list(truth), 0.5):
        out[i] = True
    return out


def fit_logistic(xs: npt.NDArray[np.float64], ys: npt.NDArray[np.bool_], threshold: float,
                 names: Sequence[str]) -> SegmentVerifier | None:
    """The verifier fitted on detections' features xs (n, F) named ``names`` and hits ys (n,);
    None when the hits are all one way (nothing to learn)."""
    from sklearn.linear_model import LogisticRegression

    if xs.shape[0] == 0 or len(set(ys.tolist())) < 2:
        return None
    mu, sd = xs.mean(axis=0), xs.std(axis=0)
    sd = np.where(sd < 1e-6, 1.0, sd)  # a constant column (an action never detected)
    clf = LogisticRegression(C=1.0, max_iter=2000).fit((xs - mu) / sd, ys)
    return SegmentVerifier(tuple(names), tuple(float(v) for v in clf.coef_[0]),
                           float(clf.intercept_[0]),
                           tuple(float(v) for v in mu), tuple(float(v) for v in sd), threshold)


def fit_verifier(rows: Sequence[Row], threshold: float, actions: Sequence[str],
                 cols: Sequence[int]) -> SegmentVerifier | None:
    """The deployed verifier: fitted on every stream's detections (rows as in
    :func:`nested_probabilities`, features of :func:`verifier_feature_names` of ``actions``)
    in columns ``cols``."""
    xs = [x[:, cols] for _, _, x, _, _ in rows if x.shape[0]]
    ys = [y for _, _, x, y, _ in rows if x.shape[0]]
    if not xs:
        return None
    names = verifier_feature_names(tuple(actions))
    return fit_logistic(np.concatenate(xs), np.concatenate(ys), threshold,
                        [names[c] for c in cols])


@dataclass(frozen=True)
class VerifierChoice:
    """What the verifier's validation chooses: a :data:`FEATURE_SETS` entry and the threshold."""

    features: str
    threshold: float


@dataclass(frozen=True)
class NestedVerifier:
    """The chosen feature set and threshold, their nested PRF over the real streams, and the
    nested F1 of each feature set at its best threshold."""

    choice: VerifierChoice
    score: PRF
    by_features: dict[str, float]


def nested_probabilities(rows: Sequence[Row], cols: Sequence[int]
                         ) -> list[npt.NDArray[np.float64]]:
    """Per stream, each detection's probability by the logistic model fitted on the other
    groups' detections in columns ``cols`` (1 where there is nothing to fit). rows: per stream
    (group, real, features (n, F), hits (n,), true actions)."""
    rows = [(g, real, x[:, list(cols)], y, n) for g, real, x, y, n in rows]
    groups = sorted({g for g, *_ in rows})
    fitted: dict[str, SegmentVerifier | None] = {}
    probs: list[npt.NDArray[np.float64]] = []
    for g, _real, x, _y, _n in rows:
        if g not in fitted:
            other = [(xx, yy) for gg, _, xx, yy, _ in rows if gg != g and xx.shape[0]]
            fitted[g] = (fit_logistic(np.concatenate([o[0] for o in other]),
                                      np.concatenate([o[1] for o in other]), 0.0,
                                      [str(k) for k in range(rows[0][2].shape[1])])
                         if other and len(groups) >= 2 else None)
        v = fitted[g]
        probs.append(np.ones(x.shape[0]) if v is None or x.shape[0] == 0
                     else np.array([v.probability(r) for r in x]))
    return probs


def nested_score(rows: Sequence[Row], probs: Sequence[npt.NDArray[np.float64]],
                 threshold: float) -> PRF:
    """Pooled PRF@0.5 over the real streams when a detection is kept only if its nested
    probability is ≥ ``threshold``."""
    tp = n_det = n_gt = 0
    for (_, real, _x, y, n), p in zip(rows, probs, strict=True):
        if real:
            keep = p >= threshold
            tp += int(np.sum(y & keep))
            n_det += int(np.sum(keep))
            n_gt += n
    return prf(tp, n_det, n_gt)


def choose_verifier(rows: Sequence[Row], n_actions: int,
                    sets: Sequence[str] = tuple(FEATURE_SETS)) -> NestedVerifier:
    """The feature set and threshold (of ``sets`` × :data:`THRESHOLDS`) with the best nested
    F1 over the real streams, by the tuner (every point; ties go to the smaller set and the
    lower threshold)."""
    probs: dict[str, list[npt.NDArray[np.float64]]] = {}
    scores: dict[VerifierChoice, PRF] = {}

    def objective(c: VerifierChoice) -> float:
        if c.features not in probs:
            probs[c.features] = nested_probabilities(rows, columns(c.features, n_actions))
        scores[c] = nested_score(rows, probs[c.features], c.threshold)
        return scores[c].f1

    best = tune(VerifierChoice(sets[0], THRESHOLDS[0]),
                {"features": tuple(sets), "threshold": THRESHOLDS}, objective,
                exhaustive=True)
    by_features = {name: max(v.f1 for c, v in scores.items() if c.features == name)
                   for name in sets}
    return NestedVerifier(best.settings, scores[best.settings], by_features)
