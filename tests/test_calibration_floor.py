"""Floor plane from synthetic depth (Kinect-like noise and holes) → height, pitch, roll; the
camera-on-robot pose from the floor and a board at a known place; bad depth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_refs import invert, pose_from_matrix, up_in_camera
from synthetic_scenes import TRUE_INTRINSICS, Scene, camera_pose_deg

from calibration.errors import FloorNotFound, NotEnoughDepth
from calibration.floor import depth_noise, fit_floor, median_depth
from calibration.geometry import attitude_from_up, camera_pose
from calibration.pose import BoardPlacement, pose_from_floor
from calibration.session import suggest_contact_m

K = TRUE_INTRINSICS


def floor_depth(height: float, pitch_deg: float, roll_deg: float, seed: int = 0,
                scene: Scene | None = None, **kw: float) -> np.ndarray:
    t = camera_pose_deg(0.0, 0.0, height, 0.0, pitch_deg, roll_deg)
    _, depth, _ = (scene or Scene()).render(K, t, color=False, rng=np.random.default_rng(seed),
                                            **kw)  # type: ignore[arg-type]
    return depth


def test_pose_convention_round_trips() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y, z = rng.uniform(-1, 1, 3)
        yaw, pitch, roll = rng.uniform(-1.2, 1.2, 3)
        t = camera_pose(x, y, z, yaw, pitch, roll)
        got = pose_from_matrix(t)
        assert np.allclose([got[k] for k in ("x", "y", "z", "yaw", "pitch", "roll")],
                           [x, y, z, yaw, pitch, roll])
        up = t[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # base up seen by the camera
        assert np.allclose(up, up_in_camera(pitch, roll))
        assert np.allclose(attitude_from_up(up), (pitch, roll))
        assert np.allclose(invert(t) @ t, np.eye(4))
    level = camera_pose(0, 0, 1, 0, 0, 0)
    assert np.allclose(level[:3, :3] @ [0, 0, 1], [1, 0, 0])  # optical z = forward
    down = camera_pose(0, 0, 1, 0, math.radians(30), 0)
    assert (down[:3, :3] @ [0, 0, 1])[2] < 0  # pitch > 0 looks down


@pytest.mark.parametrize("height, pitch, roll", [
    (1.00, 22.0, -2.0),
    (0.65, 35.0, 4.5),
    (1.35, 12.0, 1.0),
])
def test_floor_recovers_height_pitch_roll(height: float, pitch: float, roll: float) -> None:
    depth = floor_depth(height, pitch, roll, hole_fraction=0.05, holes=10)
    assert 0.5 < np.count_nonzero(depth) / depth.size < 0.97  # holes and out-of-range
    fit = fit_floor(depth, K)
    p, r = fit.pitch_roll
    assert abs(fit.height_m - height) < 0.01
    assert abs(math.degrees(p) - pitch) < 0.5
    assert abs(math.degrees(r) - roll) < 0.5
    assert fit.inlier_ratio > 0.95
    assert 0.0005 < fit.rms_m < 0.02
    noise = depth_noise(depth, K, fit)
    assert noise.sigma_at_1m_m * 1000 == pytest.approx(1.5, rel=0.2)


def test_median_of_frames_and_figures_with_clutter() -> None:
    """A fridge and a wall far back leave the floor dominant; the median of frames is cleaner."""
    scene = Scene()
    scene.add_upright(np.full((4, 4), 200, np.uint8), (2.4, -0.5, 0.8), math.pi, 0.7)
    depths = [floor_depth(1.0, 22.0, -2.0, seed=s, scene=scene) for s in range(3)]
    med = median_depth(depths)
    assert np.count_nonzero(med) > max(np.count_nonzero(d) for d in depths)
    single, multi = fit_floor(depths[0], K), fit_floor(med, K)
    for fit in (single, multi):
        p, r = fit.pitch_roll
        assert abs(fit.height_m - 1.0) < 0.01
        assert abs(math.degrees(p) - 22.0) < 0.5 and abs(math.degrees(r) + 2.0) < 0.5
    assert multi.rms_m < single.rms_m
    assert 0.7 < multi.inlier_ratio < 0.99


def test_pose_from_floor_and_board_placement() -> None:
    truth = camera_pose_deg(0.12, -0.05, 1.0, 7.0, 22.0, -2.0)
    depth = floor_depth(1.0, 22.0, -2.0)
    fit = fit_floor(depth, K)
    # a board lying on the floor at base (1.7, 0.35), columns along -90°
    yaw_b = math.radians(-90)
    xb = np.array([math.cos(yaw_b), math.sin(yaw_b), 0.0])
    zb = np.array([0.0, 0.0, -1.0])
    t_base_board = np.eye(4)
    t_base_board[:3, :3] = np.column_stack([xb, np.cross(zb, xb), zb])
    t_base_board[:3, 3] = (1.7, 0.35, 0.0)
    t_cam_board = invert(truth) @ t_base_board
    res = pose_from_floor(fit, BoardPlacement(1.7, 0.35, yaw_b), t_cam_board)
    got = pose_from_matrix(res.T_base_camera)
    assert res.reference == "board"
    assert abs(math.degrees(got["yaw"]) - 7.0) < 0.5
    assert abs(got["x"] - 0.12) < 0.02 and abs(got["y"] + 0.05) < 0.02
    assert abs(got["z"] - 1.0) < 0.01
    assert abs(res.board_height_residual_m) < 0.01
    assumed = pose_from_floor(fit)
    assert assumed.reference == "assumed" and assumed.yaw_rad == 0.0


def test_too_few_valid_depth_pixels() -> None:
    depth = floor_depth(1.0, 22.0, 0.0)
    rng = np.random.default_rng(3)
    depth[rng.random(depth.shape) < 0.95] = 0
    with pytest.raises(NotEnoughDepth, match=r"only \d+ of 307200 depth pixels .* valid"):
        fit_floor(depth, K)
    with pytest.raises(NotEnoughDepth, match="depth stream"):
        fit_floor(np.zeros((480, 640), np.uint16), K)


def test_wall_dominant_is_not_taken_for_the_floor() -> None:
    """Close to a wall, looking almost level: the dominant plane is the wall."""
    scene = Scene()
    scene.add_wall(1.2)
    depth = floor_depth(1.0, 3.0, 0.0, scene=scene)
    with pytest.raises(FloorNotFound, match="not the floor"):
        fit_floor(depth, K)


def test_floor_too_small_a_share() -> None:
    """The floor is found but holds too little of the view (a sofa fills most of it)."""
    scene = Scene()
    scene.add_upright(np.full((4, 4), 100, np.uint8), (1.6, 0.0, 0.5), math.pi, 1.6)
    depth = floor_depth(1.0, 30.0, 0.0, scene=scene)
    fit = fit_floor(depth, K, min_inlier_ratio=0.0)
    assert 0.45 < fit.inlier_ratio < 0.65
    assert abs(fit.height_m - 1.0) < 0.01
    with pytest.raises(FloorNotFound, match=r"holds only \d+% .* floor is not the dominant"):
        fit_floor(depth, K, min_inlier_ratio=0.7)


def test_contact_distance_from_noise() -> None:
    fit = fit_floor(floor_depth(1.0, 22.0, 0.0), K)
    noise = depth_noise(floor_depth(1.0, 22.0, 0.0, seed=4), K, fit)
    near, far = suggest_contact_m(noise, 1.5), suggest_contact_m(noise, 3.5)
    assert 0.05 <= near < far <= 0.30
    assert far == pytest.approx(0.05 + 6 * 0.0015 * 3.5**2, abs=0.02)
