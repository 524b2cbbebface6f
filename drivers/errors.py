"""Error hierarchy of the driver layer.

Every leaf also inherits the matching builtin so callers can catch either. Messages carry the value
that was wrong and the way out.
"""

from __future__ import annotations


class DriverError(Exception):
    """Root of every error raised by ``drivers``."""


class UnknownBackend(DriverError, ValueError):
    """A source URI names a scheme that no backend serves."""


class BackendUnavailable(DriverError, ImportError):
    """A backend exists but its SDK or system library is missing."""


class SourceNotFound(DriverError, FileNotFoundError):
    """The file or device a URI points at does not exist."""


class SourceStateError(DriverError, RuntimeError):
    """A source was used in the wrong lifecycle state (e.g. frames() before open())."""


class CaptureFormatError(DriverError, ValueError):
    """A file is not an edge-app capture, or its content is corrupt."""


class InvalidOption(DriverError, ValueError):
    """An option of a writer or source has a value that is not allowed."""


class UnrecordableFrame(CaptureFormatError):
    """A frame (or message) cannot be written as it is: negative time, wrong dtype or shape."""


class JointSetError(DriverError, ValueError):
    """Unknown joint set, or joints of the wrong shape for a joint set."""


class DeviceNotFound(DriverError, LookupError):
    """No connected device matches a URI (none at all, or not that serial)."""


class DeviceDisconnected(DriverError, ConnectionError):
    """A device vanished mid-stream, or did not come back after reconnect attempts."""


class ReadTimeout(DriverError, TimeoutError):
    """A device sent no frame within the read timeout (stalled stream)."""


class TruncatedCaptureWarning(UserWarning):
    """A capture ended mid-record (process killed, disk full); frames before the cut were kept."""
