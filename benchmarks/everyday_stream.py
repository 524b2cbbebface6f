"""The shipped everyday model's stream model: which training settings win inside the training
subjects, and why the first combined build over-segmented.

    python benchmarks/everyday_stream.py [--levers NAME,NAME] [--work DIR]
    # writes its section of benchmarks/RESULTS.md; --work keeps each lever's result there and
    # a rerun with the same DIR resumes

The inputs are those of ``tools/build_recogniser.py`` (KARD, Florence3D and UTKinect's everyday
actions in canonical15, subject 10 of each held out; UTKinect's continuous recordings; MSR
Action3D's other actions as background movement). Each lever trains the stream model on the
training subjects with one change from the build's settings and reports F1@0.5 over the
training subjects' real recordings, each scored by pools of the other subject groups (what
the build chooses by), and, for information only, over the held-out subject's recordings.
The section's text below its table (per-class findings, the decision, the first grid's table)
is written by hand, after a KEEP line (``benchmarks.common.KEEP``) that a re-run carries over.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import models
from benchmarks.common import SHARED, log, stamp, table, write_section
from drivers.skeleton_dataset import Segment
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.variants import make_classifier
from edge_app.spotting.decoder import decode
from edge_app.spotting.stream_eval import score
from edge_app.spotting.stream_model import StreamModel
from edge_app.spotting.stream_training import (
    DescriptorCache,
    LabelledStream,
    StreamTraining,
    deployed_f1,
    from_recording,
    train_stream_model,
)
from tools.build_recogniser import HELD_OUT, NAME, STREAM, UTK_FPS, Inputs, load_inputs


def _pools(**changes: Any) -> StreamTraining:
    """The build's settings with these pool options changed."""
    return replace(STREAM, pools=replace(STREAM.pools, **changes))


# (name, what, options, extra): extra "no_distractors" leaves MSR's background movement out,
# "utk_only" trains on UTKinect alone
LEVERS: list[tuple[str, str, StreamTraining, str]] = [
    ("build", "the build's settings: pools of 3000 random frames per class", STREAM, ""),
    ("k-means 3000", "pools of 3000 k-means centres per class", _pools(compress="kmeans"), ""),
    ("hnsw all frames", "every training frame pooled, hnswlib search",
     _pools(class_rows=0, background_rows=0, search="hnsw"), ""),
    ("hnsw k-means 10000", "10000 k-means centres per class, hnswlib search",
     _pools(class_rows=10000, background_rows=10000, compress="kmeans", search="hnsw"), ""),
    ("tuned on real only", "settings tuned on the real recordings only",
     replace(STREAM, tune_synthetic=0), ""),
    ("no MSR background", "synthetic joins without MSR Action3D's movement", STREAM,
     "no_distractors"),
    ("no verifier", "no logistic verifier of decoded segments (the build keeps it where its "
     "nested F1 wins)", replace(STREAM, verifier=False), ""),
    ("verifier without re-tuning", "the verifier on the decoder as tuned without it (the build "
     "tunes bias, rate bias and minimum confidence again on the verifier's nested F1)",
     replace(STREAM, verifier_tune=False), ""),
    ("no minimum confidence", "every final segment reported, whatever its margin",
     replace(STREAM, held=(("min_confidence", 0.0),)), ""),
    ("no refractory gap", "a repeat of the action just reported is a new action",
     replace(STREAM, held=(("refractory_s", 0.0),)), ""),
    ("9 subject groups", "inner folds of one subject per dataset (8/9 of the subjects pool, as "
     "in the proposal scorer's leave-one-subject-out)", replace(STREAM, n_folds=9), ""),
    ("UTKinect only", "UTKinect's segments and recordings only (9 of the 15 actions)", STREAM,
     "utk_only"),
    ("proposals (same groups)", "the proposal spotter (shipped variant, its scorer and "
     "threshold) validated as the stream model is: each subject group's recordings by a "
     "classifier fitted without it, windows scored by a scorer fitted on the other groups; "
     "held-out: the shipped model's proposal spotter", STREAM, "proposals"),
]


