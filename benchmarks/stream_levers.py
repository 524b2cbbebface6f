"""Issue 26, lever 3: the decoding spotter with and without a lever, on one dataset's
continuous recordings (``edge-app evaluate-stream``'s protocol and settings: the validated
``CHOSEN``, and ``CHOSEN`` with the lever on; a lever's weight is tuned from 0 inside the
training subjects, so "on" may choose 0). Levers: the frame classifier
(``spotting.frame_classifier``). The boundary model measured before it (start/end log-odds
fitted on the synthetic streams' exact boundaries) was run with this script at commit
5d62192 and retired (RESULTS.md, "Stream levers").

    python benchmarks/stream_levers.py /tmp/imp/utk --out benchmarks/stream_levers.json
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

LEVERS: dict[str, dict[str, Any]] = {"off": {}, "frame classifier": {"frame_classifier": True}}
WEIGHT = {"frame classifier": "frame_weight"}


def run_one(dataset: str, lever: str, work: Path) -> dict[str, Any]:
    """One evaluate-stream run with ``lever`` (a key of :data:`LEVERS`): its JSON, and per
    fold the lever's chosen weight and the inner F1 (tuned, real held-out, deployed)."""
    out = work / f"{lever.replace(' ', '_')}.json"
    evaluate_stream.CHOSEN = replace(CHOSEN, **LEVERS[lever])
    args = argparse.Namespace(dataset=dataset, protocol="cross-subject", train_subjects=None,
                              test_subjects=None, variant="best", iou=0.5, spotter="decoding",
                              wait=None, synthetic=None, json=str(out), no_progress=True,
                              jobs=None, cluster=None)
    t0 = time.perf_counter()
    evaluate_stream.run(args)
    doc = json.loads(out.read_text())
    opts = doc["options"]
    return {"lever": lever, "f1": doc["f1"], "precision": doc["precision"],
            "recall": doc["recall"], "latency_s": doc["latency_s"],
            "per_iou": doc.get("per_iou"), "wall_s": round(time.perf_counter() - t0, 1),
            "weights": [p.get(WEIGHT.get(lever, ""), 0.0) for p in opts["decoder_by_fold"]],
            "inner_tuned": [i.get("f1_tuned") for i in opts["inner_by_fold"]],
            "inner_real": [i.get("real", {}).get("f1") for i in opts["inner_by_fold"]],
            "inner_deployed": [i.get("real_verified", i.get("real", {}).get("f1"))
                               for i in opts["inner_by_fold"]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--out", default="benchmarks/stream_levers.json")
    ap.add_argument("--work", default="/tmp/stream_levers")
    ap.add_argument("--only", choices=tuple(LEVERS), nargs="+")
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    rows = [run_one(a.dataset, lever, work) for lever in a.only or LEVERS]
    doc = {"command": "python benchmarks/stream_levers.py " + a.dataset,
           "machine": f"{platform.processor() or platform.machine()}, Python "
                      f"{platform.python_version()}",
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows}
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    for r in rows:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
