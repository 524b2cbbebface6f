"""A real Kinect v1 ``.oni`` recording through the ``openni2:`` backend (../shared/real), and the
recording's own records (drivers/oni_file.py).

The recording (see shared/real/README.md): OpenNI 1.x, 12 depth + 12 JPEG color frames, 640x480,
depth registered to color, mirroring on. OpenNI2 answers neither its registration (the file
device keeps no such property) nor un-mirrors it (``setProperty(MIRRORING)`` fails on a file).
Device work runs in a fresh interpreter (tests/test_openni2.py says why).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from helpers import in_subprocess as _in_subprocess

from drivers import oni_file, openni2_lib

ROOT = Path(__file__).resolve().parents[1]

def in_subprocess(code: str, timeout: float = 60.0) -> Any:
    return _in_subprocess(code, timeout)


needs_openni2 = pytest.mark.skipif(
    not openni2_lib.is_available(),
    reason="libOpenNI2 or the openni bindings are absent; apt-get install libopenni2-0 and "
           "pip install openni==2.3.0")


# -- the file's own records (no OpenNI2 needed) -----------------------------------------------
def _record(rtype: int, node: int, fields: bytes, old32: bool) -> bytes:
    head = 24 if old32 else 28
    undo = struct.pack("<I" if old32 else "<Q", 0)
    return struct.pack("<4sIIII", b"NIR\x00", rtype, node, head + len(fields), 0) + undo + fields


def _name(s: str) -> bytes:
    return struct.pack("<I", len(s) + 1) + s.encode() + b"\x00"


def _oni(version: tuple[int, int, int, int], old32: bool) -> bytes:
    major, minor, maintenance, build = version
    out = struct.pack("<4sBBHIQI", b"NI10", major, minor, maintenance, build, 0, 3)
    out += _record(0x0D, 1, _name("Device1") + struct.pack("<I", 1) + b"NONE", old32)
    out += _record(0x05, 1, _name("USBPath") + struct.pack("<I", 16) + b"045e/02ae@29/10\x00",
                   old32)
    out += _record(0x0D, 2, _name("Depth1") + struct.pack("<I", 2) + b"16zT", old32)
    out += _record(0x03, 2, _name("AlternativeViewPoint") + struct.pack("<IQ", 8, 1), old32)
    out += _record(0x03, 2, _name("xnMirror") + struct.pack("<IQ", 8, 1), old32)
    out += _record(0x0D, 3, _name("Image1") + struct.pack("<I", 3) + b"JPEG", old32)
    out += _record(0x03, 3, _name("AlternativeViewPoint") + struct.pack("<IQ", 8, 0), old32)
    out += _record(0x0A, 2, b"frame data that is never parsed", old32)
    out += _record(0x03, 2, _name("AlternativeViewPoint") + struct.pack("<IQ", 8, 0), old32)
    return out


@pytest.mark.parametrize(("version", "old32"), [((1, 0, 1, 0), False), ((1, 0, 0, 5), True)])
def test_records_of_a_hand_built_file(tmp_path: Path, version: tuple[int, int, int, int],
                                      old32: bool) -> None:
    path = tmp_path / "x.oni"
    path.write_bytes(_oni(version, old32))
    info = oni_file.read_info(path)
    assert info.version == version
    assert [(n.name, n.node_type) for n in info.nodes] == [("Device1", 1), ("Depth1", 2),
                                                          ("Image1", 3)]
    depth = info.first(oni_file.NODE_DEPTH)
    assert depth is not None and depth.ints == {"AlternativeViewPoint": 1, "xnMirror": 1}
    assert oni_file.depth_registered(info) is True  # the record after the first frame is not read
    assert oni_file.usb_vendor(info) == "045e"


def test_records_of_a_cut_or_foreign_file(tmp_path: Path) -> None:
    data = _oni((1, 0, 1, 0), False)
    cut = tmp_path / "cut.oni"
    cut.write_bytes(data[: data.index(b"Image1") - 30])  # inside Depth1's properties
    info = oni_file.read_info(cut)
    assert [n.name for n in info.nodes] == ["Device1", "Depth1"]
    assert oni_file.depth_registered(info) is True
    cut.write_bytes(data[: data.index(b"AlternativeViewPoint") - 10])
    assert oni_file.depth_registered(oni_file.read_info(cut)) is None  # says nothing
    other = tmp_path / "other.oni"
    other.write_bytes(b"\x89PNG\r\n" + bytes(100))
    assert oni_file.read_info(other).nodes == ()


def test_records_of_the_real_recording(real_oni: Path) -> None:
    info = oni_file.read_info(real_oni)
    assert info.version == (1, 0, 1, 0)
    depth, image = info.first(oni_file.NODE_DEPTH), info.first(oni_file.NODE_IMAGE)
    assert depth is not None and image is not None
    assert (depth.name, image.name) == ("Depth1", "Image1")
    assert depth.ints["AlternativeViewPoint"] == 1 and image.ints["AlternativeViewPoint"] == 0
    assert depth.ints["xnMirror"] == 1 and image.ints["xnMirror"] == 1
    assert oni_file.depth_registered(info) is True
    assert oni_file.usb_vendor(info) == "045e"  # Microsoft: a Kinect v1


# -- the backend on the real recording ---------------------------------------------------------
_PLAY = """
    import numpy as np
    import cv2
    from drivers import create_source, openni2_lib
    from drivers.openni2 import _depth_mm

    def hole_sides(d):
        # runs of invalid depth >= 16 px wide between two valid pixels over 0.3 m apart:
        # is the nearer surface on the run's left or its right?
        near_left = near_right = 0
        for row in d.astype(np.int32):
            x, w = 0, len(row)
            while x < w:
                if row[x]:
                    x += 1
                    continue
                a = x
                while x < w and not row[x]:
                    x += 1
                if a == 0 or x == w or x - a < 16 or abs(row[a - 1] - row[x]) < 300:
                    continue
                if row[a - 1] < row[x]:
                    near_left += 1
                else:
                    near_right += 1
        return near_left, near_right

    def edge_shift(depth, bgr):
        # the horizontal shift (px) that best lays depth steps on the color image's edges
        d = depth.astype(np.float32)
        ok = (d[:, 1:] > 0) & (d[:, :-1] > 0)
        steps = np.zeros_like(d)
        steps[:, 1:] = ok & (np.abs(np.diff(d, axis=1)) > 100)
        g = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
        edges = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3))
        score = {s: float((np.roll(steps, s, axis=1) * edges)[40:-40, 40:-40].sum())
                 for s in range(-30, 31)}
        return max(score, key=score.get), score

    src = create_source("openni2:PATH" + QUERY)
    with src:
        frames = list(src.frames())
        info = {"registered": src.registered, "by": src.registered_by,
                "mirrored": src.mirrored, "kind": src.kind, "dropped": src.dropped}
    f = frames[0]
    # the first depth frame as OpenNI2 gives it (mirrored), read without the backend
    oni = openni2_lib.load()
    dev = oni.Device.open_file(b"PATH")
    dev.playback.set_repeat_enabled(False)
    raw_stream = dev.create_depth_stream()
    raw_stream.start()
    raw = _depth_mm(oni, raw_stream.read_frame())
    shift, score = edge_shift(f.depth_mm, f.color_bgr)
    out = {
        **info,
        "seq": [x.seq for x in frames],
        "t_ns": [x.t_ns for x in frames],
        "with_color": [x.color_bgr is not None and x.color_bgr.shape == (480, 640, 3)
                       for x in frames],
        "colors_distinct": len({x.color_bgr.tobytes() for x in frames}),
        "registered_flags": sorted({x.depth_registered for x in frames}),
        "depth": [str(f.depth_mm.dtype), list(f.depth_mm.shape)],
        "flipped_of_raw": bool(np.array_equal(f.depth_mm, raw[:, ::-1])),
        "holes": hole_sides(f.depth_mm), "holes_raw": hole_sides(raw),
        "edge_shift": shift, "edge_score_0": score[0], "edge_score_10": score[10],
        "intrinsics": [f.intrinsics.width, f.intrinsics.height, f.intrinsics.fx,
                       f.intrinsics.cx, f.intrinsics.cy],
    }
