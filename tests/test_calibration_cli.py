"""``edge-calibrate --source replay:FILE`` on synthetic captures (drivers.capture.CaptureWriter):
the file and report match the ground truth; bad input gives one line, exit 1 and no file."""

from __future__ import annotations

import io
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from geometry_refs import points_in_zone, pose_from_matrix
from synthetic_scenes import (
    DemoTruth,
    board_view_pose,
    demo_scene,
    make_frame,
)

from calibration import load
from calibration.boards import Board
from calibration.cli import main
from drivers.capture import CaptureWriter
from drivers.types import Frame

FLAGS = ["--board", "charuco", "--squares", "7x5", "--square-mm", "100", "--marker-mm", "75",
         "--board-at", "1.7,0.35,-90", "--zone", "fridge_door=20:100", "--zone", "pill_shelf=21",
         "--tag", "30=pill_box", "--tag", "31=cup:50", "--non-interactive", "--quiet"]


@pytest.fixture(scope="module")
def demo() -> tuple[list[Frame], DemoTruth]:
    """Three frames of the demo kitchen (static camera, fresh noise each)."""
    scene, truth = demo_scene()
    rng = np.random.default_rng(11)
    frames = []
    for i in range(3):
        color, depth, _ = scene.render(truth.intrinsics, truth.T_base_camera, rng=rng)
        frames.append(make_frame(i, color, depth, truth.intrinsics, truth.serial))
    return frames, truth


def capture(path: Path, frames: list[Frame]) -> str:
    with CaptureWriter(path) as w:
        for f in frames:
            w.write_frame(f)
    return f"replay:{path}"


def check_pose(cal_t: np.ndarray, truth: DemoTruth) -> dict[str, float]:
    got = pose_from_matrix(cal_t)
    want = pose_from_matrix(truth.T_base_camera)
    assert abs(got["z"] - truth.height_m) < 0.01
    for a in ("pitch", "roll", "yaw"):
        assert abs(math.degrees(got[a] - want[a])) < 0.5, a
    assert abs(got["x"] - want["x"]) < 0.02 and abs(got["y"] - want["y"]) < 0.02
    return got


def test_done_when_file_and_report_match_ground_truth(
        tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
        capsys: pytest.CaptureFixture[str]) -> None:
    frames, truth = demo
    src = capture(tmp_path / "kitchen.mcap", frames)
    out_dir = tmp_path / "cal"
    out_dir.mkdir()
    rc = main(["--source", src, "--out", str(out_dir), *FLAGS])
    assert rc == 0, capsys.readouterr().err
    path = out_dir / f"{truth.serial}.json"
    cal = load(path, expect_serial=truth.serial)  # what the edge app does at start
    got = check_pose(cal.T_base_camera, truth)
    q = cal.quality
    assert q["pose_reference"] == "board" and q["intrinsics_source"] == "factory"
    assert float(q["camera_height_m"]) == pytest.approx(got["z"])
    assert float(q["reprojection_rms_px"]) < 0.5
    assert 0.85 < float(q["inlier_ratio"]) <= 1.0
    assert 0.001 < float(q["plane_rms_m"]) < 0.01
    assert float(q["depth_noise_mm_at_1m"]) == pytest.approx(1.5, rel=0.25)
    assert abs(float(q["registration_median_mm"])) < 3.0
    assert abs(float(q["depth_scale_error"])) < 0.005
    assert cal.intrinsics == truth.intrinsics
    assert 0.05 <= cal.contact_distance_m <= 0.30
    assert cal.contact_distance_m == q["contact_distance_suggested_m"]
    for name, mid in (("fridge_door", 20), ("pill_shelf", 21)):
        zone = cal.zone(name)
        assert np.allclose(zone.center_m, truth.markers[mid], atol=0.03), name
        assert np.allclose(np.subtract(zone.max_m, zone.min_m), 0.30)
        # the marker, seen by the camera, lies in its zone
        cam = cal.base_to_camera(np.array(truth.markers[mid]))
        assert points_in_zone(cal, zone, cam[None]).all()
    assert [(t.marker_id, t.name, t.size_m) for t in cal.tagged_objects] == \
        [(30, "pill_box", 0.04), (31, "cup", 0.05)]
    assert cal.tool_version.startswith("edge-calibrate ")

    report = path.with_suffix(".png")
    import matplotlib.image as mpimg

    img = mpimg.imread(report)
    assert img.shape[0] > 600 and img.shape[1] > 1200
    assert sorted(p.name for p in out_dir.iterdir()) == [f"{truth.serial}.json",
                                                         f"{truth.serial}.png"]


