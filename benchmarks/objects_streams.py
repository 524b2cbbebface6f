"""Object cue on KARD/Florence3D and action spotting on UTKinect's continuous recordings.

    python benchmarks/objects_streams.py [--select] [--model FILE] [--work DIR] [--levers N,N]
    python benchmarks/objects_streams.py --render   # the section from objects_streams.json only

Measures into benchmarks/objects_streams.json and renders the ``objects_streams`` section of
benchmarks/RESULTS.md from it (what the figures mean is written by hand below the section's
KEEP line); --work keeps each step's result there and a rerun with the same DIR resumes (a step
whose file exists is not run again).

1. Leave-one-subject-out on KARD and Florence3D (canonical15, variant ``best``) with the object
   cue ``none`` / ``oracle`` / ``noisy:0.2`` (the paper's with/without-object comparison).
2. UTKinect cross-subject stream spotting (PKU-MMD F1 at IoU 0.5, latency after each action's
   end): the voting spotter (retired from edge_app; ``benchmarks/voting_spotter.py``) and
   ``edge-app evaluate-stream`` with the decoding spotter, in its own process (wall and CPU
   time); the decoding spotter's levers, each measured inside the training subjects; the
   spotters' CPU per frame on the UTKinect sample capture (``--model``: also that model's).
   ``--select`` re-runs the choice of the voting spotter's thresholds by leave-one-subject-out
   inside the training subjects (about 10 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import inspect
import itertools
import json
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.common import (
    ROOT,
    SHARED,
    add_output_options,
    load_average,
    log,
    previous_run,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
    write_section,
)
from drivers.skeleton_dataset import SkeletonDataset, load
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.utkinect import import_utkinect
from edge_app.modelfile import TrainedModel
from edge_app.modelfile import load as load_model
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, run_protocol, splits
from edge_app.recognition.frame_features import FrameFeatureConfig
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.variants import make_classifier
from edge_app.runtime.checks import load_model as load_named_model
from edge_app.spotting import DecodingSpotter
from edge_app.spotting.stream_eval import read_frames, recordings, score
from edge_app.spotting.stream_model import StreamModel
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

NAME = "objects_streams"
CUES = ("none", "oracle", "noisy:0.2")
WAIT_KEYS = ("0.25", "0.5", "1.0")
TRAIN = {"1", "3", "5", "7", "9"}
# the levers whose models the per-frame table times (always trained)
TIMED = ("chosen", "3 exact search")


def spot_recording(ds: SkeletonDataset, seq_id: str, make_spotter: Callable[[], Any]
                   ) -> list[Any]:
    """Stream one recording frame by frame through a fresh spotter (the live code path)."""
    spotter = make_spotter()
    out: list[Any] = []
    for frame in read_frames(ds, seq_id):
        out.extend(spotter.push(frame))
    out.extend(spotter.finish())
    return out


def _step(keep: Path | None, name: str, fn: Callable[[], Any]) -> Any:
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


def cue_accuracies(samples: list[Sample], js: str, label: str = "") -> list[float]:
    """LOSO accuracy of variant ``best`` with each of :data:`CUES`."""
    folds = splits(samples, "loso")
    cache: dict[str, Any] = {}
    accs = []
    for cue in CUES:
        r = run_protocol(samples, folds, partial(make_classifier, "best", js), "ALL", "best",
                         cache=cache, object_cue=cue)
        accs.append(r.accuracy)
        log(f"  {label} {cue}: {100 * r.accuracy:.1f}%")
    return accs


def object_cue(work: Path) -> list[dict[str, Any]]:
    """Each dataset's sample count and accuracies (one per cue)."""
    rows = []
    for name, fn, src in (("KARD", import_kard, SHARED / "KARD"),
                          ("Florence3D", import_florence3d, SHARED / "Florence3D")):
        fn(src, work / name, progress=False)
        samples, js, _ = load_training_samples([work / name], "canonical15")
        rows.append({"dataset": name, "samples": len(samples),
                     "accuracy": cue_accuracies(samples, js, name)})
    return rows


