"""The app's one YAML config file, validated at start.

Every section is a frozen dataclass; :func:`load` checks key names, types, allowed values and
each field's range (``positive(4)``: a :class:`Limit` in its metadata), and raises
:class:`ConfigError` naming the key, what is allowed and what came in. The documented example is
``config/edge-app.example.yaml``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from edge_app.errors import EdgeAppError

log = logging.getLogger(__name__)


class ConfigError(EdgeAppError, ValueError):
    """The config file is missing, not YAML, or has keys or values not allowed (one a line)."""


Toggle = Literal["auto", "on", "off"]
T = TypeVar("T")


@dataclass(frozen=True)
class Limit:
    """A number field's range: ≥ ``low`` (> when ``low_open``), ≤ ``high``; None: unbounded."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False

    def problem(self, value: float) -> str | None:
        """What is wrong with ``value`` in the config's words (``must be > 0``), or None."""
        lo, hi = self.low, self.high
        if lo is not None and hi is not None and not self.low_open:
            return None if lo <= value <= hi else f"must be between {lo:g} and {hi:g}"
        if lo is not None and (value <= lo if self.low_open else value < lo):
            return f"must be > {lo:g}" if self.low_open else f"must be ≥ {lo:g}"
        if hi is not None and value > hi:
            return f"must be ≤ {hi:g}"
        return None


_LIMIT = "limit"  # the field-metadata key of a Limit


def limited(default: T, limit: Limit) -> T:
    """A dataclass field with ``default`` whose value must satisfy ``limit``."""
    return field(default=default, metadata={_LIMIT: limit})


def positive(default: T) -> T:
    """> 0 (counts, rates, sizes, durations that cannot be zero)."""
    return limited(default, Limit(low=0, low_open=True))


def non_negative(default: T) -> T:
    """≥ 0 (delays and durations that may be zero)."""
    return limited(default, Limit(low=0))


def unit(default: T) -> T:
    """Between 0 and 1 (scores, confidences)."""
    return limited(default, Limit(low=0, high=1))


def tcp_port(default: T) -> T:
    """A TCP port, 1-65535."""
    return limited(default, Limit(low=1, high=65535))


@dataclass(frozen=True)
class SourceConfig:
    uri: str = "replay:"  # "replay:" alone = the shipped sample
    realtime: bool = False
    loop: bool = False
    # replay with realtime: playback rate (2 = twice the recorded pace)
    speed: float = positive(1.0)
    queue_size: int = positive(4)
    depth_registered: Toggle = "auto"  # openni2: is depth registered to color (auto: it says)


@dataclass(frozen=True)
class ModelsConfig:
    recogniser: str = "recogniser_everyday"  # a name in models/manifest.json or a .npz path
    detector: str | None = None
    pose: str | None = None


@dataclass(frozen=True)
class ThreadsConfig:
    """Threads each library's pool may run, checked together against the cores by
    :func:`thread_budget` (a pool of n adds n - 1 to the loop's four computing threads)."""

    cores: int | None = positive(None)  # CPU cores the process may keep busy (None: its CPUs)
    pose: int = positive(1)  # ONNX Runtime intra-op threads of the pose model
    detector: int = positive(1)  # ONNX Runtime intra-op threads of the object detector
    blas: int = positive(1)  # OpenBLAS threads (threadpoolctl) of recognition's searches
    opencv: int = positive(1)  # cv2.setNumThreads (resize, warp, colour conversion, decode)


@dataclass(frozen=True)
class TrackingConfig:
    enabled: Toggle = "auto"  # auto: only when the source delivers no skeletons
    threads: int | None = positive(None)  # older name of threads.pose (still read)
    # reuse the keypoints while the image is still: grey levels a cell may change by (0: never)
    still_change: float = non_negative(3.0)
    still_max_age_s: float = positive(0.5)


