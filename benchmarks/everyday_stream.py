"""The shipped everyday model's stream model: which training settings win inside the training
subjects.

    python benchmarks/everyday_stream.py [--levers NAME,NAME] [--work DIR] [--recipe FILE]
    python benchmarks/everyday_stream.py --render   # the section from everyday_stream.json

The inputs are the recipe's (``models/recipes/recogniser_everyday.yaml``, read and imported by
``edge_app.commands.recipe``: KARD, Florence3D and UTKinect's everyday actions in canonical15,
the recipe's held-out subject of each left out; UTKinect's continuous recordings; MSR
Action3D's other actions as background movement). Each lever trains the stream model on the
training subjects with one change from the recipe's settings (``stream_training.CHOSEN`` with
the recipe's spotter settings on top, as ``edge-app train --recipe`` trains it) and reports
F1@0.5 over the training subjects' real recordings, each scored by pools of the other subject
groups (what the build chooses by), and, for information only, over the held-out subject's
recordings. Measures into benchmarks/everyday_stream.json and renders the section from it;
--work keeps each lever's result there and a rerun with the same DIR resumes. The section's
text below its table (per-class findings, the decision, earlier runs) is written by hand,
after a KEEP line (``benchmarks.common.KEEP``) that a re-run carries over.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    ROOT,
    add_output_options,
    load_average,
    log,
    previous_run,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
    write_section,
)
from drivers.skeleton_dataset import Segment
from edge_app.commands.recipe import Inputs, Recipe, held_out, load_inputs, read_recipe
from edge_app.spotting.decoder import decode
from edge_app.spotting.stream_eval import score
from edge_app.spotting.stream_model import StreamModel
from edge_app.spotting.stream_training import (
    CHOSEN,
    DescriptorCache,
    LabelledStream,
    StreamTraining,
    deployed_f1,
    from_recording,
    train_stream_model,
)

NAME = "everyday_stream"
RECIPE = ROOT / "models" / "recipes" / "recogniser_everyday.yaml"
UTK = "UTKinect-Action3D"  # the recipe's dataset with continuous recordings


def recipe_training(recipe: Recipe) -> StreamTraining:
    """The settings ``edge-app train --recipe`` trains the decoding spotter with: ``CHOSEN``
    with the recipe's spotter settings on top (pool options merged)."""
    given = dict(recipe.spotter_settings)
    pools = replace(CHOSEN.pools, **dict(given.pop("pools", {})))
    return replace(CHOSEN, **given, pools=pools)


def levers(build: StreamTraining) -> list[tuple[str, str, StreamTraining, str]]:
    """(name, what, options, extra): extra "no_distractors" leaves MSR's background movement
    out, "utk_only" trains on UTKinect alone."""
    def pools(**changes: Any) -> StreamTraining:
        return replace(build, pools=replace(build.pools, **changes))

    return [
        ("build", "the build's settings: pools of 3000 random frames per class", build, ""),
        ("k-means 3000", "pools of 3000 k-means centres per class", pools(compress="kmeans"),
         ""),
        ("hnsw all frames", "every training frame pooled, hnswlib search",
         pools(class_rows=0, background_rows=0, search="hnsw"), ""),
        ("hnsw k-means 10000", "10000 k-means centres per class, hnswlib search",
         pools(class_rows=10000, background_rows=10000, compress="kmeans", search="hnsw"), ""),
        ("tuned on real only", "settings tuned on the real recordings only",
         replace(build, tune_synthetic=0), ""),
        ("no MSR background", "synthetic joins without MSR Action3D's movement", build,
         "no_distractors"),
        ("no verifier", "no logistic verifier of decoded segments (the build keeps it where "
         "its nested F1 wins)", replace(build, verifier=False), ""),
        ("verifier without re-tuning", "the verifier on the decoder as tuned without it (the "
         "build tunes bias, rate bias and minimum confidence again on the verifier's nested "
         "F1)", replace(build, verifier_tune=False), ""),
        ("no minimum confidence", "every final segment reported, whatever its margin",
         replace(build, held=(("min_confidence", 0.0),)), ""),
        ("no refractory gap", "a repeat of the action just reported is a new action",
         replace(build, held=(("refractory_s", 0.0),)), ""),
        ("9 subject groups", "inner folds of one subject per dataset (8/9 of the subjects "
         "pool)", replace(build, n_folds=9), ""),
        ("UTKinect only", "UTKinect's segments and recordings only (9 of the 15 actions)",
         build, "utk_only"),
    ]


