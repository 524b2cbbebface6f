"""MSR Action3D (Li et al. 2010), Real3D and screen skeletons, to skeleton-dataset/1 (msr20).

Real3D rows are ``x y z c``: metres, y up, x mirrored, so the optical frame is (-x, -y, z).
Screen rows are ``u v d c`` in the 320x240 depth image (d = mm / 4), unprojected with the Kinect
v1 depth intrinsics and mirrored the same way (which reproduces the Real3D values).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from drivers.skeleton_dataset import SequenceInfo
from edge_app.datasets.common import (
    add_sequence,
    drop_zero_frames,
    find_folder,
    load_frames,
    open_writer,
    to_optical,
    unpadded,
)
from edge_app.datasets.objects import object_spans
from edge_app.datasets.report import ImportReport
from edge_app.errors import ImportFormatError, UsageError
from edge_app.progress import track

Subset = Literal["all", "cvpr12"]
SUBSETS: tuple[str, ...] = ("all", "cvpr12")
FPS = 15.0
CVPR12_LIST = "files_used_in_cvpr12_paper.txt"

# Kinect v1 depth camera at 320x240, fitted on the data (u = fx * x / z + cx over all joints).
FX = FY = 285.63
CX, CY = 160.0, 120.0
DEPTH_UNITS_PER_M = 250.0  # d = millimetres / 4
# v = 2147480000 marks a joint whose row overflowed (int overflow in the original tool).
SENTINEL_V = 1e9

_NAME = re.compile(r"^(a(\d\d)_s(\d\d)_e(\d\d))_skeleton(3D)?\.txt$")
_EXPECT_REAL = ("the MSR Action3D folder (with MSRAction3DSkeletonReal3D/) or that folder itself, "
                "holding aAA_sSS_eEE_skeleton3D.txt")
_EXPECT_SCREEN = ("the MSR Action3D folder (with MSRAction3DSkeleton(20joints)/) or that folder "
                  "itself, holding aAA_sSS_eEE_skeleton.txt")


# The dataset's own names of its 20 action codes (its README).
ACTION_NAMES = {
    "a01": "high arm wave", "a02": "horizontal arm wave", "a03": "hammer", "a04": "hand catch",
    "a05": "forward punch", "a06": "high throw", "a07": "draw x", "a08": "draw tick",
    "a09": "draw circle", "a10": "hand clap", "a11": "two hand wave", "a12": "side-boxing",
    "a13": "bend", "a14": "forward kick", "a15": "side kick", "a16": "jogging",
    "a17": "tennis swing", "a18": "tennis serve", "a19": "golf swing", "a20": "pick up & throw",
}


def import_msr_action3d(src: Path, dest: Path, progress: bool = True,
                        subset: Subset = "all") -> ImportReport:
    """Import the Real3D version (metres) into ``dest``."""
    folder = find_folder(Path(src), "a??_s??_e??_skeleton3D.txt",
                         ["MSRAction3DSkeletonReal3D"], _EXPECT_REAL)
    return _import(folder, Path(dest), "msr-action3d", "*_skeleton3D.txt", _real3d, progress,
                   subset)


def import_msr_action3d_screen(src: Path, dest: Path, progress: bool = True,
                               subset: Subset = "all") -> ImportReport:
    """Import the screen version (u, v, depth), unprojected to metres, into ``dest``."""
    folder = find_folder(Path(src), "a??_s??_e??_skeleton.txt",
                         ["MSRAction3DSkeleton(20joints)"], _EXPECT_SCREEN)
    return _import(folder, Path(dest), "msr-action3d-screen", "*_skeleton.txt", _screen, progress,
                   subset)


def _real3d(raw: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float32], int]:
    """(T, 20, 4) x y z c rows -> optical metres; no joint is ever missing in this version."""
    return to_optical(raw[..., :3], flip_x=True), 0


def _screen(raw: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float32], int]:
    """(T, 20, 4) u v d c rows -> optical metres; sentinel rows become NaN joints."""
    u, v, d = raw[..., 0], raw[..., 1], raw[..., 2]
    z = d / DEPTH_UNITS_PER_M
    # The depth image is mirrored like the Real3D x: (cx - u), not (u - cx).
    xyz = np.stack([(CX - u) * z / FX, (v - CY) * z / FY, z], axis=-1).astype(np.float32)
    bad = (v > SENTINEL_V) | (d <= 0)
    xyz[bad] = np.nan
    return xyz, int(bad.sum())


def read_cvpr12_list(path: Path) -> set[str]:
    """Sequence ids of files_used_in_cvpr12_paper.txt (CRLF, no trailing newline)."""
    text = path.read_text(encoding="ascii", errors="replace")
    ids = {line.strip() for line in text.splitlines() if line.strip()}
    bad = sorted(i for i in ids if not re.fullmatch(r"a\d\d_s\d\d_e\d\d", i))
    if bad:
        raise ImportFormatError(f"{path}: entries {bad[:3]} are not sequence ids like a01_s01_e01")
    return ids


def _find_cvpr12(folder: Path) -> Path:
    for candidate in (folder / CVPR12_LIST, folder.parent / CVPR12_LIST):
        if candidate.is_file():
            return candidate
    raise ImportFormatError(f"{folder}: subset 'cvpr12' needs {CVPR12_LIST} in {folder} or "
                            f"{folder.parent}; use subset 'all' or copy the list there")


def _import(folder: Path, dest: Path, fmt: str, pattern: str,
            convert: Callable[[npt.NDArray[np.float64]], tuple[npt.NDArray[np.float32], int]],
            show: bool, subset: str) -> ImportReport:
    if subset not in SUBSETS:
        raise UsageError(f"subset {subset!r} is not known; use one of {', '.join(SUBSETS)}")
    files = {}
    for path in sorted(folder.glob(pattern)):
        m = _NAME.match(path.name)
        if m:
            files[m.group(1)] = (path, m)
    report = ImportReport(fmt, dest)
    notes = [f"imported from {folder} ({len(files)} files) by edge-app dataset import "
             f"--format {fmt}",
             ("joints: metres, optical frame; Real3D is mirrored with y up: (x, y, z) -> "
              "(-x, -y, z)" if fmt == "msr-action3d" else
              "joints: metres, optical frame; the 320x240 depth image is mirrored: "
              f"x = ({CX:g} - u) z / {FX}, y = (v - {CY:g}) z / {FY}, "
              f"z = d / {DEPTH_UNITS_PER_M:g} (d = mm / 4), Kinect v1 depth intrinsics"),
             "the per-joint confidence column was dropped",
             "labels a01..a20 are the MSR Action3D action numbers; subject 1..10, episode 1..3"]
    if subset == "cvpr12":
        files = _cvpr12_subset(folder, files, report, notes)
    sentinels: dict[str, int] = {}
    name = "MSR Action3D" + (" (screen)" if fmt.endswith("screen") else "")
    with open_writer(dest, name, "msr20", FPS, source=f"MSR Action3D ({folder.name})",
                     subset=subset) as writer:
        for seq_id, (path, m) in track(files.items(), len(files), fmt, "seq", show):
            raw = drop_zero_frames(seq_id, load_frames(path, str(path), 20, 4), report)
            if raw is None:
                continue
            joints, n_bad = convert(raw)
            if n_bad:
                sentinels[seq_id] = n_bad
            add_sequence(writer, report, SequenceInfo(
                seq_id, f"a{m.group(2)}", unpadded(m.group(3)), unpadded(m.group(4))), joints)
        if sentinels:
            listing = ", ".join(f"{k} ({n})" for k, n in sentinels.items())
            report.note(f"set {sum(sentinels.values())} joints to NaN where v = 2147480000 "
                        f"(overflow sentinel; u, d valid) in {len(sentinels)} sequences: "
                        f"{listing}")
        if fmt.endswith("screen"):
            _compare_frame_counts(folder, files, report)
        report.note(f"{report.sequences} of {len(files)} sequences written (subset {subset})")
        writer.add_objects(object_spans(name, writer.sequences, writer.segments))
        writer.meta["label_names"] = dict(ACTION_NAMES)
        writer.meta["notes"] = [*notes, "all-zero frames (nobody tracked) are dropped, and "
                                "sequences left with < 2 frames; what was dropped/fixed:",
                                *report.lines]
    return report


def _cvpr12_subset(folder: Path, files: dict[str, tuple[Path, re.Match[str]]],
                   report: ImportReport, notes: list[str]
                   ) -> dict[str, tuple[Path, re.Match[str]]]:
    """The files of the standard 557-sequence list (what is missing or left out is noted)."""
    list_path = _find_cvpr12(folder)
    wanted = read_cvpr12_list(list_path)
    missing = sorted(wanted - files.keys())
    if missing:
        report.note(f"{len(missing)} ids of {list_path.name} have no file: "
                    f"{', '.join(missing)}")
    left_out = sorted(files.keys() - wanted)
    report.note(f"subset cvpr12: kept the {len(wanted) - len(missing)} sequences of "
                f"{list_path.name}, left out {len(left_out)}: {', '.join(left_out)}")
    notes.append(f"subset cvpr12 ({list_path.name}): left out {', '.join(left_out)}")
    return {k: v for k, v in files.items() if k in wanted}


def _compare_frame_counts(folder: Path, files: dict[str, tuple[Path, re.Match[str]]],
                          report: ImportReport) -> None:
    """Report screen files whose frame count differs from the Real3D file next to them."""
    real = folder.parent / "MSRAction3DSkeletonReal3D"
    if not real.is_dir():
        return
    for seq_id, (path, _) in files.items():
        other = real / f"{seq_id}_skeleton3D.txt"
        if other.is_file():
            n_screen = len(path.read_bytes().split()) // 80
            n_real = len(other.read_bytes().split()) // 80
            if n_screen != n_real:
                report.note(f"{seq_id}: the screen file has {n_screen} frames, the Real3D file "
                            f"{n_real}; kept the screen file's frames as they are")
