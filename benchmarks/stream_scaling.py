"""How stream training's cost grows with recorded time (issue 29).

Four KARD subjects (1-4, 18 actions, 30 fps) each get one continuous recording of their own
segments, chained in random orders (``synthetic_streams.chain``; still and return-to-rest
joins) until it is ``--minutes`` × 1, 2, 4 long. For each length: the leave-one-subject-out
``evaluate-stream`` computation (per held-out subject: ``train_stream_model`` on the other
three subjects' recordings and segments with the shipped settings, ``stream_training.CHOSEN``,
then the held-out recording decoded; ``commands/evaluate_stream._decoding``'s work) and a
``train`` on all four, each in its own process, with the seconds of every stage and the peak
memory (ru_maxrss). The growth exponent is log(t4 / t1) / log 4. ``--rate`` / ``--budget`` set the
internal frame rate and the tuning budget (``SETTINGS``). ``--jobs N``: every training's
tuner decodes on a local dask cluster of N workers (``stream_training.Decodings``; its start
counted in the row's total, as ``engine_start``).

    python benchmarks/stream_scaling.py [--minutes 3] [--plan chosen:train:1,chosen:loso:1,...]
        [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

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

NAME = "stream_scaling"
JS = "canonical15"
SUBJECTS = ("1", "2", "3", "4")
# (rate, budget, tuning rate), None: CHOSEN's own (the rows committed before a94aea0 ran when
# it was 15 Hz); "15hz": the internal rate at CHOSEN's budget; "full-rate": every frame at
# CHOSEN's budget; "before": every frame, every held-out second (this starting point);
# "tune15": every frame, the tuner's evaluations decoding the held-out streams at 15 Hz
SETTINGS: dict[str, tuple[float | None, float | None, float | None]] = {
    "chosen": (None, None, None), "15hz": (15.0, None, None), "full-rate": (0.0, None, None),
    "before": (0.0, 0.0, None), "tune15": (0.0, None, 15.0)}


def _kard(cache: Path) -> Path:
    from edge_app.datasets.kard import import_kard

    dest = cache / "kard"
    if not (dest / "dataset.json").exists():
        import_kard(SHARED / "KARD", dest, progress=False)
    return dest


def _data(root: Path, minutes: float) -> tuple[list[Any], list[Any]]:
    """The four subjects' samples and one recording each of about ``minutes``."""
    from drivers.joints import adapt
    from drivers.skeleton_dataset import load
    from edge_app.recognition.evaluation import Sample
    from edge_app.spotting.stream_training import from_joints
    from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain

    ds = load(root)
    samples, recs = [], []
    for sub in SUBJECTS:
        seqs = [s for s in ds.sequences if s.subject == sub]
        own = [(s.label, adapt(ds.joints(s.id), ds.joint_set, JS)) for s in seqs]
        samples += [Sample(f"{sub}/{i}", lab, sub, "1", j, fps=ds.fps)
                    for i, (lab, j) in enumerate(own)]
        rng = np.random.default_rng(int(sub))
        per_pass = sum(j.shape[0] for _, j in own) / ds.fps * 1.6  # with its joins
        pieces = [Piece(j, ds.fps, lab) for _ in range(max(1, math.ceil(minutes * 60 / per_pass)))
                  for lab, j in own]
        cs = chain(pieces, [], JS, rng, ChainOptions(n_actions=len(pieces), fps=ds.fps,
                                                     joins=("still", "rest")))
        n = min(cs.joints.shape[0], int(minutes * 60 * ds.fps))
        segs = [g for g in cs.segments if g[2] < n]
        recs.append(from_joints(sub, cs.joints[:n], ds.fps, segs, name=f"recording {sub}"))
    return samples, recs


def _options(rate: float | None, budget: float | None, tune_rate: float | None = None) -> Any:
    from edge_app.spotting import stream_training as st

    known = {f.name for f in fields(st.StreamTraining)}
    given: dict[str, Any] = {k: v for k, v in (("rate_hz", rate), ("tune_budget_s", budget),
                                               ("tune_rate_hz", tune_rate))
                             if v is not None and k in known}
    return replace(st.CHOSEN, **given)


