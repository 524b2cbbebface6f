"""Intrinsics check and re-estimation on boards rendered from known intrinsics and poses
(ChArUco via cv2.aruco.CharucoDetector, and a plain chessboard); registration check."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from synthetic_scenes import (
    TRUE_INTRINSICS,
    board_view_pose,
    demo_scene,
    render_board_view,
)

from calibration.boards import Board, BoardView
from calibration.errors import BoardNotFound, CalibrationFailed
from calibration.intrinsics import board_pose, reestimate, registration, verify

K = TRUE_INTRINSICS
CHARUCO = Board("charuco", (5, 7), 0.04, 0.03)
CHESS = Board("chessboard", (8, 6), 0.035)
# (distance m, tilt about board x, tilt about board y, spin, shift x, shift y): spread over the
# image and tilted, as a technician would wave the board
POSES = [(0.55, 0.35, 0.0, 0.0, 0.0, 0.0), (0.6, -0.35, 0.2, 0.3, 0.10, 0.05),
         (0.5, 0.0, 0.45, -0.2, -0.12, -0.06), (0.65, 0.25, -0.4, 0.1, 0.12, -0.08),
         (0.5, -0.2, -0.3, 1.4, -0.08, 0.08), (0.7, 0.45, 0.25, -0.4, 0.0, 0.12),
         (0.55, -0.45, -0.1, 0.6, 0.05, -0.12), (0.6, 0.1, 0.5, 0.0, -0.15, 0.0)]


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def charuco_rendered() -> list[tuple[BoardView, np.ndarray]]:
    rng = np.random.default_rng(5)
    out = []
    for i, (d, tx, ty, sp, sx, sy) in enumerate(POSES):
        img, depth = render_board_view(
            CHARUCO, K, board_view_pose(CHARUCO, d, tx, ty, sp, (sx, sy)), rng=rng)
        v = CHARUCO.detect(img, i)
        assert v is not None, f"view {i} not detected"
        out.append((v, depth))
    return out


@pytest.fixture(scope="module")
def charuco_views(charuco_rendered: list[tuple[BoardView, np.ndarray]]) -> list[BoardView]:
    return [v for v, _ in charuco_rendered]


def test_factory_intrinsics_pass_the_check(charuco_views: list[BoardView]) -> None:
    check = verify(charuco_views, K)
    assert check.n_views == len(POSES) and check.n_corners >= 6 * len(POSES)
    assert check.rms_px < 0.3
    for v, t in zip(charuco_views, check.poses, strict=True):
        i = v.frame_index
        d, tx, ty, sp, sx, sy = POSES[i]
        truth = board_view_pose(CHARUCO, d, tx, ty, sp, (sx, sy))
        assert np.linalg.norm(t[:3, 3] - truth[:3, 3]) < 0.002  # 2 mm at 0.5-0.7 m


def test_wrong_intrinsics_fail_and_are_re_estimated(charuco_views: list[BoardView]) -> None:
    factory = replace(K, fx=K.fx * 1.04, fy=K.fy * 0.97, cx=K.cx - 30,
                      distortion=(-0.25, 0.1, 0.0, 0.0, 0.0))
    assert verify(charuco_views, factory).rms_px > 1.2
    est, rms = reestimate(charuco_views, (K.width, K.height), factory)
    assert rms < 0.3
    for name in ("fx", "fy", "cx", "cy"):
        assert rel(getattr(est, name), getattr(K, name)) < 0.01, name
    assert verify(charuco_views, est).rms_px < 0.3
    # without any guess (a device without stored intrinsics)
    est0, _ = reestimate(charuco_views, (K.width, K.height), None)
    assert rel(est0.fx, K.fx) < 0.01 and rel(est0.fy, K.fy) < 0.01


def test_focal_error_shows_in_the_depth_not_the_reprojection(
        charuco_rendered: list[tuple[BoardView, np.ndarray]]) -> None:
    """A board a few tens of cm wide cannot tell a 4% focal error from 4% more distance: the
    reprojection passes, the registered depth does not."""
    factory = replace(K, fx=K.fx * 1.04, fy=K.fy * 1.04)
    views = [v for v, _ in charuco_rendered]
    check = verify(views, factory)
    assert check.rms_px < 1.0
    rels = [registration(v, t, d).relative
            for (v, d), t in zip(charuco_rendered, check.poses, strict=True)]
    assert float(np.median(rels)) == pytest.approx(1 / 1.04 - 1, abs=0.005)
    good = verify(views, K)
    rels = [registration(v, t, d).relative
            for (v, d), t in zip(charuco_rendered, good.poses, strict=True)]
    assert abs(float(np.median(rels))) < 0.003


def test_re_estimation_needs_enough_views(charuco_views: list[BoardView]) -> None:
    with pytest.raises(CalibrationFailed, match=r"at least 5 different poses \(got 3\)"):
        reestimate(charuco_views[:3], (K.width, K.height), K)


def test_chessboard_views() -> None:
    rng = np.random.default_rng(6)
    views = []
    for i, (d, tx, ty, sp, sx, sy) in enumerate(POSES[:6]):
        img, _ = render_board_view(CHESS, K, board_view_pose(CHESS, d, tx, ty, sp, (sx, sy)),
                                   rng=rng)
        v = CHESS.detect(img, i)
        assert v is not None and len(v.image_points) == 7 * 5
        views.append(v)
    assert verify(views, K).rms_px < 0.4
    factory = replace(K, fx=K.fx * 0.97, fy=K.fy * 0.97)
    est, _ = reestimate(views, (K.width, K.height), factory)
    assert rel(est.fx, K.fx) < 0.01 and rel(est.fy, K.fy) < 0.01
    assert rel(est.cx, K.cx) < 0.01 and rel(est.cy, K.cy) < 0.01


def test_no_board_visible() -> None:
    blank = np.full((K.height, K.width, 3), 128, np.uint8)
    assert CHARUCO.detect(blank) is None and CHESS.detect(blank) is None
    with pytest.raises(BoardNotFound, match="hold it in view"):
        verify([], K)


def test_registration_check_on_the_floor_board() -> None:
    scene, truth = demo_scene()
    color, depth, _ = scene.render(K, truth.T_base_camera, rng=np.random.default_rng(2))
    view = truth.board.detect(color)
    assert view is not None
    t, rms = board_pose(view, K)
    assert rms < 0.5
    reg = registration(view, t, depth)
    assert reg.n_corners >= 15
    assert abs(reg.median_mm) < 3.0 and reg.rms_mm < 8.0
    # depth 2% too far (a scale error of an unregistered / mis-set sensor) shows up
    far = (depth.astype(np.float64) * 1.02).astype(np.uint16)
    bad = registration(view, t, far)
    assert bad.relative == pytest.approx(0.02, abs=0.005)
    assert math.isfinite(bad.median_mm) and bad.median_mm > 20


def test_legacy_charuco_pattern_needs_its_flag() -> None:
    """Boards with an even number of rows changed pattern in OpenCV 4.6 (calib.io prints the old
    one): detection finds them only with the matching setting."""
    new, old = (Board("charuco", (6, 8), 0.04, 0.03, legacy=f) for f in (False, True))
    t = board_view_pose(new, 0.6, 0.2, 0.1, 0.0)
    for printed, other in ((new, old), (old, new)):
        img, _ = render_board_view(printed, K, t)
        v = printed.detect(img)
        assert v is not None and len(v.image_points) == 5 * 7
        assert other.detect(img) is None
