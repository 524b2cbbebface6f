"""The ``openni2:`` backend against the real OpenNI2 library and Debian's DummyDevice driver.

Each test's device work runs in a fresh interpreter that prints JSON and leaves with os._exit:
the DummyDevice crashes inside oniShutdown at interpreter exit (seen with libopenni2-0 2.2.0.33).
Skipped only where libOpenNI2 or the ``openni`` bindings are absent (CI installs both).
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import in_subprocess

from drivers import openni2_lib

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    not openni2_lib.is_available(),
    reason=f"libOpenNI2 or the openni bindings are absent (searched "
           f"{', '.join(map(str, openni2_lib.library_dirs()))}); apt-get install libopenni2-0 "
           "and pip install openni==2.3.0")


def test_dummy_device_frames_through_the_backend() -> None:
    out = in_subprocess("""
        import time
        import numpy as np
        from drivers import create_source
        src = create_source("openni2:dummy")
        frames = []
        with src:
            t0 = time.monotonic()
            for f in src.frames():
                frames.append(f)
                if len(frames) == 12:
                    break
            elapsed = time.monotonic() - t0
            state_open = src.state
        f = frames[-1]
        rgb_raw = None
        out = {
            "state_open": state_open, "state": src.state, "elapsed": elapsed,
            "seq": [x.seq for x in frames], "t_ns": [x.t_ns for x in frames],
            "t_host_ns": [x.t_host_ns for x in frames],
            "depth": [str(f.depth_mm.dtype), list(f.depth_mm.shape), int(f.depth_mm.min()),
                      int(f.depth_mm.max()), bool(f.depth_mm.flags.c_contiguous)],
            "color": [str(f.color_bgr.dtype), list(f.color_bgr.shape)],
            "intrinsics": [f.intrinsics.width, f.intrinsics.height, f.intrinsics.fx,
                           f.intrinsics.cx, f.intrinsics.cy],
            "device_id": f.device_id, "kind": f.source_kind, "registered": f.depth_registered,
            "channels": list(f.channels), "dropped": src.dropped,
        }
    """)
    assert out["state_open"] == "open" and out["state"] == "closed"
    assert out["depth"][:2] == ["uint16", [240, 320]]  # DummyDevice: 320x240, 1 mm units
    assert 0 <= out["depth"][2] < out["depth"][3] <= 10_000  # mm, 0 = invalid
    assert out["depth"][4]
    assert out["color"] == ["uint8", [240, 320, 3]]
    assert out["channels"] == ["depth", "color"]
    seq, t_ns = out["seq"], out["t_ns"]
    assert all(b > a for a, b in itertools.pairwise(seq))
    assert sum(b - a - 1 for a, b in itertools.pairwise(seq)) == out["dropped"]
    # device time: OpenNI2 µs → int ns; 30 fps = 33 ms apart per frame index
    assert all(isinstance(t, int) and t % 1000 == 0 for t in t_ns)
    periods = {(b - a) // (sb - sa) for a, b, sa, sb in zip(t_ns, t_ns[1:], seq, seq[1:],
                                                            strict=False)}
    assert periods == {33_000_000}
    assert all(b >= a for a, b in itertools.pairwise(out["t_host_ns"]))
    assert 0.2 < out["elapsed"] < 3.0  # paced by the device at ~30 fps
    width, height, fx, cx, cy = out["intrinsics"]
    assert (width, height, cx, cy) == (320, 240, 159.5, 119.5)
    assert fx == pytest.approx(320 / (2 * 0.5543090514527692), rel=1e-6)  # tan(58°/2)
    assert out["device_id"] == "Dummy" and out["kind"] == "live"
    assert out["registered"] is False  # the DummyDevice cannot register depth to color


def test_bad_uris_raise_one_clear_error_each(tmp_path: Path) -> None:
    junk = tmp_path / "junk.oni"
    junk.write_bytes(b"not an oni file")
    out = in_subprocess(f"""
        from drivers import create_source
        out = {{}}
        for uri in ["openni2:", "openni2:SER123", "openni2:{tmp_path / 'none.oni'}",
                    "openni2:{junk}"]:
            src = create_source(uri)
            try:
                src.open()
                out[uri] = ["opened"]
            except Exception as exc:
                out[uri] = [type(exc).__name__, [c.__name__ for c in type(exc).__mro__],
                            str(exc), src.state]
    """)
    first = out["openni2:"]
    assert first[0] == "DeviceNotFound" and "LookupError" in first[1]
    assert "no OpenNI2 device found" in first[2] and "udev" in first[2]
    assert "1d27" in first[2] and first[3] == "closed"
    assert out["openni2:SER123"][0] == "DeviceNotFound"
    missing = out[f"openni2:{tmp_path / 'none.oni'}"]
    assert missing[0] == "SourceNotFound" and "none.oni" in missing[2]
    bad = out[f"openni2:{junk}"]
    assert bad[0] == "CaptureFormatError" and "not an OpenNI2 recording" in bad[2]


def test_nite_absent_says_so() -> None:
    out = in_subprocess("""
        from drivers import create_source
        src = create_source("openni2:dummy", nite=True)
        try:
            src.open()
            out = ["opened"]
        except Exception as exc:
            out = [type(exc).__name__, str(exc), src.state]
    """)
    if out == ["opened"]:
        pytest.skip("libNiTE2.so is installed here")
    assert out[0] == "BackendUnavailable" and "libNiTE2.so not found" in out[1]
    assert "pose-model" in out[1] and out[2] == "closed"


def test_supervisor_streams_the_dummy_device() -> None:
    out = in_subprocess("""
        from drivers.supervisor import Supervisor
        records = []
        with Supervisor("openni2:dummy", on_health=lambda h: records.append(h.state)) as sup:
            frames = []
            for f in sup.frames():
                frames.append(f.seq)
                if len(frames) == 5:
                    break
        out = {"frames": frames, "states": records, "serial": sup.serial,
               "reconnects": sup.reconnects}
    """)
    assert len(out["frames"]) == 5
    assert out["states"] == ["connecting", "streaming", "stopped"]
    assert out["serial"] == "Dummy" and out["reconnects"] == 0


def test_creating_a_source_imports_no_sdk() -> None:
    out = in_subprocess("""
        import sys
        import drivers
        drivers.create_source("openni2:dummy")
        drivers.create_source("oak:")
        out = sorted(m for m in sys.modules if m.split(".")[0] in ("openni", "depthai"))
    """)
    assert out == []


def test_edge_app_run_reports_no_device() -> None:
    proc = subprocess.run([sys.executable, "-m", "edge_app.cli", "run", "--source", "openni2:"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert "no OpenNI2 device found" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_hot_unplug_callback_ends_the_stream_with_device_disconnected() -> None:
    # OpenNI2 calls DeviceListener.on_disconnected from its own thread on an unplug; here the
    # callback is invoked by hand with the device's own OniDeviceInfo, as OpenNI2 would.
    out = in_subprocess("""
        from drivers import create_source
        src = create_source("openni2:dummy")
        got, err = [], None
        with src:
            info = src._device.get_device_info()
            try:
                for f in src.frames():
                    got.append(f.seq)
                    if len(got) == 2:
                        src._listener.on_disconnected(info)
            except Exception as exc:
                err = [type(exc).__name__, str(exc)]
        out = {"frames": len(got), "err": err, "state": src.state}
    """)
    assert out["frames"] == 2
    assert out["err"][0] == "DeviceDisconnected" and "unplugged" in out["err"][1]
    assert out["state"] == "closed"


def test_oni_recording_opens_and_never_hangs(tmp_path: Path) -> None:
    # OpenNI2's Recorder writes an .oni from the DummyDevice; Debian's OniFile driver then opens
    # it (frame count right) but delivers no frame, so the backend must end in ReadTimeout
    # naming the file rather than hang (and read frames wherever playback works).
    oni_path = tmp_path / "dummy.oni"
    in_subprocess(f"""
        import time
        from drivers import openni2_lib
        oni = openni2_lib.load()
        dev = oni.Device(b"Dummy")
        depth = dev.create_depth_stream()
        depth.start()
        rec = oni.Recorder({str(oni_path).encode()!r})
        rec.attach(depth)
        rec.start()
        time.sleep(0.5)
        rec.stop()
        rec.close()
        out = None
    """)
    assert oni_path.stat().st_size > 10_000
    out = in_subprocess(f"""
        import time
        from drivers import create_source
        src = create_source("openni2:{oni_path}", timeout_s=0.5)
        t0 = time.monotonic()
        n, err, info = 0, None, None
        try:
            with src:
                info = [src.is_file, src._frames_in_file]
                for f in src.frames():
                    n += 1
                    kind = f.source_kind
        except Exception as exc:
            err = [type(exc).__name__, str(exc)]
        out = {{"n": n, "err": err, "info": info, "elapsed": time.monotonic() - t0}}
    """)
    assert out["info"][0] is True and out["info"][1] > 5
    assert out["elapsed"] < 10
    if out["err"] is not None:
        assert out["err"][0] == "ReadTimeout" and "dummy.oni" in out["err"][1]
    else:
        assert out["n"] == out["info"][1]
