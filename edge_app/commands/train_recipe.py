"""``edge-app train --recipe FILE --out MODEL``: import, train the spotter part, choose the
variant, fit, measure on the held-out subjects, write (a file in ``models/``: registered)."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
import tempfile
from collections import Counter
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from drivers.skeleton_dataset import Segment
from edge_app import __version__, progress
from edge_app.commands.camera_copies import camera_path_copies
from edge_app.commands.recipe import (
    Inputs,
    Recipe,
    held_out,
    load_inputs,
    read_recipe,
    stepper,
)
from edge_app.modelfile import MODEL_FORMAT, SpotterPart, save
from edge_app.parallel import Engine, engine_options
from edge_app.recognition.ensemble import Recogniser, make_recogniser
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.selection import select_variant
from edge_app.recognition.variants import AUTO
from edge_app.spotting.recordings import Recording, fit_model
from edge_app.spotting.registry import SpotterKind, spotter_kind
from edge_app.spotting.stream_eval import score


def run_recipe(args: argparse.Namespace) -> int:
    """Build, measure, write (and register) the recipe's model; 0 on success."""
    show = not args.no_progress
    recipe = read_recipe(args.recipe)
    kind = spotter_kind(recipe.spotter)
    with tempfile.TemporaryDirectory() as tmp, \
            progress.bar(None, "train: importing", "dataset", show) as bar:
        data = load_inputs(recipe, Path(tmp), stepper(bar))
    train = [s for s in data.samples if not held_out(s.subject, recipe)]
    test = [s for s in data.samples if held_out(s.subject, recipe)]
    train_recs = [r for r in data.recordings if not held_out(r.subject, recipe)]
    with_recs = {r.subject.split(":")[0] for r in data.recordings}
    progress.stage(f"train: {kind.name} spotter on {len(train_recs)} continuous recordings, "
                   f"{len(train)} segments, {len(data.distractors)} background movements",
                   show)
    with Engine(engine_options(args), show) as engine:
        with progress.bar(None, f"train: {kind.name} spotter", "step", show) as bar:
            part, summary = kind.train(
                train, train_recs, recipe.joint_set, stepper(bar),
                settings=recipe.spotter_settings, distractors=data.distractors,
                isolated=[s for s in train if s.id.split("/")[0] not in with_recs],
                engine=engine)
        fitted = train + (_copies(train, recipe, "training", show)
                          if recipe.augment_camera_path else [])
        variant, selection = recipe.variant, None
        if variant == AUTO:
            progress.stage(f"train: auto: choosing the variant by leave-one-subject-out over "
                           f"{len({s.subject for s in train})} training subjects", show)
            selection = select_variant(fitted, recipe.joint_set, engine=engine)
            variant = selection.variant
    members = selection.members if selection is not None and selection.members else (variant,)
    progress.stage(f"train: fitting the recogniser ({' | '.join(members)})", show)
    fps_of = lambda s: data.rates[s.id.split("/")[0]]  # noqa: E731
    model = fit_model(partial(make_recogniser, members, recipe.joint_set), fitted, train_recs,
                      fps_of)
    progress.stage(f"train: measuring on the held-out subjects ({len(test)} segments)", show)
    figures = held_out_figures(model, kind, part, test, data, recipe)
    figures["held_out_camera_path"] = camera_path_figures(
        model, _copies(test, recipe, "held-out", show), len(test))
    training = {"datasets": data.identity, "held_out_subjects": list(recipe.held_out),
                "n_train": len(train), "n_test": len(test),
                "augment_camera_path": recipe.augment_camera_path,
                "n_fitted": len(fitted),
                "train_counts": dict(sorted(Counter(s.label for s in train).items())),
                "spotter_training": summary, "variant": recipe.variant,
                "chosen_variant": variant, "members": list(members), **figures,
                **({"selection": selection.to_json()} if selection is not None else {})}
    out = save(args.out, model, SpotterPart(kind.name, kind.version, part),
               training=training, recipe=recipe.text, samples=train)
    _report(figures, recipe)
    if out.resolve().parent == Path(str(_models_folder())).resolve():
        _register(recipe, args, out, model, variant, selection, figures, len(train), len(test))
        print(f"wrote {out} and its models/manifest.json entry")
    else:
        print(f"wrote {out} (outside models/: not registered in models/manifest.json)")
    return 0


