"""A boundary model of the decoding spotter (issue 26, lever 3): per frame, the log-odds that an
action starts there and that one ends there, from the frame's own descriptor (causal: what a
live stream knows at that frame).

Its features are the frame's projected descriptor (the pools' PCA space, k values) and the
log of each displacement block's mean joint speed (one per lag: how much moved over the last
0.133, 0.5, 1 s). Its labels come from streams whose boundaries are exact, the synthetic
streams chained from labelled segments (``synthetic_streams``): a frame within ``width_s`` of
a segment's first frame is a start, within ``width_s`` of its last an end (the nearer one where
both), every other frame neither. A three-class logistic regression with balanced class
weights gives the two log-odds against "neither", centred on the training frames' mean (an
average frame scores 0) and clipped to ±:data:`CLIP`; the decoder adds
``boundary_weight`` × (start score of a segment's first frame + end score of its last) to the
segment's score (``decoder``; weight 0: off, the tuner chooses).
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

BOUNDARY_COLUMNS = ("_start", "_end")  # the score columns a boundary model adds
CLIP = 8.0
NEITHER, START, END = 0, 1, 2


@dataclass(frozen=True)
class BoundaryModel:
    """Start and end log-odds per frame: z = (x − mean) / sd, scores = z @ coef.T + intercept
    (2 rows: start, end; against "neither"), x = :func:`boundary_features`."""

    coef: tuple[tuple[float, ...], tuple[float, ...]]
    intercept: tuple[float, float]
    mean: tuple[float, ...]
    sd: tuple[float, ...]
    width_s: float

    def __post_init__(self) -> None:
        n = len(self.mean)
        if not n or len(self.sd) != n or any(len(c) != n for c in self.coef) or min(self.sd) <= 0:
            raise ModelFormatError(f"boundary model: {len(self.coef[0])} coefficients, {n} means, "
                                   f"{len(self.sd)} deviations; rebuild the model with "
                                   "'edge-app train'")

    def scores(self, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(n, 2) start and end log-odds of features x (n, F) (NaN rows: NaN)."""
        z = (np.asarray(x, np.float64) - np.asarray(self.mean)) / np.asarray(self.sd)
        out: npt.NDArray[np.float64] = np.clip(z @ np.asarray(self.coef).T
                                               + np.asarray(self.intercept), -CLIP, CLIP)
        return out

    def to_json(self) -> dict[str, Any]:
        """The model as a JSON object (:meth:`from_json` reads it)."""
        return {"coef": [list(c) for c in self.coef], "intercept": list(self.intercept),
                "mean": list(self.mean), "sd": list(self.sd), "width_s": self.width_s}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> BoundaryModel:
        """The model of :meth:`to_json` (every field required)."""
        try:
            c0, c1 = (tuple(float(v) for v in row) for row in d["coef"])
            i0, i1 = (float(v) for v in d["intercept"])
            return cls((c0, c1), (i0, i1), tuple(float(v) for v in d["mean"]),
                       tuple(float(v) for v in d["sd"]), float(d["width_s"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ModelFormatError(f"the stream model's boundary model is malformed ({e!r}): "
                                   "rebuild the model with 'edge-app train'") from e


def boundary_features(desc: npt.ArrayLike, projected: npt.ArrayLike, block_sizes: Sequence[int]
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


def boundary_labels(times_ns: npt.ArrayLike, seqs: npt.ArrayLike,
                    segments: Sequence[tuple[str, int, int]], width_s: float
                    ) -> npt.NDArray[np.intp]:
    """Per frame (T,) of a stream with frame numbers ``seqs`` (increasing) at ``times_ns``:
    :data:`START` within ``width_s`` of a segment's first frame (its first frame numbered
    ``first`` or later: the same frame unless the stream was decimated), :data:`END` within it
    of a segment's last (numbered ``last`` or earlier), the nearer where both, else
    :data:`NEITHER`."""
    t = np.asarray(times_ns, np.int64)
    q = np.asarray(seqs, np.int64)
    d_start = np.full(t.size, np.inf)
    d_end = np.full(t.size, np.inf)
    for _, first, last in segments:
        i = int(np.searchsorted(q, first, side="left"))
        j = int(np.searchsorted(q, last, side="right")) - 1
        if i <= j:
            np.minimum(d_start, np.abs(t - t[i]) / 1e9, out=d_start)
            np.minimum(d_end, np.abs(t - t[j]) / 1e9, out=d_end)
    out = np.full(t.size, NEITHER, np.intp)
    lim = width_s + 1e-9
    out[(d_start <= lim) & (d_start <= d_end)] = START
    out[(d_end <= lim) & (d_end < d_start)] = END
    return out


def fit_boundary(features: Sequence[npt.NDArray[np.float64]],
                 labels: Sequence[npt.NDArray[np.intp]], width_s: float,
                 max_rows: int = 60000, seed: int = 0) -> BoundaryModel:
    """The boundary model fitted on frames' features (T_i, F) and labels (T_i,) (of
    :func:`boundary_labels`), on at most ``max_rows`` frames (a seeded subset; NaN rows
    dropped)."""
    from sklearn.linear_model import LogisticRegression

    x = np.concatenate(features)
    y = np.concatenate(labels)
    ok = np.all(np.isfinite(x), axis=1)
    x, y = x[ok], y[ok]
    if set(np.unique(y).tolist()) != {NEITHER, START, END}:
        raise SpottingError(f"the boundary model needs frames of starts, ends and neither; got "
                            f"classes {np.unique(y).tolist()} in {x.shape[0]} frames")
    if x.shape[0] > max_rows:
        pick = np.sort(np.random.default_rng(seed).choice(x.shape[0], max_rows, replace=False))
        x, y = x[pick], y[pick]
    mu, sd = x.mean(axis=0), x.std(axis=0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    clf = LogisticRegression(C=1.0, max_iter=1000, class_weight="balanced").fit((x - mu) / sd, y)
    w = clf.coef_  # rows in class order 0, 1, 2 (the intercepts: the centring below)
    coef = np.stack([w[START] - w[NEITHER], w[END] - w[NEITHER]])
    # centred: the mean training frame scores 0, so the decoder's term moves cuts to likely
    # boundaries without acting as a bias against every segment
    raw = ((x - mu) / sd) @ coef.T
    icpt = -raw.mean(axis=0)
    return BoundaryModel((tuple(float(v) for v in coef[0]), tuple(float(v) for v in coef[1])),
                         (float(icpt[0]), float(icpt[1])),
                         tuple(float(v) for v in mu), tuple(float(v) for v in sd), width_s)
