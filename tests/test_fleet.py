"""A fleet's events through a broker bridge, with two real mosquitto processes on loopback ports:
the robot's own broker runs config/mosquitto-bridge.conf.example, the central one
config/mosquitto-central.conf.example with its ACL (TLS, one user per robot and per consumer);
only addresses, ports and file paths are changed. The app replays the shipped sample through
the runtime and publishes to the robot's broker (QoS 1, outbox); the central broker is stopped
and restarted during the replay; a consumer on the central broker that keeps the first of each
(robot, event id) gets every event the app wrote to its JSONL file, each once."""

from __future__ import annotations

import json
import shutil
import socket
import ssl
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest
from test_events_mqtt import MOSQUITTO, Broker

from edge_app.config import ConfigError, MqttConfig, from_dict
from edge_app.events.mqtt import MqttSink, client_id, robot_id

CONFIG = Path(__file__).resolve().parents[1] / "config"
ROBOT = "robot-1"  # the robot id the shipped bridge example is written for
needs_brokers = pytest.mark.skipif(
    not Path(MOSQUITTO).exists() or shutil.which("mosquitto_passwd") is None
    or shutil.which("openssl") is None,
    reason="needs mosquitto, mosquitto_passwd (Debian package mosquitto) and openssl")


def test_the_topics_carry_the_robot_id() -> None:
    """robot_id names the topic level; configs from before it (client_id only) keep their
    topics; with neither, the host name's first label; the client id follows the robot id."""
    sink = MqttSink(MqttConfig(robot_id="kitchen-3", topic_prefix="home/"))
    assert sink.events_topic == "home/kitchen-3/events"
    assert sink.status_topic == "home/kitchen-3/status"
    assert client_id(sink.cfg) == "edge-app-kitchen-3"
    old = MqttConfig(client_id="robot-1")
    assert (robot_id(old), client_id(old)) == ("robot-1", "robot-1")
    host = socket.gethostname().split(".")[0]
    assert robot_id(MqttConfig()) == host and client_id(MqttConfig()) == f"edge-app-{host}"
    both = MqttConfig(robot_id="r2", client_id="cid/with/slash")  # only the topic level is
    assert MqttSink(both).events_topic == "edge-app/r2/events"  # checked, not the client id


@pytest.mark.parametrize(("mqtt", "key"), [({"robot_id": "a/b"}, "robot_id"),
                                           ({"robot_id": "+"}, "robot_id"),
                                           ({"robot_id": ""}, "robot_id"),
                                           ({"client_id": "r#1"}, "client_id")])
def test_a_robot_id_that_is_not_one_topic_level_is_refused(mqtt: dict[str, str],
                                                           key: str) -> None:
    with pytest.raises(ConfigError, match=rf"^events\.mqtt\.{key}: .* cannot be one MQTT topic "
                                          r"level .*no '/', '\+', '#'"):
        from_dict({"events": {"mqtt": mqtt}})


def _render(name: str, changes: dict[str, str]) -> str:
    """The shipped example ``name`` with each ``old`` replaced by ``new`` (each must be there)."""
    text = (CONFIG / name).read_text()
    for old, new in changes.items():
        assert old in text, f"config/{name} no longer contains {old!r}; update tests/test_fleet.py"
        text = text.replace(old, new)
    return text


def _run(*cmd: str, cwd: Path) -> None:
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, timeout=30)


def _pki(folder: Path) -> Path:
    """A CA and the central broker's certificate for 127.0.0.1, in ``folder``; returns it."""
    folder.mkdir()
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _run("openssl", "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.crt", "-days", "1",
         "-subj", "/CN=fleet test CA", cwd=folder)
    _run("openssl", "req", *ec, "-keyout", "central.key", "-out", "central.csr",
         "-subj", "/CN=127.0.0.1", cwd=folder)
    (folder / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    _run("openssl", "x509", "-req", "-in", "central.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
         "-CAcreateserial", "-out", "central.crt", "-days", "1", "-extfile", "san.ext",
         cwd=folder)
    _run("mosquitto_passwd", "-b", "-c", "passwd", ROBOT, "robot-secret", cwd=folder)
    _run("mosquitto_passwd", "-b", "passwd", "fleet-consumer", "consumer-secret", cwd=folder)
    (folder / "passwd").chmod(0o600)
    return folder


def _central(folder: Path, pki: Path) -> Broker:
    folder.mkdir()
    (folder / "edge-app.acl").write_text((CONFIG / "mosquitto-central.acl.example").read_text())

    def conf(port: int) -> str:
        return _render("mosquitto-central.conf.example", {
            "listener 8883": f"listener {port} 127.0.0.1",
            "/etc/mosquitto/ca_certificates/fleet-ca.crt": str(pki / "ca.crt"),
            "/etc/mosquitto/certs/central.crt": str(pki / "central.crt"),
            "/etc/mosquitto/certs/central.key": str(pki / "central.key"),
            "/etc/mosquitto/passwd": str(pki / "passwd"),
            "/etc/mosquitto/edge-app.acl": str(folder / "edge-app.acl")})

    return Broker(folder, conf_d=conf)


def _robot(folder: Path, pki: Path, central_port: int) -> Broker:
    folder.mkdir()

    def conf(port: int) -> str:
        return _render("mosquitto-bridge.conf.example", {
            "listener 1883 127.0.0.1": f"listener {port} 127.0.0.1",
            "central.example.org:8883": f"127.0.0.1:{central_port}",
            "remote_password change-me": "remote_password robot-secret",
            "/etc/mosquitto/ca_certificates/fleet-ca.crt": str(pki / "ca.crt")})

    return Broker(folder, conf_d=conf)


class Consumer:
    """The README's consumer rule: a persistent QoS 1 session on the central broker; an event
    counts once per (robot id from the topic, event id); later copies are QoS 1 repeats."""

    def __init__(self, port: int, ca: Path) -> None:
        self.events: list[tuple[str, str]] = []  # (robot, id), first copies, in arrival order
        self.seen: set[tuple[str, str]] = set()
        self.repeats = 0
        self.last: dict[str, str] = {}  # non-event topic -> last payload
        self.lock = threading.Lock()
        self.subscribed = threading.Event()
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="fleet-consumer-1",
                             clean_session=False)
        self.c.username_pw_set("fleet-consumer", "consumer-secret")
        self.c.tls_set(ca_certs=str(ca), cert_reqs=ssl.CERT_REQUIRED)
        self.c.on_connect = lambda c, u, f, rc, p=None: c.subscribe("edge-app/#", qos=1)
        self.c.on_subscribe = lambda c, u, mid, rcs, p=None: self.subscribed.set()
        self.c.on_message = self._on_message
        self.c.reconnect_delay_set(1, 2)
        self.c.connect_async("127.0.0.1", port, keepalive=5)
        self.c.loop_start()

    def _on_message(self, c: mqtt.Client, u: object, msg: mqtt.MQTTMessage) -> None:
        _prefix, robot, kind = msg.topic.split("/", 2)
        with self.lock:
            if not kind.startswith("events/"):
                self.last[msg.topic] = msg.payload.decode()
                return
            key = (robot, json.loads(msg.payload)["id"])
            if key in self.seen:
                self.repeats += 1
            else:
                self.seen.add(key)
                self.events.append(key)

    def count(self) -> int:
        with self.lock:
            return len(self.events)

    def close(self) -> None:
        self.c.disconnect()
        self.c.loop_stop()


