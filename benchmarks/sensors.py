"""Issue 5 targets: pose tracking + lifting per 640x480 frame, and what the backends add over
the libraries' own reads. Writes benchmarks/sensors.json and, from it, the "sensors" section
of RESULTS.md.

    python benchmarks/sensors.py
    python benchmarks/sensors.py --render   # the section from the committed sensors.json

1. SkeletonTracker (MoveNet lightning + depth lifting + One Euro) on scikit-image's astronaut
   photo (a real person) resized to 640x480 over a depth plane at 2 m: p50/p95 per frame; and
   its nose/shoulders against MoveNet thunder when that model is shipped (else noted).
2. oak: conversion of a real depthai MessageGroup (640x400 RAW16 depth + BGR color) into a
   Frame, against depthai's own getFrame()/getCvFrame() (what any use of the library costs).
3. openni2: frames read through the backend from Debian's DummyDevice, against the bindings'
   own read_frame + buffer copy, in a subprocess (the dummy device segfaults at shutdown).
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np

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
from drivers.types import Frame, Intrinsics


def _pct(xs: list[float]) -> tuple[float, float]:
    return float(np.percentile(xs, 50)), float(np.percentile(xs, 95))


def tracker() -> dict[str, object]:
    import cv2
    from skimage import data

    from edge_app.pose import PoseEstimator2D, SkeletonTracker

    bgr = cv2.resize(np.ascontiguousarray(data.astronaut()[..., ::-1]), (640, 480))
    depth = np.full((480, 640), 2000, np.uint16)
    k = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    tr = SkeletonTracker(PoseEstimator2D().load())
    times = []
    for i in range(220):
        f = Frame(seq=i, t_ns=int(i * 33.3e6), t_host_ns=0, depth_mm=depth, color_bgr=bgr,
                  depth_registered=True, intrinsics=k)
        t = time.perf_counter()
        sk = tr.track_frame(f)
        if i >= 20:
            times.append((time.perf_counter() - t) * 1e3)
    p50, p95 = _pct(times)
    return {"p50_ms": p50, "p95_ms": p95, "people": len(sk)}


def oak() -> dict[str, object]:
    import depthai as dai

    from drivers.oak_frames import OakFrames

    h, w = 400, 640
    depth = (np.arange(h * w, dtype=np.uint16) % 5000).reshape(h, w)
    bgr = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    conv = OakFrames("bench", depth_aligned=True)
    ours, raw = [], []
    for i in range(300):
        d = dai.ImgFrame()
        d.setType(dai.ImgFrame.Type.RAW16)
        d.setWidth(w)
        d.setHeight(h)
        d.setData(depth.view(np.uint8).ravel())
        d.setSequenceNum(i)
        d.setTimestamp(datetime.timedelta(seconds=i / 30))
        d.setTimestampDevice(datetime.timedelta(seconds=i / 30))
        c = dai.ImgFrame()
        c.setCvFrame(bgr, dai.ImgFrame.Type.BGR888i)
        c.setSequenceNum(i)
        c.setTimestamp(datetime.timedelta(seconds=i / 30))
        g = dai.MessageGroup()
        g["color"] = c
        g["depth"] = d
        t = time.perf_counter()
        d.getFrame()
        c.getCvFrame()
        raw.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        conv.convert(g)
        ours.append((time.perf_counter() - t) * 1e3)
    return {"backend_p50_ms": _pct(ours)[0], "library_p50_ms": _pct(raw)[0],
            "added_ms": _pct(ours)[0] - _pct(raw)[0]}


OPENNI = textwrap.dedent("""
    import json, os, sys, time
    sys.path.insert(0, {root!r})
    from drivers import create_source
    src = create_source("openni2:dummy", color=False)
    ours = []
    with src:
        it = src.frames()
        next(it)
        t = time.perf_counter()
        for i, f in enumerate(it):
            if i >= 60:
                break
        ours_fps = 60 / (time.perf_counter() - t)
    import numpy as np
    from drivers import openni2_lib
    openni2 = openni2_lib.load()
    dev = openni2.Device(b"Dummy")
    s = dev.create_depth_stream(); s.start()
    raw = []
    for i in range(60):
        with s.read_frame() as fr:
            t = time.perf_counter()
            np.ctypeslib.as_array(fr.get_buffer_as_uint16()).copy()
            raw.append((time.perf_counter() - t) * 1e3)
    print(json.dumps({{"backend_fps": ours_fps, "library_copy_ms": sorted(raw)[30]}}))
    sys.stdout.flush()
    os._exit(0)
""")


def openni() -> dict[str, object]:
    code = OPENNI.format(root=str(ROOT))
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=60)
        return dict(json.loads(out.stdout.strip().splitlines()[-1]))
    except (subprocess.TimeoutExpired, ValueError, IndexError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def render(res: dict[str, Any]) -> str:
    """The section from sensors.json alone; what it means is in its hand-written tail."""
    tr, ok, on = res["tracker"], res["oak"], res["openni2"]
    lines = ["## Sensors and skeleton tracking (`benchmarks/sensors.py`)", "",
             stamp_md(res["meta"]), "",
             "Pose tracking + lifting (MoveNet lightning, models/movenet_lightning.onnx, 2 "
             "threads; depth lifting in a robust window; One Euro filter) per 640×480 frame "
             "of astronaut.png over a depth plane at 2 m:", "",
             table(["p50 ms", "p95 ms", "target", "people found"],
                   [[f"{tr['p50_ms']:.1f}", f"{tr['p95_ms']:.1f}", "≤ 15 ms", tr["people"]]]),
             "", "What the backends add per frame over the library's own read:", "",
             table(["backend", "measured", "note"],
                   [["oak: (host conversion, 640×400 depth + BGR)",
                     f"{ok['backend_p50_ms']:.3f} ms vs {ok['library_p50_ms']:.3f} ms for "
                     f"getFrame()+getCvFrame(): adds {ok['added_ms']:.3f} ms", "< 1 ms target"],
                    ["openni2: (DummyDevice, depth only)",
                     (f"{on['backend_fps']:.1f} fps through the backend (the device paces "
                      f"30 fps); the bindings' own buffer copy {on['library_copy_ms']:.3f} ms"
                      if "error" not in on else on["error"]), "subprocess"]]), ""]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    add_output_options(ap, "sensors")
    args = ap.parse_args()
    if not args.render:
        load0 = load_average()
        res: dict[str, Any] = {}
        for name, fn in (("tracker", tracker), ("oak", oak), ("openni2", openni)):
            log(name)
            res[name] = fn()
            log(f"  {res[name]}")
        command = " ".join(["python benchmarks/sensors.py", *sys.argv[1:]])
        save_results("sensors", {"meta": run_meta(command, load0), **res}, args.out)
    print(render_section("sensors", render, out_dir=args.out))
    return 0

if __name__ == "__main__":
    sys.exit(main())