def _row(root: Path, minutes: float, rate: float | None, budget: float | None, job: str,
         jobs: int | None = None, tune_rate: float | None = None) -> dict[str, Any]:
    """One measurement (in this process): 'loso' or 'train' (the tuner's decodings on a
    local cluster of ``jobs`` workers, None: here)."""
    from edge_app.parallel import Engine, EngineOptions
    from edge_app.spotting.stream_eval import score
    from edge_app.spotting.stream_training import DescriptorCache, deployed_f1

    samples, recs = _data(root, minutes)
    opt = _options(rate, budget, tune_rate)
    cache = DescriptorCache()
    stages: dict[str, float] = {}
    results = []
    t0 = time.perf_counter()
    with Engine(EngineOptions(jobs), show=False) as engine:
        stages["engine_start"] = time.perf_counter() - t0
        if job == "loso-folds":  # as evaluate-stream --protocol loso: a fold per task
            for got, res in engine.map(_fold, list(SUBJECTS), (samples, recs, opt),
                                       label="folds", show=False):
                for k, v in got.items():
                    stages[k] = stages.get(k, 0.0) + v
                results += res
        # loso: the folds one after another here; train: one training on all ("" held out)
        for held in {"loso": SUBJECTS, "train": ("",)}.get(job, ()):
            got, res, report = _train_and_decode(samples, recs, opt, held, cache, engine)
            for k, v in got.items():
                stages[k] = stages.get(k, 0.0) + v
            results += res
    out = {"minutes": minutes, "job": job, "jobs": jobs or 1,
           "frames": int(sum(r.seqs.size for r in recs)),
           "rate_hz": opt.rate_hz if hasattr(opt, "rate_hz") else 0.0,
           "tune_budget_s": getattr(opt, "tune_budget_s", 0.0),
           "seconds": {k: round(v, 1) for k, v in stages.items()},
           "total_s": round(time.perf_counter() - t0, 1),
           "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
    if job == "train":
        out["inner_f1"] = round(deployed_f1(report), 4)
        out["inner_f1_decoder"] = report.inner["real"]["f1"]
    out["peak_mb_children"] = round(
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)
    if job in ("loso", "loso-folds"):
        sc = score(results, 30.0, 0.5)
        out.update(f1=round(sc.f1, 4), precision=round(sc.precision, 4),
                   recall=round(sc.recall, 4))
    return out


def _fold(shared: tuple[list[Any], list[Any], Any], held: str
          ) -> tuple[dict[str, float], list[Any]]:
    """One LOSO fold (a task of ``loso-folds``): the training on the other subjects, serially,
    and the held-out recording decoded → (seconds per stage, results)."""
    from edge_app.spotting.stream_training import DescriptorCache

    samples, recs, opt = shared
    stages, results, _ = _train_and_decode(samples, recs, opt, held, DescriptorCache())
    return stages, results


def _train_and_decode(samples: list[Any], recs: list[Any], opt: Any, held: str, cache: Any,
                      engine: Any = None) -> tuple[dict[str, float], list[Any], Any]:
    """The stream training without subject ``held`` (its decodings on ``engine``, None:
    here) and ``held``'s recordings decoded → (seconds per stage, results, report)."""
    from edge_app.parallel import SERIAL
    from edge_app.spotting.stream_training import train_stream_model

    model, report = train_stream_model([s for s in samples if s.subject != held],
                                       [r for r in recs if r.subject != held], JS, opt,
                                       cache=cache, progress=False, engine=engine or SERIAL)
    stages = dict(report.seconds)
    t = time.perf_counter()
    results = _decode_held(model, recs, held, cache)
    stages["test_decoding"] = time.perf_counter() - t
    return stages, results, report


def _decode_held(model: Any, recs: list[Any], held: str, cache: Any) -> list[Any]:
    """The held-out subject's recordings decoded by ``model``: (detections, truth) each."""
    from drivers.skeleton_dataset import Segment
    from edge_app.spotting.decoder import decode

    out = []
    for r in (x for x in recs if x.subject == held):
        s = cache.at_rate(r, model.rate_hz, model.features, JS)
        costs = model.costs(cache.get(s, model.features, JS))
        out.append((decode(s.times_ns, s.seqs, costs, model.classes, model.decoder),
                    [Segment(r.name, *g) for g in r.segments]))
    return out


def _child(args: argparse.Namespace, root: Path, minutes: float, setting: str, job: str
           ) -> dict[str, Any]:
    rate, budget, tune_rate = SETTINGS[setting]
    cmd = [sys.executable, __file__, "--row", f"{minutes},{job}", "--root", str(root)]
    cmd += ["--rate", str(rate)] if rate is not None else []
    cmd += ["--budget", str(budget)] if budget is not None else []
    cmd += ["--tune-rate", str(tune_rate)] if tune_rate is not None else []
    cmd += ["--jobs", str(args.jobs)] if args.jobs else []
    log(f"{setting} {minutes:g} min {job}: " + " ".join(cmd[1:]))
    got = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    row = {"setting": setting, **json.loads(got.strip().splitlines()[-1])}
    log(json.dumps(row))
    return row


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """Every row (``--plan``: setting:job:length, in order), the JSON saved after each."""
    load0 = load_average()
    res: dict[str, Any] = {"rows": [], "subjects": list(SUBJECTS), "minutes": args.minutes}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.root) if args.root else _kard(Path(tmp))
        for item in args.plan.split(","):
            setting, job, k = item.split(":")
            res["rows"].append(_child(args, root, args.minutes * float(k), setting, job))
            save_results(NAME, {"meta": run_meta(" ".join(sys.argv), load0), **res}, args.out)
    return {"meta": run_meta(" ".join(sys.argv), load0), **res}


