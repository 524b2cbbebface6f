"""Captures as Foxglove reads them, checked with the official MCAP reader (``mcap``): every channel
decodes with the schema embedded in the file (protobuf classes built from its FileDescriptorSet,
JSON validated against its JSON schema); /skeletons is the SceneUpdate the live view publishes;
log times are wall clock with the stream time in the payload; the calibration comes once a
second, so any slice of a recording has it."""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import INTRINSICS, PERIOD_NS, T0_NS, make_frame, make_frames, replayed
from helpers import read_capture as read_all
from helpers import write_capture as write
from mcap.reader import make_reader

import drivers.capture_codec as codec
from drivers.capture import CaptureWriter
from drivers.capture_concat import concat
from drivers.capture_scene import skeleton_scene
from drivers.joints import CANONICAL, adapt
from drivers.replay import info
from drivers.types import Frame

jsonschema = pytest.importorskip("jsonschema")

DATA = Path(__file__).resolve().parents[1] / "edge_app" / "data"
WALL_NS = 1_750_000_000_000_000_000  # 2025-06-15T15:06:40Z


def decoders(schemas: dict[int, Any]) -> dict[int, Any]:
    """schema id → a function that decodes a message of that schema with the schema alone, or
    raises: protobuf from its FileDescriptorSet (no unknown fields left), JSON by its schema."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, unknown_fields

    out: dict[int, Any] = {}
    for sid, schema in schemas.items():
        if schema.encoding == "protobuf":
            pool = descriptor_pool.DescriptorPool()
            for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(f)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))

            def proto(data: bytes, cls: Any = cls) -> Any:
                msg = cls.FromString(data)
                assert len(unknown_fields.UnknownFieldSet(msg)) == 0
                return msg

            out[sid] = proto
        else:
            assert schema.encoding == "jsonschema", schema
            spec = json.loads(schema.data)
            assert spec["title"] == schema.name  # the registered name is the schema's title
            jsonschema.Draft202012Validator.check_schema(spec)
            validator = jsonschema.Draft202012Validator(spec)

            def validated(data: bytes, validator: Any = validator) -> Any:
                obj = json.loads(data)
                validator.validate(obj)
                return obj

            out[sid] = validated
    return out


def decode_all(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic → [(log time, decoded message)] of every message, by the embedded schemas."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        decode = decoders(summary.schemas)
        channels = summary.channels
        assert all(c.schema_id in decode for c in channels.values())  # every channel has one
        out: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in channels.values()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, decode[channel.schema_id](message.data)))
    return out


def detections(frame: Frame) -> dict[str, Any]:
    """A /detections message as the loop's Detection2D.to_json() makes them."""
    from edge_app.detection import Detection2D

    d = Detection2D("cup", 0.8125, (10.0, 20.0, 30.5, 40.0), position_m=(0.1, 0.2, 1.5),
                    held_as="cup")
    return {"t_ns": frame.t_ns, "seq": frame.seq, "objects": [d.to_json()]}


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_every_channel_decodes_with_its_embedded_schema(tmp_path: Path, encoding: str) -> None:
    from edge_app.events.schema import Event

    frames = make_frames(4, size=(12, 16))
    path = tmp_path / "all.mcap"
    with CaptureWriter(path, encoding=encoding,  # type: ignore[arg-type]
                       start_wall_ns=WALL_NS) as w:
        for f in frames:
            w.write_frame(f)
            w.write_detections(f.t_ns, detections(f))
        w.write_event(frames[-1].t_ns, Event.new(
            "action", label="drink", confidence=0.5, t_start_ns=frames[0].t_ns,
            t_end_ns=frames[-1].t_ns, seq_start=0, seq_end=3, object="cup", track_id=7,
            source="replay", device_id="sim:0").to_dict())
    got = decode_all(path)
    assert {t: len(m) for t, m in got.items()} == {
        "/frame": 4, "/camera/calibration": 1, "/camera/depth": 4, "/camera/color": 4,
        "/skeletons/joints": 4, "/skeletons": 4, "/detections": 4, "/events": 1}
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert names == {
        "/frame": "edge_app.FrameIndex", "/camera/calibration": "foxglove.CameraCalibration",
        "/camera/depth": "foxglove.RawImage", "/camera/color": "foxglove.CompressedImage",
        "/skeletons/joints": "edge_app.Skeletons", "/skeletons": "foxglove.SceneUpdate",
        "/detections": "edge_app.Detections", "/events": "edge_app.Event"}
    scene = got["/skeletons"][0][1]
    assert len(scene.entities) == 2 and scene.entities[0].frame_id == "camera_optical"


@pytest.mark.parametrize("sample", ["sample.mcap", "sample_utkinect.mcap"])
def test_the_shipped_samples_decode_with_their_embedded_schemas(sample: str) -> None:
    got = decode_all(DATA / sample)
    assert len(got["/frame"]) == info(DATA / sample)["frames"]


