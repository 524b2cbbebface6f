"""The ``skeleton-dataset/1`` exchange format (read and write).

::

    DIR/dataset.json   {"format": "skeleton-dataset/1", "name", "joints": [names], "fps",
                        optional "joint_set", "source", "notes"}
    DIR/sequences.csv  id,label,subject,episode[,view]   (label empty: continuous, see
                       segments.csv; view optional: the camera of a multi-view dataset)
    DIR/segments.csv   optional; id,label,start,end  (0-based frame indices, inclusive)
    DIR/objects.csv    optional; id,object,start,end (start/end empty: the whole sequence)
    DIR/joints/ID.npy  float32 (T, J, 3), metres, camera optical frame; NaN = missing joint

Joints are read by name (drivers.joints.read_names): ``joints`` may list a known joint set's
names in any order (the columns are put in the set's order on reading) or any subset/mix of
known names (a custom set, adapted to canonical15 by name like the others).
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.errors import CaptureFormatError, JointSetError, SourceNotFound
from drivers.joints import JOINT_SETS, NamedJoints, identify, read_names

FORMAT = "skeleton-dataset/1"


class DatasetFormatError(CaptureFormatError):
    """A folder is not a valid skeleton-dataset/1, or one of its files is broken."""


@dataclass(frozen=True)
class SequenceInfo:
    """One row of sequences.csv."""

    id: str
    label: str
    subject: str
    episode: str
    view: str = ""  # camera of a multi-view dataset; "" when the dataset has no view column


@dataclass(frozen=True)
class Segment:
    """One row of segments.csv: frames start..end inclusive of sequence ``id``."""

    id: str
    label: str
    start: int
    end: int


@dataclass(frozen=True)
class ObjectSpan:
    """One row of objects.csv; start/end None mean the whole sequence."""

    id: str
    object: str
    start: int | None
    end: int | None


@dataclass
class SkeletonDataset:
    """An opened dataset folder; joints are loaded on demand by ``joints(id)``.

    ``joint_names``: the names of the columns ``joints(id)`` returns (the joint set's order);
    ``named``: how dataset.json's list was read (None: taken as listed)."""

    root: Path
    name: str
    joint_names: tuple[str, ...]
    fps: float
    sequences: list[SequenceInfo]
    segments: list[Segment] = field(default_factory=list)
    objects: list[ObjectSpan] = field(default_factory=list)
    meta: dict[str, object] = field(default_factory=dict)
    named: NamedJoints | None = None
    # sequence id -> joint coordinates read as ±inf (taken as missing) by joints()
    infinite: dict[str, int] = field(default_factory=dict)

    @property
    def joint_set(self) -> str:
        if self.named is not None:
            return self.named.joint_set
        declared = self.meta.get("joint_set")
        if isinstance(declared, str) and declared in JOINT_SETS:
            return declared
        return identify(self.joint_names)

    @property
    def joint_set_label(self) -> str:
        """The joint set identified (``kard15``), or ``custom (N joints)``."""
        return self.named.label if self.named is not None else self.joint_set

    def joints_path(self, seq_id: str) -> Path:
        return self.root / "joints" / f"{seq_id}.npy"

    def joints(self, seq_id: str) -> npt.NDArray[np.float32]:
        """float32 (T, J, 3) of one sequence, columns in ``joint_names`` order. A missing or
        broken file, a dtype that is not a float, or a shape other than (T, J, 3) is an error
        naming the file; ±inf coordinates become NaN (missing), counted in ``infinite``."""
        path = self._checked_path(seq_id)
        self._check_header(path)
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise DatasetFormatError(f"{path}: not a readable .npy ({_first_line(exc)}); "
                                     "re-import the dataset") from None
        self._check_array(path, arr.shape, arr.dtype)
        with np.errstate(over="ignore"):  # float64 beyond float32's range: inf, counted below
            arr = arr.astype(np.float32, copy=False)
        inf = np.isinf(arr)
        if inf.any():
            arr = np.where(inf, np.float32(np.nan), arr)
            self.infinite[seq_id] = int(inf.sum())
        if self.named is not None and self.named.reordered:
            arr = arr[:, self.named.order, :]  # the listed order → the joint set's
        return arr

    def frame_count(self, seq_id: str) -> int:
        """T of a sequence's joints, from the .npy header (validated like ``joints``)."""
        return self._check_header(self._checked_path(seq_id))[0]

    def _check_header(self, path: Path) -> tuple[int, ...]:
        """The shape in the .npy header, after checking it and the dtype."""
        try:
            with path.open("rb") as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        except (ValueError, OSError, EOFError, SyntaxError) as exc:
            raise DatasetFormatError(f"{path}: not a readable .npy ({_first_line(exc)}); "
                                     "re-import the dataset") from None
        self._check_array(path, shape, dtype)
        return tuple(int(n) for n in shape)

    def _checked_path(self, seq_id: str) -> Path:
        path = self.joints_path(seq_id)
        if not path.is_file():
            raise SourceNotFound(f"{path}: joints of sequence {seq_id!r} are missing; "
                                 "re-import the dataset")
        return path

    def _check_array(self, path: Path, shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
        if dtype.kind != "f":
            raise DatasetFormatError(f"{path}: dtype {dtype}, expected float32 joints in "
                                     "metres; re-import the dataset")
        if len(shape) != 3 or tuple(shape[1:]) != (len(self.joint_names), 3):
            raise DatasetFormatError(f"{path}: shape {tuple(shape)}, expected (T, "
                                     f"{len(self.joint_names)}, 3) (dataset.json lists "
                                     f"{len(self.joint_names)} joints); re-import the dataset")

    def labelled_segments(self) -> list[Segment]:
        """Every labelled action: whole labelled sequences plus rows of segments.csv."""
        out = []
        lengths: dict[str, int] = {}
        for s in self.sequences:
            if s.label:
                if s.id not in lengths:
                    lengths[s.id] = self.frame_count(s.id)
                out.append(Segment(s.id, s.label, 0, lengths[s.id] - 1))
        out.extend(self.segments)
        return out

    def sequence(self, seq_id: str) -> SequenceInfo:
        for s in self.sequences:
            if s.id == seq_id:
                return s
        raise SourceNotFound(f"sequence {seq_id!r} is not in {self.root / 'sequences.csv'}; "
                             f"e.g. {', '.join(s.id for s in self.sequences[:3])}")


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _read_csv(path: Path, header: list[str]) -> list[dict[str, str]]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or list(reader.fieldnames)[: len(header)] != header:
                raise DatasetFormatError(f"{path}: header {reader.fieldnames}, expected "
                                         f"{','.join(header)}")
            return list(reader)
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} "
                                 "cannot be decoded); save it as UTF-8") from None
    except csv.Error as exc:
        raise DatasetFormatError(f"{path}: not a CSV file ({exc})") from None


