"""Issue 4 detector targets: NanoDet on ONNX Runtime, per-image time (p50/p95) at its input size
and the cup on scikit-image's coffee.png, with both resizes. Writes benchmarks/detector.json and
the "detector" section of RESULTS.md (unless --no-write: the section is only printed).

    python benchmarks/detector.py [--no-write] [--candidate PATH.onnx] [--reps 60]
        [--crop-rounds 3]
    python benchmarks/detector.py --render   # the section from the committed detector.json

The figures go to benchmarks/detector.json (with the command, machine, date, commit and load);
the section is rendered from it, and a new run puts the per-image table it replaces at the head
of the section's hand-written (KEEP) text.

Each row's detectors are timed interleaved (one image each in turn, ``--reps`` rounds), so a
busy shared machine slows them alike. "ORT" is ONNX Runtime's ``run`` alone, "pipeline" the
whole ``detect`` (letterbox/stretch, normalisation, ONNX Runtime, DFL decode, NMS).
``--candidate`` adds a model file that is not shipped (e.g. an INT8 build written by
``tools/quantize_nanodet.py --no-register``), with the same manifest interface as nanodet.

Hand crops (issue 16): the crops around the hands of the shipped capture
``edge_app/data/sample.mcap`` that the loop feeds the detector (``edge_app.contact.hand_regions``,
every 4th frame), at input sizes 416 (the model's own) to 224, one ONNX Runtime thread as in the
loop: CPU time of the whole ``detect`` per crop (the calling thread's, so a busy machine inflates
it less than wall time) and how many crops give a cup at the loop's hand threshold (0.15).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    add_output_options,
    fmt_load,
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
from edge_app.detection import DEFAULT_MODEL, ObjectDetector
from edge_app.detection.nanodet import Resize


def detectors(threads: int, resize: Resize, candidate: Path | None) -> dict[str, Any]:
    import models

    out = {DEFAULT_MODEL: ObjectDetector(resize=resize, threads=threads, min_score=0.1).load()}
    if candidate is not None:
        out[candidate.name] = ObjectDetector.from_file(candidate, models.entry(DEFAULT_MODEL),
                                                       resize=resize, threads=threads,
                                                       min_score=0.1)
    return out


def measure(dets: dict[str, Any], img: np.ndarray, reps: int) -> dict[str, dict[str, list[float]]]:
    """Interleaved: per round, each detector's full detect, then each one's ORT run alone."""
    from edge_app.detection import nanodet

    times: dict[str, dict[str, list[float]]] = {k: {"ort": [], "pipeline": []} for k in dets}
    feeds = {}
    for k, det in dets.items():
        x, _ = nanodet.preprocess(img, det.input_size_, det.resize)
        feeds[k] = {det.input_name_: x}
        for _ in range(3):
            det.detect(img)
    for _ in range(reps):
        for k, det in dets.items():
            t = time.perf_counter()
            det.detect(img)
            times[k]["pipeline"].append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            det._session.run(None, feeds[k])
            times[k]["ort"].append((time.perf_counter() - t) * 1e3)
    return times


CROP_SIZES = (416, 320, 256, 224)


def hand_crops(every: int = 4) -> list[np.ndarray]:
    """The crops around the hands of the shipped capture, as the loop makes them."""
    from drivers.replay import CaptureReader
    from edge_app.contact import hand_regions
    from edge_app.data import sample_capture

    out = []
    for i, f in enumerate(CaptureReader(sample_capture()).frames(warn=False)):
        if i % every or f.color_bgr is None or not f.skeletons or f.intrinsics is None:
            continue
        for x0, y0, x1, y1 in hand_regions(f.skeletons[0].joints_in("canonical15"),
                                           "canonical15", f.intrinsics):
            out.append(np.ascontiguousarray(f.color_bgr[y0:y1, x0:x1]))
    return out


def crop_rows(rounds: int) -> list[dict[str, Any]]:
    """Per input size: CPU and wall ms per crop (interleaved sizes), cups found."""
    from edge_app.config import DetectionConfig

    cfg = DetectionConfig()
    base = ObjectDetector(classes=cfg.classes, min_score=cfg.hand_min_score, threads=1).load()
    dets = {size: base.at_size(size) for size in CROP_SIZES}
    crops = hand_crops()
    cpu: dict[int, list[float]] = {s: [] for s in dets}
    wall: dict[int, list[float]] = {s: [] for s in dets}
    cups: dict[int, int] = {}
    for size, det in dets.items():
        cups[size] = sum(any(d.label == "cup" for d in det.detect(c)) for c in crops)
    for _ in range(rounds):
        for c in crops:
            for size, det in dets.items():
                t, u = time.perf_counter(), time.thread_time()
                det.detect(c)
                wall[size].append((time.perf_counter() - t) * 1e3)
                cpu[size].append((time.thread_time() - u) * 1e3)
    ref = np.median(cpu[CROP_SIZES[0]])
    return [{"size": size, "cpu_mean_ms": float(np.mean(cpu[size])),
             "cpu_p50_ms": float(np.percentile(cpu[size], 50)),
             "cpu_p95_ms": float(np.percentile(cpu[size], 95)),
             "wall_p50_ms": float(np.percentile(wall[size], 50)),
             "cpu_over_416": float(np.median(cpu[size]) / ref), "cups": cups[size],
             "crops": len(crops)} for size in CROP_SIZES]


def crop_table(rows: list[dict[str, Any]]) -> list[list[object]]:
    return [[r["size"], f"{r['cpu_mean_ms']:.1f}", f"{r['cpu_p50_ms']:.1f}",
             f"{r['cpu_p95_ms']:.1f}", f"{r['wall_p50_ms']:.1f}", f"{r['cpu_over_416']:.2f}",
             f"{r['cups']} / {r['crops']}", "met" if r["cpu_mean_ms"] <= 12.0 else "NOT met"]
            for r in rows]


def sample_events(size: int | None) -> list[tuple[Any, ...]]:
    """The shipped sample's events (no heartbeats) replayed with hand crops at ``size``:
    (type, label/object, seq span, stream time span, confidence)."""
    import json
    import tempfile

    from edge_app.config import from_dict
    from edge_app.data import sample_capture
    from edge_app.runtime.build import Overrides, build

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "events.jsonl"
        cfg = from_dict({"detection": {"hand_input_px": size}, "events": {"console": False}})
        b = build(cfg, Overrides(uri=f"replay:{sample_capture()}", events=str(out),
                                 console=False))
        assert b.runtime.run() == 0
        evs = [json.loads(line) for line in out.read_text().splitlines()]
    return [(e["type"], e.get("label") or e.get("object"), e["seq_start"], e["seq_end"],
             round(e["t_start_ns"] / 1e9, 3), round((e["t_end_ns"] or 0) / 1e9, 3),
             e["confidence"]) for e in evs if e["type"] != "heartbeat"]


def event_rows() -> list[list[object]]:
    """Per crop size: the sample's events where they differ from the crops at 416."""
    ref = sample_events(416)
    rows: list[list[object]] = [[416, len(ref), "–", "; ".join(
        f"{e[0]} {e[1]} t {e[4]}-{e[5]} s" + (f" score {e[6]}" if e[6] is not None else "")
        for e in ref)]]
    for size in CROP_SIZES[1:]:
        got = sample_events(size)
        diff = [f"{a[0]} {a[1]}: t {a[4]}-{a[5]} s → {b[4]}-{b[5]} s" if a[4:6] != b[4:6]
                else f"{a[0]} {a[1]}: score {a[6]} → {b[6]}"
                for a, b in zip(ref, got, strict=False) if a != b]
        if len(got) != len(ref):
            diff.append(f"{len(ref)} events → {len(got)}")
        rows.append([size, len(got), "same" if not diff else "differs",
                     "; ".join(diff) or "–"])
    return rows


