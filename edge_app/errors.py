"""Error hierarchy of edge_app. Messages carry the value that was wrong and the way out."""

from __future__ import annotations


class EdgeAppError(Exception):
    """Root of every error raised by ``edge_app``."""


class UsageError(EdgeAppError, ValueError):
    """A command-line argument or option value is not allowed."""


class ImportFormatError(EdgeAppError, ValueError):
    """A source dataset folder or file does not look like the format asked for."""


class NotFittedError(EdgeAppError, RuntimeError):
    """A model was used before fit() or load()."""


class ModelFormatError(EdgeAppError, ValueError):
    """A model file is corrupt, of another format version, or of another joint set."""


class SegmentError(EdgeAppError, ValueError):
    """A segment's joints cannot be turned into features (too few frames, a joint never seen,
    the wrong shape)."""


class UnsafePickleError(EdgeAppError, ValueError):
    """A pickle asked for something other than plain containers, numbers, strings, arrays."""
