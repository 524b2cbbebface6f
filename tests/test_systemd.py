"""Deployment: the unit passes ``systemd-analyze verify``; the notify protocol against a real
AF_UNIX datagram socket; SIGTERM to a running realtime replay flushes every event and exits 0;
the install script lays out its files."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edge_app.data import sample_capture
from edge_app.notify import Notifier

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "edge-app.service"
EDGE_APP = [sys.executable, "-m", "edge_app.cli"]


def _unit_keys() -> dict[str, list[str]]:
    keys: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            keys.setdefault(k.strip(), []).append(v.strip())
    return keys


def test_unit_declares_notify_watchdog_restart_and_unprivileged_user() -> None:
    k = _unit_keys()
    assert k["Type"] == ["notify"] and k["Restart"] == ["on-failure"]
    assert int(k["WatchdogSec"][0]) > 0
    assert k["User"] == ["edge-app"] and "root" not in k["User"]
    assert set(k["SupplementaryGroups"][0].split()) == {"video", "plugdev"}
    assert k["StateDirectory"] == ["edge-app"] and k["LogsDirectory"] == ["edge-app"]


INSTALL = ["sh", str(ROOT / "systemd" / "install.sh")]
VENV = Path(sys.prefix)  # this interpreter's environment, with edge-app and its extras
NEEDS_VENV = pytest.mark.skipif(not (VENV / "bin" / "edge-app").exists(),
                                reason="the tests do not run in a venv with edge-app installed")
NEEDS_ANALYZE = pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                                   reason="systemd-analyze not installed (apt-get install systemd)")


def _rooted(text: str, root: Path) -> str:
    """The unit with the documented install layout's paths moved under ``root``."""
    for path in ("/opt/edge-app", "/etc/edge-app", "/var/lib/edge-app"):
        text = text.replace(path, f"{root}{path}")
    return text


