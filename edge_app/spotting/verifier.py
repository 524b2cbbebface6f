"""A verifier of decoded segments (a measurement lever of ``stream_training``): a logistic model
of whether a final segment is a whole true action (IoU ≥ 0.5 with one of its label), from
what the decoder knew about it, fitted on the detections of the other subject groups and
scored on each group's own recordings (nested), with one threshold for all.

Features of a segment of action c over frames j..i (costs d per frame and class):
its confidence (relative margin of the mean costs), the mean of (d_bg − d_c) / d_bg over its
frames, its duration's z-score under c's duration model and that z-score's magnitude, and
ln of its duration (s).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from edge_app.recognition.stream_model import BACKGROUND, DecoderParams
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.stream_eval import match

N_FEATURES = 5
THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6)


def segment_features(seqs: npt.NDArray[np.int64], costs: npt.NDArray[np.floating],
                     classes: Sequence[str], params: DecoderParams,
                     d: SpottedAction) -> npt.NDArray[np.float64]:
    """(N_FEATURES,) features of one decoded segment of a stream (frame numbers ``seqs`` (T,),
    costs (T, C) in ``classes`` order)."""
    m = (seqs >= d.seq_start) & (seqs <= d.seq_end)
    c = np.asarray(costs, np.float64)[m]
    bg = c[:, list(classes).index(BACKGROUND)]
    own = c[:, list(classes).index(d.label)]
    ok = np.isfinite(bg) & np.isfinite(own)
    rel = float(np.mean((bg[ok] - own[ok]) / np.maximum(bg[ok], 1e-9))) if ok.any() else 0.0
    dur_s = max((d.t_end_ns - d.t_start_ns) / 1e9, 1e-3)
    dm = params.durations[d.label]
    z = (np.log(dur_s) - dm.mu) / dm.sd
    return np.array([d.confidence, rel, z, abs(z), np.log(dur_s)])


def hits(dets: Sequence[SpottedAction], truth: Sequence[tuple[str, int, int]]
         ) -> npt.NDArray[np.bool_]:
    """Which detections match a true action at IoU 0.5."""
    d = [(x.label, x.seq_start, x.seq_end, x.confidence) for x in dets]
    out = np.zeros(len(d), bool)
    for i, _ in match(d, list(truth), 0.5):
        out[i] = True
    return out


def nested_f1(rows: Sequence[tuple[str, bool, npt.NDArray[np.float64], npt.NDArray[np.bool_],
                                   int]]) -> tuple[float, float]:
    """Pooled F1@0.5 over the real streams when each group's detections are kept only if the
    logistic model fitted on the other groups' detections gives them a probability ≥ the
    threshold (the best of :data:`THRESHOLDS`, chosen on these nested scores), and that
    threshold. rows: per stream (group, real, features (n, F), hits (n,), true actions)."""
    from sklearn.linear_model import LogisticRegression

    groups = sorted({g for g, *_ in rows})
    probs: list[npt.NDArray[np.float64]] = []
    for g, _real, x, _y, _n in rows:
        other = [(xx, yy) for gg, _, xx, yy, _ in rows if gg != g and xx.shape[0]]
        xs = np.concatenate([o[0] for o in other]) if other else np.zeros((0, N_FEATURES))
        ys = np.concatenate([o[1] for o in other]) if other else np.zeros(0, bool)
        if x.shape[0] == 0 or len(set(ys.tolist())) < 2 or len(groups) < 2:
            probs.append(np.ones(x.shape[0]))
            continue
        mu, sd = xs.mean(axis=0), xs.std(axis=0) + 1e-9
        clf = LogisticRegression(C=1.0, max_iter=2000).fit((xs - mu) / sd, ys)
        probs.append(clf.predict_proba((x - mu) / sd)[:, 1])
    best = (0.0, THRESHOLDS[0])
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
        if f > best[0]:
            best = (f, th)
    return best
