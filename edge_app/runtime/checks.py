"""The checks ``run`` and ``config check`` share: what the config names loads (model, calibration,
MQTT files), the detector classes exist, every monitor rule matches something the app emits."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import models
from calibration.schema import Calibration
from edge_app.config import Config, ConfigError
from edge_app.errors import EdgeAppError, ModelFormatError
from edge_app.modelfile import TrainedModel
from edge_app.modelfile import load as load_model_file
from edge_app.monitor.rules import Producible, unmatchable
from edge_app.recognition.ensemble import Recogniser

T = TypeVar("T")


def load_model(name: str) -> TrainedModel:
    """A model file by manifest name (checksum verified) or ``.npz`` path."""
    if name.endswith(".npz") or "/" in name:
        if not Path(name).is_file():
            raise ModelFormatError(f"model file {name} does not exist; check models.recogniser "
                                   "or --model")
        return load_model_file(name)
    try:
        return load_model_file(models.path(name))
    except models.ModelsError as exc:
        raise ModelFormatError(f"models.recogniser: {exc}") from None


def check_loadable(cfg: Config, model: Recogniser | None = None) -> int:
    """Load what ``run`` loads (``model``: already loaded) and check what refers to it; a
    ConfigError lists every problem. Returns the number of actions the model recognises."""
    n_actions, problems = loadable_problems(cfg, model)
    if problems:
        raise ConfigError("\n".join(problems))
    return n_actions


def loadable_problems(cfg: Config, model: Recogniser | None = None
                      ) -> tuple[int, list[str]]:
    """The number of actions (0: no model) and every problem :func:`check_loadable` finds."""
    problems: list[str] = []

    def attempt(check: Callable[[], T], default: T) -> T:
        try:
            return check()
        except ConfigError as exc:
            problems.extend(str(exc).splitlines())
            return default
    if model is None:
        model = attempt(lambda: _model(cfg.models.recogniser), None)
    actions = (frozenset(str(c) for c in model.classes_ if not str(c).startswith("_"))
               if model is not None else frozenset())
    none: set[str] = set()
    places = (attempt(lambda: _calibration_objects(str(cfg.calibration)), none)
              if cfg.calibration is not None else none)
    detected = (attempt(lambda: _detector_classes(cfg), none)
                if cfg.detection.enabled != "off" else none)
    attempt(lambda: _check_mqtt_files(cfg), None)
    if cfg.monitor is None or model is None:
        return len(actions), problems
    # a rule on a label this app can never emit is an error: it would be silently wrong at run
    # time (an 'absent' rule alerting the carers every day)
    can = Producible(model=cfg.models.recogniser, actions=actions,
                     contact_objects=frozenset(detected | places
                                               if cfg.contact.enabled != "off" else ()),
                     seen_objects=frozenset(detected),
                     alerts=frozenset(r.name for r in cfg.monitor.rules))
    for i, r in enumerate(cfg.monitor.rules):
        for key, pattern in (("match", r.match), ("then", r.then)):
            why = unmatchable(pattern, can) if pattern is not None else None
            if why is not None:
                problems.append(f"monitor.rules[{i}].{key}: {why}")
    return len(actions), problems


def _model(name: str) -> Recogniser:
    try:
        return load_model(name).recogniser
    except EdgeAppError as exc:
        text = str(exc)
        raise ConfigError(text if "models.recogniser" in text
                          else f"models.recogniser: {text}") from None


def load_calibration(path: str) -> Calibration:
    """The calibration file; a bad one is a ConfigError (a config problem here)."""
    from calibration import schema
    from calibration.errors import CalibrationError

    try:
        return schema.load(path)
    except CalibrationError as exc:
        raise ConfigError(f"calibration: {exc}") from None


def _calibration_objects(path: str) -> set[str]:
    """The names of the calibration file's zones and tagged objects."""
    cal = load_calibration(path)
    return {z.name for z in cal.zones} | {t.name for t in cal.tagged_objects}


def _detector_classes(cfg: Config) -> set[str]:
    """detection.classes, each checked to be a class of the configured detector model."""
    name = cfg.models.detector or "nanodet"
    try:
        names = models.entry(name).get("class_names")
    except models.ModelsError as exc:
        raise ConfigError(f"models.detector: {exc}") from None
    if not isinstance(names, list):
        raise ConfigError(f"models.detector: {name!r} is not an object detector (no class_names "
                          "in models/manifest.json); set it to null for the shipped nanodet")
    unknown = [c for c in cfg.detection.classes if c not in names]
    if unknown:
        raise ConfigError(f"detection.classes: {', '.join(map(repr, unknown))} is not a class "
                          f"of the detector {name} (it knows: {', '.join(names)})")
    return set(cfg.detection.classes)


def _check_mqtt_files(cfg: Config) -> None:
    """The password file must be readable UTF-8 text; the TLS files readable files."""
    m = cfg.events.mqtt
    if m is None:
        return
    files = [("password_file", m.password_file)]
    if m.tls is not None:
        files += [(f"tls.{k}", getattr(m.tls, k)) for k in ("ca_file", "cert_file", "key_file")]
    for key, path in files:
        if path is None:
            continue
        try:
            data = Path(path).read_bytes()
            if key == "password_file":
                data.decode("utf-8")  # the sink reads it as text
        except OSError as exc:
            raise ConfigError(f"events.mqtt.{key}: {path} cannot be read "
                              f"({exc.strerror or exc}); check the path and its permissions "
                              "for the edge-app user") from None
        except UnicodeDecodeError:
            raise ConfigError(f"events.mqtt.{key}: {path} is not UTF-8 text; write the "
                              "password into it as one line of UTF-8") from None
