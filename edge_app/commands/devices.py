"""``edge-app devices [--json]``: depth cameras on USB and which backend serves each."""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from drivers.usb_discovery import find_cameras


def add_parser(sub: Any) -> None:
    p = sub.add_parser("devices", help="list connected depth cameras")
    p.add_argument("--json", action="store_true", help="a JSON list on stdout")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    cams = find_cameras()
    if args.json:
        print(json.dumps([dataclasses.asdict(c) for c in cams]))
        return 0
    if not cams:
        print("no depth camera found on USB (looked for PrimeSense 1d27, Orbbec 2bc5, OAK 03e7, "
              "Kinect 045e, RealSense 8086)")
    for c in cams:
        line = (f"{c.maker:<24} {c.vendor_id:04x}:{c.product_id:04x} bus {c.bus} addr "
                f"{c.address} serial {c.serial or '?'} → backend {c.backend}")
        print(line + (f"\n  problem: {c.problem}" if c.problem else ""))
    return 0
