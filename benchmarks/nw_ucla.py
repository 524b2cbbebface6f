"""NW-UCLA: cross-view and cross-subject accuracy, and UTKinect ↔ NW-UCLA on their shared actions.

Imports ../shared/datasets/NW-UCLA (the .tar.xz) and ../shared/datasets/UTKinect-Action3D into a
temporary folder, then evaluates every variant of ``--variants``:
- NW-UCLA cross-view (views 1, 2 train, view 3 tests) and cross-subject (subjects 1, 3, 5, 7, 9
  train), on the native 20 joints and on canonical15;
- cross-dataset on the actions shared after ``edge_app/datasets/label_map.py`` (canonical15):
  UTKinect → NW-UCLA and NW-UCLA → UTKinect, next to each dataset's own cross-subject figure on
  the same shared actions (what the issue's target compares).

    python benchmarks/nw_ucla.py                       # writes benchmarks/nw_ucla.json, RESULTS.md
    python benchmarks/nw_ucla.py --render              # RESULTS.md from the committed JSON only
    python benchmarks/nw_ucla.py --variants best auto  # any variant edge-app evaluate knows
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    SHARED,
    add_output_options,
    load_average,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from edge_app.datasets.label_map import shared_action
from edge_app.datasets.nw_ucla import import_nw_ucla
from edge_app.datasets.utkinect import import_utkinect
from edge_app.recognition import variants as V
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Result, Sample, cross_dataset, run_protocol, splits
from edge_app.recognition.selection import chooser

DEFAULT_VARIANTS = ("eigenjoints", "nf+td+co", "best")
JOINT_SETS = ("native", "canonical15")
Folds = list[tuple[list[int], list[int]]]


def evaluate(samples: list[Sample], folds: Folds, variant: str, joint_set: str,
             cache: dict[str, Any], group: str = "subject") -> Result:
    """One fit/test of ``variant`` (descriptors cached by sample id in ``cache``); ``auto``
    chooses inside each fold's training samples, its inner folds holding out one ``group``
    (subject, or view for cross-view), as ``edge-app evaluate`` does."""
    if variant == V.AUTO:
        return run_protocol(samples, folds, None, "ALL", variant,
                            choose=chooser(joint_set, hold_out=group))
    return run_protocol(samples, folds, lambda: V.make_classifier(variant, joint_set), "ALL",
                        variant, cache=cache)


def cell(r: Result) -> dict[str, Any]:
    return {"accuracy": r.accuracy, "n_train": r.n_train, "n_test": r.n_test,
            "labels": r.labels, "confusion": r.confusion,
            "chosen": [f["chosen_variant"] for f in r.folds]}


def within(nw: Path, variants: list[str]) -> dict[str, Any]:
    """Cross-view and cross-subject on NW-UCLA, per joint set and variant."""
    out: dict[str, Any] = {}
    for joints in JOINT_SETS:
        samples, js, _ = load_training_samples([nw], joints)
        folds = {"cross-view": splits(samples, "cross-view"),
                 "cross-subject": splits(samples, "cross-subject")}
        for variant in variants:
            cache: dict[str, Any] = {}
            for protocol, f in folds.items():
                t0 = time.perf_counter()
                r = evaluate(samples, f, variant, js, cache,
                             "view" if protocol == "cross-view" else "subject")
                out.setdefault(joints, {}).setdefault(variant, {})[protocol] = {
                    **cell(r), "seconds": time.perf_counter() - t0}
                log(f"  NW-UCLA {protocol} {js} {variant}: {100 * r.accuracy:.1f}% "
                    f"({time.perf_counter() - t0:.1f} s)")
    return out


def shared_only(samples: list[Sample], dataset: str, classes: tuple[str, ...]) -> list[Sample]:
    """Samples of ``dataset`` relabelled to shared actions, only those in ``classes``."""
    out = []
    for s in samples:
        shared = shared_action(dataset, s.label)
        if shared in classes:
            assert shared is not None
            out.append(replace(s, label=shared))
    return out


def across(nw: Path, utk: Path, variants: list[str]) -> dict[str, Any]:
    """UTKinect → NW-UCLA, NW-UCLA → UTKinect, and each one's own cross-subject figure on the
    shared actions (canonical15)."""
    js = "canonical15"
    loaded = {}
    for name, root in (("NW-UCLA", nw), ("UTKinect-Action3D", utk)):
        prefixed, _, _ = load_training_samples([root], js, prefix_subjects=True)
        plain, _, _ = load_training_samples([root], js)
        loaded[name] = (prefixed, plain)
    out: dict[str, Any] = {}
    for train, test, key in (("UTKinect-Action3D", "NW-UCLA", "utk_to_nw"),
                             ("NW-UCLA", "UTKinect-Action3D", "nw_to_utk")):
        samples, folds, shared = cross_dataset([(train, loaded[train][0])],
                                               (test, loaded[test][0]))
        out[key] = {"shared": shared.to_json(), "variants": {}}
        own = shared_only(loaded[test][1], test, shared.classes)
        own_folds = splits(own, "cross-subject")
        for variant in variants:
            t0 = time.perf_counter()
            r = evaluate(samples, folds, variant, js, {})
            r_own = evaluate(own, own_folds, variant, js, {})
            out[key]["variants"][variant] = {"cross_dataset": cell(r),
                                             "own_cross_subject": cell(r_own),
                                             "seconds": time.perf_counter() - t0}
            log(f"  {train} → {test} {variant}: {100 * r.accuracy:.1f}% "
                f"(own cross-subject {100 * r_own.accuracy:.1f}%)")
    return out


def recall(c: dict[str, Any]) -> dict[str, float | None]:
    """Per-class fraction correct of a result cell (None: no test sample of that class)."""
    out: dict[str, float | None] = {}
    for i, lab in enumerate(c["labels"]):
        row = c["confusion"][i]
        out[lab] = row[i] / sum(row) if sum(row) else None
    return out


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (what they mean is in its hand-written tail)."""
    imp = res["import"]
    lines = ["## NW-UCLA: cross-view, cross-subject, cross-dataset (`benchmarks/nw_ucla.py`)", "",
             stamp_md(res["meta"]), ""]
    lines += [f"Data: `edge-app dataset import --format nw-ucla` of the shared archive: "
              f"{imp['sequences']} clips ({imp['frames']} frames) of 10 actions, 10 subjects, "
              f"views {imp['per_view']}. The importer drops {imp['copies']} view-3 clips of "
              "`pick_up_two_hands` and `drop_trash` that are exact copies of the view-2 clip "
              "of the same take (kept, they would put a training clip in the cross-view test), "
              "so view 3 tests 8 of the 10 actions. Pre-processing as in "
              "`edge_app/recognition/variants.py` (hip-centred, torso-scaled, resampled to 20 "
              "frames, block normalisation, PCA 128, exact NBNN). Cross-view: views 1, 2 "
              "train, view 3 tests; cross-subject: subjects 1, 3, 5, 7, 9 train, all views.", ""]
    lines += within_md(res) + across_md(res)
    lines += [f"Run time: {res['seconds']:.0f} s in all (imports {res['import_s']:.0f} s).", ""]
    return "\n".join(lines) + "\n"