def _until(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        time.sleep(0.05)


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[tuple[Broker, Broker, Consumer]]:
    pki = _pki(tmp_path / "pki")
    central = _central(tmp_path / "central", pki)
    central.start()
    robot = _robot(tmp_path / "robot", pki, central.port)
    robot.start()
    consumer = Consumer(central.port, pki / "ca.crt")
    try:
        assert consumer.subscribed.wait(10), (central.log.read_text())
        # the bridge's retained notification: the link robot -> central is up
        _until(lambda: consumer.last.get(f"edge-app/{ROBOT}/bridge") == "1", 15,
               f"the bridge to come up:\n{robot.log.read_text()}")
        yield central, robot, consumer
    finally:
        consumer.close()
        robot.stop()
        central.stop()


@needs_brokers
def test_every_event_reaches_the_central_broker_once_across_its_restart(
        fleet: tuple[Broker, Broker, Consumer], tmp_path: Path) -> None:
    central, robot, consumer = fleet
    cfg = tmp_path / "edge-app.yaml"  # heartbeats every 0.1 s: events all through the replay
    cfg.write_text(f"events:\n  console: false\n  heartbeat_s: 0.1\n  mqtt:\n"
                   f"    host: 127.0.0.1\n    port: {robot.port}\n    robot_id: {ROBOT}\n"
                   f"    outbox: {tmp_path / 'outbox.sqlite'}\n    drain_timeout_s: 10\n")
    jsonl = tmp_path / "events.jsonl"
    app = subprocess.Popen([sys.executable, "-m", "edge_app.cli", "run", "--source", "replay:",
                            "--config", str(cfg), "--events", str(jsonl)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _until(lambda: consumer.count() >= 3, 60, "the first events at the central broker")
        central.stop()  # mid-replay: the robot's broker queues for the bridge
        down_at = _lines(jsonl)
        _until(lambda: _lines(jsonl) >= down_at + 5 or app.poll() is not None, 60,
               "events written while the central broker is down")
        up_at = _lines(jsonl)
        time.sleep(0.5)
        central.start()
        _out, err = app.communicate(timeout=120)
    finally:
        if app.poll() is None:
            app.kill()
            app.wait()
    assert app.returncode == 0, err
    written = [json.loads(x)["id"] for x in jsonl.read_text().splitlines()]
    assert len(set(written)) == len(written) and up_at > down_at  # some while it was down
    _until(lambda: consumer.count() >= len(written), 30,
           f"all {len(written)} events at the consumer (robot broker log:\n"
           f"{robot.log.read_text()})")
    time.sleep(0.5)  # repeats, if any, arrive now; nothing new may
    with consumer.lock:
        got, repeats = list(consumer.events), consumer.repeats
        status = consumer.last.get(f"edge-app/{ROBOT}/status")
    assert sorted(got) == sorted((ROBOT, i) for i in written)  # every event, each once
    assert status == "offline"  # the app's clean goodbye came through the bridge too
    print(f"fleet: {len(written)} events, {up_at - down_at} written while the central broker "
          f"was down, {repeats} QoS 1 repeats dropped, arrival order "
          f"{'kept' if got == [(ROBOT, i) for i in written] else 'changed'}")
    _resend(robot.port, jsonl.read_text().splitlines()[down_at])
    _until(lambda: consumer.repeats > repeats, 10, "the resent copy at the consumer")
    assert consumer.events == got  # a repeat (same id) is not a new event


def _resend(port: int, line: str) -> None:
    """Publish an event again, as the app's outbox does when a PUBACK was lost."""
    ev = json.loads(line)
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="outbox-resend")
    c.connect("127.0.0.1", port)
    c.loop_start()
    c.publish(f"edge-app/{ROBOT}/events/{ev['type']}", line, qos=1).wait_for_publish(5)
    c.disconnect()
    c.loop_stop()
