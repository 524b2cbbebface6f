"""Camera-path skeletons (issue 25, item 2): leave-one-subject-out on KARD, Florence3D and
UTKinect segments, trained on Kinect skeletons and tested on Kinect skeletons or on the same
motion through the robot's camera path (``edge-app dataset camera-path``, seed 0, noise on),
then trained with camera-path augmentation (every training subject's camera-path copy added)
or on camera-path skeletons only, and the augmentation on/off chosen by leave-one-subject-out
inside each fold's training subjects, whose held-out inner subject is tested on its camera-path
skeletons. The test subject's skeletons (Kinect or camera path) never train nor choose.

One fixed variant (``--variant``), canonical15 joints, ``selection``'s linear engine (exact PCA
from per-subject sums, as ``pitch_per_person``). Missing joints are handled as the product's
fit and predict handle them (``descriptor.prepare``: frames without a person dropped, lost
joints interpolated in time); a camera-path segment that cannot be described (fewer than two
frames with a person, a joint lost throughout) trains nothing and, tested, counts as wrong
(the product would report no action for it).

    python benchmarks/camera_path_loso.py --imported flo=/tmp/ml_data/flo [--datasets flo]
    python benchmarks/camera_path_loso.py --streams KINECT.json CAMERA.json  # add the streams
    python benchmarks/camera_path_loso.py --render   # the section from the committed JSON only
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    SHARED,
    add_output_options,
    fmt_load,
    load_average,
    load_results,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from benchmarks.pitch_per_person import DATASETS, pct
from drivers.joints import joint_names
from drivers.skeleton_dataset import load as load_dataset
from edge_app.errors import EdgeAppError
from edge_app.pose.camera_path import CameraPathOptions, convert_dataset
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.descriptor import FeatureConfig, prepare
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.search import ExactSearch
from edge_app.recognition.selection import (
    _factor,
    _prep_key,
    _projection,
    _rows,
    _sum_stats,
    block_grams,
    channel_map,
)
from edge_app.recognition.variants import make_classifier, parse_variant

TARGET_POINTS = 3.0  # the issue's: camera path within 3 points of the Kinect-skeleton figure
# what each training setting fits on (the "_flip" mirror images are added with /mirror)
TRAIN_SETS = {"kinect": ("kinect",), "both": ("kinect", "camera"), "camera": ("camera",)}


@dataclass
class Source:
    """Raw rows of the describable samples of one copy (Kinect or camera path, maybe mirrored)."""

    rows: Any  # selection._Rows
    labels: npt.NDArray[np.intp]  # class index of each row
    subjects: npt.NDArray[np.intp]  # subject index of each row
    samples: npt.NDArray[np.intp]  # index (into the Kinect samples) of each described sample


@dataclass
class Engine:
    """Both copies of every sample under one variant's prepare options; ``sample_*``: of the
    Kinect samples, which every test is counted over."""

    sources: dict[str, Source]  # kinect, camera (+ kinect_flip, camera_flip with /mirror)
    subject_names: list[str]
    sample_label: npt.NDArray[np.intp]
    sample_subject: npt.NDArray[np.intp]
    cfg: FeatureConfig
    mirror: bool
    n_joints: int
    undescribed: list[str]  # ids of the camera-path samples that cannot be described


def describable(samples: Sequence[Sample], js: str, cfg: FeatureConfig) -> list[int]:
    """Indices of the samples ``prepare`` (the product's fit and predict) can describe."""
    keep = []
    for i, s in enumerate(samples):
        try:
            prepare(s.joints, js, cfg)
        except EdgeAppError:
            continue
        keep.append(i)
    return keep


def engine(kinect: Sequence[Sample], camera: Sequence[Sample], variant: str, js: str
           ) -> Engine:
    """The engine of the Kinect samples and their camera-path copies (matched by id)."""
    var = parse_variant(variant)
    prep = _prep_key(var.features)
    by_id = {s.id: s for s in camera}
    missing = [s.id for s in kinect if s.id not in by_id]
    if missing:
        raise ValueError(f"the camera-path copy lacks {len(missing)} segments ({missing[:3]}); "
                         "convert the dataset again")
    cam = [by_id[s.id] for s in kinect]
    subjects = sorted({s.subject for s in kinect}, key=lambda x: (len(x), x))
    classes = sorted({s.label for s in kinect})
    kept = {"kinect": list(range(len(kinect))), "camera": describable(cam, js, prep)}
    copies = {"kinect": kinect, "camera": cam}
    sources = {}
    for key in ("kinect", "camera"):
        group = [copies[key][i] for i in kept[key]]
        for flip in (False, True) if var.mirror else (False,):
            rows = _rows(group, js, prep, flip, "subject")
            sources[key + ("_flip" if flip else "")] = Source(
                rows, np.repeat([classes.index(s.label) for s in group], rows.counts),
                np.repeat([subjects.index(s.subject) for s in group], rows.counts),
                np.array(kept[key], np.intp))
    return Engine(sources, subjects, np.array([classes.index(s.label) for s in kinect], np.intp),
                  np.array([subjects.index(s.subject) for s in kinect], np.intp),
                  var.features, var.mirror, len(joint_names(js)),
                  [cam[i].id for i in sorted(set(range(len(cam))) - set(kept["camera"]))])


def train_keys(e: Engine, train_set: str) -> list[str]:
    """The sources a training setting fits on."""
    return [k + f for k in TRAIN_SETS[train_set] for f in ("", *(("_flip",) if e.mirror else ()))]


def training_rows(e: Engine, keys: Sequence[str], train: Sequence[int]) -> dict[str, Any]:
    """Per source, the indices of its rows that subjects ``train`` give (nothing else trains)."""
    return {k: np.flatnonzero(np.isin(e.sources[k].subjects, train)) for k in keys}


def class_costs(e: Engine, train_set: str, train: Sequence[int], test: int, test_on: str
                ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """NBNN video-to-class costs (n, n_classes present) of the describable samples of subject
    ``test`` in copy ``test_on`` by the model fitted on ``train_set`` of subjects ``train`` (PCA
    from their sums only); the class indices of the columns; those samples' indices."""
    keys = train_keys(e, train_set)
    names = [e.subject_names[i] for i in train]
    parts = [e.sources[k].rows.stats[x] for k in keys for x in names
             if x in e.sources[k].rows.stats]
    mean, lroot, n = _factor(*_sum_stats(parts))
    d = channel_map(e.cfg, e.n_joints).shape[0]
    with threadpool_limits(1):
        proj = _projection(lroot, n, block_grams(e.cfg, e.n_joints), d, 128)
    p32, offset = proj.astype(np.float32), (mean @ proj).astype(np.float32)
    picked = training_rows(e, keys, train)
    w = np.concatenate([e.sources[k].rows.w[picked[k]] for k in keys])
    lab = np.concatenate([e.sources[k].labels[picked[k]] for k in keys])
    order = np.argsort(lab, kind="stable")
    present, starts = np.unique(lab[order], return_index=True)
    src = e.sources[test_on]
    mine = np.flatnonzero(e.sample_subject[src.samples] == test)  # positions in src
    if mine.size == 0:
        return np.empty((0, len(present)), np.float32), present, np.empty(0, np.intp)
    rows = np.concatenate([np.arange(src.rows.starts[i], src.rows.starts[i] + src.rows.counts[i])
                           for i in mine])
    q = src.rows.w[rows] @ p32 - offset
    dist = ExactSearch(w[order] @ p32 - offset, starts.astype(np.intp)).min_sq_dist(q)
    counts = src.rows.counts[mine]
    seg = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    return np.add.reduceat(dist, seg, axis=0) / counts[:, None], present, src.samples[mine]


def predict(e: Engine, train_set: str, train: Sequence[int], test: int, test_on: str
            ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Class index predicted for each describable sample of subject ``test`` in copy
    ``test_on`` (``class_costs``), and those samples' indices."""
    costs, present, idx = class_costs(e, train_set, train, test, test_on)
    return present[np.argmin(costs, axis=1)], idx


def correct(e: Engine, train_set: str, train: Sequence[int], test: int, test_on: str) -> int:
    """Samples of subject ``test`` classified right (an undescribable one is wrong)."""
    pred, idx = predict(e, train_set, train, test, test_on)
    return int(np.sum(pred == e.sample_label[idx]))


def loso(e: Engine, subjects: Sequence[int], train_set: str, test_on: str) -> float:
    """Pooled leave-one-subject-out accuracy over these subjects' samples."""
    hits = sum(correct(e, train_set, [x for x in subjects if x != h], h, test_on)
               for h in subjects)
    return hits / int(np.isin(e.sample_subject, subjects).sum())


ROWS = (("kinect_kinect", "kinect", "kinect"), ("kinect_camera", "kinect", "camera"),
        ("both_camera", "both", "camera"), ("camera_camera", "camera", "camera"),
        ("both_kinect", "both", "kinect"))


def choose(e: Engine, train: Sequence[int]) -> tuple[bool, dict[bool, float]]:
    """Augmentation on or off by LOSO inside subjects ``train``, each inner held-out subject
    tested on its camera-path skeletons (ties: off)."""
    scores = {on: loso(e, train, "both" if on else "kinect", "camera") for on in (False, True)}
    return scores[True] > scores[False], scores


def chosen(e: Engine) -> dict[str, Any]:
    """Per outer fold the inner choice over its training subjects and the held-out subject's
    camera-path result under it."""
    everyone = list(range(len(e.subject_names)))
    folds, t0, hits = [], time.perf_counter(), 0
    for h in everyone:
        train = [x for x in everyone if x != h]
        pick, scores = choose(e, train)
        n_test = int(np.sum(e.sample_subject == h))
        got = {on: correct(e, "both" if on else "kinect", train, h, "camera")
               for on in (False, True)}
        hits += got[pick]
        folds.append({"test_subject": e.subject_names[h], "inner_off": scores[False],
                      "inner_on": scores[True], "augment": pick, "test_off": got[False] / n_test,
                      "test_on": got[True] / n_test, "n_test": n_test})
        log(f"    fold {e.subject_names[h]}: inner off {pct(scores[False])} / on "
            f"{pct(scores[True])} → {'on' if pick else 'off'}")
    return {"accuracy": hits / len(e.sample_label), "wall_s": time.perf_counter() - t0,
            "folds": folds}


def check_fit_path(kinect: list[Sample], camera: list[Sample], e: Engine, variant: str, js: str
                   ) -> dict[str, Any]:
    """The engine against ``NBNNClassifier.fit`` on Kinect skeletons (randomized PCA) on the
    first LOSO fold, tested on the held-out subject's describable camera-path segments."""
    h = 0
    train = [s for s in kinect if s.subject != e.subject_names[h]]
    cam = {s.id: s for s in camera}
    src = e.sources["camera"]
    idx = src.samples[e.sample_subject[src.samples] == h]
    ref = make_classifier(variant, js).fit([s.joints for s in train], [s.label for s in train])
    pred = ref.predict([cam[kinect[i].id].joints for i in idx])
    truth = np.array([kinect[i].label for i in idx])
    mine = correct(e, "kinect", list(range(1, len(e.subject_names))), h, "camera")
    return {"subject": e.subject_names[h], "n_test": len(idx), "engine": mine / len(idx),
            "fit": float(np.mean(pred == truth))}


def no_person_share(samples: Sequence[Sample]) -> float:
    """Fraction of the segments' frames where the tracker gave no person (all joints NaN)."""
    n = sum(len(s.joints) for s in samples)
    empty = sum(int((~np.isfinite(s.joints).any(axis=(1, 2))).sum()) for s in samples)
    return empty / max(1, n)


def lost_joint_share(samples: Sequence[Sample], js: str) -> dict[str, float]:
    """Per joint, the fraction of the segments' frames where it is missing (NaN)."""
    lost = sum((~np.isfinite(s.joints).all(axis=2)).sum(axis=0) for s in samples)
    n = sum(len(s.joints) for s in samples)
    return {name: float(v) / max(1, n) for name, v in zip(joint_names(js), lost, strict=True)}


def measure_dataset(kinect_root: Path, camera_root: Path, variant: str, inner: bool
                    ) -> dict[str, Any]:
    kinect, js, _ = load_training_samples([kinect_root], "canonical15")
    camera, _, _ = load_training_samples([camera_root], "canonical15")
    t = time.perf_counter()
    e = engine(kinect, camera, variant, js)
    t_rows = time.perf_counter() - t
    log(f"  {len(kinect)} segments, {len(e.subject_names)} subjects, variant {variant}, "
        f"{len(e.undescribed)} camera-path segments undescribable")
    out: dict[str, Any] = {"n": len(kinect), "classes": len(set(e.sample_label.tolist())),
                           "subjects": len(e.subject_names), "undescribed": e.undescribed,
                           "no_person_share": no_person_share(camera),
                           "lost_joints": lost_joint_share(camera, js), "rows_s": t_rows,
                           "fit_check": check_fit_path(kinect, camera, e, variant, js)}
    log(f"  check on one fold: {out['fit_check']}")
    everyone = list(range(len(e.subject_names)))
    for key, train_set, test_on in ROWS:
        t = time.perf_counter()
        acc = loso(e, everyone, train_set, test_on)
        wall = time.perf_counter() - t
        out[key] = {"accuracy": acc, "wall_s": wall}
        log(f"    train {train_set} → test {test_on}: {pct(acc)}% ({wall:.0f} s)")
    if inner:
        out["chosen"] = chosen(e)
        log(f"    augmentation chosen inside the training subjects: "
            f"{pct(out['chosen']['accuracy'])}%")
    return out


def converted(src: Path, dest: Path) -> Path:
    """``dest``, the camera path (seed 0, noise on) of ``src``: reused when it holds every
    sequence of ``src``, else written (to DEST.partial, then renamed)."""
    if (dest / "dataset.json").is_file():
        if len(load_dataset(dest).sequences) == len(load_dataset(src).sequences):
            return dest
        raise ValueError(f"{dest} is not the complete camera path of {src}; delete it")
    partial = dest.with_name(dest.name + ".partial")
    log(f"  converting {src} → {dest} (camera path, seed 0, noise on)")
    if partial.exists():
        import shutil

        shutil.rmtree(partial)
    log("  " + convert_dataset(src, partial, CameraPathOptions(seed=0, noise=True),
                               progress=False).format())
    partial.rename(dest)
    return dest


def gap_points(r: dict[str, Any], key: str) -> float:
    """Kinect → Kinect accuracy minus row ``key``'s, in points."""
    return 100 * (r["kinect_kinect"]["accuracy"] - r[key]["accuracy"])


def _met(points: float) -> str:
    return f"{points:+.1f} ({'met' if points <= TARGET_POINTS + 1e-9 else 'missed'})"


def _chosen(r: dict[str, Any]) -> str:
    c = r.get("chosen")
    if c is None:
        return "—"
    on = sum(f["augment"] for f in c["folds"])
    return f"{pct(c['accuracy'])} (on in {on}/{len(c['folds'])})"


def _inner(r: dict[str, Any]) -> str:
    c = r.get("chosen")
    if c is None:
        return "—"
    return (f"{pct(float(np.mean([f['inner_off'] for f in c['folds']])))} / "
            f"{pct(float(np.mean([f['inner_on'] for f in c['folds']])))}")


def _most_lost(share: dict[str, float]) -> str:
    top = sorted(share.items(), key=lambda kv: -kv[1])[:4]
    return ", ".join(f"{k} {100 * v:.0f}" for k, v in top)


def render_streams(s: dict[str, Any]) -> list[str]:
    """The continuous-stream rows (``edge-app evaluate-stream``'s JSON of each copy)."""
    rows = [[name, s[k]["command"], f"{s[k]['f1']:.3f}", f"{s[k]['precision']:.3f}",
             f"{s[k]['recall']:.3f}", f"{s[k]['wall_s']:.0f}"]
            for k, name in (("kinect", "Kinect skeletons"), ("camera", "camera path"))]
    diff = s["kinect"]["f1"] - s["camera"]["f1"]
    return ["UTKinect continuous recordings, cross-subject (odd subjects train, even test; "
            "each copy trained and tested on its own skeletons, the decoder and verifier "
            "validated inside the training subjects as the command does):", "",
            table(["skeletons", "command", "F1@0.5", "precision", "recall", "wall s"], rows),
            "", f"Kinect − camera path F1@0.5: {diff:+.3f} (target ≤ 0.05: "
            f"{'met' if diff <= 0.05 + 1e-9 else 'missed'}).", ""]


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (conclusions are below its KEEP line)."""
    lines = ["## Camera-path skeletons, camera-path augmentation "
             "(`benchmarks/camera_path_loso.py`)",
             "", stamp_md(res["meta"]), "",
             "Load average (1/5/15 min) at the start and end: "
             f"{fmt_load(res['meta']['load']['start'])}; {fmt_load(res['meta']['load']['end'])}.",
             "",
             "Leave-one-subject-out on every labelled segment (canonical15), pooled over the "
             f"folds, one fixed variant `{res['variant']}` (not `auto`: its selection of 28+ "
             "candidates by inner LOSO in every fold, and again inside every inner fold for the "
             "augmentation choice, would take hours on this 2-core machine). *Camera path*: the "
             "same segments through `edge-app dataset camera-path` (seed 0, noise on: MoveNet "
             "keypoints with 2D error, lost keypoints, rendered depth, the runtime's tracker). "
             "*Train A → test B*: fitted on skeletons A of the other subjects, tested on the "
             "held-out subject's skeletons B; *both*: each training segment as Kinect and as "
             "camera-path skeletons. *Chosen*: augmentation on (both) or off (Kinect) by LOSO "
             "inside each fold's training subjects, the inner held-out subject tested on its "
             "camera-path skeletons (ties: off); *inner off / on*: the mean over the folds of "
             "that inner accuracy. Missing joints as the product's fit and predict handle them "
             "(`descriptor.prepare`: frames without a person dropped, lost joints interpolated); "
             "a camera-path segment that cannot be described (a joint missing in every frame) "
             "trains nothing and counts as wrong, as the runtime reports no action for it; "
             "*describable segments only*: the same hits over the others.", ""]
    rows = []
    for key in res["order"]:
        r = res[key]
        described = r["n"] / (r["n"] - len(r["undescribed"]))
        rows.append([r["name"], r["n"], pct(r["kinect_kinect"]["accuracy"]),
                     pct(r["kinect_camera"]["accuracy"]),
                     pct(r["kinect_camera"]["accuracy"] * described),
                     _met(gap_points(r, "kinect_camera")),
                     pct(r["both_camera"]["accuracy"]), pct(r["camera_camera"]["accuracy"]),
                     _chosen(r), _inner(r),
                     _met(gap_points(r, "chosen")) if "chosen" in r else "—",
                     pct(r["both_kinect"]["accuracy"])])
    lines += [table(["dataset", "segments", "Kinect → Kinect %", "Kinect → camera %",
                     "Kinect → camera, describable segments only %",
                     "today's gap, points (target ≤ 3)", "both → camera %", "camera → camera %",
                     "chosen → camera %", "inner off / on %",
                     "gap with the choice, points (target ≤ 3)", "both → Kinect %"], rows), ""]
    rows = [[res[k]["name"], res[k]["subjects"], len(res[k]["undescribed"]),
             f"{100 * res[k]['no_person_share']:.1f}", _most_lost(res[k]["lost_joints"]),
             ", ".join(res[k]["undescribed"][:4]) + (" …" if len(res[k]["undescribed"]) > 4
                                                     else "")]
            for k in res["order"]]
    lines += ["The camera-path copies:", "",
              table(["dataset", "subjects", "segments not describable", "frames without a "
                     "person %", "joints most often missing, % of frames", "those segments"],
                    rows), ""]
    rows = [[res[k]["name"], f"{res[k]['rows_s']:.0f}",
             *[f"{res[k][m]['wall_s']:.1f}" for m, _, _ in ROWS],
             f"{res[k]['chosen']['wall_s']:.0f}" if "chosen" in res[k] else "—"]
            for k in res["order"]]
    lines += ["Wall seconds (raw rows of both copies computed once per dataset; the choice runs "
              "a LOSO inside every fold):", "",
              table(["dataset", "rows", *[f"{t} → {o}" for _, t, o in ROWS], "chosen"], rows),
              ""]
    if "streams" in res:
        lines += render_streams(res["streams"])
    lines += ["The figures come from `selection`'s linear engine (exact PCA from per-subject "
              "sums, what `auto` uses); `NBNNClassifier.fit` on Kinect skeletons (randomized "
              "PCA) on the first fold, tested on the held-out subject's describable camera-path "
              "segments: " + "; ".join(
                  f"{res[k]['name']} subject {res[k]['fit_check']['subject']} "
                  f"({res[k]['fit_check']['n_test']} segments): engine "
                  f"{pct(res[k]['fit_check']['engine'])} %, fit {pct(res[k]['fit_check']['fit'])}"
                  " %" for k in res["order"])
              + f". Total wall time {res['total_wall_s'] / 60:.0f} min (conversions "
              f"{res.get('convert_wall_s', 0.0) / 60:.0f} min of it)."]
    return "\n".join(lines) + "\n"


def stream_entry(path: Path, folder: str) -> dict[str, Any]:
    """What the section shows of one ``edge-app evaluate-stream FOLDER --json`` file."""
    doc = json.loads(path.read_text())
    return {"command": f"`edge-app evaluate-stream {folder} --json OUT --no-progress`",
            "f1": doc["f1"], "precision": doc["precision"], "recall": doc["recall"],
            "wall_s": doc["wall_s"], "dataset": doc["dataset"], "protocol": doc["protocol"]}


def measure(args: argparse.Namespace) -> None:
    """Convert (or reuse) every dataset's camera path, then measure each; saved after each."""
    command = "python benchmarks/camera_path_loso.py" + "".join(f" {a}" for a in sys.argv[1:])
    load0, t0 = load_average(), time.perf_counter()
    given = dict(x.split("=", 1) for x in args.imported)
    old = load_results("camera_path_loso", args.out) if args.resume else {}
    res: dict[str, Any] = {k: v for k, v in old.items() if k in DATASETS}
    order = [k.strip() for k in args.datasets.split(",") if k.strip()]
    t_convert = old.get("convert_wall_s", 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        for key in order:
            if key in res:
                continue
            name, importer, src = DATASETS[key]
            log(name)
            root = Path(given[key]) if key in given else Path(tmp) / key
            if key not in given:
                importer(SHARED / src, root, progress=False)
            t = time.perf_counter()
            cam = converted(root, args.campath / key)
            t_convert += time.perf_counter() - t
            res[key] = {"name": name, "kinect_dir": str(root), "camera_dir": str(cam),
                        **measure_dataset(root, cam, args.variant, not args.no_inner)}
            save_results("camera_path_loso", {
                "meta": run_meta(command, load0), **res, "order": [k for k in order if k in res],
                "variant": args.variant, "convert_wall_s": t_convert,
                "total_wall_s": time.perf_counter() - t0 + old.get("total_wall_s", 0.0)},
                args.out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imported", action="append", default=[], metavar="NAME=DIR",
                    help="an imported copy (NAME: flo, utk, kard) instead of importing")
    ap.add_argument("--campath", type=Path, default=Path("/tmp/campath"), metavar="DIR",
                    help="folder of the camera-path copies DIR/NAME (made when missing)")
    ap.add_argument("--datasets", default="flo,utk,kard", help="which, in order (flo,utk,kard)")
    ap.add_argument("--variant", default="nf+td+co/fcc2/mirror")
    ap.add_argument("--no-inner", action="store_true", help="skip the inner on/off choice")
    ap.add_argument("--resume", action="store_true",
                    help="keep the datasets already in OUT/camera_path_loso.json")
    ap.add_argument("--streams", nargs=2, type=Path, metavar=("KINECT", "CAMERA"),
                    help="add the UTKinect stream figures: evaluate-stream --json files of the "
                    "Kinect and camera-path copies (measures nothing else)")
    add_output_options(ap, "camera_path_loso")
    args = ap.parse_args()
    if args.streams:
        res = load_results("camera_path_loso", args.out)
        utk = res["utk"]
        res["streams"] = {k: stream_entry(p, utk[f"{k}_dir"])
                          for k, p in zip(("kinect", "camera"), args.streams, strict=True)}
        save_results("camera_path_loso", res, args.out)
    elif not args.render:
        warnings.simplefilter("ignore")
        measure(args)
    print(render_section("camera_path_loso", render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
