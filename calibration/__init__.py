"""Field calibration of a robot's depth camera (``edge-calibrate``) and the calibration file.

Importing the package loads only the schema (numpy); the tool's OpenCV parts load on use.
"""

from calibration.errors import (
    BoardNotFound,
    CalibrationError,
    CalibrationFailed,
    CalibrationFileError,
    CalibrationNotFound,
    DeviceMismatch,
    FloorNotFound,
    InvalidOption,
    MarkerNotFound,
    NotEnoughDepth,
    SchemaVersionError,
)
from calibration.schema import SCHEMA, Calibration, TaggedObject, Zone, load, save

__all__ = [
    "SCHEMA",
    "BoardNotFound",
    "Calibration",
    "CalibrationError",
    "CalibrationFailed",
    "CalibrationFileError",
    "CalibrationNotFound",
    "DeviceMismatch",
    "FloorNotFound",
    "InvalidOption",
    "MarkerNotFound",
    "NotEnoughDepth",
    "SchemaVersionError",
    "TaggedObject",
    "Zone",
    "load",
    "save",
]
