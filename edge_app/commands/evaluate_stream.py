"""``edge-app evaluate-stream DATASET``: action spotting on continuous recordings, scored with
the PKU-MMD definitions (F1 at temporal IoU 0.5, latency after each action's end)."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

from drivers.skeleton_dataset import Segment, SkeletonDataset, load
from edge_app import progress
from edge_app.errors import UsageError
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, splits
from edge_app.recognition.variants import make_classifier, variant_config
from edge_app.spotting import (
    ProposalSpotter,
    Recording,
    RollingWindowSpotter,
    VotingSpotter,
    train_spotting_model,
)
from edge_app.spotting.decoder import decode
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.stream_eval import (
    Spotter,
    read_frames,
    recordings,
    score,
    spot_recording,
)
from edge_app.spotting.stream_training import (
    CHOSEN,
    DescriptorCache,
    LabelledStream,
    from_joints,
    train_stream_model,
)
from edge_app.spotting.training import simulate, windows_of

SPOTTERS = ("decoding", "proposals", "voting", "windows")
WAITS = (0.25, 0.5, 1.0)  # --json: F1 at each of these waits as well (keys "0.25", "0.5", "1.0")
Results = list[tuple[list[SpottedAction], list[Segment]]]


def add_parser(sub: Any) -> None:
    p = sub.add_parser("evaluate-stream", help="evaluate action spotting on continuous streams",
                       description="Train on the labelled segments of the training subjects, "
                                   "stream every test recording through the spotter and match "
                                   "its detections to the ground truth (PKU-MMD).")
    p.add_argument("dataset", metavar="DATASET")
    p.add_argument("--protocol", choices=("cross-subject", "loso"), default="cross-subject")
    p.add_argument("--train-subjects", metavar="1,3,5,7,9")
    p.add_argument("--test-subjects", metavar="2,4",
                   help="cross-subject: the subjects whose recordings are tested (default: "
                        "every subject that does not train)")
    p.add_argument("--variant", default="best")
    p.add_argument("--iou", type=float, default=0.5, help="IoU threshold θ (default 0.5)")
    p.add_argument("--min-confidence", type=float, default=None,
                   help="rejection threshold of the spotter (default: the spotter's)")
    p.add_argument("--stride", type=float, default=None,
                   help="seconds between windows (default 0.25 for proposals, 0.5 otherwise)")
    p.add_argument("--spotter", choices=SPOTTERS, default="decoding",
                   help="decoding: the stream decoded from per-frame scores (default); "
                        "proposals: scored multi-scale windows trained on the training "
                        "subjects' recordings; voting: frame voting; windows: merged windows")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="seconds after an action's end before it is final (decoding: the "
                        f"decoder's lag, default {CHOSEN.lag_s}; proposals: after a "
                        "candidate's end, default 1.0)")
    p.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="decoding: synthetic streams chained per training subject from its "
                        "labelled segments (default: the validated setting)")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(handler=run)


def _check(args: argparse.Namespace) -> None:
    if args.wait is not None and args.wait < 0:
        raise UsageError(f"--wait {args.wait}: must be ≥ 0 seconds")
    if args.synthetic is not None and (args.synthetic < 0 or args.spotter != "decoding"):
        raise UsageError(f"--synthetic {args.synthetic}: a count ≥ 0, for --spotter decoding")
    if args.test_subjects and args.protocol != "cross-subject":
        raise UsageError("--test-subjects is for --protocol cross-subject")


def run(args: argparse.Namespace) -> int:
    _check(args)
    variant_config(args.variant)
    t0 = time.perf_counter()
    ds = load(args.dataset)
    recs = recordings(ds)
    samples, joint_set, identity = load_training_samples([args.dataset], "native")
    folds = splits(samples, args.protocol, args.train_subjects)
    subject_of = {s.id: s.subject for s in ds.sequences}
    tested = _test_subjects(args.test_subjects)
    bar = progress.bar(sum(1 for r in recs if tested is None or _n(subject_of[r]) in tested),
                       "evaluate-stream", "recording", not args.no_progress)
    if args.stride is None:
        args.stride = 0.25 if args.spotter == "proposals" else 0.5
    opts: dict[str, Any] = {"variant": args.variant, "iou": args.iou, "spotter": args.spotter}
    at_wait: dict[str, Results] = {str(w): [] for w in WAITS}
    results: Results = []
    # decoding: every recording's frames and descriptors once, for every fold and setting
    cache = DescriptorCache()
    streams = ({r: _stream(ds, r, recs[r], subject_of[r]) for r in recs}
               if args.spotter == "decoding" else {})
    for train, test in folds:
        tr = [samples[i] for i in train]
        test_subjects = {samples[i].subject for i in test}
        if tested is not None:
            test_subjects = {s for s in test_subjects if _n(s) in tested}
        test_recs = [r for r in recs if subject_of[r] in test_subjects]
        train_recs = [r for r in recs if subject_of[r] not in {samples[i].subject
                                                                for i in test}]
        if args.spotter == "decoding":
            got, waits = _decoding(args, streams, cache, recs, tr, train_recs, test_recs,
                                   joint_set, opts, bar)
        elif args.spotter == "proposals":
            got, waits = _proposals(args, ds, recs, tr, train_recs, test_recs, subject_of,
                                    joint_set, opts, bar)
        else:
            got, waits = _baseline(args, ds, recs, tr, test_recs, joint_set, opts, bar)
        results += got
        for k, v in waits.items():
            at_wait[k] += v
    bar.close()
    sc = score(results, ds.fps, args.iou)
    wall = time.perf_counter() - t0
    print(f"{identity[0]['name']}: {len(results)} recordings, protocol {args.protocol}, "
          f"variant {args.variant}, spotter {args.spotter}")
    print(f"F1@{args.iou:.1f} {sc.f1:.3f} (precision {sc.precision:.3f}, recall {sc.recall:.3f}; "
          f"{sc.n_detections} detections, {sc.n_ground_truth} actions); latency after the "
          f"action's end {sc.latency_s:.2f} s; F1 at IoU " +
          ", ".join(f"{k}: {v:.2f}" for k, v in sc.per_iou.items()) + f"; {wall:.0f} s")
    if args.json:
        doc = {"dataset": identity[0]["name"], "protocol": args.protocol, "options": opts,
               **sc.to_json(),
               "f1_at_wait": {k: round(score(v, ds.fps, args.iou).f1, 4)
                              for k, v in at_wait.items() if v},
               "wall_s": round(wall, 1)}
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


def _n(subject: str) -> str:
    return subject.lstrip("0") or "0"


def _test_subjects(text: str | None) -> set[str] | None:
    return None if text is None else {_n(t.strip()) for t in text.split(",") if t.strip()}


def _truth(segs: list[Segment]) -> list[tuple[str, int, int]]:
    return [(g.label, g.start, g.end) for g in segs]


def _decoding(args: argparse.Namespace, streams: dict[str, LabelledStream],
              cache: DescriptorCache, recs: dict[str, list[Segment]], tr: list[Sample],
              train_recs: list[str], test_recs: list[str], joint_set: str,
              opts: dict[str, Any], bar: Any) -> tuple[Results, dict[str, Results]]:
    """Per-frame descriptors once per recording (shared by every fold and setting), the
    decoder's settings chosen inside the training subjects, then each test recording decoded
    at the chosen lag and at each of :data:`WAITS`."""
    lag = CHOSEN.lag_s if args.wait is None else args.wait
    training = replace(CHOSEN, lag_s=lag, synthetic_per_subject=(
        CHOSEN.synthetic_per_subject if args.synthetic is None else args.synthetic))
    model, report = train_stream_model(tr, [streams[r] for r in train_recs], joint_set,
                                       training, cache=cache,
                                       progress=not args.no_progress)
    opts.update({"wait_s": lag, "synthetic_per_subject": training.synthetic_per_subject})
    opts.setdefault("decoder_by_fold", []).append(report.params)
    opts.setdefault("inner_by_fold", []).append(report.inner)
    out: Results = []
    waits: dict[str, Results] = {str(w): [] for w in WAITS}
    for r in test_recs:
        s = streams[r]
        costs = model.costs(cache.get(s, model.features, joint_set))
        out.append((decode(s.times_ns, s.seqs, costs, model.classes, model.decoder), recs[r]))
        for w in WAITS:
            waits[str(w)].append((decode(s.times_ns, s.seqs, costs, model.classes,
                                           model.decoder, lag_s=w), recs[r]))
        bar.update(1)
    return out, waits


def _stream(ds: SkeletonDataset, rec: str, segs: list[Segment], subject: str
            ) -> LabelledStream:
    """A recording as the dataset source replays it (frame i at i / fps, seq = i)."""
    return from_joints(subject, ds.joints(rec), ds.fps, _truth(segs), name=rec)


def _proposals(args: argparse.Namespace, ds: SkeletonDataset, recs: dict[str, list[Segment]],
               tr: list[Sample], train_recs: list[str], test_recs: list[str],
               subject_of: dict[str, str], joint_set: str, opts: dict[str, Any],
               bar: Any) -> tuple[Results, dict[str, Results]]:
    wait = 1.0 if args.wait is None else args.wait
    frames = {r: read_frames(ds, r) for r in set(train_recs) | set(test_recs)}
    model, f1s = train_spotting_model(
        partial(make_classifier, args.variant, joint_set), tr,
        [Recording(subject_of[r], frames[r], _truth(recs[r])) for r in train_recs],
        ds.fps, stride_s=args.stride, wait_s=wait, progress=lambda m: bar.set_postfix_str(m))
    sc = model.proposal_scorer_
    assert sc is not None
    opts.update({"stride_s": args.stride, "wait_s": wait})
    opts.setdefault("inner_f1_by_threshold", []).append(f1s)
    opts.setdefault("threshold_by_fold", []).append(sc.threshold)
    threshold = sc.threshold if args.min_confidence is None else args.min_confidence
    make = partial(ProposalSpotter, model, threshold=args.min_confidence)
    out: Results = []
    waits: dict[str, Results] = {str(w): [] for w in WAITS}
    classes = [str(c) for c in model.classes_]
    for r in test_recs:
        out.append((spot_recording(ds, r, make, frames[r]), recs[r]))
        # the same windows, emitted after each other wait (simulated, not re-streamed)
        spans, x, best = windows_of(model, frames[r], sc.lengths_s, sc.stride_s)
        labels = [classes[k] for k in best]
        for w in WAITS:
            cands = simulate(spans, labels, sc.probability(x), threshold, w,
                             [f.t_ns for f in frames[r]])
            waits[str(w)].append(([SpottedAction(c.label, c.t_start_ns, c.t_end_ns, c.p,
                                                   c.seq_start, c.seq_end,
                                                   t_emit_ns=c.t_end_ns + int(w * 1e9))
                                     for c in cands], recs[r]))
        bar.update(1)
    return out, waits


def _baseline(args: argparse.Namespace, ds: SkeletonDataset, recs: dict[str, list[Segment]],
              tr: list[Sample], test_recs: list[str], joint_set: str, opts: dict[str, Any],
              bar: Any) -> tuple[Results, dict[str, Results]]:
    spot_opts: dict[str, Any] = {"stride_s": args.stride}
    if args.min_confidence is not None:
        spot_opts["min_confidence"] = args.min_confidence
    opts.update(spot_opts)
    model = make_classifier(args.variant, joint_set)
    model.fit([s.joints for s in tr], [s.label for s in tr], fps=ds.fps)
    cls: Callable[..., Spotter] = VotingSpotter if args.spotter == "voting" \
        else RollingWindowSpotter
    make = partial(cls, model, **spot_opts)
    out: Results = []
    for r in test_recs:
        out.append((spot_recording(ds, r, make), recs[r]))
        bar.update(1)
    return out, {}
