"""Capture encodings (issue 16 item 5), written to the "capture" section of RESULTS.md.

CPU time per frame of writing and of replaying a 640x480 RGB-D capture in the old encoding
(JSON messages, depth base64) and the new one (protobuf: Foxglove RawImage/CompressedImage,
edge_app.Skeletons). The capture is benchmarks/runtime.py's make_capture (the astronaut photo,
JPEG 85, a flat depth plane at 2 m with 0-4 mm noise) with the shipped sample's real skeletons
(KARD, 15 joints) added frame by frame; the shipped sample itself (JSON) and its protobuf copy
(`edge-app capture concat ... --encoding protobuf`) are measured too.

Decode is split into: the container (reading chunks, zstd, CRC, MCAP records: every channel's
bytes, mostly the depth), depth messages (to uint16 arrays), skeleton messages (to Skeletons),
color messages (JPEG decode by OpenCV); the whole replay also parses /frame and builds Frames.
Write is split into color compression, message encoding (depth, skeletons) and the rest
(calibration, /frame, MCAP, zstd, the file), for PNG (edge-app record's default) and JPEG color;
the writer is one thread, so one core writes at most 1000 / (CPU ms per frame) frames a second.

The figures go to benchmarks/capture.json (with the command, machine, date, commit and load) and
the section is rendered from it; ``--render`` re-renders it from the committed JSON.

    .venv/bin/python benchmarks/capture.py [--seconds 5] [--repeat 3] [--no-write]
    .venv/bin/python benchmarks/capture.py --render
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import (
    ROOT,
    add_output_options,
    load_average,
    log,
    render_section,
    run_meta,
    save_results,
    stamp_md,
    table,
)
from benchmarks.runtime import make_capture

SAMPLE = ROOT / "edge_app" / "data" / "sample.mcap"


def cpu_ms_per(n: int, fn: Callable[[], object], repeat: int) -> float:
    """Median over ``repeat`` runs of fn's process CPU time, ms per item of n."""
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append((time.process_time() - t) * 1e3 / n)
    return statistics.median(times)


def with_skeletons(path: Path) -> list[Any]:
    """The frames of ``path`` with the shipped sample's skeletons, frame i gets sample i % n."""
    from drivers.replay import CaptureReader

    skeletons = [f.skeletons for f in CaptureReader(SAMPLE).frames()]
    return [replace(f, skeletons=skeletons[i % len(skeletons)], source_kind="live")
            for i, f in enumerate(CaptureReader(path).frames())]


