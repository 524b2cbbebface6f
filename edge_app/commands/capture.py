"""``edge-app capture info FILE``: what a capture holds, and whether it is complete.
``edge-app capture concat IN.mcap [IN.mcap ...] --out OUT.mcap [--times N]``: captures one
after another as one capture, time and frame numbers running on (drivers.capture_concat)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from edge_app.commands import count, new_output


def add_parser(sub: Any) -> None:
    p = sub.add_parser("capture", help="inspect and combine capture files", description=__doc__)
    actions = p.add_subparsers(dest="capture_command", metavar="ACTION", required=True)
    info = actions.add_parser("info", help="frames, duration, channels, completeness")
    info.add_argument("file", metavar="FILE", help="capture (.mcap)")
    info.add_argument("--json", action="store_true", help="one JSON object on stdout")
    info.add_argument("--scan", action="store_true",
                      help="read every chunk (checks CRCs) instead of trusting the summary")
    info.set_defaults(handler=run_info)
    cat = actions.add_parser(
        "concat", help="captures one after another as one capture (time running on)",
        description="Write the inputs one after another (or the inputs N times) as one "
        "capture: each continues one frame period after the previous one's last frame, seq "
        "likewise; every channel is kept. A cut-off input gives its complete frames (warning).")
    cat.add_argument("inputs", nargs="+", metavar="IN.mcap", help="captures, in order")
    cat.add_argument("--out", required=True, metavar="OUT.mcap", help="capture to write")
    cat.add_argument("--times", type=count, default=1, metavar="N",
                     help="write the inputs N times over (default 1)")
    cat.add_argument("--encoding", choices=["protobuf", "json"],
                     help="message encoding of OUT (default: the first input's)")
    cat.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    cat.set_defaults(handler=run_concat)


def run_info(args: argparse.Namespace) -> int:
    from drivers.replay import info

    summary = info(args.file, scan=args.scan)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(format_info(summary))
    return 0


def run_concat(args: argparse.Namespace) -> int:
    from drivers.capture_concat import concat

    out = new_output(args.out, args.force)
    r = concat(args.inputs, out, times=args.times, encoding=args.encoding)
    span = ((r.t_end_ns - r.t_start_ns) / 1e9 if r.t_start_ns is not None
            and r.t_end_ns is not None else 0.0)
    inputs = "1 input" if r.segments == 1 else f"{r.segments} inputs in a row"
    print(f"{r.frames} frames ({inputs}, {span:.3f} s, {r.encoding}) written to {out}")
    return 0


def format_info(s: dict[str, Any]) -> str:
    """Human-readable lines of a drivers.replay.info() dict."""
    state = "complete" if s["complete"] else (
        f"INCOMPLETE: cut off at byte {s['cut_at']} ({s['cut_reason']})")
    lines = [f"{s['path']}: {s['frames']} frames, {s['duration_s']:.3f} s, {state}",
             f"  bytes     {s['bytes']:,}",
             f"  devices   {', '.join(repr(d) for d in s['device_ids']) or '-'}"]
    if s["t_start_ns"] is not None:
        lines.append(f"  t_ns      {s['t_start_ns']} .. {s['t_end_ns']}")
    lines.append("  channels  " + (", ".join(f"{t} ({s['messages'][t]})" for t in s["channels"])
                                   or "-"))
    lines.append(f"  encoding  {s.get('encoding') or '-'}")
    lines.append(f"  written   by {s['library'] or '?'}")
    return "\n".join(lines)
