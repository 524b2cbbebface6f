"""The MQTT sink against a real mosquitto broker started here on a free loopback port: every
event arrives across a broker restart mid-run (at least once, deduplicable by id, in order),
events wait on disk across an app restart while the broker is down, a refused password degrades
with a health error, the last will marks the app offline."""

from __future__ import annotations

import getpass
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest

from edge_app.config import MqttConfig
from edge_app.events.mqtt import MqttSink
from edge_app.events.schema import Event

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
pytestmark = pytest.mark.skipif(not Path(MOSQUITTO).exists(),
                                reason="mosquitto not installed (apt-get install mosquitto)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Broker:
    """mosquitto on 127.0.0.1:port with persistence in ``folder``; restartable. ``conf_d``:
    instead of the listener and auth lines here, a conf.d file's text for the chosen port (on
    top of the persistence lines, as Debian's mosquitto.conf sets them)."""

    def __init__(self, folder: Path, password_file: Path | None = None,
                 conf_d: Callable[[int], str] | None = None) -> None:
        self.port = _free_port()
        self.conf = folder / "mosquitto.conf"
        lines = ["persistence true", f"persistence_location {folder}/",
                 f"user {getpass.getuser()}"]  # as root it would switch to 'mosquitto' and
        # then fail to save the persistent sessions in this folder
        if conf_d is not None:
            lines.append(conf_d(self.port))
        elif password_file is None:
            lines += [f"listener {self.port} 127.0.0.1", "autosave_interval 1",
                      "allow_anonymous true"]
        else:
            lines += [f"listener {self.port} 127.0.0.1", "autosave_interval 1",
                      "allow_anonymous false", f"password_file {password_file}"]
        self.conf.write_text("\n".join(lines) + "\n")
        self.log = folder / "mosquitto.log"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)],
                                     stdout=self.log.open("ab"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), 0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise AssertionError(f"mosquitto did not start: {self.log.read_text()}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(10)
        self.proc = None


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    b = Broker(tmp_path)
    b.start()
    yield b
    b.stop()


class Subscriber:
    """A persistent-session QoS 1 subscriber that collects (topic, payload, retained)."""

    def __init__(self, port: int, topic: str = "edge-app/#", **auth: str) -> None:
        self.got: list[tuple[str, str, bool]] = []
        self.lock = threading.Lock()
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"sub-{os.getpid()}",
                             clean_session=False)
        if auth:
            self.c.username_pw_set(auth["username"], auth["password"])
        self.subscribed = threading.Event()  # set on SUBACK: from then on nothing is missed
        self.c.on_connect = lambda c, u, f, rc, p=None: c.subscribe(topic, qos=1)
        self.c.on_subscribe = lambda c, u, mid, rcs, p=None: self.subscribed.set()
        self.c.on_message = self._on_message
        self.c.reconnect_delay_set(1, 2)
        self.c.connect_async("127.0.0.1", port, keepalive=5)
        self.c.loop_start()

    def _on_message(self, c: mqtt.Client, u: object, msg: mqtt.MQTTMessage) -> None:
        with self.lock:
            self.got.append((msg.topic, msg.payload.decode(), bool(msg.retain)))

    def ids(self) -> list[str]:
        import json

        with self.lock:
            return [json.loads(p)["id"] for t, p, _ in self.got if "/events/" in t]

    def wait(self, pred: object, timeout: float = 15.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():  # type: ignore[operator]
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        self.c.disconnect()
        self.c.loop_stop()


def _cfg(tmp_path: Path, port: int, **kw: object) -> MqttConfig:
    opts: dict[str, object] = {"drain_timeout_s": 10.0, **kw}
    return MqttConfig(host="127.0.0.1", port=port, client_id="robot-1",
                      outbox=str(tmp_path / "outbox.sqlite"), **opts)  # type: ignore[arg-type]


def test_broker_restart_mid_run_loses_nothing(broker: Broker, tmp_path: Path) -> None:
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    sink = MqttSink(_cfg(tmp_path, broker.port))
    sink.open()
    sent: list[str] = []

    def burst(n: int) -> None:
        for i in range(n):
            ev = Event.new("action", label=f"a{len(sent)}", seq_start=i, seq_end=i)
            sink.emit(ev)
            sent.append(ev.id)
            time.sleep(0.01)

    try:
        burst(30)
        assert sub.wait(lambda: len(sub.ids()) >= 10)
        broker.stop()  # mid-run: some events in flight, the rest while it is down
        burst(30)
        assert sink.pending() > 0 and not sink.health()["connected"]
        time.sleep(0.5)
        broker.start()
        burst(30)
        sink.close()  # drains the outbox before saying goodbye
        assert sub.wait(lambda: set(sent) <= set(sub.ids()))
    finally:
        sub.close()
    got = sub.ids()
    first_seen = list(dict.fromkeys(got))
    assert first_seen == sent  # every event, in order; duplicates (QoS 1) carry the same id
    assert len(got) - len(first_seen) <= 2
    status = [p for t, p, _ in sub.got if t == "edge-app/robot-1/status"]
    assert status[0] == "online" and status[-1] == "offline"


def test_close_while_the_broker_restarts_still_delivers(broker: Broker, tmp_path: Path) -> None:
    """SIGTERM can arrive while paho is between reconnect attempts: close() waits for the
    broker (up to drain_timeout_s) rather than leaving the events for the next start."""
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    sink = MqttSink(_cfg(tmp_path, broker.port))
    sink.open()
    assert sub.wait(lambda: sink.health()["connected"], 5)
    broker.stop()
    assert sub.wait(lambda: not sink.health()["connected"], 5)
    sent = []
    for i in range(5):
        ev = Event.new("action", label=f"b{i}", seq_start=i, seq_end=i)
        sink.emit(ev)
        sent.append(ev.id)
    back = threading.Timer(1.0, broker.start)
    back.start()
    try:
        assert not sink.health()["connected"]
        sink.close()  # called while disconnected; the broker returns 1 s later
        back.join()
        assert sub.wait(lambda: set(sent) <= set(sub.ids()))
    finally:
        back.cancel()
        sub.close()


def test_events_wait_on_disk_across_an_app_restart(tmp_path: Path) -> None:
    b = Broker(tmp_path)  # not started: the broker is unreachable
    sink = MqttSink(_cfg(tmp_path, b.port, drain_timeout_s=0.5))
    sink.open()
    sent = []
    for i in range(5):
        ev = Event.new("alert", label="fridge_left_open", data={"n": i})
        sink.emit(ev)
        sent.append(ev.id)
    sink.close()  # the app stops while the broker is still away
    b.start()
    try:
        sub = Subscriber(b.port)
        assert sub.subscribed.wait(5)
        again = MqttSink(_cfg(tmp_path, b.port))
        again.open()
        assert sub.wait(lambda: set(sent) <= set(sub.ids()))
        again.close()
        assert list(dict.fromkeys(sub.ids())) == sent
        sub.close()
    finally:
        b.stop()


@pytest.mark.skipif(shutil.which("mosquitto_passwd") is None,
                    reason="mosquitto_passwd not installed (Debian package mosquitto)")
def test_refused_password_degrades_with_a_health_error(tmp_path: Path) -> None:
    pw = tmp_path / "passwd"
    subprocess.run(["mosquitto_passwd", "-b", "-c", str(pw), "robot", "right"], check=True,
                   capture_output=True)
    pw.chmod(0o600)
    b = Broker(tmp_path, password_file=pw)
    b.start()
    try:
        sink = MqttSink(_cfg(tmp_path, b.port, username="robot", password="wrong",
                             drain_timeout_s=0.5))
        sink.open()
        sink.emit(Event.new("heartbeat"))
        deadline = time.monotonic() + 5
        while sink.health()["error"] is None and time.monotonic() < deadline:
            time.sleep(0.05)
        h = sink.health()
        assert h["connected"] is False and h["pending"] == 1
        assert "refused" in h["error"] and str(b.port) in h["error"]
        sink.close()  # returns promptly; the event stays in the outbox
        good = MqttSink(_cfg(tmp_path, b.port, username="robot", password="right"))
        sub = Subscriber(b.port, username="robot", password="right")
        assert sub.subscribed.wait(5)
        good.open()
        assert sub.wait(lambda: len(sub.ids()) == 1)
        good.close()
        sub.close()
    finally:
        b.stop()


def test_last_will_marks_the_app_offline_when_it_dies(broker: Broker, tmp_path: Path) -> None:
    code = ("import sys, time; from edge_app.config import MqttConfig; "
            "from edge_app.events.mqtt import MqttSink; "
            f"s = MqttSink(MqttConfig(host='127.0.0.1', port={broker.port}, client_id='robot-1', "
            f"outbox={str(tmp_path / 'o.sqlite')!r})); s.open(); "
            "[time.sleep(0.05) for _ in range(100) if not s.health()['connected']]; "
            "print('up', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    sub = Subscriber(broker.port, topic="edge-app/robot-1/status")
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
        assert sub.wait(lambda: any(p == "online" for _, p, _ in sub.got), 5)
        proc.kill()  # no goodbye: the broker publishes the will
        assert sub.wait(lambda: sub.got[-1][1] == "offline", 10)
    finally:
        proc.kill()
        proc.wait()
        sub.close()
    late = Subscriber(broker.port, topic="edge-app/robot-1/status")
    assert late.wait(lambda: bool(late.got), 5)
    assert late.got[-1][1:] == ("offline", True)  # retained for anyone who asks later
    late.close()


def test_the_app_publishes_its_events_through_the_configured_broker(
        broker: Broker, tmp_path: Path) -> None:
    """`edge-app run` with an events.mqtt section: the JSONL file and the broker see the same
    events; the retained status ends 'offline' after a clean stop."""
    import json

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"events:\n  console: false\n  mqtt:\n    host: 127.0.0.1\n"
                   f"    port: {broker.port}\n    client_id: robot-1\n"
                   f"    outbox: {tmp_path / 'outbox.sqlite'}\n")
    sub = Subscriber(broker.port)
    assert sub.subscribed.wait(5)
    events = tmp_path / "ev.jsonl"
    r = subprocess.run([sys.executable, "-m", "edge_app.cli", "run", "--source", "replay:",
                        "--frames", "200", "--config", str(cfg), "--events", str(events)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ids = [json.loads(x)["id"] for x in events.read_text().splitlines()]
    assert len(ids) >= 2  # at least one action (walk) and the final heartbeat
    assert sub.wait(lambda: set(ids) <= set(sub.ids()))
    assert list(dict.fromkeys(sub.ids())) == ids
    status = [p for t, p, _ in sub.got if t.endswith("/status")]
    assert status[-1] == "offline"
    sub.close()