def image_rows(candidate: Path | None, reps: int) -> list[dict[str, Any]]:
    """Per model, resize and thread count: ORT and pipeline times on coffee.png, the cup found."""
    from skimage import data

    img = np.ascontiguousarray(data.coffee()[..., ::-1])
    rows = []
    resizes: tuple[Resize, ...] = ("letterbox", "stretch")
    for resize in resizes:
        for threads in (1, 2):
            dets = detectors(threads, resize, candidate)
            times = measure(dets, img, reps)
            base = np.array(times[DEFAULT_MODEL]["pipeline"])
            for name, det in dets.items():
                cups = [d for d in det.detect(img) if d.label == "cup"]
                best = max(cups, key=lambda d: d.score) if cups else None
                pipe, ort = np.array(times[name]["pipeline"]), np.array(times[name]["ort"])
                rows.append({"model": name, "resize": resize, "threads": threads,
                             "ort_p50_ms": float(np.percentile(ort, 50)),
                             "ort_p95_ms": float(np.percentile(ort, 95)),
                             "pipeline_p50_ms": float(np.percentile(pipe, 50)),
                             "pipeline_p95_ms": float(np.percentile(pipe, 95)),
                             "pipeline_over_shipped": float(np.median(pipe / base)),
                             "cup_score": best.score if best else None,
                             "cup_box": [round(v) for v in best.box_xyxy] if best else None})
                log(f"  {rows[-1]}")
    return rows


