"""Skeleton tracking from RGB-D: MoveNet on a real photo (scikit-image's astronaut.png), depth
lifting on synthetic depth, the One Euro filter on hand-computed cases, track ids, the CLI."""

from __future__ import annotations

import itertools
import json
import math
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
import pytest

import models
from drivers.joints import JOINT_SETS, adapt
from drivers.types import Frame, Intrinsics
from edge_app.pose import (
    COCO17,
    LiftOptions,
    OneEuroFilter,
    Person2D,
    PoseEstimator2D,
    PoseInputError,
    PoseModelError,
    SkeletonTracker,
    TrackId,
    lift,
)

data = pytest.importorskip("skimage.data")
Cli = Callable[[Sequence[str]], int]

# Regions of astronaut.png (512x512) read off the image by eye (x0, y0, x1, y1): her nose tip,
# eyes, face, and each shoulder of the suit (her right shoulder is on the image's left).
NOSE = (205, 105, 240, 140)
RIGHT_EYE = (188, 85, 218, 110)
LEFT_EYE = (230, 85, 262, 112)
FACE = (155, 45, 300, 185)
RIGHT_SHOULDER = (55, 215, 155, 305)
LEFT_SHOULDER = (270, 225, 360, 315)
K = Intrinsics(fx=500.0, fy=500.0, cx=255.5, cy=255.5, width=512, height=512)


def inside(xy: Sequence[float], box: Sequence[float]) -> bool:
    return box[0] <= xy[0] <= box[2] and box[1] <= xy[1] <= box[3]


@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    return np.ascontiguousarray(data.astronaut()[:, :, ::-1])


@pytest.fixture(scope="module")
def estimator() -> PoseEstimator2D:
    return PoseEstimator2D().load()


def test_astronaut_keypoints_land_on_her(estimator: PoseEstimator2D,
                                         astronaut: np.ndarray) -> None:
    (person,) = estimator.estimate(astronaut)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        estimator.estimate(astronaut)
        times.append((time.perf_counter() - t0) * 1e3)
    print(f"\nmovenet lightning on astronaut.png: median {np.median(times):.1f} ms per image")
    kp = person.keypoints
    assert tuple(kp) == JOINT_SETS["coco17"]
    assert inside(kp["nose"], NOSE), kp["nose"]
    assert inside(kp["right_eye"], RIGHT_EYE) and inside(kp["left_eye"], LEFT_EYE)
    assert all(inside(kp[n], FACE) for n in COCO17[:5])
    assert inside(kp["right_shoulder"], RIGHT_SHOULDER), kp["right_shoulder"]
    assert inside(kp["left_shoulder"], LEFT_SHOULDER), kp["left_shoulder"]
    assert min(kp[n][2] for n in ("nose", "left_eye", "right_eye", "left_shoulder")) > 0.4
    assert 0.2 < person.score <= 1.0


def test_keypoints_follow_the_image_geometry(estimator: PoseEstimator2D,
                                             astronaut: np.ndarray) -> None:
    """A padded, wider copy of the photo moves the keypoints by the padding, in pixels."""
    wide = np.asarray(cv2.copyMakeBorder(astronaut, 40, 0, 160, 64, cv2.BORDER_CONSTANT,
                                         value=(0, 0, 0)), np.uint8)
    (a,) = estimator.estimate(astronaut)
    (b,) = estimator.estimate(wide)
    face = [0, 1, 2]  # nose and eyes: the sharpest keypoints
    np.testing.assert_allclose(b.xy[face] - (160, 40), a.xy[face], atol=5.0)


def test_bad_image_is_an_error(estimator: PoseEstimator2D) -> None:
    with pytest.raises(PoseInputError, match="uint8"):
        estimator.estimate(np.zeros((4, 4), np.uint8))


def test_lifting_on_a_flat_plane_at_two_metres() -> None:
    xy = np.array([[100.0, 50.0], [255.5, 255.5], [400.2, 300.7], [10.0, 500.0]], np.float32)
    conf = np.array([0.9, 0.8, 0.5, 0.7], np.float32)
    depth = np.full((512, 512), 2000, np.uint16)
    joints, c = lift(xy, conf, depth, K)
    assert joints.dtype == np.float32 and joints.shape == (4, 3)
    np.testing.assert_array_equal(joints[:, 2], 2.0)
    np.testing.assert_allclose(joints[:, 0], (xy[:, 0] - K.cx) * 2.0 / K.fx, rtol=1e-6)
    np.testing.assert_allclose(joints[:, 1], (xy[:, 1] - K.cy) * 2.0 / K.fy, rtol=1e-6)
    np.testing.assert_array_equal(c, conf)


