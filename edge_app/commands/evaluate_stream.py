"""``edge-app evaluate-stream DATASET``: action spotting on continuous recordings, scored with
the PKU-MMD definitions (F1 at temporal IoU 0.5, latency after each action's end)."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from drivers.skeleton_dataset import Segment, SkeletonDataset, load
from edge_app import progress
from edge_app.errors import UsageError
from edge_app.parallel import SERIAL, Engine, add_engine_options, engine_options
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, norm_id, parse_ids, splits
from edge_app.recognition.variants import variant_config
from edge_app.spotting.decoder import decode
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.registry import DEFAULT
from edge_app.spotting.stream_eval import recordings, score
from edge_app.spotting.stream_training import (
    CHOSEN,
    DescriptorCache,
    LabelledStream,
    StreamTraining,
    from_joints,
    train_stream_model,
)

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
    p.add_argument("--spotter", choices=(DEFAULT,), default=DEFAULT,
                   help="decoding: the stream decoded from per-frame scores (the spotter this "
                        "command evaluates; voting is measured by "
                        "benchmarks/segments_only_streams.py)")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="seconds after an action's end before it is final (the decoder's "
                        f"lag, default {CHOSEN.lag_s})")
    p.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="decoding: synthetic streams chained per training subject from its "
                        "labelled segments (default: the validated setting)")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--no-progress", action="store_true")
    add_engine_options(p)
    p.set_defaults(handler=run)


def _check(args: argparse.Namespace) -> None:
    if args.wait is not None and args.wait < 0:
        raise UsageError(f"--wait {args.wait}: must be ≥ 0 seconds")
    if args.synthetic is not None and args.synthetic < 0:
        raise UsageError(f"--synthetic {args.synthetic}: must be a count ≥ 0")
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
    tested = parse_ids(args.test_subjects)
    bar = progress.bar(sum(1 for r in recs if tested is None or norm_id(subject_of[r]) in tested),
                       "evaluate-stream", "recording", not args.no_progress)
    opts: dict[str, Any] = {"variant": args.variant, "iou": args.iou, "spotter": args.spotter}
    at_wait: dict[str, Results] = {str(w): [] for w in WAITS}
    results: Results = []
    # decoding: every recording's frames and descriptors once, for every fold and setting
    lag = CHOSEN.lag_s if args.wait is None else args.wait
    training = replace(CHOSEN, lag_s=lag, synthetic_per_subject=(
        CHOSEN.synthetic_per_subject if args.synthetic is None else args.synthetic))
    opts.update({"wait_s": lag, "synthetic_per_subject": training.synthetic_per_subject})
    with Engine(engine_options(args), not args.no_progress) as engine:
        streams = {r: _stream(ds, r, recs[r], subject_of[r]) for r in recs}
        folds_out = _run_folds(engine, folds, _Shared(
            samples, streams, recs, subject_of, tested, joint_set, training, DescriptorCache(),
            not args.no_progress, bar))
    for got, waits, params, inner in folds_out:
        opts.setdefault("decoder_by_fold", []).append(params)
        opts.setdefault("inner_by_fold", []).append(inner)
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


@dataclass(frozen=True)
class _Shared:
    """What every fold reads (on a cluster: sent once to each worker): the training samples,
    every recording as a stream, and the one descriptor cache of the streams."""

    samples: list[Sample]
    streams: dict[str, LabelledStream]
    recs: dict[str, list[Segment]]
    subject_of: dict[str, str]
    tested: set[str] | None
    joint_set: str
    training: StreamTraining
    cache: DescriptorCache
    show: bool  # the training's stages on stderr (in this process only)
    bar: Any  # the recordings bar (in this process only: a bar does not travel to a worker)
    engine: Engine = SERIAL  # where the training's tuner decodes (in this process only)


def _run_folds(engine: Engine, folds: list[tuple[list[int], list[int]]], shared: _Shared
               ) -> list[tuple[Results, dict[str, Results], Any, Any]]:
    """Every fold: a task each on a cluster with at least as many folds as slots; else (one
    fold, cross-subject) one after another here, each training's tuner decoding on the
    cluster (serially: here). The same results either way."""
    if engine.distributed and len(folds) >= engine.slots():
        remote = replace(shared, show=False, bar=None)
        return engine.map(_decoding, folds, remote, label="evaluate-stream: folds")
    here = replace(shared, engine=engine)
    return [_decoding(here, f) for f in folds]


def _decoding(shared: _Shared, fold: tuple[list[int], list[int]]
              ) -> tuple[Results, dict[str, Results], Any, Any]:
    """One fold (a task): per-frame descriptors once per recording (shared by every fold and
    setting), the decoder's settings chosen inside the training subjects, then each test
    recording decoded at the chosen lag and at each of :data:`WAITS`; → (results, results at
    each wait, the decoder's settings, the inner validation)."""
    train, test = fold
    samples, recs, streams, cache = shared.samples, shared.recs, shared.streams, shared.cache
    held = {samples[i].subject for i in test}
    test_subjects = {s for s in held if shared.tested is None or norm_id(s) in shared.tested}
    test_recs = [r for r in recs if shared.subject_of[r] in test_subjects]
    train_recs = [r for r in recs if shared.subject_of[r] not in held]
    model, report = train_stream_model([samples[i] for i in train],
                                       [streams[r] for r in train_recs], shared.joint_set,
                                       shared.training, cache=cache, progress=shared.show,
                                       engine=shared.engine)
    out: Results = []
    waits: dict[str, Results] = {str(w): [] for w in WAITS}
    for r in test_recs:
        s = cache.at_rate(streams[r], model.rate_hz, model.features, shared.joint_set)
        costs = model.costs(cache.get(s, model.features, shared.joint_set))
        out.append((decode(s.times_ns, s.seqs, costs, model.classes, model.decoder), recs[r]))
        for w in WAITS:
            waits[str(w)].append((decode(s.times_ns, s.seqs, costs, model.classes,
                                           model.decoder, lag_s=w), recs[r]))
        if shared.bar is not None:
            shared.bar.update(1)
    return out, waits, report.params, report.inner


def _stream(ds: SkeletonDataset, rec: str, segs: list[Segment], subject: str
            ) -> LabelledStream:
    """A recording as the dataset source replays it (frame i at i / fps, seq = i)."""
    return from_joints(subject, ds.joints(rec), ds.fps, [(g.label, g.start, g.end) for g in segs],
                       name=rec)