def _held_out(m: StreamModel, streams: list[LabelledStream],
              cache: DescriptorCache) -> dict[str, Any]:
    results = []
    for s in streams:
        c = m.costs(cache.get(s, m.features, m.joint_set))
        dets = decode(s.times_ns, s.seqs, c, m.classes, m.decoder)
        results.append((dets, [Segment(s.subject, lab, a, b) for lab, a, b in s.segments]))
    sc = score(results, UTK_FPS)
    return {"f1": sc.f1, "precision": sc.precision, "recall": sc.recall,
            "per_class": {k: v for k, v in sc.to_json().get("per_class", {}).items()},
            "latency_s": sc.latency_s, "n_detections": sc.n_detections,
            "n_actions": sc.n_ground_truth}


def run_proposals(data: Inputs, name: str, opt: StreamTraining) -> dict[str, Any]:
    """The proposal spotter nested over the stream model's subject groups (the same split)."""
    from edge_app.spotting.training import nested_proposal_f1

    from tools.build_recogniser import _held_out_stream

    train = [s for s in data.samples if s.subject.split(":")[1] != HELD_OUT]
    recs = [r for r in data.recordings if r.subject.split(":")[1] != HELD_OUT]
    held = [r for r in data.recordings if r.subject.split(":")[1] == HELD_OUT]
    subjects = sorted({s.subject for s in train} | {r.subject for r in recs})
    groups = [subjects[i::opt.n_folds] for i in range(opt.n_folds)]
    variant = models.entry(NAME)["variant"]
    c0, t0 = time.process_time(), time.perf_counter()
    by_th = nested_proposal_f1(lambda: make_classifier(variant, "canonical15"), train, recs,
                               lambda s: data.rates[s.id.split("/")[0]], groups,
                               progress=lambda x: log(f"    {name}: {x}"))
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    th = max(by_th, key=lambda k: by_th[k][0])
    f1, pr, rc = by_th[th]
    shipped = NBNNClassifier.load(models.path(NAME))
    q0 = time.process_time()
    ho = _held_out_stream(shipped, held, "proposals")
    n_frames = sum(len(r.frames) for r in held)
    return {"lever": name, "inner_f1": f1, "precision": pr, "recall": rc,
            "synthetic_f1": None, "held_out": ho, "rows": int(shipped.train_.shape[0]),
            "cpu_s": cpu, "wall_s": wall, "threshold": float(th),
            "by_threshold": {k: [round(x, 4) for x in v] for k, v in by_th.items()},
            "spot_ms_per_frame": 1000 * (time.process_time() - q0) / max(n_frames, 1),
            "params": {}}


