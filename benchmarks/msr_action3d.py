"""The paper's table on MSR Action3D, variant selection, speed, and generalisation.

Imports ../shared/datasets/MSRAction3D (all sequences and the standard 557 list), evaluates
T1/T2/T3 × AS1/AS2/AS3/ALL × variants, draws the cross-subject AS2 confusion matrices of
``eigenjoints`` and ``nf+td+co`` (the paper's Figures 2 and 3), chooses ``best`` by
leave-one-subject-out inside the training subjects, times NBNN (exact vs scikit-learn vs FLANN),
and evaluates the shipped defaults leave-one-subject-out on Florence3D and KARD.

    python benchmarks/msr_action3d.py            # msr_action3d.json, the PNGs, RESULTS.md
    python benchmarks/msr_action3d.py --render   # RESULTS.md from the committed JSON only
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    ROOT,
    SHARED,
    load_average,
    log,
    median_time,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.msr_action3d import import_msr_action3d
from edge_app.recognition import variants as V
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import (
    Sample,
    run_protocol,
    select_classes,
    splits,
)
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.plots import confusion_png

TESTS = {"T1": ("episodes", "1"), "T2": ("episodes", "1,2"), "T3": ("cross-subject", None)}
SETS = ("AS1", "AS2", "AS3", "ALL")
PUBLISHED = {"T1": (94.7, 95.4, 97.3), "T2": (97.3, 98.7, 97.3), "T3": (74.5, 76.1, 96.4)}
MAIN_VARIANTS = ("eigenjoints", "nf", "td", "co", "nf+td+co", "best")
TRAIN_SUBJECTS = {"1", "3", "5", "7", "9"}
# Training-set size (rows) above which FLANN is faster than exact search for a 20-frame query on
# the 2-core target, measured by speed() below (see benchmarks/RESULTS.md).
FLANN_MIN_ROWS = 200_000


def factory(variant: str, joint_set: str, **kw: Any):  # type: ignore[no-untyped-def]
    return lambda: V.make_classifier(variant, joint_set, **kw)


def grid(samples: list[Sample], joint_set: str) -> tuple[dict[str, Any], float]:
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    for variant in MAIN_VARIANTS:
        cache: dict[str, Any] = {}
        for test, (protocol, episodes) in TESTS.items():
            for cs in SETS:
                name, sub = select_classes(samples, cs)
                r = run_protocol(sub, splits(sub, protocol, None, episodes),
                                 factory(variant, joint_set), name, variant, cache=cache)
                errors = sum(1 for _, t, p in r.predictions if t != p)
                out.setdefault(variant, {}).setdefault(test, {})[cs] = {
                    "accuracy": r.accuracy, "n_train": r.n_train, "n_test": r.n_test,
                    "errors": errors, "labels": r.labels, "confusion": r.confusion}
        log(f"  {variant}: done at {time.perf_counter() - t0:.1f} s")
    return out, time.perf_counter() - t0


def select_best(samples: list[Sample], joint_set: str) -> tuple[str, list[list[Any]]]:
    """Leave-one-subject-out over the training subjects only, all 20 classes."""
    train = [s for s in samples if s.subject in TRAIN_SUBJECTS]
    folds = splits(train, "loso")
    rows = []
    for name in V.BEST_CANDIDATES:
        r = run_protocol(train, folds, factory(name, joint_set), "ALL", name)
        rows.append([name, round(100 * r.accuracy, 2)])
        log(f"  candidate {name}: inner LOSO {100 * r.accuracy:.1f}%")
    best = max(rows, key=lambda r: r[1])[0]  # first of equals: candidates are listed simplest first
    return str(best), rows


def speed(samples: list[Sample], joint_set: str) -> dict[str, Any]:
    from sklearn.neighbors import NearestNeighbors

    train = [s for s in samples if s.subject in TRAIN_SUBJECTS]
    test = [s for s in samples if s.subject not in TRAIN_SUBJECTS]
    segs40 = [s.joints[:40] for s in test if s.joints.shape[0] >= 40]
    out: dict[str, Any] = {"n_segments_40": len(segs40)}
    for variant in ("nf+td+co", "best"):
        model = V.make_classifier(variant, joint_set)
        model.fit([s.joints for s in train], [s.label for s in train])
        one = [segs40[0]]
        t_exact = float(np.median([median_time(lambda s=s, m=model: m.predict([s]), repeat=20)
                                   for s in segs40[:30]]))
        # Straightforward scikit-learn NBNN: one NearestNeighbors per class, same descriptors.
        bounds = [*model.class_starts_.tolist(), model.train_.shape[0]]
        per_class = [NearestNeighbors(n_neighbors=1).fit(model.train_[lo:hi])
                     for lo, hi in itertools.pairwise(bounds)]

        def sk_predict(seg: np.ndarray, model: NBNNClassifier = model,
                       per_class: list[Any] = per_class) -> str:
            q = model.transform(seg)
            d = [float((nn.kneighbors(q)[0][:, 0] ** 2).mean()) for nn in per_class]
            return str(model.classes_[int(np.argmin(d))])

        assert sk_predict(one[0]) == model.predict(one)[0]
        t_sk = float(np.median([median_time(lambda s=s: sk_predict(s), repeat=5)
                                for s in segs40[:30]]))
        flann = FlannSearch(model.train_, model.class_starts_, trees=4, checks=128)

        def flann_predict(seg: np.ndarray, model: NBNNClassifier = model,
                          flann: FlannSearch = flann) -> str:
            d = flann.min_sq_dist(model.transform(seg)).mean(axis=0)
            return str(model.classes_[int(np.argmin(d))])

        t_flann = float(np.median([median_time(lambda s=s: flann_predict(s), repeat=10)
                                   for s in segs40[:30]]))
        truth = np.array([s.label for s in test])
        acc_exact = float(np.mean(model.predict([s.joints for s in test]) == truth))
        acc_flann = float(np.mean([flann_predict(s.joints) == s.label for s in test]))
        out[variant] = {"train_rows": int(model.train_.shape[0]),
                        "dims": int(model.train_.shape[1]),
                        "exact_ms": 1e3 * t_exact, "sklearn_ms": 1e3 * t_sk,
                        "flann_ms": 1e3 * t_flann, "ratio_sklearn_over_exact": t_sk / t_exact,
                        "acc_exact": acc_exact, "acc_flann": acc_flann}
        log(f"  speed {variant}: exact {1e3 * t_exact:.3f} ms, sklearn {1e3 * t_sk:.2f} ms, "
            f"flann {1e3 * t_flann:.2f} ms")
    out["crossover"] = crossover(model)
    return out


class FlannSearch:
    """Approximate search: a randomized KD-tree forest per class (FLANN, as the paper used).
    Retired from the product (issue 24: slower than exact search at every size it uses, see
    the crossover table); kept here for this comparison."""

    def __init__(self, data: np.ndarray, starts: np.ndarray, trees: int = 4,
                 checks: int = 128) -> None:
        import cv2

        cv2.setRNGSeed(0)
        bounds = [*np.asarray(starts).tolist(), data.shape[0]]
        self.checks = checks
        self._indexes = []
        self._parts = []
        for lo, hi in itertools.pairwise(bounds):
            part = np.ascontiguousarray(data[lo:hi], dtype=np.float32)
            self._parts.append(part)  # FLANN keeps a pointer: the array must stay alive
            self._indexes.append(cv2.flann_Index(  # type: ignore[attr-defined]
                part, {"algorithm": 1, "trees": trees}))

    def min_sq_dist(self, queries: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(queries, dtype=np.float32)
        cols = []
        for index in self._indexes:
            _, dist = index.knnSearch(q, 1, params={"checks": self.checks})
            cols.append(dist[:, 0])
        return np.stack(cols, axis=1).astype(np.float32)



def crossover(model: NBNNClassifier) -> list[dict[str, float]]:
    """Exact vs FLANN search time for one 20-frame query as the training set grows (the real
    training descriptors, replicated with small noise so neighbours stay realistic)."""
    from edge_app.recognition.search import ExactSearch

    rng = np.random.default_rng(0)
    base = model.train_
    q = base[rng.choice(base.shape[0], 20, replace=False)] + rng.normal(
        scale=0.05, size=(20, base.shape[1])).astype(np.float32)
    rows = []
    for factor in (1, 4, 16, 64):
        data = np.concatenate([base + rng.normal(scale=0.05, size=base.shape).astype(np.float32)
                               for _ in range(factor)])
        n_cls = model.class_starts_.size
        starts = np.linspace(0, data.shape[0], n_cls, endpoint=False).astype(np.intp)
        exact = ExactSearch(data, starts)
        flann = FlannSearch(data, starts, trees=4, checks=128)
        te = median_time(lambda exact=exact: exact.min_sq_dist(q), repeat=10)
        tf = median_time(lambda flann=flann: flann.min_sq_dist(q), repeat=10)
        de, dfl = exact.min_sq_dist(q), flann.min_sq_dist(q)
        recall = float(np.mean(np.isclose(de, dfl, rtol=1e-4)))
        rows.append({"train_rows": int(data.shape[0]), "exact_ms": 1e3 * te,
                     "flann_ms": 1e3 * tf, "flann_exact_match": recall})
        log(f"  crossover N={data.shape[0]}: exact {1e3 * te:.2f} ms, flann {1e3 * tf:.2f} ms")
    return rows


def generalisation(work: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, fn, src in (("Florence3D", import_florence3d, SHARED / "Florence3D"),
                          ("KARD", import_kard, SHARED / "KARD")):
        dest = work / name
        fn(src, dest, progress=False)
        samples, joint_set, _ = load_training_samples([dest], "canonical15")
        folds = splits(samples, "loso")
        res = {}
        for variant in ("eigenjoints", "nf+td+co", "best"):
            r = run_protocol(samples, folds, factory(variant, joint_set), "ALL", variant)
            res[variant] = {"accuracy": r.accuracy, "n_test": r.n_test}
            log(f"  {name} LOSO {variant}: {100 * r.accuracy:.1f}%")
        out[name] = res
    return out


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (what they mean is in its hand-written tail)."""
    lines = ["## MSR Action3D: the PETRA 2017 table (`benchmarks/msr_action3d.py`)", "",
             stamp_md(res["meta"]), ""]
    lines += ["Protocols: T1 = episode 1 trains, episodes 2-3 test; T2 = episodes 1-2 train, 3 "
              "tests; T3 = cross-subject (subjects 1,3,5,7,9 train). Native 20-joint skeletons. "
              "All variants share the pre-processing of `edge_app/recognition/variants.py` "
              "(hip-centred, torso-scaled, resampled to 20 frames, block normalisation, PCA 128, "
              f"exact NBNN). `best` = `{res['best']}` (chosen below, without test subjects).", ""]
    for subset, title in (("all", "all usable sequences"), ("cvpr12", "the standard 557 list")):
        lines += grid_md(res, subset, title)
    lines += ["Figures 2 and 3 of the paper (cross-subject AS2, all sequences): "
              "![eigenjoints](figures/msr_as2_eigenjoints.png) "
              "![nf+td+co](figures/msr_as2_nf+td+co.png)", ""]
    dx = res["draw_x"]
    lines += [f"Draw X (a07) correct rate in that matrix: eigenjoints {dx['eigenjoints']:.2f}, "
              f"nf+td+co {dx['nf+td+co']:.2f} (paper: 0.53 → 0.73).", ""]
    lines += ["### Choosing `best` without the test subjects", "",
              "Leave-one-subject-out over the training subjects 1, 3, 5, 7, 9 only, all 20 "
              "classes, all sequences; the highest pooled accuracy wins (ties: the earlier, "
              "simpler candidate).", "",
              table(["candidate", "inner LOSO accuracy %"], res["selection"]), "",
              f"Selected: `{res['best']}`", ""]
    lines += speed_md(res["speed"])
    ge = res["generalisation"]
    lines += ["### Generalisation: shipped defaults, unchanged, leave-one-subject-out", "",
              "canonical15 joints (what the live app uses), every sequence, pooled over folds.",
              "",
              table(["dataset", "eigenjoints %", "nf+td+co %", "best %", "test samples"],
                    [[k, *[f"{100 * v[x]['accuracy']:.1f}" for x in
                           ("eigenjoints", "nf+td+co", "best")], v["best"]["n_test"]]
                     for k, v in ge.items()]), ""]
    return "\n".join(lines) + "\n"


