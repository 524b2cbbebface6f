"""Errors of the runtime loop."""

from __future__ import annotations

from edge_app.errors import EdgeAppError


class LoopError(EdgeAppError):
    """Root of the runtime loop's own errors."""


class WorkerFailed(LoopError, RuntimeError):
    """A worker thread failed after its restarts: the run ends with exit status 1."""
