"""Per-person camera pitch (issue 26, lever 2): leave-one-subject-out on KARD, Florence3D and
UTKinect segments where every subject is seen by a camera of its own pitch and height, without
and with training-time view augmentation (``NBNNClassifier(augment_views=N)``), and augmentation
on/off chosen by leave-one-subject-out inside each fold's training subjects.

The benchmark (built from the shared datasets, as the cross-view split is for NW-UCLA): the
subjects, in order, get pitches 0/10/20/30° in turn and a height drawn in 0.8-1.5 m (seeded by
the subject's rank); ``viewpoint.seen_from`` re-views every segment of a subject from its
camera. Every subject, training or test, is seen from its own camera, as every robot in a home
sees its person from its own. One fixed variant (``--variant``), canonical15 joints.

    python benchmarks/pitch_per_person.py --imported flo=/tmp/ml_data/flo [--datasets flo]
    python benchmarks/pitch_per_person.py --render   # the section from the committed JSON only
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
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
from drivers.joints import joint_names
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.utkinect import import_utkinect
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.descriptor import FeatureConfig
from edge_app.recognition.evaluation import Sample, splits
from edge_app.recognition.geometry import levelled, up_from_attitude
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
from edge_app.recognition.viewpoint import CameraView, augmented_views, seen_from

DATASETS = {"flo": ("Florence3D", import_florence3d, "Florence3D"),
            "utk": ("UTKinect", import_utkinect, "UTKinect-Action3D"),
            "kard": ("KARD", import_kard, "KARD")}
PITCHES_DEG = (0, 10, 20, 30)
SEED = 26
LEVEL_ERROR_DEG = 2.0  # sd of a calibration's pitch and roll error (the floor fit's)


def subject_views(samples: Sequence[Sample]) -> dict[str, CameraView]:
    """Each subject's camera: pitches 0/10/20/30° in turn over the sorted subjects, a height in
    0.8-1.5 m drawn from a generator seeded by (SEED, rank)."""
    subjects = sorted({s.subject for s in samples}, key=lambda x: (len(x), x))
    return {s: CameraView(math.radians(PITCHES_DEG[i % len(PITCHES_DEG)]), 0.0,
                          float(np.random.default_rng([SEED, i]).uniform(0.8, 1.5)))
            for i, s in enumerate(subjects)}


def per_person_pitch(samples: Sequence[Sample]) -> list[Sample]:
    views = subject_views(samples)
    return [replace(s, joints=seen_from(s.joints, views[s.subject])) for s in samples]


def levelled_by_calibration(pitched: Sequence[Sample], views: dict[str, CameraView]
                            ) -> tuple[list[Sample], dict[str, tuple[float, float]]]:
    """What the runtime does with a calibration (``recognition.level``): each subject's
    skeletons levelled by its camera's attitude as the calibration measured it, pitch and roll
    off by N(0, LEVEL_ERROR_DEG) drawn per subject; and those errors (degrees)."""
    errors, ups = {}, {}
    for i, (subject, v) in enumerate(sorted(views.items(), key=lambda x: (len(x[0]), x[0]))):
        e = np.random.default_rng([SEED, 1000 + i]).normal(0.0, LEVEL_ERROR_DEG, 2)
        errors[subject] = (float(e[0]), float(e[1]))
        ups[subject] = up_from_attitude(v.pitch_rad + math.radians(e[0]),
                                        v.roll_rad + math.radians(e[1]))
    return [replace(s, joints=levelled(s.joints, ups[s.subject])) for s in pitched], errors


@dataclass
class Engine:
    """Raw rows of every sample under one variant's prepare options (``selection``'s linear
    engine: block normalisation and PCA from per-subject sums, so each fold costs its NBNN
    search): the originals, their mirror images, their N views and the views' mirror images."""

    sources: dict[str, Any]  # "orig", "flip", "views", "views_flip" → selection._Rows
    labels: dict[str, npt.NDArray[np.intp]]  # class index of each row
    subjects: dict[str, npt.NDArray[np.intp]]  # subject index of each row
    subject_names: list[str]
    sample_label: npt.NDArray[np.intp]
    sample_subject: npt.NDArray[np.intp]
    cfg: FeatureConfig
    mirror: bool
    n_joints: int


