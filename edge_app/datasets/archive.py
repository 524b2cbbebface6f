"""A dataset's files as (name, bytes) from its archive, or the unpacked folder, in archive order."""

from __future__ import annotations

import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from edge_app.errors import ImportFormatError


@dataclass(frozen=True)
class ArchiveLayout:
    """``archive`` in the given folder, or files matching ``pattern`` in it or its
    ``subfolder``; ``files``: the glob to read (default ``pattern``); ``expect``/``names``: what
    an error says was wanted."""

    archive: str
    subfolder: str
    pattern: str
    names: str
    expect: str
    files: str = ""


def tar_files(path: Path, expect: str) -> Iterator[tuple[str, bytes]]:
    """(file name, bytes) of every member of a tar archive (any compression)."""
    try:
        with tarfile.open(path, "r:*") as tar:
            for member in tar:
                if member.isfile():
                    f = tar.extractfile(member)
                    if f is not None:
                        yield Path(member.name).name, f.read()
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise ImportFormatError(f"{path}: not a readable tar archive ({exc}); expected "
                                f"{expect}") from None


def folder_files(folder: Path, pattern: str) -> Iterator[tuple[str, bytes]]:
    for path in sorted(folder.glob(pattern)):
        yield path.name, path.read_bytes()


def open_source(src: Path, layout: ArchiveLayout) -> tuple[str, Iterator[tuple[str, bytes]]]:
    """(where the files are read from, the files); an error naming what was looked for."""
    if not src.exists():
        raise ImportFormatError(f"{src}: no such file or folder; expected {layout.expect}")
    if src.is_file():
        return str(src), tar_files(src, layout.expect)
    for folder in (src, src / layout.subfolder):
        if folder.is_dir() and any(folder.glob(layout.pattern)):
            return str(folder), folder_files(folder, layout.files or layout.pattern)
    if (src / layout.archive).is_file():
        return str(src / layout.archive), tar_files(src / layout.archive, layout.expect)
    raise ImportFormatError(f"{src}: neither {layout.archive} nor {layout.names} files (looked "
                            f"in {src} and {src / layout.subfolder}); expected {layout.expect}")
