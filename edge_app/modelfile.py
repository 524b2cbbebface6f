"""The model file, ``edge-app-model/2``: one ``.npz`` of arrays plus JSON metadata, loaded with
``allow_pickle=False`` (a pickle would be code); this module alone writes and reads it.

Sections: the recogniser (arrays ``recogniser.*``), the spotter (``{kind, version, payload}``,
arrays ``spotter.*``) and the provenance (versions, date, training, recipe, digests). Every field
is required; ``edge-app-nbnn/1`` files are read through :func:`migrate_v1`. An ensemble
recogniser (``auto``'s top-k) keeps its first member there and the others under ``ensemble``
(``{variants, members, train_sha256}``, arrays ``ensemble.I.*``); a file without it has one.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app import __version__
from edge_app.errors import ModelFormatError
from edge_app.recognition.ensemble import EnsembleClassifier, Recogniser
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.state import RecogniserState, field_of
from edge_app.spotting.interface import SpottingError
from edge_app.spotting.registry import RETIRED, spotter_kind

MODEL_FORMAT = "edge-app-model/2"
V1_FORMAT = "edge-app-nbnn/1"
REBUILD = "edge-app train --recipe models/recipes/recogniser_everyday.yaml"
Arrays = dict[str, npt.NDArray[Any]]


@dataclass(frozen=True)
class SpotterPart:
    """The spotter section: registry ``kind``, payload ``version``, the model part itself."""

    kind: str
    version: int
    part: Any


@dataclass(frozen=True)
class Provenance:
    """Where a model comes from: ``training``, ``recipe`` (None: command-line options),
    ``data_sha256`` (:func:`data_digest`; None if migrated), ``train_sha256`` (the training
    descriptors', checked on load)."""

    training: dict[str, Any]
    recipe: dict[str, Any] | None
    data_sha256: str | None
    train_sha256: str
    package_version: str
    created: str
    migrated_from: str | None = None


@dataclass(frozen=True)
class TrainedModel:
    """A model file: recogniser, spotter section (None: none) and provenance."""

    recogniser: Recogniser
    spotter: SpotterPart | None
    provenance: Provenance

    def spotter_part(self, kind: str, where: str = "the model") -> Any:
        """The model part of spotter ``kind``; else an error naming the rebuild."""
        if self.spotter is None or self.spotter.kind != kind:
            has = "no spotter section" if self.spotter is None else \
                f"a {self.spotter.kind!r} spotter"
            raise SpottingError(f"{where} has {has}, not the {kind!r} spotter's model; rebuild "
                                f"it with '{REBUILD}' (or 'edge-app train DATASET --out FILE')")
        return self.spotter.part


def data_digest(samples: Sequence[Sample]) -> str:
    """sha256 of the training samples (id, label and joints of each, in id order)."""
    h = hashlib.sha256()
    for s in sorted(samples, key=lambda s: s.id):
        h.update(f"{s.id}\0{s.label}\0".encode())
        h.update(np.ascontiguousarray(s.joints, np.float32).tobytes())
    return h.hexdigest()


def _train_digest(train: npt.NDArray[Any]) -> str:
    return hashlib.sha256(np.ascontiguousarray(train).tobytes()).hexdigest()


def save(path: str | os.PathLike[str], recogniser: Recogniser,
         spotter: SpotterPart | None = None, *, training: dict[str, Any] | None = None,
         recipe: dict[str, Any] | None = None, samples: Sequence[Sample] | None = None
         ) -> Path:
    """Write the model atomically; ``samples``: the training data (its digest is kept)."""
    path = Path(path)
    members = (recogniser.members if isinstance(recogniser, EnsembleClassifier)
               else [recogniser])
    state = members[0].to_state()
    arrays: dict[str, Any] = {f"recogniser.{k}": v for k, v in state.arrays.items()}
    ensemble = None
    if isinstance(recogniser, EnsembleClassifier):
        others = [m.to_state() for m in members[1:]]
        for i, st in enumerate(others, 1):
            arrays.update({f"ensemble.{i}.{k}": v for k, v in st.arrays.items()})
        ensemble = {"variants": list(recogniser.variants),
                    "members": [st.to_json() for st in others],
                    "train_sha256": [_train_digest(st.arrays["train"]) for st in others]}
    section = None
    if spotter is not None:
        kind = spotter_kind(spotter.kind)
        part_arrays, payload = kind.write(spotter.part)
        arrays.update({f"spotter.{k}": v for k, v in part_arrays.items()})
        section = {"kind": kind.name, "version": kind.version, "payload": payload}
    meta = {"format": MODEL_FORMAT, "recogniser": state.to_json(), "ensemble": ensemble,
            "spotter": section,
            "provenance": {
                "package_version": __version__,
                "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
                "training": training or {}, "recipe": recipe,
                "data_sha256": None if samples is None else data_digest(samples),
                "train_sha256": _train_digest(state.arrays["train"]), "migrated_from": None}}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        np.savez_compressed(f, **arrays)
    tmp.replace(path)
    return path


def _open(path: Path) -> tuple[Arrays, dict[str, Any]]:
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
    got = meta.get("format") if isinstance(meta, dict) else None
    if got == V1_FORMAT:
        return migrate_v1(arrays, meta, str(path))
    if got != MODEL_FORMAT:
        raise ModelFormatError(f"{path}: model format {got!r}, this edge-app ({__version__}) "
                               f"reads {MODEL_FORMAT!r} (and {V1_FORMAT!r}); rebuild it with "
                               f"'{REBUILD}' or 'edge-app train'")
    return arrays, meta


def migrate_v1(arrays: Arrays, meta: dict[str, Any], where: str) -> tuple[Arrays, dict[str, Any]]:
    """An ``edge-app-nbnn/1`` file as ``/2`` arrays and metadata: its stream model becomes the
    decoding spotter's section (none without one); a retired proposal scorer is dropped."""
    extra = field_of(meta, "extra", dict, where)
    recogniser = {"params": field_of(meta, "params", dict, where),
                  "joint_set": field_of(meta, "joint_set", str, where),
                  "classes": field_of(meta, "classes", list, where),
                  "train_lengths": field_of(meta, "train_lengths", dict, where),
                  "train_durations_s": extra.get("train_durations_s", {}),
                  "n_train_segments": field_of(meta, "n_train_segments", int, where),
                  "n_background": extra.get("n_background", 0),
                  "object_actions": meta.get("object_actions", {})}
    out = {f"recogniser.{k}": v for k, v in arrays.items() if not k.startswith("stream_")}
    spotter = None
    if extra.get("stream_model") is not None:
        # /1 stream models scored every frame (version 2 names the rate: 0, every frame)
        spotter = {"kind": "decoding", "version": 2,
                   "payload": {**extra["stream_model"], "rate_hz": 0.0}}
        out.update({f"spotter.{k[len('stream_'):]}": v for k, v in arrays.items()
                    if k.startswith("stream_")})
    provenance = {"package_version": field_of(meta, "package_version", str, where),
                  "created": field_of(meta, "created", str, where),
                  "training": meta.get("training", {}), "recipe": None, "data_sha256": None,
                  "train_sha256": field_of(meta, "train_sha256", str, where),
                  "migrated_from": V1_FORMAT}
    return out, {"format": MODEL_FORMAT, "recogniser": recogniser, "spotter": spotter,
                 "provenance": provenance}


def _section(arrays: Arrays, prefix: str) -> Arrays:
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def _spotter(arrays: Arrays, meta: dict[str, Any], where: str) -> SpotterPart | None:
    section = field_of(meta, "spotter", lambda v: v if v is None else dict(v), where)
    if section is None:
        return None
    name = field_of(section, "kind", str, f"{where}: spotter")
    version = field_of(section, "version", int, f"{where}: spotter")
    if name == "voting":  # a model of segments only from before issue 24 item 1
        raise ModelFormatError(f"{where}: spotter 'voting' was retired (issue 24: "
                               f"{RETIRED['voting']}); rebuild it with 'edge-app train "
                               f"DATASET... --out {where}'")
    try:
        kind = spotter_kind(name)
    except SpottingError as exc:
        raise ModelFormatError(f"{where}: {exc}; rebuild it with '{REBUILD}'") from None
    if version != kind.version:
        raise ModelFormatError(f"{where}: spotter {name!r} payload version {version}, this "
                               f"edge-app reads version {kind.version}; rebuild it with "
                               f"'{REBUILD}'")
    payload = field_of(section, "payload", dict, f"{where}: spotter")
    part = kind.read(_section(arrays, "spotter."), payload, f"{where}: spotter {name!r}")
    return SpotterPart(name, version, part)


def load(path: str | os.PathLike[str]) -> TrainedModel:
    """Read a model file (``/1`` migrated); a training-descriptor digest mismatch is an error."""
    where = str(path)
    arrays, meta = _open(Path(path))
    rec = field_of(meta, "recogniser", dict, where)
    state = RecogniserState.from_json(rec, _section(arrays, "recogniser."), where)
    p = field_of(meta, "provenance", dict, where)
    prov = Provenance(training=field_of(p, "training", dict, where),
                      recipe=field_of(p, "recipe", lambda v: v if v is None else dict(v), where),
                      data_sha256=field_of(p, "data_sha256", lambda v: v if v is None
                                           else str(v), where),
                      train_sha256=field_of(p, "train_sha256", str, where),
                      package_version=field_of(p, "package_version", str, where),
                      created=field_of(p, "created", str, where),
                      migrated_from=field_of(p, "migrated_from", lambda v: v if v is None
                                             else str(v), where))
    if _train_digest(state.arrays["train"]) != prov.train_sha256:
        raise ModelFormatError(f"{where}: its training descriptors do not match their sha256 "
                               f"({prov.train_sha256[:12]}…); the file is damaged: copy it "
                               "again or rebuild it")
    first = NBNNClassifier.from_state(state, where)
    return TrainedModel(_ensemble(first, arrays, meta, where), _spotter(arrays, meta, where),
                        prov)


def _ensemble(first: NBNNClassifier, arrays: Arrays, meta: dict[str, Any], where: str
              ) -> Recogniser:
    """The recogniser: ``first``, or with the ``ensemble`` section its ensemble (each
    member's training descriptors checked against their sha256)."""
    ens = meta.get("ensemble")  # absent or None: one classifier (every file before issue 26)
    if ens is None:
        return first
    w = f"{where}: ensemble"
    variants = field_of(ens, "variants", lambda v: [str(x) for x in v], w)
    states = field_of(ens, "members", list, w)
    digests = field_of(ens, "train_sha256", lambda v: [str(x) for x in v], w)
    if not len(variants) == len(states) + 1 == len(digests) + 1:
        raise ModelFormatError(f"{w}: {len(variants)} variants for {len(states) + 1} members; "
                               "the file is damaged: rebuild it with 'edge-app train'")
    members = [first]
    for i, (d, digest) in enumerate(zip(states, digests, strict=True), 1):
        st = RecogniserState.from_json(d, _section(arrays, f"ensemble.{i}."), f"{w} member {i}")
        if _train_digest(st.arrays["train"]) != digest:
            raise ModelFormatError(f"{w} member {i}: its training descriptors do not match "
                                   "their sha256; the file is damaged: copy it again or "
                                   "rebuild it")
        members.append(NBNNClassifier.from_state(st, f"{w} member {i}"))
    return EnsembleClassifier(members, variants)
