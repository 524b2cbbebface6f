"""Issue 4 detector targets: NanoDet on ONNX Runtime, per-image time (p50/p95) at its input size
and the cup on scikit-image's coffee.png, with both resizes. Writes the "detector" section of
RESULTS.md.

    python benchmarks/detector.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import log, stamp, table, write_section
from edge_app.detection import ObjectDetector


def main() -> int:
    from skimage import data

    img = np.ascontiguousarray(data.coffee()[..., ::-1])
    rows = []
    for resize in ("letterbox", "stretch"):
        for threads in (1, 2):
            det = ObjectDetector(resize=resize, threads=threads, min_score=0.1).load()
            found = det.detect(img)
            times = []
            for _ in range(60):
                t = time.perf_counter()
                det.detect(img)
                times.append((time.perf_counter() - t) * 1e3)
            cups = [d for d in found if d.label == "cup"]
            best = max(cups, key=lambda d: d.score) if cups else None
            rows.append([resize, threads, f"{np.percentile(times, 50):.1f}",
                         f"{np.percentile(times, 95):.1f}",
                         f"{best.score:.2f}" if best else "–",
                         [round(v) for v in best.box_xyxy] if best else "–"])
            log(f"  {rows[-1]}")
    text = "\n".join([
        "## Object detector (`benchmarks/detector.py`)", "", stamp("python benchmarks/detector.py"),
        "", "NanoDet-g 416 (models/nanodet.onnx), whole pipeline per image (resize, ONNX Runtime, "
        "DFL decode, NMS) on scikit-image's coffee.png (600×400):", "",
        table(["resize", "threads", "p50 ms", "p95 ms", "cup score", "cup box"], rows), "",
        "Targets: ≤ 25 ms per frame, cup score ≥ 0.4. The default is NanoDet's own keep-ratio "
        "letterbox (RangiLyu/nanodet); the stretched resize is how @vladmandic/human feeds this "
        "TF.js build. In the loop the detector runs on one crop around a hand per slot, at "
        "detection.rate_hz beside the processing loop (see the runtime section).", ""])
    write_section("detector", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