def within_md(res: dict[str, Any]) -> list[str]:
    """Cross-view and cross-subject accuracy per variant, auto's choices, per-class recall."""
    variants, w = res["variants"], res["within"]
    rows = [[v, *[f"{100 * w[j][v][p]['accuracy']:.1f}"
                  for p in ("cross-view", "cross-subject") for j in JOINT_SETS]]
            for v in variants]
    cv = w["native"][variants[0]]["cross-view"]
    cs = w["native"][variants[0]]["cross-subject"]
    lines = [table(["variant", "cross-view, 20 joints %", "cross-view, canonical15 %",
                    "cross-subject, 20 joints %", "cross-subject, canonical15 %"], rows), "",
             f"Test samples: cross-view {cv['n_test']} (training {cv['n_train']}), "
             f"cross-subject {cs['n_test']} (training {cs['n_train']}).", ""]
    if "auto" in variants:
        lines += ["`auto` chose (inner folds: leave-one-view-out over views 1, 2 for "
                  "cross-view, leave-one-subject-out for the others): " + "; ".join(
                      f"{p}, {j}: `{', '.join(w[j]['auto'][p].get('chosen', []))}`"
                      for j in JOINT_SETS for p in ("cross-view", "cross-subject")), ""]
    classes = list(cv["labels"])
    per = {v: recall(w["native"][v]["cross-view"]) for v in variants}
    return [*lines, "Cross-view, 20 joints: fraction of each class's view-3 clips recognised", "",
            table(["class", *variants],
                  [[c, *[("–" if per[v][c] is None else f"{per[v][c]:.2f}")
                         for v in variants]] for c in classes]), ""]


