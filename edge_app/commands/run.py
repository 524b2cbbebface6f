"""``edge-app run --source URI`` and ``edge-app --replay [CAPTURE]``: the on-device loop."""

from __future__ import annotations

import argparse
import time
from importlib import resources
from pathlib import Path
from typing import Any

from drivers import create_source
from drivers.errors import SourceNotFound
from edge_app.errors import ModelFormatError
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.segmentation import Detection, RollingWindowSpotter

DEFAULT_MODEL = "recogniser_everyday"


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run the app on a frame source",
                       description="Run the perception loop on a source URI (replay:FILE, "
                                   "dataset:DIR[#ID], ...).")
    p.add_argument("--source", required=True, metavar="URI")
    p.add_argument("--realtime", action="store_true", help="pace replayed frames")
    p.add_argument("--frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--model", default=None, metavar="MODEL",
                   help="recogniser model file (default: the shipped everyday model)")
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
    return loop(args.source, realtime=args.realtime, max_frames=args.frames,
                model_path=args.model)


def load_default_model() -> NBNNClassifier:
    """The shipped everyday-action recogniser, checksum verified."""
    import models

    try:
        return NBNNClassifier.load(models.path(DEFAULT_MODEL))
    except models.ModelsError as exc:
        raise ModelFormatError(str(exc)) from None


def _clock(t_ns: int) -> str:
    s = t_ns / 1e9
    return f"{int(s // 60):02d}:{s % 60:04.1f}"


def loop(uri: str, realtime: bool = False, loop_forever: bool = False,
         max_frames: int | None = None, model_path: str | None = None) -> int:
    """Frames → rolling-window recognition → printed actions, then a summary line."""
    options: dict[str, object] = {}
    if uri.startswith("replay:"):
        options = {"realtime": realtime, "loop": loop_forever}
    elif uri.startswith("dataset:"):
        options = {"realtime": realtime}
    model = NBNNClassifier.load(model_path) if model_path else load_default_model()
    spotter = RollingWindowSpotter(model)
    source = create_source(uri, **options)
    n = people = actions = 0
    t_first: int | None = None
    t_last = 0
    started = time.monotonic()

    def show(d: Detection) -> None:
        nonlocal actions
        actions += 1
        t0 = t_first or 0
        print(f"  {_clock(d.t_start_ns - t0)} – {_clock(d.t_end_ns - t0)}  {d.label:<14} "
              f"(confidence {d.confidence:.2f}, frames {d.seq_start}-{d.seq_end})", flush=True)

    with source:  # opening checks the file: a bad one fails here with one line
        print(f"replaying {uri} with model {model_path or DEFAULT_MODEL} "
              f"({len(model.classes_)} actions)", flush=True)
        for frame in source.frames():
            n += 1
            people += len(frame.skeletons)
            t_first = frame.t_ns if t_first is None else t_first
            t_last = frame.t_ns
            for d in spotter.push(frame):
                show(d)
            if max_frames is not None and n >= max_frames:
                break
        for d in spotter.finish():
            show(d)
    span = 0.0 if t_first is None else (t_last - t_first) / 1e9
    wall = time.monotonic() - started
    print(f"{n} frames over {span:.1f} s of recording ({people} skeletons), {actions} actions "
          f"recognised, processed in {wall:.2f} s ({span / max(wall, 1e-9):.0f}× real time)")
    return 0
