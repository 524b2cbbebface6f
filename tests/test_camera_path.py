"""The camera path (edge_app.pose.camera_path): a sensor skeleton turned into what the runtime's
tracker makes of it. Hand-made skeletons with hand-computed keypoints; the real tracker, lift
and renderer run in every test."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from drivers.joints import adapt, joint_names
from drivers.skeleton_dataset import DatasetWriter, ObjectSpan, Segment, SequenceInfo, load
from edge_app.pose.body_render import KINECT_640, RADIUS_M, background, render
from edge_app.pose.camera_path import (
    OKS_SIGMAS,
    CameraPathOptions,
    KeypointNoise,
    SimulatedPoseModel,
    camera_path_sequence,
    coco_points,
    load_intrinsics,
    lost_keypoints,
    project,
    sequence_rng,
)
from edge_app.pose.estimator import COCO17

C15 = joint_names("canonical15")
# A person facing the camera 2.5 m away (their left is the camera's right: +x), metres.
STANDING = {
    "head": (0.0, -0.65, 2.5), "neck": (0.0, -0.45, 2.5), "spine": (0.0, -0.2, 2.5),
    "left_shoulder": (0.18, -0.42, 2.5), "left_elbow": (0.22, -0.15, 2.5),
    "left_wrist": (0.25, 0.1, 2.45), "right_shoulder": (-0.18, -0.42, 2.5),
    "right_elbow": (-0.22, -0.15, 2.5), "right_wrist": (-0.25, 0.1, 2.45),
    "left_hip": (0.1, 0.05, 2.5), "left_knee": (0.1, 0.45, 2.5), "left_ankle": (0.1, 0.85, 2.5),
    "right_hip": (-0.1, 0.05, 2.5), "right_knee": (-0.1, 0.45, 2.5),
    "right_ankle": (-0.1, 0.85, 2.5),
}
# The renderer's deepest front surface: a capsule's discs sit r/2 in front of its axis.
SURFACE_OFFSET_M = max(RADIUS_M.values()) / 2


def standing(**moved: tuple[float, float, float]) -> np.ndarray:
    """(15, 3) canonical15 float32 of STANDING with some joints moved."""
    pose = {**STANDING, **moved}
    return np.array([pose[n] for n in C15], np.float32)


@pytest.fixture(scope="module")
def model() -> SimulatedPoseModel:
    m = SimulatedPoseModel()
    m.load()
    return m


def test_keypoint_mapping_joint_by_joint() -> None:
    coco = coco_points(standing(), "canonical15")
    expected = {
        # face on the head (0, -0.65, 2.5): forward is -z (towards the camera), left +x, up -y
        "nose": (0.0, -0.65 + 0.02, 2.5 - 0.10), "left_eye": (0.0315, -0.65 - 0.01, 2.42),
        "right_eye": (-0.0315, -0.66, 2.42), "left_ear": (0.07, -0.65, 2.5),
        "right_ear": (-0.07, -0.65, 2.5),
    }
    expected.update({n: STANDING[n] for n in COCO17[5:]})  # limbs and hips at the joints
    for i, name in enumerate(COCO17):
        np.testing.assert_allclose(coco[i], expected[name], atol=1e-6, err_msg=name)
    # the tracker's mapping back to canonical15 puts the head at the ears' midpoint: the head
    back = adapt(coco.astype(np.float32), "coco17")
    np.testing.assert_allclose(back[C15.index("head")], STANDING["head"], atol=1e-6)


def test_mapping_from_sensor_joint_sets_uses_the_wrist_not_the_hand() -> None:
    names = joint_names("kinect_v1")
    pose = {**STANDING, "hip_center": (0.0, 0.05, 2.5), "left_hand": (0.27, 0.2, 2.4),
            "right_hand": (-0.27, 0.2, 2.4), "left_foot": (0.1, 0.9, 2.4),
            "right_foot": (-0.1, 0.9, 2.4)}
    coco = coco_points(np.array([pose[n] for n in names], np.float32), "kinect_v1")
    np.testing.assert_allclose(coco[COCO17.index("left_wrist")], STANDING["left_wrist"], atol=1e-6)
    np.testing.assert_allclose(coco[COCO17.index("right_ankle")], STANDING["right_ankle"],
                               atol=1e-6)
    # KARD's NiTE "hand" is its wrist
    kard = joint_names("kard15")
    kpose = {**STANDING, "left_hand": STANDING["left_wrist"], "right_hand": STANDING["right_wrist"],
             "left_foot": STANDING["left_ankle"], "right_foot": STANDING["right_ankle"]}
    coco = coco_points(np.array([kpose[n] for n in kard], np.float32), "kard15")
    np.testing.assert_allclose(coco, coco_points(standing(), "canonical15"), atol=1e-6)


def test_lost_keypoints_face_turned_away_wrist_before_the_face_outside_the_image() -> None:
    k = KINECT_640
    front = coco_points(standing(), "canonical15")
    assert not lost_keypoints(front, project(front, k), k).any()
    # back to the camera: the shoulders swapped, so the face looks away (ears graze: lost too)
    back = standing(left_shoulder=(-0.18, -0.42, 2.5), right_shoulder=(0.18, -0.42, 2.5))
    coco = coco_points(back, "canonical15")
    lost = lost_keypoints(coco, project(coco, k), k)
    assert lost[:3].all() and not lost[5:].any()
    # the right wrist in front of the face (nearer than the head, inside its disc)
    coco = coco_points(standing(right_wrist=(0.02, -0.62, 2.3)), "canonical15")
    lost = lost_keypoints(coco, project(coco, k), k)
    assert [COCO17[i] for i in np.flatnonzero(lost)] == ["right_wrist"]
    # the same place behind the head is hidden by it, but that is not MoveNet's face rule
    coco = coco_points(standing(right_wrist=(0.02, -0.62, 2.7)), "canonical15")
    assert not lost_keypoints(coco, project(coco, k), k)[COCO17.index("right_wrist")]
    # an ankle below the image's bottom edge (v > 479.5)
    coco = coco_points(standing(left_ankle=(0.1, 1.5, 2.5)), "canonical15")
    lost = lost_keypoints(coco, project(coco, k), k)
    assert [COCO17[i] for i in np.flatnonzero(lost)] == ["left_ankle"]


def test_render_draws_the_front_surface() -> None:
    k = KINECT_640
    bg_depth, bg_color = background(k, 0.85, 3.5)
    depth, _ = render(standing(), "canonical15", k, bg_depth, bg_color)
    u, v = project(np.array(STANDING["head"]), k).round().astype(int)
    assert depth[v, u] == int((2.5 - RADIUS_M["head"] / 2) * 1000)  # 2450 mm
    assert depth[5, 5] == bg_depth[5, 5] == 3500  # the wall


def test_projected_and_lifted_without_noise_comes_back_within_the_surface_offset(
        model: SimulatedPoseModel) -> None:
    k = KINECT_640
    joints = np.repeat(standing()[None], 6, axis=0)
    opts = CameraPathOptions(noise=False)
    out = camera_path_sequence(joints, "canonical15", 30.0, opts, model, sequence_rng(0, "a"))
    truth = coco_points(joints, "canonical15")
    assert not out.lost.any() and np.isfinite(out.coco_m).all()
    # each keypoint lies on its own camera ray (the lift keeps the pixel)...
    np.testing.assert_allclose(project(out.coco_m, k), project(truth, k), atol=0.02)
    # ...at the depth of the body's surface there: body keypoints in front of their joint
    # centre by at most the surface offset, face points on the head's disc
    dz = truth[..., 2] - out.coco_m[..., 2]
    assert (dz[:, 5:] >= -0.001).all() and (dz[:, 5:] <= SURFACE_OFFSET_M + 0.001).all()
    assert (np.abs(dz[:, :5]) <= SURFACE_OFFSET_M + 0.001).all()
    # and canonical15 through the tracker's mapping: within the offset of the mapping's truth
    err = np.linalg.norm(out.joints_m - adapt(truth.astype(np.float32), "coco17"), axis=-1)
    assert err.max() <= SURFACE_OFFSET_M + 0.001
    # a still image: after the first frames the tracker reused the keypoints
    assert out.reused >= 3


def _moving(n: int = 12) -> np.ndarray:
    """A right arm raised over ``n`` frames."""
    out = []
    for t in np.linspace(0, 1, n):
        out.append(standing(right_elbow=(-0.25, -0.15 - 0.3 * t, 2.45),
                            right_wrist=(-0.28, 0.1 - 0.7 * t, 2.4)))
    return np.array(out)


def test_determinism_for_a_seed(model: SimulatedPoseModel) -> None:
    joints = _moving()
    opts = CameraPathOptions(seed=7)
    a = camera_path_sequence(joints, "canonical15", 30.0, opts, model, sequence_rng(7, "s1"))
    b = camera_path_sequence(joints, "canonical15", 30.0, opts, model, sequence_rng(7, "s1"))
    c = camera_path_sequence(joints, "canonical15", 30.0, opts, model, sequence_rng(8, "s1"))
    np.testing.assert_array_equal(a.joints_m, b.joints_m)
    np.testing.assert_array_equal(a.keypoints_px, b.keypoints_px)
    assert not np.allclose(a.keypoints_px, c.keypoints_px, equal_nan=True)
    # the noise moved the keypoints from their projections by pixels, not tens of pixels
    d = np.linalg.norm(a.keypoints_px - project(coco_points(joints, "canonical15"),
                                                KINECT_640), axis=-1)
    assert 0.05 < np.nanmedian(d) < 10.0


def test_noise_statistics_match_the_oks_sigmas_and_the_jitter() -> None:
    noise = KeypointNoise.draw(np.random.default_rng(1), 6000, 30.0)
    px = np.stack([noise.pixels(t, 200.0, 100.0) for t in range(6000)])
    expected = np.sqrt((OKS_SIGMAS * 200.0) ** 2 / 2 + (0.13 * OKS_SIGMAS * 100.0) ** 2)
    np.testing.assert_allclose(px.std(axis=0).mean(axis=1), expected, rtol=0.2)
    rho = np.exp(-1 / 15)  # AR(1) with tau 0.5 s at 30 fps
    lag1 = np.mean(noise.slow[1:] * noise.slow[:-1]) / np.mean(noise.slow**2)
    assert abs(lag1 - rho) < 0.02


def _tiny_dataset(root: Path) -> None:
    with DatasetWriter(root, "tiny", "canonical15", 30.0, source="hand-made",
                       notes=["two hand-made sequences"]) as w:
        w.add(SequenceInfo("s1_e1", "raise_arm", "1", "1"), _moving(10))
        w.add(SequenceInfo("s2_e1", "", "2", "1"), np.repeat(standing()[None], 8, axis=0))
        w.add_segments([Segment("s2_e1", "stand", 0, 7)])
        w.add_objects([ObjectSpan("s1_e1", "cup", 2, 5)])


def test_cli_writes_a_dataset_that_reads_back_the_same_for_a_seed(
        tmp_path: Path, cli: Callable[[Sequence[str]], int],
        capsys: pytest.CaptureFixture[str]) -> None:
    _tiny_dataset(tmp_path / "src")
    for out in ("a", "b"):
        assert cli(["dataset", "camera-path", str(tmp_path / "src"), str(tmp_path / out),
                    "--seed", "3", "--no-progress"]) == 0
    src, a, b = (load(tmp_path / n) for n in ("src", "a", "b"))
    assert a.joint_set == "canonical15" and a.fps == 30.0 and a.name == src.name
    assert a.sequences == src.sequences and a.segments == src.segments
    assert a.objects == src.objects
    notes = str(a.meta["notes"])
    assert "two hand-made sequences" in notes and "seed 3" in notes and "noise on" in notes
    assert "fx=" in notes and "{k." not in notes  # the camera written out, not its format
    for s in src.sequences:
        assert a.joints(s.id).shape == src.joints(s.id).shape
        np.testing.assert_array_equal(a.joints(s.id), b.joints(s.id))
    capsys.readouterr()
    assert cli(["dataset", "camera-path", str(tmp_path / "src"), str(tmp_path / "a")]) == 1
    assert "already holds a dataset" in capsys.readouterr().err


def test_intrinsics_from_the_shipped_sample() -> None:
    sample = Path(__file__).resolve().parents[1] / "edge_app" / "data" / "sample.mcap"
    assert load_intrinsics(sample) == KINECT_640


def test_train_augment_camera_path(cli: Callable[[Sequence[str]], int], florence: object,
                                   tmp_path: Path) -> None:
    """``train --augment-camera-path``: the recogniser trains on every segment and on its
    camera-path copy (the same label and subject, other joints); the spotter and the data digest
    keep the segments as they are; a recipe or another joint set is refused in one line."""
    from edge_app import modelfile
    from edge_app.commands.camera_copies import SUFFIX, camera_path_copies
    from edge_app.errors import UsageError
    from edge_app.recognition.evaluation import load_samples

    _, ds = florence  # type: ignore[misc]
    samples = [s for s in load_samples(ds) if s.subject == "1"][:6]
    copies, lost = camera_path_copies(samples, "canonical15", show=False)
    assert lost == 0 and [c.id for c in copies] == [s.id + SUFFIX for s in samples]
    for s, c in zip(samples, copies, strict=True):
        assert (c.label, c.subject, c.fps) == (s.label, s.subject, s.fps)
        assert c.joints.shape == s.joints.shape and not np.array_equal(c.joints, s.joints)
        err_m = np.linalg.norm(np.nanmean(c.joints - s.joints, axis=0), axis=-1)
        assert np.nanmedian(err_m) < 0.15  # the same motion, off by the path's error
    with pytest.raises(UsageError, match="canonical15"):
        camera_path_copies(samples, "kinect_v1")
    model = tmp_path / "m.npz"
    assert cli(["train", str(ds.root), "--out", str(model), "--variant", "eigenjoints",
                "--augment-camera-path", "--exclude-subjects", "10", "--no-progress"]) == 0
    m = modelfile.load(model)
    training = m.provenance.training
    aug = training["augment_camera_path"]
    assert aug["copies"] + aug["lost"] == training["n_segments"] and aug["copies"] > 0
    assert m.recogniser.n_train_segments_ == training["n_segments"] + aug["copies"]
    assert cli(["train", "--recipe", "models/recipes/recogniser_everyday.yaml", "--out",
                str(tmp_path / "r.npz"), "--augment-camera-path"]) == 1
