"""The ``edge-app`` command line. Each subcommand lives in its own module with
``add_parser(subparsers)`` and a handler ``run(args) -> int``; errors become one line on stderr."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Any

from drivers.errors import DriverError, TruncatedCaptureWarning
from edge_app import __version__
from edge_app.errors import EdgeAppError

_SUBCOMMANDS = (
    "edge_app.commands.dataset",
    "edge_app.commands.record",
    "edge_app.commands.capture",
    "edge_app.commands.devices",
    "edge_app.commands.run",
    "edge_app.commands.config",
    "edge_app.commands.train",
    "edge_app.commands.evaluate",
    "edge_app.commands.detect",
    "edge_app.commands.pose",
    "edge_app.commands.evaluate_stream",
)


_LITERAL = re.compile(r"``([^`]+)``")
# top-level options that take a value (what follows them is not a subcommand or a capture)
_VALUED = ("--config", "--events", "--stats", "--model", "--monitor-state")


def plain(text: str | None) -> str | None:
    """Help text without reStructuredText markup: ``x`` becomes 'x'."""
    return _LITERAL.sub(r"'\1'", text) if text else text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["description"] = plain(kwargs.get("description"))
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def replay_path_first(argv: Sequence[str], commands: Sequence[str]) -> list[str]:
    """``--replay --realtime x.mcap`` as ``--replay x.mcap --realtime`` (argparse takes an
    optional value only right after its option); a subcommand is left alone."""
    args = list(argv)
    if "--replay" not in args:
        return args
    at = args.index("--replay")
    if at + 1 < len(args) and not args[at + 1].startswith("-"):
        return args  # the capture follows --replay already
    i = 0
    while i < len(args):
        word = args[i]
        if word == "--":
            break
        if word in _VALUED:
            i += 2
            continue
        if not word.startswith("-"):
            if word in commands or i < at:
                return args
            return [*args[:at + 1], word, *args[at + 1:i], *args[i + 1:]]
        i += 1
    return args


def build_parser() -> argparse.ArgumentParser:
    import importlib

    from edge_app.commands.run import add_runtime_flags

    parser = _Parser(prog="edge-app", description="On-device action recognition for an "
                     "assistive home robot: record, replay, import datasets, train, evaluate.")
    parser.add_argument("--version", action="version", version=f"edge-app {__version__}")
    parser.add_argument("--replay", nargs="?", const="", metavar="CAPTURE",
                        help="replay a capture through the app (no path: the shipped sample)")
    parser.add_argument("--realtime", action="store_true",
                        help="with --replay: pace frames to their recorded timestamps")
    parser.add_argument("--loop", action="store_true", help="with --replay: loop forever")
    add_runtime_flags(parser, top_level=True)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for name in _SUBCOMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    commands = [m.rsplit(".", 1)[1].replace("_", "-") for m in _SUBCOMMANDS]
    args = parser.parse_args(replay_path_first(sys.argv[1:] if argv is None else argv, commands))
    try:
        status = _dispatch(parser, args)
        sys.stdout.flush()  # a pipe closed early shows here, inside the handler below
        return status
    except BrokenPipeError:  # the reader went away (| head): stop quietly, as cat does
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes
        return 141  # 128 + SIGPIPE, what a shell reports for a process killed by it


def _dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    warnings.simplefilter("always", TruncatedCaptureWarning)
    warnings.showwarning = _show_warning
    try:
        if args.replay is not None and args.command is None:
            from edge_app.commands.run import replay_main

            return replay_main(args)
        if args.command is None:
            parser.print_help()
            return 2
        return int(args.handler(args))
    except (DriverError, EdgeAppError) as exc:
        for line in str(exc).splitlines() or [""]:  # one line per problem (config errors)
            print(f"edge-app: error: {line}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        raise
    except OSError as exc:
        print(f"edge-app: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("edge-app: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not bad input: one line (the traceback with -v), exit 1
        if args.verbose:
            traceback.print_exc()
        print(f"edge-app: internal error: {exc!r}; run it again with -v for the traceback and "
              "report it", file=sys.stderr)
        return 1


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: object = None, line: str | None = None) -> None:
    print(f"edge-app: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