def grid_md(res: dict[str, Any], subset: str, title: str) -> list[str]:
    """One subset's T1/T2/T3 × action-set table, the published EigenJoints rows below."""
    g = res["grid"][subset]
    lines = [f"### {title} ({res['n_sequences'][subset]} sequences; grid took "
             f"{res['grid_s'][subset]:.1f} s)", ""]
    rows = []
    for variant in MAIN_VARIANTS:
        for test in TESTS:
            cells = [f"{100 * g[variant][test][cs]['accuracy']:.1f}" for cs in SETS]
            mean = np.mean([g[variant][test][cs]["accuracy"] for cs in SETS[:3]]) * 100
            rows.append([variant, test, *cells, f"{mean:.1f}"])
    rows += [["EigenJoints (published)", t, *[f"{v:.1f}" for v in PUBLISHED[t]], "–",
              f"{np.mean(PUBLISHED[t]):.1f}"] for t in TESTS]
    return [*lines, table(["variant", "test", *SETS, "mean AS1-3"], rows), ""]


def speed_md(sp: dict[str, Any]) -> list[str]:
    rows = []
    for v in ("nf+td+co", "best"):
        s = sp[v]
        rows.append([v, s["train_rows"], s["dims"], f"{s['exact_ms']:.3f}",
                     f"{s['sklearn_ms']:.2f}", f"{s['ratio_sklearn_over_exact']:.1f}×",
                     f"{s['flann_ms']:.2f}", f"{100 * s['acc_exact']:.1f}",
                     f"{100 * s['acc_flann']:.1f}"])
    return ["### Speed (one 40-frame segment, 20-class cross-subject training set)", "",
            table(["variant", "train rows", "dims", "exact ms", "sklearn NN ms",
                   "sklearn/exact", "FLANN ms", "acc exact %", "acc FLANN %"], rows), "",
            "Search alone for one 20-frame query as the training set grows (real descriptors "
            "replicated with noise; FLANN 4 trees, 128 checks):", "",
            table(["train rows", "exact ms", "FLANN ms", "FLANN = exact NN"],
                  [[c["train_rows"], f"{c['exact_ms']:.2f}", f"{c['flann_ms']:.2f}",
                    f"{100 * c['flann_exact_match']:.0f}%"] for c in sp["crossover"]]), ""]


