"""Build a :class:`Runtime` (source, stages in order, sinks) from the config and overrides."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.geometry import attitude_from_up
from calibration.schema import Calibration
from drivers import capabilities, create_source
from drivers.errors import DriverError
from drivers.source import FrameSource
from drivers.types import Frame
from edge_app.config import Config, ConfigError, old_thread_keys, thread_budget
from edge_app.contact import HeldObjects
from edge_app.data import sample_capture
from edge_app.errors import EdgeAppError, ModelFormatError
from edge_app.events.jsonl import ConsoleSink, JsonlSink
from edge_app.events.schema import Sink
from edge_app.modelfile import TrainedModel
from edge_app.notify import Notifier
from edge_app.recognition.ensemble import Recogniser
from edge_app.runtime.checks import check_loadable, load_calibration, load_model
from edge_app.runtime.loop import Runtime
from edge_app.runtime.stages import MonitorStage, SegmentationStage, Stage
from edge_app.spotting import ContactSegmenter, Spotter, SpottingError
from edge_app.spotting.arbitration import Arbiter
from edge_app.spotting.registry import spotter_kind

log = logging.getLogger(__name__)


@dataclass
class Overrides:
    """What the command line says on top of the config file."""

    uri: str | None = None
    realtime: bool | None = None
    loop: bool | None = None
    events: str | None = None
    stats: str | None = None
    live: bool = False
    max_frames: int | None = None
    model: str | None = None
    console: bool | None = None
    # a file-backed source played like a live camera (benchmarks/runtime.py --realtime)
    as_live: bool = False


@dataclass
class Built:
    runtime: Runtime
    uri: str
    model_name: str
    model: Recogniser
    console: ConsoleSink | None
    notes: list[str] = field(default_factory=list)


def check_model_fits(model: Recogniser, model_name: str, frame: Frame) -> None:
    """Refuse to start when the source's joints do not map onto the model's joint set."""
    if not frame.skeletons:
        return
    s = frame.skeletons[0]
    try:
        s.joints_in(model.joint_set)
    except DriverError as exc:
        raise ConfigError(f"model {model_name} (joint set {model.joint_set!r}) cannot take the "
                          f"source's skeletons (joint set {s.joint_set!r}): {exc}; use a model "
                          "trained with 'edge-app train --joints canonical15'") from None


def model_version(name: str) -> str:
    """``name@sha256[:12]`` for a shipped model (what heartbeats report), else the name."""
    import models

    try:
        return f"{name}@{models.entry(name)['sha256'][:12]}"
    except (models.ModelsError, KeyError):
        return name


def _source(uri: str, realtime: bool, loop: bool, speed: float = 1.0,
            depth_registered: str = "auto") -> FrameSource:
    """The source of ``uri`` with the options its backend takes; a camera is supervised."""
    caps = capabilities(uri)
    given: dict[str, object] = {"realtime": realtime, "loop": loop, "speed": speed,
                                "depth_registered": depth_registered}
    options = {k: v for k, v in given.items() if k in caps.options}
    if caps.file_backed:
        return create_source(uri, **options)
    from drivers.supervised import SupervisedSource

    def report(h: Any) -> None:
        log.warning("sensor %s: %s%s", h.serial or uri, h.state,
                    f" ({h.error})" if h.error else "")

    return SupervisedSource(uri, on_health=report, options=options)


def _optional_stages(cfg: Config, notes: list[str], calibration: Calibration | None = None,
                     lockstep: bool = False) -> list[Stage]:
    """Tracking, detection, contact, built before any frame: a model that fails refuses to start
    ('on') or leaves the stage out with a health note ('auto'); ``lockstep``: detection in the
    loop (a file-backed source)."""
    from edge_app.contact import ContactDetector, HeldObjects

    c = cfg.contact
    held = (HeldObjects(ContactDetector(enter_m=c.distance_m, exit_m=c.distance_m * 1.5,
                                        min_duration_s=c.min_duration_s))
            if c.enabled != "off" else None)
    stages: list[Stage] = []
    for name, toggle in (("tracking", cfg.tracking.enabled), ("detection", cfg.detection.enabled),
                         ("contact", c.enabled)):
        if toggle == "off":
            continue
        try:
            stages.append(_make_stage(name, cfg, calibration, lockstep, held))
            continue
        except EdgeAppError as exc:
            note = f"{name}: not available ({exc})"
        if toggle == "on":
            raise ConfigError(f"{name}.enabled: 'on' but {note.split(': ', 1)[1]}; set it "
                              "to 'auto' or 'off'")
        notes.append(note)
    return stages


def _make_stage(name: str, cfg: Config, calibration: Calibration | None = None,
                lockstep: bool = False, held: HeldObjects | None = None) -> Stage:
    from edge_app.runtime.detection import DetectionStage
    from edge_app.runtime.perception import ContactStage, TrackingStage

    if name == "tracking":
        from edge_app.pose import PoseEstimator2D, SkeletonTracker, StillOptions

        model = cfg.models.pose or "movenet_lightning"
        t = cfg.tracking
        est = PoseEstimator2D(model, threads=thread_budget(cfg.threads).pose).load()
        still = (StillOptions(change=t.still_change, max_age_s=t.still_max_age_s)
                 if t.still_change > 0 else None)
        return TrackingStage(SkeletonTracker(est, still=still), model_version(model))
    if name == "detection":
        from edge_app.detection import ObjectDetector

        model = cfg.models.detector or "nanodet"
        d = cfg.detection
        det = ObjectDetector(model, classes=d.classes,
                             min_score=min(d.min_score, d.hand_min_score)
                             if d.regions == "hands" else d.min_score,
                             threads=thread_budget(cfg.threads).detector).load()
        return DetectionStage(det, model_version(model), d.rate_hz, regions=d.regions,
                              lockstep=lockstep, held=held,
                              full_min_score=d.min_score, hand_min_score=d.hand_min_score,
                              crop_detector=det.at_size(d.hand_input_px),
                              idle_rate_hz=d.idle_rate_hz, near_m=d.near_m)
    if name == "contact" and held is not None:
        from edge_app.contact import zone_observations

        zones = zone_observations(calibration) if calibration is not None else []
        tags = ({t.marker_id: (t.name, t.size_m) for t in calibration.tagged_objects}
                if calibration is not None else {})
        return ContactStage(held.contact, zones, tags,
                            calibration.aruco_dictionary if calibration is not None
                            else "DICT_4X4_50", held=held)
    raise AssertionError(f"no stage {name!r}")


def _sinks(cfg: Config, ov: Overrides) -> tuple[list[Sink], ConsoleSink | None]:
    """The event sinks (console, JSONL, MQTT) and the console's."""
    sinks: list[Sink] = []
    console: ConsoleSink | None = None
    events_path = ov.events or (cfg.events.jsonl.path if cfg.events.jsonl else None)
    want_console = cfg.events.console if ov.console is None else ov.console
    if want_console and events_path != "-":
        console = ConsoleSink()
        sinks.append(console)
    if events_path is not None:
        j = cfg.events.jsonl
        sinks.append(JsonlSink(events_path, max_bytes=j.max_bytes if j else 50 * 2**20,
                               keep=j.keep if j else 5))
    if cfg.events.mqtt is not None:
        from edge_app.events.mqtt import MqttSink

        sinks.append(MqttSink(cfg.events.mqtt))
    return sinks, console


