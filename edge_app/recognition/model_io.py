"""Single-file NBNN model: an ``.npz`` of arrays plus a JSON metadata blob, loaded with
``allow_pickle=False`` (model files travel between robots; a pickle would be code).

Metadata records the format version, every option, the joint set, the classes, what fit learned
besides the arrays (``extra``: per-action durations, the proposal scorer), the training data's
identity and the package version. This module knows the file, not the classifier: it reads and
writes a :class:`ModelState` (``NBNNClassifier.save``/``load`` convert).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app import __version__
from edge_app.errors import ModelFormatError

MODEL_FORMAT = "edge-app-nbnn/1"
ARRAYS = ("projection", "offset", "train", "class_starts")


@dataclass(frozen=True)
class ModelState:
    """What a model file holds: the arrays of :data:`ARRAYS` (and optional ones, e.g. the
    stream model's ``stream_*``), the estimator's parameters
    (features as JSON), joint set, classes, mean training length per class (frames), the
    learned extras (``train_durations_s``, ``n_background``, ``proposal_scorer``,
    ``stream_model``), the
    object → actions pairs, the training description and, once loaded, the whole metadata."""

    arrays: dict[str, npt.NDArray[Any]]
    params: dict[str, Any]
    joint_set: str
    classes: list[str]
    train_lengths: dict[str, float]
    n_train_segments: int
    learned: dict[str, Any]
    object_actions: dict[str, list[str]]
    training: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)


def save(state: ModelState, path: str | os.PathLike[str]) -> Path:
    """Write the model atomically."""
    path = Path(path)
    meta = {
        "format": MODEL_FORMAT,
        "package_version": __version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "params": state.params,
        "joint_set": state.joint_set,
        "classes": state.classes,
        "train_lengths": state.train_lengths,
        "n_train_segments": state.n_train_segments,
        "training": state.training,
        "train_sha256": hashlib.sha256(state.arrays["train"].tobytes()).hexdigest(),
        "extra": state.learned,
        "object_actions": state.object_actions,
    }
    arrays: dict[str, Any] = dict(state.arrays)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        np.savez_compressed(f, **arrays)
    tmp.replace(path)
    return path


def read_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of a model file (validated format)."""
    return _open(Path(path))[1]


def _open(path: Path) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
    if not path.is_file():
        raise ModelFormatError(f"model file {path} does not exist; train one with "
                               "'edge-app train' or use the shipped default")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelFormatError(f"{path} is not an edge-app model file ({exc}); retrain or "
                               "copy it again") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise ModelFormatError(f"{path}: model format {got!r}, this edge-app "
                               f"({__version__}) reads {MODEL_FORMAT!r}; retrain the model")
    missing = [a for a in ARRAYS if a not in arrays]
    if missing:
        raise ModelFormatError(f"{path}: arrays {missing} missing; the file is damaged")
    return arrays, meta


def load(path: str | os.PathLike[str], expect_joint_set: str | None = None) -> ModelState:
    """Read a model file; a model of another joint set than ``expect_joint_set`` is an error."""
    arrays, meta = _open(Path(path))
    if expect_joint_set is not None and meta["joint_set"] != expect_joint_set:
        raise ModelFormatError(f"{path}: model was trained on joint set {meta['joint_set']!r}, "
                               f"the skeletons here are {expect_joint_set!r}; use a model "
                               f"trained on {expect_joint_set!r}")
    try:
        return ModelState(arrays=dict(arrays), params=dict(meta["params"]),
                          joint_set=str(meta["joint_set"]),
                          classes=[str(c) for c in meta["classes"]],
                          train_lengths=dict(meta.get("train_lengths", {})),
                          n_train_segments=int(meta.get("n_train_segments", 0)),
                          learned=dict(meta.get("extra", {})),
                          object_actions=dict(meta.get("object_actions", {})),
                          training=dict(meta.get("training", {})), meta=meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFormatError(f"{path}: metadata incomplete ({exc}); the file is damaged, "
                               "retrain or copy it again") from None
