"""Errors of the skeleton tracker. Messages name the value and the way out."""

from __future__ import annotations

from edge_app.errors import EdgeAppError


class PoseError(EdgeAppError):
    """Root of the pose estimator's and skeleton tracker's errors."""


class PoseModelError(PoseError, ValueError):
    """The pose model file is missing, corrupted, or not the layout the manifest says."""


class PoseInputError(PoseError, ValueError):
    """An image, frame or option given to the pose estimator or tracker is not usable."""
