"""MQTT sink (paho-mqtt 2.x) with an on-disk outbox.

Every event is committed to a SQLite outbox, then published in order, QoS 1, its row deleted
after the PUBACK: a broker that is down loses nothing (also across restarts). Delivery is at
least once: consumers deduplicate by ``id``. Topics: ``PREFIX/ROBOT/events/TYPE`` and
``PREFIX/ROBOT/status`` (retained ``online``/``offline``, the last will ``offline``).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import sqlite3
import ssl
import threading
import time
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt

from edge_app.config import TOPIC_LEVEL_BAD, MqttConfig
from edge_app.events.schema import Event, EventError
from edge_app.files import make_folder

log = logging.getLogger(__name__)


def robot_id(cfg: MqttConfig) -> str:
    """The robot's topic level: ``robot_id``, else ``client_id``, else the short host name."""
    if cfg.robot_id is not None:
        return cfg.robot_id
    if cfg.client_id is not None:
        return cfg.client_id  # configs before robot_id: the topics stay what they were
    host = socket.gethostname().split(".")[0]
    return TOPIC_LEVEL_BAD.sub("-", host) or "edge-app"


def client_id(cfg: MqttConfig) -> str:
    """The MQTT client id: ``client_id``, else ``edge-app-ROBOT`` (unique per robot)."""
    return cfg.client_id if cfg.client_id is not None else f"edge-app-{robot_id(cfg)}"


