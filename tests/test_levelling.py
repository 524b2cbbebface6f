"""Levelling (issue 26, lever 2): a calibrated camera's pitch and roll are taken out of the
skeletons before recognition, so a robot whose camera looks down at its person sees what a level
camera would, the person's own lean kept."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibration.geometry import attitude_from_up, camera_pose
from calibration.schema import Calibration, save
from drivers.capture import CaptureWriter
from drivers.joints import joint_names
from drivers.replay import CaptureReader
from drivers.types import Intrinsics
from edge_app.config import from_dict
from edge_app.data import sample_capture
from edge_app.recognition.geometry import levelled, tilted, up_from_attitude
from edge_app.runtime.build import Overrides, build

PITCH, ROLL = math.radians(25.0), math.radians(4.0)


def _standing() -> np.ndarray:
    """A hand-made canonical15 person 2.5 m in front of a level camera (y down), upright but
    leaning 10° forward (towards the camera) from the hips up."""
    names = joint_names("canonical15")
    j = np.zeros((len(names), 3), np.float32)
    height = {"head": 0.75, "neck": 0.55, "spine": 0.25, "left_shoulder": 0.5,
              "right_shoulder": 0.5, "left_elbow": 0.25, "right_elbow": 0.25,
              "left_wrist": 0.0, "right_wrist": 0.0, "left_hip": 0.0, "right_hip": 0.0,
              "left_knee": -0.45, "right_knee": -0.45, "left_ankle": -0.9, "right_ankle": -0.9}
    lean = math.radians(10.0)
    for i, n in enumerate(names):
        side = -0.2 if n.startswith("left_") else 0.2 if n.startswith("right_") else 0.0
        h = height[n]
        up = h * math.cos(lean) if h > 0 else h
        toward = -h * math.sin(lean) if h > 0 else 0.0
        j[i] = (side, -up, 2.5 + toward)
    return j


def test_levelled_undoes_the_camera_attitude_and_keeps_the_lean() -> None:
    j = _standing()
    seen = tilted(j, PITCH, ROLL)
    assert not np.allclose(seen, j, atol=0.05)  # the pitched camera sees it otherwise
    back = levelled(seen, up_from_attitude(PITCH, ROLL))
    np.testing.assert_allclose(back, j, atol=1e-5)
    names = joint_names("canonical15")
    head, hip = back[names.index("head")], back[names.index("left_hip")]
    # the 10° lean towards the camera survives: 0.75 m of trunk, 0.13 m nearer the camera
    assert head[2] - 2.5 == pytest.approx(-0.75 * math.sin(math.radians(10.0)), abs=1e-5)
    assert hip[1] == pytest.approx(0.0, abs=1e-5)
    nan = seen.copy()
    nan[3] = np.nan
    assert np.isnan(levelled(nan, up_from_attitude(PITCH, ROLL))[3]).all()


def test_the_calibrations_up_is_the_attitude_it_was_made_with() -> None:
    t = camera_pose(0.3, -0.1, 1.2, math.radians(30.0), PITCH, ROLL)
    cal = Calibration("x", Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480), t)
    np.testing.assert_allclose(cal.up_camera, up_from_attitude(PITCH, ROLL), atol=1e-12)
    assert attitude_from_up(cal.up_camera) == pytest.approx((PITCH, ROLL))


def _events(uri: str, tmp_path: Path, name: str, calibration: str | None,
            level: str = "calibration") -> list[dict[str, Any]]:
    out = tmp_path / f"{name}.jsonl"
    cfg = from_dict({"calibration": calibration, "recognition": {"level": level}})
    b = build(cfg, Overrides(uri=uri, events=str(out), console=False))
    assert b.runtime.run() == 0
    return [{k: e.get(k) for k in ("label", "seq_start", "seq_end", "confidence")}
            for e in map(json.loads, out.read_text().splitlines()) if e["type"] == "action"]


def test_a_pitched_camera_with_its_calibration_gives_the_level_cameras_actions(
        tmp_path: Path) -> None:
    """The UTKinect sample seen by a camera pitched 25° and rolled 4° (every skeleton turned as
    ``tilted`` turns it): replayed with a calibration of that attitude, the same actions at the
    same frames as the level original."""
    src = sample_capture("sample_utkinect.mcap")
    frames = list(CaptureReader(src).frames())
    pitched = tmp_path / "pitched.mcap"
    with CaptureWriter(pitched) as w:
        for f in frames:
            w.write_frame(replace(f, skeletons=tuple(
                replace(s, joints_m=tilted(s.joints_m, PITCH, ROLL)) for s in f.skeletons)))
    cal = save(Calibration(frames[0].device_id, Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
                           camera_pose(0.0, 0.0, 1.2, 0.0, PITCH, ROLL),
                           quality={"reprojection_rms_px": 0.3, "plane_rms_m": 0.01,
                                    "inlier_ratio": 0.9},
                           created="2026-12-22", tool_version="tests"), tmp_path / "cal.json")
    level = _events(f"replay:{src}", tmp_path, "level", None)
    assert len(level) >= 3
    calibrated = _events(f"replay:{pitched}", tmp_path, "calibrated", str(cal))
    assert [(e["label"], e["seq_start"], e["seq_end"]) for e in calibrated] == \
        [(e["label"], e["seq_start"], e["seq_end"]) for e in level]
    np.testing.assert_allclose([e["confidence"] for e in calibrated],
                               [e["confidence"] for e in level], atol=1e-3)
    unlevelled = _events(f"replay:{pitched}", tmp_path, "off", str(cal), level="off")
    assert unlevelled != level  # what the pitch costs without the calibration's attitude
