"""A verifier of decoded segments (a lever of ``stream_training``, run by the decoder as
``DecoderParams.verifier``): a logistic model of whether a final segment is a whole true action
(IoU ≥ 0.5 with one of its label), from what the decoder knew about it. Validated nested: fitted
on the detections of the other subject groups and scored on each group's own recordings, with
one threshold for all; the deployed one is fitted on every group's detections.

Features of a segment of action c over frames j..i (costs d per frame and class,
``verifier_feature_names``): its confidence (relative margin of the mean costs), the mean of
(d_bg − d_c) / d_bg over its frames, its duration's z-score under c's duration model and that
z-score's magnitude, ln of its duration (s), the share of its frames c won, the gap from the
last final segment and whether that was c too, and c itself (one indicator per action). The
decoder computes them from running sums; :func:`segment_features` computes them from the
costs directly (the reference). :data:`FEATURE_SETS` are the subsets training chooses from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.stream_eval import match
from edge_app.spotting.stream_model import (
    BACKGROUND,
    VERIFIER_FEATURES,
    DecoderParams,
    SegmentVerifier,
    verifier_feature_names,
)

N_FEATURES = len(VERIFIER_FEATURES)  # before the per-action indicators
THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6)
Row = tuple[str, bool, npt.NDArray[np.float64], npt.NDArray[np.bool_], int]
# name: how many of the leading features (None: all, the action indicators too)
FEATURE_SETS: dict[str, int | None] = {"margin and duration": 5, "+ context": N_FEATURES,
                                       "+ action": None}


def segment_features(seqs: npt.NDArray[np.int64], costs: npt.NDArray[np.floating],
                     classes: Sequence[str], params: DecoderParams, d: SpottedAction,
                     prev: tuple[str, int] | None = None) -> npt.NDArray[np.float64]:
    """Every feature (``verifier_feature_names``) of one decoded segment of a stream (frame
    numbers ``seqs`` (T,), costs (T, C) in ``classes`` order); prev: the label and end (ns)
    of the final segment before it."""
    actions = [c for c in classes if c != BACKGROUND]
    m = (seqs >= d.seq_start) & (seqs <= d.seq_end)
    c = np.asarray(costs, np.float64)[m]
    bg = c[:, list(classes).index(BACKGROUND)]
    acts = c[:, [list(classes).index(a) for a in actions]]
    own = c[:, list(classes).index(d.label)]
    ok = np.isfinite(bg) & np.isfinite(own)
    rel = float(np.mean((bg[ok] - own[ok]) / np.maximum(bg[ok], 1e-9))) if ok.any() else 0.0
    winner = np.argmin(np.where(np.isfinite(acts), acts, np.inf), axis=1)
    won = ((np.array(actions)[winner] == d.label) & (own < bg))[ok]
    dur_s = max((d.t_end_ns - d.t_start_ns) / 1e9, 1e-3)
    dm = params.durations[d.label]
    z = (np.log(dur_s) - dm.mu) / dm.sd
    gap = 30.0 if prev is None else min(max((d.t_start_ns - prev[1]) / 1e9, 0.0), 30.0)
    head = [d.confidence, rel, z, abs(z), np.log(dur_s), float(won.mean()) if ok.any() else 0.0,
            np.log(0.1 + gap), float(prev is not None and prev[0] == d.label)]
    return np.concatenate([head, [float(a == d.label) for a in actions]])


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
    :func:`nested_f1`, features of :func:`verifier_feature_names` of ``actions``) in columns
    ``cols``."""
    xs = [x[:, cols] for _, _, x, _, _ in rows if x.shape[0]]
    ys = [y for _, _, x, y, _ in rows if x.shape[0]]
    if not xs:
        return None
    names = verifier_feature_names(tuple(actions))
    return fit_logistic(np.concatenate(xs), np.concatenate(ys), threshold,
                        [names[c] for c in cols])


class NestedScore(NamedTuple):
    """Pooled F1@0.5 (and its precision and recall) over the real streams at the threshold."""

    f1: float
    threshold: float
    precision: float = 0.0
    recall: float = 0.0


def nested_f1(rows: Sequence[Row], cols: Sequence[int] | None = None) -> NestedScore:
    """Pooled F1@0.5 over the real streams when each group's detections are kept only if the
    logistic model fitted on the other groups' detections gives them a probability ≥ the
    threshold (the best of :data:`THRESHOLDS`, chosen on these nested scores), and that
    threshold. rows: per stream (group, real, features (n, F), hits (n,), true actions);
    cols: the feature columns used (default all)."""
    if cols is not None:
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
    best = NestedScore(0.0, THRESHOLDS[0])
    for th in THRESHOLDS:
        tp = n_det = n_gt = 0
        for (_, real, _x, y, n), p in zip(rows, probs, strict=True):
            if not real:
                continue
            keep = p >= th
            tp += int(np.sum(y & keep))
            n_det += int(np.sum(keep))
            n_gt += n
        pr, rc = tp / max(n_det, 1), tp / max(n_gt, 1)
        f = 2 * pr * rc / (pr + rc) if pr + rc else 0.0
        if f > best.f1:
            best = NestedScore(f, th, pr, rc)
    return best
