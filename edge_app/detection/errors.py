"""Errors of the object detector. Messages name the value and the way out."""

from __future__ import annotations

from edge_app.errors import EdgeAppError


class DetectionError(EdgeAppError):
    """Root of the detector's errors."""


class DetectorModelError(DetectionError, ValueError):
    """The detector's model file is missing, corrupted, or not the layout the manifest says."""


class DetectionInputError(DetectionError, ValueError):
    """An image or an option given to the detector is not usable (shape, dtype, class name)."""
