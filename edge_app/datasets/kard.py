"""KARD (Gaglio et al. 2014) to skeleton-dataset/1 (kard15).

``aAA_sSS_eEE_realworld.txt`` (from ``kard_realworld.tar.xz`` or unpacked): 15 rows of ``x y z``
a frame, millimetres, y up, not mirrored, so the optical frame is (x, -y, z) / 1000.
"""

from __future__ import annotations

import re
from pathlib import Path

from drivers.skeleton_dataset import SequenceInfo
from edge_app.datasets.archive import ArchiveLayout, open_source
from edge_app.datasets.common import (
    add_sequence,
    drop_zero_frames,
    load_frames,
    open_writer,
    to_optical,
    unpadded,
)
from edge_app.datasets.objects import object_spans
from edge_app.datasets.report import ImportReport
from edge_app.errors import ImportFormatError
from edge_app.progress import track

ACTIONS: tuple[str, ...] = (
    "horizontal_arm_wave", "high_arm_wave", "two_hand_wave", "catch_cap", "high_throw", "draw_x",
    "draw_tick", "toss_paper", "forward_kick", "side_kick", "take_umbrella", "bend", "hand_clap",
    "walk", "phone_call", "drink", "sit_down", "stand_up",
)
FPS = 30.0  # nominal: the source gives no frame rate
ARCHIVE = "kard_realworld.tar.xz"
N_FILES = 540
_NAME = re.compile(r"^(a(\d\d)_s(\d\d)_e(\d\d))_realworld\.txt$")
_EXPECT = (f"the KARD folder (with {ARCHIVE}), the archive itself, or an unpacked folder of "
           "aAA_sSS_eEE_realworld.txt")


_LAYOUT = ArchiveLayout(ARCHIVE, "kard_realworld", "a??_s??_e??_realworld.txt",
                        "aAA_sSS_eEE_realworld.txt", _EXPECT)


def import_kard(src: Path, dest: Path, progress: bool = True) -> ImportReport:
    """Import the 540 sequences into ``dest``."""
    dest = Path(dest)
    where, members = open_source(Path(src), _LAYOUT)
    report = ImportReport("kard", dest)
    parsed = {}
    for name, data in track(members, N_FILES, "kard", "seq", progress):
        m = _NAME.match(name)
        if m is None:
            continue
        action = int(m.group(2))
        if not 1 <= action <= len(ACTIONS):
            report.note(f"{name}: skipped: activity {action} is not 1..{len(ACTIONS)}")
            continue
        parsed[m.group(1)] = (m, load_frames(data, f"{where}: {name}", 15, 3))
    if not parsed:
        raise ImportFormatError(f"{where}: no aAA_sSS_eEE_realworld.txt inside; expected "
                                f"{_EXPECT}")
    with open_writer(dest, "KARD", "kard15", FPS, source=f"KARD ({where})") as writer:
        for seq_id in sorted(parsed):
            m, mm = parsed[seq_id]
            if (kept := drop_zero_frames(seq_id, mm, report)) is None:
                continue
            add_sequence(writer, report, SequenceInfo(
                seq_id, ACTIONS[int(m.group(2)) - 1], unpadded(m.group(3)), unpadded(m.group(4))),
                to_optical(kept, flip_x=False, scale=1e-3))
        if report.sequences != N_FILES:
            report.note(f"{report.sequences} sequences, KARD has {N_FILES}: is {where} complete?")
        writer.add_objects(object_spans("KARD", writer.sequences, writer.segments))
        writer.meta["notes"] = [
            f"imported from {where} by edge-app dataset import --format kard",
            "joints: metres, optical frame; source is millimetres with y up, not mirrored: "
            "(x, y, z) -> (x, -y, z) / 1000",
            f"fps {FPS:g} is nominal: the source gives no frame rate",
            *report.lines]
    return report
