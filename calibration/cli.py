"""``edge-calibrate``: the field calibration tool (intrinsics check, camera pose, zones)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="edge-calibrate",
        description="Field calibration of a robot's depth camera: verify intrinsics, fit the "
                    "floor for the camera pose, register zones and tagged objects. "
                    "(Not implemented yet: this version only prints its help.)")
    parser.add_argument("--source", metavar="URI", help="frame source, e.g. replay:FILE")
    parser.add_argument("--out", metavar="FILE", help="calibration file to write")
    parser.parse_args(argv)
    parser.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
