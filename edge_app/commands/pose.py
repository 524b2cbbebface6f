"""``edge-app pose IMAGE [--json]``: the skeleton tracker's 2D part on one image."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from edge_app.commands.detect import read_image
from edge_app.pose import PoseEstimator2D


def add_parser(sub: Any) -> None:
    p = sub.add_parser("pose", help="2D body keypoints in one image",
                       description="Run the shipped MoveNet pose model (ONNX Runtime) on one "
                                   "image and print the COCO-17 keypoints (pixels).")
    p.add_argument("image", type=Path, metavar="IMAGE", help="an image file OpenCV can read")
    p.add_argument("--json", action="store_true", help='a JSON list of people on stdout: '
                   '{"score", "keypoints": {joint: [x, y, confidence]}}')
    p.add_argument("--min-score", type=float, default=0.2, metavar="S",
                   help="report a person whose mean keypoint confidence reaches S (default 0.2)")
    p.add_argument("--threads", type=int, default=2, help="ONNX Runtime threads (default 2)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    est = PoseEstimator2D(min_score=args.min_score, threads=args.threads).load()
    people = est.estimate(read_image(args.image))
    if args.json:
        print(json.dumps([p.to_json() for p in people]))
        return 0
    if not people:
        print(f"no person with mean keypoint confidence ≥ {args.min_score}")
    for i, p in enumerate(people):
        print(f"person {i} score {p.score:.3f}")
        for name, (x, y, c) in p.keypoints.items():
            print(f"  {name:<15} {x:7.1f} {y:7.1f}  {c:.2f}")
    print(f"inference {est.last_inference_ms:.1f} ms", file=sys.stderr)
    return 0
