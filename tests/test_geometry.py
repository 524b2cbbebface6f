"""Mirroring and the gravity-aligned body frame: involution, left/right by name, calibration
convention, and features that do not change when the camera tilts."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from geometry_refs import up_in_camera

from drivers.joints import JOINT_SETS, joint_names
from edge_app.errors import SegmentError
from edge_app.recognition import geometry as G
from edge_app.recognition.descriptor import describe
from edge_app.recognition.variants import variant_config

# An upright person facing the camera 3 m away (canonical15, metres, optical frame: y down).
POSE = {
    "head": (0.0, -0.75, 3.0), "neck": (0.0, -0.5, 3.0), "spine": (0.0, -0.2, 3.0),
    "left_shoulder": (0.2, -0.48, 3.0), "left_elbow": (0.25, -0.2, 3.0),
    "left_wrist": (0.27, 0.05, 2.95), "right_shoulder": (-0.2, -0.48, 3.0),
    "right_elbow": (-0.25, -0.2, 3.0), "right_wrist": (-0.27, 0.05, 2.95),
    "left_hip": (0.1, 0.05, 3.0), "left_knee": (0.11, 0.5, 3.0), "left_ankle": (0.12, 0.9, 3.05),
    "right_hip": (-0.1, 0.05, 3.0), "right_knee": (-0.11, 0.5, 3.0),
    "right_ankle": (-0.12, 0.9, 3.05),
}


def drinking(t: int = 24, seed: int = 0) -> np.ndarray:
    """(t, 15, 3): the right wrist goes to the mouth and back, the trunk leans a little, noise."""
    rng = np.random.default_rng(seed)
    base = np.array([POSE[n] for n in joint_names("canonical15")], np.float32)
    seg = np.repeat(base[None], t, axis=0)
    phase = np.sin(np.linspace(0, np.pi, t))
    seg[:, 8] += phase[:, None] * np.array([0.2, -0.7, -0.2], np.float32)
    seg[:, 7] += phase[:, None] * np.array([0.05, -0.2, -0.2], np.float32)
    seg[:, :3, 2] -= 0.05 * phase[:, None]  # a slight forward lean of the upper body
    return (seg + rng.normal(scale=0.005, size=seg.shape)).astype(np.float32)


@pytest.mark.parametrize("joint_set", sorted(JOINT_SETS))
def test_mirrored_mirrored_is_the_original(joint_set: str) -> None:
    rng = np.random.default_rng(3)
    seg = rng.normal(size=(5, len(joint_names(joint_set)), 3)).astype(np.float32)
    np.testing.assert_array_equal(G.mirror(G.mirror(seg, joint_set), joint_set), seg)
    perm = G.mirror_permutation(joint_set)
    names = joint_names(joint_set)
    for i, j in enumerate(perm):  # left ↔ right by name; the rest stay in place
        a, b = names[i], names[j]
        assert b == a.replace("left_", "right_") if a.startswith("left_") else \
            b == a.replace("right_", "left_") if a.startswith("right_") else b == a


def test_mirror_swaps_left_and_right_on_the_canonical_set() -> None:
    seg = drinking()
    out = G.mirror(seg, "canonical15")
    names = joint_names("canonical15")
    rw, lw, head = names.index("right_wrist"), names.index("left_wrist"), names.index("head")
    np.testing.assert_array_equal(out[:, lw, 0], -seg[:, rw, 0])  # the drinking hand is left
    np.testing.assert_array_equal(out[:, lw, 1:], seg[:, rw, 1:])
    np.testing.assert_array_equal(out[:, head], seg[:, head] * np.array([-1, 1, 1], np.float32))
    with pytest.raises(SegmentError, match="canonical15"):
        G.mirror(np.zeros((3, 20, 3)), "canonical15")


@pytest.mark.parametrize(("pitch_deg", "roll_deg"), [(0, 0), (20, 0), (-10, 5), (30, -8)])
def test_up_matches_the_calibration_convention(pitch_deg: float, roll_deg: float) -> None:
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    np.testing.assert_allclose(G.up_from_attitude(p, r), up_in_camera(p, r), atol=1e-12)


def test_gravity_rotation_is_a_rotation_that_levels_up() -> None:
    np.testing.assert_allclose(G.gravity_rotation((0.0, -1.0, 0.0)), np.eye(3), atol=1e-12)
    up = G.up_from_attitude(math.radians(25), math.radians(-7))
    r = G.gravity_rotation(up)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r @ up, (0.0, -1.0, 0.0), atol=1e-12)
    # looking straight down: no horizontal optical axis, still a rotation
    r = G.gravity_rotation((0.0, 0.0, -1.0))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(("pitch_deg", "roll_deg"), [(10, 0), (30, 0), (20, 10), (0, -15)])
def test_level_undoes_a_calibrated_tilt(pitch_deg: float, roll_deg: float) -> None:
    seg = drinking()
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    seen = G.tilted(seg, p, r)
    assert not np.allclose(seen, seg, atol=1e-2)
    level = G.gravity_rotation(G.up_from_attitude(p, r)).astype(np.float32)
    np.testing.assert_allclose(seen @ level.T, seg, atol=1e-5)


@pytest.mark.parametrize("variant", ["eigenjoints", "nf+td+co/fcc0.5"])
@pytest.mark.parametrize(("pitch_deg", "roll_deg"),
                         [(10, 0), (20, 0), (30, 0), (15, 5), (30, -10), (0, 12)])
def test_body_frame_features_do_not_change_with_camera_tilt(variant: str, pitch_deg: float,
                                                            roll_deg: float) -> None:
    seg = drinking()
    seen = G.tilted(seg, math.radians(pitch_deg), math.radians(roll_deg))
    body = replace(variant_config(variant), body_frame=True)
    a, b = describe(seg, "canonical15", body), describe(seen, "canonical15", body)
    np.testing.assert_allclose(b, a, atol=2e-5 * float(np.abs(a).max()))
    camera = variant_config(variant)  # without it the tilt shows: the test is not vacuous
    ca, cb = describe(seg, "canonical15", camera), describe(seen, "canonical15", camera)
    assert float(np.abs(ca - cb).max()) > 100 * 2e-5 * float(np.abs(ca).max())


def test_body_frame_of_an_upright_person_is_nearly_the_level_camera() -> None:
    seg = drinking()
    up = G.body_up(seg, "canonical15")
    assert math.degrees(math.acos(-up[1] / np.linalg.norm(up))) < 5  # a slight lean
    r = G.gravity_rotation(up, G.body_heading(seg, "canonical15"))
    angle = math.degrees(math.acos((np.trace(r) - 1) / 2))
    assert 0.5 < angle < 5  # the shoulders face the camera: only the lean is taken out
    np.testing.assert_allclose(G.to_body_frame(seg, "canonical15"), seg @ r.T.astype(np.float32),
                               atol=1e-6)


def test_body_frame_removes_yaw_too() -> None:
    seg = drinking()
    yaw = math.radians(40)
    ry = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0],
                   [-math.sin(yaw), 0, math.cos(yaw)]], np.float32)
    turned = seg @ ry.T
    np.testing.assert_allclose(G.to_body_frame(turned, "canonical15"),
                               G.to_body_frame(seg, "canonical15") @ ry.T @ ry, atol=1e-5)
    cfg = replace(variant_config("co"), body_frame=True)
    np.testing.assert_allclose(describe(turned, "canonical15", cfg),
                               describe(seg, "canonical15", cfg), atol=1e-4)


def test_body_frame_with_a_known_up_and_bad_options() -> None:
    seg = drinking()
    p = math.radians(20)
    seen = G.tilted(seg, p)
    np.testing.assert_allclose(G.to_body_frame(seen, "canonical15", G.up_from_attitude(p, 0.0),
                                               heading="camera"), seg, atol=1e-5)
    with pytest.raises(SegmentError, match="heading"):
        G.to_body_frame(seg, "canonical15", heading="north")
    with pytest.raises(SegmentError, match="non-zero"):
        G.gravity_rotation((0.0, 0.0, 0.0))
