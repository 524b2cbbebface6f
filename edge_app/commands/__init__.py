"""Subcommands of the edge-app CLI, one module each, and the argument checks they share."""

from __future__ import annotations

import argparse
from pathlib import Path

from edge_app.errors import UsageError


def count(text: str) -> int:
    """An argparse type: a whole number ≥ 1."""
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a count >= 1")
    return int(text)


def new_output(path: str, force: bool) -> Path:
    """``path`` as the file to write; one that exists needs ``--force``."""
    out = Path(path)
    if out.exists() and not force:
        raise UsageError(f"{out} exists; pass --force to overwrite it or choose another --out")
    return out