def test_lifting_holes_give_nan_and_honest_confidence() -> None:
    xy = np.array([[100.0, 100.0], [300.0, 300.0], [200.0, 200.0], [-5.0, 10.0]], np.float32)
    conf = np.full(4, 0.8, np.float32)
    depth = np.full((512, 512), 2000, np.uint16)
    depth[80:121, 80:121] = 0       # no depth at all around keypoint 0
    depth[290:311, 300:311] = 0     # keypoint 1's 9x9 window: 4 of 9 columns valid
    joints, c = lift(xy, conf, depth, K, LiftOptions(window_px=4))
    assert np.isnan(joints[0]).all() and c[0] == 0.0
    assert joints[1, 2] == pytest.approx(2.0)
    assert c[1] == pytest.approx(0.8 * (36 / 81) / 0.5)  # 36 of 81 pixels valid, < 50 %
    assert c[2] == pytest.approx(0.8)
    assert np.isnan(joints[3]).all() and c[3] == 0.0  # outside the image


def test_lifting_takes_the_foreground_at_a_depth_edge() -> None:
    depth = np.full((512, 512), 3000, np.uint16)  # a wall at 3 m
    depth[:, :256] = 1500                          # the body at 1.5 m on the left half
    xy = np.array([[256.0, 200.0],   # window straddles the edge: foreground wins
                   [100.0, 200.0], [150.0, 300.0],  # on the body
                   [400.0, 200.0]], np.float32)     # fell off the body onto the wall
    joints, c = lift(xy, np.full(4, 0.9, np.float32), depth, K)
    assert joints[0, 2] == pytest.approx(1.5)
    assert joints[1, 2] == pytest.approx(1.5) and joints[2, 2] == pytest.approx(1.5)
    assert np.isnan(joints[3]).all() and c[3] == 0.0  # 1.5 m behind the body's median


def test_lifting_finds_the_body_a_few_pixels_off_its_edge() -> None:
    """A keypoint 10 px right of the body's edge: its 9x9 window holds only the wall, the 33x33
    search finds the body's 6 columns (1.5 m) and passes over the wall (3 m, beyond the body's
    median + 0.5 m); the confidence says how few of its pixels are the body's."""
    depth = np.full((512, 512), 3000, np.uint16)
    depth[:, :256] = 1500
    xy = np.array([[100.0, 200.0], [150.0, 300.0], [266.0, 200.0]], np.float32)
    conf = np.full(3, 0.9, np.float32)
    joints, c = lift(xy, conf, depth, K)
    assert joints[2, 2] == pytest.approx(1.5)
    assert c[2] == pytest.approx(0.9 * (6 / 33) / 0.5)
    off, c_off = lift(xy, conf, depth, K, LiftOptions(search_px=0))
    assert np.isnan(off[2]).all() and c_off[2] == 0.0  # no search: fell off the body


def _depths_reference(xy: np.ndarray, depth: np.ndarray, opts: LiftOptions,
                      max_mm: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """keypoint_depths_m written the plain way: one window at a time, numpy's percentile and
    median (the vectorised version must give the same numbers)."""
    h, w = depth.shape
    k = opts.window_px
    z = np.full(len(xy), np.nan, np.float32)
    frac = np.zeros(len(xy), np.float32)
    for j, (x, y) in enumerate(xy):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        u, v = round(float(x)), round(float(y))
        if not (0 <= u < w and 0 <= v < h):
            continue
        win = depth[max(v - k, 0):v + k + 1, max(u - k, 0):u + k + 1]
        valid = win[(win > 0) & (win <= max_mm)].astype(np.float32)
        frac[j] = valid.size / float((2 * k + 1) ** 2)
        if valid.size:
            near = np.percentile(valid, 10.0)
            z[j] = np.median(valid[valid <= near + opts.edge_mm]) / 1000.0
    return z, frac


def test_lifting_windows_match_the_one_at_a_time_reference() -> None:
    from edge_app.pose.lifting import keypoint_depths_m

    rng = np.random.default_rng(3)
    for trial in range(400):
        depth = rng.integers(400, 4000, (40, 60)).astype(np.uint16)
        if trial % 2:  # a depth edge with holes
            depth[:, :30] = rng.integers(800, 900, (40, 30))
            depth[rng.random(depth.shape) < 0.3] = 0
        xy = rng.uniform(-8, 68, (17, 2)).astype(np.float32)  # some off the image
        xy[rng.random(17) < 0.1] = np.nan
        half = rng.random(17) < 0.2
        xy[half] = np.floor(xy[half]) + 0.5  # ties round to even, as round() does
        opts = LiftOptions(window_px=int(rng.integers(1, 6)))
        max_mm = float(rng.choice([np.inf, 2000.0, 850.0]))  # the search's cut behind the body
        z, frac = keypoint_depths_m(xy, depth, opts, max_mm=max_mm)
        z_ref, frac_ref = _depths_reference(xy, depth, opts, max_mm)
        np.testing.assert_array_equal(frac, frac_ref)
        np.testing.assert_array_equal(z, z_ref)  # NaN in the same places, same values


def test_one_euro_constant_input_stays_constant() -> None:
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.7)
    x = np.array([[0.1, -0.2, 2.0], [0.3, 0.4, 1.9]])
    for i in range(20):
        np.testing.assert_array_equal(f(x, i / 30.0), x)


