"""Florence 3D Actions (Seidenari et al. 2013) to skeleton-dataset/1 (florence15).

``aAA_sS_idN.txt`` (one per video, split from the official file by a third party): 15 rows of
``x y z`` a frame, millimetres, y up, x mirrored, so the optical frame is (-x, -y, z) / 1000.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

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
from edge_app.progress import track

ACTIONS: tuple[str, ...] = ("wave", "drink", "answer_phone", "clap", "tight_lace", "sit_down",
                            "stand_up", "read_watch", "bow")
FPS = 30.0  # nominal: the source gives no frame rate
_NAME = re.compile(r"^a(\d\d)_s(\d+)_id(\d+)\.txt$")
_EXPECT = "the Florence3D folder (with florence/) or florence/ itself, holding aAA_sS_idN.txt"


def import_florence3d(src: Path, dest: Path, progress: bool = True) -> ImportReport:
    """Import the 215 videos into ``dest``; episode = repetition of (action, actor) by video id."""
    dest = Path(dest)
    folder = find_folder(Path(src), "a??_s*_id*.txt", ["florence"], _EXPECT)
    files = []
    report = ImportReport("florence3d", dest)
    for path in folder.glob("a??_s*_id*.txt"):
        m = _NAME.match(path.name)
        if m is None:
            continue
        action, actor, video = (int(g) for g in m.groups())
        if not 1 <= action <= len(ACTIONS):
            report.note(f"{path.name}: skipped: action {action} is not 1..{len(ACTIONS)}")
            continue
        files.append((video, action, actor, path))
    files.sort()
    repetition: dict[tuple[int, int], int] = defaultdict(int)
    with open_writer(dest, "Florence 3D Actions", "florence15", FPS,
                     source=f"Florence 3D Actions ({folder})") as writer:
        for _video, action, actor, path in track(files, len(files), "florence3d", "seq", progress):
            kept = drop_zero_frames(path.stem, load_frames(path, str(path), 15, 3), report)
            if kept is None:
                continue
            repetition[action, actor] += 1
            add_sequence(writer, report, SequenceInfo(
                path.stem, ACTIONS[action - 1], unpadded(str(actor)),
                str(repetition[action, actor])), to_optical(kept, flip_x=True, scale=1e-3))
        writer.add_objects(object_spans("Florence 3D Actions", writer.sequences, writer.segments))
        writer.meta["notes"] = [
            f"imported from {folder} by edge-app dataset import --format florence3d",
            "joints: metres, optical frame; source is millimetres, mirrored with y up: "
            "(x, y, z) -> (-x, -y, z) / 1000",
            f"fps {FPS:g} is nominal: the source gives no frame rate",
            "id = file stem aAA_sS_idN (N = official idvideo); episode = running repetition "
            "index of (action, actor) in video-id order",
            *report.lines]
    return report
