"""``edge-app train DATASET... --out MODEL``: fit a recogniser and write one model file that
``edge-app run --model`` uses as it is (with the durations its spotters need, and a stream
model for the decoding spotter or a proposal scorer when the data has continuous
recordings)."""

from __future__ import annotations

import argparse
import collections
import hashlib
import sys
from functools import partial
from typing import Any

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from drivers.skeleton_dataset import load
from edge_app.errors import UsageError
from edge_app.files import check_out_folder
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, describe_all, select_classes
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.selection import FRAMES, GRID, select_variant
from edge_app.recognition.variants import AUTO, VARIANTS, make_classifier
from edge_app.spotting import Recording, train_spotting_model
from edge_app.spotting.stream_eval import read_frames
from edge_app.spotting.stream_training import CHOSEN, from_recording, train_stream_model
from edge_app.spotting.training import fit_model


def add_common_model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--joints", default=None, metavar="SET",
                   help="joint set to work in: 'native' (the dataset's) or e.g. canonical15")
    p.add_argument("--n-components", type=int, default=128, help="PCA size (0: no PCA)")
    p.add_argument("--search", choices=("exact", "flann"), default="exact",
                   help="nearest-neighbour backend")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("train", help="train a recogniser on skeleton datasets",
                       description="Fit EigenJoints/NBNN on every labelled action of one or more "
                                   "skeleton-dataset/1 folders and write a single model file "
                                   "that 'edge-app run --model FILE' uses as it is.")
    p.add_argument("datasets", nargs="+", metavar="DATASET")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    p.add_argument("--variant", default=AUTO,
                   help=f"{AUTO} (default: chosen on the training data by leave-one-subject-out"
                        f" over its subjects) or one of {', '.join(VARIANTS)}, with /modifiers "
                        "(e.g. nf+td+co/fcc0.5/body/mirror)")
    p.add_argument("--classes", default="ALL", help="ALL, AS1/AS2/AS3 or label,label,...")
    p.add_argument("--exclude-subjects", default="", metavar="S,S",
                   help="subjects to hold out (e.g. for a later test)")
    p.add_argument("--spotter", choices=("auto", "decoding", "proposals", "voting"),
                   default="auto",
                   help="how the model spots actions in a stream: 'decoding' trains frame "
                        "pools and a stream decoder on the continuous recordings (sequences "
                        "with segments.csv), 'proposals' a window scorer on them (minutes), "
                        "'voting' needs none; auto (default): decoding when the data has "
                        "continuous recordings of two or more subjects, else voting")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_common_model_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    check_out_folder(args.out)  # before minutes of training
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
    quiet = args.no_progress or not sys.stderr.isatty()
    recs = _recordings(args.datasets, held, quiet) if args.spotter != "voting" else []
    subjects = {r.subject for r in recs}
    if args.spotter in ("decoding", "proposals") and len(subjects) < 2:
        raise UsageError(f"--spotter {args.spotter} needs continuous recordings (sequences with "
                         f"segments.csv) of two or more subjects; these datasets have "
                         f"{len(subjects)}: use --spotter voting")
    fps = _rates(samples)
    # a segment that cannot be described is named before minutes of selection and training
    describe_all(samples, make_classifier("eigenjoints", joint_set))
    variant, selection = args.variant, None
    if variant == AUTO:
        n_subjects = len({s.subject for s in samples})
        print(f"auto: choosing among {len(GRID) + len(FRAMES)} candidates by leave-one-subject-out"
              f" over {n_subjects} subjects ({len(samples)} segments)...", file=sys.stderr)
        selection = select_variant(samples, joint_set, n_components=args.n_components)
        variant = selection.variant
        print(f"auto: {variant} ({selection.note})" if selection.note else
              f"auto: {variant} (inner leave-one-subject-out {100 * selection.inner_accuracy:.1f}%"
              f" over {len(selection.subjects)} subjects, {len(selection.scores)} candidates, "
              f"{selection.seconds:.0f} s)")
    make = partial(make_classifier, variant, joint_set, n_components=args.n_components,
                   search=args.search)
    if len(subjects) >= 2 and args.spotter in ("auto", "decoding"):
        model, f1 = _train_decoding(make, samples, recs, joint_set,
                                    _continuous_ids(args.datasets), quiet)
        spotter = f"decoding (stream model trained on {len(recs)} continuous recordings of " \
                  f"{len(subjects)} subjects; inner F1@0.5 {f1:.3f})"
    elif len(subjects) >= 2 and args.spotter == "proposals":
        model, inner = _train_proposals(make, samples, recs, quiet)
        spotter = f"proposals (scorer trained on {len(recs)} continuous recordings of " \
                  f"{len(subjects)} subjects; inner F1 by threshold {inner})"
    else:
        model = _fit(make(), samples, fps, quiet)
        spotter = "voting (no continuous recordings of two subjects to train a stream spotter on)"
    ids = hashlib.sha256("\n".join(sorted(s.id for s in samples)).encode()).hexdigest()
    training = {"datasets": identity, "classes": name, "variant": args.variant,
                "chosen_variant": variant, "excluded_subjects": sorted(held),
                "n_segments": len(samples), "segment_ids_sha256": ids,
                "spotter": spotter.split(" ")[0]}
    if selection is not None:
        training["selection"] = selection.to_json()
    model.save(args.out, training=training)
    counts = collections.Counter(s.label for s in samples)
    print(f"trained {variant} on {len(samples)} segments, {len(counts)} classes, joint set "
          f"{joint_set} → {args.out}")
    print(f"spotter: {spotter}")
    print(f"use it: edge-app run --source URI --model {args.out}  (or edge-app --replay "
          f"CAPTURE with models.recogniser: {args.out} in the config)")
    return 0


