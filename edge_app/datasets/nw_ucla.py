"""Northwestern-UCLA Multiview Action3D (Wang et al. 2014) to skeleton-dataset/1 (kinect_v1).

``aAA_sSS_eEE_vVV.json`` (the "all_sqe" release, from ``nw_ucla_skeletons.tar.xz`` or unpacked):
``{"file_name", "label": 1..10, "skeletons": [T][20][3]}``, metres, Kinect camera space, so the
optical frame is (-x, -y, z); the camera (1-3) of each take is the ``view`` column.

Defects, each reported: exact copies of another clip (view 3 of a02/a03 repeats view 2: kept once,
under the lower view, so no training clip leaks into a cross-view test), repeated frames,
(0, 0, 0) joints (made NaN), all-zero frames, clips under 2 frames, disagreeing label fields.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from drivers.skeleton_dataset import SequenceInfo
from edge_app.datasets.archive import ArchiveLayout, open_source
from edge_app.datasets.common import (
    add_sequence,
    open_writer,
    to_optical,
    unpadded,
    zero_frames,
)
from edge_app.datasets.objects import object_spans
from edge_app.datasets.report import ImportReport
from edge_app.errors import ImportFormatError
from edge_app.progress import track

NAME = "NW-UCLA"
# Action code in the file name -> label; the JSON "label" field numbers them 1..10 in this order.
ACTIONS: dict[int, str] = {
    1: "pick_up_one_hand", 2: "pick_up_two_hands", 3: "drop_trash", 4: "walk_around",
    5: "sit_down", 6: "stand_up", 8: "donning", 9: "doffing", 11: "throw", 12: "carry",
}
FPS = 30.0  # nominal: the files give no rate (README: ~30 fps capture with frames dropped)
ARCHIVE = "nw_ucla_skeletons.tar.xz"
FOLDER = "nw_ucla_skeletons"
N_OFFICIAL = 1494
_NAME = re.compile(r"^a(\d\d)_s(\d\d)_e(\d\d)_v(\d\d)$")
_EXPECT = (f"the NW-UCLA folder (with {ARCHIVE}), the archive itself, or an unpacked folder of "
           "aAA_sSS_eEE_vVV.json")


@dataclass(frozen=True)
class Clip:
    """One source file: ids from its name and the raw (T, 20, 3) skeletons."""

    id: str
    action: int
    subject: str
    episode: str
    view: str
    raw: npt.NDArray[np.float64]


_LAYOUT = ArchiveLayout(ARCHIVE, FOLDER, "a??_s??_e??_v??.json", "aAA_sSS_eEE_vVV.json",
                        _EXPECT, files="*.json")


def _parse(where: str, name: str, data: bytes, report: ImportReport) -> Clip | None:
    """One clip, or None (with a report line) when its name or label rules it out."""
    stem = name[:-len(".json")]
    m = _NAME.match(stem)
    if m is None:
        report.note(f"{name}: skipped: not an aAA_sSS_eEE_vVV.json name")
        return None
    action = int(m.group(1))
    if action not in ACTIONS:
        report.note(f"{name}: skipped: action {action:02d} is not one of "
                    f"{', '.join(f'{a:02d}' for a in ACTIONS)}")
        return None
    try:
        doc = json.loads(data)
        raw = np.asarray(doc["skeletons"], dtype=np.float64)
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ImportFormatError(f"{where}: {name}: not an NW-UCLA clip ({type(exc).__name__}: "
                                f"{exc}); expected {{\"file_name\", \"label\", \"skeletons\": "
                                "[T][20][3]}}") from None
    if raw.ndim != 3 or raw.shape[1:] != (20, 3):
        if raw.size == 0:
            raw = np.zeros((0, 20, 3))
        else:
            raise ImportFormatError(f"{where}: {name}: skeletons of shape {raw.shape}; expected "
                                    "(T, 20, 3): 20 Kinect v1 joints of x y z")
    if doc.get("file_name", stem) != stem:
        report.note(f"{name}: its file_name field says {doc.get('file_name')!r}; used the file "
                    "name")
    expected = list(ACTIONS).index(action) + 1
    if doc.get("label", expected) != expected:
        report.note(f"{stem}: dropped the clip: label field {doc.get('label')!r} disagrees with "
                    f"action {action:02d} of the file name (label {expected})")
        return None
    return Clip(stem, action, unpadded(m.group(2)), unpadded(m.group(3)), unpadded(m.group(4)),
                raw)


def drop_copies(clips: list[Clip], report: ImportReport) -> tuple[list[Clip], dict[str, str]]:
    """Clips without exact copies (the lower view kept) and {dropped id: kept id}."""
    first: dict[bytes, str] = {}
    kept: list[Clip] = []
    copies: dict[str, str] = {}
    for clip in sorted(clips, key=lambda c: c.id):
        key = hashlib.sha256(clip.raw.tobytes() + str(clip.raw.shape).encode()).digest()
        if key in first:
            copies[clip.id] = first[key]
        else:
            first[key] = clip.id
            kept.append(clip)
    if copies:
        kinds = Counter(f"{d[:3]} v{d[-2:]} = v{k[-2:]}" if d[:-3] == k[:-3] else
                        f"{d} = {k}" for d, k in copies.items())
        report.note(f"dropped {len(copies)} clips whose skeletons are an exact copy of another "
                    f"clip ({', '.join(f'{k}: {n}' for k, n in sorted(kinds.items()))}); a copy "
                    "is no recording from its camera (the pairs are in dataset.json "
                    "'copies')")
    return kept, copies


def clean(clip: Clip, report: ImportReport) -> npt.NDArray[np.float64] | None:
    """(T', 20, 3) skeletons with all-zero frames and exact repeats of the previous frame
    dropped and (0, 0, 0) joints made NaN; None when fewer than 2 frames are left."""
    xyz = clip.raw
    zero = zero_frames(xyz) if len(xyz) else np.zeros(0, dtype=bool)
    if zero.any():
        report.note(f"{clip.id}: dropped {int(zero.sum())} all-zero frames of {len(xyz)}")
    xyz = xyz[~zero]
    if len(xyz) > 1:
        repeat = np.concatenate([[False], (np.diff(xyz, axis=0) == 0).all(axis=(1, 2))])
        if repeat.any():
            report.note(f"{clip.id}: dropped {int(repeat.sum())} frame(s) repeating the previous "
                        f"frame exactly (index {', '.join(map(str, np.flatnonzero(repeat)))})")
            xyz = xyz[~repeat]
    lost = (xyz == 0).all(axis=2)
    if lost.any():
        frames = np.flatnonzero(lost.any(axis=1))
        report.note(f"{clip.id}: {int(lost.sum())} joint(s) at exactly (0, 0, 0) in frame(s) "
                    f"{', '.join(map(str, frames))} set missing (NaN)")
        xyz = xyz.copy()
        xyz[lost] = np.nan
    if len(xyz) < 2:
        report.note(f"{clip.id}: dropped the clip: {len(xyz)} frame(s), at least 2 are needed")
        return None
    return xyz


def import_nw_ucla(src: Path, dest: Path, progress: bool = True) -> ImportReport:
    """Import the clips of every view into ``dest`` (labels: action names; view column 1-3)."""
    dest = Path(dest)
    where, members = open_source(Path(src), _LAYOUT)
    report = ImportReport("nw-ucla", dest)
    clips = []
    n_json = 0
    for name, data in track(members, N_OFFICIAL, "nw-ucla", "seq", progress):
        if not name.endswith(".json"):
            continue
        n_json += 1
        clip = _parse(where, name, data, report)
        if clip is not None:
            clips.append(clip)
    if not clips:
        raise ImportFormatError(f"{where}: no aAA_sSS_eEE_vVV.json clip inside; expected "
                                f"{_EXPECT}")
    if n_json != N_OFFICIAL:
        report.note(f"read {n_json} clips; the official release has {N_OFFICIAL}")
    clips, copies = drop_copies(clips, report)
    with open_writer(dest, NAME, "kinect_v1", FPS, source=f"NW-UCLA ({where})",
                     copies=copies) as writer:
        for clip in clips:
            xyz = clean(clip, report)
            if xyz is None:
                continue
            add_sequence(writer, report, SequenceInfo(
                clip.id, ACTIONS[clip.action], clip.subject, clip.episode, clip.view),
                to_optical(xyz, flip_x=True))
        writer.add_objects(object_spans(NAME, writer.sequences, writer.segments))
        writer.meta["notes"] = [
            f"imported from {where} by edge-app dataset import --format nw-ucla",
            "joints: metres, optical frame; source is Kinect camera space (y up, x to the "
            "sensor's left): (x, y, z) -> (-x, -y, z)",
            f"fps {FPS:g} is nominal: the files give no frame rate",
            "id = file stem aAA_sSS_eEE_vVV; subject, episode (repetition, from 0) and view "
            "(camera 1-3) from it, unpadded",
            *report.lines]
    return report
