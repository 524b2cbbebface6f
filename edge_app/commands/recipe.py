"""A training recipe (``edge-app train --recipe FILE``): the raw datasets, their label maps, the
joint set, variant, spotter and held-out subjects; :func:`load_inputs` imports the datasets.
``models/recipes/recogniser_everyday.yaml`` is the shipped model's."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from drivers.skeleton_dataset import load
from edge_app import datasets
from edge_app.datasets import IMPORTERS
from edge_app.errors import UsageError
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample
from edge_app.spotting.recordings import Recording
from edge_app.spotting.stream_eval import read_frames, recordings
from edge_app.spotting.synthetic_streams import Piece

RECIPE_FORMAT = "edge-app-recipe/1"
KEYS = {"format", "name", "root", "joint_set", "variant", "held_out_subjects", "datasets",
        "background", "spotter", "augment_camera_path"}


@dataclass(frozen=True)
class DatasetRecipe:
    """One dataset: ``key`` (the model's name for it), ``importer`` (a format), ``source`` (under
    the root), ``labels`` (dataset label → the model's; others left out)."""

    key: str
    importer: str
    source: str
    labels: dict[str, str]


@dataclass(frozen=True)
class Recipe:
    """A whole recipe; ``text``: the file as read (kept in the model's provenance)."""

    name: str
    root: Path
    joint_set: str
    variant: str
    held_out: tuple[str, ...]
    datasets: tuple[DatasetRecipe, ...]
    background: DatasetRecipe | None
    spotter: str
    spotter_settings: dict[str, Any]
    text: dict[str, Any]
    augment_camera_path: bool = False  # the recogniser also on camera-path copies


def _need(d: dict[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in d or not isinstance(d[key], kind):
        raise UsageError(f"{where}: '{key}' must be {kind.__name__}, got {d.get(key)!r}; see "
                         "models/recipes/recogniser_everyday.yaml")
    return d[key]


def _dataset(d: Any, where: str, labels_kind: type = dict) -> DatasetRecipe:
    if not isinstance(d, dict):
        raise UsageError(f"{where}: expected a mapping, got {d!r}")
    importer = _need(d, "importer", str, where).replace("_", "-")  # msr_action3d: msr-action3d
    if importer not in IMPORTERS:
        raise UsageError(f"{where}: importer {importer!r}; allowed: {', '.join(IMPORTERS)}")
    labels = _need(d, "labels", labels_kind, where)
    return DatasetRecipe(_need(d, "key", str, where), importer, _need(d, "source", str, where),
                         {str(k): str(v) for k, v in labels.items()} if isinstance(labels, dict)
                         else {str(v): str(v) for v in labels})


def read_recipe(path: str | os.PathLike[str]) -> Recipe:
    """Read and validate a recipe file; every problem names the key and the example."""
    p = Path(path)
    try:
        d = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise UsageError(f"--recipe {p}: cannot be read ({exc}); see "
                         "models/recipes/recogniser_everyday.yaml") from None
    where = f"recipe {p}"
    if not isinstance(d, dict) or d.get("format") != RECIPE_FORMAT:
        raise UsageError(f"{where}: 'format' must be {RECIPE_FORMAT!r}")
    unknown = sorted(set(d) - KEYS)
    if unknown:
        raise UsageError(f"{where}: unknown keys {unknown}; allowed: {', '.join(sorted(KEYS))}")
    shared = os.environ.get("EDGE_APP_SHARED_DATASETS")
    root = Path(shared) if shared else (p.parent / _need(d, "root", str, where)).resolve()
    spot = _need(d, "spotter", dict, where)
    bg = d.get("background")
    background = None if bg is None else _dataset(bg, f"{where}: background", list)
    return Recipe(_need(d, "name", str, where), root, _need(d, "joint_set", str, where),
                  _need(d, "variant", str, where),
                  tuple(str(s) for s in _need(d, "held_out_subjects", list, where)),
                  tuple(_dataset(x, f"{where}: datasets[{i}]")
                        for i, x in enumerate(_need(d, "datasets", list, where))),
                  background, _need(spot, "kind", str, f"{where}: spotter"),
                  dict(spot.get("settings") or {}), d,
                  _flag(d, "augment_camera_path", where))


def _flag(d: dict[str, Any], key: str, where: str) -> bool:
    if key in d and not isinstance(d[key], bool):
        raise UsageError(f"{where}: '{key}' must be true or false, got {d[key]!r}")
    return bool(d.get(key, False))


@dataclass(frozen=True)
class Inputs:
    """What a recipe trains on (subjects "KEY:subject"; an unmapped action in a recording keeps
    its name: it is never background)."""

    samples: list[Sample]
    identity: list[dict[str, Any]]
    recordings: list[Recording]
    rates: dict[str, float]
    distractors: list[Piece]


def load_inputs(recipe: Recipe, tmp: Path, progress: Callable[[str], None]) -> Inputs:
    """Import the recipe's datasets into ``tmp`` and read them."""
    samples: list[Sample] = []
    identity: list[dict[str, Any]] = []
    recs: list[Recording] = []
    rates: dict[str, float] = {}
    for d in recipe.datasets:
        progress(f"importing {d.key}")
        dest = _import(recipe, d, tmp)
        got, _, ident = load_training_samples([dest], recipe.joint_set, prefix_subjects=False)
        rates[d.key] = float(json.loads((dest / "dataset.json").read_text())["fps"])
        kept = [replace(s, id=f"{d.key}/{s.id}", label=d.labels[s.label],
                        subject=f"{d.key}:{s.subject}") for s in got if s.label in d.labels]
        samples += kept
        identity.append({**ident[0], "key": d.key, "path": str(recipe.root / d.source),
                         "n_used": len(kept), "label_map": d.labels})
        recs += _recordings(dest, d)
    distractors: list[Piece] = []
    if recipe.background is not None:
        progress(f"importing {recipe.background.key} (background movement)")
        dest = _import(recipe, recipe.background, tmp)
        got, _, _ = load_training_samples([dest], recipe.joint_set, prefix_subjects=False)
        distractors = [Piece(s.joints, float(s.fps or 15.0)) for s in got
                       if s.label in recipe.background.labels
                       and s.subject not in recipe.held_out]
    return Inputs(samples, identity, recs, rates, distractors)


def _import(recipe: Recipe, d: DatasetRecipe, tmp: Path) -> Path:
    src = recipe.root / d.source
    if not src.exists():
        raise UsageError(f"recipe {recipe.name}: dataset {d.key} not found at {src}; stage it "
                         "there or set EDGE_APP_SHARED_DATASETS to the folder that holds it")
    dest = tmp / d.key.replace(" ", "_")
    datasets.importer(d.importer)(src, dest, progress=False)
    return dest


def _recordings(root: Path, d: DatasetRecipe) -> list[Recording]:
    ds = load(root)
    if not ds.segments:
        return []
    subject = {s.id: s.subject for s in ds.sequences}
    return [Recording(f"{d.key}:{subject[rec_id]}", read_frames(ds, rec_id),
                      [(d.labels.get(g.label) or g.label, g.start, g.end) for g in segs])
            for rec_id, segs in recordings(ds).items()]


def held_out(subject: str, recipe: Recipe) -> bool:
    """Whether a "KEY:subject" is one the recipe holds out."""
    return subject.split(":")[-1] in recipe.held_out


def stepper(bar: Any) -> Callable[[str], None]:
    """A progress callback for a trainer: each message moves the stage's bar on."""
    def step(msg: str) -> None:
        bar.set_postfix_str(msg)
        bar.update(1)

    return step
