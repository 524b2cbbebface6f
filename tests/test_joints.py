"""drivers.joints: adapters to canonical15 (property tests and hand-computed cases)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from drivers.errors import JointSetError
from drivers.joints import (
    CANONICAL,
    JOINT_SETS,
    _fallbacks,
    adapt,
    adapter_matrix,
    identify,
    joint_names,
)

SETS = sorted(JOINT_SETS)
coords = st.floats(-5.0, 5.0, allow_nan=False, width=32)
fast = settings(max_examples=40, deadline=None)


@st.composite
def skeletons(draw: st.DrawFn) -> tuple[str, np.ndarray]:
    """(joint set, (T, J, 3) float32 joints) for any known joint set."""
    name = draw(st.sampled_from(SETS))
    t = draw(st.integers(1, 3))
    x = draw(arrays(np.float32, (t, len(JOINT_SETS[name]), 3), elements=coords))
    return name, x


def _rotation(angles: tuple[float, float, float]) -> np.ndarray:
    a, b, c = angles
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rx = np.array([[1, 0, 0], [0, np.cos(c), -np.sin(c)], [0, np.sin(c), np.cos(c)]])
    return (rz @ ry @ rx).astype(np.float32)


@fast
@given(skeletons(), arrays(np.float32, 3, elements=coords))
def test_translation_equivariance(sk: tuple[str, np.ndarray], t: np.ndarray) -> None:
    name, x = sk
    np.testing.assert_allclose(adapt(x + t, name), adapt(x, name) + t, atol=1e-4)


@fast
@given(skeletons(), st.tuples(*[st.floats(-np.pi, np.pi)] * 3))
def test_rotation_commutes(sk: tuple[str, np.ndarray], angles: tuple[float, float, float]
                           ) -> None:
    name, x = sk
    r = _rotation(angles)
    np.testing.assert_allclose(adapt(x @ r.T, name), adapt(x, name) @ r.T, atol=1e-4)


@fast
@given(skeletons(), st.data())
def test_nan_only_reaches_joints_that_use_it(sk: tuple[str, np.ndarray], data: st.DataObject
                                             ) -> None:
    name, x = sk
    j = data.draw(st.integers(0, x.shape[1] - 1))
    x = x.copy()
    x[:, j] = np.nan
    out = adapt(x, name)
    uses = adapter_matrix(name)[:, j] > 0
    # a joint with a later recipe that does without j (a head from the other ear) is kept;
    # canonical15 itself is passed through as it is (no recipe runs: a lost neck stays lost)
    later = dict(_fallbacks(name, CANONICAL)) if name != CANONICAL else {}
    rescued = np.array([any(j not in alt for alt in later.get(r, ())) for r in range(len(uses))])
    assert np.isnan(out[:, uses & ~rescued]).all()
    assert np.isfinite(out[:, ~uses | rescued]).all()


def test_a_lost_canonical_neck_stays_lost() -> None:
    """The case hypothesis found (2026-12-22, in CI): canonical15 → canonical15 with the neck
    NaN and the shoulders known is the input, not a neck made from the shoulders."""
    x = np.zeros((1, 15, 3), np.float32)
    x[:, 1] = np.nan
    out = adapt(x, CANONICAL)
    assert np.isnan(out[:, 1]).all() and np.isfinite(np.delete(out, 1, axis=1)).all()


@fast
@given(arrays(np.float32, (2, 15, 3), elements=coords))
def test_canonical_is_identity(x: np.ndarray) -> None:
    out = adapt(x, CANONICAL)
    np.testing.assert_array_equal(out, x)
    assert out is not x


@pytest.mark.parametrize("name", SETS)
def test_every_joint_set_adapts_to_canonical(name: str) -> None:
    w = adapter_matrix(name)
    assert w.shape == (15, len(JOINT_SETS[name]))
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert (w >= 0).all()
    assert adapt(np.zeros((4, len(JOINT_SETS[name]), 3)), name).shape == (4, 15, 3)
    assert identify(joint_names(name)) in JOINT_SETS


def _named(name: str, values: dict[str, tuple[float, float, float]]) -> np.ndarray:
    """(J, 3) joints of set ``name``: given joints at their values, the rest at the origin."""
    out = np.zeros((len(JOINT_SETS[name]), 3), dtype=np.float32)
    for joint, xyz in values.items():
        out[JOINT_SETS[name].index(joint)] = xyz
    return out


def test_coco_neck_head_spine_hand_computed() -> None:
    x = _named("coco17", {"left_shoulder": (0.2, 0.0, 2.0), "right_shoulder": (-0.2, 0.1, 2.2),
                          "left_ear": (0.1, -0.3, 2.0), "right_ear": (-0.1, -0.3, 2.4),
                          "left_hip": (0.1, 0.5, 2.0), "right_hip": (-0.1, 0.5, 2.0),
                          "nose": (9.0, 9.0, 9.0)})
    out = adapt(x, "coco17")
    c = JOINT_SETS[CANONICAL]
    np.testing.assert_allclose(out[c.index("neck")], [0.0, 0.05, 2.1], atol=1e-6)
    np.testing.assert_allclose(out[c.index("head")], [0.0, -0.3, 2.2], atol=1e-6)  # not nose
    np.testing.assert_allclose(out[c.index("spine")], [0.0, 0.275, 2.05], atol=1e-6)
    np.testing.assert_allclose(out[c.index("left_wrist")], x[JOINT_SETS["coco17"].index(
        "left_wrist")])


def test_coco_head_falls_back_per_frame_to_one_ear_then_the_nose() -> None:
    """Frame 0 has both ears (their mean), frame 1 only the right ear (a head turned away:
    the left ear is NaN), frame 2 no ear (the nose), frame 3 nothing of the head (NaN). The
    other joints are unchanged."""
    base = {"left_ear": (0.1, -0.3, 2.0), "right_ear": (-0.1, -0.3, 2.4), "nose": (0.0, -0.2, 1.9)}
    x = np.stack([_named("coco17", base)] * 4)
    c17 = JOINT_SETS["coco17"]
    x[1, c17.index("left_ear")] = np.nan
    x[2, [c17.index("left_ear"), c17.index("right_ear")]] = np.nan
    x[3, [c17.index("left_ear"), c17.index("right_ear"), c17.index("nose")]] = np.nan
    head = adapt(x, "coco17")[:, JOINT_SETS[CANONICAL].index("head")]
    np.testing.assert_allclose(head[0], [0.0, -0.3, 2.2], atol=1e-6)
    np.testing.assert_allclose(head[1], [-0.1, -0.3, 2.4], atol=1e-6)
    np.testing.assert_allclose(head[2], [0.0, -0.2, 1.9], atol=1e-6)
    assert np.isnan(head[3]).all()
    whole = adapt(x[:1], "coco17")
    np.testing.assert_array_equal(adapt(x, "coco17")[:1], whole)


def test_kard_hand_becomes_wrist_and_msr_keeps_wrist() -> None:
    kard = _named("kard15", {"right_hand": (-0.3, 0.2, 2.0), "left_foot": (0.1, 0.9, 2.1)})
    out = adapt(kard, "kard15")
    c = JOINT_SETS[CANONICAL]
    np.testing.assert_allclose(out[c.index("right_wrist")], [-0.3, 0.2, 2.0])
    np.testing.assert_allclose(out[c.index("left_ankle")], [0.1, 0.9, 2.1])
    msr = _named("msr20", {"right_wrist": (1.0, 2.0, 3.0), "right_hand": (7.0, 7.0, 7.0)})
    np.testing.assert_allclose(adapt(msr, "msr20")[c.index("right_wrist")], [1.0, 2.0, 3.0])



def test_wrong_shape_and_unknown_set_are_clear() -> None:
    with pytest.raises(JointSetError, match=r"shape \(3, 14, 3\).*'kard15'.*\(\.\.\., 15, 3\)"):
        adapt(np.zeros((3, 14, 3)), "kard15")
    with pytest.raises(JointSetError, match="unknown joint set 'nope'; known: "):
        joint_names("nope")


@given(skeletons())
@fast
def test_skeleton_joints_in_matches_adapt(sk: tuple[str, np.ndarray]) -> None:
    from drivers.types import Skeleton

    name, j = sk
    s = Skeleton(0, name, j[0], np.ones(len(j[0]), np.float32))
    assert s.joints_in(name) is s.joints_m  # same set: no copy
    np.testing.assert_array_equal(s.joints_in(CANONICAL), adapt(j[0], name, CANONICAL))