def exponent(rows: list[dict[str, Any]], setting: str, job: str, key: str) -> float | None:
    got = sorted((r["minutes"], r["total_s"] if key == "total" else r["seconds"].get(key, 0.0))
                 for r in rows if r["setting"] == setting and r["job"] == job)
    if len(got) < 2 or got[0][1] <= 0 or got[-1][1] <= 0:
        return None
    return round(math.log(got[-1][1] / got[0][1]) / math.log(got[-1][0] / got[0][0]), 2)


def render(res: dict[str, Any]) -> str:
    rows = res["rows"]
    stages = ["synthesise", "descriptors", "inner_folds", "tuning", "final", "test_decoding"]
    body = table(["settings", "job", "jobs", "minutes/subject", "frames (30 fps)", "rate Hz",
                  "tuning budget s", *[f"{s} s" for s in stages], "total s", "peak MB",
                  "test F1@0.5", "inner F1 (deployed / decoder)"],
                 [[r["setting"], r["job"], r.get("jobs", 1), r["minutes"], r["frames"],
                   r["rate_hz"],
                   r["tune_budget_s"], *[r["seconds"].get(s, "—") for s in stages], r["total_s"],
                   r["peak_mb"], r.get("f1", "—"),
                   f"{r['inner_f1']} / {r['inner_f1_decoder']}" if "inner_f1" in r else "—"]
                  for r in rows])
    exps = table(["settings", "job", "total", *stages],
                 [[s, j, exponent(rows, s, j, "total"),
                   *[exponent(rows, s, j, st) for st in stages]]
                  for s in dict.fromkeys(r["setting"] for r in rows)
                  for j in dict.fromkeys(r["job"] for r in rows)])
    return ("## Stream training against recorded time (issue 29)\n\n"
            f"{stamp_md(res['meta'])}\n\n{len(res['subjects'])} KARD subjects, one recording "
            "each; LOSO = four trainings on three subjects + the held-out recording decoded "
            "(loso: one fold after another, the tuner's decodings on the workers; loso-folds: "
            "a fold per worker, as evaluate-stream runs them; seconds per stage summed over "
            f"the folds); train = one on all four.\n\n{body}\n\nGrowth exponent (log(t_longest / "
            f"t_shortest) / log of the length ratio), total and per stage:\n\n{exps}\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=3.0, help="the 1× length per subject")
    p.add_argument("--plan", default="chosen:train:1,chosen:train:4,15hz:train:1,"
                   "chosen:train:2,chosen:loso:1,chosen:loso:4",
                   help="rows, in order: SETTING:JOB:LENGTH,... (settings "
                   f"{', '.join(SETTINGS)}; jobs loso, loso-folds (a fold per worker, as "
                   "evaluate-stream --protocol loso --jobs N), train; length × --minutes)")
    p.add_argument("--root", help="an imported KARD folder (default: imported from shared)")
    p.add_argument("--row", help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, help=argparse.SUPPRESS)
    p.add_argument("--budget", type=float, help=argparse.SUPPRESS)
    p.add_argument("--tune-rate", type=float, help=argparse.SUPPRESS)
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="the tuner's decodings on a local dask cluster of N worker processes "
                        "(default: in the training's process)")
    add_output_options(p, NAME)
    args = p.parse_args(argv)
    if args.row:
        minutes, job = args.row.split(",")
        print(json.dumps(_row(Path(args.root), float(minutes), args.rate, args.budget, job,
                              args.jobs, args.tune_rate)))
        return 0
    if not args.render:
        args.out.mkdir(parents=True, exist_ok=True)
        measure(args)
    print(render_section(NAME, render, out_dir=args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
