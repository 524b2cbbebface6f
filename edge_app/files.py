"""Folders the app creates for the files its config names: never silently (a log line names
each folder made), so nothing appears on the robot's disk unannounced."""

from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def make_folder(folder: Path, what: str) -> None:
    """Create ``folder`` (and its parents) unless it exists, logging its absolute path and
    ``what`` it is for (``events file events.jsonl``); OSError as mkdir raises it."""
    if folder.is_dir():
        return
    folder.mkdir(parents=True, exist_ok=True)
    log.info("created folder %s for the %s", folder.absolute(), what)


def check_out_folder(out: str, option: str = "--out") -> None:
    """Refuse, before any work, an output file whose folder does not exist or is not writable
    (``--out /missing/m.npz`` names /missing), so a long run does not end on it."""
    from edge_app.errors import UsageError

    folder = Path(out).absolute().parent
    if not folder.is_dir():
        raise UsageError(f"{option} {out}: folder {folder} does not exist; create it or choose "
                         f"another {option}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {out}: folder {folder} is not writable by this user; choose "
                         f"another {option}")
