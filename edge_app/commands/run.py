"""``edge-app run --source URI`` and ``edge-app --replay [CAPTURE]``: the on-device loop."""

from __future__ import annotations

import argparse
import time
from importlib import resources
from pathlib import Path
from typing import Any

from drivers import create_source
from drivers.errors import SourceNotFound


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run the app on a frame source",
                       description="Run the perception loop on a source URI (replay:FILE, "
                                   "dataset:DIR[#ID], ...).")
    p.add_argument("--source", required=True, metavar="URI")
    p.add_argument("--realtime", action="store_true", help="pace replayed frames")
    p.add_argument("--frames", type=int, default=None, help="stop after N frames")
    p.set_defaults(handler=run)


def sample_capture() -> Path:
    """The capture shipped with the package (see edge_app/data/README.md)."""
    path = Path(str(resources.files("edge_app.data") / "sample.mcap"))
    if not path.is_file():
        raise SourceNotFound(f"the shipped sample capture {path} is missing; reinstall edge-app "
                             "or pass a capture path to --replay")
    return path


def replay_main(args: argparse.Namespace) -> int:
    path = Path(args.replay) if args.replay else sample_capture()
    if not path.exists():
        raise SourceNotFound(f"capture {path} does not exist; record one with 'edge-app record'")
    return loop(f"replay:{path}", realtime=args.realtime, loop_forever=args.loop)


def run(args: argparse.Namespace) -> int:
    return loop(args.source, realtime=args.realtime, max_frames=args.frames)


def loop(uri: str, realtime: bool = False, loop_forever: bool = False,
         max_frames: int | None = None) -> int:
    options: dict[str, object] = {}
    if uri.startswith("replay:"):
        options = {"realtime": realtime, "loop": loop_forever}
    source = create_source(uri, **options)
    n = people = 0
    t_first = t_last = None
    started = time.monotonic()
    with source:
        for frame in source.frames():
            n += 1
            people += len(frame.skeletons)
            t_first = frame.t_ns if t_first is None else t_first
            t_last = frame.t_ns
            if max_frames is not None and n >= max_frames:
                break
    span = 0.0 if t_first is None or t_last is None else (t_last - t_first) / 1e9
    wall = time.monotonic() - started
    print(f"{uri}: {n} frames over {span:.1f} s of recording, {people} skeletons, processed in "
          f"{wall:.2f} s")
    return 0
