"""Error hierarchy of ``calibration``.

Every leaf also inherits the matching builtin so callers can catch either. Messages name the file
(or input), the key or value that was wrong, and the way out.
"""

from __future__ import annotations


class CalibrationError(Exception):
    """Root of every error raised by ``calibration``."""


class CalibrationNotFound(CalibrationError, FileNotFoundError):
    """The calibration file does not exist."""


class CalibrationFileError(CalibrationError, ValueError):
    """A calibration file is not valid JSON, lacks a key, or holds a value that is not allowed."""


class SchemaVersionError(CalibrationFileError):
    """A calibration file of another (stale or unknown) schema version."""


class DeviceMismatch(CalibrationFileError):
    """A calibration file written for another device serial."""


class InvalidOption(CalibrationError, ValueError):
    """An option of the tool (board size, zone spec, ...) has a value that is not allowed."""


class CalibrationFailed(CalibrationError, RuntimeError):
    """The input cannot give a calibration (no board, too little depth, no floor, ...)."""


class BoardNotFound(CalibrationFailed):
    """No calibration board (or too few of its corners) was detected."""


class NotEnoughDepth(CalibrationFailed):
    """Too few valid depth pixels to measure anything."""


class FloorNotFound(CalibrationFailed):
    """The floor is not the dominant plane of the depth (or no plane fits)."""


class MarkerNotFound(CalibrationFailed):
    """An ArUco marker named on the command line was not detected."""