def _model(samples: list[Sample], js: str, subjects: set[str], fps: float) -> NBNNClassifier:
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
# (name, what, options); each row's inner figure is what training deployed (the verifier's
# nested F1 where it kept the verifier, else the decoder's own)
LEVERS: list[tuple[str, str, StreamTraining]] = [
    ("base", "real recordings only, no delay limit", StreamTraining()),
    ("chosen", "2 synthetic passes (pools + tuning), late segments left out, verifier where "
     "it wins", DEFAULT),
    ("1 no synthetic streams", "", replace(DEFAULT, synthetic_per_subject=0)),
    ("1 synthetic: pools only", "settings tuned on the real recordings only",
     replace(DEFAULT, tune_synthetic=0)),
    ("1 synthetic: tuning only", "pools of the real recordings only",
     replace(DEFAULT, synthetic_pools=False)),
    ("1 synthetic ×4", "4 passes", replace(DEFAULT, synthetic_per_subject=4)),
    ("2 late segments reported", "no max delay", replace(DEFAULT, max_delay_s=None)),
    ("2 no refractory gap", "a repeat of the action just reported is a new action",
     replace(DEFAULT, held=(("refractory_s", 0.0),))),
    ("2 no verifier", "no logistic verifier of decoded segments (chosen: kept where its "
     "nested F1 wins)", replace(DEFAULT, verifier=False)),
    ("2 verifier without re-tuning", "the verifier on the decoder as tuned without it",
     replace(DEFAULT, verifier_tune=False)),
    ("2 no minimum confidence", "every final segment reported, whatever its margin",
     replace(DEFAULT, held=(("min_confidence", 0.0),))),
    ("2 no duration model", "duration weight 0 (only the duration bounds kept)",
     replace(DEFAULT, held=(("duration_weight", 0.0),))),
    ("3 background: 1000 k-means centres", "",
     _pools(background_rows=1000)),
    ("3 background: 1000 random frames", "",
     _pools(background_rows=1000, compress="random")),
    ("3 every pool: 500 random frames", "",
     _pools(background_rows=500, class_rows=500, compress="random")),
    ("3 exact search", "the reference for the chosen hnswlib graphs (M 16, ef 32)",
     _pools(search="exact")),
    ("4 lag 0.25 s", "", replace(DEFAULT, lag_s=0.25)),
    ("4 lag 1.0 s", "", replace(DEFAULT, lag_s=1.0, max_delay_s=1.1)),
    ("features: pose weight 0.5", "",
     _pools(features=FrameFeatureConfig(pose_weight=0.5))),
    ("features: + 2 s lag", "",
     _pools(features=FrameFeatureConfig(lags_s=(0.133, 0.5, 1.0, 2.0)))),
    ("features: body size over 10 s", "",
     _pools(features=FrameFeatureConfig(scale_s=10.0))),
]


def _lever_row(name: str, what: str, rep: Any, m: StreamModel, c0: float,
               t0: float) -> dict[str, Any]:
    """One lever's figures: what training deployed (the verifier's nested figures if kept)."""
    real = rep.inner["real"]
    verified = bool(rep.inner.get("verifier_kept"))
    return {"lever": name, "what": what, "f1": deployed_f1(rep),
            "precision": rep.inner["verifier_precision"] if verified else real["precision"],
            "recall": rep.inner["verifier_recall"] if verified else real["recall"],
            "rows": int(m.train.shape[0]),
            "verifier": rep.inner.get("verifier_features") if verified else None,
            "synthetic_f1": rep.inner.get("synthetic", {}).get("f1"),
            "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0,
            "params": rep.params}


def levers(samples: list[Sample], js: str, ds: SkeletonDataset, recs: dict[str, Any],
           subject: dict[str, str], keep: Path | None = None, which: set[str] | None = None
           ) -> tuple[list[dict[str, Any]], dict[str, StreamModel]]:
    """Each lever's inner F1 (training subjects only) and its training time (``which``: the
    levers to run by name, default all), and the models of :data:`TIMED` (always trained, for
    the per-frame cost)."""
    streams = [from_joints(subject[r], ds.joints(r), ds.fps,
                           [(g.label, g.start, g.end) for g in segs], name=r)
               for r, segs in recs.items() if subject[r] in TRAIN]
    tr = [s for s in samples if s.subject in TRAIN]
    cache = DescriptorCache()
    rows: list[dict[str, Any]] = []
    models: dict[str, StreamModel] = {}
    for name, what, opt in LEVERS:
        if which is not None and name not in which | set(TIMED):
            continue
        kept = None if keep is None else keep / f"lever {name}.json"
        if kept is not None and kept.exists() and name not in TIMED:
            rows.append(json.loads(kept.read_text()))
            log(f"  lever {name}: kept from {kept}")
            continue
        c0, t0 = time.process_time(), time.perf_counter()
        m, rep = train_stream_model(tr, streams, js, opt, cache=cache, progress=False)
        row = _lever_row(name, what, rep, m, c0, t0)
        if kept is not None:
            kept.write_text(json.dumps(row, indent=1, default=float) + "\n")
        rows.append(row)
        models[name] = m
        log(f"  lever {name}: inner F1 {row['f1']:.3f}, {row['rows']} rows")
    return rows, models