def measure(src: Path, figs: Path, skip_generalisation: bool) -> dict[str, Any]:
    """Every figure of the section (and the confusion-matrix PNGs in ``figs``)."""
    res: dict[str, Any] = {"grid": {}, "grid_s": {}, "n_sequences": {}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for subset in ("all", "cvpr12"):
            import_msr_action3d(src, work / subset, progress=False, subset=subset)
        samples_all, js, _ = load_training_samples([work / "all"], "native")
        log("selecting best (inner LOSO on training subjects)")
        best, rows = select_best(samples_all, js)
        if best != V.BEST:
            log(f"the selection chose `{best}`, variants.BEST says `{V.BEST}`: update it")
        V.VARIANTS["best"] = V.BEST_CANDIDATES[best]
        res["best"], res["selection"] = best, rows
        for subset in ("all", "cvpr12"):
            samples, js, _ = load_training_samples([work / subset], "native")
            res["n_sequences"][subset] = len(samples)
            log(f"grid on {subset} ({len(samples)} sequences)")
            res["grid"][subset], res["grid_s"][subset] = grid(samples, js)
        res["draw_x"] = {}
        for v in ("eigenjoints", "nf+td+co"):
            cell = res["grid"]["all"][v]["T3"]["AS2"]
            confusion_png(figs / f"msr_as2_{v}.png", cell["confusion"], cell["labels"],
                          f"MSR Action3D AS2 cross-subject, {v}: {100 * cell['accuracy']:.1f}%")
            i = cell["labels"].index("a07")
            m = np.asarray(cell["confusion"])
            res["draw_x"][v] = float(m[i, i] / m[i].sum())
        log("speed")
        res["speed"] = speed(samples_all, js)
        res["flann_threshold"] = FLANN_MIN_ROWS
        res["generalisation"] = {} if skip_generalisation else generalisation(work)
    slim: dict[str, Any] = json.loads(json.dumps(res))
    for sub in slim["grid"].values():
        for v in sub.values():
            for t in v.values():
                for cell in t.values():
                    cell.pop("labels")
    return slim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", type=Path, default=SHARED / "MSRAction3D")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    ap.add_argument("--skip-generalisation", action="store_true")
    ap.add_argument("--render", action="store_true",
                    help="re-render the section from OUT/msr_action3d.json; measures nothing")
    args = ap.parse_args()
    if not args.render:
        command = " ".join(["python benchmarks/msr_action3d.py", *sys.argv[1:]])
        warnings.simplefilter("ignore")
        load0 = load_average()
        res = measure(args.src, args.out / "figures", args.skip_generalisation)
        save_results("msr_action3d", {"meta": run_meta(command, load0), **res}, args.out)
    print(render_section("msr_action3d", render, out_dir=args.out))
    return 0

if __name__ == "__main__":
    sys.exit(main())
