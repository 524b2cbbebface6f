"""Capture files: record → replay round trip, truncation, garbage, pacing, loop, seek, CLI; both
message encodings (protobuf, the default, and json, what captures were before)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import struct
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import PERIOD_NS, T0_NS, ListSource, make_frame, make_frames, replayed
from helpers import read_capture as read_all
from helpers import write_capture as write
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import Writer

import drivers.capture_codec as codec
from drivers.capture import (
    PROFILE,
    TOPIC_EVENTS,
    TOPIC_FRAME,
    CaptureWriter,
    record,
)
from drivers.errors import (
    CaptureFormatError,
    InvalidOption,
    SourceNotFound,
    SourceStateError,
    TruncatedCaptureWarning,
    UnrecordableFrame,
)
from drivers.registry import create_source
from drivers.replay import CaptureReader, ReplaySource, info
from drivers.types import Frame, Intrinsics, Skeleton

SMALL_CHUNK = 8 * 1024


@pytest.fixture(scope="module")
def frames() -> list[Frame]:
    return make_frames(30)


@pytest.fixture(scope="module", params=["protobuf", "json"])
def encoding(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory, frames: list[Frame], encoding: str
            ) -> Path:
    return write(tmp_path_factory.mktemp("cap") / f"c_{encoding}.mcap", frames,
                 chunk_size=SMALL_CHUNK, encoding=encoding)


# --- round trip -------------------------------------------------------------------------------

def test_round_trip_is_exact(capture: Path, frames: list[Frame]) -> None:
    back = read_all(capture)
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert b.source_kind == "replay"
        assert b == replayed(a)
        assert b.t_ns == a.t_ns and b.t_host_ns == a.t_host_ns  # integer ns, exact
        assert b.depth_mm is not None and b.depth_mm.dtype == np.uint16
        assert b.color_bgr is not None and b.color_bgr.dtype == np.uint8
        for sa, sb in zip(a.skeletons, b.skeletons, strict=True):
            assert sb.joints_m.dtype == np.float32 and sb.confidence.dtype == np.float32
            assert np.array_equal(sa.joints_m, sb.joints_m, equal_nan=True)


def test_round_trip_of_mixed_frames(tmp_path: Path, encoding: str) -> None:
    other_k = Intrinsics(fx=600.0, fy=601.0, cx=320.0, cy=240.0, width=640, height=480,
                         distortion=(0.0,) * 8, distortion_model="rational_polynomial")
    frames = [make_frame(0), make_frame(1, depth=False, skeletons=0),
              make_frame(2, intrinsics=None, color=False), make_frame(3, intrinsics=other_k),
              make_frame(4, depth=False, color=False, skeletons=0, intrinsics=None),
              make_frame(5, t_ns=2**63 + 5), make_frame(6, t_ns=2**63 + 6, device_id="other")]
    path = write(tmp_path / "m.mcap", frames, encoding=encoding)
    assert read_all(path) == [replayed(f) for f in frames]
    meta = info(path)
    assert meta["t_end_ns"] == 2**63 + 6 and meta["device_ids"] == ["other", "sim:0"]
    assert meta["messages"]["/camera/calibration"] == 3  # first, change, change back


def test_jpeg_color_is_lossy_but_shaped(tmp_path: Path, encoding: str) -> None:
    frames = make_frames(3, size=(48, 64))
    path = write(tmp_path / "j.mcap", frames, color_format="jpeg", encoding=encoding)
    for a, b in zip(frames, read_all(path), strict=True):
        assert a.color_bgr is not None and b.color_bgr is not None
        assert b.color_bgr.shape == a.color_bgr.shape and b.color_bgr.dtype == np.uint8
        assert dataclasses.replace(b, color_bgr=None) == replayed(
            dataclasses.replace(a, color_bgr=None))


def test_detections_and_events(tmp_path: Path, encoding: str) -> None:
    path = tmp_path / "e.mcap"
    wall_ns = 1_750_000_000_000_000_000
    with CaptureWriter(path, encoding=encoding,  # type: ignore[arg-type]
                       start_wall_ns=wall_ns) as w:
        w.write_frame(make_frame(0))  # stream time T0_NS, logged at wall_ns
        w.write_detections(T0_NS + 1, {"objects": [{"label": "cup", "box": [1, 2, 3, 4]}]})
        w.write_event(T0_NS + 2, {"kind": "fall", "score": 0.75})
        w.write_frame(make_frame(1))
    events = list(CaptureReader(path).messages([TOPIC_EVENTS]))
    assert [(e.topic, e.t_ns, e.data) for e in events] == [  # the frame's wall-clock offset
        (TOPIC_EVENTS, wall_ns + 2, {"kind": "fall", "score": 0.75})]
    assert len(read_all(path)) == 2
    assert info(path)["messages"]["/detections"] == 1


def test_bad_frames_are_refused_and_write_nothing(tmp_path: Path) -> None:
    path = tmp_path / "b.mcap"
    with CaptureWriter(path) as w:
        with pytest.raises(UnrecordableFrame, match="outside"):
            w.write_frame(make_frame(0, t_ns=-1))
        bad = dataclasses.replace(make_frame(1), color_bgr=np.zeros((4, 4), np.uint8))
        with pytest.raises(UnrecordableFrame, match="color_bgr"):
            w.write_frame(bad)
        with pytest.raises(UnrecordableFrame, match="JSON"):
            w.write_event(0, {"x": object()})
        w.write_frame(make_frame(2))
    assert [f.seq for f in read_all(path)] == [2]
    with pytest.raises(InvalidOption, match="color_format"):
        CaptureWriter(tmp_path / "x.mcap", color_format="gif").open()  # type: ignore[arg-type]


def test_info_summary_and_scan_agree(capture: Path, frames: list[Frame], encoding: str) -> None:
    fast, slow = info(capture), info(capture, scan=True)
    assert (fast.pop("method"), slow.pop("method")) == ("summary", "scan")
    assert fast == slow
    assert fast["complete"] is True and fast["frames"] == len(frames)
    assert fast["t_start_ns"] == frames[0].t_ns and fast["t_end_ns"] == frames[-1].t_ns
    assert fast["duration_s"] == pytest.approx((len(frames) - 1) * PERIOD_NS / 1e9)
    assert fast["bytes"] == capture.stat().st_size and fast["profile"] == PROFILE
    assert {"/camera/depth", "/camera/color", "/camera/calibration", "/skeletons",
            "/skeletons/joints", TOPIC_FRAME} == set(fast["channels"])
    assert fast["messages"][TOPIC_FRAME] == len(frames)
    assert fast["encoding"] == encoding


def test_a_damaged_summary_is_not_trusted(capture: Path, tmp_path: Path) -> None:
    """A flipped bit in the summary (its CRC no longer matches) or a missing metadata record:
    info() reads every chunk instead, and says the same as a scan."""
    data = bytearray(capture.read_bytes())
    summary_start = _layout(capture)[2]
    data[(summary_start + len(data) - 37) // 2] ^= 0x01
    bad = tmp_path / "bad_summary.mcap"
    bad.write_bytes(bytes(data))
    fast = info(bad)
    assert fast["method"] == "scan" and fast["complete"] is True
    good = info(capture)
    assert {k: v for k, v in fast.items() if k not in ("path", "method")} == {
        k: v for k, v in good.items() if k not in ("path", "method")}
    plain = tmp_path / "no_metadata.mcap"
    with plain.open("wb") as f:  # an edge-app profile and a /frame channel, no metadata
        w = Writer(f)
        w.start(profile=PROFILE, library="test")
        cid = w.register_channel(TOPIC_FRAME, "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(cid, log_time=1, publish_time=1, data=json.dumps(
            {"seq": 0, "t_ns": 5, "t_host_ns": 5, "device_id": "d", "parts": []}).encode())
        w.finish()
    meta = info(plain)
    assert meta["method"] == "scan" and meta["complete"] is True and meta["frames"] == 1


def test_empty_capture_is_valid(tmp_path: Path) -> None:
    path = write(tmp_path / "e.mcap", [])
    assert read_all(path) == []
    assert info(path)["frames"] == 0 and info(path)["complete"] is True


# --- truncation and garbage -------------------------------------------------------------------

def _layout(path: Path) -> tuple[int, list[tuple[int, int, int, int]], int]:
    """(end of header, [(chunk start, chunk end, end of its message index, /frame count)],
    summary start) of a complete capture."""
    data = path.read_bytes()
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    frame_ids = {c.id for c in summary.channels.values() if c.topic == TOPIC_FRAME}
    chunks = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        with path.open("rb") as f:
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
        assert isinstance(chunk, Chunk)
        n = sum(isinstance(r, Message) and r.channel_id in frame_ids for r in breakup_chunk(chunk))
        end = ci.chunk_start_offset + ci.chunk_length
        chunks.append((ci.chunk_start_offset, end, end + ci.message_index_length, n))
    footer_start = len(data) - 8 - 29
    summary_start = struct.unpack_from("<Q", data, footer_start + 9)[0]
    return header_end, chunks, summary_start


def test_truncation_at_many_offsets_keeps_exact_prefix(capture: Path, frames: list[Frame],
                                                        tmp_path: Path) -> None:
    data = capture.read_bytes()
    size = len(data)
    header_end, chunks, summary_start = _layout(capture)
    assert len(chunks) >= 10
    cuts = set(range(header_end, size, 997))
    for start, end, index_end, _ in chunks:
        cuts |= {start, start + 1, end - 1, end, end + 1, index_end}
    cuts |= {header_end, summary_start - 1, summary_start, summary_start + 1, size - 37,
             size - 8, size - 1}
    previous = -1
    cut_file = tmp_path / "cut.mcap"
    for cut in sorted(c for c in cuts if header_end <= c < size):
        expected_n = sum(n for _, end, _, n in chunks if end <= cut)
        cut_file.write_bytes(data[:cut])
        with pytest.warns(TruncatedCaptureWarning) as record_:
            got = list(CaptureReader(cut_file).frames())
        message = str(record_[0].message)
        assert str(cut_file) in message and "cut off at byte" in message
        assert len(got) == expected_n, f"cut at {cut}"
        assert got == [replayed(f) for f in frames[:expected_n]], f"cut at {cut}"
        assert len(got) >= previous
        previous = len(got)
        meta = info(cut_file)
        assert meta["complete"] is False and meta["frames"] == expected_n
        assert meta["cut_at"] is not None and meta["cut_at"] <= cut
        assert meta["method"] == "scan"
    assert previous == len(frames)  # cuts inside the summary keep every frame
    assert read_all(capture) == [replayed(f) for f in frames]


def test_cut_inside_header_is_not_a_capture(capture: Path, tmp_path: Path) -> None:
    data = capture.read_bytes()
    header_end = _layout(capture)[0]
    cut_file = tmp_path / "h.mcap"
    for cut in range(header_end):
        cut_file.write_bytes(data[:cut])
        with pytest.raises(CaptureFormatError, match=re.escape(str(cut_file))):
            list(CaptureReader(cut_file).frames())


def test_corrupt_chunk_stops_there(capture: Path, frames: list[Frame], tmp_path: Path) -> None:
    data = bytearray(capture.read_bytes())
    _, chunks, _ = _layout(capture)
    k = len(chunks) // 2
    start, end, _, _ = chunks[k]
    data[start + 53 + (end - start - 53) // 2] ^= 0xFF  # inside the compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    expected_n = sum(n for _, _, _, n in chunks[:k])
    with pytest.warns(TruncatedCaptureWarning, match="cut off at byte"):
        got = list(CaptureReader(bad).frames())
    assert got == [replayed(f) for f in frames[:expected_n]]


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_killed_recorder_loses_at_most_the_open_chunk(tmp_path: Path, encoding: str) -> None:
    path = tmp_path / "killed.mcap"
    script = (
        "import os, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from helpers import make_frames\n"
        "from drivers.capture import CaptureWriter\n"
        f"w = CaptureWriter({str(path)!r}, chunk_size={SMALL_CHUNK}, encoding={encoding!r})\n"
        "w.open()\n"
        "for f in make_frames(40): w.write_frame(f)\n"
        "os._exit(0)  # like SIGKILL: no close(), no interpreter cleanup\n")
    subprocess.run([sys.executable, "-c", script], check=True, timeout=120)
    with pytest.warns(TruncatedCaptureWarning):
        got = list(CaptureReader(path).frames())
    # each frame is 4-6 KiB uncompressed, so the open chunk holds at most two frames
    assert 40 - 3 <= len(got) < 40
    assert got == [replayed(f) for f in make_frames(40)[:len(got)]]


def _foreign_mcap(path: Path, profile: str) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    return path


@pytest.mark.parametrize("kind", ["hostname", "empty", "random", "png", "ros2", "no_frame"])
def test_garbage_is_a_capture_format_error(tmp_path: Path, kind: str) -> None:
    path = tmp_path / f"{kind}.mcap"
    if kind == "hostname":
        path = Path("/etc/hostname")
        if not path.is_file():
            pytest.skip("no /etc/hostname here")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, np.uint8).tobytes())
    elif kind == "png":
        path.write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    elif kind == "ros2":
        _foreign_mcap(path, "ros2")
    else:
        _foreign_mcap(path, PROFILE)
    with pytest.raises(CaptureFormatError, match=re.escape(str(path))) as exc:
        list(CaptureReader(path).frames())
    assert "\n" not in str(exc.value) and "not an edge-app capture" in str(exc.value)
    with pytest.raises(CaptureFormatError, match=re.escape(str(path))):
        info(path)
    with pytest.raises(CaptureFormatError, match=re.escape(str(path))):
        info(path, scan=True)
    source = create_source(f"replay:{path}")
    with pytest.raises(CaptureFormatError, match=re.escape(str(path))):
        source.open()  # the header is checked at open; a missing /frame channel when read
        list(source.frames())


def test_missing_file_and_directory(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mcap"
    with pytest.raises(SourceNotFound, match=re.escape(str(missing))):
        create_source(str(missing)).open()
    with pytest.raises(SourceNotFound, match=re.escape(str(missing))):
        info(missing)
    with pytest.raises(CaptureFormatError, match="directory"):
        info(tmp_path)


# --- replay source ----------------------------------------------------------------------------

def _timed_frames(n: int, spacing_ns: int) -> list[Frame]:
    return [make_frame(i, t_ns=T0_NS + i * spacing_ns, depth=False, color=False)
            for i in range(n)]


def test_replay_source_lifecycle(capture: Path, frames: list[Frame]) -> None:
    src = create_source(f"replay:{capture}")
    assert isinstance(src, ReplaySource) and src.kind == "replay"
    with pytest.raises(SourceStateError, match="new"):
        src.frames()
    with src:
        assert list(src.frames()) == [replayed(f) for f in frames]
        it = src.frames()
        next(it)
    assert src.state == "closed"
    assert list(it) == []  # closing the source ends its iterators
    with pytest.raises(SourceStateError, match="closed"):
        src.frames()
    with pytest.raises(SourceStateError, match="closed"):
        src.open()
    src.close()  # safe twice
    with pytest.raises(InvalidOption, match="speed"):
        create_source(f"replay:{capture}", speed=0).open()


def test_record_refuses_a_closed_source(tmp_path: Path) -> None:
    src = ListSource(make_frames(2))
    src.close()
    with pytest.raises(SourceStateError, match="closed"):
        record(src, tmp_path / "x.mcap", progress=False)
    w = CaptureWriter(tmp_path / "w.mcap")
    with pytest.raises(SourceStateError, match="new"):
        w.write_frame(make_frame(0))
    with w:
        pass
    with pytest.raises(SourceStateError, match="closed"):
        w.write_frame(make_frame(0))
    w.close()


def test_record_any_source(tmp_path: Path) -> None:
    frames = make_frames(7)
    n = record(ListSource(frames), tmp_path / "r.mcap", max_frames=5, progress=False)
    assert n == 5
    assert read_all(tmp_path / "r.mcap") == [replayed(f) for f in frames[:5]]
    assert record(ListSource(frames), tmp_path / "all.mcap", progress=False) == 7


def test_realtime_paces_to_timestamps(tmp_path: Path) -> None:
    path = write(tmp_path / "rt.mcap", _timed_frames(10, 50_000_000))
    started = time.monotonic()
    with create_source(str(path), realtime=True) as src:
        got = list(src.frames())
    assert len(got) == 10 and time.monotonic() - started >= 0.4
    started = time.monotonic()
    with create_source(str(path), realtime=True, speed=2.0) as src:
        assert len(list(src.frames())) == 10
    assert time.monotonic() - started >= 0.2
    started = time.monotonic()
    with create_source(str(path)) as src:  # default: as fast as possible
        list(src.frames())
    assert time.monotonic() - started < 0.4


def test_loop_keeps_time_and_seq_increasing(tmp_path: Path) -> None:
    spacing = 50_000_000
    original = _timed_frames(5, spacing)
    path = write(tmp_path / "loop.mcap", original)
    with create_source(f"replay:{path}", loop=True) as src:
        got = list(itertools.islice(src.frames(), 12))
    assert [f.seq for f in got] == list(range(12))
    assert [f.t_ns for f in got] == [T0_NS + i * spacing for i in range(12)]
    assert dataclasses.replace(got[7], seq=2, t_ns=original[2].t_ns) == replayed(original[2])


def test_seek_skips_the_start(tmp_path: Path) -> None:
    spacing = 50_000_000
    original = _timed_frames(10, spacing)
    path = write(tmp_path / "seek.mcap", original)
    with create_source(f"replay:{path}", seek_s=0.2) as src:
        assert list(src.frames()) == [replayed(f) for f in original[4:]]
    with create_source(f"replay:{path}", seek_s=0.2, loop=True) as src:
        got = list(itertools.islice(src.frames(), 8))
    assert [f.seq for f in got] == [4, 5, 6, 7, 8, 9, 10, 11]
    with create_source(f"replay:{path}", seek_s=99.0) as src:
        assert list(src.frames()) == []


def test_truncated_replay_warns_once_when_looping(capture: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(capture.read_bytes()[: capture.stat().st_size // 2])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with create_source(str(cut), loop=True) as src:
            got = list(itertools.islice(src.frames(), 40))
    assert len(got) == 40
    assert [w.category for w in caught] == [TruncatedCaptureWarning]


# --- CLI --------------------------------------------------------------------------------------



def test_cli_capture_info(cli: Callable[[list[str]], int], capture: Path, tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["capture", "info", str(capture), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 30 and out["complete"] is True and TOPIC_FRAME in out["channels"]
    assert cli(["capture", "info", str(capture)]) == 0
    text = capsys.readouterr().out
    assert "30 frames" in text and f"encoding  {out['encoding']}" in text
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(capture.read_bytes()[:20000])
    assert cli(["capture", "info", str(cut), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["complete"] is False and out["frames"] < 30
    assert cli(["capture", "info", "/etc/hostname"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/etc/hostname" in err and "not an edge-app capture" in err
    assert cli(["capture", "info", str(tmp_path / "missing.mcap")]) == 1
    assert "missing.mcap" in capsys.readouterr().err


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_record_stopped_by_a_signal_finalizes_the_capture(tmp_path: Path, sig: str) -> None:
    """A real ``edge-app record`` process, stopped by a real signal while it records an endless
    enough source (1000 sequences of 300 frames; about a minute to record at full speed),
    exits 0 with a complete capture of every frame it says it wrote, SIGTERM as Ctrl-C (both
    stop between two frames: a KeyboardInterrupt inside the writer once cut a chunk)."""
    import signal

    from drivers.skeleton_dataset import DatasetWriter, SequenceInfo

    root = tmp_path / "ds"
    rng = np.random.default_rng(3)
    with DatasetWriter(root, "long", "canonical15", 30.0) as w:
        w.add(SequenceInfo("s0000", "walk", "1", "1"),
              rng.normal(0, 1, (300, 15, 3)).astype(np.float32))
    rows = [f"s{i:04d},walk,1,1" for i in range(1000)]
    for i in range(1, 1000):  # the same joints under 999 more ids
        (root / "joints" / f"s{i:04d}.npy").symlink_to(root / "joints" / "s0000.npy")
    (root / "sequences.csv").write_text("id,label,subject,episode\n" + "\n".join(rows) + "\n")
    out = tmp_path / "x.mcap"
    root_dir = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-m", "edge_app.cli", "record", "--source",
                             f"dataset:{root}", "--out", str(out), "--no-progress"],
                            cwd=root_dir, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 60
    while (not out.exists() or out.stat().st_size < 200_000) and time.monotonic() < deadline:
        time.sleep(0.05)  # recording: chunks are reaching the file
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(getattr(signal, sig))
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    m = re.fullmatch(r"(\d+) frames written to (.+)\n", stdout)
    assert m is not None and m.group(2) == str(out), stdout
    n = int(m.group(1))
    assert 0 < n < 300_000
    got = info(out)
    assert got["complete"] is True and got["frames"] == n
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedCaptureWarning)  # not cut inside a chunk
        frames = list(CaptureReader(out).frames())
    assert [f.seq for f in frames] == list(range(n))


# --- the two encodings ------------------------------------------------------------------------

DATA = Path(__file__).resolve().parents[1] / "edge_app" / "data"


def _summary(path: Path) -> Summary:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return summary


def test_protobuf_channels_carry_foxglove_sdk_schemas(tmp_path: Path) -> None:
    """What Foxglove needs to open the file: each image channel declares protobuf with the
    FileDescriptorSet foxglove-sdk itself writes, /skeletons too (SceneUpdate); the joints a
    protobuf schema of their own."""
    from foxglove.messages import CameraCalibration, CompressedImage, RawImage, SceneUpdate
    from google.protobuf import descriptor_pb2

    path = write(tmp_path / "p.mcap", make_frames(2))
    summary = _summary(path)
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, cls in (("/camera/depth", RawImage), ("/camera/color", CompressedImage),
                       ("/camera/calibration", CameraCalibration), ("/skeletons", SceneUpdate)):
        schema = summary.schemas[channels[topic].schema_id]
        sdk = cls.get_schema()
        assert channels[topic].message_encoding == "protobuf"
        assert (schema.name, schema.encoding, schema.data) == (sdk.name, "protobuf", sdk.data)
    skel = summary.schemas[channels["/skeletons/joints"].schema_id]
    files = descriptor_pb2.FileDescriptorSet.FromString(skel.data).file
    assert skel.encoding == "protobuf" and skel.name == "edge_app.Skeletons"
    assert [f.name for f in files] == ["google/protobuf/timestamp.proto",
                                       "edge_app/Skeletons.proto"]
    assert channels[TOPIC_FRAME].message_encoding == "json"
    with path.open("rb") as f:
        meta = next(m for m in make_reader(f).iter_metadata() if m.name == "edge_app.capture")
    assert meta.metadata["encoding"] == "protobuf"


def test_messages_foxglove_sdk_encodes_are_read(tmp_path: Path) -> None:
    """A RawImage, CompressedImage and CameraCalibration encoded by foxglove-sdk (not by us)
    decode to the values that went in."""
    from foxglove.messages import CameraCalibration, CompressedImage, RawImage, Timestamp

    depth = np.random.default_rng(3).integers(0, 65536, (5, 7), dtype=np.uint16)
    raw = RawImage(timestamp=Timestamp(12, 345), frame_id="camera_optical", width=7, height=5,
                   encoding="16UC1", step=14, data=depth.astype("<u2").tobytes()).encode()
    msg = codec.parse("/camera/depth", raw, "protobuf")
    assert codec.message_time(msg) == 12_000_000_345
    assert np.array_equal(codec.depth_of(msg), depth)
    color = np.random.default_rng(4).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    png = cv2.imencode(".png", color)[1].tobytes()
    jpg = CompressedImage(timestamp=Timestamp(1, 2), frame_id="camera_optical", data=png,
                          format="png").encode()
    assert np.array_equal(codec.color_of(codec.parse("/camera/color", jpg, "protobuf")), color)
    k = [525.5, 0.0, 159.5, 0.0, 524.25, 119.5, 0.0, 0.0, 1.0]
    cal = CameraCalibration(timestamp=Timestamp(1, 2), frame_id="camera_optical", width=320,
                            height=240, distortion_model="plumb_bob", D=[0.1, -0.25], K=k,
                            R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=[0.0] * 12).encode()
    assert codec.intrinsics_of(codec.parse("/camera/calibration", cal, "protobuf")) == Intrinsics(
        fx=525.5, fy=524.25, cx=159.5, cy=119.5, width=320, height=240, distortion=(0.1, -0.25))


def test_old_and_new_encodings_hold_the_same(tmp_path: Path) -> None:
    """The same frames in both: the same frames replayed, the same messages (a protobuf
    message's JSON form is the JSON capture's message), the same info but for the encoding;
    the protobuf file is the smaller (no base64)."""
    frames = make_frames(12, size=(48, 64))
    wall_ns = 1_750_000_000_000_000_000
    new = write(tmp_path / "new.mcap", frames, encoding="protobuf", start_wall_ns=wall_ns)
    old = write(tmp_path / "old.mcap", frames, encoding="json", start_wall_ns=wall_ns)
    assert read_all(new) == read_all(old) == [replayed(f) for f in frames]
    assert list(CaptureReader(new).messages()) == list(CaptureReader(old).messages())
    a, b = info(new), info(old)
    assert (a.pop("encoding"), b.pop("encoding")) == ("protobuf", "json")
    assert a.pop("bytes") < b.pop("bytes")
    assert {k: v for k, v in a.items() if k != "path"} == {
        k: v for k, v in b.items() if k != "path"}


def test_skeleton_values_survive_both_encodings(tmp_path: Path) -> None:
    joints = np.array([[np.nan, 0.5, 2.0], [np.inf, -0.0, 1e-30], [-1.5, 3.4e38, 0.1]],
                      np.float32)
    skel = Skeleton(track_id=-3, joint_set="canonical15", joints_m=joints,
                    confidence=np.array([0.0, 1.0, np.nan], np.float32))
    frame = dataclasses.replace(make_frame(0, skeletons=0), skeletons=(skel,))
    got = read_all(write(tmp_path / "p.mcap", [frame]))[0].skeletons[0]
    assert got == skel and got.track_id == -3  # protobuf: exact, inf and NaN kept
    assert np.signbit(got.joints_m[1, 1])
    got = read_all(write(tmp_path / "j.mcap", [frame], encoding="json"))[0].skeletons[0]
    expected = joints.copy()
    expected[1, 0] = np.nan  # JSON has no inf: non-finite is null, read back as NaN
    assert np.array_equal(got.joints_m, expected, equal_nan=True)


def test_a_malformed_protobuf_message_is_one_line(tmp_path: Path) -> None:
    from drivers.capture_codec import channel_spec

    path = tmp_path / "bad.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile=PROFILE, library="test")
        ids = {}
        for topic in ("/camera/depth", TOPIC_FRAME):
            spec = channel_spec(topic, "protobuf")
            sid = w.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
            ids[topic] = w.register_channel(topic, spec.message_encoding, sid)
        w.add_message(ids["/camera/depth"], log_time=1, publish_time=1, data=b"\xff\xff\xff")
        w.add_message(ids[TOPIC_FRAME], log_time=1, publish_time=1, data=json.dumps(
            {"seq": 0, "t_ns": 1, "t_host_ns": 1, "device_id": "d", "channels": ["depth"],
             "depth_registered": False, "intrinsics": False, "meta": {}}).encode())
        w.finish()
    with pytest.raises(CaptureFormatError, match=re.escape(str(path))) as exc:
        list(CaptureReader(path).frames())
    assert "\n" not in str(exc.value) and "corrupt" in str(exc.value)


@pytest.mark.parametrize("name", ["sample.mcap", "sample_utkinect.mcap"])
def test_shipped_json_samples_still_replay(name: str) -> None:
    path = DATA / name
    fast, slow = info(path), info(path, scan=True)
    assert fast["encoding"] == slow["encoding"] == "json" and fast["complete"]
    assert {k: v for k, v in fast.items() if k != "method"} == {
        k: v for k, v in slow.items() if k != "method"}
    frames = list(itertools.islice(CaptureReader(path).frames(), 3))
    assert len(frames) == 3 and all(f.skeletons for f in frames)


def test_cli_record_encoding(cli: Callable[[list[str]], int], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    for enc in ("json", "protobuf"):
        out = tmp_path / f"{enc}.mcap"
        assert cli(["record", "--source", str(DATA / "sample_utkinect.mcap"), "--out", str(out),
                    "--frames", "5", "--encoding", enc, "--no-progress"]) == 0
        assert info(out)["encoding"] == enc and info(out, scan=True)["encoding"] == enc
    capsys.readouterr()
