"""Daily activities: leave-one-subject-out on KARD, Florence3D and UTKinect segments for every
variant, with mirroring and the body frame, and ``auto``; tilted cameras; the cost of ``auto``.

Imports the datasets from ../shared/datasets into a temporary folder (or reads already imported
copies with ``--imported DIR``: DIR/kard, DIR/flo, DIR/utk, DIR/msr), works on canonical15
skeletons (what the live app uses) and writes benchmarks/home.json and, from it, the ``home``
section of benchmarks/RESULTS.md.

    python benchmarks/home.py [--imported /work/data] [--resume]
    python benchmarks/home.py --render      # the section from the committed home.json only
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    ROOT,
    SHARED,
    fmt_load,
    load_average,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.datasets.msr_action3d import import_msr_action3d
from edge_app.datasets.utkinect import import_utkinect
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample, describe_all, run_protocol, select_classes
from edge_app.recognition.evaluation import splits as make_splits
from edge_app.recognition.geometry import tilted
from edge_app.recognition.selection import (
    CHANNEL_SETS,
    FRAMES,
    GRID,
    TOGGLES,
    chooser,
    cost_accuracy,
    inner_costs,
    select_variant,
)
from edge_app.recognition.variants import make_classifier

DATASETS = (("KARD", "kard", import_kard, "KARD"),
            ("Florence3D", "flo", import_florence3d, "Florence3D"),
            ("UTKinect", "utk", import_utkinect, "UTKinect-Action3D"))
TILTS = (0, 10, 20, 30)
TILT_VARIANTS = ("eigenjoints", "nf+td+co/fcc0.5", "eigenjoints/body", "nf+td+co/fcc0.5/body")


def inner_scores(samples: list[Sample], js: str, candidates: Sequence[str]) -> dict[str, float]:
    """Pooled leave-one-subject-out accuracy of each candidate over these samples' subjects
    (``selection.inner_costs``, the linear-map engine ``auto`` uses)."""
    costs, label_code = inner_costs(samples, js, candidates)
    return {name: cost_accuracy(c, label_code) for name, c in costs.items()}


def timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def per_person_tilt(samples: list[Sample]) -> list[Sample]:
    """Each subject seen by a camera pitched by its own angle (0/10/20/30° in turn)."""
    subjects = sorted({s.subject for s in samples}, key=lambda x: (len(x), x))
    tilt = {s: np.radians(TILTS[i % len(TILTS)]) for i, s in enumerate(subjects)}
    return [replace(s, joints=tilted(s.joints, float(tilt[s.subject]))) for s in samples]


def auto_loso(samples: list[Sample], js: str) -> dict[str, Any]:
    folds = make_splits(samples, "loso")
    res, wall, cpu = timed(lambda: run_protocol(samples, folds, None, "ALL", "auto",
                                                choose=chooser(js)))
    for f in res.folds:  # the guarantee the numbers rest on
        assert not set(f["inner_subjects"]) & set(f["test_subjects"])
    return {"accuracy": res.accuracy, "wall_s": wall, "cpu_s": cpu,
            "choices": [f["chosen_variant"] for f in res.folds],
            "inner": [f["inner_accuracy"] for f in res.folds],
            "select_s": [f["seconds"] for f in res.folds]}


def test_tilt(samples: list[Sample], js: str) -> dict[str, list[float]]:
    """Train on the untilted subjects, test the held-out one seen at each tilt."""
    folds = make_splits(samples, "loso")
    out: dict[str, list[float]] = {}
    for v in TILT_VARIANTS:
        proto = make_classifier(v, js)
        descs = describe_all(samples, proto)
        rotated = {t: describe_all([replace(s, id=f"{s.id}@{t}",
                                            joints=tilted(s.joints, float(np.radians(t))))
                                    for s in samples], proto) for t in TILTS[1:]}
        rotated[0] = descs
        correct = dict.fromkeys(TILTS, 0)
        for train, test in folds:
            m = make_classifier(v, js).fit_descriptors([descs[i] for i in train],
                                                       [samples[i].label for i in train])
            for t in TILTS:
                sc = m.scores_from_descriptors([rotated[t][i] for i in test])
                pred = m.classes_[np.argmin(sc, axis=1)]
                correct[t] += int(np.sum(pred == np.array([samples[i].label for i in test])))
        out[v] = [correct[t] / len(samples) for t in TILTS]
        log(f"    test tilt {v}: " + " ".join(f"{100 * a:.1f}" for a in out[v]))
    return out


class Steps:
    """Results kept in a JSON file as they come, so that an interrupted run resumes
    (``--resume``) where it stopped instead of starting again."""

    def __init__(self, path: Path, resume: bool) -> None:
        self.path = path
        self.res: dict[str, Any] = json.loads(path.read_text()) if resume and path.is_file() \
            else {}

    def __call__(self, keys: tuple[str, ...], fn: Callable[[], Any]) -> Any:
        node = self.res
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if keys[-1] not in node:
            node[keys[-1]] = fn()
            self.path.write_text(json.dumps(self.res, indent=1) + "\n")
        return node[keys[-1]]


def dataset_block(step: Steps, name: str, samples: list[Sample], js: str) -> None:
    log(f"{name}: {len(samples)} segments, {len({s.subject for s in samples})} subjects")
    step((name, "n"), lambda: len(samples))
    step((name, "classes"), lambda: len({s.label for s in samples}))

    def grid() -> dict[str, Any]:
        scores, wall, cpu = timed(lambda: inner_scores(samples, js, GRID))
        log(f"  grid LOSO ({len(GRID)} variants) {wall:.0f} s")
        return {"scores": scores, "wall_s": wall, "cpu_s": cpu}

    step((name, "grid"), grid)
    # The same numbers by the ordinary path (NBNNClassifier per fold, randomized PCA).
    folds = make_splits(samples, "loso")
    step((name, "check"), lambda: {
        v: run_protocol(samples, folds, partial(make_classifier, v, js), "ALL", v).accuracy
        for v in ("eigenjoints", "nf+td+co/fcc0.5/mirror")})
    log("  auto LOSO (selection inside each fold's 9 training subjects)")
    a = step((name, "auto"), lambda: auto_loso(samples, js))
    log(f"  auto {100 * a['accuracy']:.1f}% in {a['wall_s']:.0f} s")
    tilt_samples = per_person_tilt(samples)
    step((name, "person_tilt"), lambda: inner_scores(tilt_samples, js, TILT_VARIANTS))
    step((name, "test_tilt"), lambda: test_tilt(samples, js))
    a = step((name, "person_tilt_auto"), lambda: auto_loso(tilt_samples, js))
    log(f"  per-person tilt: auto {100 * a['accuracy']:.1f}%")


def cost(samples: list[Sample], js: str, label: str) -> dict[str, Any]:
    sel, wall, cpu = timed(lambda: select_variant(samples, js))
    log(f"  auto on {label} ({len(samples)} segments): {wall:.0f} s wall, {cpu:.0f} s CPU")
    return {"label": label, "n": len(samples), "subjects": len(sel.subjects), "wall_s": wall,
            "cpu_s": cpu, "chosen": sel.variant, "inner": sel.inner_accuracy,
            "candidates": len(sel.scores)}


def msr_t3(root: Path) -> dict[str, Any]:
    """MSR Action3D cross-subject (native msr20): `best` as the paper table defines it, and
    `auto` chosen inside the training subjects 1, 3, 5, 7, 9."""
    samples, js, _ = load_training_samples([root], "native")
    out: dict[str, Any] = {}
    for cs in ("AS1", "AS2", "AS3", "ALL"):
        name, sub = select_classes(samples, cs)
        folds = make_splits(sub, "cross-subject")
        best = run_protocol(sub, folds, partial(make_classifier, "best", js), name, "best")
        auto = run_protocol(sub, folds, None, name, "auto", choose=chooser(js))
        out[cs] = {"best": best.accuracy, "auto": auto.accuracy,
                   "auto_choice": auto.folds[0]["chosen_variant"]}
        log(f"  MSR T3 {cs}: best {100 * best.accuracy:.1f}, auto {100 * auto.accuracy:.1f} "
            f"({auto.folds[0]['chosen_variant']})")
    return out


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (what they mean is in its hand-written tail)."""
    names = [d[0] for d in DATASETS]
    lines = ["## Daily activities: variants, mirroring, body frame, `auto` "
             "(`benchmarks/home.py`)", "", stamp_md(res["meta"]), ""]
    lines += ["Leave-one-subject-out on every labelled segment (canonical15 joints, no object "
              "cue), pooled over the 10 folds. Shared pre-processing of "
              "`edge_app/recognition/variants.py`; `/mirror` also trains on left/right-mirrored "
              "copies, `/body` rotates each segment into its gravity-aligned body frame "
              "(`geometry.to_body_frame`). The per-variant figures come from "
              "`selection.inner_costs` (the linear-map engine `auto` uses); the ordinary path "
              "(`run_protocol`, an NBNNClassifier per fold) gives "
              + "; ".join(f"{n}: " + ", ".join(
                  f"{v} {pct(a)}" + (" (the same)" if abs(a - res[n]["grid"]["scores"][v]) < 1e-9
                                     else f" (table: {pct(res[n]['grid']['scores'][v])})")
                  for v, a in res[n]["check"].items()) for n in names) + ".", ""]
    load = res["meta"]["load"]
    lines += [f"Load average of this shared machine (1/5/15 min, at the start and end of the "
              f"run that wrote this): {fmt_load(load['start'])}, {fmt_load(load['end'])}.", ""]
    lines += targets_md(res) + per_dataset_md(res) + tilt_md(res) + cost_md(res)
    return "\n".join(lines) + "\n" + footer(res)