"""


def _play(path: Path, query: str = "") -> dict[str, object]:
    code = _PLAY.replace("PATH", str(path)).replace("QUERY", repr(query))
    result: dict[str, object] = in_subprocess(code, timeout=60)
    return result


@needs_openni2
def test_real_recording_plays_every_frame_registered_and_unmirrored(real_oni: Path) -> None:
    out = _play(real_oni)
    assert out["seq"] == list(range(1, 13)) and out["dropped"] == 0  # every frame, in order
    t_ns = out["t_ns"]
    assert isinstance(t_ns, list) and t_ns[0] == 11_680_000 and t_ns[-1] == 378_742_000
    assert all(out["with_color"]) and out["colors_distinct"] == 12  # each its own color frame
    assert out["kind"] == "replay"
    # registration: OpenNI2 keeps no property for it; the recording's depth node says so
    assert out["registered"] is True and "AlternativeViewPoint" in str(out["by"])
    assert out["registered_flags"] == [True]
    # ... and the data agrees: depth steps lie on the color image's edges (within the one
    # pixel a step's marker is off by), 2.5 times better than 10 px off (unregistered Kinect
    # depth is tens of pixels off)
    assert abs(int(out["edge_shift"])) <= 1  # type: ignore[call-overload]
    assert float(out["edge_score_0"]) > 2.5 * float(out["edge_score_10"])  # type: ignore[arg-type]
    # mirroring: both streams were recorded mirrored and come out flipped back
    assert out["mirrored"] == {"depth": True, "color": True}
    assert out["depth"] == ["uint16", [480, 640]] and out["flipped_of_raw"] is True
    # left is left: a structured-light camera sees the projector's shadow beside near objects
    # on the side away from the projector. On a Kinect v1 the projector is on the camera's
    # right (seen from the front: projector left, color camera, IR camera right), so in an
    # unmirrored image the wide holes lie left of the nearer surface (nearer surface on the
    # hole's right); the recording as OpenNI2 plays it shows the opposite.
    near_left, near_right = out["holes"]  # type: ignore[misc]
    raw_left, raw_right = out["holes_raw"]  # type: ignore[misc]
    assert near_right > 5 * near_left and raw_left > 5 * raw_right
    # registered depth is in the color image: intrinsics from the Kinect v1 color FOV (62°)
    width, height, fx, cx, cy = out["intrinsics"]  # type: ignore[misc]
    assert (width, height, cx, cy) == (640, 480, 319.5, 239.5)
    assert fx == pytest.approx(640 / (2 * 0.6008606190275604), rel=1e-6)  # tan(31°)


@needs_openni2
def test_depth_registered_option_overrides_and_bad_options_are_refused(real_oni: Path) -> None:
    out = _play(real_oni, "?depth_registered=off")
    assert out["registered"] is False and out["registered_flags"] == [False]
    assert out["by"] == "depth_registered=off"
    out = in_subprocess(f"""
        from drivers import create_source
        out = {{}}
        for q in ("?depth_registered=maybe", "?registered=on", "?depth_registered"):
            try:
                with create_source("openni2:{real_oni}" + q):
                    out[q] = "opened"
            except Exception as exc:
                out[q] = [type(exc).__name__, str(exc)]
    """)
    assert out["?depth_registered=maybe"][0] == "InvalidOption"
    assert "'maybe'" in out["?depth_registered=maybe"][1]
    assert "auto, on, off" in out["?depth_registered=maybe"][1]
    for q in ("?registered=on", "?depth_registered"):
        assert out[q][0] == "InvalidOption" and "depth_registered=VALUE" in out[q][1]


def _edge_app(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "edge_app.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@needs_openni2
def test_edge_app_run_tracks_every_frame_of_the_real_recording(real_oni: Path,
                                                               tmp_path: Path) -> None:
    proc = _edge_app("run", "--source", f"openni2:{real_oni}", "--stats", "s.json",
                     cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["frames"] == 12 and stats["dropped"] == 0 and stats["seq_gaps"] == 0
    tracking = stats["stage_info"]["tracking"]
    assert tracking["tracked"] == 12 and tracking["skipped"] == 0
    assert tracking["error"] is None
    assert "not registered" not in proc.stderr


@needs_openni2
def test_record_the_real_recording_then_replay_it(real_oni: Path, tmp_path: Path) -> None:
    proc = _edge_app("record", "--source", f"openni2:{real_oni}", "--out", "x.mcap",
                     "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "12 frames written to x.mcap" in proc.stdout
    proc = _edge_app("capture", "info", "x.mcap", "--json", cwd=tmp_path)
    info = json.loads(proc.stdout)
    assert info["complete"] is True and info["frames"] == 12
    assert info["messages"]["/camera/depth"] == 12 and info["messages"]["/camera/color"] == 12
    assert info["messages"]["/camera/calibration"] >= 1
    from drivers import create_source

    with create_source(f"replay:{tmp_path / 'x.mcap'}") as src:
        frames = list(src.frames())
    assert [f.seq for f in frames] == list(range(1, 13))
    assert all(f.depth_registered and f.color_bgr is not None for f in frames)
    assert frames[0].intrinsics is not None and frames[0].intrinsics.width == 640
    proc = _edge_app("--replay", "x.mcap", "--stats", "r.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads((tmp_path / "r.json").read_text())
    assert stats["frames"] == 12 and stats["stage_info"]["tracking"]["tracked"] == 12


def test_config_key_reaches_the_source(tmp_path: Path) -> None:
    from edge_app import config
    from edge_app.runtime.build import _source

    p = tmp_path / "c.yaml"
    p.write_text('source: {uri: "openni2:x.oni", depth_registered: "on"}\n')
    cfg = config.load(p)
    assert cfg.source.depth_registered == "on"
    p.write_text("source: {depth_registered: maybe}\n")
    with pytest.raises(config.ConfigError, match=r"source.depth_registered: 'maybe' is not "
                                                 r"allowed; allowed values: 'auto', 'on', 'off'"):
        config.load(p)
    src = _source("openni2:x.oni", False, False, 1.0, cfg.source.depth_registered)
    assert (type(src).__name__, src.depth_registered, src.realtime) == (  # type: ignore[attr-defined]
        "OpenNI2Source", "on", False)
    src = _source("openni2:x.oni?depth_registered=off", True, False, 1.0, "on")
    assert (src.depth_registered, src.realtime) == ("off", True)  # type: ignore[attr-defined]
    live = _source("openni2:", False, False, 1.0, "off")
    assert type(live).__name__ == "SupervisedSource"
    assert live.options == {"options": {"depth_registered": "off"}}  # type: ignore[attr-defined]
