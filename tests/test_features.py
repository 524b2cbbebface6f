"""EigenJoints channels and pre-processing against small hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from edge_app.errors import SegmentError
from edge_app.recognition import eigenjoints as ej
from edge_app.recognition.descriptor import FeatureConfig, block_sizes, describe, prepare
from edge_app.recognition.preprocess import fill_missing, select_frames

# Three frames of two joints, chosen so every difference is easy to write down.
P = np.array([
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
    [[0.0, 1.0, 0.0], [1.0, 0.0, 2.0]],
    [[0.0, 3.0, 0.0], [1.0, 0.0, 2.0]],
], dtype=np.float32)


def test_fcc_is_pairwise_difference_within_frame() -> None:
    # pair (0, 1): p0 - p1
    np.testing.assert_array_equal(ej.fcc(P), [[-1, 0, 0], [-1, 1, -2], [-1, 3, -2]])


def test_fcp_all_pairs_and_co() -> None:
    out = ej.fcp(P).reshape(3, 2, 2, 3)
    # frame 1, joint i=0 minus joint j=1 of frame 0: (0,1,0) - (1,0,0)
    np.testing.assert_array_equal(out[1, 0, 1], [-1, 1, 0])
    # frame 0 compares with itself
    np.testing.assert_array_equal(out[0, 0, 0], [0, 0, 0])
    co = ej.fcp(P, co=True)
    np.testing.assert_array_equal(co, [[0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 2], [0, 2, 0, 0, 0, 0]])


def test_fcn_next_frame() -> None:
    co = ej.fcn(P, co=True)
    np.testing.assert_array_equal(co, [[0, -1, 0, 0, 0, -2], [0, -2, 0, 0, 0, 0],
                                       [0, 0, 0, 0, 0, 0]])
    assert ej.fcn(P).shape == (3, 12)


def test_fci_against_first_frame() -> None:
    co = ej.fci(P, co=True)
    np.testing.assert_array_equal(co[2], [0, 3, 0, 0, 0, 2])
    full = ej.fci(P).reshape(3, 2, 2, 3)
    np.testing.assert_array_equal(full[2, 1, 0], [1, 0, 2])  # p1(t=2) - p0(t=0)


def test_td_absolute_and_relative() -> None:
    np.testing.assert_allclose(ej.td(P), [[0, 0], [1, 2], [3, 2]])
    np.testing.assert_allclose(ej.td(P, relative=True), [[0, 0], [1 / 3, 1], [1, 1]])
    still = np.zeros((4, 2, 3), np.float32)
    np.testing.assert_array_equal(ej.td(still, relative=True), 0)  # no division by zero


def test_channel_dims_match_paper() -> None:
    # 20 joints: 190 + 400 + 400 pairs x 3 = 2970 dims
    cfg = FeatureConfig(channels=("fcc", "fcp", "fci"))
    assert sum(block_sizes(cfg, 20)) == 2970
    co = FeatureConfig(channels=("fcc", "fcp", "fci", "fcn", "td"), co=True)
    assert block_sizes(co, 20) == [570, 60, 60, 60, 20]


def test_describe_concatenates_channels_in_order() -> None:
    rng = np.random.default_rng(1)
    seg = rng.normal(size=(7, 15, 3)).astype(np.float32)
    cfg = FeatureConfig(channels=("fcc", "td"), co=True)
    d = describe(seg, "canonical15", cfg)
    assert d.shape == (7, 105 * 3 + 15)
    np.testing.assert_allclose(d[:, :315], ej.fcc(seg))


def test_fill_missing_interpolates_and_holds_edges() -> None:
    seg = np.zeros((5, 2, 3), np.float32)
    seg[:, 0, 0] = [np.nan, 1, np.nan, 3, np.nan]
    out = fill_missing(seg)
    np.testing.assert_allclose(out[:, 0, 0], [1, 1, 2, 3, 3])


def test_fill_missing_drops_empty_frames_and_rejects_lost_joints() -> None:
    seg = np.ones((4, 2, 3), np.float32)
    seg[1] = np.nan
    assert fill_missing(seg).shape == (3, 2, 3)
    seg[:, 1] = np.nan
    with pytest.raises(SegmentError, match="missing in every frame"):
        fill_missing(seg)


@pytest.mark.parametrize("frames", [0, 1])
def test_too_short_segments_are_errors(frames: int) -> None:
    with pytest.raises(SegmentError, match="at least 2"):
        describe(np.ones((frames, 15, 3), np.float32), "canonical15", FeatureConfig())


def test_uniform_resampling_interpolates_linearly() -> None:
    seg = np.arange(3, dtype=np.float32)[:, None, None] * np.ones((3, 1, 3), np.float32)
    out = select_frames(seg, "uniform", 5)
    np.testing.assert_allclose(out[:, 0, 0], [0, 0.5, 1, 1.5, 2])


def test_energy_selection_puts_more_frames_where_motion_is() -> None:
    # still for 10 frames, then moves for 10: more samples land in the moving half
    x = np.concatenate([np.zeros(10), np.linspace(0, 1, 10)]).astype(np.float32)
    seg = np.zeros((20, 1, 3), np.float32)
    seg[:, 0, 0] = x
    out = select_frames(seg, "energy", 10)
    moving = np.count_nonzero(out[:, 0, 0] > 0)
    assert moving > 5


def test_body_normalisation_cancels_translation_and_scale() -> None:
    rng = np.random.default_rng(0)
    seg = rng.normal(size=(6, 15, 3)).astype(np.float32)
    cfg = FeatureConfig(center="hip_center", scale="torso")
    a = prepare(seg, "canonical15", cfg)
    b = prepare(seg * 2.0 + np.float32(5.0), "canonical15", cfg)
    np.testing.assert_allclose(a, b, atol=1e-5)