def build(cfg: Config, ov: Overrides, notifier: Notifier | None = None) -> Built:
    uri = source_uri(ov.uri or cfg.source.uri)
    realtime = cfg.source.realtime if ov.realtime is None else ov.realtime
    loop = cfg.source.loop if ov.loop is None else ov.loop
    notes: list[str] = []
    budget = thread_budget(cfg.threads)
    notes.extend(f"config: {k} (older key, still read)" for k in old_thread_keys(cfg))
    cal = _calibration(cfg.calibration, notes) if cfg.calibration is not None else None
    zones = cal.zones if cal is not None else ()
    # a file-backed source: no frame lost, detection in step (the same events every run)
    caps = capabilities(uri)
    lossless = caps.lossless and not ov.as_live
    stages = _optional_stages(cfg, notes, cal, lockstep=caps.file_backed and not ov.as_live)
    model_name = ov.model or cfg.models.recogniser
    trained = load_model(model_name)
    model = trained.recogniser
    check_loadable(replace(cfg, models=replace(cfg.models, recogniser=model_name)), model)
    spotter = make_spotter(cfg, trained, model_name)
    stages.append(SegmentationStage(spotter, model_version(Path(model_name).stem),
                                    contact_segmenter=ContactSegmenter(model),
                                    arbiter=Arbiter(model.object_actions_),
                                    up_camera=_up_camera(cfg, cal, notes)))
    if cfg.monitor is not None and cfg.monitor.rules:
        from edge_app.monitor import ActivityMonitor

        stages.append(MonitorStage(ActivityMonitor(cfg.monitor.rules,
                                                   cfg.monitor.state_file).load()))
    sinks, console = _sinks(cfg, ov)
    if ov.live or cfg.live.enabled:
        from edge_app.runtime.live import LiveView

        live = LiveView(cfg.live, zones)
        stages.append(live)
        sinks.append(live)
    source = _source(uri, realtime, loop, cfg.source.speed, cfg.source.depth_registered)

    def first_frame(frame: Frame) -> None:
        if console is not None:
            console.t0_ns = frame.t_ns
        check_model_fits(model, model_name, frame)
        if cal is not None and frame.device_id and frame.device_id != cal.device_serial:
            raise ConfigError(f"calibration: {cfg.calibration} is for device "
                              f"{cal.device_serial!r}, the camera is {frame.device_id!r}; "
                              "calibrate this camera with edge-calibrate")

    rt = Runtime(source, stages, sinks, lossless=lossless, queue_size=cfg.source.queue_size,
                 heartbeat_s=cfg.events.heartbeat_s, max_frames=ov.max_frames,
                 stats_path=ov.stats, notifier=notifier, health_notes=notes,
                 on_first_frame=first_frame, blas_threads=budget.blas,
                 opencv_threads=budget.opencv)
    return Built(rt, uri, model_name, model, console, notes)


