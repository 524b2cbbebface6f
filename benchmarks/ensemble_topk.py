"""Choose less, combine more (issue 26, lever 1): LOSO on one dataset, ``auto``'s single pick
against an ensemble of its top-k candidates (per-query normalised NBNN class costs averaged).

In every outer fold the 28 candidates of ``selection.GRID`` are ranked by their leave-one-
subject-out accuracy inside the fold's training subjects (``auto`` without its 15/30-frame
step); auto takes the first, the ensemble the first k. Each candidate's class costs of a test
segment are divided by their mean over the classes (scale-free across feature spaces), then
averaged over the k candidates; the lowest wins. Runs on ``pitch_per_person``'s engine
(``selection``'s linear one). Writes benchmarks/ensemble_topk.json and its RESULTS.md section.

    python benchmarks/ensemble_topk.py --imported /tmp/ml_data/flo [--name Florence3D]
    python benchmarks/ensemble_topk.py --render
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    add_output_options,
    fmt_load,
    load_average,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from benchmarks.pitch_per_person import class_costs, engine
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.selection import GRID

KS = (1, 2, 3, 5, 8)


def normalised(costs: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    """Each row divided by its mean over the classes."""
    c = costs.astype(np.float64)
    return c / np.maximum(c.mean(axis=1, keepdims=True), 1e-12)


def measure(root: Path) -> dict[str, Any]:
    samples, js, _ = load_training_samples([root], "canonical15")
    n_subj = len({s.subject for s in samples})
    subjects = list(range(n_subj))
    inner: dict[str, list[float]] = {}  # candidate → inner accuracy per outer fold
    test: dict[str, list[npt.NDArray[np.float64]]] = {}  # candidate → normalised test costs
    labels = None
    t0 = time.perf_counter()
    for c in GRID:
        e = engine(samples, c, js, 0)
        labels = [e.sample_label[e.sample_subject == h] for h in subjects]
        inner[c], test[c] = [], []
        for h in subjects:
            rest = [x for x in subjects if x != h]
            hits = 0
            for g in rest:
                costs, present = class_costs(e, [x for x in rest if x != g], g, False)
                hits += int(np.sum(present[np.argmin(costs, axis=1)] == labels[g]))
            inner[c].append(hits / int(np.isin(e.sample_subject, rest).sum()))
            costs, present = class_costs(e, rest, h, False)
            assert len(present) == len({s.label for s in samples})  # every class trains
            test[c].append(normalised(costs))
        log(f"  {c}: LOSO {100 * accuracy(test[c], labels):.1f} "
            f"({time.perf_counter() - t0:.0f} s)")
    assert labels is not None
    return {"name": "", "n": len(samples), "wall_s": time.perf_counter() - t0,
            "single": {c: accuracy(test[c], labels) for c in GRID},
            **combine(inner, test, labels)}


def accuracy(costs: list[npt.NDArray[np.float64]], labels: list[npt.NDArray[np.intp]]
             ) -> float:
    hits = sum(int(np.sum(np.argmin(c, axis=1) == y)) for c, y in zip(costs, labels,
                                                                     strict=True))
    return hits / sum(len(y) for y in labels)


def combine(inner: dict[str, list[float]], test: dict[str, list[npt.NDArray[np.float64]]],
            labels: list[npt.NDArray[np.intp]]) -> dict[str, Any]:
    """Per k: the pooled test accuracy of the top-k ensemble, each fold's top-k (ranked by
    the inner scores, ties to the earlier candidate) and how many distinct sets they make."""
    out: dict[str, Any] = {"ensembles": {}}
    for k in KS:
        picks, costs = [], []
        for h in range(len(labels)):
            rank = sorted(GRID, key=lambda c: (-inner[c][h], GRID.index(c)))[:k]
            picks.append(rank)
            costs.append(np.mean([test[c][h] for c in rank], axis=0))
        out["ensembles"][str(k)] = {"accuracy": accuracy(costs, labels), "folds": picks,
                                    "distinct": len({tuple(sorted(p)) for p in picks})}
    out["inner"] = inner
    return out


def render(res: dict[str, Any]) -> str:
    r = res["result"]
    single = r["single"]
    best = max(single, key=lambda c: single[c])
    lines = ["## Top-k ensemble against auto's single pick (`benchmarks/ensemble_topk.py`)", "",
             stamp_md(res["meta"]), "",
             f"Load average (1/5/15 min) at the start and end: "
             f"{fmt_load(res['meta']['load']['start'])}; {fmt_load(res['meta']['load']['end'])}"
             ".", "",
             f"{r['name']} ({r['n']} segments), leave-one-subject-out, canonical15. In each fold "
             f"the {len(single)} candidates of `selection.GRID` are ranked by LOSO inside its "
             "training subjects (`auto` without its 15/30-frame step); k = 1 is auto's pick; "
             "k > 1 averages the k candidates' per-query class costs, each divided by its mean "
             "over the classes.", ""]
    rows = [[k, f"{100 * e['accuracy']:.1f}", e["distinct"],
             ", ".join(f"`{c}` ×{n}" for c, n in Counter(
                 x for f in e["folds"] for x in f).most_common(4))]
            for k, e in r["ensembles"].items()]
    lines += [table(["k", "LOSO %", "distinct sets over the folds", "most used (fold × member)"],
                    rows), "",
              f"Best single candidate on the test folds: `{best}` {100 * single[best]:.1f} %; "
              f"eigenjoints {100 * single['eigenjoints']:.1f} %. Wall time "
              f"{r['wall_s'] / 60:.0f} min."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--imported", type=Path, help="an imported skeleton-dataset/1 folder")
    ap.add_argument("--name", default="Florence3D")
    add_output_options(ap, "ensemble_topk")
    args = ap.parse_args()
    if not args.render:
        warnings.simplefilter("ignore")
        command = "python benchmarks/ensemble_topk.py" + "".join(f" {a}" for a in sys.argv[1:])
        load0 = load_average()
        result = measure(args.imported)
        result["name"] = args.name
        save_results("ensemble_topk", {"meta": run_meta(command, load0), "result": result},
                     args.out)
    print(render_section("ensemble_topk", render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