def write_costs(frames: list[Any], path: Path, encoding: str, color_format: str,
                repeat: int) -> dict[str, float]:
    import cv2

    from drivers.capture import CaptureWriter
    from drivers.capture_codec import (
        TOPIC_DEPTH,
        TOPIC_JOINTS,
        depth_message,
        serialize,
        skeletons_message,
    )

    def write_all() -> None:
        with CaptureWriter(path, color_format=color_format,  # type: ignore[arg-type]
                           jpeg_quality=85, encoding=encoding) as w:  # type: ignore[arg-type]
            for f in frames:
                w.write_frame(f)

    def color() -> None:  # what CaptureWriter does
        for f in frames:
            if color_format == "png":
                cv2.imencode(".png", f.color_bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            else:
                cv2.imencode(".jpg", f.color_bgr, [cv2.IMWRITE_JPEG_QUALITY, 85])

    def messages() -> None:
        for f in frames:
            serialize(TOPIC_DEPTH, depth_message(f.depth_mm, f.t_ns), encoding)  # type: ignore
            serialize(TOPIC_JOINTS, skeletons_message(f.skeletons, f.t_ns, f.t_ns),
                      encoding)  # type: ignore[arg-type]

    n = len(frames)
    total = cpu_ms_per(n, write_all, repeat)
    c, m = cpu_ms_per(n, color, repeat), cpu_ms_per(n, messages, repeat)
    return {"total": total, "color": c, "messages": m, "rest": total - c - m,
            "fps_1core": 1000.0 / total,
            "kb_per_frame": path.stat().st_size / n / 1024}


def decode_costs(path: Path, repeat: int) -> dict[str, float]:
    from drivers.capture_codec import color_of, depth_of, parse, skeletons_of
    from drivers.replay import CaptureReader, CaptureRecords

    raw = [(r.topic, r.spec.message_encoding, r.data) for r in CaptureRecords(path)]
    n = sum(t == "/frame" for t, _, _ in raw)

    def part(topic: str, fn: Callable[[Any], object]) -> Callable[[], None]:
        items = [(e, d) for t, e, d in raw if t == topic]

        def run() -> None:
            for e, d in items:
                fn(parse(topic, d, e))
        return run

    out = {"container": cpu_ms_per(n, lambda: sum(1 for _ in CaptureRecords(path)), repeat),
           "depth": cpu_ms_per(n, part("/camera/depth", depth_of), repeat),
           "skeletons": cpu_ms_per(n, part("/skeletons/joints", skeletons_of), repeat),
           "color": cpu_ms_per(n, part("/camera/color", color_of), repeat),
           "total": cpu_ms_per(n, lambda: sum(1 for _ in CaptureReader(path).frames()),
                               repeat)}
    out["depth+skeletons"] = out["depth"] + out["skeletons"]
    out["total-color"] = out["total"] - out["color"]
    out["kb_per_frame"] = path.stat().st_size / n / 1024
    return out


def measure(seconds: float, repeat: int) -> dict[str, Any]:
    """Write and replay costs of every encoding, and replay costs of the shipped sample."""
    import cv2

    from drivers.capture_concat import concat

    cv2.setNumThreads(1)
    tmp = Path(tempfile.mkdtemp())
    base = tmp / "base.mcap"
    n = make_capture(base, seconds)
    frames = with_skeletons(base)
    log(f"{n} frames of 640x480 with skeletons")
    write: dict[str, dict[str, float]] = {}
    decode: dict[str, dict[str, float]] = {}
    for enc, color in (("json", "png"), ("protobuf", "png"), ("json", "jpeg"),
                       ("protobuf", "jpeg")):
        path = tmp / f"bench_{enc}_{color}.mcap"
        write[f"{enc}, {color}"] = write_costs(frames, path, enc, color, repeat)
        log(f"write {enc} {color}: {write[f'{enc}, {color}']}")
        if color == "jpeg":  # make_capture's color
            label = f"640x480 astronaut, {enc}"
            decode[label] = decode_costs(path, repeat)
            log(f"decode {label}: {decode[label]}")
    sample_pb = tmp / "sample_protobuf.mcap"
    concat([SAMPLE], sample_pb, encoding="protobuf")
    for label, path in (("shipped sample, json", SAMPLE),
                        ("shipped sample → protobuf", sample_pb)):
        decode[label] = decode_costs(path, repeat)
        log(f"decode {label}: {decode[label]}")
    return {"frames": n, "repeat": repeat, "write": write, "decode": decode}


DECODE_COLUMNS = ["container", "depth", "skeletons", "depth+skeletons", "color", "total",
                  "total-color", "kb_per_frame"]
WRITE_COLUMNS = ["color", "messages", "rest", "total", "fps_1core", "kb_per_frame"]


def render(res: dict[str, Any]) -> str:
    """The section from capture.json alone."""
    def f(v: float) -> str:
        return f"{v:.2f}"

    dec_rows = [[label, *(f(d[c]) for c in DECODE_COLUMNS)] for label, d in res["decode"].items()]
    wr_rows = [[enc, *(f(w[c]) for c in WRITE_COLUMNS)] for enc, w in res["write"].items()]
    load = res["meta"]["load"]["start"]
    return (
        "## Capture encodings (`benchmarks/capture.py`, issue 16 item 5)\n\n"
        + stamp_md(res["meta"])
        + f"- {res['frames']} frames 640x480 (make_capture: astronaut JPEG 85, depth 2 m + 0-4 mm "
          "noise) with the shipped sample's KARD skeletons; process CPU time per frame, median "
          f"of {res['repeat']} runs; the machine is shared (load average "
          f"{load[0] if load else float('nan'):.1f} at the start), so the figures are good to "
          "~20 %\n\n"
        "Replay, ms of CPU per frame (container: chunk read, zstd, CRC and MCAP records of all "
        "channels; whole - color: the whole replay but the JPEG decode):\n\n"
        + table(["capture", "container", "depth msgs", "skeleton msgs", "depth+skeletons",
                 "color (JPEG)", "whole replay", "whole - color", "KiB/frame"], dec_rows)
        + "\n\nRecord, ms of CPU per frame (messages: depth + skeletons encoding; rest: "
          "calibration, /frame, MCAP, zstd, the file); the writer is one thread, so one core "
          "keeps up with 1000 / (whole write) frames a second:\n\n"
        + table(["encoding, color", "color compression", "messages", "rest", "whole write",
                 "fps one core keeps up with", "KiB/frame"], wr_rows)
        + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the 640x480 capture")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    ap.add_argument("--no-write", action="store_true",
                    help="print, do not touch capture.json or RESULTS.md")
    add_output_options(ap, "capture")
    args = ap.parse_args()
    if not args.render:
        command = f"python benchmarks/capture.py --seconds {args.seconds:g} --repeat {args.repeat}"
        load0 = load_average()
        res = {"meta": run_meta(command, load0), **measure(args.seconds, args.repeat)}
        if args.no_write:
            print(render(res))
            return 0
        save_results("capture", res, args.out)
    print(render_section("capture", render, out_dir=args.out))
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