def image_table(rows: list[dict[str, Any]]) -> list[list[object]]:
    return [[r["model"], r["resize"], r["threads"], f"{r['ort_p50_ms']:.1f}",
             f"{r['ort_p95_ms']:.1f}", f"{r['pipeline_p50_ms']:.1f}",
             f"{r['pipeline_p95_ms']:.1f}", f"{r['pipeline_over_shipped']:.2f}",
             "–" if r["cup_score"] is None else f"{r['cup_score']:.2f}",
             "–" if r["cup_box"] is None else r["cup_box"]] for r in rows]


def render(res: dict[str, Any]) -> str:
    """The section from detector.json alone; what it means is in its hand-written tail."""
    load = res["meta"]["load"]
    return "\n".join([
        "## Object detector (`benchmarks/detector.py`)", "",
        stamp_md(res["meta"]), "- load average (1/5/15 min) at start: "
        + fmt_load(load["start"]) + " (other work on this shared machine inflates the times)",
        "", f"NanoDet-g 416 (models/{res['model']}.onnx, fp32, ONNX Runtime intra-op spinning "
        "off as in the loop), per image on scikit-image's coffee.png (600×400): ONNX Runtime "
        "alone and the whole pipeline (resize, normalisation, ONNX Runtime, DFL decode, NMS), "
        f"{res['reps']} interleaved rounds:", "",
        table(["model", "resize", "threads", "ORT p50 ms", "ORT p95 ms", "pipeline p50 ms",
               "pipeline p95 ms", "pipeline / shipped", "cup score", "cup box"],
              image_table(res["images"])), "",
        "Targets: ≤ 25 ms per frame, cup score ≥ 0.4. The default is NanoDet's own keep-ratio "
        "letterbox (RangiLyu/nanodet); the stretched resize is how @vladmandic/human feeds this "
        "TF.js build. In the loop the detector runs on one crop around a hand per slot, at "
        "detection.rate_hz beside the processing loop (see the runtime section).", "",
        "### Hand crops at smaller inputs (issue 16)", "",
        "The model's input height and width are free (tools/convert_nanodet.py); the loop feeds "
        "a hand crop (~80-170 px) at `detection.hand_input_px` (default 256) instead of 416. "
        f"The crops around the hands in every 4th frame of edge_app/data/sample.mcap, "
        f"{res['crop_rounds']} interleaved rounds, one ONNX Runtime thread (as in the loop), "
        "the loop's classes and hand threshold (0.15); CPU: the calling thread's CPU time of "
        "the whole detect (letterbox, normalisation, ONNX Runtime, decode, NMS). Load average "
        "at the end: " + fmt_load(load["end"]) + ".", "",
        table(["input px", "CPU ms mean", "CPU ms p50", "CPU ms p95", "wall ms p50",
               "CPU / 416", "crops with a cup", "target <= 12 ms CPU per crop"],
              crop_table(res["crops"])), "",
        "The shipped sample's events (`edge-app --replay`, lossless) with the hand crops at "
        "each size, against 416 (the input before issue 16):", "",
        table(["input px", "events", "vs 416", "events (416) / what differs"], res["events"]),
        ""])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-write", action="store_true",
                    help="print the section, leave detector.json and RESULTS.md")
    ap.add_argument("--candidate", type=Path, help="also time this unshipped model file")
    ap.add_argument("--reps", type=int, default=60)
    ap.add_argument("--crop-rounds", type=int, default=3, help="rounds over the hand crops")
    add_output_options(ap, "detector")
    args = ap.parse_args()
    if args.render:
        print(render_section("detector", render, out_dir=args.out))
        return 0
    command = "python benchmarks/detector.py " + " ".join(sys.argv[1:])
    load0 = load_average()
    res: dict[str, Any] = {"model": DEFAULT_MODEL, "reps": args.reps,
                           "crop_rounds": args.crop_rounds,
                           "images": image_rows(args.candidate, args.reps),
                           "crops": crop_rows(args.crop_rounds)}
    log(f"  crops: {res['crops']}")
    res["events"] = event_rows()
    log(f"  events: {res['events']}")
    res = {"meta": run_meta(command, load0), **res}
    if args.no_write:
        print(render(res))
        return 0
    save_results("detector", res, args.out)
    archive = previous_run("detector", args.out / "RESULTS.md", ("| model",))
    text = render(res)
    write_section("detector", text, args.out / "RESULTS.md", archive=archive)
    print(text)
    return 0

if __name__ == "__main__":
    sys.exit(main())
