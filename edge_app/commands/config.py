"""``edge-app config check FILE``: validate a config as the service does, then check what ``run``
would use (the source's backend, the model, calibration, MQTT files, the folders it writes, the
detector classes, the monitor rules); every problem is listed, one line each."""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from drivers.errors import DriverError
from edge_app.config import Config, ConfigError
from edge_app.runtime.checks import loadable_problems


def add_parser(sub: Any) -> None:
    p = sub.add_parser("config", help="check a config file",
                       description="Validate a YAML config (see config/edge-app.example.yaml).")
    csub = p.add_subparsers(dest="config_command", required=True)
    c = csub.add_parser("check", help="validate FILE and load the files it names; exit 0 when "
                                      "the service would accept it",
                        description="Validate FILE, import the source's backend and load the "
                                    "model, calibration and files it names; list every "
                                    "problem (exit 1), or print one 'ok' line (exit 0). "
                                    "Relative paths are taken from the working folder (the "
                                    "service's is /var/lib/edge-app).")
    c.add_argument("file", metavar="FILE")
    c.add_argument("--json", action="store_true", help="print the effective config as JSON")
    c.set_defaults(handler=check)


def check(args: argparse.Namespace) -> int:
    from edge_app import config

    cfg, problems = config.validate(config.read(args.file))
    problems += source_problems(cfg.source.uri)
    n_actions, more = loadable_problems(cfg)
    problems += more + path_problems(cfg)
    if problems:  # one line each on stderr (edge_app.cli), exit status 1
        raise ConfigError("\n".join(f"{args.file}: {p}" for p in problems))
    if args.json:
        print(json.dumps(asdict(cfg), indent=2))
    else:
        rules = len(cfg.monitor.rules) if cfg.monitor else 0
        sinks = [n for n, on in (("console", cfg.events.console),
                                 ("jsonl", cfg.events.jsonl is not None),
                                 ("mqtt", cfg.events.mqtt is not None)) if on]
        print(f"{args.file}: ok (source {cfg.source.uri}, model {cfg.models.recogniser} with "
              f"{n_actions} actions, sinks {', '.join(sinks) or 'none'}, {rules} monitor rules)")
    return 0


def source_problems(uri: str) -> list[str]:
    """What keeps ``uri`` from opening, without taking a running service's camera: its SDK must
    import; a capture, an .oni recording or a dataset is opened and closed."""
    from drivers import openni2_lib
    from drivers.oak import import_depthai
    from drivers.registry import create_source, split_uri
    from edge_app.runtime.build import source_uri

    try:
        full = source_uri(uri)
        scheme, rest = split_uri(full)
        source = create_source(full)  # scheme and options: nothing is opened yet
        if scheme == "oak":
            import_depthai()
        elif scheme == "openni2":
            openni2_lib.load()
        if scheme in ("replay", "dataset") or rest.partition("?")[0].lower().endswith(".oni"):
            source.open()
            source.close()
    except DriverError as exc:
        return [f"source.uri: {uri!r}: {exc}"]
    except ImportError as exc:  # a registered plugin backend that is not installed
        return [f"source.uri: {uri!r}: its backend cannot be imported ({exc}); install it"]
    return []


def _written(cfg: Config) -> list[tuple[str, str]]:
    """(key, path) of every file the service writes."""
    out = []
    j, m = cfg.events.jsonl, cfg.events.mqtt
    if j is not None and j.path != "-":
        out.append(("events.jsonl.path", j.path))
    if m is not None:
        out.append(("events.mqtt.outbox", m.outbox))
    if cfg.monitor is not None and cfg.monitor.rules and cfg.monitor.state_file is not None:
        out.append(("monitor.state_file", cfg.monitor.state_file))
    return out


def path_problems(cfg: Config) -> list[str]:
    """Each file the service writes must be writable, or its nearest existing folder."""
    problems = []
    for key, path in _written(cfg):
        p = Path(path)
        if p.exists():
            if p.is_dir() or not os.access(p, os.W_OK):
                problems.append(f"{key}: {path} is {'a folder' if p.is_dir() else 'not writable'}"
                                "; name a file this user may write")
            continue
        folder = p.absolute().parent
        while not folder.exists():
            folder = folder.parent
        if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
            problems.append(f"{key}: {path} cannot be created ({folder} is not a writable "
                            "folder); create its folder for this user or name another path")
    return problems
