"""The Foxglove live view, checked by a real WebSocket client: channel advertisements,
skeleton/detection/event messages, loopback by default, no image channel unless enabled."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from typing import Any

import pytest
from helpers import ListSource, make_frames

from edge_app.config import LiveConfig
from edge_app.detection import Detection2D
from edge_app.events.schema import Event
from edge_app.runtime import Runtime
from edge_app.runtime.live import LiveView
from edge_app.runtime.stages import Added, FrameContext

websockets = pytest.importorskip("websockets")
SUBPROTOCOL = "foxglove.sdk.v1"


async def _advertised(ws: Any) -> dict[str, dict[str, Any]]:
    chans: dict[str, dict[str, Any]] = {}
    while True:
        try:
            m = await asyncio.wait_for(ws.recv(), 1.0)
        except TimeoutError:
            return chans
        if isinstance(m, str):
            obj = json.loads(m)
            if obj["op"] == "advertise":
                chans.update({c["topic"]: c for c in obj["channels"]})


def test_default_view_is_loopback_without_images() -> None:
    assert LiveConfig().host == "127.0.0.1" and LiveConfig().images is False


@pytest.mark.parametrize("images", [False, True])
def test_client_receives_channels_and_messages(images: bool) -> None:
    lv = LiveView(LiveConfig(port=0, images=images))
    lv.open()

    async def client() -> tuple[dict[str, dict[str, Any]], dict[str, list[bytes]]]:
        async with websockets.connect(f"ws://127.0.0.1:{lv.port}",
                                      subprotocols=[SUBPROTOCOL]) as ws:
            chans = await _advertised(ws)
            subs = {i: c["topic"] for i, c in enumerate(chans.values())}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": chans[t]["id"]} for i, t in subs.items()]}))
            await asyncio.sleep(0.3)
            frames = make_frames(3, skeletons=1, size=(48, 64))
            for f in frames:
                ctx = FrameContext(frame=f, capture_ns=0, skeletons=f.skeletons,
                                   objects=(Detection2D("cup", 0.5, (1.0, 2.0, 3.0, 4.0)),))
                lv.process(ctx)
            lv.emit(Event.new("action", label="drink", confidence=0.7))
            got: dict[str, list[bytes]] = {}
            try:
                while True:
                    m = await asyncio.wait_for(ws.recv(), 1.0)
                    if isinstance(m, bytes) and m[0] == 1:
                        sub_id = struct.unpack_from("<I", m, 1)[0]
                        got.setdefault(subs[sub_id], []).append(m[13:])
            except TimeoutError:
                pass
            return chans, got

    try:
        chans, got = asyncio.run(client())
    finally:
        lv.close()
    assert {"/skeletons", "/detections", "/events", "/zones"} <= set(chans)
    assert chans["/skeletons"]["schemaName"] == "foxglove.SceneUpdate"
    assert ("/camera/color" in chans) is images
    assert len(got["/skeletons"]) == 3 and len(got["/detections"]) == 3
    det = json.loads(got["/detections"][0])
    assert det["objects"][0]["label"] == "cup"
    ev = json.loads(got["/events"][0])
    assert ev["label"] == "drink" and ev["schema"] == "edge-app.event/1"
    if images:
        assert len(got["/camera/color"]) == 3
    check_advertised_schemas(chans, got)


def check_advertised_schemas(chans: dict[str, dict[str, Any]],
                             got: dict[str, list[bytes]]) -> None:
    """Each channel registers a named schema (no generated ``schema-…``), and its messages
    decode with the schema advertised: protobuf from the FileDescriptorSet, JSON validated by
    the JSON schema, which is the capture files' one."""
    import base64

    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    import drivers.capture_codec as codec

    jsonschema = pytest.importorskip("jsonschema")
    names = {t: c["schemaName"] for t, c in chans.items()}
    assert names["/events"] == "edge_app.Event" and names["/detections"] == "edge_app.Detections"
    assert not any(n.startswith("schema-") for n in names.values()), names
    for topic in ("/events", "/detections"):
        c = chans[topic]
        assert (c["encoding"], c["schemaEncoding"]) == ("json", "jsonschema")
        schema = json.loads(c["schema"])
        assert schema == codec.JSON_SCHEMAS[topic][1] and schema["title"] == names[topic]
        for data in got[topic]:
            jsonschema.validate(json.loads(data), schema)
    c = chans["/skeletons"]
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(c["schema"])).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(c["schemaName"]))
    scene = cls.FromString(got["/skeletons"][0])
    assert [e.frame_id for e in scene.entities] == ["camera_optical"]  # as in captures
    assert [d.type for d in scene.deletions] == [1]  # ALL: only this frame's people


def test_live_view_inside_the_loop_serves_while_running() -> None:
    lv = LiveView(LiveConfig(port=0))
    frames = make_frames(400, skeletons=1)
    rt = Runtime(ListSource(frames), [lv], [lv], lossless=True)
    seen: list[str] = []

    def run() -> None:
        rt.run()

    import time

    class Slow:
        name = "slow"

        def process(self, ctx: FrameContext) -> Added:
            time.sleep(0.005)
            return Added()

        def finish(self, ctx: FrameContext | None) -> list[Event]:
            return []

        def info(self) -> dict[str, Any]:
            return {}

    rt.stages.insert(0, Slow())
    th = threading.Thread(target=run)
    th.start()
    try:
        deadline = time.monotonic() + 5
        while lv.port is None and time.monotonic() < deadline:
            time.sleep(0.01)

        async def client() -> None:
            async with websockets.connect(f"ws://127.0.0.1:{lv.port}",
                                          subprotocols=[SUBPROTOCOL]) as ws:
                seen.extend((await _advertised(ws)).keys())

        asyncio.run(client())
    finally:
        rt.stop()
        th.join(5)
    assert "/skeletons" in seen and not th.is_alive()