@dataclass(frozen=True)
class DetectionConfig:
    enabled: Toggle = "auto"
    rate_hz: float = positive(10.0)
    classes: tuple[str, ...] = ("cup", "bottle", "wine glass", "bowl", "refrigerator")
    min_score: float = unit(0.4)
    threads: int | None = positive(None)  # older name of threads.detector (still read)
    regions: Literal["hands", "full"] = "hands"  # crops around the hands (small held objects)
    hand_min_score: float = unit(0.15)  # threshold inside a hand crop: the hand is a strong prior
    # network input side for the ~100-200 px hand crops (a multiple of 32; None: the model's 416)
    hand_input_px: int | None = positive(256)
    # the rate while no wrist is within near_m of a detected object (None: always rate_hz)
    idle_rate_hz: float | None = positive(None)
    near_m: float = positive(0.3)


@dataclass(frozen=True)
class ContactConfig:
    enabled: Toggle = "auto"
    distance_m: float = positive(0.10)
    min_duration_s: float = non_negative(0.3)


@dataclass(frozen=True)
class DecodingConfig:
    # seconds after an action's decoded end before it is final (None: the model's own)
    lag_s: float | None = non_negative(None)


@dataclass(frozen=True)
class RecognitionConfig:
    # the spotter of object-free actions (auto: the model file's), with its settings block
    spotter: Literal["auto", "decoding"] = "auto"
    decoding: DecodingConfig = field(default_factory=DecodingConfig)
    # skeletons turned to a level camera's view with the calibration's camera attitude before
    # recognition ("calibration"; without a calibration file nothing is turned), or not ("off")
    level: Literal["calibration", "off"] = "calibration"
    blas_threads: int | None = positive(None)  # older name of threads.blas (still read)


# keys of retired spotters (refused), and flat keys moved into a spotter's block (still read)
_RETIRED_RECOGNITION = {"wait_s": "proposal", "proposal_stride_s": "proposal",
                        "voting": "voting", "stride_s": "voting", "min_confidence": "voting",
                        "min_votes": "voting"}
_MOVED_RECOGNITION = {"decoder_lag_s": ("decoding", "lag_s")}


def _migrate_recognition(obj: Any) -> Any:
    """``obj`` with the older flat recognition keys moved into their spotter's block (logged);
    a retired spotter's key or name is a :class:`ConfigError`."""
    sec = obj.get("recognition") if isinstance(obj, dict) else None
    if not isinstance(sec, dict):
        return obj
    sec = dict(sec)
    for key, spotter in _RETIRED_RECOGNITION.items():
        if key in sec:
            raise ConfigError(f"recognition.{key}: a setting of the {spotter} spotter, which "
                              "was retired (issue 24: the decoding spotter replaced it); "
                              "remove the key")
    if sec.get("spotter") in ("proposals", "windows", "voting"):
        raise ConfigError(f"recognition.spotter: {sec['spotter']!r} was retired (issue 24: "
                          "the decoding spotter replaced it); set 'auto' or 'decoding', or "
                          "remove the key")
    for old, (block, new) in _MOVED_RECOGNITION.items():
        if old not in sec:
            continue
        raw = sec.get(block)
        given: dict[str, Any] = raw if isinstance(raw, dict) else {}
        if new in given and given[new] != sec[old]:
            raise ConfigError(f"recognition.{old}: {sec[old]} and recognition.{block}.{new}: "
                              f"{given[new]} disagree; {old} is the older name: remove it")
        log.warning("recognition.%s is the older name of recognition.%s.%s; rename it",
                    old, block, new)
        sec[block] = {**given, new: sec.pop(old)}
    return {**obj, "recognition": sec}


@dataclass(frozen=True)
class JsonlConfig:
    path: str = "events.jsonl"  # "-" = stdout
    max_bytes: int = positive(50 * 2**20)
    keep: int = positive(5)


@dataclass(frozen=True)
class TlsConfig:
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    insecure: bool = False


@dataclass(frozen=True)
class MqttConfig:
    host: str = "localhost"
    port: int = tcp_port(1883)
    topic_prefix: str = "edge-app"
    # topics PREFIX/ROBOT/...; None: client_id if given, else the host name (events/mqtt.py)
    robot_id: str | None = None
    client_id: str | None = None  # None: edge-app-ROBOT (one per robot on a shared broker)
    username: str | None = None
    password: str | None = None
    password_file: str | None = None
    tls: TlsConfig | None = None
    keepalive_s: int = positive(30)
    outbox: str = "mqtt-outbox.sqlite"
    drain_timeout_s: float = positive(5.0)


