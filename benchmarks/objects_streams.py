"""Object cue on KARD/Florence3D and action spotting on UTKinect's continuous recordings.

    python benchmarks/objects_streams.py [--select] [--model FILE] [--work DIR] [--levers N,N]
    # writes its section of benchmarks/RESULTS.md; --work keeps each step's result there and
    # a rerun with the same DIR resumes (a step whose file exists is not run again)

1. Leave-one-subject-out on KARD and Florence3D (canonical15, variant ``best``) with the object
   cue ``none`` / ``oracle`` / ``noisy:0.2`` (the paper's with/without-object comparison).
2. UTKinect cross-subject stream spotting (PKU-MMD F1 at IoU 0.5, latency after each action's
   end): the voting spotter, and ``edge-app evaluate-stream`` with the proposal spotter
   (today's) and the decoding spotter (new), each in its own process (wall and CPU time); the
   decoding spotter's levers, each measured inside the training subjects; the spotters' CPU
   per frame on the UTKinect sample capture (``--model``: also that model's). ``--select``
   re-runs the choice of the voting spotter's thresholds by leave-one-subject-out inside the
   training subjects (about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from dataclasses import replace as dc_replace
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.common import ROOT, SHARED, log, stamp, table, write_section
from drivers.skeleton_dataset import load
from edge_app.commands.run import load_default_model
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.utkinect import import_utkinect
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import run_protocol, splits
from edge_app.recognition.frame_features import FrameFeatureConfig
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.variants import make_classifier
from edge_app.spotting import DecodingSpotter, ProposalSpotter, VotingSpotter
from edge_app.spotting.stream_eval import recordings, score, spot_recording
from edge_app.spotting.stream_training import (
    CHOSEN as DEFAULT,
)
from edge_app.spotting.stream_training import (
    DescriptorCache,
    StreamTraining,
    deployed_f1,
    from_joints,
    train_stream_model,
)

CUES = ("none", "oracle", "noisy:0.2")
WAIT_KEYS = ("0.25", "0.5", "1.0")
TRAIN = {"1", "3", "5", "7", "9"}


def _step(keep: Path | None, name: str, fn: Any) -> Any:
    """fn() once: its JSON result kept in keep/name.json, read back on a resumed run."""
    f = None if keep is None else keep / f"{name}.json"
    while f is not None and f.with_suffix(".pending").exists() and not f.exists():
        time.sleep(10)  # another process is running this step and will leave its file
    if f is not None and f.exists():
        log(f"  {name}: kept from {f}")
        return json.loads(f.read_text())
    out = fn()
    if f is not None:
        f.write_text(json.dumps(out, indent=1, default=float) + "\n")
    return out


def object_cue(work: Path) -> list[list[Any]]:
    rows = []
    for name, fn, src in (("KARD", import_kard, SHARED / "KARD"),
                          ("Florence3D", import_florence3d, SHARED / "Florence3D")):
        fn(src, work / name, progress=False)
        samples, js, _ = load_training_samples([work / name], "canonical15")
        folds = splits(samples, "loso")
        cache: dict[str, Any] = {}
        accs = []
        for cue in CUES:
            r = run_protocol(samples, folds, partial(make_classifier, "best", js), "ALL", "best",
                             cache=cache, object_cue=cue)
            accs.append(r.accuracy)
            log(f"  {name} {cue}: {100 * r.accuracy:.1f}%")
        rows.append([name, len(samples), *[f"{100 * a:.1f}" for a in accs]])
    return rows


def _model(samples: list[Any], js: str, subjects: set[str], fps: float) -> Any:
    tr = [s for s in samples if s.subject in subjects]
    return make_classifier("best", js).fit([s.joints for s in tr], [s.label for s in tr],
                                            fps=fps)


def _evaluate_stream(utk: Path, out: Path, *extra: str) -> dict[str, Any]:
    """``edge-app evaluate-stream`` in a child process: its JSON, wall and CPU seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "edge_app.cli", "evaluate-stream", str(utk),
                    "--json", str(out), "--no-progress", *extra], check=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    doc: dict[str, Any] = json.loads(out.read_text())
    doc["bench_wall_s"] = wall
    doc["bench_cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return doc


def _pools(**changes: Any) -> StreamTraining:
    """The chosen settings with these pool options changed."""
    return replace(DEFAULT, pools=replace(DEFAULT.pools, **changes))


# The levers, each measured inside the training subjects (subject groups held out in turn,
# F1@0.5 over their real recordings); "chosen" is what evaluate-stream and the build use.
# (name, what, options, which inner figure is the lever's: "real" = at the tuned settings, with
# the verifier's nested figure where training kept it)
LEVERS: list[tuple[str, str, StreamTraining, str]] = [
    ("base", "real recordings only, no delay limit", StreamTraining(), "real"),
    ("chosen", "2 synthetic passes (pools + tuning), late segments left out, verifier where "
     "it wins", DEFAULT, "real"),
    ("1 no synthetic streams", "", replace(DEFAULT, synthetic_per_subject=0), "real"),
    ("1 synthetic: pools only", "settings tuned on the real recordings only",
     replace(DEFAULT, tune_synthetic=0), "real"),
    ("1 synthetic: tuning only", "pools of the real recordings only",
     replace(DEFAULT, synthetic_pools=False), "real"),
    ("1 synthetic ×4", "4 passes", replace(DEFAULT, synthetic_per_subject=4), "real"),
    ("2 late segments reported", "no max delay", replace(DEFAULT, max_delay_s=None), "real"),
    ("2 no refractory gap", "a repeat of the action just reported is a new action",
     replace(DEFAULT, held=(("refractory_s", 0.0),)), "real"),
    ("2 no verifier", "no logistic verifier of decoded segments (chosen: kept where its "
     "nested F1 wins)", replace(DEFAULT, verifier=False), "real"),
    ("2 verifier without re-tuning", "the verifier on the decoder as tuned without it",
     replace(DEFAULT, verifier_tune=False), "real"),
    ("2 no minimum confidence", "every final segment reported, whatever its margin",
     replace(DEFAULT, held=(("min_confidence", 0.0),)), "real"),
    ("2 no duration model", "duration weight 0 (only the duration bounds kept)",
     replace(DEFAULT, held=(("duration_weight", 0.0),)), "real"),
    ("3 background: 1000 k-means centres", "",
     _pools(background_rows=1000), "real"),
    ("3 background: 1000 random frames", "",
     _pools(background_rows=1000, compress="random"), "real"),
    ("3 every pool: 500 random frames", "",
     _pools(background_rows=500, class_rows=500, compress="random"), "real"),
    ("3 exact search", "the reference for the chosen hnswlib graphs (M 16, ef 32)",
     _pools(search="exact"), "real"),
    ("4 lag 0.25 s", "", replace(DEFAULT, lag_s=0.25), "real"),
    ("4 lag 1.0 s", "", replace(DEFAULT, lag_s=1.0, max_delay_s=1.1), "real"),
    ("features: pose weight 0.5", "",
     _pools(features=FrameFeatureConfig(pose_weight=0.5)), "real"),
    ("features: + 2 s lag", "",
     _pools(features=FrameFeatureConfig(lags_s=(0.133, 0.5, 1.0, 2.0))), "real"),
    ("features: body size over 10 s", "",
     _pools(features=FrameFeatureConfig(scale_s=10.0)), "real"),
]


def levers(samples: list[Any], js: str, ds: Any, recs: dict[str, Any],
           subject: dict[str, str], keep: Path | None = None,
           which: set[str] | None = None) -> list[dict[str, Any]]:
    """Each lever's inner F1 (training subjects only) and its training time (``which``:
    the levers to run by name, default all; the chosen and exact-search ones always, for the
    per-frame cost)."""
    streams = [from_joints(subject[r], ds.joints(r), ds.fps,
                           [(g.label, g.start, g.end) for g in segs], name=r)
               for r, segs in recs.items() if subject[r] in TRAIN]
    tr = [s for s in samples if s.subject in TRAIN]
    cache = DescriptorCache()
    out = []
    for name, what, opt, figure in LEVERS:
        if which is not None and name not in which | {"chosen", "3 exact search"}:
            continue
        kept = None if keep is None else keep / f"lever {name}.json"
        needs_model = name in ("chosen", "3 exact search")
        if kept is not None and kept.exists() and not needs_model:
            out.append(json.loads(kept.read_text()))
            log(f"  lever {name}: kept from {kept}")
            continue
        c0, t0 = time.process_time(), time.perf_counter()
        m, rep = train_stream_model(tr, streams, js, opt, cache=cache, progress=False)
        real = rep.inner["real"]
        same = figure == "real"  # what training deployed (with the verifier if kept)
        verified = bool(rep.inner.get("verifier_kept"))
        f1 = deployed_f1(rep) if same else rep.inner[figure]
        row = {"lever": name, "what": what, "f1": f1,
               "precision": (rep.inner["verifier_precision"] if verified else real["precision"])
               if same else None,
               "recall": (rep.inner["verifier_recall"] if verified else real["recall"])
               if same else None, "rows": int(m.train.shape[0]),
               "verifier": rep.inner.get("verifier_features") if verified else None,
               "synthetic_f1": rep.inner.get("synthetic", {}).get("f1"),
               "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0,
               "params": rep.params}
        if kept is not None:
            kept.write_text(json.dumps(row, indent=1, default=float) + "\n")
        out.append({**row, "model": m})
        log(f"  lever {name}: inner F1 {f1:.3f}, {m.train.shape[0]} rows")
    return out


def per_frame(models: list[tuple[str, Any]], shipped: Any) -> list[list[Any]]:
    """CPU ms per frame of each spotter over the UTKinect sample capture (949 frames, 7.5 fps)
    and over the same capture interpolated to 30 fps, measured in one run."""
    from drivers import create_source
    from edge_app.data import sample_capture

    with create_source(f"replay:{sample_capture().with_name('sample_utkinect.mcap')}") as src:
        frames = list(src.frames())
    up = _upsample(frames, 4)
    rows = []
    mine: list[tuple[str, Any]] = [("proposals (shipped model)",
                                    lambda: ProposalSpotter(shipped))]
    if shipped.stream_model_ is not None:
        mine.insert(0, ("decoding (shipped model)", lambda: DecodingSpotter(shipped)))
    for name, make in [*models, *mine]:
        row: list[Any] = [name]
        for fr in (frames, up):
            sp = make()
            c0 = time.process_time()
            n = 0
            for f in fr:
                n += len(list(sp.push(f)))
            n += len(list(sp.finish()))
            row.append(f"{1000 * (time.process_time() - c0) / len(fr):.2f}")
        rows.append(row)
    return rows


def _upsample(frames: list[Any], k: int) -> list[Any]:
    """The frames at k× their rate, joints linearly interpolated (the same motion)."""
    out = []
    for a, b in itertools.pairwise(frames):
        for i in range(k):
            w = i / k
            sk = a.skeletons[0]
            j = (1 - w) * sk.joints_m + w * b.skeletons[0].joints_m
            out.append(dc_replace(a, seq=a.seq * k + i, t_ns=a.t_ns + (b.t_ns - a.t_ns) * i // k,
                                  skeletons=(dc_replace(sk, joints_m=j.astype(np.float32)),)))
    return out


def stream(work: Path, select: bool, model_path: Path | None, keep: Path | None = None,
           which: set[str] | None = None) -> dict[str, Any]:
    import_utkinect(SHARED / "UTKinect-Action3D", work / "utk", progress=False)
    ds = load(work / "utk")
    recs = recordings(ds)
    samples, js, _ = load_training_samples([work / "utk"], "native")
    subject = {s.id: s.subject for s in ds.sequences}
    out: dict[str, Any] = {"selection": [], "load": os.getloadavg()}
    if select:
        fold_models = [(_model(samples, js, TRAIN - {s}, ds.fps), s) for s in sorted(TRAIN)]
        for mc, mv, mr in itertools.product((0.1, 0.2, 0.3, 0.4), (0.4, 0.8, 1.2, 2.0), (0.3,)):
            res = [(spot_recording(ds, rec, partial(VotingSpotter, m, min_confidence=mc,
                                                    min_votes=mv, min_run=mr)), segs)
                   for m, held in fold_models for rec, segs in recs.items()
                   if subject[rec] == held]
            f1 = score(res, ds.fps).f1
            out["selection"].append([mc, mv, mr, round(f1, 3)])
            log(f"  select min_confidence={mc} min_votes={mv} min_run={mr}: F1 {f1:.3f}")
    model = _model(samples, js, TRAIN, ds.fps)
    t0 = time.perf_counter()
    res = [(spot_recording(ds, rec, partial(VotingSpotter, model)), segs)
           for rec, segs in recs.items() if subject[rec] not in TRAIN]
    out["wall_s"] = time.perf_counter() - t0
    out["score"] = score(res, ds.fps).to_json()
    out["n_frames"] = sum(ds.joints(r).shape[0] for r in recs if subject[r] not in TRAIN)
    log("  evaluate-stream --spotter decoding")
    out["decoding"] = _step(keep, "decoding", lambda: _evaluate_stream(
        work / "utk", work / "decoding.json"))
    log(f"  decoding: F1 {out['decoding']['f1']:.3f} in {out['decoding']['bench_wall_s']:.0f} s")
    log("  levers, inside the training subjects")
    out["levers"] = levers(samples, js, ds, recs, subject, keep, which)
    log("  evaluate-stream --spotter proposals (today's spotter; many minutes)")
    out["proposals"] = _step(keep, "proposals", lambda: _evaluate_stream(
        work / "utk", work / "proposals.json", "--spotter", "proposals"))
    log(f"  proposals: F1 {out['proposals']['f1']:.3f} in "
        f"{out['proposals']['bench_wall_s']:.0f} s")
    chosen = next(v["model"] for v in out["levers"] if v["lever"] == "chosen")
    exact = next(v["model"] for v in out["levers"] if v["lever"] == "3 exact search")
    spotters: list[tuple[str, Any]] = [
        ("decoding (UTKinect cross-subject model, hnsw search)",
         lambda: DecodingSpotter(chosen)),
        ("decoding (same, exact search)", lambda: DecodingSpotter(exact))]
    if model_path is not None:
        built = NBNNClassifier.load(model_path)
        if built.stream_model_ is not None:
            n = built.stream_model_.train.shape[0]
            spotters.append((f"decoding ({model_path.name}: {n} pool rows)",
                             lambda: DecodingSpotter(built)))
    out["per_frame"] = per_frame(spotters, load_default_model())
    out["load_after"] = os.getloadavg()
    return out


def _row(name: str, sc: dict[str, Any], wall_s: float) -> list[Any]:
    return [name, f"{sc['f1']:.3f}", f"{sc['precision']:.3f}", f"{sc['recall']:.3f}",
            f"{sc['latency_s']:.2f}", sc["f1_at_iou"]["0.1"], sc["f1_at_iou"]["0.3"],
            sc["f1_at_iou"]["0.7"], sc["n_detections"], sc["n_ground_truth"], f"{wall_s:.1f}"]


def _cls(v: dict[str, Any] | None) -> str:
    return "-" if v is None else f"{v['f1']:.2f} ({v['precision']:.2f}, {v['recall']:.2f})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--select", action="store_true")
    ap.add_argument("--model", type=Path, default=None,
                    help="also time the decoding spotter of this model file (e.g. a test "
                         "build of tools/build_recogniser.py)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep each step's result in this folder and resume from it")
    ap.add_argument("--levers", default="",
                    help="comma list of lever names to run (default: all)")
    args = ap.parse_args()
    which = {x.strip() for x in args.levers.split(",") if x.strip()} or None
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")
    command = "python benchmarks/objects_streams.py" + (" --select" if args.select else "") + \
        (f" --model {args.model}" if args.model else "") + \
        (f" --work {args.work}" if args.work else "") + \
        (f" --levers '{args.levers}'" if args.levers else "")
    with tempfile.TemporaryDirectory() as tmp:
        log("object cue")
        cue_rows = _step(args.work, "object_cue", lambda: object_cue(Path(tmp)))
        log("stream")
        st = stream(Path(tmp), args.select, args.model, args.work, which)
    sc = st["score"]
    d = VotingSpotter.__init__.__defaults__
    dec, prop = st["decoding"], st["proposals"]
    lv = st["levers"]
    target = dec["f1"] >= 0.8 and dec["latency_s"] <= 0.5
    shipped_decodes = load_default_model().stream_model_ is not None
    lines = ["## Object cue and continuous streams (`benchmarks/objects_streams.py`)", "",
             stamp(command), "",
             "### Object cue (leave-one-subject-out, canonical15, variant `best`)", "",
             "Objects from `edge_app/datasets/objects.py` (drink → cup in KARD / bottle in "
             "Florence3D, phone call → cell phone, take umbrella → umbrella, every other action "
             "→ none). Models learn object-action pairs from the training folds; at test time "
             "the cue is absent, the annotation (oracle), or the annotation replaced by a wrong "
             "object or none with probability 0.2. The penalty (a class never seen with the "
             "object has its distance × 1.25) was set on these same LOSO runs, so the oracle "
             "and noisy figures are optimistic by that choice.", "",
             table(["dataset", "samples", "none %", "oracle %", "noisy:0.2 %"], cue_rows), "",
             "### UTKinect continuous recordings, cross-subject (train 1,3,5,7,9)", "",
             "Each spotter is trained on the labelled segments (and, for the proposal and "
             "decoding spotters, the continuous recordings) of the training subjects only and "
             f"run through the 10 test recordings ({st['n_frames']} frames). Latency: mean "
             "seconds from a matched action's end to its event (max in brackets). The proposal "
             "and decoding rows are `edge-app evaluate-stream` runs (`--spotter proposals` / "
             "the default `decoding`), each in its own process; its wall and CPU time is the "
             "whole command (import, training with its inner validation, test). Load average "
             f"during the run: {st['load'][0]:.1f} at the start, {st['load_after'][0]:.1f} at "
             "the end (2 cores shared with other work).", "",
             table(["spotter", "F1@0.5", "precision", "recall", "latency (s)", "F1@0.1",
                    "F1@0.3", "F1@0.7", "detections", "actions", "wall (s)", "CPU (s)"],
                   [[*_row(f"voting {d}", sc, st["wall_s"]), "-"],
                    [*_row(f"proposals (today's), wait {prop['options']['wait_s']} s",
                           prop, prop["bench_wall_s"]), f"{prop['bench_cpu_s']:.0f}"],
                    [*_row(f"**decoding (new)**, lag {dec['options']['wait_s']} s", dec,
                           dec["bench_wall_s"]), f"{dec['bench_cpu_s']:.0f}"]]), "",
             "Latency, max: proposals " + f"{prop['latency_max_s']:.2f} s, decoding "
             f"{dec['latency_max_s']:.2f} s. F1@0.5 when the same spotter waits longer or "
             "shorter after an action's end before reporting it (decoding: the decoder's lag, "
             "re-decoded; proposals: the same windows emitted after each wait):", "",
             table(["spotter", "wait 0.25 s", "wait 0.5 s", "wait 1.0 s"],
                   [["proposals", *(prop["f1_at_wait"].get(k, "-") for k in WAIT_KEYS)],
                    ["decoding", *(dec["f1_at_wait"].get(k, "-") for k in WAIT_KEYS)]]), "",
             "Per class, F1@0.5 (P, R):", "",
             table(["class", "proposals F1 (P, R)", "decoding F1 (P, R)"],
                   [[k, _cls(prop["per_class"].get(k)), _cls(v)]
                    for k, v in dec["per_class"].items()]), "",
             "Decoding spotter (`edge_app/spotting/decoding.py`, the default of "
             "`edge-app evaluate-stream` and of models that carry a stream model): each frame "
             "is described once (posture + joint displacements over 0.133, 0.5 and 1 s, body "
             "scaled; `edge_app/recognition/frame_features.py`) and searched once against "
             "frame pools of every action and of the background (the unlabelled frames of the "
             "training subjects' recordings); an online semi-Markov decoder cuts the stream "
             "into actions and background from those costs and each action's log-normal "
             "duration model, and an action becomes final `lag` seconds after its decoded end "
             "(`edge_app/spotting/decoder.py`). Its settings (temperature, duration weight, "
             "bias, rate bias, refractory gap, minimum confidence) are chosen by coordinate "
             "ascent on F1@0.5 of the training subjects' "
             "recordings, each group of subjects scored by pools of the others "
             "(`edge_app/spotting/stream_training.py`). Target F1@0.5 ≥ 0.8 with final events "
             f"≤ 0.5 s after the end: **{'met' if target else 'missed'}**; "
             f"`evaluate-stream` ≤ 120 s wall: **"
             f"{'met' if dec['bench_wall_s'] <= 120 else 'missed'}** "
             f"({dec['bench_wall_s']:.0f} s, {dec['bench_cpu_s']:.0f} s CPU; proposals "
             f"{prop['bench_wall_s']:.0f} s, {prop['bench_cpu_s']:.0f} s CPU).", "",
             "#### The levers, inside the training subjects", "",
             "Each row trains the decoding spotter on the five training subjects with one "
             "lever changed from the chosen settings and reports F1@0.5 (P, R) over their own "
             "ten recordings, each scored by pools of the other subject groups at the settings "
             "tuned on them (no test subject involved; the settings are tuned on the same "
             "held-out recordings, so these figures are optimistic by that choice, equally for "
             "every row); synthetic: the same on the synthetic streams of the held-out "
             "subjects (chained from their own segments, joins cut from their own "
             "recordings); rows: pool rows of the final model; CPU: the training's.", "",
             table(["lever", "what", "inner F1", "P", "R", "synthetic F1", "pool rows",
                    "CPU (s)"],
                   [[v["lever"], v["what"], f"{v['f1']:.3f}",
                     "-" if v["precision"] is None else f"{v['precision']:.3f}",
                     "-" if v["recall"] is None else f"{v['recall']:.3f}",
                     "-" if v["synthetic_f1"] is None else f"{v['synthetic_f1']:.3f}",
                     v["rows"], f"{v['cpu_s']:.0f}"] for v in lv]), "",
             "#### Recognition cost per frame", "",
             "The spotter alone (not the loop), CPU time per frame over the UTKinect sample "
             "capture `edge_app/data/sample_utkinect.mcap` (949 frames at 7.5 fps, subject 10) "
             "and over the same capture interpolated to 30 fps (3793 frames, the same motion), "
             "one run, one process: ", "",
             table(["spotter", "ms/frame at 7.5 fps", "ms/frame at 30 fps"], st["per_frame"]),
             "", ("The shipped model carries a stream model: the runtime uses its decoding "
                  "spotter (recognition.spotter auto)." if shipped_decodes else
                  "The shipped model carries no stream model (the runtime uses its proposal "
                  "spotter)."), ""]
    if st["selection"]:
        lines += ["Spotter thresholds chosen by leave-one-subject-out inside the training "
                  "subjects (F1@0.5):", "",
                  table(["min_confidence", "min_votes", "min_run", "inner F1"],
                        st["selection"]), ""]
    text = "\n".join(lines) + "\n"
    write_section("objects_streams", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