def targets_md(res: dict[str, Any]) -> list[str]:
    names = [d[0] for d in DATASETS]
    rows = []
    for n in names:
        g, a = res[n]["grid"]["scores"], res[n]["auto"]["accuracy"]
        top, ej = max(g.values()), g["eigenjoints"]
        tilt = res[n]["person_tilt_auto"]["accuracy"]
        rows.append([n, pct(a), f"{pct(top)} ({'met' if a >= top - 0.01 - 1e-9 else 'missed'})",
                     f"{pct(ej)} ({'met' if a >= ej - 1e-9 else 'missed'})",
                     f"{pct(tilt)} (−{100 * (a - tilt):.2f} points: "
                     f"{'met' if a - tilt <= 0.02 + 1e-9 else 'missed'})"])
    return ["Against the issue's targets (`auto` ≥ the best of the 28 single variants − 1 point, "
              "never below eigenjoints; tilted within 2 points of untilted):", "",
              table(["dataset", "auto %", "best single %", "eigenjoints %",
                     "auto, per-person tilt %"], rows), ""]


def per_dataset_md(res: dict[str, Any]) -> list[str]:
    """Each dataset's channels × toggles table and what `auto` chose in its folds."""
    lines: list[str] = []
    for n in (d[0] for d in DATASETS):
        g = res[n]["grid"]["scores"]
        rows = [[c, *[pct(g[c + t]) for t in TOGGLES]] for c in CHANNEL_SETS]
        best_single = max(g.values())
        lines += [f"### {n} ({res[n]['n']} segments, {res[n]['classes']} classes)", "",
                  table(["channels", "plain %", "/mirror %", "/body %", "/body/mirror %"], rows),
                  ""]
        a = res[n]["auto"]
        counts = Counter(a["choices"])
        ej = g["eigenjoints"]
        lines += [f"`auto` (chosen inside each fold's 9 training subjects, {len(GRID)} "
                  f"candidates at 20 frames + the winner at {'/'.join(map(str, FRAMES))}): "
                  f"**{pct(a['accuracy'])} %** — best single variant {pct(best_single)} % "
                  f"(target ≥ {pct(best_single - 0.01)}), eigenjoints {pct(ej)} %; "
                  f"{a['wall_s']:.0f} s wall / {a['cpu_s']:.0f} s CPU for the 10 folds. "
                  "Choices: " + ", ".join(f"`{v}` ×{k}" for v, k in counts.most_common()) + ".",
                  ""]
    return lines