def held_out_figures(model: Recogniser, kind: SpotterKind, part: Any, test: list[Sample],
                     data: Inputs, recipe: Recipe) -> dict[str, Any]:
    """Held-out accuracy (no object cue; per dataset) and the spotter's F1@0.5 on recordings."""
    pred = model.predict([s.joints for s in test])
    acc = float(np.mean(pred == np.array([s.label for s in test])))
    per_ds = {d.key: round(float(np.mean([p == s.label for p, s in zip(pred, test, strict=True)
                                          if s.id.startswith(d.key + "/")])), 4)
              for d in recipe.datasets}
    recs = [r for r in data.recordings if held_out(r.subject, recipe)]
    stream = _stream_figures(model, kind, part, recs, data) if recs else None
    return {"held_out_accuracy": round(acc, 4), "held_out_accuracy_per_dataset": per_ds,
            "held_out_stream": stream, "held_out_stream_spotter": kind.name}


def _copies(samples: list[Sample], recipe: Recipe, which: str, show: bool) -> list[Sample]:
    progress.stage(f"train: camera-path copies of the {len(samples)} {which} segments", show)
    return camera_path_copies(samples, recipe.joint_set, show=show)[0]


def camera_path_figures(model: Recogniser, copies: list[Sample], n_test: int
                        ) -> dict[str, Any]:
    """Held-out accuracy on the test segments' camera-path copies; one the path lost a joint of
    in every frame counts as wrong (the runtime reports no action for it)."""
    pred = model.predict([s.joints for s in copies]) if copies else np.array([])
    hits = int(np.sum(pred == np.array([s.label for s in copies])))
    return {"accuracy": round(hits / max(1, n_test), 4), "n_test": n_test,
            "n_describable": len(copies)}


def _stream_figures(model: Recogniser, kind: SpotterKind, part: Any,
                    recs: list[Recording], data: Inputs) -> dict[str, float]:
    results = []
    for r in recs:
        sp = kind.make(model, part, None)
        dets = [d for f in r.frames for d in sp.push(f)] + list(sp.finish())
        results.append((dets, [Segment(r.subject, lab, a, b) for lab, a, b in r.segments]))
    sc = score(results, data.rates[recs[0].subject.split(":")[0]])
    return {"f1": round(sc.f1, 4), "precision": round(sc.precision, 4),
            "recall": round(sc.recall, 4), "latency_s": round(sc.latency_s, 3),
            "n_actions": sc.n_ground_truth, "n_detections": sc.n_detections}


def _report(figures: dict[str, Any], recipe: Recipe) -> None:
    print(f"{recipe.name}: held-out (subjects {', '.join(recipe.held_out)}) accuracy "
          f"{100 * figures['held_out_accuracy']:.1f}%; per dataset " +
          ", ".join(f"{k} {100 * v:.1f}%"
                    for k, v in figures["held_out_accuracy_per_dataset"].items()))
    cam = figures["held_out_camera_path"]
    print(f"held-out camera-path copies: {100 * cam['accuracy']:.1f}% "
          f"({cam['n_describable']} of {cam['n_test']} describable)")
    st = figures["held_out_stream"]
    if st:
        print(f"held-out continuous recordings ({figures['held_out_stream_spotter']} spotter): "
              f"F1@0.5 {st['f1']:.2f} (P {st['precision']:.2f}, R {st['recall']:.2f}), "
              f"latency after the action's end {st['latency_s']:.2f} s")


def _models_folder() -> Path:
    import models

    return models.folder()


def _register(recipe: Recipe, args: argparse.Namespace, out: Path, model: Recogniser,
              variant: str, selection: Any, figures: dict[str, Any], n_train: int,
              n_test: int) -> None:
    import models

    models.register(recipe.name, {
        "file": out.name, "kind": "nbnn-recogniser", "format": MODEL_FORMAT,
        "joint_set": recipe.joint_set, "variant": variant, "variant_option": recipe.variant,
        **({"selection": {"inner_accuracy": round(selection.inner_accuracy, 4),
                          "inner_subjects": len(selection.subjects),
                          "n_candidates": len(selection.scores),
                          "seconds": round(selection.seconds, 1)}}
           if selection is not None else {}),
        "classes": [str(c) for c in model.classes_],
        "licence": "model: Apache-2.0 (this project). Trained on public research datasets "
                   f"({', '.join(d.key for d in recipe.datasets)}); check their terms before "
                   "commercial use.",
        "provenance": f"built by edge-app train --recipe {args.recipe}",
        "built_by": " ".join(["edge-app", *sys.argv[1:]]),
        "recipe": recipe.text,
        "package_version": __version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "n_train": n_train, "n_test": n_test, **figures,
    })