def engine(samples: Sequence[Sample], variant: str, js: str, n_views: int) -> Engine:
    var = parse_variant(variant)
    prep = _prep_key(var.features)
    subjects = sorted({s.subject for s in samples}, key=lambda x: (len(x), x))
    classes = sorted({s.label for s in samples})
    viewed = [replace(s, joints=v) for s in samples
              for v in augmented_views(s.joints, n_views, 0)]
    sets = {"orig": (samples, False), **({"views": (viewed, False)} if viewed else {})}
    if var.mirror:
        sets |= {"flip": (samples, True), **({"views_flip": (viewed, True)} if viewed else {})}
    sources, labels, subj = {}, {}, {}
    for key, (group, flip) in sets.items():
        rows = _rows(group, js, prep, flip, "subject")
        sources[key] = rows
        labels[key] = np.repeat([classes.index(s.label) for s in group], rows.counts)
        subj[key] = np.repeat([subjects.index(s.subject) for s in group], rows.counts)
    return Engine(sources, labels, subj, subjects,
                  np.array([classes.index(s.label) for s in samples], np.intp),
                  np.array([subjects.index(s.subject) for s in samples], np.intp),
                  var.features, var.mirror, len(joint_names(js)))


def class_costs(e: Engine, train: Sequence[int], test: int, augment: bool
                ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.intp]]:
    """NBNN video-to-class costs (n_test, n_classes present) of subject ``test``'s samples by
    the model fitted on subjects ``train`` (indices into ``e.subject_names``), with their views
    when ``augment``; and the class indices of the columns."""
    keys = ["orig", *(["flip"] if e.mirror else [])]
    keys += [k for k in ("views", "views_flip") if augment and k in e.sources]
    names = [e.subject_names[i] for i in train]
    mean, lroot, n = _factor(*_sum_stats([e.sources[k].stats[x] for k in keys for x in names]))
    d = channel_map(e.cfg, e.n_joints).shape[0]
    with threadpool_limits(1):
        proj = _projection(lroot, n, block_grams(e.cfg, e.n_joints), d, 128)
    p32, offset = proj.astype(np.float32), (mean @ proj).astype(np.float32)
    w = np.concatenate([e.sources[k].w for k in keys])
    lab = np.concatenate([e.labels[k] for k in keys])
    keep = np.isin(np.concatenate([e.subjects[k] for k in keys]), train)
    rows = np.flatnonzero(keep)[np.argsort(lab[keep], kind="stable")]
    present, starts = np.unique(lab[rows], return_index=True)
    orig = e.sources["orig"]
    tests = np.flatnonzero(e.sample_subject == test)
    q = orig.w[np.flatnonzero(e.subjects["orig"] == test)] @ p32 - offset
    dist = ExactSearch(w[rows] @ p32 - offset, starts.astype(np.intp)).min_sq_dist(q)
    counts = orig.counts[tests]
    seg = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    return np.add.reduceat(dist, seg, axis=0) / counts[:, None], present


def correct(e: Engine, train: Sequence[int], test: int, augment: bool) -> int:
    """Test samples of subject ``test`` classified right (``class_costs``)."""
    costs, present = class_costs(e, train, test, augment)
    pred = present[np.argmin(costs, axis=1)]
    return int(np.sum(pred == e.sample_label[e.sample_subject == test]))


def loso(e: Engine, subjects: Sequence[int], augment: bool) -> float:
    """Pooled leave-one-subject-out accuracy over these subjects' samples."""
    hits = sum(correct(e, [x for x in subjects if x != h], h, augment) for h in subjects)
    return hits / int(np.isin(e.sample_subject, subjects).sum())


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t = time.perf_counter()
    return fn(), time.perf_counter() - t


