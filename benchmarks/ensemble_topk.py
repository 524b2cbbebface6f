"""Choose less, combine more (issue 26, lever 1): LOSO on one dataset, ``auto``'s single pick
against an ensemble of its top-k candidates (per-query normalised NBNN class costs averaged).

In every outer fold the 28 candidates of ``selection.GRID`` are ranked by their leave-one-
subject-out accuracy inside the fold's training subjects (``auto`` without its 15/30-frame
step); auto takes the first, the ensemble the first k. Each candidate's class costs of a test
segment are divided by their mean over the classes (scale-free across feature spaces), then
averaged over the k candidates; the lowest wins. Runs on ``pitch_per_person``'s engine
(``selection``'s linear one). Writes benchmarks/ensemble_topk.json and its RESULTS.md section.

    python benchmarks/ensemble_topk.py --imported /tmp/ml_data/flo [--name Florence3D]
    (each run adds its dataset to the JSON; the section shows every dataset run)
    python benchmarks/ensemble_topk.py --render
"""

from __future__ import annotations

import argparse
import json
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


def widened(costs: npt.NDArray[np.float64], present: npt.NDArray[np.intp], n_classes: int
            ) -> npt.NDArray[np.float64]:
    """(n, n_classes) costs: the classes an inner fold's training lacks cost +inf."""
    out = np.full((len(costs), n_classes), np.inf)
    out[:, present] = costs
    return out


def measure(root: Path) -> dict[str, Any]:
    """Every candidate's inner accuracy and normalised inner and test class costs per outer
    fold, then the top-k ensembles (:func:`combine`)."""
    samples, js, _ = load_training_samples([root], "canonical15")
    subjects = list(range(len({s.subject for s in samples})))
    n_classes = len({s.label for s in samples})
    inner: dict[str, list[float]] = {}  # candidate → inner accuracy per outer fold
    inner_costs: dict[str, list[list[npt.NDArray[np.float64]]]] = {}  # per outer, per inner
    test: dict[str, list[npt.NDArray[np.float64]]] = {}  # candidate → normalised test costs
    labels: list[npt.NDArray[np.intp]] = []
    t0 = time.perf_counter()
    for c in GRID:
        e = engine(samples, c, js, 0)
        labels = [e.sample_label[e.sample_subject == h] for h in subjects]
        inner[c], inner_costs[c], test[c] = [], [], []
        for h in subjects:
            rest = [x for x in subjects if x != h]
            folds = []
            for g in rest:
                costs, present = class_costs(e, [x for x in rest if x != g], g, False)
                folds.append(widened(normalised(costs), present, n_classes))
            inner_costs[c].append(folds)
            inner[c].append(accuracy(folds, [labels[g] for g in rest]))
            costs, present = class_costs(e, rest, h, False)
            assert len(present) == len({s.label for s in samples})  # every class trains
            test[c].append(normalised(costs))
        log(f"  {c}: LOSO {100 * accuracy(test[c], labels):.1f} "
            f"({time.perf_counter() - t0:.0f} s)")
    return {"n": len(samples), "wall_s": time.perf_counter() - t0,
            "single": {c: accuracy(test[c], labels) for c in GRID},
            **combine(inner, inner_costs, test, labels)}


def accuracy(costs: list[npt.NDArray[np.float64]], labels: list[npt.NDArray[np.intp]]
             ) -> float:
    hits = sum(int(np.sum(np.argmin(c, axis=1) == y)) for c, y in zip(costs, labels,
                                                                     strict=True))
    return hits / sum(len(y) for y in labels)


