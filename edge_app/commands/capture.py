"""``edge-app capture info FILE``: what a capture holds, and whether it is complete."""

from __future__ import annotations

import argparse
import json
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser("capture", help="inspect capture files", description=__doc__)
    actions = p.add_subparsers(dest="capture_command", metavar="ACTION", required=True)
    info = actions.add_parser("info", help="frames, duration, channels, completeness")
    info.add_argument("file", metavar="FILE", help="capture (.mcap)")
    info.add_argument("--json", action="store_true", help="one JSON object on stdout")
    info.add_argument("--scan", action="store_true",
                      help="read every chunk (checks CRCs) instead of trusting the summary")
    info.set_defaults(handler=run_info)


def run_info(args: argparse.Namespace) -> int:
    from drivers.replay import info

    summary = info(args.file, scan=args.scan)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(format_info(summary))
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
    lines.append(f"  written   by {s['library'] or '?'}")
    return "\n".join(lines)