def _int(path: Path, row: dict[str, str], key: str, optional: bool = False) -> int | None:
    text = (row.get(key) or "").strip()
    if not text and optional:
        return None
    try:
        return int(text)
    except ValueError:
        raise DatasetFormatError(f"{path}: {key}={text!r} in row {row} is not an integer"
                                 ) from None


def load(root: str | os.PathLike[str]) -> SkeletonDataset:
    """Open a dataset folder, validating dataset.json and the CSV headers."""
    root = Path(root)
    meta_path = root / "dataset.json"
    if not meta_path.is_file():
        raise SourceNotFound(f"{root} is not a skeleton dataset (no dataset.json); import one "
                             "with 'edge-app dataset import'")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetFormatError(f"{meta_path}: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else meta
        raise DatasetFormatError(f"{meta_path}: format {got!r}, expected {FORMAT!r}")
    try:
        names = tuple(str(n) for n in meta["joints"])
        fps = float(meta["fps"])
        name = str(meta["name"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetFormatError(f"{meta_path}: missing or bad key {exc}") from None
    declared = meta.get("joint_set")
    try:
        named = read_names(names, declared if isinstance(declared, str) else None)
    except JointSetError as exc:
        raise DatasetFormatError(f"{meta_path}: {exc}") from None
    seq_path = root / "sequences.csv"
    if not seq_path.is_file():
        raise DatasetFormatError(f"{root}: sequences.csv is missing")
    sequences = [SequenceInfo(r["id"], r["label"] or "", r["subject"] or "", r["episode"] or "",
                              r.get("view") or "")
                 for r in _read_csv(seq_path, ["id", "label", "subject", "episode"])]
    segments: list[Segment] = []
    seg_path = root / "segments.csv"
    if seg_path.is_file():
        for r in _read_csv(seg_path, ["id", "label", "start", "end"]):
            start, end = _int(seg_path, r, "start"), _int(seg_path, r, "end")
            assert start is not None and end is not None
            if end < start:
                raise DatasetFormatError(f"{seg_path}: end {end} < start {start} in {r}")
            segments.append(Segment(r["id"], r["label"], start, end))
    objects: list[ObjectSpan] = []
    obj_path = root / "objects.csv"
    if obj_path.is_file():
        for r in _read_csv(obj_path, ["id", "object", "start", "end"]):
            objects.append(ObjectSpan(r["id"], r["object"], _int(obj_path, r, "start", True),
                                      _int(obj_path, r, "end", True)))
    extra = {k: v for k, v in meta.items() if k not in ("format", "name", "joints", "fps")}
    return SkeletonDataset(root, name, JOINT_SETS[named.joint_set], fps, sequences, segments,
                           objects, extra, named)


class DatasetWriter:
    """Writes a dataset folder; ``close()`` (or ``with``) writes the CSVs and dataset.json last,
    so a folder with a dataset.json is complete."""

    def __init__(self, root: str | os.PathLike[str], name: str, joint_set: str, fps: float,
                 **meta: object) -> None:
        self.root = Path(root)
        self.name = name
        self.joint_set = joint_set
        self.names = JOINT_SETS[joint_set]
        self.fps = fps
        self.meta = meta
        self.sequences: list[SequenceInfo] = []
        self.segments: list[Segment] = []
        self.objects: list[ObjectSpan] = []

    def __enter__(self) -> DatasetWriter:
        (self.root / "joints").mkdir(parents=True, exist_ok=True)
        stale = self.root / "dataset.json"
        if stale.exists():
            stale.unlink()
        return self

    def __exit__(self, et: object, ev: object, tb: object) -> None:
        if et is None:
            self.close()

    def add(self, info: SequenceInfo, joints_m: npt.ArrayLike) -> None:
        arr = np.asarray(joints_m, dtype=np.float32)
        if arr.ndim != 3 or arr.shape[1:] != (len(self.names), 3):
            raise JointSetError(f"sequence {info.id}: joints of shape {arr.shape}, expected "
                                f"(T, {len(self.names)}, 3) for {self.joint_set}")
        (self.root / "joints").mkdir(parents=True, exist_ok=True)
        np.save(self.root / "joints" / f"{info.id}.npy", arr)
        self.sequences.append(info)

    def add_segments(self, segments: Iterable[Segment]) -> None:
        self.segments.extend(segments)

    def add_objects(self, objects: Iterable[ObjectSpan]) -> None:
        self.objects.extend(objects)

    def close(self) -> None:
        # The view column is written only by multi-view datasets (readers ignore extra columns).
        if any(s.view for s in self.sequences):
            _write_csv(self.root / "sequences.csv", ["id", "label", "subject", "episode", "view"],
                       ([s.id, s.label, s.subject, s.episode, s.view] for s in self.sequences))
        else:
            _write_csv(self.root / "sequences.csv", ["id", "label", "subject", "episode"],
                       ([s.id, s.label, s.subject, s.episode] for s in self.sequences))
        if self.segments:
            _write_csv(self.root / "segments.csv", ["id", "label", "start", "end"],
                       ([s.id, s.label, s.start, s.end] for s in self.segments))
        if self.objects:
            write_objects(self.root, self.objects)
        meta = {"format": FORMAT, "name": self.name, "joints": list(self.names),
                "fps": self.fps, "joint_set": self.joint_set, **self.meta}
        (self.root / "dataset.json").write_text(json.dumps(meta, indent=2) + "\n")


def write_objects(root: Path, objects: Iterable[ObjectSpan]) -> None:
    """Write (replace) objects.csv."""
    _write_csv(root / "objects.csv", ["id", "object", "start", "end"],
               ([o.id, o.object, "" if o.start is None else o.start,
                 "" if o.end is None else o.end] for o in objects))


def _write_csv(path: Path, header: list[str], rows: Iterator[list[object]] | Iterable[list[object]]
               ) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    tmp.replace(path)
