"""UTKinect-Action3D (Xia et al. 2012) to skeleton-dataset/1 (kinect_v1).

Each ``joints_sSS_eEE.txt`` is one continuous recording (empty label); its actions are segments
of ``actionLabel_modified.txt`` (corrected) or ``actionLabel.txt``, source frame numbers mapped to
stored indices. Metres, y up, x mirrored, so the optical frame is (-x, -y, z).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from drivers.skeleton_dataset import Segment, SequenceInfo
from edge_app.datasets.common import (
    add_sequence,
    find_folder,
    load_table,
    open_writer,
    to_optical,
    unpadded,
    zero_frames,
)
from edge_app.datasets.objects import object_spans
from edge_app.datasets.report import ImportReport
from edge_app.errors import ImportFormatError
from edge_app.progress import track

LABEL_FILES = ("actionLabel_modified.txt", "actionLabel.txt")
SOURCE_FPS = 30.0  # Kinect v1 frame rate; frame_no counts these frames
_NAME = re.compile(r"^joints_(s(\d\d)_e(\d\d))\.txt$")
_RECORDING = re.compile(r"^s\d\d_e\d\d$")
_EXPECT = ("the UTKinect-Action3D folder (with joints/) or its joints/ folder, holding "
           "joints_sSS_eEE.txt and actionLabel.txt")


@dataclass(frozen=True)
class LabelEntry:
    """One ``action: start end`` line; start/end are source frame numbers, None for NaN."""

    recording: str
    label: str
    start: int | None
    end: int | None


def parse_labels(path: Path) -> list[LabelEntry]:
    """Parse actionLabel*.txt: ``sSS_eEE`` header lines, then ``action: start end`` lines."""
    out: list[LabelEntry] = []
    recording = ""
    for n, raw in enumerate(path.read_text(encoding="ascii", errors="replace").splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if _RECORDING.match(line):
            recording = line
            continue
        label, sep, rest = line.partition(":")
        fields = rest.split()  # one line has two spaces after the colon
        if not sep or len(fields) != 2 or not recording:
            raise ImportFormatError(f"{path}:{n}: {raw!r} is not 'action: start end' under a "
                                    "sSS_eEE line")
        try:
            start, end = (float(f) for f in fields)
        except ValueError:
            raise ImportFormatError(f"{path}:{n}: {raw!r}: start/end are not numbers") from None
        out.append(LabelEntry(recording, label.strip(),
                              None if math.isnan(start) else int(start),
                              None if math.isnan(end) else int(end)))
    return out


def dedup_frames(frame_no: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
    """(N,) mask keeping the first line of every run of equal frame numbers."""
    keep = np.ones(len(frame_no), dtype=bool)
    keep[1:] = frame_no[1:] != frame_no[:-1]
    return keep


def map_segment(frame_no: npt.NDArray[np.int64], start: int, end: int) -> tuple[int, int] | None:
    """Source frame range [start, end] to stored indices [first >= start, last <= end] of the
    sorted ``frame_no``; None when no stored frame falls inside."""
    first = int(np.searchsorted(frame_no, start, side="left"))
    last = int(np.searchsorted(frame_no, end, side="right")) - 1
    return (first, last) if first <= last else None


def import_utkinect(src: Path, dest: Path, progress: bool = True) -> ImportReport:
    """Import the 20 recordings and their labelled action segments into ``dest``."""
    src, dest = Path(src), Path(dest)
    folder = find_folder(src, "joints_s??_e??.txt", ["joints"], _EXPECT)
    label_path = next((folder / n for n in LABEL_FILES if (folder / n).is_file()), None)
    if label_path is None:
        raise ImportFormatError(f"{folder}: neither {' nor '.join(LABEL_FILES)} is there; "
                                f"expected {_EXPECT}")
    report = ImportReport("utkinect", dest)
    report.note(f"segments from {label_path.name}"
                + ("" if label_path.name == LABEL_FILES[0] else
                   f" ({LABEL_FILES[0]} not found; the official file has known errors)"))
    if label_path.name == LABEL_FILES[0] and (folder / LABEL_FILES[1]).is_file():
        _note_label_fixes(parse_labels(folder / LABEL_FILES[1]), parse_labels(label_path),
                          report)
    labels = parse_labels(label_path)
    files = sorted((m.group(1), p, m) for p in folder.glob("joints_s??_e??.txt")
                   if (m := _NAME.match(p.name)))
    frames, arrays = _read_recordings(files, report, progress)
    steps = np.concatenate([np.diff(f) for f in frames.values()]) if frames else np.ones(1)
    fps = SOURCE_FPS / float(np.median(steps))
    segments = _segments(labels, frames, report)
    with open_writer(dest, "UTKinect-Action3D", "kinect_v1", fps,
                     source=f"UTKinect-Action3D ({folder})", label_file=label_path.name) as w:
        (dest / "frame_numbers").mkdir(parents=True, exist_ok=True)
        for rec, _path, m in files:
            add_sequence(w, report, SequenceInfo(rec, "", unpadded(m.group(2)),
                                                 unpadded(m.group(3))), arrays[rec])
            np.save(dest / "frame_numbers" / f"{rec}.npy", frames[rec].astype(np.int32))
        w.add_segments(segments)
        report.segments = len(segments)
        w.add_objects(object_spans("UTKinect-Action3D", w.sequences, w.segments))
        w.meta["notes"] = [
            f"imported from {folder} by edge-app dataset import --format utkinect",
            "joints: metres, optical frame; source is mirrored with y up: (x, y, z) -> "
            "(-x, -y, z)",
            f"segments from {label_path.name}; start = first stored line with frame_no >= "
            "start_frame, end = last stored line with frame_no <= end_frame",
            f"fps = {SOURCE_FPS:g} / median frame_no step ({float(np.median(steps)):g}); "
            "lines are irregularly spaced, the source frame number of every stored line is in "
            "frame_numbers/ID.npy (int32, (T,))",
            *report.lines]
    return report


def _read_recordings(files: list[tuple[str, Path, re.Match[str]]], report: ImportReport,
                     progress: bool) -> tuple[dict[str, npt.NDArray[np.int64]],
                                              dict[str, npt.NDArray[np.float32]]]:
    """Each recording's frame numbers and joints, all-zero and repeated lines dropped."""
    frames: dict[str, npt.NDArray[np.int64]] = {}
    arrays: dict[str, npt.NDArray[np.float32]] = {}
    n_dup = n_dup_frames = 0
    for rec, path, _ in track(files, len(files), "utkinect", "seq", progress):
        rows = load_table(path, str(path))
        if rows.shape[1] != 61:
            raise ImportFormatError(f"{path}: {rows.shape[1]} numbers per line, expected 61 "
                                    "(frame_no, then x y z of 20 joints)")
        frame_no = rows[:, 0].astype(np.int64)
        xyz = rows[:, 1:].reshape(-1, 20, 3)
        if np.any(np.diff(frame_no) < 0):
            raise ImportFormatError(f"{path}: frame numbers decrease; expected a sorted "
                                    "recording")
        keep = dedup_frames(frame_no)
        zero = zero_frames(xyz)
        if zero.any():
            report.note(f"{rec}: dropped {int(zero.sum())} all-zero lines")
        n_dup += int((~keep).sum())
        n_dup_frames += len(np.unique(frame_no[~keep]))
        keep &= ~zero
        frames[rec] = frame_no[keep]
        arrays[rec] = to_optical(xyz[keep], flip_x=True)
    report.note(f"dropped {n_dup} lines repeating the previous line's frame number "
                f"({n_dup_frames} frame numbers on two or more lines; kept the first line)")
    return frames, arrays