def test_serial_template_and_report_flag(tmp_path: Path,
                                         demo: tuple[list[Frame], DemoTruth]) -> None:
    frames, truth = demo
    src = capture(tmp_path / "c.mcap", frames[:1])
    out = tmp_path / "etc" / "{serial}.json"
    rc = main(["--source", src, "--out", str(out), "--report", str(tmp_path / "r.png"),
               "--contact-m", "0.08", "--frames", "1", *FLAGS[:10], "--non-interactive",
               "--quiet"])
    assert rc == 0
    cal = load(tmp_path / "etc" / f"{truth.serial}.json")
    assert cal.contact_distance_m == 0.08 and cal.zones == ()
    assert (tmp_path / "r.png").stat().st_size > 10_000
    check_pose(cal.T_base_camera, truth)


def _fails(tmp_path: Path, frames: list[Frame], capsys: pytest.CaptureFixture[str],
           *extra: str) -> str:
    src = capture(tmp_path / "bad.mcap", frames)
    out = tmp_path / "out"
    out.mkdir()
    rc = main(["--source", src, "--out", str(out / "cal.json"), *FLAGS, *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 1
    assert list(out.iterdir()) == []  # no file, no report, no temp file
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("edge-calibrate: "), err
    return lines[0]


def test_no_board_visible(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                          capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    blank = [replace(f, color_bgr=np.full_like(f.color_bgr, 140)) for f in frames[:2]]
    msg = _fails(tmp_path, blank, capsys)
    assert "no charuco board (7x5 squares) in any of 2 frames" in msg


def test_wrong_board_size_is_no_board(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                      capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    msg = _fails(tmp_path, frames[:1], capsys, "--squares", "5x7")
    assert "no charuco board (5x7 squares)" in msg


def test_too_few_valid_depth_pixels(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                    capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    rng = np.random.default_rng(0)
    sparse = []
    for f in frames[:2]:
        assert f.depth_mm is not None
        d = f.depth_mm.copy()
        d[rng.random(d.shape) < 0.96] = 0
        sparse.append(replace(f, depth_mm=d))
    msg = _fails(tmp_path, sparse, capsys)
    assert "depth pixels" in msg and "are valid" in msg


def test_floor_not_the_dominant_plane(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The robot parked 1.75 m from a wall: the board on the floor is seen, the wall dominates."""
    scene, truth = demo_scene(wall_x_m=1.75)
    color, depth, _ = scene.render(truth.intrinsics, truth.T_base_camera,
                                   rng=np.random.default_rng(1))
    frame = make_frame(0, color, depth, truth.intrinsics, truth.serial)
    msg = _fails(tmp_path, [frame], capsys, "--zone", "x=22")
    assert re.search(r"the dominant plane \(\d+% of the depth\) is tilted \d+°", msg)
    assert "not the floor" in msg


def test_marker_not_found(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                          capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    msg = _fails(tmp_path, frames[:1], capsys, "--zone", "cupboard_high=33")
    assert "marker 33" in msg and "markers seen: 20, 21" in msg


def test_static_board_cannot_re_estimate(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                         capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    msg = _fails(tmp_path, frames, capsys, "--recalibrate")
    assert "only 1 distinct poses (need 5)" in msg and "move and tilt" in msg


@pytest.mark.parametrize("bad, match", [
    (["--zone", "fridge=5"], "one of the ChArUco board's own ids"),
    (["--zone", "nameonly"], "use NAME=MARKER_ID"),
    (["--tag", "x=cup"], "use MARKER_ID=NAME"),
    (["--tag", "20=cup"], "already used"),
    (["--squares", "7by5"], "use COLSxROWS"),
    (["--board", "chessboard"], "--board-at needs --board charuco"),
    (["--board-at", "1,2"], "expected 3 comma-separated numbers"),
    (["--marker-mm", "120"], "smaller than --square-mm"),
])
def test_bad_flags(tmp_path: Path, bad: list[str], match: str,
                   capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["--source", "replay:/nonexistent.mcap", "--out", str(tmp_path / "c.json"),
               *FLAGS, *bad])
    err = capsys.readouterr().err
    assert rc == 1 and match in err and not (tmp_path / "c.json").exists()


def test_missing_capture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["--source", f"replay:{tmp_path / 'none.mcap'}", "--out",
               str(tmp_path / "c.json"), *FLAGS])
    assert rc == 1 and "no such capture file" in capsys.readouterr().err


def test_recalibrate_from_a_waved_board(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """The device's stored focal length is 4% off (reprojection alone cannot see it; the depth
    does): the technician waves the board, then lays it at its mark; the tool re-estimates."""
    scene, truth = demo_scene()
    board = truth.board
    rng = np.random.default_rng(3)
    factory = replace(truth.intrinsics, fx=truth.intrinsics.fx * 1.04,
                      fy=truth.intrinsics.fy * 1.04, distortion=())
    held = [(1.2, 0.5, 0.0, 0.0, 0.0, 0.05), (1.3, -0.3, 0.4, 0.3, 0.25, 0.1),
            (1.1, 0.2, -0.5, -0.2, -0.25, -0.1), (1.4, 0.6, 0.3, 0.1, 0.2, -0.15),
            (1.2, -0.4, -0.3, 1.2, -0.2, 0.15), (1.3, 0.1, 0.6, -0.5, 0.0, -0.2)]
    frames = []
    for i, (d, tx, ty, sp, sx, sy) in enumerate(held):
        hand = demo_scene(board_on_floor=False)[0]
        t_cam_board = board_view_pose(board, d, tx, ty, sp, (sx, sy))
        hand._add(board.image(2500.0, 0.02), truth.T_base_camera @ t_cam_board, 0.02, 2500.0)
        color, depth, _ = hand.render(truth.intrinsics, truth.T_base_camera, rng=rng)
        frames.append(make_frame(i, color, depth, factory, truth.serial))
    for i in range(2):
        color, depth, _ = scene.render(truth.intrinsics, truth.T_base_camera, rng=rng)
        frames.append(make_frame(len(held) + i, color, depth, factory, truth.serial))
    src = capture(tmp_path / "wave.mcap", frames)
    out = tmp_path / "cal.json"
    rc = main(["--source", src, "--out", str(out), *FLAGS])
    assert rc == 0, capsys.readouterr().err
    cal = load(out, expect_serial=truth.serial)
    q = cal.quality
    assert q["intrinsics_source"] == "re-estimated"
    assert float(q["factory_depth_scale_error"]) == pytest.approx(1 / 1.04 - 1, abs=0.01)
    assert abs(float(q["depth_scale_error"])) < 0.01
    assert float(q["inlier_ratio"]) > 0.8  # the waved board is not taken for floor or outliers
    k, true_k = cal.intrinsics, truth.intrinsics
    for name in ("fx", "fy", "cx", "cy"):
        assert abs(getattr(k, name) / getattr(true_k, name) - 1) < 0.01, name
    check_pose(cal.T_base_camera, truth)


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_interactive_session(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                             monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    """A person at the terminal: Enter to gather, a zone typed in, yes to write."""
    frames, truth = demo
    src = capture(tmp_path / "c.mcap", frames[:1])
    monkeypatch.setattr("sys.stdin", _Tty("\nfridge_door=20\n\ny\n"))
    rc = main(["--source", src, "--out", str(tmp_path / "{serial}.json"), *FLAGS[:10]])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "press Enter to gather 30 frames" in err and "add a zone" in err
    assert "write " in err and "step 3/3" in err
    cal = load(tmp_path / f"{truth.serial}.json")
    assert [z.name for z in cal.zones] == ["fridge_door"]
    # answering no writes nothing
    monkeypatch.setattr("sys.stdin", _Tty("\n\nn\n"))
    rc = main(["--source", src, "--out", str(tmp_path / "other.json"), *FLAGS[:10]])
    assert rc == 1 and not (tmp_path / "other.json").exists()
    assert "nothing written" in capsys.readouterr().err


def test_chessboard_without_a_placement(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A plain chessboard on the floor: intrinsics checked, height/pitch/roll from the floor,
    yaw and x/y assumed 0 (and said so)."""
    chess = Board("chessboard", (8, 6), 0.08)
    scene, truth = demo_scene(board=chess)
    color, depth, _ = scene.render(truth.intrinsics, truth.T_base_camera,
                                   rng=np.random.default_rng(4))
    src = capture(tmp_path / "c.mcap", [make_frame(0, color, depth, truth.intrinsics,
                                                   truth.serial)])
    rc = main(["--source", src, "--out", str(tmp_path / "c.json"), "--board", "chessboard",
               "--squares", "8x6", "--square-mm", "80", "--non-interactive", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    cal = load(tmp_path / "c.json")
    got = pose_from_matrix(cal.T_base_camera)
    assert cal.quality["pose_reference"] == "assumed"
    assert got["yaw"] == 0.0 and got["x"] == 0.0 and got["y"] == 0.0
    assert abs(got["z"] - truth.height_m) < 0.01
    assert abs(math.degrees(got["pitch"]) - truth.pitch_deg) < 0.5
    assert abs(math.degrees(got["roll"]) - truth.roll_deg) < 0.5
    assert float(cal.quality["reprojection_rms_px"]) < 0.5


def test_unregistered_depth_is_refused(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    msg = _fails(tmp_path, [replace(f, depth_registered=False) for f in frames[:1]], capsys)
    assert "depth is not registered to color" in msg


def test_the_edge_app_reads_the_zones(tmp_path: Path,
                                      demo: tuple[list[Frame], DemoTruth]) -> None:
    objects = pytest.importorskip("edge_app.contact")
    frames, truth = demo
    src = capture(tmp_path / "c.mcap", frames[:1])
    assert main(["--source", src, "--out", str(tmp_path / "c.json"), *FLAGS]) == 0
    cal = load(tmp_path / "c.json", expect_serial=truth.serial)
    obs = {o.name: o for o in objects.zone_observations(cal)}
    assert set(obs) == {"fridge_door", "pill_shelf"}
    for name, mid in (("fridge_door", 20), ("pill_shelf", 21)):
        marker_cam = cal.base_to_camera(np.array(truth.markers[mid]))
        assert float(obs[name].distance_m(marker_cam)) < 0.05


def test_zones_from_picked_pixels_and_boxes(tmp_path: Path,
                                            demo: tuple[list[Frame], DemoTruth]) -> None:
    """px: one point gives a cube; several (the fridge door's corners) their bounding box; box:
    is taken as it is."""
    from geometry_refs import invert

    from calibration.geometry import project

    frames, truth = demo
    t_cb = invert(truth.T_base_camera)

    def pixel(p_base: tuple[float, float, float]) -> str:
        uv = project(truth.intrinsics, (t_cb[:3, :3] @ np.array(p_base) + t_cb[:3, 3])[None])[0]
        return f"{uv[0]:.1f},{uv[1]:.1f}"

    # the fridge door patch: centre (2.64, -0.55, 0.9), 0.7 m square, facing the robot
    door = [(2.64, -0.55 + dy, 0.9 + dz) for dy in (-0.28, 0.28) for dz in (-0.28, 0.15)]
    src = capture(tmp_path / "c.mcap", frames[:1])
    rc = main(["--source", src, "--out", str(tmp_path / "c.json"), *FLAGS[:10],
               "--zone", f"marker_point=px:{pixel(truth.markers[20])}",
               "--zone", "door=px:" + "/".join(pixel(p) for p in door),
               "--zone", "shelf=box:2.3,0.4,0.3,2.7,0.9,0.8",
               "--zone-pad-m", "0.02", "--non-interactive", "--quiet"])
    assert rc == 0
    cal = load(tmp_path / "c.json")
    assert np.allclose(cal.zone("marker_point").center_m, truth.markers[20], atol=0.03)
    d = cal.zone("door")
    want = np.array(door)
    assert np.allclose(d.min_m, want.min(axis=0) - 0.02, atol=0.03)
    assert np.allclose(d.max_m, want.max(axis=0) + 0.02, atol=0.03)
    s = cal.zone("shelf")
    assert s.min_m == (2.3, 0.4, 0.3) and s.max_m == (2.7, 0.9, 0.8)


def test_depth_of_another_size_is_refused(tmp_path: Path, demo: tuple[list[Frame], DemoTruth],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    frames, _ = demo
    f = frames[0]
    assert f.depth_mm is not None
    msg = _fails(tmp_path, [replace(f, depth_mm=f.depth_mm[:400])], capsys)
    assert "depth is 640x400 but color is 640x480" in msg


def test_out_folder_with_a_trailing_slash_is_created(tmp_path: Path,
                                                     demo: tuple[list[Frame], DemoTruth]) -> None:
    frames, truth = demo
    src = capture(tmp_path / "c.mcap", frames[:1])
    out = tmp_path / "site" / "cal"  # neither folder exists yet
    rc = main(["--source", src, "--out", f"{out}/", "--frames", "1", *FLAGS])
    assert rc == 0
    assert out.is_dir()
    assert sorted(p.name for p in out.iterdir()) == [f"{truth.serial}.json",
                                                     f"{truth.serial}.png"]
    cal = load(out / f"{truth.serial}.json", expect_serial=truth.serial)
    check_pose(cal.T_base_camera, truth)
    assert (out / f"{truth.serial}.png").stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.mcap", "site"]  # no file 'cal'
