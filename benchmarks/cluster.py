"""The engine (``edge_app.parallel``, issue 27): one ``edge-app evaluate --protocol loso
--variant auto`` run serially and on a local dask cluster of 2 worker processes (``--jobs 2``)
in the same run, their ratio, the check that both wrote the same JSON, and from the measured
seconds per task the size and critical path of a fleet-sized job on paper; written to the
"cluster" section of RESULTS.md.

    python benchmarks/cluster.py --dataset /tmp/ml_data/flo --subjects 1,2,3,4,5,6
    python benchmarks/cluster.py --render   # the section from the committed cluster.json

``--dataset``: an imported skeleton-dataset/1 folder (``edge-app dataset import``), restricted
to ``--subjects`` (a linked copy in a temporary folder). Each run is its own ``edge-app``
process (wall time, and CPU time of it and its worker processes from rusage).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    add_output_options,
    load_average,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)

FLEET = {"robots": 50, "workers": (2, 16, 64)}  # the job sized on paper: LOSO over robots


def subset(src: Path, dest: Path, subjects: set[str]) -> int:
    """``src``'s sequences of these subjects as a dataset folder (joint files linked)."""
    (dest / "joints").mkdir(parents=True)
    shutil.copy(src / "dataset.json", dest / "dataset.json")
    kept_ids: set[str] = set()
    for name in ("sequences.csv", "objects.csv", "segments.csv"):
        if not (src / name).is_file():
            continue
        with (src / name).open() as f:
            rows = list(csv.DictReader(f))
        if name == "sequences.csv":
            rows = [r for r in rows if r["subject"] in subjects]
            kept_ids = {r["id"] for r in rows}
        else:
            rows = [r for r in rows if r["id"] in kept_ids]
        with (dest / name).open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["id"])
            w.writeheader()
            w.writerows(rows)
    for i in kept_ids:
        for p in (src / "joints").glob(f"{i}.*"):
            (dest / "joints" / p.name).symlink_to(p)
    return len(kept_ids)


def run_one(root: Path, out: Path, engine: list[str]) -> dict[str, Any]:
    """One ``edge-app evaluate`` process: its JSON, wall and CPU seconds."""
    exe = Path(sys.executable).parent / "edge-app"
    cmd = [str(exe), "evaluate", str(root), "--protocol", "loso", "--variant", "auto",
           "--json", str(out), "--no-progress", *engine]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0 = load_average()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    doc = json.loads(out.read_text())
    return {"command": " ".join(["edge-app", *cmd[1:]]), "doc": doc,
            "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "load": [load0, load_average()],
            # the folds' selections, each timed inside its task (on its worker)
            "selection_s": round(sum(f["seconds"] for f in doc["results"][0]["folds"]), 1)}


