"""Helpers shared by the importers."""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from drivers.skeleton_dataset import FORMAT, DatasetWriter, SequenceInfo
from edge_app.datasets.report import ImportReport
from edge_app.errors import ImportFormatError

# What a skeleton-dataset/1 folder holds, removed before a re-import (no stale segments.csv)
_DATASET_FILES = ("dataset.json", "sequences.csv", "segments.csv", "objects.csv",
                  "sequences.csv.tmp", "segments.csv.tmp", "objects.csv.tmp")
_DATASET_DIRS = ("joints", "frame_numbers", "splits")


def find_folder(src: Path, pattern: str, subdirs: Sequence[str], what: str) -> Path:
    """The first of ``src`` and ``src/<subdir>`` holding files matching ``pattern``."""
    if not src.exists():
        raise ImportFormatError(f"{src}: no such file or folder; expected {what}")
    if not src.is_dir():
        raise ImportFormatError(f"{src}: is a file; expected {what}")
    candidates = [src, *(src / d for d in subdirs)]
    for folder in candidates:
        if folder.is_dir() and any(folder.glob(pattern)):
            return folder
    looked = ", ".join(str(c) for c in candidates)
    raise ImportFormatError(f"{src}: no {pattern} files (looked in {looked}); expected {what}")


def load_table(data: Path | bytes, name: str) -> npt.NDArray[np.float64]:
    """(N, C) numbers of a whitespace-separated text file (a path, or its bytes from a tar)."""
    try:
        return np.loadtxt(io.BytesIO(data) if isinstance(data, bytes) else data, ndmin=2,
                          dtype=np.float64)
    except ValueError as exc:
        raise ImportFormatError(f"{name}: not a table of numbers ({exc})") from None


def load_frames(data: Path | bytes, name: str, n_joints: int, n_cols: int
                ) -> npt.NDArray[np.float64]:
    """(T, J, n_cols) of a text file with ``n_cols`` numbers per row, ``n_joints`` rows a frame."""
    rows = load_table(data, name)
    if rows.size == 0:
        return np.zeros((0, n_joints, n_cols), dtype=np.float64)
    if rows.shape[1] != n_cols or rows.shape[0] % n_joints:
        raise ImportFormatError(f"{name}: {rows.shape[0]} rows of {rows.shape[1]} numbers; "
                                f"expected {n_cols} numbers per row and {n_joints} rows per frame")
    return rows.reshape(-1, n_joints, n_cols)


def to_optical(xyz: npt.NDArray[np.float64], flip_x: bool, scale: float = 1.0
               ) -> npt.NDArray[np.float32]:
    """(..., 3) camera coordinates with y up to the optical frame (x right, y down, z forward);
    ``flip_x`` undoes a mirrored x; ``scale`` converts to metres (1e-3 for millimetres)."""
    sign = np.array([-1.0 if flip_x else 1.0, -1.0, 1.0]) * scale
    return (xyz * sign).astype(np.float32)


def zero_frames(xyz: npt.NDArray[np.floating]) -> npt.NDArray[np.bool_]:
    """(T,) True where every joint of the frame is exactly (0, 0, 0): the tracker had nobody."""
    return np.asarray((xyz == 0).all(axis=(1, 2)))


def drop_zero_frames(seq_id: str, xyz: npt.NDArray[np.float64], report: ImportReport
                     ) -> npt.NDArray[np.float64] | None:
    """(T', J, C) ``xyz`` without all-zero frames (noted); None with fewer than 2 left."""
    zero = zero_frames(xyz[..., :3])
    n_zero = int(zero.sum())
    if len(xyz) - n_zero < 2:
        report.note(f"{seq_id}: dropped the sequence: {n_zero} of its {len(xyz)} frames are all "
                    "zeros (fewer than 2 frames left)")
        return None
    if n_zero:
        report.note(f"{seq_id}: dropped {n_zero} all-zero frames of {len(xyz)} "
                    f"({len(xyz) - n_zero} left)")
    return xyz[~zero]


def add_sequence(writer: DatasetWriter, report: ImportReport, info: SequenceInfo,
                 joints: npt.NDArray[np.float32]) -> None:
    """Write one sequence and count it in ``report``."""
    writer.add(info, joints)
    report.sequences += 1
    report.frames += len(joints)


def clear_dataset(dest: Path) -> None:
    """Remove a previous import's files from ``dest`` (a skeleton-dataset/1 folder, or one holding
    only dataset files); a folder mixing them with other files is refused."""
    if not dest.is_dir():
        return
    ours = set(_DATASET_FILES) | set(_DATASET_DIRS)
    entries = {p.name for p in dest.iterdir()}
    try:
        meta = json.loads((dest / "dataset.json").read_text())
        is_dataset = isinstance(meta, dict) and meta.get("format") == FORMAT
    except (OSError, ValueError):
        is_dataset = False
    if not is_dataset and not entries <= ours and entries & ours:
        raise ImportFormatError(f"{dest}: holds {', '.join(sorted(entries & ours))} next to "
                                "other files but no skeleton-dataset/1 dataset.json; choose an "
                                "empty folder or remove those")
    for name in entries & set(_DATASET_FILES):
        (dest / name).unlink()
    for name in entries & set(_DATASET_DIRS):
        shutil.rmtree(dest / name)


def open_writer(dest: Path, name: str, joint_set: str, fps: float, **meta: object
                ) -> DatasetWriter:
    """A DatasetWriter on a clean ``dest`` (files of an earlier import removed)."""
    if dest.exists() and not dest.is_dir():
        raise ImportFormatError(f"{dest}: destination is a file; give a folder")
    clear_dataset(dest)
    return DatasetWriter(dest, name, joint_set, fps, **meta)


def unpadded(digits: str) -> str:
    """'07' -> '7': subjects and episodes are written without zero padding."""
    return str(int(digits))