def _held_out(m: StreamModel, streams: list[LabelledStream], cache: DescriptorCache,
              fps: float) -> dict[str, Any]:
    results = []
    for s in streams:
        c = m.costs(cache.get(s, m.features, m.joint_set))
        dets = decode(s.times_ns, s.seqs, c, m.classes, m.decoder)
        results.append((dets, [Segment(s.subject, lab, a, b) for lab, a, b in s.segments]))
    sc = score(results, fps)
    return {"f1": sc.f1, "precision": sc.precision, "recall": sc.recall,
            "per_class": dict(sc.to_json().get("per_class", {})),
            "latency_s": sc.latency_s, "n_detections": sc.n_detections,
            "n_actions": sc.n_ground_truth}


def run_lever(data: Inputs, recipe: Recipe, name: str, opt: StreamTraining, extra: str,
              cache: DescriptorCache) -> dict[str, Any]:
    """One lever trained on the training subjects: its inner figures and the held-out ones."""
    train = [s for s in data.samples if not held_out(s.subject, recipe)
             and (extra != "utk_only" or s.id.startswith(f"{UTK}/"))]
    recs = [r for r in data.recordings if not held_out(r.subject, recipe)]
    held = [from_recording(r, recipe.joint_set) for r in data.recordings
            if held_out(r.subject, recipe)]
    streams = [from_recording(r, recipe.joint_set) for r in recs]
    with_recs = {r.subject.split(":")[0] for r in data.recordings}
    c0, t0 = time.process_time(), time.perf_counter()
    m, rep = train_stream_model(train, streams, recipe.joint_set, opt,
                                isolated=[s for s in train
                                          if s.id.split("/")[0] not in with_recs],
                                distractors=[] if extra in ("no_distractors", "utk_only")
                                else data.distractors,
                                cache=cache, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    real = rep.inner["real"]
    extra_inner: dict[str, Any] = {
        k: rep.inner[k] for k in ("verifier_threshold", "f1_tuned", "verifier_kept",
                                  "verifier_features", "verifier_by_features",
                                  "f1_verifier_nested") if k in rep.inner}
    for s in held:  # descriptors first: the timing is the search and the decoder
        cache.get(s, m.features, m.joint_set)
    q0 = time.process_time()
    ho = _held_out(m, held, cache, data.rates[UTK])
    n_frames = sum(s.seqs.shape[0] for s in held)
    verified = bool(rep.inner.get("verifier_kept"))
    return {"lever": name, "inner_f1": deployed_f1(rep),
            "precision": rep.inner["verifier_precision"] if verified else real["precision"],
            "recall": rep.inner["verifier_recall"] if verified else real["recall"],
            "synthetic_f1": rep.inner.get("synthetic", {}).get("f1"),
            "held_out": ho, "rows": int(m.train.shape[0]), "cpu_s": cpu, "wall_s": wall,
            "seconds": rep.seconds, "inner_per_class": real.get("per_class"),
            "evaluations": rep.inner.get("evaluations"), **extra_inner,
            "spot_ms_per_frame": 1000 * (time.process_time() - q0) / max(n_frames, 1),
            "params": rep.params}


def measure(recipe: Recipe, which: set[str], work: Path | None) -> list[dict[str, Any]]:
    """The levers' rows (those in ``which``, default all; kept ones read back from ``work``)."""
    with tempfile.TemporaryDirectory() as tmp:
        log(f"loading the recipe's inputs ({recipe.name})")
        data = load_inputs(recipe, Path(tmp), lambda msg: log(f"  {msg}"))
    cache = DescriptorCache()
    rows = []
    for name, what, opt, extra in levers(recipe_training(recipe)):
        if which and name not in which:
            continue
        kept = None if work is None else work / f"{name}.json"
        if kept is not None and kept.exists():
            r = {**json.loads(kept.read_text()), "what": what}
            log(f"  {name}: kept from {kept}")
        else:
            log(f"  lever {name}")
            r = {**run_lever(data, recipe, name, opt, extra, cache), "what": what}
            if kept is not None:
                kept.write_text(json.dumps(r, indent=1, default=float) + "\n")
        log(f"  {name}: inner F1 {r['inner_f1']:.3f}, held-out {r['held_out']['f1']:.3f}, "
            f"{r['rows']} rows, {r['wall_s']:.0f} s")
        rows.append(r)
    return rows


def render(res: dict[str, Any]) -> str:
    """The section from the measurements alone (what they mean is in its hand-written tail)."""
    load = res["meta"]["load"]["start"]
    held = ", ".join(res["held_out_subjects"])
    lines = ["## The everyday model's stream model (`benchmarks/everyday_stream.py`)", "",
             stamp_md(res["meta"]), "",
             f"Inputs of the recipe `{res['recipe']}` (KARD + Florence3D + UTKinect everyday "
             f"actions, canonical15, subject {held} of each held out; UTKinect's continuous "
             "recordings of the other subjects; MSR Action3D's non-everyday actions as "
             "background movement). Inner F1: F1@0.5 over the training subjects' real "
             "recordings, each scored by pools of the other subject groups at the settings "
             "tuned on them (what the build chooses by). Held-out: the decoded UTKinect "
             f"recordings of subject {held}, for information (not used to choose). Search + "
             "decoder: CPU ms per frame over the held-out recordings, their costs searched in "
             "one batch (frame by frame, as in the loop, see the UTKinect per-frame table). "
             "Load average at the start: "
             f"{'not recorded' if not load else f'{load[0]:.1f}'} (2 cores).", "",
             table(["lever", "what", "inner F1", "P", "R", "held-out F1 (det / actions)",
                    "pool rows", "search + decoder ms/frame", "training wall (s)"],
                   [[r["lever"], r["what"], f"{r['inner_f1']:.3f}", f"{r['precision']:.3f}",
                     f"{r['recall']:.3f}",
                     f"{r['held_out']['f1']:.3f} ({r['held_out']['n_detections']} / "
                     f"{r['held_out']['n_actions']})", r["rows"],
                     f"{r['spot_ms_per_frame']:.2f}", f"{r['wall_s']:.0f}"]
                    for r in res["rows"]]), ""]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--levers", default="", help="comma list of lever names (default: all)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep each lever's result in this folder and resume from it")
    ap.add_argument("--recipe", type=Path, default=RECIPE,
                    help="the recipe whose inputs and spotter settings to use (default: the "
                         "shipped model's)")
    add_output_options(ap, "everyday_stream")
    args = ap.parse_args()
    if args.render:
        print(render_section(NAME, render, out_dir=args.out))
        return 0
    recipe = read_recipe(args.recipe)
    which = {x.strip() for x in args.levers.split(",") if x.strip()}
    known = [n for n, *_ in levers(recipe_training(recipe))]
    if which - set(known):
        raise SystemExit(f"everyday_stream: unknown levers {sorted(which - set(known))}; "
                         f"known: {', '.join(known)}")
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")
    command = "python benchmarks/everyday_stream.py" + "".join(
        f" '{a}'" if " " in a else f" {a}" for a in sys.argv[1:])
    load0 = load_average()
    rows = measure(recipe, which, args.work)
    where = args.recipe.resolve()
    res = {"meta": run_meta(command, load0),
           "recipe": str(where.relative_to(ROOT) if where.is_relative_to(ROOT) else where),
           "held_out_subjects": list(recipe.held_out), "rows": rows}
    save_results(NAME, res, args.out)
    archive = previous_run(NAME, args.out / "RESULTS.md", ("| lever",))
    write_section(NAME, render(res), args.out / "RESULTS.md", archive=archive)
    print(render(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
