"""``edge-app detect IMAGE [--json]``: run the object detector on one image (a field tool)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app.config import DetectionConfig
from edge_app.detection import HOUSEHOLD_CLASSES, DetectionInputError, ObjectDetector


def add_parser(sub: Any) -> None:
    p = sub.add_parser("detect", help="detect household objects in one image",
                       description="Run the shipped NanoDet detector (ONNX Runtime) on one image "
                                   "and print label, score and box (pixels).")
    p.add_argument("image", type=Path, metavar="IMAGE", help="an image file OpenCV can read")
    p.add_argument("--json", action="store_true",
                   help='a JSON list on stdout: {"label", "score", "box": [x1, y1, x2, y2]}')
    p.add_argument("--min-score", type=float, default=None, metavar="S",
                   help="report threshold in [0, 1] (default: detection.min_score of --config, "
                        f"else the service's default {DetectionConfig().min_score:g})")
    p.add_argument("--config", metavar="FILE", help="take the threshold from this config")
    p.add_argument("--classes", default=",".join(HOUSEHOLD_CLASSES), metavar="A,B",
                   help="comma-separated COCO names to keep, or 'all' (default: the household "
                        "classes)")
    p.add_argument("--resize", choices=("letterbox", "stretch"), default="letterbox",
                   help="letterbox keeps the aspect ratio as NanoDet upstream (default)")
    p.add_argument("--threads", type=int, default=2, help="ONNX Runtime threads (default 2)")
    p.set_defaults(handler=run)


def read_image(path: Path) -> npt.NDArray[np.uint8]:
    """A BGR uint8 image from a file; a clear error for a missing or non-image file."""
    import cv2

    if not path.is_file():
        raise DetectionInputError(f"{path}: no such image file")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DetectionInputError(f"{path}: not an image OpenCV can read (try a PNG or JPEG)")
    return np.asarray(img, np.uint8)


def run(args: argparse.Namespace) -> int:
    names = args.classes.strip()
    classes = None if names == "all" else [c.strip() for c in names.split(",") if c.strip()]
    if args.min_score is None:
        from edge_app import config

        cfg = config.load(args.config) if args.config else config.Config()
        args.min_score = cfg.detection.min_score  # the loop's full-frame threshold
    det = ObjectDetector(classes=classes, min_score=args.min_score, threads=args.threads,
                         resize=args.resize).load()
    found = det.detect(read_image(args.image))
    if args.json:
        print(json.dumps([d.to_json() for d in found]))
        return 0
    for d in found:
        x1, y1, x2, y2 = d.box_xyxy
        print(f"{d.label:<14} {d.score:.3f}  [{x1:.0f}, {y1:.0f}, {x2:.0f}, {y2:.0f}]")
    if not found:
        print(f"nothing above score {args.min_score} among {len(det.class_ids_)} classes")
    print(f"inference {det.last_inference_ms:.1f} ms", file=sys.stderr)
    return 0
