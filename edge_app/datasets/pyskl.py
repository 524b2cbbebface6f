"""PySKL-style 3D annotation pickles (e.g. ``ntu60_3danno.pkl``) to skeleton-dataset/1.

``{"split": {name: [frame_dir, ...]}, "annotations": [{"frame_dir", "label", "keypoint", ...}]}``
or a list of annotations; ``keypoint``: (M persons, T, V, C) metres, Kinect camera space, so the
optical frame is (-x, -y, z); person 0 is kept. A restricted unpickler: no code in the file runs.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drivers.errors import JointSetError
from drivers.joints import JOINT_SETS, joint_names
from drivers.skeleton_dataset import SequenceInfo
from edge_app.datasets.common import (
    add_sequence,
    open_writer,
    to_optical,
    unpadded,
    zero_frames,
)
from edge_app.datasets.report import ImportReport
from edge_app.datasets.safe_pickle import safe_load
from edge_app.errors import ImportFormatError
from edge_app.progress import track

FPS = 30.0  # nominal (NTU RGB+D / Kinect v2); the pickle gives none
_NTU = re.compile(r"^S(\d{3})C(\d{3})P(\d{3})R(\d{3})A(\d{3})$")
_UNSAFE_ID = re.compile(r"[^A-Za-z0-9_.-]")


def read_label_names(path: Path) -> list[str]:
    """One label name per line (line 1 = label 0); trailing blank lines ignored."""
    path = Path(path)
    if not path.is_file():
        raise ImportFormatError(f"{path}: no such labels file; give one name per line "
                                "(line 1 = label 0)")
    names = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    while names and not names[-1]:
        names.pop()
    if not names or "" in names:
        raise ImportFormatError(f"{path}: blank label name on line "
                                f"{names.index('') + 1 if '' in names else 1}; give one name "
                                "per line (line 1 = label 0)")
    return names


def _annotations(data: Any, src: Path) -> tuple[list[Any], Mapping[str, Sequence[str]]]:
    if isinstance(data, Mapping) and "annotations" in data:
        split = data.get("split") or {}
        if not isinstance(split, Mapping):
            raise ImportFormatError(f"{src}: 'split' is a {type(split).__name__}, expected a "
                                    "dict of name -> [frame_dir, ...]")
        data = data["annotations"]
    else:
        split = {}
    if not isinstance(data, list | tuple):
        raise ImportFormatError(f"{src}: holds a {type(data).__name__}; expected a dict with "
                                "'annotations' or a list of annotation dicts (PySKL format)")
    return list(data), split


def _keypoints(ann: Any, src: Path, n: int) -> tuple[str, int, np.ndarray]:
    """(frame_dir, label, keypoint (M, T, V, C)) of annotation ``n``, validated."""
    if not isinstance(ann, Mapping) or not {"frame_dir", "label", "keypoint"} <= ann.keys():
        keys = sorted(ann.keys()) if isinstance(ann, Mapping) else type(ann).__name__
        raise ImportFormatError(f"{src}: annotation {n} has {keys}; expected frame_dir, label, "
                                "keypoint (M, T, V, C)")
    raw = ann["keypoint"]
    try:
        kp = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise ImportFormatError(f"{src}: annotation {ann['frame_dir']!r}: keypoint is "
                                f"{_what(raw)}, not an array of numbers (M, T, V, C); export "
                                "the annotations with numpy keypoint arrays") from None
    if kp.ndim == 3:
        kp = kp[None]
    if kp.ndim != 4:
        raise ImportFormatError(f"{src}: annotation {ann['frame_dir']!r}: keypoint shape "
                                f"{kp.shape}, expected (M, T, V, C)")
    if kp.shape[-1] != 3:
        raise ImportFormatError(
            f"{src}: annotation {ann['frame_dir']!r}: keypoint has C={kp.shape[-1]} "
            f"coordinates{' (2D pixels)' if kp.shape[-1] == 2 else ''}; skeleton-dataset/1 "
            "holds 3D metres, so use a 3D annotation file (e.g. ntu60_3danno.pkl)")
    try:
        label = int(ann["label"])
    except (TypeError, ValueError):
        raise ImportFormatError(f"{src}: annotation {ann['frame_dir']!r}: label "
                                f"{ann['label']!r} is not an integer") from None
    return str(ann["frame_dir"]), label, kp


def _what(value: Any) -> str:
    text = repr(value)
    return f"a {type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def _pick_joint_set(joints: str | None, n_joints: int, src: Path) -> str:
    if joints is None:
        if n_joints == 25:
            return "kinect_v2"
        fits = [k for k, v in JOINT_SETS.items() if len(v) == n_joints]
        raise ImportFormatError(f"{src}: keypoints have V={n_joints} joints; name the joint set "
                                f"with --joints ({', '.join(fits) or 'no known set has V'})")
    try:
        names = joint_names(joints)
    except JointSetError as exc:
        raise ImportFormatError(str(exc)) from None
    if len(names) != n_joints:
        raise ImportFormatError(f"{src}: keypoints have V={n_joints} joints but joint set "
                                f"{joints!r} has {len(names)}; pick a set with {n_joints}")
    return joints


def import_pyskl(src: Path, dest: Path, progress: bool = True, joints: str | None = None,
                 labels: Path | None = None) -> ImportReport:
    """Import person 0 of every annotation; ``joints`` defaults to kinect_v2 for V = 25."""
    src, dest = Path(src), Path(dest)
    annotations, split = _annotations(safe_load(src), src)
    if not annotations:
        raise ImportFormatError(f"{src}: no annotations; expected a PySKL annotation pickle")
    names = read_label_names(labels) if labels is not None else None
    joint_set = _pick_joint_set(joints, _keypoints(annotations[0], src, 0)[2].shape[2], src)
    report = ImportReport("pyskl", dest)
    ids: dict[str, str] = {}  # frame_dir -> stored id
    stored: set[str] = set()
    n_multi = n_renamed = n_mismatch = 0
    with open_writer(dest, src.stem, joint_set, FPS, source=f"PySKL annotations ({src})") as w:
        for n, ann in enumerate(track(annotations, len(annotations), "pyskl", "seq", progress)):
            frame_dir, label, kp = _keypoints(ann, src, n)
            if kp.shape[2] != len(JOINT_SETS[joint_set]):
                raise ImportFormatError(f"{src}: annotation {frame_dir!r} has V={kp.shape[2]}, "
                                        f"the first had {len(JOINT_SETS[joint_set])}")
            seq_id = _UNSAFE_ID.sub("_", frame_dir).lstrip(".") or f"seq{n:06d}"
            n_renamed += seq_id != frame_dir
            if frame_dir in ids or seq_id in stored:
                report.note(f"{frame_dir}: dropped: a second annotation with this id")
                continue
            n_multi += kp.shape[0] > 1
            total = ann.get("total_frames")
            n_mismatch += isinstance(total, int | np.integer) and int(total) != kp.shape[1]
            person = kp[0]
            zero = zero_frames(person) | ~np.isfinite(person).any(axis=(1, 2))
            if len(person) - int(zero.sum()) < 2:
                report.note(f"{frame_dir}: dropped: fewer than 2 frames with a person 0")
                continue
            if zero.any():
                report.note(f"{frame_dir}: dropped {int(zero.sum())} empty frames of "
                            f"{len(person)} (person 0 all zeros)")
            add_sequence(w, report, SequenceInfo(
                seq_id, _label_name(label, names, labels, frame_dir),
                *_subject_episode(frame_dir)), to_optical(person[~zero], flip_x=True))
            ids[frame_dir] = seq_id
            stored.add(seq_id)
        if n_renamed:
            report.note(f"{n_renamed} frame_dir values had characters other than A-Z a-z 0-9 "
                        "_ . - and were stored with '_' instead")
        if n_multi:
            report.note(f"{n_multi} annotations have more than one person; kept person 0")
        if n_mismatch:
            report.note(f"{n_mismatch} annotations have total_frames != keypoint T; used T")
        _write_splits(dest, split, ids, report)
        w.meta["notes"] = [*_notes(src, labels), *report.lines]
    return report


def _notes(src: Path, labels: Path | None) -> list[str]:
    """The import's notes for dataset.json (what was read, how, and what is nominal)."""
    return [
        f"imported from {src} by edge-app dataset import --format pyskl",
        "joints: person 0 of each annotation, metres, optical frame; Kinect camera space "
        "(x to the sensor's left, y up, z forward) -> (-x, -y, z)",
        "labels: " + (f"names from {labels} (line 1 = label 0)" if labels is not None
                      else "A### = PySKL label + 1 (NTU action code: label 0 = A001)"),
        "subject/episode from NTU-style frame_dir SsssCcccPpppRrrrAaaa (P, R), else empty",
        f"fps {FPS:g} is nominal: the pickle gives no frame rate",
        "splits/NAME.txt: the pickle's splits, one stored id per line"]