TOPIC_LEVEL_BAD = re.compile(r"[/+#\x00]")


def _check_mqtt(m: MqttConfig | None) -> None:
    """Password vs password_file; ids usable as one topic level."""
    if m is None:
        return
    if m.password is not None and m.password_file is not None:
        raise ConfigError("events.mqtt: give either 'password' or 'password_file', not both")
    key = "robot_id" if m.robot_id is not None else "client_id"
    value = m.robot_id if m.robot_id is not None else m.client_id
    if value is not None and (not value or TOPIC_LEVEL_BAD.search(value)):
        raise ConfigError(f"events.mqtt.{key}: {value!r} cannot be one MQTT topic level (the "
                          "robot's id); use letters, digits, '-', '_', '.' (no '/', '+', '#')")


@dataclass(frozen=True)
class EventsConfig:
    console: bool = True
    jsonl: JsonlConfig | None = None
    mqtt: MqttConfig | None = None
    heartbeat_s: float = positive(30.0)


@dataclass(frozen=True)
class RuleConfig:
    name: str
    kind: Literal["counterpart", "absent", "trend"]
    # what the rule matches: an action label, or "<type>:<object>" e.g. "contact_start:fridge"
    match: str = ""
    then: str | None = None  # counterpart: the event that must follow
    within_s: float | None = positive(None)  # counterpart / absent: allowed time
    between: tuple[str, ...] | None = None  # absent: daily window ["HH:MM", "HH:MM"]
    measure: Literal["count", "duration"] = "count"  # trend
    factor: float = positive(1.5)  # trend: today vs mean of the previous days
    days: int = positive(7)  # trend: how many previous days


@dataclass(frozen=True)
class MonitorConfig:
    # rule state kept across restarts of a live source (null: none; a replay: --monitor-state)
    state_file: str | None = "monitor-state.json"
    rules: tuple[RuleConfig, ...] = ()


@dataclass(frozen=True)
class LiveConfig:
    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = tcp_port(8765)
    images: bool = False  # privacy: no camera images leave the process unless enabled