def _install(root: Path, source: str) -> str:
    """This checkout's install script under ``root`` with the tests' venv as the venv."""
    r = subprocess.run([*INSTALL, "--root", str(root), "--venv", str(VENV), "--source", source],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A fresh install under a temporary root, its source the shipped sample (``replay:``)."""
    root = tmp_path_factory.mktemp("root")
    return root, _install(root, "replay:")


@NEEDS_VENV
def test_install_writes_the_source_picks_its_extra_and_checks_the_config(
        tmp_path: Path) -> None:
    """The dummy OpenNI2 camera (Debian's libopenni2-0): the [openni2] extra, and config check
    (run by the script) loads the OpenNI2 library and finds the device."""
    out = _install(tmp_path, "openni2:dummy")
    from edge_app import config

    cfg = config.load(tmp_path / "etc/edge-app/config.yaml")
    assert cfg.source.uri == "openni2:dummy" and cfg.events.console is False
    assert "source openni2:dummy needs the pip extra [openni2]" in out
    assert f"{tmp_path}/etc/edge-app/config.yaml: ok (source openni2:dummy" in out
    assert (tmp_path / "opt/edge-app/venv/bin/edge-app").exists()
    assert (tmp_path / "etc/systemd/system/edge-app.service").read_text() == UNIT.read_text()


@NEEDS_VENV
@NEEDS_ANALYZE
def test_unit_passes_systemd_analyze_verify_in_the_install_layout(
        installed: tuple[Path, str], tmp_path: Path) -> None:
    root, _ = installed
    unit = tmp_path / "edge-app.service"
    unit.write_text(_rooted((root / "etc/systemd/system/edge-app.service").read_text(), root))
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "edge-app.service" not in r.stderr, r.stderr


@NEEDS_VENV
def test_the_installed_service_command_starts(installed: tuple[Path, str]) -> None:
    """The unit's ExecStart, in its WorkingDirectory, with the installed config: frames flow,
    and every file it writes stays in the working folder."""
    root, _ = installed
    keys = _unit_keys()
    cmd = shlex.split(_rooted(keys["ExecStart"][0], root))
    work = Path(_rooted(keys["WorkingDirectory"][0], root))
    stats = work / "stats.json"
    r = subprocess.run([*cmd, "--frames", "5", "--stats", str(stats)], cwd=work,
                       capture_output=True, text=True, timeout=120,
                       env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"})
    assert r.returncode == 0, r.stderr
    assert json.loads(stats.read_text())["frames"] == 5
    assert {p.name for p in work.iterdir()} >= {"events.jsonl", "mqtt-outbox.sqlite"}
    assert "created folder" not in r.stderr  # every file it wrote is in its working folder


def test_readme_service_command_is_the_units() -> None:
    exec_start = _unit_keys()["ExecStart"][0]
    readme = (ROOT / "README.md").read_text()
    assert f"{exec_start}   # what systemd runs" in readme


def test_install_needs_a_source_before_it_installs_anything(tmp_path: Path) -> None:
    r = subprocess.run([*INSTALL, "--root", str(tmp_path)], capture_output=True, text=True,
                       timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "pass --source URI" in r.stderr
    assert not (tmp_path / "opt").exists()
    r = subprocess.run([*INSTALL, "--root", str(tmp_path), "--source", "usb:"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "'usb:' is none of oak:, openni2:" in r.stderr


def test_install_script_lays_out_unit_config_and_udev_rules(tmp_path: Path) -> None:
    r = subprocess.run([*INSTALL, "--root", str(tmp_path), "--source", "oak:"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "needs the pip extra [oak]" in r.stdout
    assert (tmp_path / "etc/systemd/system/edge-app.service").read_text() == UNIT.read_text()
    cfg = tmp_path / "etc/edge-app/config.yaml"
    from edge_app import config

    assert config.load(cfg).source.uri == "oak:"
    rules = ROOT / "systemd" / "99-edge-app-cameras.rules"
    assert (tmp_path / "etc/udev/rules.d/99-edge-app-cameras.rules").exists() == rules.exists()
    # a second run keeps the edited config
    cfg.write_text("source: {uri: 'openni2:'}\n")
    subprocess.run([*INSTALL, "--root", str(tmp_path), "--source", "oak:"],
                   capture_output=True, text=True, timeout=60, check=True)
    assert "openni2" in cfg.read_text()


@NEEDS_VENV
def test_install_reads_the_source_of_an_existing_config(tmp_path: Path) -> None:
    cfg = tmp_path / "etc/edge-app/config.yaml"
    cfg.parent.mkdir(parents=True)
    cfg.write_text("source: {uri: 'oak:'}\nevents: {console: false}\n")
    r = subprocess.run([*INSTALL, "--root", str(tmp_path), "--venv", str(VENV)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "source oak: needs the pip extra [oak]" in r.stdout


def _fast_config(tmp_path: Path, speed: float = 3.0) -> Path:
    cfg = tmp_path / "fast.yaml"
    cfg.write_text(f"source: {{speed: {speed}}}\nevents: {{heartbeat_s: 1.0}}\n")
    return cfg


def _start(args: list[str], env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(EDGE_APP + args, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})


def test_notify_protocol_over_a_real_datagram_socket(tmp_path: Path) -> None:
    path = tmp_path / "notify.sock"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(str(path))
    server.settimeout(20)
    proc = _start(["--replay", "--realtime", "--config", str(_fast_config(tmp_path))],
                  env={"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "400000"})
    try:
        got: list[str] = []
        t_ready = None
        after_ready = 0
        while after_ready < 5:  # the loop keeps pinging after READY
            msg = server.recv(4096).decode()
            got.append(msg)
            if msg.startswith("READY=1"):
                t_ready = time.monotonic()
            elif t_ready is not None and msg == "WATCHDOG=1":
                after_ready += 1
        others = [m for m in got if m != "WATCHDOG=1"]
        assert others[0].startswith("READY=1")  # sent once the first frame went through
        proc.send_signal(signal.SIGTERM)
        while "STOPPING=1" not in got:
            got.append(server.recv(4096).decode())
        _out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        server.close()
    assert proc.returncode == 0, err
    assert "STATUS=processing replay:" in others[0]


def test_notifier_abstract_socket_and_no_socket() -> None:
    name = f"edge-app-test-{os.getpid()}"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind("\0" + name)
    server.settimeout(2)
    try:
        n = Notifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "1000000",
                      "WATCHDOG_PID": str(os.getpid())})
        assert n.watchdog_interval_s == 0.5
        n.ready("up")
        n.watchdog()
        n.watchdog()  # rate-limited: not sent again within half the interval
        n.stopping()
        msgs = [server.recv(100).decode() for _ in range(3)]
        assert msgs == ["READY=1\nSTATUS=up", "WATCHDOG=1", "STOPPING=1"]
        n.close()
    finally:
        server.close()
    quiet = Notifier({})
    assert not quiet.enabled and quiet.notify("READY=1") is False
    other_pid = Notifier({"NOTIFY_SOCKET": "/nonexistent", "WATCHDOG_USEC": "1000000",
                          "WATCHDOG_PID": "1"})
    assert other_pid.watchdog_interval_s is None  # the watchdog is meant for another process
    assert other_pid.notify("READY=1") is False and other_pid.errors == 1  # never fatal


def test_sigterm_to_a_realtime_replay_flushes_every_event_and_exits_0(tmp_path: Path) -> None:
    events = tmp_path / "f.jsonl"
    proc = _start(["--replay", str(sample_capture()), "--realtime", "--events", str(events)])
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # until frames flow and the first heartbeat... or 8 s
            time.sleep(0.5)
            if events.exists() and time.monotonic() > deadline - 22:
                break
        proc.send_signal(signal.SIGTERM)
        t = time.monotonic()
        out, err = proc.communicate(timeout=10)
        stop_s = time.monotonic() - t
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert stop_s < 5
    lines = events.read_text().splitlines()
    evs = [json.loads(x) for x in lines]  # every line complete
    assert evs and evs[-1]["type"] == "heartbeat" and evs[-1]["data"]["sensor"] == "stopped"
    printed = [ln for ln in out.splitlines() if ln.startswith("  ") and "(confidence" in ln]
    assert len(printed) == sum(e["type"] == "action" for e in evs)
    assert len({e["id"] for e in evs}) == len(evs)
