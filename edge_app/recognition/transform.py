"""Block normalisation + PCA as one linear map y = x @ projection − offset: each block of a
descriptor scaled to unit total variance times its weight, then the leading PCA axes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from edge_app.errors import NotFittedError
from edge_app.recognition.errors import RecognitionError

FloatArray = npt.NDArray[np.float32]
NORMALISATIONS = ("block",)  # the others (zscore, minmax, none) lost and were removed


def block_scale(total_variance: float, weight: float) -> float:
    """The scale of a block of this total variance (the sum over its columns) and weight."""
    return weight / float(np.sqrt(max(total_variance, 1e-12)))


class BlockPCA:
    """Block normalisation then PCA, an estimator (``fit`` learns the ``_`` attributes).

    ``blocks``: (size, weight) per block, in column order; ``normalisation``: "block" (the one
    kept); ``n_components``: 0 or ≥ D: no PCA; ``randomized_above``: randomized SVD
    above this many columns; ``max_fit_rows``: axes fitted on every (N // it)-th row (0: all).
    Learned: ``scale_``/``shift_`` (D,), ``components_`` (k, D), ``mean_`` (D,), folded into
    ``projection_`` (D, k) and ``offset_`` (k,).
    """

    def __init__(self, blocks: Sequence[tuple[int, float]] = (), normalisation: str = "block",
                 n_components: int = 128, randomized_above: int = 500, max_fit_rows: int = 0,
                 random_state: int = 0) -> None:
        self.blocks = blocks
        self.normalisation = normalisation
        self.n_components = n_components
        self.randomized_above = randomized_above
        self.max_fit_rows = max_fit_rows
        self.random_state = random_state

    def _validate(self, d: int) -> None:
        if self.normalisation not in NORMALISATIONS:
            raise RecognitionError(f"normalisation={self.normalisation!r}; allowed: "
                             f"{', '.join(NORMALISATIONS)}")
        if self.n_components < 0 or self.max_fit_rows < 0:
            raise RecognitionError(f"n_components={self.n_components}, max_fit_rows="
                             f"{self.max_fit_rows}: must be >= 0 (0 = no PCA / every row)")
        size = sum(n for n, _ in self.blocks)
        if size != d:
            raise RecognitionError(f"descriptors have {d} dimensions, the blocks {size}; describe "
                             "them with the features the blocks come from")

    def fit(self, x: npt.ArrayLike) -> BlockPCA:
        """Learn the normalisation and the principal axes of the rows x (N, D)."""
        x = np.asarray(x, np.float32)
        self._validate(x.shape[1])
        self.scale_, self.shift_ = self._normalisation(x)
        z = (x - self.shift_) * self.scale_
        self.components_, self.mean_ = self._pca(z)
        self.projection_ = (self.scale_[:, None] * self.components_.T).astype(np.float32)
        self.offset_ = ((self.shift_ * self.scale_ + self.mean_)
                        @ self.components_.T).astype(np.float32)
        return self

    def transform(self, x: npt.ArrayLike) -> FloatArray:
        """The projected rows (N, k) of x (N, D)."""
        if not hasattr(self, "projection_"):
            raise NotFittedError("this BlockPCA is not fitted; call fit() first")
        out: FloatArray = (np.asarray(x, np.float32) @ self.projection_
                           - self.offset_).astype(np.float32)
        return out

    def _normalisation(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        mean = x.mean(axis=0)
        var = x.var(axis=0)
        scale = np.empty(x.shape[1], np.float32)
        lo = 0
        for size, weight in self.blocks:
            scale[lo:lo + size] = block_scale(float(var[lo:lo + size].sum()), weight)
            lo += size
        return scale, mean.astype(np.float32)

    def _pca(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Components (k, D) and mean (D,) of z; the identity without PCA."""
        from sklearn.decomposition import PCA

        n, d = z.shape
        if self.n_components == 0 or self.n_components >= d:
            return np.eye(d, dtype=np.float32), np.zeros(d, np.float32)
        k = min(self.n_components, n)
        step = max(1, n // self.max_fit_rows) if self.max_fit_rows else 1
        # randomized SVD: the spectrum of these descriptors decays fast, so it matches the
        # full SVD's subspace at a fraction of the time
        pca = (PCA(n_components=k, svd_solver="randomized", iterated_power=3,
                   random_state=self.random_state) if d > self.randomized_above
               else PCA(n_components=k, svd_solver="full")).fit(z[::step])
        return pca.components_.astype(np.float32), pca.mean_.astype(np.float32)