def across_md(res: dict[str, Any]) -> list[str]:
    """UTKinect ↔ NW-UCLA on the shared actions, both ways, against each one's own figure."""
    variants, a = res["variants"], res["across"]
    sh = a["utk_to_nw"]["shared"]
    lines = ["### UTKinect ↔ NW-UCLA on the shared actions (canonical15)", "",
             f"Shared actions ({len(sh['shared_classes'])}): " + "; ".join(
                 f"`{c}` = " + " / ".join(
                     f"{d} {', '.join(k for k, x in m.items() if x == c)}"
                     for d, m in sh["label_map"].items() if c in m.values())
                 for c in sh["shared_classes"]) + ". Cross-dataset: every labelled action of "
             "one dataset in those classes trains, every one of the other tests. The own "
             "cross-subject figure is the test dataset alone on the same classes (odd "
             "subjects train).", ""]
    rows = []
    for v in variants:
        u, nwd = a["utk_to_nw"]["variants"][v], a["nw_to_utk"]["variants"][v]
        gap = 100 * (u["own_cross_subject"]["accuracy"] - u["cross_dataset"]["accuracy"])
        rows.append([v, f"{100 * u['cross_dataset']['accuracy']:.1f}",
                     f"{100 * u['own_cross_subject']['accuracy']:.1f}", f"{gap:.1f}",
                     "yes" if gap <= 10 else "no",
                     f"{100 * nwd['cross_dataset']['accuracy']:.1f}",
                     f"{100 * nwd['own_cross_subject']['accuracy']:.1f}"])
    u0 = a["utk_to_nw"]["variants"][variants[0]]
    n0 = a["nw_to_utk"]["variants"][variants[0]]
    return [*lines, table(["variant", "UTKinect → NW-UCLA %", "NW-UCLA own cross-subject %",
                           "gap (points)", "within 10", "NW-UCLA → UTKinect %",
                           "UTKinect own cross-subject %"], rows), "",
            f"Samples: UTKinect → NW-UCLA trains on {u0['cross_dataset']['n_train']}, tests "
            f"{u0['cross_dataset']['n_test']} (NW-UCLA own: {u0['own_cross_subject']['n_train']}"
            f" / {u0['own_cross_subject']['n_test']}); NW-UCLA → UTKinect trains on "
            f"{n0['cross_dataset']['n_train']}, tests {n0['cross_dataset']['n_test']} "
            f"(UTKinect own: {n0['own_cross_subject']['n_train']} / "
            f"{n0['own_cross_subject']['n_test']}).", ""]


def measure(src: Path, utk_src: Path, variants: list[str]) -> dict[str, Any]:
    """Import both datasets into a temporary folder and run every evaluation of the section."""
    t_start = time.perf_counter()
    res: dict[str, Any] = {"variants": variants}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        report = import_nw_ucla(src, work / "nw", progress=False)
        import_utkinect(utk_src, work / "utk", progress=False)
        from drivers.skeleton_dataset import load

        ds = load(work / "nw")
        views: dict[str, int] = {}
        for s in ds.sequences:
            views[s.view] = views.get(s.view, 0) + 1
        copies = ds.meta.get("copies", {})
        res["import"] = {"sequences": report.sequences, "frames": report.frames,
                         "per_view": ", ".join(f"{k}: {n}" for k, n in sorted(views.items())),
                         "copies": len(copies) if isinstance(copies, dict) else 0,
                         "report": report.lines}
        res["import_s"] = time.perf_counter() - t_start
        log("NW-UCLA cross-view and cross-subject")
        res["within"] = within(work / "nw", variants)
        log("UTKinect <-> NW-UCLA")
        res["across"] = across(work / "nw", work / "utk", variants)
    res["seconds"] = time.perf_counter() - t_start
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--src", type=Path, default=SHARED / "NW-UCLA" / "nw_ucla_skeletons.tar.xz")
    ap.add_argument("--utk", type=Path, default=SHARED / "UTKinect-Action3D")
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), metavar="NAME",
                    help="variants to evaluate (any name edge-app evaluate --variant takes; "
                         f"default {' '.join(DEFAULT_VARIANTS)})")
    add_output_options(ap, "nw_ucla")
    args = ap.parse_args()
    if not args.render:
        for v in args.variants:
            if v != V.AUTO:
                V.variant_config(v)  # unknown names fail before any work
        command = " ".join(["python benchmarks/nw_ucla.py", *sys.argv[1:]])
        warnings.simplefilter("ignore")
        load0 = load_average()
        res = measure(args.src, args.utk, args.variants)
        save_results("nw_ucla", {"meta": run_meta(command, load0), **res}, args.out)
    print(render_section("nw_ucla", render, out_dir=args.out))
    return 0

if __name__ == "__main__":
    sys.exit(main())