def _held_out(subject: str, held: set[str]) -> bool:
    return subject in held or subject.split(":")[-1] in held


def _rates(samples: list[Sample]) -> list[float]:
    missing = sorted({s.id.split("/")[0] for s in samples if not s.fps})
    if missing:
        raise UsageError(f"samples {missing[:3]} have no frame rate; give the dataset an 'fps' "
                         "in its dataset.json")
    return [float(s.fps) for s in samples if s.fps]


def _fit(model: NBNNClassifier, samples: list[Sample], fps: list[float], quiet: bool
         ) -> NBNNClassifier:
    """Describe every segment (naming the one that cannot be), then fit."""
    cache: dict[str, npt.NDArray[np.float32]] = {}
    for s in tqdm(samples, disable=quiet, unit="segment", desc="describing"):
        describe_all([s], model, cache)  # names the sequence that cannot be described
    descs = describe_all(samples, model, cache)
    labels = [s.label for s in samples]
    lengths = [s.joints.shape[0] for s in samples]
    objects = [s.object for s in samples]
    if model.mirror:  # as fit() does: the left/right mirror images too
        descs += describe_all(samples, model, cache, mirrored=True)
        labels, lengths, objects, fps = labels * 2, lengths * 2, objects * 2, fps * 2
    return model.fit_descriptors(descs, labels, lengths=lengths, objects=objects, fps=fps)


def _train_proposals(make: Any, samples: list[Sample], recs: list[Recording], quiet: bool
                     ) -> tuple[NBNNClassifier, dict[str, float]]:
    n = len({r.subject for r in recs})
    with tqdm(total=n + 1, disable=quiet, unit="fold", desc="proposal scorer") as bar:
        def step(msg: str) -> None:
            bar.set_postfix_str(msg)
            bar.update(1)

        return train_spotting_model(make, samples, recs, lambda s: float(s.fps or 0.0),
                                    progress=step)


def _train_decoding(make: Any, samples: list[Sample], recs: list[Recording], joint_set: str,
                    continuous: set[str], quiet: bool) -> tuple[NBNNClassifier, float]:
    """The decoding spotter's stream model (settings validated inside the training subjects,
    ``stream_training.CHOSEN``), fitted into the model with its background class."""
    streams = [from_recording(r, joint_set, name=f"recording of {r.subject}") for r in recs]
    isolated = [s for s in samples if s.id.rpartition(":")[0] not in continuous]
    with tqdm(total=None, disable=quiet, unit="step", desc="stream model") as bar:
        def step(msg: str) -> None:
            bar.set_postfix_str(msg)
            bar.update(1)

        stream_model, report = train_stream_model(samples, streams, joint_set, CHOSEN,
                                                  isolated=isolated, progress=step)
    model = fit_model(make, samples, recs, lambda s: float(s.fps or 0.0), None, stream_model)
    return model, float(report.inner.get("real", {}).get("f1", float("nan")))


def _continuous_ids(roots: list[str]) -> set[str]:
    """The ids of the continuous recordings, as load_training_samples prefixes them (their
    segments' sample ids are ``RECORDING:START-END``)."""
    prefix = len(roots) > 1
    out = set()
    for root in roots:
        ds = load(root)
        out |= {f"{ds.name}/{s.id}" if prefix else s.id for s in ds.sequences if not s.label}
    return out


def _recordings(roots: list[str], held: set[str], quiet: bool) -> list[Recording]:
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
        for rec_id, segs in tqdm(recs.items(), disable=quiet or not recs, unit="recording",
                                 desc=f"reading {ds.name}"):
            who = f"{ds.name}:{subject[rec_id]}" if prefix else subject[rec_id]
            if not _held_out(who, held):
                out.append(Recording(who, read_frames(ds, rec_id), segs))
    return out