def evaluate_set(samples: list[Sample], variant: str, js: str, n_views: int, inner: bool
                 ) -> dict[str, Any]:
    """Off and on by plain LOSO, and (``inner``) per outer fold the inner LOSO on/off over its
    training subjects, the setting it picks and the held-out subject's result under it."""
    e, t_rows = timed(lambda: engine(samples, variant, js, n_views))
    everyone = list(range(len(e.subject_names)))
    out: dict[str, Any] = {"rows_s": t_rows}
    for key, on in (("off", False), ("on", True)):
        acc, wall = timed(lambda on=on: loso(e, everyone, on))
        out[key] = {"accuracy": acc, "wall_s": wall}
        log(f"    augment {key}: {100 * acc:.1f}% ({wall:.0f} s)")
    if not inner:
        return out
    folds, t0, hits = [], time.perf_counter(), 0
    for h in everyone:
        train = [x for x in everyone if x != h]
        assert h not in train  # the choice sees the training subjects only
        scores = {on: loso(e, train, on) for on in (False, True)}
        pick = scores[True] > scores[False]  # ties: no augmentation
        n_test = int(np.sum(e.sample_subject == h))
        got = {on: correct(e, train, h, on) for on in (False, True)}
        hits += got[pick]
        folds.append({"test_subject": e.subject_names[h], "inner_off": scores[False],
                      "inner_on": scores[True], "augment": pick,
                      "test_off": got[False] / n_test, "test_on": got[True] / n_test,
                      "n_test": n_test})
        log(f"    fold {e.subject_names[h]}: inner off {100 * scores[False]:.1f} / on "
            f"{100 * scores[True]:.1f} → {'on' if pick else 'off'}")
    out["chosen"] = {"accuracy": hits / len(samples), "wall_s": time.perf_counter() - t0,
                     "folds": folds}
    log(f"    augmentation chosen inside the training subjects: "
        f"{100 * out['chosen']['accuracy']:.1f}%")
    return out


def check_fit_path(samples: list[Sample], variant: str, js: str, n_views: int
                   ) -> dict[str, Any]:
    """The engine against ``NBNNClassifier.fit`` with ``augment_views`` (randomized PCA) on the
    first LOSO fold: both accuracies on the held-out subject and how many predictions agree."""
    train, test = splits(samples, "loso")[0]
    e = engine(samples, variant, js, n_views)
    h = e.subject_names.index(samples[test[0]].subject)
    mine = correct(e, [x for x in range(len(e.subject_names)) if x != h], h, True)
    ref = make_classifier(variant, js, augment_views=n_views).fit(
        [samples[i].joints for i in train], [samples[i].label for i in train])
    pred = ref.predict([samples[i].joints for i in test])
    truth = np.array([samples[i].label for i in test])
    return {"subject": e.subject_names[h], "n_test": len(test), "engine": mine / len(test),
            "fit": float(np.mean(pred == truth))}


def measure_dataset(root: Path, variant: str, n_views: int, inner: bool) -> dict[str, Any]:
    samples, js, _ = load_training_samples([root], "canonical15")
    pitched = per_person_pitch(samples)
    views = subject_views(samples)
    log(f"  {len(samples)} segments, {len(views)} subjects, variant {variant}")
    out: dict[str, Any] = {"n": len(samples), "classes": len({s.label for s in samples}),
                           "subjects": {k: v.to_json() for k, v in views.items()},
                           "fit_check": check_fit_path(pitched, variant, js, n_views)}
    log(f"  check on one fold: {out['fit_check']}")
    level, errors = levelled_by_calibration(pitched, views)
    out["level_errors_deg"] = errors
    for key, data in (("untilted", samples), ("pitched", pitched), ("levelled", level)):
        log(f"  {key}")
        out[key] = evaluate_set(data, variant, js, n_views, inner)
    return out


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def _chosen(block: dict[str, Any]) -> str:
    c = block.get("chosen")
    if c is None:
        return "—"
    on = sum(f["augment"] for f in c["folds"])
    return f"{pct(c['accuracy'])} (on in {on}/{len(c['folds'])})"


