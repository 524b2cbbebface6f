"""``edge-calibrate``: the field calibration tool (intrinsics check, camera pose, zones).

Exit status: 0 written; 1 the input cannot give a calibration (one-line message, no file
written); 2 bad command line; 130 interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from calibration.boards import Board
from calibration.errors import CalibrationError, InvalidOption
from calibration.pose import BoardPlacement
from calibration.schema import TaggedObject
from calibration.session import Options, ZoneSpec, run, validate
from drivers.types import Frame

# where the installed service's calibration lives: the one path the example config, this help
# and the prompt name (config/edge-app.example.yaml, key 'calibration')
SERVICE_CALIBRATION = "/etc/edge-app/calibration/{serial}.json"
EXAMPLE = f"""\
examples:
  edge-calibrate --source replay:session.mcap --out cal/ --board charuco --squares 5x7 \\
      --square-mm 60 --marker-mm 45 --board-at 1.0,0.2,90 \\
      --zone fridge_door=20:100 --zone pill_shelf=21 --tag 30=pill_box --non-interactive
  edge-calibrate --source oak: --out {SERVICE_CALIBRATION}   (asks the rest)

--out: a file, a file name with {{serial}}, or a folder (an existing one, or a path ending in '/',
created if needed), where SERIAL.json and SERIAL.png are written.
--zone NAME=MARKER_ID[:MARKER_MM]  a cube of --zone-box-m edge centred on that ArUco marker
--zone NAME=px:U,V                 ... centred on the depth at pixel (U, V) of the color image
--zone NAME=px:U,V/U,V/...         the bounding box of several picked points (a shelf's
                                   corners), grown by --zone-pad-m