def test_skeletons_are_the_scene_the_live_view_draws(tmp_path: Path) -> None:
    """/skeletons: per frame a SceneUpdate that deletes what came before and draws each person
    (canonical15 joints that are not NaN as spheres, bones between two of them as lines),
    stamped with the log time, the stream time in the metadata; an empty update when the
    people are gone; the bytes drivers.capture_scene makes, which the live view publishes."""
    frames = [*make_frames(2), dataclasses.replace(make_frame(2), skeletons=()),
              dataclasses.replace(make_frame(3), skeletons=())]
    frames = [dataclasses.replace(f, source_kind="replay") for f in frames]
    path = write(tmp_path / "s.mcap", frames, start_wall_ns=WALL_NS)
    scenes = decode_all(path)["/skeletons"]
    assert len(scenes) == 3  # the third frame clears, the fourth has nothing to clear
    for (log_ns, scene), frame in zip(scenes, frames, strict=False):
        assert log_ns == WALL_NS + frame.t_ns - T0_NS
        assert [d.type for d in scene.deletions] == [1]  # ALL
        assert [e.id for e in scene.entities] == [f"person-{s.track_id}" for s in frame.skeletons]
        for e, s in zip(scene.entities, frame.skeletons, strict=True):
            assert e.timestamp.seconds * 10**9 + e.timestamp.nanos == log_ns
            assert {m.key: m.value for m in e.metadata} == {
                "stream_t_ns": str(frame.t_ns), "track_id": str(s.track_id),
                "joint_set": "canonical15"}
            good = ~np.isnan(adapt(s.joints_m, s.joint_set, CANONICAL)).any(axis=1)
            assert len(e.spheres) == int(good.sum())
            spheres = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                                for p in e.spheres])
            assert np.array_equal(spheres, s.joints_m[good].astype(np.float64))
        expected = skeleton_scene(frame.skeletons, log_ns, frame.t_ns).encode()
        with path.open("rb") as f:
            raw = [m.data for _, _, m in make_reader(f).iter_messages(topics=["/skeletons"])]
        assert expected in raw
    assert len(scenes[2][1].entities) == 0


def test_log_times_are_wall_clock_with_the_stream_time_in_the_payload(tmp_path: Path) -> None:
    """A live frame is logged at its host receive time on the wall clock, a dataset frame at
    the recording's start plus its stream time; replay gives back the stream times."""
    now_mono = time.monotonic_ns()
    live = [dataclasses.replace(f, t_host_ns=now_mono - 2_000_000_000 + i * PERIOD_NS + i)
            for i, f in enumerate(make_frames(3))]
    before = time.time_ns()
    a = write(tmp_path / "live.mcap", live)
    b = write(tmp_path / "dataset.mcap", [dataclasses.replace(f, source_kind="replay")
                                          for f in live])
    after = time.time_ns()
    for path in (a, b):
        logs = [t for t, _ in decode_all(path)["/frame"]]
        index = [m for _, m in decode_all(path)["/frame"]]
        assert before - 2_000_000_000 - 10**8 <= logs[0] <= after  # received 2 s ago
        assert [i["timestamp"] for i in index] == [codec.stamp(t) for t in logs]
        assert [i["t_ns"] for i in index] == [f.t_ns for f in live]  # the stream time
        assert read_all(path) == [replayed(f) for f in live]
    host = [t for t, _ in decode_all(a)["/frame"]]
    assert [y - x for x, y in itertools.pairwise(host)] == [PERIOD_NS + 1] * 2  # t_host_ns
    stream = [t for t, _ in decode_all(b)["/frame"]]
    assert [y - x for x, y in itertools.pairwise(stream)] == [PERIOD_NS] * 2  # t_ns
    assert before <= stream[0] <= after  # no clock of its own: when it was written
    for t, m in decode_all(a)["/skeletons/joints"]:
        assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == t  # payload stamp = log time
    assert [m.t_ns for _, m in decode_all(a)["/skeletons/joints"]] == [f.t_ns for f in live]


def test_calibration_comes_once_a_second_and_on_a_change(tmp_path: Path) -> None:
    """3.5 s at 30 fps: calibration at 0, ~1, ~2, ~3 s (the first frame at least 1 s after the
    last), and at once when the intrinsics change; a slice read from mid-way has it."""
    other = dataclasses.replace(INTRINSICS, fx=600.0)
    frames = [dataclasses.replace(make_frame(i, size=(4, 4), color=False, skeletons=0, rng=None,
                                             intrinsics=other if i == 50 else INTRINSICS),
                                  source_kind="replay") for i in range(105)]  # log = stream
    path = write(tmp_path / "c.mcap", frames, start_wall_ns=WALL_NS)
    cals = decode_all(path)["/camera/calibration"]
    frame_logs = [t for t, _ in decode_all(path)["/frame"]]
    times = [t for t, _ in cals]
    # frames 0 and 31 (31 periods is the first >= 1 s), 50 (change), 51 (back), 82 (31 after)
    assert times == [frame_logs[i] for i in (0, 31, 50, 51, 82)]
    assert [m.K[0] for _, m in cals] == [525.5, 525.5, 600.0, 525.5, 525.5]
    assert all(m.timestamp.seconds * 10**9 + m.timestamp.nanos == t for t, m in cals)
    with path.open("rb") as f:  # a slice from 2.1 s on, as Foxglove reads it
        start = frame_logs[63]
        sliced = [c.topic for _, c, _ in make_reader(f).iter_messages(
            starting_at=start, ending_before=start + 1_000_000_000 + PERIOD_NS)]
    assert "/camera/calibration" in sliced
    assert [f.intrinsics for f in read_all(path)] == [f.intrinsics for f in frames]


def test_an_old_capture_converts_to_the_new_layout(tmp_path: Path) -> None:
    """sample_utkinect.mcap (json, /skeletons = edge_app.Skeletons, log times from 0): concat
    to protobuf gives /skeletons/joints and the SceneUpdate, wall-clock log times from
    start_wall_ns, the same frames."""
    old = DATA / "sample_utkinect.mcap"
    out = tmp_path / "new.mcap"
    concat([old], out, encoding="protobuf", start_wall_ns=WALL_NS)
    assert read_all(out) == read_all(old)
    got = decode_all(out)
    assert len(got["/skeletons"]) == len(got["/skeletons/joints"]) == len(got["/frame"]) == 949
    logs = [t for t, _ in got["/frame"]]
    assert logs[0] == WALL_NS and logs[-1] == WALL_NS + 126_400_000_000
    assert info(out)["encoding"] == "protobuf"
