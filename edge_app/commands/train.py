"""``edge-app train DATASET... --out MODEL`` or ``edge-app train --recipe FILE --out MODEL``:
fit a recogniser and its spotter's model part and write one model file
(``edge_app.modelfile``) that ``edge-app run --model`` uses as it is.

The spotter is trained by its registry entry (``edge_app.spotting.registry``); ``--spotter
auto`` (the default) is the decoding spotter, trained on the continuous recordings when the
data has them (two or more subjects), else on synthetic streams chained from the segments
(frame voting, which such models got before, was retired: issue 24 item 1). A recipe
(``commands.recipe``) names raw datasets, label maps, the held-out subjects and the spotter's
settings; the shipped model is built from
``models/recipes/recogniser_everyday.yaml``, and a model written into ``models/`` is registered
in its manifest with the held-out figures and the recipe."""

from __future__ import annotations

import argparse
import collections
import hashlib
from functools import partial
from typing import Any

from drivers.skeleton_dataset import load
from edge_app import progress
from edge_app.commands.recipe import stepper
from edge_app.errors import UsageError
from edge_app.files import check_out_folder
from edge_app.modelfile import SpotterPart, save
from edge_app.parallel import Engine, add_engine_options, engine_options
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.ensemble import make_recogniser
from edge_app.recognition.evaluation import Sample, describe_all, select_classes
from edge_app.recognition.selection import FRAMES, GRID, select_variant
from edge_app.recognition.variants import AUTO, VARIANTS, make_classifier
from edge_app.spotting.interface import SpottingError
from edge_app.spotting.recordings import Recording, fit_model
from edge_app.spotting.registry import DEFAULT, SPOTTERS, spotter_kind
from edge_app.spotting.stream_eval import read_frames


def add_common_model_options(p: argparse.ArgumentParser) -> None:
    """The options ``train`` shares with the evaluation commands."""
    p.add_argument("--joints", default=None, metavar="SET",
                   help="joint set to work in: 'native' (the dataset's) or e.g. canonical15")
    p.add_argument("--n-components", type=int, default=128, help="PCA size (0: no PCA)")
    p.add_argument("--search", choices=("exact",), default="exact",
                   help="nearest-neighbour search: exact (FLANN was retired, issue 24: slower "
                        "than exact search at every size the models use)")
    p.add_argument("--augment-views", type=int, default=0, metavar="N",
                   help="also train on N copies of each training segment seen from a robot's "
                        "camera drawn for it (0.8-1.5 m high, pitched 0-35°, rolled ±5°; "
                        "edge_app/recognition/viewpoint.py); default 0 (none)")


