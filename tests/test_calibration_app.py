"""The edge app starts with the file edge-calibrate wrote and uses its zones and T_base_camera;
a file for another camera is refused."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from synthetic_scenes import DemoTruth
from test_calibration_cli import FLAGS, capture, demo  # noqa: F401  (demo is a fixture)

from calibration import load
from calibration.cli import main as calibrate
from drivers.types import Frame
from edge_app.config import from_dict
from edge_app.contact import zone_observations
from edge_app.runtime.build import Overrides, build


def _calibrate(tmp_path: Path, demo: tuple[list[Frame], DemoTruth]) -> tuple[str, Path]:
    frames, _truth = demo
    src = capture(tmp_path / "kitchen.mcap", frames)
    out = tmp_path / "cal.json"
    assert calibrate(["--source", src, "--out", str(out), *FLAGS]) == 0
    return src, out


def test_app_uses_the_calibration_zones(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                        cli: Callable[[Sequence[str]], int],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    src, cal_path = _calibrate(tmp_path, demo)
    cal = load(cal_path)
    zones = zone_observations(cal)
    assert [z.name for z in zones] == ["fridge_door", "pill_shelf"]
    # zones come into the camera frame through T_base_camera: the marker the camera saw
    # (demo truth, base frame) lies in its zone's camera-frame box
    _, truth = demo
    for z, mid in zip(zones, (20, 21), strict=True):
        cam = cal.base_to_camera(np.array(truth.markers[mid]))
        assert z.distance_m(cam) == 0.0
    cfg = from_dict({"calibration": str(cal_path), "tracking": {"enabled": "off"},
                     "detection": {"enabled": "off"}})
    built = build(cfg, Overrides(uri=src))
    contact = [s for s in built.runtime.stages if s.name == "contact"]
    assert contact and len(contact[0].zones) == 2  # type: ignore[attr-defined]
    assert any("2 zones" in n for n in built.notes)
    capsys.readouterr()
    conf = tmp_path / "edge.yaml"
    conf.write_text(f"calibration: {cal_path}\ntracking: {{enabled: 'off'}}\n")
    assert cli(["--replay", src.removeprefix("replay:"), "--config", str(conf)]) == 0
    assert "2 zones" in capsys.readouterr().out


def test_app_refuses_a_calibration_of_another_camera(
        tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
        cli: Callable[[Sequence[str]], int], capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    _, cal_path = _calibrate(tmp_path, demo)
    other = capture(tmp_path / "other.mcap",
                    [Frame(**{**f.__dict__, "device_id": "OTHER-SERIAL"}) for f in frames])
    conf = tmp_path / "edge.yaml"
    conf.write_text(f"calibration: {cal_path}\ntracking: {{enabled: 'off'}}\n")
    capsys.readouterr()
    assert cli(["--replay", other.removeprefix("replay:"), "--config", str(conf)]) != 0
    err = capsys.readouterr().err
    assert "OTHER-SERIAL" in err and "edge-calibrate" in err