def no_seconds(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: no_seconds(v) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [no_seconds(v) for v in doc]
    return doc


def cluster_start_s() -> float:
    """Seconds to start and close a local cluster of 2 workers (no task)."""
    from edge_app.parallel import Engine, EngineOptions

    t0 = time.perf_counter()
    with Engine(EngineOptions(jobs=2), show=False):
        pass
    return round(time.perf_counter() - t0, 1)


def tasks_of(doc: dict[str, Any]) -> dict[str, Any]:
    """What the serial run's folds say about the tasks: per outer fold its selection's
    seconds and cells (candidates scored × inner folds), and the training set sizes."""
    (res,) = doc["results"]
    folds = [{"seconds": f["seconds"], "cells": len(f["inner_scores"]) * len(f["inner_subjects"]),
              "inner_folds": len(f["inner_subjects"]), "n_samples": f["n_samples"]}
             for f in res["folds"]]
    cell_s = sum(f["seconds"] for f in folds) / sum(f["cells"] for f in folds)
    return {"outer_folds": len(folds), "folds": folds, "cell_s": cell_s,
            "n_samples": res["n_test"], "accuracy": res["accuracy"]}


def fleet(t: dict[str, Any], robots: int, workers: int) -> dict[str, Any]:
    """The on-paper job: LOSO over ``robots`` groups of the measured group size, the auto grid
    (28 + 2 candidates) × inner folds per outer fold. A cell's NBNN search grows with its
    training rows × test rows: (robots − 2) groups against one, where the run measured
    (subjects − 2) against one."""
    subjects = t["outer_folds"]
    cell_s = t["cell_s"] * (robots - 2) / (subjects - 2)
    cells_per_fold = 30 * (robots - 1)
    fold_s = cells_per_fold * cell_s
    return {"workers": workers, "tasks_as_built": robots, "cells": robots * cells_per_fold,
            "cell_s": cell_s, "fold_s": fold_s,
            "as_built_s": math.ceil(robots / workers) * fold_s,  # one task per outer fold
            # every cell a task: the work over the workers, at least two cells (grid, frames)
            "cells_as_tasks_s": max(robots * cells_per_fold * cell_s / workers, 2 * cell_s)}


def render(res: dict[str, Any]) -> str:
    s, p = res["serial"], res["jobs2"]
    t = res["tasks"]
    rows = [[name, f"{r['wall_s']:.0f}", f"{r['cpu_s']:.0f}", f"{r['selection_s']:.0f}",
             f"{r['selection_s'] / r['wall_s']:.2f}", f"{100 * r['accuracy']:.1f}",
             " → ".join(f"{x[0]:.1f}" for x in r["load"])]
            for name, r in (("serial", s), ("--jobs 2", p))]
    sizing = [fleet(t, FLEET["robots"], w) for w in FLEET["workers"]]
    paper = [[f"{f['workers']}", f"{f['tasks_as_built']} (of {f['cells']:,} cells)",
              f"{f['cell_s']:.2f}", f"{f['fold_s'] / 60:.0f}", f"{f['as_built_s'] / 3600:.1f}",
              f"{f['cells_as_tasks_s'] / 3600:.2f}"] for f in sizing]
    return "\n".join([
        "## The engine: serial against a local dask cluster (`benchmarks/cluster.py`, issue 27)",
        "", stamp_md(res["meta"]), f"- load 1/5/15 min at the start: "
        f"{', '.join(f'{x:.1f}' for x in res['meta']['load']['start'])}; at the end: "
        f"{', '.join(f'{x:.1f}' for x in res['meta']['load']['end'])}", "",
        f"{res['dataset']}, subjects {res['subjects']} ({t['n_samples']} sequences): "
        "`edge-app evaluate DIR --protocol loso --variant auto` as one "
        "process, serially and with `--jobs 2` (a LocalCluster of 2 worker processes, 1 "
        "thread each, started inside the run), one after the other in the same run. "
        f"Ratio serial / --jobs 2: **{s['wall_s'] / p['wall_s']:.2f}×** in wall time; "
        f"the JSON of both runs is {'identical' if res['identical'] else 'DIFFERENT'} "
        "apart from the selections' own `seconds`. Starting and closing the 2-worker cluster "
        f"alone takes {res['cluster_start_s']:.1f} s. CPU s: the process and its workers.",
        "Selections s: the folds' selections, each timed inside its task, summed; "
        "their ratio to the wall time is how many ran at once on average (at most 1 serially, "
        "2 with two workers on two free cores).",
        "", table(["run", "wall s", "CPU s", "selections s", "selections / wall", "accuracy %",
                   "load 1 min, start → end"], rows), "",
        f"Tasks of this run: {t['outer_folds']} outer folds, one task each (its selection: "
        f"{t['folds'][0]['cells']} (candidate, inner fold) cells run in the task), then one fit "
        f"and test task per fold; the serial run's selections took {t['cell_s']:.3f} s per "
        "cell on average.", "",
        f"On paper, a fleet: LOSO over {FLEET['robots']} robots' recordings (each robot a "
        f"group of {t['n_samples'] / t['outer_folds']:.0f} sequences, as a subject here), the "
        f"auto grid (28 candidates, then 2 frame counts) × {FLEET['robots'] - 1} inner folds in "
        "each outer fold. A cell's NBNN search grows with its training × test rows, so the "
        f"measured cell time is scaled by ({FLEET['robots']} − 2) / ({t['outer_folds']} − 2). "
        "As built, an outer fold is one task (critical path: one fold's selection, then its "
        "fit), so at most one worker per robot is busy; with cells as tasks (a graph not built: "
        "the fold's selection spread over its cells) the critical path is two cells and the "
        "work divides by the workers.", "",
        table(["workers", "tasks as built", "cell s", "fold min", "as built h",
               "cells as tasks h"], paper), "", ""])


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--subjects", default="1,2,3,4,5,6")
    add_output_options(ap, "cluster")
    args = ap.parse_args()
    if args.render:
        print(render_section("cluster", render, out_dir=args.out))
        return 0
    if args.dataset is None:
        raise SystemExit("--dataset DIR is needed to measure (or --render to re-render)")
    load0 = load_average()
    tmp = Path(tempfile.mkdtemp())
    root = tmp / "data"
    subjects = {s.strip() for s in args.subjects.split(",") if s.strip()}
    log(f"{subset(args.dataset, root, subjects)} sequences of subjects {args.subjects}")
    start_s = cluster_start_s()
    runs = {}
    for key, engine in (("serial", []), ("jobs2", ["--jobs", "2"])):
        log(f"{key}: evaluate --protocol loso --variant auto {' '.join(engine)}")
        runs[key] = run_one(root, tmp / f"{key}.json", engine)
        log(f"  {runs[key]['wall_s']:.0f} s wall")
    same = no_seconds(runs["serial"]["doc"]) == no_seconds(runs["jobs2"]["doc"])
    name = json.loads((args.dataset / "dataset.json").read_text())["name"]
    res = {"dataset": name, "subjects": args.subjects, "identical": same,
           "cluster_start_s": start_s, "tasks": tasks_of(runs["serial"]["doc"])}
    for key, r in runs.items():
        res[key] = {"command": r["command"].replace(str(root), "DIR"), "wall_s": r["wall_s"],
                    "cpu_s": r["cpu_s"], "selection_s": r["selection_s"], "load": r["load"],
                    "accuracy": r["doc"]["results"][0]["accuracy"]}
    res["meta"] = run_meta(" ".join(["python benchmarks/cluster.py", *sys.argv[1:]]), load0)
    save_results("cluster", res, args.out)
    print(render_section("cluster", render, out_dir=args.out))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