def _up_camera(cfg: Config, cal: Calibration | None, notes: list[str]
               ) -> npt.NDArray[np.float64] | None:
    """The calibration's up direction when skeletons are levelled (``recognition.level``)."""
    if cal is None or cfg.recognition.level == "off":
        return None
    pitch, roll = attitude_from_up(cal.up_camera)
    notes.append(f"recognition: skeletons levelled by the calibration's camera attitude "
                 f"(pitch {math.degrees(pitch):.1f}°, roll {math.degrees(roll):.1f}°)")
    return cal.up_camera


def make_spotter(cfg: Config, model: TrainedModel, model_name: str = "") -> Spotter:
    """The spotter ``recognition.spotter`` names (auto: the model file's); a file without a
    spotter section (a model of segments only from before issue 24, which spotted by the
    retired voting) is refused with the command that rebuilds it."""
    r = cfg.recognition
    name: str = r.spotter
    if name == "auto":
        if model.spotter is None:
            raise ModelFormatError(f"model {model_name or 'given'}: no spotter section (the "
                                   "voting spotter such files ran was retired, issue 24); "
                                   "rebuild it with 'edge-app train DATASET... --out "
                                   f"{model_name or 'FILE'}'")
        name = model.spotter.kind
    try:
        kind = spotter_kind(name)
        part = model.spotter_part(kind.name, f"model {model_name or 'given'}")
        return kind.make(model.recogniser, part, getattr(r, kind.name))
    except SpottingError as exc:
        raise ConfigError(f"recognition.spotter: {name!r} cannot run: {exc}") from None


def source_uri(uri: str) -> str:
    """The URI to open: ``replay:`` alone is the shipped sample, ``PATH.mcap`` a replay of it."""
    if uri == "replay:":
        return f"replay:{sample_capture()}"
    if ":" not in uri.split("/", 1)[0] and uri.lower().endswith(".mcap"):
        return f"replay:{uri}"
    return uri


def _calibration(path: str, notes: list[str]) -> Calibration:
    """Read the calibration file (a bad one refuses to start)."""
    cal = load_calibration(path)
    notes.append(f"calibration: {path} for device {cal.device_serial} "
                 f"({len(cal.zones)} zones, {len(cal.tagged_objects)} tagged objects)")
    return cal
