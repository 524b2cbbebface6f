"""Single-file NBNN model: an ``.npz`` of arrays plus a JSON metadata blob, loaded with
``allow_pickle=False`` (model files travel between robots; a pickle would be code).

Metadata records the format version, every option, the joint set, the classes, the training
data's identity and the package version.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge_app import __version__
from edge_app.errors import ModelFormatError
from edge_app.recognition.descriptor import FeatureConfig

if TYPE_CHECKING:
    from edge_app.recognition.nbnn import NBNNClassifier

MODEL_FORMAT = "edge-app-nbnn/1"
_ARRAYS = ("projection_", "offset_", "train_", "class_starts_")


def save(model: NBNNClassifier, path: str | os.PathLike[str],
         training: dict[str, Any] | None = None) -> Path:
    """Write the fitted model atomically; ``training`` describes the data (name, ids, ...)."""
    model._check_fitted()
    path = Path(path)
    arrays = {name.rstrip("_"): getattr(model, name) for name in _ARRAYS}
    params = model.get_params()
    params["features"] = model.features_.to_json()
    meta = {
        "format": MODEL_FORMAT,
        "package_version": __version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "params": params,
        "joint_set": model.joint_set,
        "classes": [str(c) for c in model.classes_],
        "train_lengths": model.train_lengths_,
        "n_train_segments": model.n_train_segments_,
        "training": training or {},
        "train_sha256": hashlib.sha256(model.train_.tobytes()).hexdigest(),
        "extra": getattr(model, "extra_", {}),
        "object_actions": getattr(model, "object_actions_", {}),
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        np.savez_compressed(f, **arrays)
    tmp.replace(path)
    return path


def read_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of a model file (validated format)."""
    return _open(Path(path))[1]


def _open(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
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
    if meta.get("format") != MODEL_FORMAT:
        raise ModelFormatError(f"{path}: model format {meta.get('format')!r}, this edge-app "
                               f"({__version__}) reads {MODEL_FORMAT!r}; retrain the model")
    missing = [a.rstrip("_") for a in _ARRAYS if a.rstrip("_") not in arrays]
    if missing:
        raise ModelFormatError(f"{path}: arrays {missing} missing; the file is damaged")
    return arrays, meta


def load(path: str | os.PathLike[str], expect_joint_set: str | None = None) -> NBNNClassifier:
    """Load a model; a model of another joint set than ``expect_joint_set`` is an error."""
    from edge_app.recognition.nbnn import NBNNClassifier

    arrays, meta = _open(Path(path))
    if expect_joint_set is not None and meta["joint_set"] != expect_joint_set:
        raise ModelFormatError(f"{path}: model was trained on joint set {meta['joint_set']!r}, "
                               f"the skeletons here are {expect_joint_set!r}; use a model "
                               f"trained on {expect_joint_set!r}")
    params = dict(meta["params"])
    params["features"] = FeatureConfig.from_json(params["features"])
    model = NBNNClassifier(**params)
    model.features_ = params["features"]
    model.classes_ = np.array(meta["classes"])
    for name in _ARRAYS:
        setattr(model, name, arrays[name.rstrip("_")])
    model.class_starts_ = model.class_starts_.astype(np.intp)
    model.train_lengths_ = meta.get("train_lengths", {})
    model.n_train_segments_ = meta.get("n_train_segments", 0)
    model.extra_ = meta.get("extra", {})
    model.object_actions_ = meta.get("object_actions", {})
    model.meta_ = meta
    model._index = None
    return model
