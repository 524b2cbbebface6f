"""Build the shipped everyday-action recogniser ``models/recogniser_everyday.npz``.

Trains the variant chosen by ``auto`` (leave-one-subject-out inside the training subjects,
``edge_app/recognition/selection.py``) on canonical15 skeletons of the everyday actions in KARD,
Florence3D and UTKinect-Action3D (labels mapped to one vocabulary below), holding out subject 10
of every dataset, with the decoding spotter's stream model (frame pools from UTKinect's
continuous recordings and from synthetic streams chained from every training subject's
segments, with MSR Action3D's non-everyday actions as background movement; decoder settings
validated inside the training subjects) and the proposal spotter's scorer; reports accuracy and
the continuous-stream figures on the held-out people, then registers the file in
``models/manifest.json`` with its sha256.

    python tools/build_recogniser.py [--shared ../shared/datasets] [--out FILE] [--no-proposals]
                                     [--no-stream] [--variant auto|VARIANT]

``--no-stream``: no stream model, so the model runs with the proposal spotter (what ships: the
stream model scored lower on the held-out person, see benchmarks/RESULTS.md).

Run it with edge-app installed (``pip install -e .``); it writes into the checkout's models/
(a file written elsewhere with ``--out`` is not registered).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

import models
from drivers.skeleton_dataset import Segment, load
from edge_app import __version__
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.msr_action3d import import_msr_action3d
from edge_app.datasets.utkinect import import_utkinect
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, confusion_matrix
from edge_app.recognition.selection import select_variant
from edge_app.recognition.variants import AUTO, make_classifier
from edge_app.spotting import DecodingSpotter, ProposalSpotter, Recording, train_spotting_model
from edge_app.spotting.stream_eval import read_frames, recordings, score
from edge_app.spotting.stream_training import (
    CHOSEN,
    from_recording,
    train_stream_model,
)
from edge_app.spotting.synthetic_streams import Piece
from edge_app.spotting.training import fit_model

ROOT = Path(__file__).resolve().parents[1]

NAME = "recogniser_everyday"
HELD_OUT = "10"
UTK_FPS = 7.5  # UTKinect's nominal rate (frame numbers step by 4 at 30 Hz)
# dataset label -> everyday label (None: not an everyday action for the robot; left out)
LABELS: dict[str, dict[str, str | None]] = {
    "KARD": {"drink": "drink", "phone_call": "phone_call", "sit_down": "sit_down",
             "stand_up": "stand_up", "walk": "walk", "bend": "bend", "hand_clap": "clap",
             "horizontal_arm_wave": "wave", "high_arm_wave": "wave", "two_hand_wave": "wave",
             "take_umbrella": "take_umbrella"},
    "Florence3D": {"drink": "drink", "answer_phone": "phone_call", "sit_down": "sit_down",
                   "stand_up": "stand_up", "clap": "clap", "wave": "wave",
                   "read_watch": "read_watch", "tight_lace": "tie_shoelace", "bow": "bend"},
    "UTKinect-Action3D": {"walk": "walk", "sitDown": "sit_down", "standUp": "stand_up",
                          "pickUp": "pick_up", "carry": "carry", "push": "push", "pull": "pull",
                          "waveHands": "wave", "clapHands": "clap"},
}
# MSR Action3D actions that are none of the everyday ones: background movement in the synthetic
# streams (hammer, hand catch, forward punch, high throw, draw x/tick/circle, side boxing,
# forward/side kick, tennis swing/serve, golf swing)
MSR_BACKGROUND = ("a03", "a04", "a05", "a06", "a07", "a08", "a09", "a12", "a14", "a15", "a17",
                  "a18", "a19")
# the decoding spotter's training: the settings chosen by validation inside UTKinect's
# cross-subject training subjects (CHOSEN; benchmarks/objects_streams.py, RESULTS.md), with the
# pools capped (random subsets of 3000 frames per class: ~45k rows, a search under 1 ms on one
# core, where all ~300k frames of the synthetic streams would take several) and the settings
# tuned on the real recordings plus 60 of the synthetic streams
STREAM = replace(CHOSEN, pools=replace(CHOSEN.pools, class_rows=3000, background_rows=3000,
                                       compress="random"), tune_synthetic=60)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=ROOT.parent / "shared" / "datasets")
    ap.add_argument("--out", type=Path, default=ROOT / "models" / f"{NAME}.npz")
    ap.add_argument("--no-proposals", action="store_true",
                    help="leave the proposal spotter's scorer out (its training takes most "
                         "of the build; the decoding spotter does not need it)")
    ap.add_argument("--no-stream", action="store_true",
                    help="leave the decoding spotter's stream model out (the model then runs "
                         "with the proposal spotter)")
    ap.add_argument("--variant", default=AUTO,
                    help="auto (default: chosen by leave-one-subject-out inside the training "
                         "subjects) or a variant name, e.g. nf+td+co/fcc0.5")
    args = ap.parse_args()
    if args.no_stream and args.no_proposals:
        raise SystemExit("build_recogniser: --no-stream and --no-proposals leave no spotter "
                         "model; drop one of them")
    t_start = time.perf_counter()
    data = load_inputs(args.shared)
    samples, identity, recs, rates = data.samples, data.identity, data.recordings, data.rates
    distractors = data.distractors
    train = [s for s in samples if s.subject.split(":")[1] != HELD_OUT]
    test = [s for s in samples if s.subject.split(":")[1] == HELD_OUT]
    # The proposal spotter: a background class from the unlabelled stretches of the training
    # subjects' continuous recordings (UTKinect), and its window scorer trained on them.
    train_recs = [r for r in recs if r.subject.split(":")[1] != HELD_OUT]
    if not args.no_stream:
        print(f"training the decoding spotter on {len(train_recs)} continuous recordings, "
              f"{len(train)} segments and {len(distractors)} background movements",
              file=sys.stderr)
    t_stream = time.perf_counter()
    streams = [from_recording(r, "canonical15") for r in train_recs]
    from_recs = {s.id for s in train if s.id.startswith("UTKinect-Action3D/")}
    stream_model, stream_report = (None, None) if args.no_stream else train_stream_model(
        train, streams, "canonical15", STREAM,
        isolated=[s for s in train if s.id not in from_recs], distractors=distractors)
    stream_s = time.perf_counter() - t_stream
    variant, selection = args.variant, None
    if variant == AUTO:
        print(f"auto: choosing the variant by leave-one-subject-out over "
              f"{len({s.subject for s in train})} training subjects", file=sys.stderr)
        selection = select_variant(train, "canonical15")
        variant = selection.variant
        print(f"auto: {variant} (inner {100 * selection.inner_accuracy:.1f}%, "
              f"{selection.seconds:.0f} s)", file=sys.stderr)
    make = partial(make_classifier, variant, "canonical15")
    fps_of = lambda s: rates[s.id.split("/")[0]]  # noqa: E731
    inner_f1: dict[str, float] = {}
    if args.no_proposals:
        model = fit_model(make, train, train_recs, fps_of, None, stream_model)
    else:
        print(f"training the proposal spotter on {len(train_recs)} continuous recordings",
              file=sys.stderr)
        model, inner_f1 = train_spotting_model(
            make, train, train_recs, fps_of, stream_model=stream_model,
            progress=lambda m: print(f"  {m}", file=sys.stderr))
    pred = model.predict([s.joints for s in test])  # no object cue: the movement alone
    truth = [s.label for s in test]
    acc = float(np.mean(pred == np.array(truth)))
    names = [str(d["key"]) for d in identity]
    per_ds = {n: float(np.mean([p == s.label for p, s in zip(pred, test, strict=True)
                                if s.id.startswith(n + "/")])) for n in names}
    labels = [str(c) for c in model.classes_]
    held_recs = [r for r in recs if r.subject.split(":")[1] == HELD_OUT]
    stream = None if args.no_stream else _held_out_stream(model, held_recs, "decoding")
    proposals = _held_out_stream(model, held_recs, "proposals") if not args.no_proposals \
        else None
    msr = {"key": "MSR Action3D", "role": "background movement in synthetic streams",
           "labels": list(MSR_BACKGROUND)}
    training = {"datasets": [*identity, msr],
                "held_out": f"subject {HELD_OUT} of every dataset",
                "n_train": len(train), "n_test": len(test),
                "train_counts": dict(sorted(Counter(s.label for s in train).items())),
                "held_out_accuracy": acc, "held_out_subjects": f"subject {HELD_OUT} of each",
                "proposal_inner_f1": inner_f1,
                "stream_training": stream_report.to_json() if stream_report else None,
                "held_out_stream": stream, "held_out_stream_proposals": proposals,
                "variant": args.variant, "chosen_variant": variant,
                **({"selection": selection.to_json()} if selection is not None else {})}
    model.save(args.out, training=training)
    build_s = time.perf_counter() - t_start
    print(f"build took {build_s:.0f} s (decoding spotter {stream_s:.0f} s)")
    if args.out.resolve().parent != (ROOT / "models").resolve():
        print(f"wrote {args.out} (outside models/: not registered in models/manifest.json)")
        _report(labels, acc, per_ds, truth, pred, stream, proposals)
        return 0

    models.register(NAME, {
        "file": args.out.name, "kind": "nbnn-recogniser", "format": "edge-app-nbnn/1",
        "joint_set": "canonical15", "variant": variant, "variant_option": args.variant,
        **({"selection": {"inner_accuracy": round(selection.inner_accuracy, 4),
                          "inner_subjects": len(selection.subjects),
                          "n_candidates": len(selection.scores),
                          "seconds": round(selection.seconds, 1)}}
           if selection is not None else {}),
        "classes": labels,
        "licence": "model: Apache-2.0 (this project). Trained on public research datasets "
                   "(KARD, Florence3D, UTKinect-Action3D); check their terms before commercial "
                   "use.",
        "provenance": "built by tools/build_recogniser.py from ../shared/datasets",
        "built_by": " ".join(["python tools/build_recogniser.py", *sys.argv[1:]]),
        "package_version": __version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "held_out_accuracy": round(acc, 4),
        "held_out_accuracy_per_dataset": {k: round(v, 4) for k, v in per_ds.items()},
        "n_train": len(train), "n_test": len(test),
        "held_out_stream": stream or proposals,
        "held_out_stream_spotter": "decoding" if stream else "proposals",
        **({"held_out_stream_proposals": proposals} if proposals and stream else {}),
    })
    _report(labels, acc, per_ds, truth, pred, stream, proposals)
    print(f"wrote {args.out} and its models/manifest.json entry")
    return 0


@dataclass(frozen=True)
class Inputs:
    """What the build trains on: the everyday samples of the three datasets (subjects as
    "DATASET:subject"), their datasets' identities, UTKinect's continuous recordings, each
    dataset's frame rate, and MSR Action3D's background movement."""

    samples: list[Sample]
    identity: list[dict[str, Any]]
    recordings: list[Recording]
    rates: dict[str, float]
    distractors: list[Piece]


def load_inputs(shared: Path) -> Inputs:
    """Import the datasets under ``shared`` (into a temporary folder) and map their labels."""
    samples: list[Sample] = []
    identity: list[dict[str, Any]] = []
    recs: list[Recording] = []
    rates: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, fn, src in (("KARD", import_kard, shared / "KARD"),
                              ("Florence3D", import_florence3d, shared / "Florence3D"),
                              ("UTKinect-Action3D", import_utkinect,
                               shared / "UTKinect-Action3D")):
            dest = Path(tmp) / name
            fn(src, dest, progress=False)
            got, _, ident = load_training_samples([dest], "canonical15",
                                                  prefix_subjects=False)
            rates[name] = float(json.loads((dest / "dataset.json").read_text())["fps"])
            kept = 0
            for s in got:
                label = LABELS[name].get(s.label)
                if label is None:
                    continue
                samples.append(replace(s, id=f"{name}/{s.id}", label=label,
                                       subject=f"{name}:{s.subject}"))
                kept += 1
            identity.append({**ident[0], "key": name, "path": f"../shared/datasets/{name}",
                             "n_used": kept, "label_map": LABELS[name]})
            recs += _recordings(dest, name)
        distractors = _msr_background(shared / "MSRAction3D", Path(tmp) / "MSR")
    return Inputs(samples, identity, recs, rates, distractors)


def _report(labels: list[str], acc: float, per_ds: dict[str, float], truth: list[str],
            pred: Any, stream: dict[str, float] | None,
            proposals: dict[str, float] | None) -> None:
    cm = confusion_matrix(truth, [str(p) for p in pred], labels)
    print(f"{NAME}: {len(labels)} classes, {len(truth)} held-out samples")
    print(f"held-out (subject {HELD_OUT}) accuracy {100 * acc:.1f}%; per dataset " +
          ", ".join(f"{k} {100 * v:.1f}%" for k, v in per_ds.items()))
    width = max(len(x) for x in labels)
    for lab, row in zip(labels, cm, strict=True):
        print(f"  {lab:>{width}} " + " ".join(f"{v:2d}" for v in row))
    for name, st in (("decoding", stream), ("proposal", proposals)):
        if st:
            print(f"held-out continuous recordings (UTKinect subject {HELD_OUT}, {name} "
                  f"spotter): F1@0.5 {st['f1']:.2f} (P {st['precision']:.2f}, R "
                  f"{st['recall']:.2f}), latency after the action's end {st['latency_s']:.2f} s")


def _recordings(root: Path, name: str) -> list[Recording]:
    """The continuous recordings of a dataset (UTKinect's), labels mapped to the everyday
    vocabulary (an action left out keeps its own name so it is never background)."""
    ds = load(root)
    subject = {s.id: s.subject for s in ds.sequences}
    out = []
    for rec_id, segs in (recordings(ds).items() if ds.segments else []):
        out.append(Recording(f"{name}:{subject[rec_id]}", read_frames(ds, rec_id),
                             [(LABELS[name].get(g.label) or g.label, g.start, g.end)
                              for g in segs]))
    return out


def _msr_background(src: Path, dest: Path) -> list[Piece]:
    """MSR Action3D's non-everyday actions (subjects other than the held-out one) in
    canonical15, as background movement."""
    import_msr_action3d(src, dest, progress=False)
    got, _, _ = load_training_samples([dest], "canonical15", prefix_subjects=False)
    return [Piece(s.joints, float(s.fps or 15.0)) for s in got
            if s.label in MSR_BACKGROUND and s.subject != HELD_OUT]


def _held_out_stream(model: Any, recs: list[Recording], spotter: str) -> dict[str, float]:
    """A spotter of the model on the held-out subject's continuous recordings."""
    results = []
    for r in recs:
        sp = DecodingSpotter(model) if spotter == "decoding" else ProposalSpotter(model)
        dets = [d for f in r.frames for d in sp.push(f)] + list(sp.finish())
        results.append((dets, [Segment(r.subject, lab, a, b) for lab, a, b in r.segments]))
    sc = score(results, UTK_FPS)
    return {"f1": round(sc.f1, 4), "precision": round(sc.precision, 4),
            "recall": round(sc.recall, 4), "latency_s": round(sc.latency_s, 3),
            "n_actions": sc.n_ground_truth, "n_detections": sc.n_detections}


if __name__ == "__main__":
    sys.exit(main())