--zone NAME=box:X0,Y0,Z0,X1,Y1,Z1  an explicit box in the robot base frame (m)
--board-at X,Y,YAW_DEG             the ChArUco board lies face up on the floor, its printed
                                   top-left corner at base (X, Y) m, its columns along YAW_DEG
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="edge-calibrate", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Field calibration of a robot's depth camera: verify the intrinsics on a "
                    "board, fit the floor for the camera pose, register zones and tagged "
                    "objects; writes one calibration file per device serial and a PNG report.",
        epilog=EXAMPLE)
    p.add_argument("--source", metavar="URI", help="frame source, e.g. replay:FILE.mcap")
    p.add_argument("--out", metavar="FILE", help="calibration file (JSON) or folder to write; "
                   f"the service reads {SERVICE_CALIBRATION} (its config's 'calibration')")
    p.add_argument("--report", metavar="PNG", help="report image (default: next to --out)")
    p.add_argument("--board", choices=("chessboard", "charuco"), default="charuco")
    p.add_argument("--squares", default="5x7", metavar="COLSxROWS",
                   help="squares of the board (default 5x7)")
    p.add_argument("--square-mm", type=float, default=40.0, help="square side (default 40)")
    p.add_argument("--marker-mm", type=float, default=30.0,
                   help="ChArUco marker side (default 30)")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ArUco dictionary of the board, "
                   "the zone markers and the tags (default DICT_4X4_50)")
    p.add_argument("--charuco-legacy", action="store_true",
                   help="the board was made by OpenCV < 4.6 or calib.io (boards with an even "
                   "number of rows differ; a mismatch shows as 'no board')")
    p.add_argument("--board-at", metavar="X,Y,YAW_DEG",
                   help="where the board lies on the floor (gives yaw and x/y)")
    p.add_argument("--zone", action="append", default=[], metavar="SPEC")
    p.add_argument("--zone-box-m", type=float, default=0.30,
                   help="edge of a zone cube around a marker or pixel (default 0.30)")
    p.add_argument("--zone-pad-m", type=float, default=0.05,
                   help="margin around a zone of several picked points (default 0.05)")
    p.add_argument("--zone-marker-mm", type=float, default=100.0,
                   help="side of the zone markers when a --zone gives none (default 100)")
    p.add_argument("--tag", action="append", default=[], metavar="MARKER_ID=NAME[:MM]")
    p.add_argument("--tag-marker-mm", type=float, default=40.0,
                   help="side of the tag markers when a --tag gives none (default 40)")
    p.add_argument("--recalibrate", action="store_true",
                   help="re-estimate the intrinsics even when the factory ones pass")
    p.add_argument("--max-rms", type=float, default=1.0, metavar="PX",
                   help="reprojection RMS above which the intrinsics fail (default 1.0)")
    p.add_argument("--frames", type=int, default=30, help="frames to gather (default 30)")
    p.add_argument("--contact-m", type=float, help="contact distance (default: suggested from "
                   "the measured depth noise)")
    p.add_argument("--serial", help="device serial (default: the frames' device id)")
    p.add_argument("--non-interactive", action="store_true",
                   help="never prompt (also when a terminal is attached)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    return p


# -- parsing of the flag values -----------------------------------------------------------------
def _floats(text: str, n: int, flag: str) -> list[float]:
    parts = text.split(",")
    try:
        vals = [float(x) for x in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InvalidOption(f"{flag} {text!r}: expected {n} comma-separated numbers")
    return vals


def parse_zone(spec: str, box_m: float, pad_m: float = 0.05) -> ZoneSpec:
    name, sep, rest = spec.partition("=")
    if not sep or not name.strip() or not rest:
        raise InvalidOption(f"--zone {spec!r}: use NAME=MARKER_ID[:MARKER_MM], NAME=px:U,V or "
                            "NAME=box:X0,Y0,Z0,X1,Y1,Z1")
    name = name.strip()
    if rest.startswith("px:"):
        pts = []
        for pt in rest[3:].split("/"):
            u, v = _floats(pt, 2, f"--zone {name}=px:")
            pts.append((u, v))
        return ZoneSpec(name, pixels=tuple(pts), box_m=box_m, pad_m=pad_m)
    if rest.startswith("box:"):
        b = _floats(rest[4:], 6, f"--zone {name}=box:")
        lo, hi = (b[0], b[1], b[2]), (b[3], b[4], b[5])
        if any(a > c for a, c in zip(lo, hi, strict=True)):
            raise InvalidOption(f"--zone {spec!r}: X0,Y0,Z0 must not exceed X1,Y1,Z1")
        return ZoneSpec(name, box=(lo, hi), box_m=box_m)
    mid, _, mm = rest.partition(":")
    try:
        marker_id = int(mid)
        size = float(mm) / 1000.0 if mm else None
    except ValueError:
        raise InvalidOption(f"--zone {spec!r}: MARKER_ID must be an integer and MARKER_MM a "
                            "number (e.g. fridge_door=20:100)") from None
    if marker_id < 0 or (size is not None and not size > 0):
        raise InvalidOption(f"--zone {spec!r}: use a marker id >= 0 and a size > 0 mm")
    return ZoneSpec(name, marker_id=marker_id, marker_m=size, box_m=box_m)


def parse_tag(spec: str, default_m: float) -> TaggedObject:
    mid, sep, rest = spec.partition("=")
    name, _, mm = rest.partition(":")
    try:
        marker_id = int(mid)
        size = float(mm) / 1000.0 if mm else default_m
    except ValueError:
        marker_id, size = -1, 0.0
    if not sep or not name.strip() or marker_id < 0 or not size > 0:
        raise InvalidOption(f"--tag {spec!r}: use MARKER_ID=NAME[:MARKER_MM], e.g. 30=pill_box")
    return TaggedObject(marker_id, name.strip(), size)


def _squares(text: str) -> tuple[int, int]:
    a, _, b = text.lower().partition("x")
    try:
        return int(a), int(b)
    except ValueError:
        raise InvalidOption(f"--squares {text!r}: use COLSxROWS, e.g. 5x7") from None


def out_path(out: str, serial: str) -> Path:
    """--out resolved for one serial: {serial} filled in; a folder (one that exists, or any
    path ending in a slash, which is then created) gets SERIAL.json."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in serial)
    text = out.replace("{serial}", safe)
    p = Path(text)
    folder = p.is_dir() or text.endswith(("/", os.sep))
    return p / f"{safe}.json" if folder else p


# -- the session ----------------------------------------------------------------------------
def gather(uri: str, n: int, progress: bool) -> list[Frame]:
    """Up to n frames from the source (with a progress bar on stderr)."""
    from tqdm import tqdm

    from drivers import create_source

    frames: list[Frame] = []
    with create_source(uri) as src, tqdm(total=n, unit="frame", desc="gathering",
                                         disable=not progress, file=sys.stderr) as bar:
        for f in src.frames():
            frames.append(f)
            bar.update(1)
            if len(frames) >= n:
                break
    return frames


class _Prompt:
    def __init__(self, enabled: bool, out: TextIO) -> None:
        self.enabled = enabled
        self.out = out

    def ask(self, question: str, default: str = "") -> str:
        if not self.enabled:
            return default
        suffix = f" [{default}]" if default else ""
        self.out.write(f"{question}{suffix}: ")
        self.out.flush()
        line = sys.stdin.readline()
        return line.strip() or default

    def yes(self, question: str, default: bool = True) -> bool:
        if not self.enabled:
            return default
        a = self.ask(question + (" [Y/n]" if default else " [y/N]")).lower()
        return default if not a else a.startswith("y")


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    interactive = sys.stdin.isatty() and not args.non_interactive
    if not argv and not interactive:  # nothing asked and nobody to ask: say how to use it
        parser.print_help()
        return 0
    prompt = _Prompt(interactive, sys.stderr)
    say: Callable[[str], None] = (lambda s: None) if args.quiet else \
        (lambda s: print(s, file=sys.stderr))
    try:
        return _main(args, prompt, say)
    except CalibrationError as exc:
        print(f"edge-calibrate: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("edge-calibrate: interrupted; nothing written", file=sys.stderr)
        return 130


def _main(args: argparse.Namespace, prompt: _Prompt, say: Callable[[str], None]) -> int:
    from drivers.errors import DriverError

    if not args.source:
        args.source = prompt.ask("frame source (e.g. oak:, openni2:, replay:FILE.mcap)")
    if not args.source:
        raise InvalidOption("--source is missing; pass --source URI (e.g. replay:FILE.mcap)")
    if not args.out:
        args.out = prompt.ask("calibration file to write", SERVICE_CALIBRATION)
    if not args.out:
        raise InvalidOption("--out is missing; pass --out FILE (or a folder)")
    if args.frames < 1:
        raise InvalidOption(f"--frames {args.frames}: gather at least 1 frame")
    board = Board(args.board, _squares(args.squares), args.square_mm / 1000.0,
                  args.marker_mm / 1000.0, args.dictionary, args.charuco_legacy).validate()
    placement = None
    if args.board_at:
        x, y, yaw = _floats(args.board_at, 3, "--board-at")
        placement = BoardPlacement(x, y, math.radians(yaw))
    zones = tuple(parse_zone(z, args.zone_box_m, args.zone_pad_m) for z in args.zone)
    tags = tuple(parse_tag(t, args.tag_marker_mm / 1000.0) for t in args.tag)

    opt = Options(board=board, max_rms_px=args.max_rms, recalibrate=args.recalibrate,
                  board_at=placement, zones=zones, tags=tags,
                  zone_marker_m=args.zone_marker_mm / 1000.0, contact_m=args.contact_m)
    validate(opt)  # before the source is opened: a typo costs no gathering

    say(f"step 1/3: {board.kind} board {board.squares[0]}x{board.squares[1]} squares of "
        f"{args.square_mm:g} mm" + (f", lying on the floor at {args.board_at}" if placement
                                    else "") + "; floor in view, zone markers in view")
    if prompt.enabled:
        prompt.ask(f"place the board{' at its mark' if placement else ''} (move and tilt it "
                   "through several poses first if you re-estimate intrinsics), then press "
                   f"Enter to gather {args.frames} frames")
    try:
        frames = gather(args.source, args.frames, progress=not args.quiet)
    except DriverError as exc:
        raise InvalidOption(f"--source {args.source}: {exc}") from None

    def confirm(why: str) -> bool:
        return prompt.yes(f"intrinsics check failed: {why}; re-estimate them from the gathered "
                          "views?")

    say("step 2/3: intrinsics, floor and pose")
    if prompt.enabled and not zones:
        extra = []
        while True:
            spec = prompt.ask("add a zone as NAME=MARKER_ID or NAME=px:U,V (empty: done)")
            if not spec:
                break
            extra.append(parse_zone(spec, args.zone_box_m, args.zone_pad_m))
        if extra:
            opt = dataclasses.replace(opt, zones=tuple(extra))
    result = run(frames, opt, serial=args.serial, say=say,
                         confirm_reestimate=confirm if prompt.enabled else None)

    from calibration.report import figures, write_report
    from calibration.schema import save

    cal = result.calibration
    out = out_path(args.out, cal.device_serial)
    report = Path(args.report) if args.report else out.with_suffix(".png")
    say("step 3/3: results")
    for line in figures(result):
        say("  " + line)
    if not prompt.yes(f"write {out} and {report}?"):
        say("nothing written")
        return 1
    for folder in {out.parent, report.parent}:  # e.g. --out cal/ that is not there yet
        folder.mkdir(parents=True, exist_ok=True)
    write_report(result, report)
    save(cal, out)
    say(f"wrote {out} and the report {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
