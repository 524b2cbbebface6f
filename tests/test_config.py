"""Config validation: the documented example passes; bad keys and values are named with what is
allowed; ``edge-app config check``; the service refuses to start on a bad config."""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import typing
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from edge_app import config
from edge_app.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "edge-app.example.yaml"
Cli = Callable[[Sequence[str]], int]


def test_documented_example_is_valid_and_covers_every_section() -> None:
    cfg = config.load(EXAMPLE)
    assert cfg.events.mqtt is not None and cfg.events.mqtt.port == 1883
    assert cfg.monitor is not None and {r.kind for r in cfg.monitor.rules} == {
        "counterpart", "absent", "trend"}
    assert cfg.live.host == "127.0.0.1" and cfg.live.images is False
    assert cfg.detection.rate_hz == 10.0


def test_empty_file_gives_defaults(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("")
    assert config.load(p) == config.Config()


@pytest.mark.parametrize(("text", "message"), [
    ("sorce: {}", r"sorce: unknown key; allowed keys in the top level: source, models"),
    ("source: {uri: 3}", r"source.uri: expected a string, got 3"),
    ("source: {queue_size: 0}", r"source.queue_size: must be > 0, got 0"),
    ("recognition: {blas_threads: 0}", r"recognition.blas_threads: must be > 0, got 0"),
    ("recognition: {decoding: {lag_s: -1}}", r"recognition.decoding.lag_s: must be ≥ 0, got -1"),
    ("recognition: {wait_s: 1}", r"recognition.wait_s: a setting of the proposal spotter, "
                                 r"which was retired"),
    ("recognition: {spotter: windows}", r"recognition.spotter: 'windows' was retired"),
    ("recognition: {spotter: voting}", r"recognition.spotter: 'voting' was retired \(issue 24: "
                                       r"the decoding spotter replaced it\); set 'auto' or "
                                       r"'decoding', or remove the key"),
    ("recognition: {voting: {stride_s: 0.25}}", r"recognition.voting: a setting of the voting "
                                                r"spotter, which was retired.*remove the key"),
    ("recognition: {stride_s: 0.5}", r"recognition.stride_s: a setting of the voting spotter"),
    ("recognition: {min_confidence: 0.3}", r"recognition.min_confidence: a setting of the "
                                           r"voting spotter"),
    ("recognition: {min_votes: 2}", r"recognition.min_votes: a setting of the voting spotter"),
    ("tracking: {enabled: maybe}", r"tracking.enabled: 'maybe' is not allowed; allowed values: "
                                   r"'auto', 'on', 'off'"),
    ("detection: {min_score: 2}", r"detection.min_score: must be between 0 and 1"),
    ("events: {mqtt: {port: x}}", r"events.mqtt.port: expected an integer, got 'x'"),
    ("events: {mqtt: {tls: {ca: f}}}", r"events.mqtt.tls.ca: unknown key; allowed keys in "
                                       r"events.mqtt.tls: ca_file"),
    ("monitor: {rules: [{kind: absent, match: drink}]}", r"monitor.rules\[0\].name: required"),
    ("monitor: {rules: [{name: a, kind: often, match: x}]}",
     r"monitor.rules\[0\].kind: 'often' is not allowed; allowed values: 'counterpart', 'absent'"),
    ("monitor: {rules: [{name: a, kind: absent, match: x}]}",
     r"monitor.rules\[0\].within_s: kind 'absent' needs 'within_s'"),
    ("monitor: {rules: [{name: a, kind: absent, match: x, within_s: 5, between: ['9', '12']}]}",
     r"monitor.rules\[0\].between: expected two times \['HH:MM', 'HH:MM'\]"),
    ("live: {images: yes please}", r"live.images: expected true or false"),
    ("- a list", r"the top level: expected a mapping"),
])
def test_bad_values_name_the_key_and_what_is_allowed(tmp_path: Path, text: str,
                                                     message: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        config.load(p)
    assert str(p) in str(info.value)


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("source:\n  uri: [unclosed\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line \d"):
        config.load(p)
    with pytest.raises(ConfigError, match="cannot be read"):
        config.load(tmp_path / "missing.yaml")


def test_config_check_command(cli: Cli, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["config", "check", str(EXAMPLE)]) == 0
    assert ": ok (" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("events: {heartbeat_s: -1}\n")
    assert cli(["config", "check", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "events.heartbeat_s: must be > 0" in err


def test_service_refuses_to_start_on_a_bad_config(cli: Cli, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("models: {recogniser: 7}\n")
    assert cli(["--replay", "--config", str(bad)]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and "models.recogniser: expected a string" in captured.err
    # a model that does not exist: refused before any frame, one line naming it
    missing = tmp_path / "m.yaml"
    missing.write_text("models: {recogniser: nope}\n")
    assert cli(["run", "--source", "replay:", "--config", str(missing)]) == 1
    assert "no model 'nope'" in capsys.readouterr().err
    on = tmp_path / "on.yaml"
    on.write_text("contact: {enabled: 'on'}\n")
    rc = cli(["run", "--source", "replay:", "--frames", "5", "--config", str(on)])
    err = capsys.readouterr().err
    if rc == 1:  # until edge_app.contact exists, asking for it explicitly refuses to start
        assert "contact.enabled: 'on' but" in err


# --- every number finite, every range declared on its field ------------------------------------

def _number_fields() -> list[tuple[str, type, str, type]]:
    """(key prefix, section, field, int or float) of every number field of the sections
    (the monitor rules aside: a list, tested below)."""
    out: list[tuple[str, type, str, type]] = []

    def walk(cls: type, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            for a in typing.get_args(hints[f.name]) or (hints[f.name],):
                if isinstance(a, type) and dataclasses.is_dataclass(a):
                    walk(a, f"{prefix}{f.name}.")
                elif a in (int, float):
                    out.append((prefix, cls, f.name, a))
    walk(config.Config, "")
    return [x for x in out if not x[0].startswith("monitor.")]


NUMBER_FIELDS = _number_fields()


def _nested(prefix: str, name: str, value: object) -> object:
    obj: object = {name: value}
    for part in reversed(prefix.rstrip(".").split(".")) if prefix else []:
        obj = {part: obj}
    return obj


@pytest.mark.parametrize(("prefix", "section", "name", "tp"), NUMBER_FIELDS,
                         ids=[p + n for p, _, n, _ in NUMBER_FIELDS])
def test_every_number_is_finite_and_in_range(prefix: str, section: type, name: str,
                                             tp: type) -> None:
    key = prefix + name
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ConfigError, match=re.escape(f"{key}: ")) as info:
            config.from_dict(_nested(prefix, name, bad))
        assert "finite" in str(info.value) or "expected an integer" in str(info.value)
    field_ = next(f for f in dataclasses.fields(section) if f.name == name)
    assert "limit" in field_.metadata, f"{key} declares no range"
    limit = field_.metadata["limit"]
    with pytest.raises(ConfigError, match=re.escape(f"{key}: must be")):  # below its range
        config.from_dict(_nested(prefix, name, tp(limit.low) - 1))
    assert len(NUMBER_FIELDS) >= 20


def test_rule_numbers_are_finite_and_positive() -> None:
    for bad, message in ((math.nan, "must be a finite number, got nan"),
                         (math.inf, "must be a finite number, got inf"),
                         (0, "must be > 0, got 0")):
        with pytest.raises(ConfigError, match=re.escape(f"monitor.rules[0].within_s: {message}")):
            config.from_dict({"monitor": {"rules": [{"name": "a", "kind": "absent",
                                                     "match": "drink", "within_s": bad}]}})
    with pytest.raises(ConfigError, match=re.escape("monitor.rules[0].days: must be > 0")):
        config.from_dict({"monitor": {"rules": [{"name": "a", "kind": "trend", "match": "drink",
                                                 "days": 0}]}})


@pytest.mark.parametrize(("port", "ok"), [(1, True), (65535, True), (0, False), (65536, False),
                                          (99999, False)])
def test_ports_are_1_to_65535(port: int, ok: bool) -> None:
    for section in ({"events": {"mqtt": {"port": port}}}, {"live": {"port": port}}):
        if ok:
            config.from_dict(section)
        else:
            with pytest.raises(ConfigError, match=f"port: must be between 1 and 65535, got {port}"):
                config.from_dict(section)


# --- bad configs through the CLI: one line, exit 1 -------------------------------------------

def _one_line_error(cli: Cli, argv: list[str], capsys: pytest.CaptureFixture[str],
                    *needles: str) -> str:
    assert cli(argv) == 1, argv
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and err.startswith("edge-app: error: "), err
    assert "Traceback" not in err and captured.out == ""
    for n in needles:
        assert n in err, (n, err)
    return err


def _write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_nan_wait_passes_neither_check_nor_run(cli: Cli, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "recognition: {decoding: {lag_s: .nan}}\n")
    msg = "recognition.decoding.lag_s: must be a finite number, got nan"
    _one_line_error(cli, ["config", "check", str(p)], capsys, str(p), msg)
    _one_line_error(cli, ["run", "--source", "replay:", "--frames", "2", "--config", str(p)],
                    capsys, msg)


def test_mqtt_port_out_of_range(cli: Cli, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "events: {mqtt: {port: 99999}}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys,
                    "events.mqtt.port: must be between 1 and 65535, got 99999")


def test_config_that_is_not_utf8_is_one_line(cli: Cli, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "latin1.yaml"
    p.write_bytes("source:\n  uri: \"café\"\n".encode("latin-1"))
    for argv in (["config", "check", str(p)],
                 ["run", "--source", "replay:", "--frames", "2", "--config", str(p)],
                 ["--replay", "--config", str(p)]):
        _one_line_error(cli, argv, capsys, str(p), "not UTF-8", "byte 19 is 0xe9")


def test_missing_or_broken_recogniser_is_refused(cli: Cli, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    missing = _write(tmp_path, f"models: {{recogniser: {tmp_path / 'gone.npz'}}}\n")
    _one_line_error(cli, ["config", "check", str(missing)], capsys, str(missing), "gone.npz",
                    "does not exist")
    unknown = _write(tmp_path, "models: {recogniser: nope}\n", "u.yaml")
    _one_line_error(cli, ["config", "check", str(unknown)], capsys, "models.recogniser",
                    "no model 'nope'")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a model")
    broken = _write(tmp_path, f"models: {{recogniser: {junk}}}\n", "b.yaml")
    _one_line_error(cli, ["config", "check", str(broken)], capsys, "models.recogniser",
                    "is not an edge-app model file")


def _calibration_file(tmp_path: Path) -> Path:
    from calibration import Calibration, TaggedObject, Zone, save
    from drivers.types import Intrinsics

    cal = Calibration(device_serial="OAK-1", intrinsics=Intrinsics(
        fx=530.0, fy=528.0, cx=320.0, cy=240.0, width=640, height=480),
        T_base_camera=np.eye(4), zones=(Zone("cupboard_high", (1.0, 0.0, 1.5),
                                             (1.5, 0.5, 2.0)),),
        tagged_objects=(TaggedObject(7, "pill_box", 0.04),),
        quality={"reprojection_rms_px": 0.2, "plane_rms_m": 0.003, "inlier_ratio": 0.9},
        created="2026-12-12T19:40:00+00:00", tool_version="edge-calibrate 0.1.0")
    return save(cal, tmp_path / "OAK-1.json")


def test_calibration_file_must_exist_and_load(cli: Cli, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    missing = _write(tmp_path, f"calibration: {tmp_path / 'none.json'}\n")
    _one_line_error(cli, ["config", "check", str(missing)], capsys, "calibration:",
                    "no such calibration file", "edge-calibrate")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    broken = _write(tmp_path, f"calibration: {bad}\n", "b.yaml")
    _one_line_error(cli, ["config", "check", str(broken)], capsys, "calibration:", "not valid JSON")
    good = _write(tmp_path, f"calibration: {_calibration_file(tmp_path)}\n", "g.yaml")
    assert cli(["config", "check", str(good)]) == 0
    assert ": ok (" in capsys.readouterr().out


def test_mqtt_password_and_tls_files_must_be_readable(cli: Cli, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    gone = tmp_path / "gone.txt"
    p = _write(tmp_path, f"events: {{mqtt: {{username: u, password_file: {gone}}}}}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "events.mqtt.password_file",
                    str(gone), "cannot be read")
    latin = tmp_path / "latin.txt"
    latin.write_bytes("sécret".encode("latin-1"))
    p = _write(tmp_path, f"events: {{mqtt: {{username: u, password_file: {latin}}}}}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "events.mqtt.password_file",
                    "not UTF-8")
    good = tmp_path / "pw.txt"
    good.write_text("secret\n")
    p = _write(tmp_path, f"events: {{mqtt: {{username: u, password_file: {good}}}}}\n")
    assert cli(["config", "check", str(p)]) == 0
    capsys.readouterr()
    p = _write(tmp_path, f"events: {{mqtt: {{tls: {{ca_file: {gone}}}}}}}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "events.mqtt.tls.ca_file",
                    "cannot be read")


def test_detection_classes_must_be_the_detectors(cli: Cli, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, "detection: {classes: [cup, unicorn]}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "detection.classes: 'unicorn'",
                    "nanodet", "refrigerator")
    p = _write(tmp_path, "models: {detector: teapot_net}\n", "d.yaml")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "models.detector",
                    "no model 'teapot_net'")
    p = _write(tmp_path, "detection: {enabled: 'off', classes: [unicorn]}\n", "off.yaml")
    assert cli(["config", "check", str(p)]) == 0  # run never loads a detector that is off
    capsys.readouterr()


def _rules(*rules: str, extra: str = "") -> str:
    return extra + "monitor:\n  rules:\n" + "".join(f"    - {r}\n" for r in rules)


ABSENT = "{name: r%d, kind: absent, within_s: 60, match: %s}"


@pytest.mark.parametrize(("text", "message"), [
    (_rules(ABSENT % (0, "drink"), ABSENT % (1, "take_pill")),
     "monitor.rules[1].match: 'take_pill' is not an action of the model recogniser_everyday "
     "(its actions: bend, carry"),
    (_rules("{name: c, kind: counterpart, within_s: 60, match: 'contact_start:refrigerator', "
            "then: 'contact_end:cupboard'}"),
     "monitor.rules[0].then: 'contact_end:cupboard': 'cupboard' is not an object of a contact"),
    (_rules(ABSENT % (0, "'contact_start:pill_box'")),
     "'pill_box' is not an object of a contact (actions: bend"),
    (_rules(ABSENT % (0, "'contact_start:refrigerator'"), extra="contact: {enabled: 'off'}\n"),
     "contact objects: none"),
    (_rules(ABSENT % (0, "'object_seen:refrigerator'"), extra="detection: {enabled: 'off'}\n"),
     "'refrigerator' is not a class the detector reports (detection.classes: none)"),
    (_rules(ABSENT % (0, "'object_seen:laptop'")), "add it to detection.classes"),
    (_rules(ABSENT % (0, "'alert:nope'")), "no rule is named 'nope' (rules: r0)"),
    (_rules(ABSENT % (0, "'heartbeat:x'")), "'heartbeat' is not an event type a rule can match"),
    (_rules(ABSENT % (0, "'opened:fridge'")), "'opened' is not an event type"),
])
def test_rules_on_labels_the_app_cannot_produce_are_refused(
        cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
        message: str) -> None:
    p = _write(tmp_path, text)
    _one_line_error(cli, ["config", "check", str(p)], capsys, str(p), message)


def test_rules_on_labels_the_app_produces_pass(cli: Cli, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cal = _calibration_file(tmp_path)
    text = _rules(ABSENT % (0, "drink"), ABSENT % (1, "'contact_start:refrigerator'"),
                  ABSENT % (2, "'contact_end:pill_box'"), ABSENT % (3, "'object_seen:cup'"),
                  ABSENT % (4, "'action:cupboard_high'"), ABSENT % (5, "'alert:r0'"),
                  ABSENT % (6, "'action:drink'"), extra=f"calibration: {cal}\n")
    assert cli(["config", "check", str(_write(tmp_path, text))]) == 0
    assert "7 monitor rules" in capsys.readouterr().out


# --- issue 28: a config that says what it means -------------------------------------------------

def test_bare_on_and_off_are_the_tri_state_values(tmp_path: Path) -> None:
    """YAML 1.1 reads bare on/off as true/false: the auto|on|off options take them back."""
    p = _write(tmp_path, "tracking: {enabled: on}\ndetection: {enabled: off}\n"
                         "contact: {enabled: 'on'}\nsource: {depth_registered: off}\n"
                         "live: {images: on}\n")
    cfg = config.load(p)
    assert (cfg.tracking.enabled, cfg.detection.enabled, cfg.contact.enabled) == ("on", "off", "on")
    assert cfg.source.depth_registered == "off"
    assert cfg.live.images is True  # a true/false option stays a boolean
    with pytest.raises(ConfigError, match=r"tracking.enabled: 5 is not allowed"):
        config.from_dict({"tracking": {"enabled": 5}})


def test_every_problem_is_listed_not_only_the_first(tmp_path: Path) -> None:
    p = _write(tmp_path, "sorce: {}\nsource: {queue_size: 0, uri: 3}\n"
                         "monitor: {rules: [{kind: absent, match: drink}, "
                         "{name: b, kind: absent, match: drink}]}\n")
    with pytest.raises(ConfigError) as info:
        config.load(p)
    lines = str(info.value).splitlines()
    assert [ln.removeprefix(f"{p}: ").split(":")[0] for ln in lines] == [
        "sorce", "source.uri", "source.queue_size", "monitor.rules[0].name",
        "monitor.rules[1].within_s"]
    assert all(ln.startswith(f"{p}: ") for ln in lines)


def test_config_check_lists_every_problem_of_what_run_would_use(
        cli: Cli, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The source's backend (depthai not importable), the model, the calibration and a path
    that cannot be written: four problems, four lines, exit 1."""
    monkeypatch.setitem(sys.modules, "depthai", None)  # `import depthai` raises ImportError
    blocked = tmp_path / "file"
    blocked.write_text("")
    p = _write(tmp_path, f"source: {{uri: 'oak:'}}\nmodels: {{recogniser: nope}}\n"
                         f"calibration: {tmp_path / 'none.json'}\n"
                         f"events: {{jsonl: {{path: {blocked / 'sub' / 'e.jsonl'}}}}}\n")
    assert cli(["config", "check", str(p)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 4 and all(ln.startswith(f"edge-app: error: {p}: ") for ln in err), err
    assert "source.uri: 'oak:': depthai is not installed" in err[0]
    assert "pip install edge-app[oak]" in err[0]
    assert "models.recogniser" in err[1] and "calibration:" in err[2]
    assert "events.jsonl.path" in err[3] and "cannot be created" in err[3]


def test_config_check_opens_a_replayed_capture(cli: Cli, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    p = _write(tmp_path, f"source: {{uri: 'replay:{tmp_path / 'gone.mcap'}'}}\n")
    _one_line_error(cli, ["config", "check", str(p)], capsys, "source.uri:", "gone.mcap")
    good = _write(tmp_path, "source: {uri: 'openni2:dummy'}\n", "d.yaml")
    assert cli(["config", "check", str(good)]) == 0  # Debian's libopenni2-0 with its dummy


def test_example_paths_are_the_defaults_and_relative_to_the_working_folder() -> None:
    cfg = config.load(EXAMPLE)
    assert cfg.events.jsonl is not None and cfg.events.mqtt is not None
    assert cfg.monitor is not None
    assert cfg.events.jsonl.path == config.JsonlConfig().path == "events.jsonl"
    assert cfg.events.mqtt.outbox == config.MqttConfig().outbox == "mqtt-outbox.sqlite"
    assert cfg.monitor.state_file == config.MonitorConfig().state_file == "monitor-state.json"
    text = EXAMPLE.read_text()
    header = text.split("\n\n", 1)[0]
    assert "Relative paths are taken from the working folder" in header
    assert "/var/lib/edge-app" not in text.split("\n\n", 1)[1].replace(
        "the service runs in /var/lib/edge-app", "")


def test_a_folder_made_for_a_file_is_logged(tmp_path: Path,
                                            caplog: pytest.LogCaptureFixture) -> None:
    from edge_app.events.jsonl import JsonlSink
    from edge_app.monitor.state import StateFile

    sink = JsonlSink(str(tmp_path / "logs" / "events.jsonl"))
    with caplog.at_level("INFO", logger="edge_app.files"):
        sink.open()
        sink.open()
        StateFile(tmp_path / "state" / "m.json").save({})
        StateFile(tmp_path / "state" / "m.json").save({})  # the folder exists now: no line
    sink.close()
    made = [r.getMessage() for r in caplog.records]
    assert made == [f"created folder {tmp_path / 'logs'} for the events file events.jsonl",
                    f"created folder {tmp_path / 'state'} for the monitor state m.json"]


def test_one_calibration_path_and_format_everywhere() -> None:
    from calibration import cli as calibrate

    path = calibrate.SERVICE_CALIBRATION
    assert path == "/etc/edge-app/calibration/{serial}.json"
    example = EXAMPLE.read_text()
    (line,) = [ln for ln in example.splitlines() if ln.startswith("calibration:")]
    assert path.replace("{serial}", "SERIAL") in line and f"--out {path}" in line
    assert "JSON" in line
    assert path in " ".join(calibrate._parser().format_help().split())


def test_auto_runs_the_spotter_the_model_file_carries(tmp_path: Path) -> None:
    """``recognition.spotter: auto`` (the default): decoding for the shipped model; a file
    without a spotter section (what voting ran on, retired) is refused with its rebuild."""
    from helpers import load_default_model

    from edge_app import modelfile
    from edge_app.errors import ModelFormatError
    from edge_app.recognition.nbnn import NBNNClassifier
    from edge_app.runtime.build import make_spotter
    from edge_app.spotting import DecodingSpotter

    rng = np.random.default_rng(0)
    segs = [rng.normal(size=(40 + 5 * i, 15, 3)).astype(np.float32) for i in range(6)]
    nb = NBNNClassifier(joint_set="canonical15", n_components=4).fit(
        segs, ["a", "b"] * 3, fps=30.0)
    bare = modelfile.load(modelfile.save(tmp_path / "v.npz", nb))
    with pytest.raises(ModelFormatError, match=r"^model v.npz: no spotter section.*rebuild it "
                                               r"with 'edge-app train DATASET\.\.\. --out "
                                               r"v.npz'$"):
        make_spotter(config.Config(), bare, "v.npz")
    shipped = load_default_model()
    assert isinstance(make_spotter(config.Config(), shipped), DecodingSpotter)