def voting(ds: SkeletonDataset, recs: dict[str, Any], subject: dict[str, str],
           samples: list[Sample], js: str, select: bool) -> dict[str, Any]:
    """The voting spotter on the test subjects' recordings (its default settings), and with
    ``select`` its thresholds chosen by leave-one-subject-out inside the training subjects."""
    from benchmarks.voting_spotter import VotingSpotter  # retired from edge_app (issue 24)

    out: dict[str, Any] = {"selection": []}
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
    out["settings"] = {k: p.default for k, p in
                       inspect.signature(VotingSpotter.__init__).parameters.items()
                       if p.default is not inspect.Parameter.empty}
    return out


def per_frame(spotters: list[tuple[str, Callable[[], Any]]]) -> list[list[Any]]:
    """CPU ms per frame of each spotter over the UTKinect sample capture (949 frames, 7.5 fps)
    and over the same capture interpolated to 30 fps, measured in one run."""
    from drivers import create_source
    from edge_app.data import sample_capture

    with create_source(f"replay:{sample_capture().with_name('sample_utkinect.mcap')}") as src:
        frames = list(src.frames())
    up = _upsample(frames, 4)
    rows = []
    for name, make in spotters:
        row: list[Any] = [name]
        for fr in (frames, up):
            sp = make()
            c0 = time.process_time()
            for f in fr:
                list(sp.push(f))
            list(sp.finish())
            row.append(1000 * (time.process_time() - c0) / len(fr))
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
            out.append(replace(a, seq=a.seq * k + i, t_ns=a.t_ns + (b.t_ns - a.t_ns) * i // k,
                               skeletons=(replace(sk, joints_m=j.astype(np.float32)),)))
    return out


def timed_spotters(models: dict[str, StreamModel], model_path: Path | None,
                   shipped: TrainedModel) -> list[tuple[str, Callable[[], Any]]]:
    """The decoding spotters the per-frame table times: the chosen lever's (hnsw) and its exact
    search, the ``--model`` file's and the shipped model's (where they carry one)."""
    out: list[tuple[str, Callable[[], Any]]] = [
        ("decoding (UTKinect cross-subject model, hnsw search)",
         lambda: DecodingSpotter(models["chosen"])),
        ("decoding (same, exact search)", lambda: DecodingSpotter(models["3 exact search"]))]
    files = [] if model_path is None else [(load_model(model_path), model_path.name)]
    for tm, label in [*files, (shipped, "shipped model")]:
        if tm.spotter is None or tm.spotter.kind != "decoding":
            continue
        part: StreamModel = tm.spotter.part
        if tm is not shipped:
            label += f": {part.train.shape[0]} pool rows"
        out.append((f"decoding ({label})", partial(DecodingSpotter, part)))
    return out


def stream(work: Path, select: bool, model_path: Path | None, keep: Path | None = None,
           which: set[str] | None = None) -> dict[str, Any]:
    """Every figure of the UTKinect part."""
    import_utkinect(SHARED / "UTKinect-Action3D", work / "utk", progress=False)
    ds = load(work / "utk")
    recs = recordings(ds)
    samples, js, _ = load_training_samples([work / "utk"], "native")
    subject = {s.id: s.subject for s in ds.sequences}
    out: dict[str, Any] = {"voting": _step(keep, "voting" + ("_select" if select else ""),
                                           lambda: voting(ds, recs, subject, samples, js,
                                                          select))}
    out["n_frames"] = sum(ds.joints(r).shape[0] for r in recs if subject[r] not in TRAIN)
    log("  evaluate-stream (the decoding spotter)")
    out["decoding"] = _step(keep, "decoding", lambda: _evaluate_stream(
        work / "utk", work / "decoding.json"))
    log(f"  decoding: F1 {out['decoding']['f1']:.3f} in {out['decoding']['bench_wall_s']:.0f} s")
    log("  levers, inside the training subjects")
    out["levers"], models = levers(samples, js, ds, recs, subject, keep, which)
    shipped = load_named_model("recogniser_everyday")
    out["shipped_spotter"] = None if shipped.spotter is None else shipped.spotter.kind
    out["per_frame"] = per_frame(timed_spotters(models, model_path, shipped))
    return out


