"""``edge-app devices [--json]``: depth cameras on USB, which backend serves each, and the field
problems that stop one (permissions → the udev rule; no libusb → the apt package)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from drivers.usb_discovery import environment_notes, find_cameras

LOOKED_FOR = ("PrimeSense 1d27, Orbbec 2bc5, Luxonis OAK 03e7, Microsoft Kinect v1 045e "
              "(02ae/02ad/02b0), Intel RealSense 8086")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("devices", help="list connected depth cameras",
                       description="List depth cameras on USB by vendor/product id, the backend "
                                   "that serves each (openni2:, oak:) and what stops it.")
    p.add_argument("--json", action="store_true",
                   help="a JSON list of cameras on stdout (ids as integers)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """0 when the scan ran (no camera is no error); no libusb raises BackendUnavailable."""
    cams = find_cameras()
    if args.json:
        print(json.dumps([dataclasses.asdict(c) for c in cams]))
    elif not cams:
        print(f"no depth camera found on USB (looked for {LOOKED_FOR}); that is not an "
              "error: replay and training need none")
        for note in environment_notes():
            print(f"  note: {note}")
    for c in cams if not args.json else ():
        scheme = f"{c.backend}:{c.serial or ''}" if c.backend in ("openni2", "oak") \
            else c.backend
        line = (f"{c.maker:<24} {c.vendor_id:04x}:{c.product_id:04x} bus {c.bus:03d} "
                f"addr {c.address:03d} serial {c.serial or '?'} → {scheme}")
        if c.note:
            line += f" [{c.note}]"
        print(line + (f"\n  problem: {c.problem}" if c.problem else ""))
    if args.json:
        for c in cams:
            if c.problem:
                print(f"edge-app: {c.maker} {c.vendor_id:04x}:{c.product_id:04x}: {c.problem}",
                      file=sys.stderr)
    return 0
