"""Folders the app creates for the files its config names: never silently (a log line names
each folder made), so nothing appears on the robot's disk unannounced."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)


def make_folder(folder: Path, what: str) -> None:
    """Create ``folder`` (and its parents) unless it exists, logging its absolute path and
    ``what`` it is for (``events file events.jsonl``); OSError as mkdir raises it."""
    if folder.is_dir():
        return
    folder.mkdir(parents=True, exist_ok=True)
    log.info("created folder %s for the %s", folder.absolute(), what)
