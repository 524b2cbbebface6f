"""The parallel package's error type."""

from __future__ import annotations

from edge_app.errors import EdgeAppError


class ParallelError(EdgeAppError, RuntimeError):
    """The engine cannot run: dask is not installed, the scheduler cannot be reached, or the
    options asking for it are wrong; the message names the value and the remedy."""
