"""``edge-app dataset``: import public skeleton datasets, summarise an imported folder."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.joints import JOINT_SETS
from edge_app.datasets import IMPORTERS, importer
from edge_app.datasets.report import ImportReport
from edge_app.errors import UsageError

FORMATS = tuple(IMPORTERS)


def add_parser(sub: Any) -> None:
    """Register ``dataset import``, ``info`` and ``camera-path`` on the CLI's subparsers."""
    p = sub.add_parser("dataset", help="import or summarise skeleton datasets",
                       description="Import public skeleton datasets into skeleton-dataset/1, "
                       "or summarise an imported folder.")
    p.set_defaults(handler=lambda args: _no_action(p))
    actions = p.add_subparsers(dest="dataset_command", parser_class=type(p))

    imp = actions.add_parser("import", help="convert a public dataset to skeleton-dataset/1")
    imp.add_argument("--format", required=True, choices=FORMATS, dest="fmt",
                     help="source dataset format")
    imp.add_argument("src", type=Path, metavar="SRC",
                     help="source folder (or .tar.xz for kard and nw-ucla, .pkl for pyskl)")
    imp.add_argument("dest", type=Path, metavar="DEST", help="output dataset folder")
    imp.add_argument("--subset", choices=("all", "cvpr12"), default="all",
                     help="msr-action3d*: all sequences, or the 557 of the CVPR 2012 list")
    imp.add_argument("--joints", choices=sorted(JOINT_SETS), default=None,
                     help="pyskl: joint set of the keypoints (default kinect_v2 for V=25)")
    imp.add_argument("--labels", type=Path, default=None, metavar="FILE",
                     help="pyskl: label names, one per line (line 1 = label 0)")
    _dest_options(imp)
    imp.set_defaults(handler=run_import)

    info = actions.add_parser("info", help="summarise a skeleton-dataset/1 folder")
    info.add_argument("dir", type=Path, metavar="DIR")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(handler=run_info)

    cam = actions.add_parser(
        "camera-path", help="the skeletons the robot's camera path would make of a dataset",
        description="Turn a skeleton-dataset/1 folder into the skeletons the runtime would "
        "produce for the same motion (MoveNet keypoints, 2D error, lost keypoints, depth "
        "lifting, the tracker); see edge_app.pose.camera_path.")
    cam.add_argument("src", type=Path, metavar="SRC", help="skeleton-dataset/1 folder")
    cam.add_argument("dest", type=Path, metavar="DEST", help="output dataset folder")
    cam.add_argument("--seed", type=int, default=0, help="seed of the 2D error (default 0)")
    cam.add_argument("--noise", choices=("on", "off"), default="on",
                     help="2D keypoint error (default on)")
    cam.add_argument("--intrinsics", type=Path, default=None, metavar="FILE",
                     help="calibration file or capture (.mcap) whose camera to use "
                     "(default Kinect v1 640x480, fx = fy = 525, as the shipped sample)")
    _dest_options(cam)
    cam.set_defaults(handler=run_camera_path)


def _dest_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="replace the dataset already in DEST")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _no_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _importer(args: argparse.Namespace) -> Callable[[], ImportReport]:
    """The import call for ``args.fmt``, with only the options that format takes."""
    options = IMPORTERS[args.fmt][2]
    for option in ("subset", "joints", "labels"):
        value = getattr(args, option)
        if value not in (None, "all") and option not in options:
            allowed = [f for f, (_, _, takes) in IMPORTERS.items() if option in takes]
            raise UsageError(f"--{option} {value} does not apply to --format {args.fmt}; "
                             f"it is for {', '.join(allowed)}")
    run = importer(args.fmt)
    kwargs = {option: getattr(args, option) for option in options}
    return lambda: run(args.src, args.dest, not args.no_progress, **kwargs)


def run_import(args: argparse.Namespace) -> int:
    """Import SRC into DEST; refuses to replace an existing dataset without --force."""
    _check_dest(args)
    report = _importer(args)()
    print(report.format())
    return 0


def _check_dest(args: argparse.Namespace) -> None:
    """DEST is a folder without a dataset (or --force) and does not overlap SRC."""
    dest: Path = args.dest
    if dest.exists() and not dest.is_dir():
        raise UsageError(f"DEST {dest} is a file; give a folder for the dataset")
    if (dest / "dataset.json").is_file() and not args.force:
        raise UsageError(f"DEST {dest} already holds a dataset (dataset.json); pass --force to "
                         "replace it, or pick another folder")
    src, out = args.src.resolve(), dest.resolve()
    if src == out or src in out.parents or out in src.parents:
        raise UsageError(f"DEST {dest} overlaps SRC {args.src}; write the dataset to a folder "
                         "outside the source")


def run_camera_path(args: argparse.Namespace) -> int:
    """Write the camera path of SRC to DEST (see edge_app.pose.camera_path)."""
    from edge_app.pose.camera_path import CameraPathOptions, convert_dataset, load_intrinsics

    _check_dest(args)
    opts = CameraPathOptions(seed=args.seed, noise=args.noise == "on")
    if args.intrinsics is not None:
        opts = dataclasses.replace(opts, intrinsics=load_intrinsics(args.intrinsics))
    print(convert_dataset(args.src, args.dest, opts, not args.no_progress).format())
    return 0


def run_info(args: argparse.Namespace) -> int:
    """Print counts per label and subject, frame totals and lengths of DIR."""
    from drivers.skeleton_dataset import load
    from edge_app.datasets.info import format_summary, summarize

    info = summarize(load(args.dir))
    print(json.dumps(info, indent=2) if args.json else format_summary(info))
    return 0
