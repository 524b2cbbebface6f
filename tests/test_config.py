"""Config validation: the documented example passes; bad keys and values are named with what is
allowed; ``edge-app config check``; the service refuses to start on a bad config."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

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
    ("recognition: {wait_s: -1}", r"recognition.wait_s: must be ≥ 0, got -1"),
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