def _row(name: str, sc: dict[str, Any], wall_s: float, cpu: str) -> list[Any]:
    return [name, f"{sc['f1']:.3f}", f"{sc['precision']:.3f}", f"{sc['recall']:.3f}",
            f"{sc['latency_s']:.2f}", sc["f1_at_iou"]["0.1"], sc["f1_at_iou"]["0.3"],
            sc["f1_at_iou"]["0.7"], sc["n_detections"], sc["n_ground_truth"], f"{wall_s:.1f}",
            cpu]


def _cls(v: dict[str, Any] | None) -> str:
    return "-" if v is None else f"{v['f1']:.2f} ({v['precision']:.2f}, {v['recall']:.2f})"


def _f3(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _met(ok: bool) -> str:
    return "met" if ok else "missed"


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (what they mean is in its hand-written tail)."""
    lines = ["## Object cue and continuous streams (`benchmarks/objects_streams.py`)", "",
             stamp_md(res["meta"]), ""]
    return "\n".join(lines + cue_md(res) + stream_md(res) + levers_md(res)
                     + per_frame_md(res)) + "\n"


def cue_md(res: dict[str, Any]) -> list[str]:
    return ["### Object cue (leave-one-subject-out, canonical15, variant `best`)", "",
            "Objects from `edge_app/datasets/objects.py` (drink → cup in KARD / bottle in "
            "Florence3D, phone call → cell phone, take umbrella → umbrella, every other action "
            "→ none). Models learn object-action pairs from the training folds; at test time "
            "the cue is absent, the annotation (oracle), or the annotation replaced by a wrong "
            "object or none with probability 0.2. The penalty (a class never seen with the "
            "object has its distance × 1.25) was set on these same LOSO runs, so the oracle "
            "and noisy figures are optimistic by that choice.", "",
            table(["dataset", "samples", "none %", "oracle %", "noisy:0.2 %"],
                  [[r["dataset"], r["samples"], *(f"{100 * a:.1f}" for a in r["accuracy"])]
                   for r in res["object_cue"]]), ""]


def stream_md(res: dict[str, Any]) -> list[str]:
    """The spotters on the test subjects' recordings, at other waits, per class; targets."""
    st = res["stream"]
    vote, dec = st["voting"], st["decoding"]
    vs = vote["settings"]
    load = res["meta"]["load"]
    lines = ["### UTKinect continuous recordings, cross-subject (train 1,3,5,7,9)", "",
             "Each spotter is trained on the labelled segments (and, for the decoding "
             "spotter, the continuous recordings) of the training subjects only and run "
             f"through the 10 test recordings ({st['n_frames']} frames). Latency: mean "
             "seconds from a matched action's end to its event. The decoding row is an "
             "`edge-app evaluate-stream` run in its own process; its wall and CPU time is the "
             "whole command (import, training with its inner validation, test). Load average "
             f"(1 min) at the start and end of the run: {_load1(load['start'])}, "
             f"{_load1(load['end'])} (2 cores shared with other work).", "",
             table(["spotter", "F1@0.5", "precision", "recall", "latency (s)", "F1@0.1",
                    "F1@0.3", "F1@0.7", "detections", "actions", "wall (s)", "CPU (s)"],
                   [_row(f"voting (stride {vs['stride_s']} s, min_confidence "
                         f"{vs['min_confidence']}, min_votes {vs['min_votes']}, min_run "
                         f"{vs['min_run']})", vote["score"], vote["wall_s"], "-"),
                    _row(f"decoding, lag {dec['options']['wait_s']} s", dec,
                         dec["bench_wall_s"], f"{dec['bench_cpu_s']:.0f}")]), "",
             f"Latency, max: voting {vote['score']['latency_max_s']:.2f} s, decoding "
             f"{dec['latency_max_s']:.2f} s. The decoding spotter's F1@0.5 at other lags "
             "(re-decoded):", "",
             table(["spotter", *(f"wait {k} s" for k in WAIT_KEYS)],
                   [["decoding", *(dec["f1_at_wait"].get(k, "-") for k in WAIT_KEYS)]]), "",
             "Per class, F1@0.5 (P, R):", "",
             table(["class", "voting F1 (P, R)", "decoding F1 (P, R)"],
                   [[k, _cls(vote["score"]["per_class"].get(k)), _cls(v)]
                    for k, v in dec["per_class"].items()]), "",
             "Targets (decoding spotter):", "",
             table(["target", "figure", ""],
                   [["F1@0.5 ≥ 0.8 with final events ≤ 0.5 s after the end (mean)",
                     f"{dec['f1']:.3f}, {dec['latency_s']:.2f} s",
                     _met(dec["f1"] >= 0.8 and dec["latency_s"] <= 0.5)],
                    ["`evaluate-stream` ≤ 120 s wall", f"{dec['bench_wall_s']:.0f} s "
                     f"({dec['bench_cpu_s']:.0f} s CPU)", _met(dec["bench_wall_s"] <= 120)]]),
             ""]
    if vote["selection"]:
        lines += ["Voting thresholds by leave-one-subject-out inside the training subjects "
                  "(F1@0.5):", "",
                  table(["min_confidence", "min_votes", "min_run", "inner F1"],
                        vote["selection"]), ""]
    return lines


def _load1(load: list[float] | None) -> str:
    return "not recorded" if not load else f"{load[0]:.1f}"


def levers_md(res: dict[str, Any]) -> list[str]:
    return ["#### The levers, inside the training subjects", "",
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
                  [[v["lever"], v["what"], f"{v['f1']:.3f}", _f3(v["precision"]),
                    _f3(v["recall"]), _f3(v["synthetic_f1"]), v["rows"], f"{v['cpu_s']:.0f}"]
                   for v in res["stream"]["levers"]]), ""]


