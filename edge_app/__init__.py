"""edge-app: the on-device perception service (recognition, objects, events)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("edge-app")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