class MqttSink:
    name = "mqtt"

    def __init__(self, cfg: MqttConfig, ack_timeout_s: float = 5.0) -> None:
        self.cfg = cfg
        self.ack_timeout_s = ack_timeout_s
        self.robot_id = robot_id(cfg)
        base = f"{cfg.topic_prefix.rstrip('/')}/{self.robot_id}"
        self.status_topic = f"{base}/status"
        self.events_topic = f"{base}/events"
        self._db: sqlite3.Connection | None = None
        self._db_lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread: threading.Thread | None = None
        self._client: mqtt.Client | None = None
        self.published = 0
        self.last_error: str | None = None
        self._refused_logged = False

    # -- lifecycle ----------------------------------------------------------------------------
    def open(self) -> None:
        if self._db is not None:
            return
        path = Path(self.cfg.outbox)
        try:
            make_folder(path.parent, f"MQTT outbox {path.name}")
            self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("CREATE TABLE IF NOT EXISTS outbox (n INTEGER PRIMARY KEY "
                             "AUTOINCREMENT, id TEXT, topic TEXT, payload TEXT)")
        except (sqlite3.Error, OSError) as exc:
            raise EventError(f"MQTT outbox {path} cannot be opened ({exc}); check "
                             "events.mqtt.outbox") from None
        self._client = self._make_client()
        self._client.connect_async(self.cfg.host, self.cfg.port, keepalive=self.cfg.keepalive_s)
        self._client.loop_start()
        self._thread = threading.Thread(target=self._worker, name="mqtt-outbox", daemon=True)
        self._thread.start()

    def _make_client(self) -> mqtt.Client:
        c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id(self.cfg),
                        protocol=mqtt.MQTTv311)
        c.will_set(self.status_topic, "offline", qos=1, retain=True)
        password = self.cfg.password
        if self.cfg.password_file:
            try:
                password = Path(self.cfg.password_file).read_text().strip()
            except OSError as exc:
                raise EventError(f"events.mqtt.password_file {self.cfg.password_file} cannot be "
                                 f"read ({exc.strerror or exc})") from None
        if self.cfg.username is not None:
            c.username_pw_set(self.cfg.username, password)
        if self.cfg.tls is not None:
            t = self.cfg.tls
            try:
                c.tls_set(ca_certs=t.ca_file, certfile=t.cert_file, keyfile=t.key_file,
                          cert_reqs=ssl.CERT_REQUIRED)
            except (OSError, ssl.SSLError, ValueError) as exc:
                raise EventError(f"events.mqtt.tls: {exc}; check ca_file/cert_file/key_file"
                                 ) from None
            c.tls_insecure_set(t.insecure)
        c.reconnect_delay_set(min_delay=1, max_delay=5)
        c.on_connect = self._on_connect
        c.on_disconnect = self._on_disconnect
        return c

    def _on_connect(self, client: mqtt.Client, userdata: Any, flags: Any, rc: Any,
                    props: Any = None) -> None:
        if getattr(rc, "is_failure", False):
            self.last_error = f"broker {self.cfg.host}:{self.cfg.port} refused: {rc}"
            if not self._refused_logged:
                self._refused_logged = True
                log.error("MQTT %s; check events.mqtt.username/password (events are kept in "
                          "the outbox %s)", self.last_error, self.cfg.outbox)
            return
        self.last_error = None
        self._refused_logged = False
        client.publish(self.status_topic, "online", qos=1, retain=True)
        self._connected.set()
        self._wake.set()

    def _on_disconnect(self, client: mqtt.Client, userdata: Any, flags: Any, rc: Any,
                       props: Any = None) -> None:
        self._connected.clear()

    # -- events -------------------------------------------------------------------------------
    def emit(self, event: Event) -> None:
        if self._db is None:
            raise EventError("MQTT sink is not open; call open() first")
        with self._db_lock:
            self._db.execute("INSERT INTO outbox (id, topic, payload) VALUES (?, ?, ?)",
                             (event.id, f"{self.events_topic}/{event.type}", event.to_json()))
        self._wake.set()

    def pending(self) -> int:
        if self._db is None:
            return 0
        with self._db_lock:
            return int(self._db.execute("SELECT COUNT(*) FROM outbox").fetchone()[0])

    def _oldest(self) -> tuple[int, str, str] | None:
        assert self._db is not None
        with self._db_lock:
            row = self._db.execute(
                "SELECT n, topic, payload FROM outbox ORDER BY n LIMIT 1").fetchone()
        return None if row is None else (int(row[0]), str(row[1]), str(row[2]))

    def _worker(self) -> None:
        assert self._client is not None and self._db is not None
        info: mqtt.MQTTMessageInfo | None = None
        info_row = -1
        sent_at = 0.0
        while not self._stop.is_set():
            if not self._connected.is_set():
                self._connected.wait(0.2)
                continue
            row = self._oldest()
            if row is None:
                self._wake.wait(0.2)
                self._wake.clear()
                continue
            n, topic, payload = row
            if info is None or info_row != n or (
                    not info.is_published() and time.monotonic() - sent_at > self.ack_timeout_s):
                info = self._client.publish(topic, payload, qos=1)
                info_row, sent_at = n, time.monotonic()
            deadline = time.monotonic() + 0.5
            while not info.is_published() and time.monotonic() < deadline \
                    and not self._stop.is_set():
                time.sleep(0.002)
            if info.is_published():
                with self._db_lock:
                    self._db.execute("DELETE FROM outbox WHERE n = ?", (n,))
                self.published += 1
                info = None

    def drain(self, timeout_s: float) -> bool:
        """Wait until the outbox is empty (True) or ``timeout_s`` passed (False)."""
        deadline = time.monotonic() + timeout_s
        while self.pending() and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.pending() == 0

    def health(self) -> dict[str, Any]:
        return {"sink": self.name, "connected": self._connected.is_set(),
                "published": self.published, "pending": self.pending(),
                "error": self.last_error}

    def close(self) -> None:
        if self._db is None:
            return
        # Wait for delivery even while disconnected: a broker that is restarting usually comes
        # back within paho's reconnect delay (1-5 s). Only a refusal (bad credentials) cannot
        # heal by waiting. Whatever is left stays on disk for the next start.
        if self.pending() and not self._refused_logged:
            self.drain(self.cfg.drain_timeout_s)
        left = self.pending()
        if left:
            log.warning("MQTT: %d events not yet delivered stay in the outbox %s and go out on "
                        "the next start", left, self.cfg.outbox)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            if self._thread.is_alive():
                log.error("MQTT outbox thread did not stop within 2 s")
        c = self._client
        if c is not None:
            if self._connected.is_set():
                with contextlib.suppress(Exception):
                    c.publish(self.status_topic, "offline", qos=1, retain=True).wait_for_publish(1)
            c.disconnect()
            c.loop_stop()
        with self._db_lock:
            self._db.close()
        self._db = None
