"""A discriminative frame classifier of the decoding spotter (issue 26, lever 3): per frame,
the log-probability of each class (the actions and the background) from the frame's own
descriptor, beside the nearest-neighbour costs.

Its features are the frame's projected descriptor (the pools' PCA space, k values) and the
log of each displacement block's mean joint speed (one per lag: how much moved over the last
0.133, 0.5, 1 s). It is a multinomial logistic regression with balanced class weights, fitted
on the frames the pools are fitted on (the same labels). The decoder adds ``frame_weight`` ×
(log p(action) − log p(background)) per second of a frame to that action's evidence
(``decoder``; weight 0: off, the tuner chooses).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app.errors import ModelFormatError
from edge_app.spotting.interface import SpottingError

PREFIX = "_p:"  # the score columns it adds: "_p:<class>" per class
CLIP = 12.0  # a log-probability difference counts at most this much


def frame_columns(classes: Sequence[str]) -> tuple[str, ...]:
    """The names of the log-probability columns of ``classes``."""
    return tuple(PREFIX + c for c in classes)


@dataclass(frozen=True)
class FrameClassifier:
    """Log-probabilities per frame of ``classes``: z = (x − mean) / sd, log softmax(z @ coef.T
    + intercept), x = :func:`frame_features`."""

    classes: tuple[str, ...]
    coef: tuple[tuple[float, ...], ...]
    intercept: tuple[float, ...]
    mean: tuple[float, ...]
    sd: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.mean)
        if (not n or len(self.sd) != n or len(self.coef) != len(self.classes)
                or len(self.intercept) != len(self.classes) or any(len(c) != n for c in self.coef)
                or min(self.sd) <= 0):
            raise ModelFormatError(f"frame classifier: {len(self.coef)} coefficient rows for "
                                   f"{len(self.classes)} classes, {n} means, {len(self.sd)} "
                                   "deviations; rebuild the model with 'edge-app train'")

    def log_proba(self, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, C) log-probabilities of features x (n, F)."""
        z = (np.asarray(x, np.float64) - np.asarray(self.mean)) / np.asarray(self.sd)
        a = z @ np.asarray(self.coef).T + np.asarray(self.intercept)
        a -= a.max(axis=1, keepdims=True)
        out: npt.NDArray[np.float64] = a - np.log(np.exp(a).sum(axis=1, keepdims=True))
        return out

    def to_json(self) -> dict[str, Any]:
        """The classifier as a JSON object (:meth:`from_json` reads it)."""
        return {"classes": list(self.classes), "coef": [list(c) for c in self.coef],
                "intercept": list(self.intercept), "mean": list(self.mean), "sd": list(self.sd)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FrameClassifier:
        """The classifier of :meth:`to_json` (every field required)."""
        try:
            return cls(tuple(str(c) for c in d["classes"]),
                       tuple(tuple(float(v) for v in row) for row in d["coef"]),
                       tuple(float(v) for v in d["intercept"]),
                       tuple(float(v) for v in d["mean"]), tuple(float(v) for v in d["sd"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ModelFormatError(f"the stream model's frame classifier is malformed ({e!r}): "
                                   "rebuild the model with 'edge-app train'") from e


def frame_features(desc: npt.ArrayLike, projected: npt.ArrayLike, block_sizes: Sequence[int]
                   ) -> npt.NDArray[np.float64]:
    """(n, k + L) features of frames: their projected descriptors (n, k) and, per displacement
    block of the descriptors (n, D) (blocks of ``block_sizes``, the posture's first, then one
    of J × 3 per lag), ln(1e-3 + the mean joint displacement)."""
    d = np.asarray(desc, np.float64)
    edges = np.cumsum([0, *block_sizes])
    speeds = [np.linalg.norm(d[:, a:b].reshape(d.shape[0], -1, 3), axis=2).mean(axis=1)
              for a, b in itertools.pairwise(edges[1:])]
    return np.concatenate([np.asarray(projected, np.float64),
                           np.log(1e-3 + np.stack(speeds, axis=1))], axis=1)


def fit_frame_classifier(x: npt.NDArray[np.float64], y: npt.NDArray[np.str_],
                         classes: Sequence[str], max_rows: int = 60000, seed: int = 0
                         ) -> FrameClassifier:
    """The classifier of frames' features x (n, F) and labels y (n,) (each one of
    ``classes``), fitted on at most ``max_rows`` frames (a seeded subset; NaN rows dropped)."""
    from sklearn.linear_model import LogisticRegression

    ok = np.all(np.isfinite(x), axis=1)
    x, y = x[ok], y[ok]
    missing = sorted(set(classes) - set(y.tolist()))
    if missing or set(y.tolist()) - set(classes):
        raise SpottingError(f"the frame classifier needs frames of every class and no other; "
                            f"missing {missing}")
    if x.shape[0] > max_rows:
        pick = np.sort(np.random.default_rng(seed).choice(x.shape[0], max_rows, replace=False))
        x, y = x[pick], y[pick]
    mu, sd = x.mean(axis=0), x.std(axis=0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    clf = LogisticRegression(C=1.0, max_iter=300, class_weight="balanced").fit((x - mu) / sd, y)
    order = [list(clf.classes_).index(c) for c in classes]
    return FrameClassifier(tuple(classes),
                           tuple(tuple(float(v) for v in clf.coef_[k]) for k in order),
                           tuple(float(clf.intercept_[k]) for k in order),
                           tuple(float(v) for v in mu), tuple(float(v) for v in sd))
