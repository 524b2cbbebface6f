"""The calibration file: round trip, validation errors that name file, key and way out."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from geometry_refs import points_in_zone, pose_from_matrix, tag_name, zone_in_camera

from calibration import (
    SCHEMA,
    Calibration,
    CalibrationError,
    CalibrationFileError,
    CalibrationNotFound,
    DeviceMismatch,
    SchemaVersionError,
    TaggedObject,
    Zone,
    load,
    save,
)
from calibration.geometry import camera_pose
from drivers.types import Intrinsics

K = Intrinsics(fx=530.0, fy=528.0, cx=322.5, cy=241.0, width=640, height=480,
               distortion=(0.05, -0.12, 0.0005, -0.0004, 0.03))


def make_cal(serial: str = "OAK-123") -> Calibration:
    t = camera_pose(0.1, 0.02, 1.0, math.radians(4), math.radians(22), math.radians(-2))
    return Calibration(
        device_serial=serial, intrinsics=K, T_base_camera=t,
        zones=(Zone("fridge_door", (2.4, -0.7, 0.7), (2.7, -0.4, 1.0)),
               Zone("near", (-0.2, -0.2, 0.5), (0.2, 0.2, 1.5), frame="camera")),
        tagged_objects=(TaggedObject(30, "pill_box", 0.04),),
        quality={"reprojection_rms_px": 0.18, "plane_rms_m": 0.003, "inlier_ratio": 0.91,
                 "pose_reference": "board", "board_views": 3},
        created="2026-12-12T19:40:00+00:00", tool_version="edge-calibrate 0.1.0")


def written(tmp_path: Path, edit: Any = None, name: str = "cal.json") -> Path:
    p = tmp_path / name
    save(make_cal(), p)
    if edit is not None:
        obj = json.loads(p.read_text())
        edit(obj)
        p.write_text(json.dumps(obj))
    return p


def test_round_trip_and_keys(tmp_path: Path) -> None:
    cal = make_cal()
    p = save(cal, tmp_path / "sub" / "cal.json")
    back = load(p, expect_serial="OAK-123")
    assert back == cal
    assert back.T_base_camera.dtype == np.float64 and back.T_base_camera.shape == (4, 4)
    obj = json.loads(p.read_text())
    assert set(obj) == {"schema", "device_serial", "created", "tool_version", "intrinsics",
                        "T_base_camera", "aruco_dictionary", "contact_distance_m", "zones",
                        "tagged_objects", "quality"}
    assert obj["schema"] == SCHEMA == "edge-app-calibration/1"
    assert [f.name for f in tmp_path.joinpath("sub").iterdir()] == ["cal.json"]  # no temp left


def test_frames_and_zone_helpers() -> None:
    cal = make_cal()
    p_cam = np.array([[0.1, -0.2, 2.0], [0.0, 0.0, 1.0]])
    assert np.allclose(cal.base_to_camera(cal.camera_to_base(p_cam)), p_cam)
    assert np.allclose(cal.T_camera_base @ cal.T_base_camera, np.eye(4))
    assert cal.camera_height_m == pytest.approx(1.0)
    pose = pose_from_matrix(cal.T_base_camera)
    assert math.degrees(pose["pitch"]) == pytest.approx(22.0)
    assert math.degrees(pose["roll"]) == pytest.approx(-2.0)
    assert math.degrees(pose["yaw"]) == pytest.approx(4.0)
    # the optical axis of a camera pitched down hits the floor ahead at z = 0
    hit = cal.camera_to_base(np.array([0.0, 0.0, 1.0 / math.sin(math.radians(22))]))
    assert hit[2] == pytest.approx(0.0, abs=0.02)

    fridge = cal.zone("fridge_door")
    inside_cam = cal.base_to_camera(np.array(fridge.center_m))
    assert points_in_zone(cal, fridge, inside_cam[None]).tolist() == [True]
    assert points_in_zone(cal, fridge, p_cam).tolist() == [False, False]
    lo, hi = zone_in_camera(cal, fridge)
    corners = cal.zone_corners_camera(fridge)
    assert np.all(corners >= np.array(lo) - 1e-12) and np.all(corners <= np.array(hi) + 1e-12)
    near = cal.zone("near")
    assert zone_in_camera(cal, near) == (near.min_m, near.max_m)
    assert points_in_zone(cal, near, p_cam).tolist() == [False, True]
    assert tag_name(cal, 30) == "pill_box" and tag_name(cal, 31) is None
    with pytest.raises(KeyError, match="fridge_door"):
        cal.zone("cupboard")


def test_wrong_serial(tmp_path: Path) -> None:
    p = written(tmp_path)
    with pytest.raises(DeviceMismatch) as e:
        load(p, expect_serial="OAK-999")
    msg = str(e.value)
    assert str(p) in msg and "OAK-123" in msg and "OAK-999" in msg and "edge-calibrate" in msg
    assert isinstance(e.value, CalibrationError) and isinstance(e.value, ValueError)


@pytest.mark.parametrize("schema, match", [
    ("edge-app-calibration/0", "not the version"),
    ("edge-app-calibration/2", "not the version"),
    ("something-else/1", "not an edge-app calibration"),
])
def test_stale_or_unknown_schema(tmp_path: Path, schema: str, match: str) -> None:
    p = written(tmp_path, lambda o: o.update(schema=schema))
    with pytest.raises(SchemaVersionError, match=match) as e:
        load(p)
    assert str(p) in str(e.value) and "edge-calibrate" in str(e.value)


def _drop(path: str) -> Any:
    def edit(o: dict[str, Any]) -> None:
        *head, last = path.split(".")
        for key in head:
            o = o[key]
        del o[last]
    return edit


@pytest.mark.parametrize("key", ["device_serial", "intrinsics", "intrinsics.fx",
                                 "T_base_camera", "zones", "quality", "created",
                                 "contact_distance_m", "aruco_dictionary"])
def test_missing_key(tmp_path: Path, key: str) -> None:
    p = written(tmp_path, _drop(key))
    with pytest.raises(CalibrationFileError, match=rf"{key} is missing") as e:
        load(p)
    assert str(p) in str(e.value)


@pytest.mark.parametrize("edit, match", [
    (lambda o: o["intrinsics"].update(fx=float("nan")), r"intrinsics\.fx = nan"),
    (lambda o: o["T_base_camera"][0].__setitem__(3, float("inf")), r"T_base_camera\[0\]\[3\]"),
    (lambda o: o["zones"][0]["min_m"].__setitem__(2, float("-inf")), r"zones\[0\]\.min_m\[2\]"),
    (lambda o: o["quality"].update(plane_rms_m=float("nan")), r"quality\.plane_rms_m"),
])
def test_non_finite_numbers(tmp_path: Path, edit: Any, match: str) -> None:
    p = written(tmp_path, edit)  # json.dumps writes NaN/Infinity, which strict JSON has not
    with pytest.raises(CalibrationFileError, match=r"not (valid JSON|finite)") as e:
        load(p)
    assert str(p) in str(e.value)
    obj = json.loads(p.read_text())  # the same values decoded by a lax reader
    with pytest.raises(CalibrationFileError, match=match):
        from calibration.schema import from_dict
        from_dict(obj, str(p))


@pytest.mark.parametrize("edit, match", [
    (lambda o: o["T_base_camera"][0].__setitem__(0, 2.0), "not a proper rotation"),
    (lambda o: o["T_base_camera"].__setitem__(3, [0, 0, 1, 1]), "last row"),
    (lambda o: o["T_base_camera"].pop(), "4x4"),
    (lambda o: o["zones"][0].update(frame="world"), "use one of base, camera"),
    (lambda o: o["zones"][0].update(min_m=[3, 0, 0]), "min_m .* above max_m"),
    (lambda o: o["zones"].append(dict(o["zones"][0])), "name 'fridge_door' twice"),
    (lambda o: o["intrinsics"].update(width=-640), r"intrinsics\.width = -640 must be > 0"),
    (lambda o: o["intrinsics"].update(distortion=[0.1, 0.2]), "2 coefficients"),
    (lambda o: o["tagged_objects"][0].update(size_m=0), "size_m = 0 must be > 0"),
    (lambda o: o.update(contact_distance_m="10cm"), "contact_distance_m = '10cm' is not a num"),
    (lambda o: o.update(created="yesterday"), "not an ISO 8601 date"),
])
def test_bad_values(tmp_path: Path, edit: Any, match: str) -> None:
    p = written(tmp_path, edit)
    with pytest.raises(CalibrationFileError, match=match) as e:
        load(p)
    assert str(e.value).startswith(str(p))


def test_not_found_and_not_json(tmp_path: Path) -> None:
    with pytest.raises(CalibrationNotFound, match="edge-calibrate --source URI --out") as e:
        load(tmp_path / "none.json")
    assert isinstance(e.value, FileNotFoundError)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CalibrationFileError, match="not valid JSON"):
        load(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(CalibrationFileError, match="not a JSON object"):
        load(bad)


def test_save_refuses_invalid_and_keeps_the_old_file(tmp_path: Path) -> None:
    p = written(tmp_path)
    before = p.read_bytes()
    broken = make_cal()
    broken.T_base_camera[0, 0] = float("nan")
    with pytest.raises(CalibrationFileError, match="not written"):
        save(broken, p)
    assert p.read_bytes() == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["cal.json"]
