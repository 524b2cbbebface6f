"""Frame interface of edge-app: types, joint sets, the source protocol and backends."""

from drivers.errors import (
    BackendUnavailable,
    CaptureFormatError,
    DeviceDisconnected,
    DeviceNotFound,
    DriverError,
    InvalidOption,
    JointSetError,
    ReadTimeout,
    SourceNotFound,
    SourceStateError,
    TruncatedCaptureWarning,
    UnknownBackend,
    UnrecordableFrame,
)
from drivers.registry import Capabilities, capabilities, create_source, register, schemes
from drivers.source import BaseSource, FrameSource
from drivers.types import Frame, Intrinsics, Skeleton

__all__ = [
    "BackendUnavailable",
    "BaseSource",
    "Capabilities",
    "CaptureFormatError",
    "DeviceDisconnected",
    "DeviceNotFound",
    "DriverError",
    "Frame",
    "FrameSource",
    "Intrinsics",
    "InvalidOption",
    "JointSetError",
    "ReadTimeout",
    "Skeleton",
    "SourceNotFound",
    "SourceStateError",
    "TruncatedCaptureWarning",
    "UnknownBackend",
    "UnrecordableFrame",
    "capabilities",
    "create_source",
    "register",
    "schemes",
]
