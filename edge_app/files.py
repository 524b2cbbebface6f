"""Folders the app creates for its files, each logged: nothing appears on the disk unannounced."""

from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def make_folder(folder: Path, what: str) -> None:
    """Create ``folder`` and its parents unless it exists, logging it and ``what`` it is for."""
    if folder.is_dir():
        return
    folder.mkdir(parents=True, exist_ok=True)
    log.info("created folder %s for the %s", folder.absolute(), what)


def check_out_folder(out: str, option: str = "--out") -> None:
    """Refuse, before any work, an output file whose folder is missing or not writable."""
    from edge_app.errors import UsageError

    folder = Path(out).absolute().parent
    if not folder.is_dir():
        raise UsageError(f"{option} {out}: folder {folder} does not exist; create it or choose "
                         f"another {option}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {out}: folder {folder} is not writable by this user; choose "
                         f"another {option}")