def run_lever(data: Inputs, name: str, opt: StreamTraining, extra: str,
              cache: DescriptorCache) -> dict[str, Any]:
    if extra == "proposals":
        return run_proposals(data, name, opt)
    train = [s for s in data.samples if s.subject.split(":")[1] != HELD_OUT
             and (extra != "utk_only" or s.id.startswith("UTKinect-Action3D/"))]
    recs = [r for r in data.recordings if r.subject.split(":")[1] != HELD_OUT]
    held = [from_recording(r, "canonical15") for r in data.recordings
            if r.subject.split(":")[1] == HELD_OUT]
    streams = [from_recording(r, "canonical15") for r in recs]
    from_recs = {s.id for s in train if s.id.startswith("UTKinect-Action3D/")}
    c0, t0 = time.process_time(), time.perf_counter()
    m, rep = train_stream_model(train, streams, "canonical15", opt,
                                isolated=[s for s in train if s.id not in from_recs],
                                distractors=[] if extra in ("no_distractors", "utk_only")
                                else data.distractors,
                                cache=cache)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    real = rep.inner["real"]
    extra_inner = {k: rep.inner[k] for k in ("verifier_threshold", "f1_tuned",
                                             "verifier_kept", "verifier_features",
                                             "verifier_by_features", "f1_verifier_nested")
                   if k in rep.inner}
    f1 = deployed_f1(rep)
    for s in held:  # descriptors first: the timing is the search and the decoder
        cache.get(s, m.features, m.joint_set)
    q0 = time.process_time()
    ho = _held_out(m, held, cache)
    n_frames = sum(s.seqs.shape[0] for s in held)
    verified = bool(rep.inner.get("verifier_kept"))
    return {"lever": name, "inner_f1": f1,
            "precision": rep.inner["verifier_precision"] if verified else real["precision"],
            "recall": rep.inner["verifier_recall"] if verified else real["recall"],
            "synthetic_f1": rep.inner.get("synthetic", {}).get("f1"),
            "held_out": ho, "rows": int(m.train.shape[0]), "cpu_s": cpu, "wall_s": wall,
            "seconds": rep.seconds, "inner_per_class": real.get("per_class"),
            "evaluations": rep.inner.get("evaluations"), **extra_inner,
            "spot_ms_per_frame": 1000 * (time.process_time() - q0) / max(n_frames, 1),
            "params": rep.params}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--levers", default="", help="comma list of lever names (default: all)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep each lever's result in this folder and resume from it")
    args = ap.parse_args()
    which = {x.strip() for x in args.levers.split(",") if x.strip()}
    unknown = which - {n for n, *_ in LEVERS}
    if unknown:
        raise SystemExit(f"everyday_stream: unknown levers {sorted(unknown)}; known: "
                         + ", ".join(n for n, *_ in LEVERS))
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")
    load0 = os.getloadavg()[0]
    log("loading the build's inputs")
    data = load_inputs(SHARED)
    cache = DescriptorCache()
    rows = []
    for name, what, opt, extra in LEVERS:
        if which and name not in which:
            continue
        kept = None if args.work is None else args.work / f"{name}.json"
        if kept is not None and kept.exists():
            r = {**json.loads(kept.read_text()), "what": what}
            log(f"  {name}: kept from {kept}")
        else:
            log(f"  lever {name}")
            r = {**run_lever(data, name, opt, extra, cache), "what": what}
            if kept is not None:
                kept.write_text(json.dumps(r, indent=1, default=float) + "\n")
        log(f"  {name}: inner F1 {r['inner_f1']:.3f}, held-out {r['held_out']['f1']:.3f}, "
            f"{r['rows']} rows, {r['wall_s']:.0f} s")
        rows.append(r)
    command = "python benchmarks/everyday_stream.py" + \
        (f" --levers '{args.levers}'" if args.levers else "") + \
        (f" --work {args.work}" if args.work else "")
    lines = ["## The everyday model's stream model (`benchmarks/everyday_stream.py`)", "",
             stamp(command), "",
             "Inputs of `tools/build_recogniser.py` (KARD + Florence3D + UTKinect everyday "
             "actions, canonical15, subject 10 of each held out; UTKinect's continuous "
             "recordings of the other subjects; MSR Action3D's non-everyday actions as "
             "background movement). Inner F1: F1@0.5 over the training subjects' real "
             "recordings, each scored by pools of the other subject groups at the settings "
             "tuned on them (what the build chooses by). Held-out: the decoded UTKinect "
             "recordings of subject 10, for information (one person, 19 actions; not used "
             "to choose). Search + decoder: CPU ms per frame over the held-out recordings "
             "(7.5 fps), their costs searched in one batch (the exact search's matrix product is "
             "at its best there; frame by frame, as in the loop, see the UTKinect per-frame "
             "table). "
             f"Load average at the start: {load0:.1f} (2 cores).", "",
             table(["lever", "what", "inner F1", "P", "R", "held-out F1 (det / actions)",
                    "pool rows", "search + decoder ms/frame", "training wall (s)"],
                   [[r["lever"], r["what"], f"{r['inner_f1']:.3f}", f"{r['precision']:.3f}",
                     f"{r['recall']:.3f}",
                     f"{r['held_out']['f1']:.3f} ({r['held_out']['n_detections']} / "
                     f"{r['held_out']['n_actions']})", r["rows"],
                     f"{r['spot_ms_per_frame']:.2f}", f"{r['wall_s']:.0f}"] for r in rows]),
             ""]
    text = "\n".join(lines) + "\n"
    write_section("everyday_stream", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
