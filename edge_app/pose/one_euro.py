"""One Euro filter (Casiez, Roussel, Vogel, CHI 2012), vectorised over any array shape.

Per element: a low-pass whose cutoff rises with speed, f_c = min_cutoff + beta·|ẋ|, so slow
motion is smoothed hard (jitter) and fast motion follows with little lag. α = 1 / (1 + τ/Δt),
τ = 1 / (2π f_c). NaN input gives NaN output and forgets that element, which restarts fresh.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def _alpha(cutoff_hz: F64 | float, dt_s: float) -> F64:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, np.float64))
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter:
    """min_cutoff_hz: at rest; beta: gain per unit/s of speed; d_cutoff_hz: of the speed."""

    def __init__(self, min_cutoff_hz: float = 1.0, beta: float = 0.5,
                 d_cutoff_hz: float = 1.0) -> None:
        self.min_cutoff_hz = min_cutoff_hz
        self.beta = beta
        self.d_cutoff_hz = d_cutoff_hz
        self.reset()

    def reset(self) -> None:
        self._x: F64 | None = None
        self._dx: F64 | None = None
        self._t_s: float | None = None

    def __call__(self, x: npt.ArrayLike, t_s: float) -> F64:
        """Filtered copy of ``x`` at time ``t_s`` (seconds, increasing)."""
        x = np.asarray(x, np.float64)
        if self._x is None or self._x.shape != x.shape or self._t_s is None:
            self._x, self._dx, self._t_s = x.copy(), np.zeros_like(x), t_s
            return x.copy()
        assert self._dx is not None
        dt = t_s - self._t_s
        if dt <= 0.0:
            return np.where(np.isnan(x), np.nan, self._x)
        fresh = np.isnan(self._x) & ~np.isnan(x)
        dx = (x - self._x) / dt
        dx_hat = self._dx + _alpha(self.d_cutoff_hz, dt) * (dx - self._dx)
        cutoff = self.min_cutoff_hz + self.beta * np.abs(dx_hat)
        x_hat = self._x + _alpha(cutoff, dt) * (x - self._x)
        x_hat[fresh] = x[fresh]
        dx_hat[fresh | np.isnan(x)] = 0.0
        self._x, self._dx, self._t_s = x_hat, dx_hat, t_s
        return x_hat.copy()
