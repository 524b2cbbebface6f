"""``edge-app evaluate DIR --protocol loso --variant auto`` on every shared dataset (issue 14):
accuracy, the choice of each fold, time; written to the "auto_loso" section of RESULTS.md.

    python benchmarks/auto_loso.py --imported DIR [--json-dir OUT]
    python benchmarks/auto_loso.py --imported DIR --reuse LOG --json-dir OUT
    python benchmarks/auto_loso.py --render      # the section from the committed auto_loso.json

``--imported DIR``: a folder of imported datasets (``kard``, ``flo``, ``utk``, ``msr``,
``nwucla``: ``edge-app dataset import`` of each ../shared/datasets folder). Each evaluation is
its own ``edge-app`` process (wall and CPU time from its rusage); its ``--json`` goes to
``--json-dir`` (default: a temporary folder). ``--reuse LOG``: no run; the table from the JSON
files in ``--json-dir`` that the same command lines already wrote, with the times GNU time
printed for each in LOG (lines ``KEY wall W s, user U s, sys S s``). The summary of every
evaluation (accuracy, each fold's choice and time, wall/CPU, load) goes to
benchmarks/auto_loso.json, and the section is rendered from that file.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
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

DATASETS = (("kard", "KARD"), ("flo", "Florence3D"), ("utk", "UTKinect-Action3D segments"),
            ("msr", "MSR Action3D, all 20 actions"), ("nwucla", "NW-UCLA, all views"))


def run_one(root: Path, out: Path) -> dict[str, Any]:
    """One ``edge-app evaluate`` process: its JSON, wall and CPU seconds."""
    exe = Path(sys.executable).parent / "edge-app"
    cmd = [str(exe), "evaluate", str(root), "--protocol", "loso", "--variant", "auto",
           "--json", str(out), "--no-progress"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"doc": json.loads(out.read_text()), "wall_s": wall, "cpu_s": cpu,
            "load": os.getloadavg()}


def reused(key: str, out: Path, log_text: str) -> dict[str, Any]:
    """A run already made: its JSON and the times GNU time logged for it."""
    m = re.search(rf"^{key} wall ([\d.]+) s, user ([\d.]+) s, sys ([\d.]+) s", log_text, re.M)
    if m is None or not out.is_file():
        raise SystemExit(f"--reuse: no {out} or no '{key} wall ...' line in the log")
    load = re.findall(rf"== {key} \S+ load ([\d.]+) ([\d.]+) ([\d.]+)", log_text)
    return {"doc": json.loads(out.read_text()), "wall_s": float(m[1]),
            "cpu_s": float(m[2]) + float(m[3]),
            "load": tuple(float(x) for x in load[0]) if load else (float("nan"),) * 3}


def summary(key: str, name: str, r: dict[str, Any]) -> dict[str, Any]:
    """What auto_loso.json keeps of one evaluation: accuracy, each fold's choice and time."""
    (res,) = r["doc"]["results"]
    return {"key": key, "dataset": name, "n_test": res["n_test"], "accuracy": res["accuracy"],
            "folds": [{"chosen_variant": f["chosen_variant"], "seconds": f.get("seconds", 0.0),
                       "members": f.get("members", [f["chosen_variant"]])}
                      for f in res["folds"]],
            "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "load": list(r["load"])}


def row(d: dict[str, Any]) -> list[str]:
    chosen = Counter(f["chosen_variant"] for f in d["folds"])
    inner = sum(f["seconds"] for f in d["folds"])
    sizes = Counter(len(f.get("members", [0])) for f in d["folds"])
    return [d["dataset"], f"{d['n_test']}", f"{len(d['folds'])}", f"{100 * d['accuracy']:.1f}",
            ", ".join(f"`{v}` ×{n}" for v, n in chosen.most_common()),
            ", ".join(f"{k}×{n}" for k, n in sorted(sizes.items())),
            f"{inner:.0f}", f"{d['wall_s']:.0f} / {d['cpu_s']:.0f}",
            ", ".join(f"{x:.1f}" for x in d["load"])]


def render(res: dict[str, Any]) -> str:
    """The section from auto_loso.json alone."""
    return "\n".join([
        "## `--variant auto`, leave-one-subject-out, every shared dataset "
        "(`benchmarks/auto_loso.py`)", "", stamp_md(res["meta"]), "",
        "Each row is one `edge-app evaluate DIR --protocol loso --variant auto --json OUT` "
        "process on the dataset's native joints: in every fold `auto` chooses among the 28 "
        "candidates of `edge_app/recognition/selection.py` (then the winner at 15 and 30 frames) "
        "by leave-one-subject-out inside that fold's training subjects only, and the JSON "
        "records each fold's choice and inner scores. Inner s: the selections' own time, "
        "summed over folds; wall / CPU s: the whole process. The machine was shared with other "
        "work (load in the last column: at the end of each run, or at its start with --reuse), "
        "so times are upper bounds."
        + (" These runs were made by a shell loop over the same command lines (GNU time "
           "around each), and the table was written from their JSON with `--reuse`."
           if res["reused"] else ""), "",
        table(["dataset", "test sequences", "folds", "accuracy %", "chosen (folds)",
               "ensemble size k (folds)", "inner s",
               "wall / CPU s", "load 1/5/15 min"], [row(d) for d in res["datasets"]]), "", ""])


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--imported", type=Path)
    ap.add_argument("--json-dir", type=Path)
    ap.add_argument("--only", nargs="+", metavar="KEY", help="some of: "
                    + " ".join(k for k, _ in DATASETS))
    ap.add_argument("--reuse", type=Path, metavar="LOG")
    add_output_options(ap, "auto_loso")
    args = ap.parse_args()
    if args.render:
        print(render_section("auto_loso", render, out_dir=args.out))
        return 0
    if args.imported is None:
        raise SystemExit("--imported DIR is needed to measure (or --render to re-render)")
    out_dir = args.json_dir or Path(tempfile.mkdtemp())
    out_dir.mkdir(parents=True, exist_ok=True)
    load0 = load_average()
    datasets = []
    for key, name in DATASETS:
        if args.only and key not in args.only:
            continue
        root = args.imported / key
        if not (root / "dataset.json").is_file():
            raise SystemExit(f"{root}: no imported dataset; run 'edge-app dataset import' first")
        log(f"{name}: edge-app evaluate {root} --protocol loso --variant auto")
        r = (reused(key, out_dir / f"{key}.json", args.reuse.read_text()) if args.reuse
             else run_one(root, out_dir / f"{key}.json"))
        datasets.append(summary(key, name, r))
        log(f"  {100 * datasets[-1]['accuracy']:.1f} % in {r['wall_s']:.0f} s")
    command = " ".join(["python benchmarks/auto_loso.py", *sys.argv[1:]])
    res = {"meta": run_meta(command, load0), "reused": bool(args.reuse), "datasets": datasets}
    save_results("auto_loso", res, args.out)
    print(render_section("auto_loso", render, out_dir=args.out))
    return 0

if __name__ == "__main__":
    sys.exit(main())