@dataclass(frozen=True)
class Config:
    source: SourceConfig = field(default_factory=SourceConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    calibration: str | None = None
    threads: ThreadsConfig = field(default_factory=ThreadsConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    recognition: RecognitionConfig = field(default_factory=RecognitionConfig)
    events: EventsConfig = field(default_factory=EventsConfig)
    monitor: MonitorConfig | None = None
    live: LiveConfig = field(default_factory=LiveConfig)


_HHMM = re.compile(r"^([01]\d|2[0-3]):[0-5]\d$")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        return f"a list of {_type_name(get_args(tp)[0])}"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {str: "a string", int: "an integer", float: "a number", bool: "true/false",
            type(None): "null"}.get(tp, str(tp))


class _Reported(ConfigError):
    """A mapping that cannot be built; its problems are already in the list."""


def _convert(value: Any, tp: Any, key: str, problems: list[str]) -> Any:
    """``value`` as type ``tp``; a wrong scalar raises, a mapping's problems go to ``problems``."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        real = [a for a in args if a is not type(None)]
        if len(real) == 1:
            return _convert(value, real[0], key, problems)
        for a in real:
            with contextlib.suppress(ConfigError):
                return _convert(value, a, key, [])
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        allowed = get_args(tp)
        if isinstance(value, bool) and "on" in allowed and "off" in allowed:
            value = "on" if value else "off"  # YAML 1.1 reads a bare on/off as true/false
        if value not in allowed:
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed values: "
                              f"{', '.join(repr(a) for a in allowed)}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        items = []
        for i, v in enumerate(value):
            try:
                items.append(_convert(v, get_args(tp)[0], f"{key}[{i}]", problems))
            except _Reported:
                continue
            except ConfigError as exc:
                problems.append(str(exc))
        return tuple(items)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key, problems)  # type: ignore[arg-type]
    return _scalar(value, tp, key)


# a scalar type -> what a value must be an instance of, and what the error says is expected
_SCALARS: dict[type, tuple[type | types.UnionType, str]] = {
    bool: (bool, "true or false"), int: (int, "an integer"), float: (int | float, "a number"),
    str: (str, "a string")}


def _scalar(value: Any, tp: type, key: str) -> Any:
    accepted, expected = _SCALARS[tp]
    wrong = not isinstance(value, accepted) or (tp is not bool and isinstance(value, bool))
    if wrong:
        raise ConfigError(f"{key}: expected {expected}, got {value!r}")
    if tp is not float:
        return value
    try:
        number = float(value)
    except OverflowError:  # an integer too big for a float
        number = math.inf
    if not math.isfinite(number):  # YAML's .nan / .inf
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    return number


def _build(cls: type[Any], obj: Any, prefix: str, problems: list[str]) -> Any:
    """``cls`` from the mapping ``obj``; bad keys go to ``problems``, defaults kept."""
    where = prefix or "the top level"
    if obj is None:
        obj = {}
    if not isinstance(obj, dict):
        raise ConfigError(f"{where}: expected a mapping, got {obj!r}")
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in obj:
        if k not in names:
            key = f"{prefix}.{k}" if prefix else str(k)
            problems.append(f"{key}: unknown key; allowed keys in {where}: {', '.join(names)}")
    kwargs = {}
    complete = True
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if f.name not in obj:
            if required:
                problems.append(f"{key}: required key is missing")
                complete = False
            continue
        try:
            value = _convert(obj[f.name], hints[f.name], key, problems)
        except _Reported:
            complete = complete and not required
            continue
        except ConfigError as exc:
            problems.append(str(exc))
            complete = complete and not required
            continue
        limit: Limit | None = f.metadata.get(_LIMIT)
        problem = limit.problem(value) if limit is not None and value is not None else None
        if problem is not None:
            problems.append(f"{key}: {problem}, got {value!r}")
            complete = complete and not required
            continue
        kwargs[f.name] = value
    if not complete:
        raise _Reported(where)
    return cls(**kwargs)


def _file_positions(obj: Any) -> list[int]:
    """The file's monitor.rules position of each rule that could be built."""
    monitor = obj.get("monitor") if isinstance(obj, dict) else None
    raw = monitor.get("rules") if isinstance(monitor, dict) else None
    out = []
    for i, r in enumerate(raw if isinstance(raw, list) else []):
        with contextlib.suppress(ConfigError):
            _build(RuleConfig, r, "", [])
            out.append(i)
    return out


def _rule_problems(cfg: Config, positions: list[int]) -> list[str]:
    if cfg.monitor is None:
        return []
    out: list[str] = []
    seen: set[str] = set()
    for i, r in zip(positions, cfg.monitor.rules, strict=True):
        key = f"monitor.rules[{i}]"
        if r.name in seen:
            out.append(f"{key}.name: rule name {r.name!r} is used twice")
        seen.add(r.name)
        if not r.match:
            out.append(f"{key}.match: required (an action label or 'TYPE:OBJECT')")
        if r.kind == "counterpart" and (r.then is None or r.within_s is None):
            out.append(f"{key}: kind 'counterpart' needs 'then' and 'within_s'")
        if r.kind == "absent" and r.within_s is None:
            out.append(f"{key}.within_s: kind 'absent' needs 'within_s' (seconds)")
        if r.between is not None and (len(r.between) != 2 or
                                      not all(_HHMM.match(t) for t in r.between)):
            out.append(f"{key}.between: expected two times ['HH:MM', 'HH:MM'], "
                       f"got {list(r.between)!r}")
    return out


# (section, key) of before the threads section -> its threads key
_OLD_THREAD_KEYS = (("tracking", "threads", "pose"), ("detection", "threads", "detector"),
                    ("recognition", "blas_threads", "blas"))
# the loop's own threads that compute: capture, processing (tracking), detection, recognition
LOOP_THREADS = 4


def old_thread_keys(cfg: Config) -> list[str]:
    """The older thread keys ``cfg`` sets, e.g. ``['tracking.threads -> threads.pose']``."""
    return [f"{sec}.{key} -> threads.{new}" for sec, key, new in _OLD_THREAD_KEYS
            if getattr(getattr(cfg, sec), key) is not None]


def _migrate_threads(cfg: Config, obj: Any) -> Config:
    """``cfg`` with the older thread keys set as their ``threads.`` key (two values: an error)."""
    raw = obj.get("threads") if isinstance(obj, dict) else None
    given = raw if isinstance(raw, dict) else {}
    t = cfg.threads
    for sec, key, new in _OLD_THREAD_KEYS:
        old = getattr(getattr(cfg, sec), key)
        if old is None:
            continue
        if new in given and given[new] != old:
            raise ConfigError(f"{sec}.{key}: {old} and threads.{new}: {given[new]} disagree; "
                              f"{sec}.{key} is the older name of threads.{new}: remove it")
        t = dataclasses.replace(t, **{new: old})
    return dataclasses.replace(cfg, threads=t)


def available_cores() -> int:
    """CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def thread_budget(t: ThreadsConfig) -> ThreadsConfig:
    """``t`` with ``cores`` resolved, checked: no pool over the cores, the pools' extra threads
    within ``cores - LOOP_THREADS`` (none on the robot's two cores)."""
    cores = t.cores if t.cores is not None else available_cores()
    pools = {"pose": t.pose, "detector": t.detector, "blas": t.blas, "opencv": t.opencv}
    for name, n in pools.items():
        if n > cores:
            raise ConfigError(f"threads.{name}: {n} threads on {cores} cores; at most "
                              f"threads.cores ({cores})")
    extra = sum(n - 1 for n in pools.values())
    room = max(0, cores - LOOP_THREADS)
    if extra > room:
        more = ", ".join(f"{k} {v}" for k, v in pools.items() if v > 1)
        raise ConfigError(
            f"threads: {more} add {extra} pool threads to the loop's {LOOP_THREADS} (capture, "
            f"processing, detection, recognition) on {cores} cores, room for {room}; lower "
            "them (1 each fits any machine) or raise threads.cores")
    return dataclasses.replace(t, cores=cores)


def validate(obj: Any) -> tuple[Config, list[str]]:
    """The config in the parsed YAML ``obj`` and every problem in it, one line each."""
    problems: list[str] = []
    try:
        obj = _migrate_recognition(obj)
    except ConfigError as exc:
        problems.append(str(exc))
    try:
        cfg: Config = _build(Config, obj, "", problems)
    except _Reported:
        return Config(), problems
    except ConfigError as exc:  # the document is not a mapping
        return Config(), [str(exc)]
    try:
        cfg = _migrate_threads(cfg, obj)
        thread_budget(cfg.threads)
    except ConfigError as exc:
        problems.append(str(exc))
    problems += _rule_problems(cfg, _file_positions(obj))
    try:
        _check_mqtt(cfg.events.mqtt)
    except ConfigError as exc:
        problems.append(str(exc))
    return cfg, problems


def from_dict(obj: Any) -> Config:
    """The config in ``obj``; ConfigError listing every problem, one per line."""
    cfg, problems = validate(obj)
    if problems:
        raise ConfigError("\n".join(problems))
    return cfg


def read(path: str | Path) -> Any:
    """The parsed YAML document of ``path``; ConfigError when it cannot be read or parsed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config file {p} cannot be read ({exc.strerror or exc}); copy "
                          "config/edge-app.example.yaml and edit it") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {p} is not UTF-8 text (byte {exc.start} is "
                          f"{exc.object[exc.start]:#04x}); save it as UTF-8 (YAML config files "
                          "are UTF-8, see config/edge-app.example.yaml)") from None
    try:
        obj = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    return obj


def load(path: str | Path) -> Config:
    """Read and validate ``path``; a ConfigError names the file and key of each problem."""
    cfg, problems = validate(read(path))
    if problems:
        raise ConfigError("\n".join(f"{path}: {p}" for p in problems))
    return cfg