def _segments(labels: list[LabelEntry], frames: dict[str, npt.NDArray[np.int64]],
              report: ImportReport) -> list[Segment]:
    out = []
    for e in labels:
        where = f"{e.recording} {e.label}"
        if e.start is None or e.end is None:
            report.note(f"{where}: dropped the segment: start/end are NaN (unlabelled)")
            continue
        if e.recording not in frames:
            report.note(f"{where}: dropped the segment: no joints_{e.recording}.txt")
            continue
        span = map_segment(frames[e.recording], e.start, e.end)
        if span is None:
            report.note(f"{where}: dropped the segment: no stored frame in {e.start}..{e.end}")
            continue
        out.append(Segment(e.recording, e.label, *span))
    return out


def _note_label_fixes(official: list[LabelEntry], used: list[LabelEntry],
                      report: ImportReport) -> None:
    before = {(e.recording, e.label): e for e in official}
    fixes = [f"{e.recording} {e.label} {b.start}-{b.end} -> {e.start}-{e.end}"
             for e in used if (b := before.get((e.recording, e.label))) is not None
             and (b.start, b.end) != (e.start, e.end)]
    if fixes:
        report.note(f"{LABEL_FILES[0]} corrects {len(fixes)} segments of {LABEL_FILES[1]}: "
                    + "; ".join(fixes))