def combine(inner: dict[str, list[float]],
            inner_costs: dict[str, list[list[npt.NDArray[np.float64]]]],
            test: dict[str, list[npt.NDArray[np.float64]]],
            labels: list[npt.NDArray[np.intp]]) -> dict[str, Any]:
    """Per k: the pooled test accuracy of the top-k ensemble, each fold's top-k (ranked by
    the inner scores, ties to the earlier candidate) and how many distinct sets they make;
    "chosen": per outer fold the k of ``KS`` whose ensemble scores best on that fold's inner
    folds (ties: the smaller k), so k too is chosen inside the training subjects."""
    out: dict[str, Any] = {"ensembles": {}}
    n = len(labels)
    ranks = [sorted(GRID, key=lambda c: (-inner[c][h], GRID.index(c))) for h in range(n)]
    inner_acc = {k: [accuracy([np.mean([inner_costs[c][h][i] for c in ranks[h][:k]], axis=0)
                               for i in range(n - 1)],
                              [labels[g] for g in range(n) if g != h]) for h in range(n)]
                 for k in KS}
    chosen_k = [max(KS, key=lambda k: (inner_acc[k][h], -k)) for h in range(n)]
    for name, ks in [(str(k), [k] * n) for k in KS] + [("chosen", chosen_k)]:
        picks = [ranks[h][:ks[h]] for h in range(n)]
        costs = [np.mean([test[c][h] for c in picks[h]], axis=0) for h in range(n)]
        out["ensembles"][name] = {"accuracy": accuracy(costs, labels), "folds": picks,
                                  "distinct": len({tuple(sorted(p)) for p in picks}),
                                  "k": ks, "inner": [inner_acc[k][h]
                                                     for h, k in enumerate(ks)]}
    out["inner"] = inner
    return out


def summary_row(name: str, r: dict[str, Any]) -> list[object]:
    """One dataset: auto (k = 1), each k, k chosen inside, the best single and eigenjoints."""
    single = r["single"]
    best = max(single, key=lambda c: single[c])
    ens = r["ensembles"]
    ks = Counter(ens["chosen"]["k"])
    return [name, r["n"], *(f"{100 * ens[str(k)]['accuracy']:.1f}" for k in KS),
            f"{100 * ens['chosen']['accuracy']:.1f} (k: "
            + ", ".join(f"{k}×{n}" for k, n in sorted(ks.items())) + ")",
            f"{100 * single[best]:.1f} (`{best}`)", f"{100 * single['eigenjoints']:.1f}",
            ens["1"]["distinct"], f"{r['wall_s'] / 60:.0f}"]


def render(res: dict[str, Any]) -> str:
    runs = res["datasets"]
    lines = ["## Top-k ensemble against auto's single pick (`benchmarks/ensemble_topk.py`)", "",
             "Leave-one-subject-out, canonical15, pooled over the folds. In each outer fold the "
             f"{len(GRID)} candidates of `selection.GRID` are ranked by LOSO inside its training "
             "subjects (`auto` without its 15/30-frame step); k = 1 is auto's pick; k > 1 "
             "averages the top k candidates' per-query class costs, each divided by its mean "
             "over the classes; *chosen*: per outer fold the k whose ensemble scores best on "
             "the inner folds (ties: the smaller). One run per dataset:", ""]
    for name, r in runs.items():
        m = r["meta"]
        lines.append(f"- {name}: `{m['command']}`, {m['date']}, commit {m['commit']}, load "
                     f"{fmt_load(m['load']['start'])} → {fmt_load(m['load']['end'])}")
    lines += ["", f"Machine: {next(iter(runs.values()))['meta']['machine']}.", "",
              table(["dataset", "segments", *(f"k={k} %" for k in KS), "k chosen inside %",
                     "best single %", "eigenjoints %", "distinct auto picks", "min"],
                    [summary_row(n, r) for n, r in runs.items()]), ""]
    for name, r in runs.items():
        rows = [[k, f"{100 * e['accuracy']:.1f}", e["distinct"],
                 ", ".join(f"`{c}` ×{n}" for c, n in Counter(
                     x for f in e["folds"] for x in f).most_common(4))]
                for k, e in r["ensembles"].items()]
        lines += [f"{name}, members per k:", "",
                  table(["k", "LOSO %", "distinct sets over the folds",
                         "most used (fold × member)"], rows), ""]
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
        result["meta"] = run_meta(command, load0)
        path = args.out / "ensemble_topk.json"
        old = json.loads(path.read_text()) if path.is_file() else {}
        runs = {**old.get("datasets", {}), args.name: result}
        save_results("ensemble_topk", {"meta": result["meta"], "datasets": runs}, args.out)
    print(render_section("ensemble_topk", render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
