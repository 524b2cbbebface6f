"""``edge-app capture concat``: the shipped sample 4×, different inputs and encodings, events and
detections retimed, other channels and metadata kept, cut-off and bad inputs."""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import PERIOD_NS, T0_NS, make_frame, make_frames, replayed
from helpers import read_capture as read_all
from helpers import write_capture as write
from mcap.reader import make_reader

import drivers.capture_codec as codec
from drivers.capture import CaptureWriter
from drivers.capture_concat import concat
from drivers.errors import (
    CaptureFormatError,
    InvalidOption,
    SourceNotFound,
    TruncatedCaptureWarning,
)
from drivers.replay import CaptureReader, CaptureRecords, info
from drivers.types import Frame

SAMPLE = Path(__file__).resolve().parents[1] / "edge_app" / "data" / "sample.mcap"
SAMPLE_FRAMES = 224


def same_but_time(a: Frame, b: Frame) -> bool:
    """a equals b once b's seq and times are a's."""
    return a == dataclasses.replace(b, seq=a.seq, t_ns=a.t_ns, t_host_ns=a.t_host_ns)


@pytest.fixture(scope="module")
def sample_x4(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("x4") / "x4.mcap"
    from edge_app.cli import main

    assert main(["capture", "concat", str(SAMPLE), "--times", "4", "--out", str(out)]) == 0
    return out


def test_sample_four_times_info(sample_x4: Path) -> None:
    one, four = info(SAMPLE), info(sample_x4)
    assert one["frames"] == SAMPLE_FRAMES
    assert four["frames"] == 4 * SAMPLE_FRAMES and four["complete"] is True
    span_ns = one["t_end_ns"] - one["t_start_ns"]
    period_ns = span_ns // (SAMPLE_FRAMES - 1)  # 33_333_333: the sample is 30 fps
    assert four["t_start_ns"] == one["t_start_ns"]
    assert four["t_end_ns"] - four["t_start_ns"] == 4 * span_ns + 3 * period_ns
    assert four["duration_s"] == pytest.approx(4 * one["duration_s"] + 3 / 30, abs=1e-6)
    counts, old = dict(four["messages"]), dict(one["messages"])
    # today's layout: the old /skeletons is /skeletons/joints and drawn as a SceneUpdate in
    # /skeletons; the calibration (once in the sample) once a second: 29.8 s, 30 or 29 times
    assert counts.pop("/skeletons/joints") == counts.pop("/skeletons") == 4 * old.pop(
        "/skeletons")
    assert old.pop("/camera/calibration") == 1 and counts.pop("/camera/calibration") in (29, 30)
    assert counts == {k: 4 * v for k, v in old.items()}
    assert four["encoding"] == one["encoding"] == "json"  # the input's
    assert four == {**info(sample_x4, scan=True), "method": "summary"}
    with sample_x4.open("rb") as f:
        meta = next(m.metadata for m in make_reader(f).iter_metadata()
                    if m.name == "edge_app.capture")
    assert json.loads(meta["concat_of"]) == [str(SAMPLE)] and meta["concat_times"] == "4"
    assert meta["frames"] == str(4 * SAMPLE_FRAMES) and meta["encoding"] == "json"


def test_sample_four_times_replays_each_pass_unchanged(sample_x4: Path) -> None:
    original = read_all(SAMPLE)
    got = read_all(sample_x4)
    assert len(got) == 4 * SAMPLE_FRAMES
    assert all(b.seq > a.seq and b.t_ns > a.t_ns and b.t_host_ns > a.t_host_ns
               for a, b in itertools.pairwise(got))
    assert [f.seq for f in got] == list(range(4 * SAMPLE_FRAMES))  # the sample's seq is 0..223
    for i, f in enumerate(got):
        o = original[i % SAMPLE_FRAMES]
        assert f.t_ns == o.t_ns + (i // SAMPLE_FRAMES) * (original[-1].t_ns + PERIOD_NS)
        assert same_but_time(f, o), f"frame {i}"  # depth, color, skeletons, intrinsics, meta


def test_each_pass_carries_the_input_bytes(sample_x4: Path) -> None:
    """Images are copied, not re-compressed; log times are wall clock (the sample's, near 0, are
    moved to the time of the concat) and the payload timestamps run with them (every record's
    topic, every 5th record's payload); the sample's /skeletons is /skeletons/joints, drawn in
    /skeletons; the calibration comes once a second."""
    original = [r for r in CaptureRecords(SAMPLE) if r.topic != "/camera/calibration"]
    records = list(CaptureRecords(sample_x4))
    scene = [r for r in records if r.topic == "/skeletons"]
    calibration = [r.t_ns for r in records if r.topic == "/camera/calibration"]
    rest = [r for r in records if r.topic not in ("/skeletons", "/camera/calibration")]
    assert len(rest) == 4 * len(original) and len(scene) == 4 * SAMPLE_FRAMES
    assert {r.spec.schema_name for r in scene} == {"foxglove.SceneUpdate"}
    gaps = [b - a for a, b in itertools.pairwise(calibration)]
    assert all(1_000_000_000 <= g < 1_000_000_000 + PERIOD_NS + 2 for g in gaps)
    pass_ns = read_all(SAMPLE)[-1].t_ns + PERIOD_NS
    offset = rest[0].t_ns - original[0].t_ns
    assert offset > codec.WALL_CLOCK_MIN_NS
    for i, r in enumerate(rest):
        o = original[i % len(original)]
        k = i // len(original)
        assert r.topic == {"/skeletons": "/skeletons/joints"}.get(o.topic, o.topic)
        assert r.t_ns == o.t_ns + offset + k * pass_ns
        if i % 5 == 0 and r.topic in codec.CODED_TOPICS:
            a, b = codec.parse(r.topic, r.data, "json"), codec.parse(r.topic, o.data, "json")
            assert codec.message_time(a) == r.t_ns and codec.message_time(b) == o.t_ns
            if r.topic in ("/camera/depth", "/camera/color"):
                assert a.data == b.data
            else:
                assert a.t_ns == b.t_ns + k * pass_ns  # the stream time
        elif r.topic == "/frame":
            index = json.loads(r.data)
            assert index["timestamp"] == codec.stamp(r.t_ns) and r.sequence == index["seq"]
            assert index["t_ns"] == json.loads(o.data)["t_ns"] + k * pass_ns


def test_two_inputs_and_encodings(tmp_path: Path) -> None:
    """A protobuf capture then a JSON one with other times, seq (with a gap) and device: the
    second starts one period of the first after it; transcoding keeps every frame."""
    a_frames = make_frames(5)
    b_frames = [make_frame(100 + i + (i > 1), t_ns=5_000_000_000 + i * 50_000_000,
                           device_id="other", rng=None) for i in range(4)]
    a = write(tmp_path / "a.mcap", a_frames)
    b = write(tmp_path / "b.mcap", b_frames, encoding="json")
    for enc, expected in ((None, "protobuf"), ("json", "json")):
        out = tmp_path / f"ab_{enc}.mcap"
        r = concat([a, b], out, encoding=enc)  # type: ignore[arg-type]
        assert (r.frames, r.segments, r.encoding) == (9, 2, expected)
        got = read_all(out)
        assert got[:5] == [replayed(f) for f in a_frames]
        assert [f.seq for f in got] == [0, 1, 2, 3, 4, 5, 6, 8, 9]
        t_b0 = a_frames[-1].t_ns + PERIOD_NS
        assert [f.t_ns for f in got[5:]] == [t_b0 + f.t_ns - b_frames[0].t_ns for f in b_frames]
        host_b0 = max(f.t_host_ns for f in a_frames) + PERIOD_NS
        assert got[5].t_host_ns == host_b0
        assert all(same_but_time(g, replayed(f)) for g, f in zip(got[5:], b_frames,
                                                                   strict=True))
        meta = info(out)
        assert meta["encoding"] == expected and meta["device_ids"] == ["other", "sim:0"]
        assert meta["messages"]["/camera/calibration"] == 1  # b's is a's again, < 1 s on
        assert info(out, scan=True)["encoding"] == expected


def test_events_detections_other_channels_and_metadata(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    spec = codec.ChannelSpec("x.Note", "jsonschema", b"{}", "json")
    f0, f1 = make_frame(0), make_frame(1)
    wall_ns = 1_750_000_000_000_000_000  # f0's log time; the others follow by the host clock
    with CaptureWriter(path, start_wall_ns=wall_ns) as w:
        w.write_frame(f0)
        w.write_detections(T0_NS + 1, {"t_ns": T0_NS, "objects": [{"label": "cup"}]})
        w.write_event(T0_NS + 2, {"id": "R-1-1", "type": "action", "t_start_ns": T0_NS,
                                  "t_end_ns": T0_NS + PERIOD_NS, "seq_start": 0, "seq_end": 1,
                                  "t_mono_ns": 77, "label": "drink"})
        w.write_foreign("/notes", spec, T0_NS + 3, b'{"note": "as it is"}')
        w.write_frame(f1)
        w.write_event(T0_NS + PERIOD_NS + 5, {"id": "R-1-2", "type": "heartbeat"})
        w.add_metadata("site", {"room": "kitchen"})
    out = tmp_path / "e2.mcap"
    concat([path], out, times=2)
    shift = 2 * PERIOD_NS  # two frames PERIOD_NS apart, then one period
    host_shift = f1.t_host_ns + PERIOD_NS - f0.t_host_ns  # host times have their own jitter
    events = [m.data for m in CaptureReader(out).messages(["/events"])]
    assert [e["id"] for e in events] == ["R-1-1", "R-1-2", "R-1-1#2", "R-1-2#2"]
    assert events[2] == {**events[0], "id": "R-1-1#2", "t_start_ns": T0_NS + shift,
                         "t_end_ns": T0_NS + PERIOD_NS + shift, "seq_start": 2, "seq_end": 3,
                         "t_mono_ns": 77 + host_shift}
    dets = list(CaptureReader(out).messages(["/detections"]))
    # logged at the wall-clock time of their stream time (f0's offset), then by the log shift
    # of the second pass: f1's log time + one period - f0's, which follows the host clock
    assert [(d.t_ns, d.data["t_ns"]) for d in dets] == [
        (wall_ns + 1, T0_NS), (wall_ns + 1 + host_shift, T0_NS + shift)]
    notes = list(CaptureReader(out).messages(["/notes"]))  # logged at the time given
    assert [(n.t_ns, n.data) for n in notes] == [(T0_NS + 3, {"note": "as it is"}),
                                                 (T0_NS + 3 + host_shift, {"note": "as it is"})]
    with out.open("rb") as f:
        metadata = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    assert ("site", {"room": "kitchen"}) in metadata
    assert [name for name, _ in metadata].count("site") == 1
    assert len(read_all(out)) == 4


def test_a_cut_off_input_gives_its_complete_frames(tmp_path: Path) -> None:
    frames = make_frames(30)
    whole = write(tmp_path / "whole.mcap", frames, chunk_size=8 * 1024)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    with pytest.warns(TruncatedCaptureWarning):
        kept = len(list(CaptureReader(cut).frames()))
    out = tmp_path / "out.mcap"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = concat([cut, whole], out, times=2)
    assert [w.category for w in caught] == [TruncatedCaptureWarning]  # once, not per pass
    assert str(cut) in str(caught[0].message) and f"kept {kept} complete" in str(
        caught[0].message)
    assert r.frames == 2 * (kept + 30)
    got = read_all(out)  # complete: no warning
    assert info(out)["complete"] is True
    assert [f.seq for f in got] == list(range(2 * (kept + 30)))
    assert all(same_but_time(g, replayed(f)) for g, f in zip(
        got, (frames[:kept] + frames) * 2, strict=True))


def test_bad_inputs_are_one_line(cli: Callable[[list[str]], int], tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    good = write(tmp_path / "good.mcap", make_frames(2))
    out = tmp_path / "out.mcap"
    png = tmp_path / "image.mcap"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    for bad, expected in ((tmp_path / "missing.mcap", "no such capture file"),
                          (png, "not an edge-app capture"), (tmp_path, "directory")):
        assert cli(["capture", "concat", str(good), str(bad), "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(bad) in err and expected in err, err
        assert not out.exists() and not list(tmp_path.glob("*.partial"))
    assert cli(["capture", "concat", str(good), "--out", str(good), "--force"]) == 1
    assert "also an input" in capsys.readouterr().err
    assert cli(["capture", "concat", str(good), "--out", str(out)]) == 0
    assert "2 frames" in capsys.readouterr().out
    assert cli(["capture", "concat", str(good), "--out", str(out)]) == 1
    assert "--force" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli(["capture", "concat", str(good), "--out", str(out), "--times", "0"])
    assert exc.value.code == 2 and "count >= 1" in capsys.readouterr().err
    with pytest.raises(InvalidOption, match="times"):
        concat([good], out, times=0)
    with pytest.raises(SourceNotFound, match=re.escape(str(tmp_path / "nope.mcap"))):
        concat([tmp_path / "nope.mcap"], tmp_path / "x.mcap")
    with pytest.raises(CaptureFormatError, match="not an edge-app capture"):
        concat([png], tmp_path / "x.mcap")
