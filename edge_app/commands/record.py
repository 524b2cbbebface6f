"""``edge-app record``: any source to a capture file; Ctrl-C or SIGTERM ends it complete."""

from __future__ import annotations

import argparse
import signal
import threading
from typing import Any

from edge_app.commands import count, new_output


def add_parser(sub: Any) -> None:
    p = sub.add_parser("record", help="record a source to a capture file (.mcap)",
                       description=__doc__)
    p.add_argument("--source", required=True, metavar="URI",
                   help="e.g. dataset:DIR#ID, replay:x.mcap, openni2:, oak:")
    p.add_argument("--out", required=True, metavar="FILE", help="capture to write (.mcap)")
    p.add_argument("--frames", type=count, metavar="N", help="stop after N frames")
    p.add_argument("--color-format", choices=["png", "jpeg"], default="png",
                   help="color image coding (png: lossless, default)")
    p.add_argument("--encoding", choices=["protobuf", "json"], default="protobuf",
                   help="message encoding of the image and skeleton channels (protobuf: "
                        "default, cheap to replay; json: what captures were before)")
    p.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from drivers.capture import record
    from drivers.registry import create_source

    out = new_output(args.out, args.force)
    source = create_source(args.source)
    # Ctrl-C and SIGTERM (systemd, kill) end the recording between two frames, so the
    # writer is never cut inside a chunk; a second signal stops at once.
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        n = record(source, out, max_frames=args.frames, progress=not args.no_progress,
                   color_format=args.color_format, encoding=args.encoding,
                   stop_on_interrupt=True, stop=stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"{n} frames written to {out}")
    return 0
