"""The recognition package's error type."""

from __future__ import annotations

from edge_app.errors import EdgeAppError


class RecognitionError(EdgeAppError, ValueError):
    """A recogniser option, training set or segment list is not allowed; the message names the
    value that was wrong, what is allowed and how to fix it."""
