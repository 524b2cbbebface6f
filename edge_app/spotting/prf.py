"""Precision, recall and F1 from counts: the one place they are computed (stream scores, the
decoder's validation, the verifier's nested score, the benchmarks)."""

from __future__ import annotations

from typing import NamedTuple


class PRF(NamedTuple):
    """Precision (over detections), recall (over true actions) and their harmonic mean; 0 where
    a count is 0."""

    precision: float
    recall: float
    f1: float


def prf(tp: int, n_detections: int, n_truth: int) -> PRF:
    """PRF of ``tp`` matched detections out of ``n_detections``, against ``n_truth`` actions."""
    p = tp / n_detections if n_detections else 0.0
    r = tp / n_truth if n_truth else 0.0
    return PRF(p, r, 2 * p * r / (p + r) if p + r else 0.0)