def tilt_md(res: dict[str, Any]) -> list[str]:
    names = [d[0] for d in DATASETS]
    lines = ["### Tilted cameras", "",
              "Per person: each subject's segments seen by a camera pitched by its own angle "
              "(0/10/20/30° in turn, `geometry.tilted`), for training and test alike (the "
              "issue's setting); leave-one-subject-out as above.", ""]
    rows = []
    for v in TILT_VARIANTS:
        rows.append([v, *[f"{pct(res[n]['grid']['scores'][v])} → "
                          f"{pct(res[n]['person_tilt'][v])}"
                          for n in names]])
    rows.append(["auto", *[f"{pct(res[n]['auto']['accuracy'])} → "
                           f"{pct(res[n]['person_tilt_auto']['accuracy'])}" for n in names]])
    lines += [table(["variant", *[f"{n} untilted → tilted %" for n in names]], rows), ""]
    lines += ["`auto` on the tilted sets chose: " + "; ".join(
        f"{n}: " + ", ".join(f"`{v}` ×{k}" for v, k in
                             Counter(res[n]['person_tilt_auto']['choices']).most_common())
        for n in names) + ".", ""]
    lines += ["Test tilt: trained on the untilted subjects, the held-out subject seen at "
              f"{'/'.join(map(str, TILTS))}° pitch.", ""]
    rows = [[v, *["/".join(pct(x) for x in res[n]["test_tilt"][v]) for n in names]]
            for v in TILT_VARIANTS]
    lines += [table(["variant", *[f"{n} % at {'/'.join(map(str, TILTS))}°" for n in names]],
                    rows), ""]
    return lines


