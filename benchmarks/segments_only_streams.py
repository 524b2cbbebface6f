"""Models trained on segments only (KARD, Florence3D: no continuous recordings): the decoding
spotter trained on synthetic streams chained from the training subjects' own segments, against
frame voting over rolling windows (the spotter such models used to get), issue 24 item 1.

Leave-one-subject-out over the first ``--subjects`` subjects of each dataset: the model is
trained on the other subjects' segments; the held-out subject's segments are chained into
synthetic streams (still / return-to-rest joins, a seed no training stream uses) and streamed
frame by frame through each spotter; F1@0.5 pooled over the held-out streams
(``edge_app.spotting.stream_eval.score``, the PKU-MMD matching of ``evaluate-stream``).

    python benchmarks/segments_only_streams.py [--subjects 10] [--imported DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.common import ROOT, SHARED, log, stamp, table, write_section
from drivers.skeleton_dataset import Segment
from drivers.types import Frame, Skeleton
from edge_app.datasets.florence3d import import_florence3d
from edge_app.datasets.kard import import_kard
from edge_app.recognition.data import load_training_samples
from edge_app.recognition.evaluation import Sample
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.stream_eval import score
from edge_app.spotting.stream_training import LabelledStream, synthesise
from edge_app.spotting.synthetic_streams import ChainOptions

JS = "canonical15"
DATASETS = (("KARD", "kard", import_kard, "KARD"),
            ("Florence3D", "flo", import_florence3d, "Florence3D"))
TEST_SEED = 1000  # the training streams use seeds 0 and 1
OUT = ROOT / "benchmarks" / "segments_only.json"
Results = list[tuple[list[SpottedAction], list[Segment]]]


def frames(s: LabelledStream) -> Iterator[Frame]:
    """The stream's frames as a replayed source gives them (one skeleton each)."""
    conf = np.ones(s.joints.shape[1], np.float32)
    for j, t, q in zip(s.joints, s.times_ns, s.seqs, strict=True):
        yield Frame(seq=int(q), t_ns=int(t), t_host_ns=0,
                    skeletons=(Skeleton(0, JS, j, conf),), source_kind="replay")


def stream_through(spotter: Any, s: LabelledStream) -> list[SpottedAction]:
    out = [d for f in frames(s) for d in spotter.push(f)]
    return out + list(spotter.finish())


def truth(s: LabelledStream) -> list[Segment]:
    return [Segment(s.name, lab, a, b) for lab, a, b in s.segments]


def decoding_spotter(train: Sequence[Sample]) -> Callable[[], Any]:
    """The decoding spotter as ``edge-app train --spotter decoding`` gives a segments-only
    model (``train_decoding`` with no recordings: synthetic streams, the SEGMENTS_ONLY caps)."""
    from edge_app.spotting.decoding import DecodingSpotter, train_decoding

    model, _ = train_decoding(train, [], JS)
    return lambda: DecodingSpotter(model)


def voting_spotter(train: Sequence[Sample]) -> Callable[[], Any]:
    """Frame voting (``benchmarks/voting_spotter.py``, retired from edge_app) on the recogniser
    ``edge-app train`` fits for a segments-only model (variant best, no background class), at
    its defaults."""
    from benchmarks.voting_spotter import VotingSpotter
    from edge_app.recognition.variants import make_classifier

    m = make_classifier("best", JS).fit([s.joints for s in train], [s.label for s in train],
                                        [s.object for s in train],
                                        fps=[float(s.fps or 30.0) for s in train])
    return lambda: VotingSpotter(m)


SPOTTERS: dict[str, Callable[[Sequence[Sample]], Callable[[], Any]]] = {
    "decoding": decoding_spotter, "voting": voting_spotter}


def dataset_block(name: str, samples: list[Sample], n_subjects: int, spotters: Sequence[str]
                  ) -> dict[str, Any]:
    subjects = sorted({s.subject for s in samples}, key=lambda x: (len(x), x))[:n_subjects]
    results: dict[str, Results] = {k: [] for k in spotters}
    seconds = dict.fromkeys(spotters, 0.0)
    for h in subjects:
        train = [s for s in samples if s.subject != h]
        held = [s for s in samples if s.subject == h]
        streams = synthesise(held, {}, 1, JS, ChainOptions(), TEST_SEED)
        for k in spotters:
            t0 = time.perf_counter()
            make = SPOTTERS[k](train)
            results[k] += [(stream_through(make(), s), truth(s)) for s in streams]
            seconds[k] += time.perf_counter() - t0
            f = score(results[k], float(held[0].fps or 30.0)).f1
            log(f"{name} subject {h}: {k} pooled F1@0.5 so far {f:.3f} "
                f"({seconds[k]:.0f} s)")
    fps = float(samples[0].fps or 30.0)
    out: dict[str, Any] = {"subjects": subjects, "n_streams": len(results[spotters[0]]),
                           "n_actions": sum(len(t) for _, t in results[spotters[0]])}
    for k in spotters:
        sc = score(results[k], fps)
        out[k] = {"f1": round(sc.f1, 4), "precision": round(sc.precision, 4),
                  "recall": round(sc.recall, 4), "latency_s": round(sc.latency_s, 3),
                  "seconds": round(seconds[k], 1)}
    return out


def markdown(res: dict[str, Any], command: str) -> str:
    rows = []
    for name, block in res["datasets"].items():
        for k in res["spotters"]:
            b = block[k]
            rows.append([name, k, f"{b['f1']:.3f}", f"{b['precision']:.3f}",
                         f"{b['recall']:.3f}", f"{b['latency_s']:.2f}",
                         len(block["subjects"]), block["n_streams"], block["n_actions"],
                         f"{b['seconds']:.0f}"])
    return ("## Segments-only models: decoding on synthetic streams against voting "
            "(`benchmarks/segments_only_streams.py`, issue 24 item 1)\n\n"
            + stamp(command) + "\n"
            "Leave-one-subject-out over the subjects listed; the held-out subject's segments "
            "chained into synthetic streams (8 actions each, still / return-to-rest joins); "
            "F1 at IoU 0.5 pooled over those streams; seconds: training + streaming, all "
            "folds.\n\n"
            + table(["dataset", "spotter", "F1@0.5", "precision", "recall", "latency s",
                     "folds", "streams", "actions", "s"], rows) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--subjects", type=int, default=10, help="folds per dataset (LOSO)")
    ap.add_argument("--imported", type=Path, default=None,
                    help="folder with imported copies (kard, flo) instead of importing")
    ap.add_argument("--spotters", default=",".join(SPOTTERS))
    ap.add_argument("--datasets", default=",".join(d[0] for d in DATASETS),
                    help="which of them (comma-separated names)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    spotters = [k for k in args.spotters.split(",") if k]
    res: dict[str, Any] = {"spotters": spotters, "datasets": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, short, fn, src in [d for d in DATASETS if d[0] in args.datasets.split(",")]:
            root = args.imported / short if args.imported else Path(tmp) / short
            if not args.imported:
                fn(SHARED / src, root, progress=False)
            samples, _, _ = load_training_samples([root], JS)
            res["datasets"][name] = dataset_block(name, samples, args.subjects, spotters)
    OUT.write_text(json.dumps(res, indent=1) + "\n")
    text = markdown(res, "python benchmarks/segments_only_streams.py"
                    + "".join(f" {a}" for a in sys.argv[1:]))
    write_section("segments_only", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
