"""``edge-app run --source URI`` and ``edge-app --replay [CAPTURE]``: the on-device loop."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import threading
from pathlib import Path
from typing import Any

from tqdm import tqdm

from drivers.errors import SourceNotFound
from edge_app.config import Config
from edge_app.data import sample_capture
from edge_app.runtime.loop import Runtime


def add_runtime_flags(p: argparse.ArgumentParser, top_level: bool = False) -> None:
    """Flags of ``run`` and ``--replay`` (SUPPRESS on the subcommand: no overwriting)."""
    d: Any = None if top_level else argparse.SUPPRESS
    p.add_argument("--config", metavar="FILE", default=d, help="YAML config (see "
                   "config/edge-app.example.yaml)")
    p.add_argument("--events", metavar="PATH", default=d,
                   help="write events as JSONL to PATH ('-': stdout)")
    p.add_argument("--stats", metavar="FILE", default=d,
                   help="write run statistics as one JSON object at the end ('-': stdout)")
    p.add_argument("--live", action="store_true", default=d,
                   help="serve a Foxglove WebSocket live view (127.0.0.1:8765 by default)")
    p.add_argument("--model", default=d, metavar="MODEL",
                   help="recogniser: a model file made by 'edge-app train' or a shipped model "
                        "name (default: models.recogniser of the config, the shipped everyday "
                        "model)")
    p.add_argument("--monitor-state", default=d, metavar="FILE",
                   help="monitor rule state to read and keep (default: monitor.state_file of "
                        "the config for a live source; none for a replay, which starts with "
                        "fresh rule state: pass the service's file to continue from it)")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("run", help="run the app on a frame source",
                       description="Run the perception loop on a source URI (replay:FILE, "
                                   "dataset:DIR[#ID], openni2:, oak:, ...).")
    p.add_argument("--source", default=None, metavar="URI",
                   help="frame source (default: source.uri of the config)")
    p.add_argument("--realtime", action="store_true", default=argparse.SUPPRESS,
                   help="pace replayed frames")
    p.add_argument("--loop", action="store_true", default=argparse.SUPPRESS,
                   help="loop a replayed capture")
    p.add_argument("--frames", type=int, default=None, help="stop after N frames")
    add_runtime_flags(p)
    p.set_defaults(handler=run)


def _config(args: argparse.Namespace) -> Config:
    from edge_app import config

    path = getattr(args, "config", None)
    return config.load(path) if path else Config()


def replay_main(args: argparse.Namespace) -> int:
    path = Path(args.replay) if args.replay else sample_capture()
    if not path.exists():
        raise SourceNotFound(f"capture {path} does not exist; record one with 'edge-app record'")
    return loop(_config(args), f"replay:{path}", args, realtime=args.realtime,
                loop_forever=args.loop, model_path=getattr(args, "model", None))


def run(args: argparse.Namespace) -> int:
    cfg = _config(args)
    return loop(cfg, args.source, args, realtime=getattr(args, "realtime", None),
                loop_forever=getattr(args, "loop", None), max_frames=args.frames,
                model_path=getattr(args, "model", None))


def loop(cfg: Config, uri: str | None, args: argparse.Namespace, realtime: bool | None = None,
         loop_forever: bool | None = None, max_frames: int | None = None,
         model_path: str | None = None) -> int:
    """Frames → stages → events (printed, JSONL, MQTT), then a summary line."""
    from edge_app.runtime.build import Overrides, build, source_uri

    cfg = monitor_state_for(cfg, source_uri(uri or cfg.source.uri),
                            getattr(args, "monitor_state", None))
    ov = Overrides(uri=uri, realtime=realtime or None, loop=loop_forever or None,
                   events=getattr(args, "events", None), stats=getattr(args, "stats", None),
                   live=bool(getattr(args, "live", False)), max_frames=max_frames,
                   model=model_path)
    b = build(cfg, ov)
    rt = b.runtime
    rt.source.open()  # a file that is not a capture fails here, in one line, before any output
    talk = b.console is not None
    if talk:
        n_actions = sum(not str(c).startswith("_") for c in b.model.classes_)
        print(f"replaying {b.uri} with model {b.model_name} ({n_actions} actions)",
              flush=True)
        for note in b.notes:
            print(f"note: {note}", flush=True)
    with _ReplayProgress(rt, b.uri, enabled=talk and rt.lossless):
        status = rt.run(final=True)
    s = rt.stats
    span = summary_span(s.stream_t0_ns, s.stream_t1_ns)
    summary = s.summary()
    if talk:
        print(f"{s.frames} frames over {span:.1f} s of recording ({s.skeletons} skeletons), "
              f"{s.events['action']} actions recognised, {s.events['alert']} alerts, "
              f"{s.dropped} dropped, processed in {summary['wall_s']:.2f} s "
              f"({summary['realtime_ratio']:.2g}× real time)", flush=True)
    if status == 0 and s.frames == 0 and b.uri.startswith("replay:") \
            and not rt.stop_event.is_set():  # stopped (SIGTERM) before its first frame: fine
        from edge_app.errors import UsageError

        raise UsageError(f"{b.uri.removeprefix('replay:')} has no complete frame to replay; "
                         "see 'edge-app capture info' on it, or record it again")
    return status


def is_recording(uri: str) -> bool:
    """A replay, a dataset or an OpenNI2 recording (not a live camera)."""
    scheme, _, rest = uri.partition(":")
    return scheme in ("replay", "dataset") or (
        scheme == "openni2" and rest.partition("?")[0].lower().endswith(".oni"))


def monitor_state_for(cfg: Config, uri: str, state_file: str | None) -> Config:
    """``cfg`` with the monitor's state file: ``state_file``, else the config's for a live
    source and none for a recording (a replay must not change the service's state)."""
    if cfg.monitor is None:
        return cfg
    if state_file is None and not is_recording(uri):
        return cfg
    return dataclasses.replace(cfg, monitor=dataclasses.replace(cfg.monitor,
                                                                state_file=state_file))


def summary_span(t0_ns: int | None, t1_ns: int | None) -> float:
    return 0.0 if t0_ns is None or t1_ns is None else (t1_ns - t0_ns) / 1e9


class _ReplayProgress:
    """A progress bar on a terminal for a replay of over a minute of frames, polled by a thread."""

    def __init__(self, rt: Runtime, uri: str, enabled: bool, min_frames: int = 1800) -> None:
        self.rt = rt
        self.total = 0
        if enabled and uri.startswith("replay:") and sys.stderr.isatty():
            from drivers.replay import info

            with contextlib.suppress(Exception):  # the replay itself reports a bad file
                self.total = int(info(uri.removeprefix("replay:"))["frames"])
        self.enabled = self.total >= min_frames
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _ReplayProgress:
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def _run(self) -> None:
        with tqdm(total=self.total, unit="frame", desc="replay", leave=False) as bar:
            while not self._stop.wait(0.5):
                bar.update(self.rt.stats.frames - bar.n)