def add_parser(sub: Any) -> None:
    """The ``train`` subcommand."""
    p = sub.add_parser("train", help="train a recogniser on skeleton datasets",
                       description="Fit EigenJoints/NBNN on every labelled action of one or more "
                                   "skeleton-dataset/1 folders (or the datasets of a --recipe) "
                                   "and write a single model file that 'edge-app run --model "
                                   "FILE' uses as it is.")
    p.add_argument("datasets", nargs="*", metavar="DATASET")
    p.add_argument("--recipe", metavar="FILE", default=None,
                   help="build from a recipe (raw datasets, label maps, held-out subjects, "
                        "spotter settings), e.g. models/recipes/recogniser_everyday.yaml")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    p.add_argument("--variant", default=AUTO,
                   help=f"{AUTO} (default: chosen on the training data by leave-one-subject-out"
                        f" over its subjects) or one of {', '.join(VARIANTS)}, with /modifiers "
                        "(e.g. nf+td+co/fcc0.5/body/mirror)")
    p.add_argument("--classes", default="ALL", help="ALL, AS1/AS2/AS3 or label,label,...")
    p.add_argument("--exclude-subjects", default="", metavar="S,S",
                   help="subjects to hold out (e.g. for a later test)")
    p.add_argument("--spotter", type=_spotter_name, default="auto",
                   metavar="{" + ",".join(("auto", *SPOTTERS)) + "}",
                   help="the spotter whose model part is trained: 'decoding' (frame pools and "
                        "a stream decoder, from the continuous recordings — sequences with "
                        "segments.csv — of two or more subjects, else from synthetic streams "
                        "chained from the segments: slower); auto (default): decoding")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.add_argument("--augment-camera-path", action="store_true",
                   help="also train the recogniser on each training segment as the robot's "
                        "camera path makes it (MoveNet keypoints, 2D error, depth lifting; "
                        "edge-app dataset camera-path): for Kinect-skeleton data used on a "
                        "robot's RGB-D camera; the spotter trains on the segments as they are")
    add_common_model_options(p)
    add_engine_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Train and write the model; 0 on success."""
    check_out_folder(args.out)  # before minutes of training
    if args.recipe is not None:
        if args.datasets:
            raise UsageError(f"--recipe {args.recipe} names its datasets; drop "
                             f"{' '.join(args.datasets)} (or drop --recipe)")
        if args.augment_views or args.augment_camera_path:
            flag = ("--augment-camera-path" if args.augment_camera_path
                    else f"--augment-views {args.augment_views}")
            raise UsageError(f"{flag} applies to training on DATASET folders; a --recipe "
                             "names its own settings")
        from edge_app.commands.train_recipe import run_recipe

        return run_recipe(args)
    if not args.datasets:
        raise UsageError("give one or more DATASET folders, or --recipe FILE")
    return _run_datasets(args)


def _run_datasets(args: argparse.Namespace) -> int:
    show = not args.no_progress
    progress.stage("train: reading the datasets", show)
    samples, joint_set, identity = load_training_samples(args.datasets,
                                                         args.joints or "canonical15")
    if joint_set.startswith("custom"):  # a dataset's own subset of joints (drivers.joints)
        raise UsageError(f"--joints {args.joints}: the dataset's joints are a custom set, which "
                         "a model cannot name; train with --joints canonical15 (the default)")
    name, samples = select_classes(samples, args.classes)
    held = {s.strip() for s in args.exclude_subjects.split(",") if s.strip()}
    samples = [s for s in samples if not _held_out(s.subject, held)]
    if not samples:
        raise UsageError(f"--exclude-subjects {args.exclude_subjects}: no training segment "
                         "left; hold out fewer subjects")
    recs = _recordings(args.datasets, held, show)
    if len({r.subject for r in recs}) < 2:
        recs = []  # one subject's recordings cannot validate: synthetic streams instead
    fps = _rates(samples)
    progress.stage(f"train: describing {len(samples)} segments", show)
    describe_all(samples, make_classifier("eigenjoints", joint_set))  # names a bad segment
    kind = spotter_kind(_spotter_choice(args.spotter))
    segments, samples, augmented = samples, *_camera_copies(args, samples, joint_set, show)
    with Engine(engine_options(args), show) as engine:
        variant, selection = _variant(args, samples, joint_set, show, engine)
        with progress.bar(None, f"train: {kind.name} spotter", "step", show) as bar:
            part, summary = kind.train(segments, recs, joint_set, stepper(bar), engine=engine)
    members = selection.members if selection is not None and selection.members else (variant,)
    make = partial(make_recogniser, members, joint_set, n_components=args.n_components,
                   search=args.search, augment_views=args.augment_views)
    progress.stage(f"train: fitting the recogniser ({' | '.join(members)})", show)
    model = fit_model(make, samples, recs, lambda s: float(s.fps or fps[0]))
    ids = hashlib.sha256("\n".join(sorted(s.id for s in segments)).encode()).hexdigest()
    training = {"datasets": identity, "classes": name, "variant": args.variant,
                "chosen_variant": variant, "members": list(members),
                "excluded_subjects": sorted(held),
                "n_segments": len(segments), "segment_ids_sha256": ids, "spotter": kind.name,
                "spotter_training": {k: v for k, v in summary.items() if k != "report"}}
    if augmented is not None:
        training["augment_camera_path"] = augmented
    if selection is not None:
        training["selection"] = selection.to_json()
    save(args.out, model, SpotterPart(kind.name, kind.version, part), training=training,
         samples=segments)
    counts = collections.Counter(s.label for s in segments)
    copies = "" if augmented is None else f" (+{augmented['copies']} camera-path copies)"
    print(f"trained {variant} on {len(segments)} segments{copies}, {len(counts)} classes, "
          f"joint set {joint_set} → {args.out}")
    f1 = summary.get("inner_f1")
    print(f"spotter: {kind.name} (trained on {summary['trained_on']}"
          + ("" if f1 is None else f"; inner F1@0.5 {f1:.3f}") + ")")
    print(f"use it: edge-app run --source URI --model {args.out}  (or edge-app --replay "
          f"CAPTURE with models.recogniser: {args.out} in the config)")
    return 0


def _camera_copies(args: argparse.Namespace, samples: list[Sample], joint_set: str,
                   show: bool) -> tuple[list[Sample], dict[str, int] | None]:
    """The recogniser's training segments: ``samples`` and, with --augment-camera-path, their
    camera-path copies; and what the model file records of those."""
    if not args.augment_camera_path:
        return samples, None
    from edge_app.commands.camera_copies import camera_path_copies

    copies, lost = camera_path_copies(samples, joint_set, show=show)
    return samples + copies, {"copies": len(copies), "lost": lost, "seed": 0}


def _spotter_name(name: str) -> str:
    """``--spotter``: auto or a registered spotter (a retired one refused, with the remedy)."""
    if name != "auto":
        try:
            spotter_kind(name)
        except SpottingError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return name


def _spotter_choice(choice: str) -> str:
    """``--spotter``; auto: decoding (on the continuous recordings of two or more subjects —
    the caller keeps them only then — else on synthetic streams)."""
    return DEFAULT if choice == "auto" else choice


def _variant(args: argparse.Namespace, samples: list[Sample], joint_set: str, show: bool,
             engine: Engine) -> tuple[str, Any]:
    """The variant to train: ``--variant``, or with auto the one leave-one-subject-out
    over the training subjects chooses (and that selection; its cells run on ``engine``)."""
    if args.variant != AUTO:
        return str(args.variant), None
    n_subjects = len({s.subject for s in samples})
    progress.stage(f"train: auto: choosing among {len(GRID) + len(FRAMES)} candidates by "
                   f"leave-one-subject-out over {n_subjects} subjects ({len(samples)} "
                   "segments)", show)
    selection = select_variant(samples, joint_set, n_components=args.n_components,
                               engine=engine)
    print(f"auto: {selection.variant} ({selection.note})" if selection.note else
          f"auto: {selection.variant} (inner leave-one-subject-out "
          f"{100 * selection.inner_accuracy:.1f}% over {len(selection.subjects)} subjects, "
          f"{len(selection.scores)} candidates, {selection.seconds:.0f} s)")
    return selection.variant, selection


def _held_out(subject: str, held: set[str]) -> bool:
    return subject in held or subject.split(":")[-1] in held


def _rates(samples: list[Sample]) -> list[float]:
    missing = sorted({s.id.split("/")[0] for s in samples if not s.fps})
    if missing:
        raise UsageError(f"samples {missing[:3]} have no frame rate; give the dataset an 'fps' "
                         "in its dataset.json")
    return [float(s.fps) for s in samples if s.fps]


def _recordings(roots: list[str], held: set[str], show: bool) -> list[Recording]:
    """The continuous recordings (sequences with segments.csv) of the datasets, with their
    subjects named as load_training_samples names them."""
    out: list[Recording] = []
    prefix = len(roots) > 1
    for root in roots:
        ds = load(root)
        subject = {s.id: s.subject for s in ds.sequences}
        continuous = {s.id for s in ds.sequences if not s.label}
        recs: dict[str, list[tuple[str, int, int]]] = {}
        for g in ds.segments:
            if g.id in continuous:
                recs.setdefault(g.id, []).append((g.label, g.start, g.end))
        for rec_id, segs in progress.track(recs.items(), len(recs), f"train: reading "
                                           f"{ds.name}", "recording", show and bool(recs)):
            who = f"{ds.name}:{subject[rec_id]}" if prefix else subject[rec_id]
            if not _held_out(who, held):
                out.append(Recording(who, read_frames(ds, rec_id), segs))
    return out

