"""Issue 26, lever 3: the decoding spotter with and without its boundary model, on one
dataset's continuous recordings (``edge-app evaluate-stream``'s protocol and settings, the
validated ``CHOSEN`` with ``boundary`` off and on; the boundary model's weight is tuned from 0
inside the training subjects, so "on" may choose 0).

    python benchmarks/boundary_lever.py /tmp/imp/utk --out benchmarks/boundary_lever.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from edge_app.commands import evaluate_stream
from edge_app.spotting.stream_training import CHOSEN


def run_one(dataset: str, boundary: bool, work: Path) -> dict[str, Any]:
    """One evaluate-stream run with the boundary model off or on: its JSON, and per fold the
    chosen weight and the inner F1 (tuned, real held-out)."""
    out = work / f"boundary_{'on' if boundary else 'off'}.json"
    evaluate_stream.CHOSEN = replace(CHOSEN, boundary=boundary)
    args = argparse.Namespace(dataset=dataset, protocol="cross-subject", train_subjects=None,
                              test_subjects=None, variant="best", iou=0.5, spotter="decoding",
                              wait=None, synthetic=None, json=str(out), no_progress=True,
                              jobs=None, cluster=None)
    t0 = time.perf_counter()
    evaluate_stream.run(args)
    doc = json.loads(out.read_text())
    opts = doc["options"]
    return {"boundary": boundary, "f1": doc["f1"], "precision": doc["precision"],
            "recall": doc["recall"], "latency_s": doc["latency_s"],
            "per_iou": doc.get("per_iou"), "wall_s": round(time.perf_counter() - t0, 1),
            "weights": [p.get("boundary_weight", 0.0) for p in opts["decoder_by_fold"]],
            "inner_tuned": [i.get("f1_tuned") for i in opts["inner_by_fold"]],
            "inner_real": [i.get("real", {}).get("f1") for i in opts["inner_by_fold"]],
            "inner_deployed": [i.get("real_verified", i.get("real", {}).get("f1"))
                               for i in opts["inner_by_fold"]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--out", default="benchmarks/boundary_lever.json")
    ap.add_argument("--work", default="/tmp/boundary_lever")
    ap.add_argument("--only", choices=("off", "on"))
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = [run_one(a.dataset, b, work) for b in (False, True)
            if a.only is None or a.only == ("on" if b else "off")]
    doc = {"command": "python benchmarks/boundary_lever.py " + a.dataset,
           "machine": f"{platform.processor() or platform.machine()}, Python "
                      f"{platform.python_version()}",
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows}
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    for r in rows:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