def _label_name(label: int, names: list[str] | None, labels: Path | None, frame_dir: str
                ) -> str:
    if names is None:
        return f"A{label + 1:03d}"
    if not 0 <= label < len(names):
        raise ImportFormatError(f"annotation {frame_dir!r}: label {label} but {labels} names "
                                f"only labels 0..{len(names) - 1}; add the missing names")
    return names[label]


def _subject_episode(frame_dir: str) -> tuple[str, str]:
    m = _NTU.match(frame_dir)
    return (unpadded(m.group(3)), unpadded(m.group(4))) if m else ("", "")


def _write_splits(dest: Path, split: Mapping[str, Sequence[str]], ids: dict[str, str],
                  report: ImportReport) -> None:
    if not split:
        return
    (dest / "splits").mkdir(parents=True, exist_ok=True)
    for name, members in split.items():
        kept = [ids[str(m)] for m in members if str(m) in ids]
        fname = _UNSAFE_ID.sub("_", str(name)).lstrip(".") or "split"
        (dest / "splits" / f"{fname}.txt").write_text("".join(f"{i}\n" for i in kept))
        missing = len(members) - len(kept)
        report.note(f"split {name}: {len(kept)} ids written to splits/{fname}.txt"
                    + (f", {missing} not imported" if missing else ""))