def test_one_euro_step_is_smoothed_monotonically() -> None:
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.0)
    dt = 1.0 / 30.0
    f(np.zeros(3), 0.0)
    out = [f(np.ones(3), (i + 1) * dt)[0] for i in range(60)]
    # beta 0: a fixed low-pass, alpha = 1 / (1 + tau/dt), tau = 1 / (2 pi f_c)
    alpha = 1.0 / (1.0 + (1.0 / (2.0 * math.pi)) / dt)
    assert out[0] == pytest.approx(alpha)
    assert out[1] == pytest.approx(alpha + (1 - alpha) * alpha)
    assert all(0.0 < a < b <= 1.0 for a, b in itertools.pairwise(out))
    assert out[-1] > 0.99
    fast = OneEuroFilter(min_cutoff_hz=1.0, beta=5.0)
    fast(np.zeros(1), 0.0)
    assert fast(np.ones(1), dt)[0] > out[0]  # speed raises the cutoff: less lag


def test_one_euro_nan_joint_restarts_fresh() -> None:
    f = OneEuroFilter()
    f(np.array([0.0, 0.0]), 0.0)
    assert np.isnan(f(np.array([np.nan, 1.0]), 0.1)[0])
    np.testing.assert_array_equal(f(np.array([5.0, 1.0]), 0.2)[0], 5.0)


def test_track_id_is_stable_and_renews_after_a_loss() -> None:
    t = TrackId(lost_timeout_ns=1_000_000_000)
    ids = [t.seen(i * 33_000_000)[0] for i in range(10)]
    assert ids == [1] * 10
    t.missed(int(1.2e9))                      # gone 0.9 s: still the same person
    assert t.seen(int(1.25e9)) == (1, False)
    t.missed(int(2.5e9))                      # gone 1.25 s: lost
    assert t.current is None
    assert t.seen(int(2.6e9)) == (2, True)


def test_tracker_on_rgbd_frames(astronaut: np.ndarray) -> None:
    depth = np.full((512, 512), 2000, np.uint16)
    tracker = SkeletonTracker(lost_timeout_ns=500_000_000)
    black = np.zeros_like(astronaut)
    t_ns = [0, 33_000_000, 66_000_000, 1_000_000_000, 1_033_000_000]
    images = [astronaut, astronaut, astronaut, black, astronaut]
    ids = []
    for i, (t, img) in enumerate(zip(t_ns, images, strict=True)):
        frame = Frame(seq=i, t_ns=t, t_host_ns=t, depth_mm=depth, color_bgr=img,
                      depth_registered=True, intrinsics=K)
        out = tracker(frame)
        if img is black:
            assert out.skeletons == ()
            continue
        (skel,) = out.skeletons
        assert skel.joint_set == "coco17" and skel.joints_m.shape == (17, 3)
        assert skel.joints_m.dtype == np.float32 and skel.confidence.dtype == np.float32
        seen = skel.confidence > 0
        np.testing.assert_allclose(skel.joints_m[seen, 2], 2.0, atol=1e-5)
        ids.append(skel.track_id)
    assert ids == [1, 1, 1, 2]  # the black frame and the 0.9 s gap end the first track
    canonical = adapt(skel.joints_m, "coco17")
    assert canonical.shape == (15, 3)