def cost_md(res: dict[str, Any]) -> list[str]:
    """One selection's wall and CPU time, and `best` against `auto` on MSR Action3D T3."""
    lines = ["### The cost of `auto`", "",
              "One selection (what `edge-app train` runs) on a whole training set; the machine "
              "is shared, so wall time depends on the load (CPU time is the process's).", ""]
    lines += [table(["training set", "segments", "subjects", "candidates", "wall s", "CPU s",
                     "chosen", "inner LOSO %"],
                    [[c["label"], c["n"], c["subjects"], c["candidates"], f"{c['wall_s']:.0f}",
                      f"{c['cpu_s']:.0f}", f"`{c['chosen']}`", pct(c["inner"])]
                     for c in res["cost"].values()]), ""]
    m = res["msr_t3"]
    rows = [["best", *[pct(m[cs]["best"]) for cs in ("AS1", "AS2", "AS3", "ALL")],
             pct(np.mean([m[cs]["best"] for cs in ("AS1", "AS2", "AS3")]))],
            ["auto", *[pct(m[cs]["auto"]) for cs in ("AS1", "AS2", "AS3", "ALL")],
             pct(np.mean([m[cs]["auto"] for cs in ("AS1", "AS2", "AS3")]))]]
    lines += ["### MSR Action3D cross-subject (T3, native joints, all sequences)", "",
              "`best` as defined for the paper's table (unchanged); `auto` chosen inside the "
              "training subjects 1, 3, 5, 7, 9 of each action set.", "",
              table(["variant", "AS1", "AS2", "AS3", "ALL", "mean AS1-3"], rows), "",
              "`auto` chose: " + ", ".join(f"{cs} `{m[cs]['auto_choice']}`"
                                           for cs in ("AS1", "AS2", "AS3", "ALL")) + ".", ""]
    return lines


def footer(res: dict[str, Any]) -> str:
    """Wall time of the timed steps (an interrupted run resumed with --resume keeps them)."""
    names = [d[0] for d in DATASETS]
    timed_s = sum(res[n]["grid"]["wall_s"] + res[n]["auto"]["wall_s"]
                  + res[n]["person_tilt_auto"]["wall_s"] for n in names)
    timed_s += sum(c["wall_s"] for c in res["cost"].values())
    return (f"Timed steps (grids, `auto` evaluations, cost) took {timed_s / 60:.0f} min wall in "
            f"all; the run that wrote this section took {res['total_wall_s'] / 60:.0f} min "
            "(steps already in benchmarks/home.json are kept by --resume).\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imported", type=Path, default=None,
                    help="folder with imported copies (kard, flo, utk, msr) instead of importing")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    ap.add_argument("--resume", action="store_true",
                    help="keep the steps already in benchmarks/home.json")
    ap.add_argument("--render", action="store_true",
                    help="re-render the section from OUT/home.json; measures nothing")
    args = ap.parse_args()
    if not args.render:
        command = "python benchmarks/home.py" + "".join(f" {a}" for a in sys.argv[1:])
        warnings.simplefilter("ignore")
        load0 = load_average()
        t0 = time.perf_counter()
        step = Steps(args.out / "home.json", args.resume)
        measure(step, args.imported)
        res = {k: v for k, v in step.res.items() if k != "meta"}
        res["total_wall_s"] = res.get("total_wall_s", 0.0) + time.perf_counter() - t0
        save_results("home", {"meta": run_meta(command, load0), **res}, args.out)
    print(render_section("home", render, out_dir=args.out))
    return 0


def measure(step: Steps, imported: Path | None) -> None:
    """Every step of the section into ``step`` (steps it already holds are kept)."""
    with tempfile.TemporaryDirectory() as tmp:
        roots: dict[str, Path] = {}
        for name, short, fn, src in (*DATASETS, ("MSR", "msr", import_msr_action3d,
                                                 "MSRAction3D")):
            if imported is not None:
                roots[name] = imported / short
            else:
                roots[name] = Path(tmp) / short
                fn(SHARED / src, roots[name], progress=False)
        everything: list[Sample] = []
        for name, *_ in DATASETS:
            samples, js, _ = load_training_samples([roots[name]], "canonical15")
            dataset_block(step, name, samples, js)
            everything += [replace(s, subject=f"{name}:{s.subject}", id=f"{name}/{s.id}")
                           for s in samples]
        log("cost of auto")
        msr, js, _ = load_training_samples([roots["MSR"]], "canonical15")
        step(("cost", "msr"), lambda: cost(msr, js, "MSR Action3D, all 20 actions"))
        step(("cost", "everyday"), lambda: cost(everything, js, "KARD + Florence3D + UTKinect"))
        log("MSR T3")
        step(("msr_t3",), lambda: msr_t3(roots["MSR"]))

if __name__ == "__main__":
    sys.exit(main())
