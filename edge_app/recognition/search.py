"""Nearest-neighbour search for NBNN: per-class minimum squared distances.

``ExactSearch``: one BLAS matrix product per query chunk (memory bounded by ``max_elems``) and a
per-class minimum with ``np.minimum.reduceat`` over class-sorted training rows.
``HnswSearch``: one ``hnswlib`` graph per class (approximate; ``ExactSearch`` is its reference).
"""

from __future__ import annotations

import itertools
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float32]


class ClassSearch(Protocol):
    def min_sq_dist(self, queries: FloatArray) -> FloatArray:
        """(n, d) queries → (n, C) squared distance to each class's nearest training row."""
        ...


class ExactSearch:
    """Exact search over ``data`` (N, d) sorted by class (``starts`` (C,): first rows):
    ‖q − x‖² = ‖q‖² + [q | 1] @ [−2X | ‖x‖²]ᵀ, laid out for contiguous rows."""

    def __init__(self, data: FloatArray, starts: npt.NDArray[np.intp],
                 max_elems: int = 1 << 24) -> None:
        x = np.asarray(data, dtype=np.float32)
        self.n_rows = x.shape[0]
        self.starts = np.asarray(starts, dtype=np.intp)
        sq = np.einsum("ij,ij->i", x, x)
        self._aug_t = np.ascontiguousarray(np.concatenate([-2.0 * x, sq[:, None]], axis=1).T,
                                           dtype=np.float32)
        self.max_elems = max_elems

    def min_sq_dist(self, queries: FloatArray) -> FloatArray:
        q = np.asarray(queries, dtype=np.float32)
        n = q.shape[0]
        qa = np.empty((n, q.shape[1] + 1), np.float32)
        qa[:, :-1] = q
        qa[:, -1] = 1.0
        out = np.empty((n, self.starts.size), np.float32)
        rows = max(1, self.max_elems // max(1, self.n_rows))
        for lo in range(0, n, rows):  # bounds memory to max_elems floats per block
            hi = min(n, lo + rows)
            out[lo:hi] = np.minimum.reduceat(qa[lo:hi] @ self._aug_t, self.starts, axis=1)
        out += np.einsum("ij,ij->i", q, q)[:, None]
        np.maximum(out, 0.0, out=out)  # rounding can go slightly negative
        return out


class HnswSearch:
    """An hnswlib graph per class (L2); ``m``: links per node, ``ef_construction``/``ef``:
    candidate lists; built single-threaded with a fixed seed (the same data, the same index)."""

    def __init__(self, data: FloatArray, starts: npt.NDArray[np.intp], m: int = 16,
                 ef_construction: int = 100, ef: int = 32) -> None:
        import hnswlib

        bounds = [*np.asarray(starts).tolist(), data.shape[0]]
        self._indexes = []
        for lo, hi in itertools.pairwise(bounds):
            part = np.ascontiguousarray(data[lo:hi], dtype=np.float32)
            index = hnswlib.Index(space="l2", dim=part.shape[1])
            index.init_index(max_elements=max(1, part.shape[0]), M=m,
                             ef_construction=ef_construction, random_seed=0)
            index.set_num_threads(1)
            index.add_items(part, np.arange(part.shape[0]))
            index.set_ef(max(ef, 1))
            self._indexes.append(index)

    def min_sq_dist(self, queries: FloatArray) -> FloatArray:
        q = np.ascontiguousarray(queries, dtype=np.float32)
        out = np.empty((q.shape[0], len(self._indexes)), np.float32)
        for k, index in enumerate(self._indexes):
            _, dist = index.knn_query(q, k=1, num_threads=1)
            out[:, k] = dist[:, 0]  # hnswlib's "l2" space is the squared distance
        return out


SEARCHES = ("exact", "hnsw")  # FLANN was retired (issue 24; benchmarks/msr_action3d.py keeps it)


def make_search(kind: str, data: FloatArray, starts: npt.NDArray[np.intp],
                **options: int) -> ClassSearch:
    if kind == "exact":
        return ExactSearch(data, starts)
    if kind == "hnsw":
        return HnswSearch(data, starts, **options)
    raise ValueError(f"search={kind!r}; allowed: {', '.join(SEARCHES)}")