def test_tracker_needs_registered_rgbd(astronaut: np.ndarray) -> None:
    tracker = SkeletonTracker()
    with pytest.raises(PoseInputError, match="no depth"):
        tracker.track_frame(Frame(seq=7, t_ns=0, t_host_ns=0, color_bgr=astronaut, intrinsics=K))
    depth = np.full((512, 512), 2000, np.uint16)
    with pytest.raises(PoseInputError, match="not registered"):
        tracker.track_frame(Frame(seq=8, t_ns=0, t_host_ns=0, color_bgr=astronaut,
                                  depth_mm=depth, intrinsics=K))
    small = np.zeros((240, 320), np.uint16)
    with pytest.raises(PoseInputError, match="register depth"):
        tracker.track_frame(Frame(seq=9, t_ns=0, t_host_ns=0, color_bgr=astronaut,
                                  depth_mm=small, intrinsics=K, depth_registered=True))


def test_cli_pose_json(cli: Cli, tmp_path: Path, astronaut: np.ndarray,
                       capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "astronaut.png"
    cv2.imwrite(str(path), astronaut)
    assert cli(["pose", str(path), "--json"]) == 0
    (person,) = json.loads(capsys.readouterr().out)
    assert isinstance(person["score"], float)
    assert list(person["keypoints"]) == list(COCO17)
    x, y, c = person["keypoints"]["nose"]
    assert inside((x, y), NOSE) and 0 < c <= 1
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG but not really")
    assert cli(["pose", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an image" in err


def test_corrupted_pose_model_is_a_clear_error(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "models"
    folder.mkdir()
    shutil.copyfile(models.folder() / "manifest.json", folder / "manifest.json")
    (folder / "movenet_lightning.onnx").write_bytes(b"\0" * 1000)
    monkeypatch.setattr(models, "folder", lambda: folder)
    with pytest.raises(PoseModelError, match=r"corrupted.*convert_pose\.py"):
        PoseEstimator2D().load()


def test_crop_region_follows_a_standing_person() -> None:
    from edge_app.pose import Person2D
    from edge_app.pose.tracker import crop_region

    xy = np.zeros((17, 2), np.float32)
    xy[:5] = (320, 100)                       # head
    xy[[5, 6]] = [(300, 150), (340, 150)]     # shoulders
    xy[[7, 8, 9, 10]] = [(290, 200), (350, 200), (285, 240), (355, 240)]
    xy[[11, 12]] = [(305, 250), (335, 250)]   # hips: centre (320, 250)
    xy[[13, 14, 15, 16]] = [(305, 320), (335, 320), (305, 390), (335, 390)]
    person = Person2D(0.8, xy, np.full(17, 0.8, np.float32))
    x0, y0, side = crop_region(person, 640, 480) or (0.0, 0.0, 0.0)
    assert (x0 + side / 2, y0 + side / 2) == pytest.approx((320, 250))
    assert side == pytest.approx(2 * 1.9 * 100)  # torso (hips to shoulders: 100 px) × 1.9
    weak = Person2D(0.1, xy, np.zeros(17, np.float32))
    assert crop_region(weak, 640, 480) is None  # no confident torso: look at the whole frame


# --- the pose input without copies, and keypoints reused while still (issue 16) ----------------

# MoveNet lightning's keypoints (x, y, confidence) on astronaut.png before issue 16 (the whole
# image letterboxed, and the square (60, 20, side 400)), when the whole frame was converted to
# RGB before the warp: the input is now warped from BGR and swapped in the copy to int32, which
# must give the same numbers (a bilinear warp works channel by channel).
BEFORE_FULL = [(221.13, 120.0, 0.53), (245.63, 100.37, 0.71), (203.49, 97.81, 0.73),
               (274.68, 115.04, 0.5), (175.53, 110.31, 0.73), (318.57, 273.49, 0.75),
               (105.07, 258.05, 0.53), (321.37, 390.64, 0.13), (61.41, 412.93, 0.4),
               (267.57, 463.61, 0.17), (143.9, 487.13, 0.25), (247.0, 500.95, 0.41),
               (133.49, 502.0, 0.44), (311.97, 508.07, 0.05), (64.19, 497.61, 0.02),
               (246.12, 503.67, 0.08), (162.13, 502.25, 0.09)]
BEFORE_SQUARE = [(222.86, 121.06, 0.42), (244.26, 101.17, 0.56), (202.33, 100.0, 0.69),
                 (271.4, 116.11, 0.68), (174.83, 112.12, 0.64), (315.9, 271.13, 0.59),
                 (141.15, 192.54, 0.25), (325.46, 340.5, 0.13), (124.69, 270.57, 0.03),
                 (282.11, 267.04, 0.03), (173.36, 274.64, 0.07), (246.87, 363.96, 0.02),
                 (132.15, 336.92, 0.06), (310.9, 353.13, 0.11), (72.32, 337.33, 0.06),
                 (223.23, 406.49, 0.06), (169.11, 396.2, 0.06)]


@pytest.mark.parametrize(("region", "before"), [(None, BEFORE_FULL),
                                                ((60.0, 20.0, 400.0), BEFORE_SQUARE)])
def test_keypoints_are_todays_on_astronaut(estimator: PoseEstimator2D, astronaut: np.ndarray,
                                           region: tuple[float, float, float] | None,
                                           before: list[tuple[float, float, float]]) -> None:
    """Tolerance: 0.01 px and 0.01 confidence beyond the 2-decimal rounding of the reference."""
    (p,) = estimator.estimate(astronaut, region)
    ref = np.array(before)
    np.testing.assert_allclose(p.xy, ref[:, :2], atol=0.015)
    np.testing.assert_allclose(p.confidence, ref[:, 2], atol=0.015)


def test_model_input_is_the_square_in_bgr(estimator: PoseEstimator2D,
                                          astronaut: np.ndarray) -> None:
    img, m = estimator.model_input(astronaut, (100.0, 50.0, 192.0))  # 1:1 scale, shifted
    assert img.shape == (192, 192, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img, astronaut[50:242, 100:292])
    np.testing.assert_allclose(m, [[1, 0, -100], [0, 1, -50]])


def _rgbd(img: np.ndarray, i: int) -> Frame:
    return Frame(seq=i, t_ns=i * 33_333_333, t_host_ns=0, color_bgr=img,
                 depth_mm=np.full(img.shape[:2], 2000, np.uint16), depth_registered=True,
                 intrinsics=K)


class CountingEstimator(PoseEstimator2D):
    def __init__(self) -> None:
        super().__init__()
        self.runs = 0

    def estimate_input(self, img: np.ndarray, m: np.ndarray) -> list[Person2D]:
        self.runs += 1
        return super().estimate_input(img, m)


def test_still_image_reuses_the_keypoints_and_motion_runs_the_model(
        astronaut: np.ndarray) -> None:
    from edge_app.pose import StillOptions

    est = CountingEstimator()
    tracker = SkeletonTracker(est, still=StillOptions(change=3.0, max_age_s=0.5), crop=False)
    # frames 0-4 the same image, 5 a waved hand (a bright 24x24 patch on her glove, 8 % of the
    # width: one model cell), 6 the same as 5, 7-29 the same again (max age 0.5 s = 15 frames)
    waved = astronaut.copy()
    waved[420:444, 120:144] = 255
    images = [astronaut] * 5 + [waved] * 25
    out = [tracker.track_frame(_rgbd(img, i)) for i, img in enumerate(images)]
    assert all(len(s) == 1 for s in out)
    # runs: frame 0, frame 5 (the hand), then frame 5 + 15 frames later (0.5 s at 30 fps)
    assert est.runs == 3 and tracker.model_runs == 3 and tracker.reused == 27
    a = out[0][0]
    np.testing.assert_array_equal(out[4][0].joints_m, a.joints_m)  # reused, same depth
    # every frame still gets its own skeleton (lifted, smoothed), same track
    assert {s[0].track_id for s in out} == {1}


def test_still_change_zero_runs_the_model_on_every_frame(astronaut: np.ndarray) -> None:
    from edge_app.pose import StillOptions

    est = CountingEstimator()
    tracker = SkeletonTracker(est, still=StillOptions(change=0.0), crop=False)
    for i in range(4):
        tracker.track_frame(_rgbd(astronaut, i))
    assert est.runs == 4 and tracker.reused == 0


def test_a_small_change_below_the_threshold_is_still(astronaut: np.ndarray) -> None:
    """Pixel noise of ±2 grey levels averages out in the 8x8 cells: still."""
    from edge_app.pose import StillOptions

    est = CountingEstimator()
    tracker = SkeletonTracker(est, still=StillOptions(change=3.0), crop=False)
    rng = np.random.default_rng(0)
    for i in range(6):
        noisy = np.clip(astronaut.astype(np.int16) + rng.integers(-2, 3, astronaut.shape),
                        0, 255).astype(np.uint8)
        tracker.track_frame(_rgbd(noisy, i))
    assert est.runs == 1 and tracker.reused == 5