def _inner(block: dict[str, Any]) -> str:
    c = block.get("chosen")
    if c is None:
        return "—"
    return (f"{pct(float(np.mean([f['inner_off'] for f in c['folds']])))} / "
            f"{pct(float(np.mean([f['inner_on'] for f in c['folds']])))}")


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (conclusions are below its KEEP line)."""
    n = res["augment_views"]
    lines = ["## Per-person camera pitch, view augmentation (`benchmarks/pitch_per_person.py`)",
             "", stamp_md(res["meta"]), "",
             "Load average (1/5/15 min) at the start and end: "
             f"{fmt_load(res['meta']['load']['start'])}; {fmt_load(res['meta']['load']['end'])}.",
             "",
             "Leave-one-subject-out on every labelled segment (canonical15), pooled over the "
             f"folds, one fixed variant `{res['variant']}` (not `auto`: its selection per fold "
             "would take hours on this machine). *Per-person pitch*: the sorted subjects are "
             "seen by cameras pitched 0/10/20/30° in turn, each at its own height in 0.8-1.5 m "
             "(`viewpoint.seen_from`; the height moves nothing the hip-centred descriptors "
             "see), training and test subjects alike. *Augmentation*: each training segment "
             f"also seen from {n} cameras drawn for it (0.8-1.5 m, pitch 0-35°, roll ±5°, "
             f"`NBNNClassifier(augment_views={n})`). *Chosen*: on or off by leave-one-subject-"
             "out inside each fold's training subjects (ties: off); *inner off / on*: the mean "
             "over the folds of that inner accuracy.", ""]
    rows = []
    for key in res["order"]:
        r = res[key]
        u, p = r["untilted"], r["pitched"]
        gap = u["off"]["accuracy"] - (p["chosen"]["accuracy"] if "chosen" in p
                                      else p["on"]["accuracy"])
        rows.append([r["name"], r["n"], pct(u["off"]["accuracy"]), pct(u["on"]["accuracy"]),
                     _chosen(u), _inner(u), pct(p["off"]["accuracy"]), pct(p["on"]["accuracy"]),
                     _chosen(p), _inner(p),
                     f"{100 * gap:+.1f} ({'met' if gap <= 0.02 + 1e-9 else 'missed'})"])
    lines += [table(["dataset", "segments", "untilted %", f"untilted, N={n} %",
                     "untilted, chosen %", "untilted inner off / on %", "per-person pitch %",
                     f"pitch, N={n} %", "pitch, chosen %", "pitch inner off / on %",
                     "untilted − pitch (chosen), points (target ≤ 2)"], rows), ""]
    lines += levelled_table(res)
    rows = [[res[k]["name"], ", ".join(f"{s}: {v['pitch_deg']:.0f}° {v['height_m']:.2f} m"
                                       for s, v in res[k]["subjects"].items())]
            for k in res["order"]]
    lines += ["Each subject's camera:", "", table(["dataset", "subject: pitch, height"], rows),
              ""]
    rows = [[res[k]["name"], *[f"{res[k][s][m]['wall_s']:.1f}" for s in ("untilted", "pitched")
                               for m in ("off", "on")],
             *[f"{res[k][s]['chosen']['wall_s']:.0f}" if "chosen" in res[k][s] else "—"
               for s in ("untilted", "pitched")]] for k in res["order"]]
    lines += ["Wall seconds of each LOSO (raw rows computed once per set; the inner choice "
              "runs a LOSO inside every fold):", "",
              table(["dataset", "untilted off", "untilted on", "pitch off", "pitch on",
                     "untilted chosen", "pitch chosen"], rows), "",
              "The figures come from `selection`'s linear engine (exact PCA from per-subject "
              "sums, what `auto` uses) with the views' rows added; `NBNNClassifier.fit(..., "
              f"augment_views={n})` (randomized PCA) on the first fold, per-person pitch, "
              "held-out subject: " + "; ".join(
                  f"{res[k]['name']} subject {res[k]['fit_check']['subject']}: engine "
                  f"{pct(res[k]['fit_check']['engine'])} %, fit {pct(res[k]['fit_check']['fit'])}"
                  " %" for k in res["order"])
              + f". Total wall time {res['total_wall_s'] / 60:.0f} min."]
    return "\n".join(lines) + "\n"


def levelled_table(res: dict[str, Any]) -> list[str]:
    """The per-person pitch levelled by each subject's calibration (when measured)."""
    keys = [k for k in res["order"] if "levelled" in res[k]]
    if not keys:
        return []
    rows = []
    for k in keys:
        r = res[k]
        u, lv = r["untilted"], r["levelled"]
        best = lv["chosen"]["accuracy"] if "chosen" in lv else lv["off"]["accuracy"]
        gap = u["off"]["accuracy"] - best
        err = np.abs(np.array(list(r["level_errors_deg"].values())))
        rows.append([r["name"], pct(u["off"]["accuracy"]), pct(r["pitched"]["off"]["accuracy"]),
                     pct(lv["off"]["accuracy"]), pct(lv["on"]["accuracy"]), _chosen(lv),
                     f"{err.mean():.1f} / {err.max():.1f}",
                     f"{100 * gap:+.1f} ({'met' if gap <= 0.02 + 1e-9 else 'missed'})"])
    return ["*Levelled by the calibration*: the per-person pitch with each subject's skeletons "
            "turned back to a level camera's view by `geometry.levelled` (what the runtime does "
            "with a calibration file, `recognition.level: calibration`), the camera's pitch and "
            f"roll as its calibration measured them: off by N(0, {LEVEL_ERROR_DEG:g}°) each, "
            "drawn per subject.", "",
            table(["dataset", "untilted %", "per-person pitch %", "levelled %",
                   f"levelled, N={res['augment_views']} %", "levelled, chosen %",
                   "attitude error mean / max °",
                   "untilted − levelled (chosen), points (target ≤ 2)"], rows), ""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imported", action="append", default=[], metavar="NAME=DIR",
                    help="an imported copy (NAME: flo, utk, kard) instead of importing")
    ap.add_argument("--datasets", default="flo,utk,kard", help="which, in order (flo,utk,kard)")
    ap.add_argument("--variant", default="nf+td+co/fcc2/mirror")
    ap.add_argument("--augment-views", type=int, default=2, metavar="N")
    ap.add_argument("--no-inner", action="store_true", help="skip the inner on/off choice")
    ap.add_argument("--resume", action="store_true",
                    help="keep the datasets already in OUT/pitch_per_person.json")
    add_output_options(ap, "pitch_per_person")
    args = ap.parse_args()
    if not args.render:
        warnings.simplefilter("ignore")
        command = "python benchmarks/pitch_per_person.py" + "".join(f" {a}" for a in sys.argv[1:])
        load0, t0 = load_average(), time.perf_counter()
        given = dict(x.split("=", 1) for x in args.imported)
        old = load_results("pitch_per_person", args.out) if args.resume else {}
        res: dict[str, Any] = {k: v for k, v in old.items() if k in DATASETS}
        order = [k.strip() for k in args.datasets.split(",") if k.strip()]
        with tempfile.TemporaryDirectory() as tmp:
            for key in order:
                if key in res:
                    continue
                name, importer, src = DATASETS[key]
                log(f"{name}")
                root = Path(given[key]) if key in given else Path(tmp) / key
                if key not in given:
                    importer(SHARED / src, root, progress=False)
                res[key] = {"name": name, **measure_dataset(root, args.variant,
                                                            args.augment_views,
                                                            not args.no_inner)}
                save_results("pitch_per_person", {"meta": run_meta(command, load0), **res,
                                                  "order": [k for k in order if k in res],
                                                  "variant": args.variant,
                                                  "augment_views": args.augment_views,
                                                  "total_wall_s": time.perf_counter() - t0
                                                  + old.get("total_wall_s", 0.0)}, args.out)
    print(render_section("pitch_per_person", render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