def per_frame_md(res: dict[str, Any]) -> list[str]:
    st = res["stream"]
    return ["#### Recognition cost per frame", "",
            "The spotter alone (not the loop), CPU time per frame over the UTKinect sample "
            "capture `edge_app/data/sample_utkinect.mcap` (949 frames at 7.5 fps, subject 10) "
            "and over the same capture interpolated to 30 fps (3793 frames, the same motion), "
            "one run, one process. The shipped model's spotter: "
            f"{st['shipped_spotter'] or 'none'}.", "",
            table(["spotter", "ms/frame at 7.5 fps", "ms/frame at 30 fps"],
                  [[n, f"{a:.2f}", f"{b:.2f}"] for n, a, b in st["per_frame"]]), ""]


def measure(args: argparse.Namespace, which: set[str] | None) -> dict[str, Any]:
    """Every figure of the section (steps kept in ``args.work`` are read back)."""
    with tempfile.TemporaryDirectory() as tmp:
        log("object cue")
        cues = _step(args.work, "object_cue", lambda: object_cue(Path(tmp)))
        log("stream")
        st = stream(Path(tmp), args.select, args.model, args.work, which)
    return {"object_cue": cues, "stream": st}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--select", action="store_true",
                    help="also choose the voting spotter's thresholds (about 10 minutes)")
    ap.add_argument("--model", type=Path, default=None,
                    help="also time the decoding spotter of this model file (e.g. a test "
                         "build of edge-app train --recipe)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep each step's result in this folder and resume from it")
    ap.add_argument("--levers", default="",
                    help="comma list of lever names to run (default: all)")
    add_output_options(ap, "objects_streams")
    args = ap.parse_args()
    which = {x.strip() for x in args.levers.split(",") if x.strip()} or None
    unknown = (which or set()) - {n for n, *_ in LEVERS}
    if unknown:
        raise SystemExit(f"objects_streams: unknown levers {sorted(unknown)}; known: "
                         + ", ".join(n for n, *_ in LEVERS))
    if not args.render:
        if args.work is not None:
            args.work.mkdir(parents=True, exist_ok=True)
        warnings.simplefilter("ignore")
        command = "python benchmarks/objects_streams.py" + "".join(
            f" '{a}'" if " " in a else f" {a}" for a in sys.argv[1:])
        load0 = load_average()
        body = measure(args, which)
        res = {"meta": run_meta(command, load0), **body}
        save_results(NAME, res, args.out)
        archive = previous_run(NAME, args.out / "RESULTS.md", ("| spotter", "| lever"))
        write_section(NAME, render(res), args.out / "RESULTS.md", archive=archive)
        print(render(res))
        return 0
    print(render_section(NAME, render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
