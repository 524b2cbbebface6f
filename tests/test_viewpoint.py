"""Re-viewing skeletons from a pitched, raised camera (``recognition.viewpoint``) and the
training-time view augmentation of ``NBNNClassifier(augment_views=N)``."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported

from edge_app import modelfile
from edge_app.recognition.descriptor import FeatureConfig
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import Sample, run_protocol, splits
from edge_app.recognition.geometry import gravity_rotation, up_from_attitude
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.viewpoint import (
    HEIGHT_RANGE_M,
    PITCH_RANGE_DEG,
    ROLL_RANGE_DEG,
    CameraView,
    draw_views,
    seen_from,
    sequence_key,
    with_views,
)

CFG = FeatureConfig(channels=("fcc", "fcp", "fci", "fcn", "td"), co=True, center="hip_center",
                    scale="torso", frames="uniform", n_frames=10)
C30, S30 = math.cos(math.radians(30)), 0.5

# A hand-made skeleton 3 m in front of a level camera at 1.0 m: the head 0.5 m above the lens,
# a foot 1.0 m below it and 0.1 m to the right.
HEAD = (0.0, -0.5, 3.0)
FOOT = (0.1, 1.0, 3.0)


def test_pitch_and_height_on_a_hand_made_skeleton() -> None:
    """Camera raised to 1.5 m (the head's height) and pitched 30° down: relative to the new
    centre the head is (0, 0, 3) and the foot (0.1, 1.5, 3); pitching down by θ maps
    (x, y, z) to (x, y cos θ − z sin θ, y sin θ + z cos θ)."""
    joints = np.array([[HEAD, FOOT]], np.float32)  # (T=1, J=2, 3)
    got = seen_from(joints, CameraView(math.radians(30), 0.0, 1.5))
    want = [[0.0, -3 * S30, 3 * C30],  # (0, −1.5, 2.598)
            [0.1, 1.5 * C30 - 3 * S30, 1.5 * S30 + 3 * C30]]  # (0.1, −0.201, 3.348)
    np.testing.assert_allclose(got[0], want, atol=1e-6)
    # the same height: a pure rotation about the lens; only the height: a pure shift
    np.testing.assert_allclose(seen_from(joints, CameraView(math.radians(30)))[0, 0],
                               [0.0, -0.5 * C30 - 3 * S30, -0.5 * S30 + 3 * C30], atol=1e-6)
    np.testing.assert_allclose(seen_from(joints, CameraView(height_m=0.8))[0],
                               [[0.0, -0.7, 3.0], [0.1, 0.8, 3.0]], atol=1e-6)


def test_roll_on_a_hand_made_skeleton() -> None:
    """Rolled 90° (calibration's convention, up = (−1, 0, 0) in the camera): (x, y, z) is seen
    as (y, −x, z), so the head straight above the lens lies on the camera's −x axis."""
    joints = np.array([[HEAD, FOOT]], np.float32)
    got = seen_from(joints, CameraView(0.0, math.radians(90), 1.0))
    np.testing.assert_allclose(got[0], [[-0.5, 0.0, 3.0], [1.0, -0.1, 3.0]], atol=1e-6)


def test_the_view_is_rigid_and_level_undoes_its_rotation() -> None:
    rng = np.random.default_rng(3)
    joints = rng.normal(size=(7, 15, 3)).astype(np.float32)
    view = CameraView(math.radians(23), math.radians(-4), 1.37)
    seen = seen_from(joints, view)
    d = np.linalg.norm(joints[:, :, None] - joints[:, None], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(seen[:, :, None] - seen[:, None], axis=-1), d,
                               atol=1e-5)
    r = gravity_rotation(up_from_attitude(view.pitch_rad, view.roll_rad)).astype(np.float32)
    back = seen @ r.T  # the level camera's view again
    np.testing.assert_allclose(back, joints - np.float32([0.0, -0.37, 0.0]), atol=1e-5)
    with pytest.raises(RecognitionError, match="expected"):
        seen_from(np.zeros((4, 2)), view)


def test_views_are_drawn_in_a_robots_ranges_deterministically() -> None:
    views = draw_views(200, seed=5, key=123)
    assert views == draw_views(200, seed=5, key=123)
    assert views != draw_views(200, seed=6, key=123)
    assert views != draw_views(200, seed=5, key=124)
    for values, (lo, hi) in (([v.height_m for v in views], HEIGHT_RANGE_M),
                             ([math.degrees(v.pitch_rad) for v in views], PITCH_RANGE_DEG),
                             ([math.degrees(v.roll_rad) for v in views], ROLL_RANGE_DEG)):
        assert lo <= min(values) and max(values) <= hi
        assert max(values) - min(values) > 0.8 * (hi - lo)  # spread over the range
    with pytest.raises(RecognitionError, match="augment_views=-1"):
        draw_views(-1, 0, 0)


def _toy(n_per_class: int = 4, seed: int = 0) -> tuple[list[np.ndarray], list[str]]:
    """Two synthetic actions on canonical15: raise the left wrist, raise the right wrist."""
    rng = np.random.default_rng(seed)
    base = rng.normal(scale=0.3, size=(15, 3)).astype(np.float32)
    segs, labels = [], []
    for label, joint in (("raise_left", 5), ("raise_right", 8)):
        for _ in range(n_per_class):
            t = int(rng.integers(12, 20))
            seg = np.repeat(base[None], t, axis=0) + rng.normal(scale=0.02, size=(t, 15, 3))
            seg[:, joint, 1] -= np.linspace(0, 0.6, t)
            segs.append(seg.astype(np.float32))
            labels.append(label)
    return segs, labels


def test_a_sequence_gets_the_same_views_whatever_trains_beside_it() -> None:
    segs, _ = _toy()
    alone, src = with_views(segs[3:4], 2, seed=0)
    together, src2 = with_views(segs, 2, seed=0)
    assert src.tolist() == [0, 0, 0] and len(together) == 3 * len(segs)
    assert src2.tolist() == [*range(len(segs)), *np.repeat(np.arange(len(segs)), 2)]
    k = len(segs) + 2 * 3  # segment 3's first view in the whole set
    for a, b in zip(alone[1:], together[k:k + 2], strict=True):
        np.testing.assert_array_equal(a, b)
    assert sequence_key(segs[3]) == sequence_key(segs[3].copy())
    assert not np.allclose(alone[1], segs[3])  # a view is not the original


def test_fit_trains_on_the_views_deterministically_per_seed() -> None:
    segs, labels = _toy()
    plain = NBNNClassifier(features=CFG, n_components=8).fit(segs, labels)
    a = NBNNClassifier(features=CFG, n_components=8, augment_views=2).fit(segs, labels)
    b = NBNNClassifier(features=CFG, n_components=8, augment_views=2).fit(segs, labels)
    c = NBNNClassifier(features=CFG, n_components=8, augment_views=2,
                       augment_seed=1).fit(segs, labels)
    assert plain.n_train_segments_ == len(segs) and a.n_train_segments_ == 3 * len(segs)
    assert a.train_.shape[0] == 3 * plain.train_.shape[0]
    np.testing.assert_array_equal(a.train_, b.train_)
    assert not np.allclose(a.train_, c.train_)
    # mirror and views together: every view is mirrored too
    m = NBNNClassifier(features=CFG, n_components=8, augment_views=2, mirror=True)
    assert m.fit(segs, labels).n_train_segments_ == 6 * len(segs)
    assert a.get_params()["augment_views"] == 2
    with pytest.raises(RecognitionError, match="augment_views=2 needs the views"):
        a.fit_descriptors([a.describe(s) for s in segs], labels)
    with pytest.raises(RecognitionError, match="augment_views=-1"):
        NBNNClassifier(features=CFG, augment_views=-1).fit(segs, labels)


def test_run_protocol_augments_the_training_subjects_only() -> None:
    """LOSO with an augmenting model gives the predictions of a model fitted on the training
    subjects' segments (and their views) alone, tested on the held-out subject's untouched
    joints: nothing of a test subject is re-viewed or trained on."""
    segs, labels = _toy(6)
    samples = [Sample(f"s{i}", lab, str(i % 3 + 1), "1", seg)
               for i, (seg, lab) in enumerate(zip(segs, labels, strict=True))]
    folds = splits(samples, "loso")
    make = partial(NBNNClassifier, features=CFG, n_components=8, augment_views=2)
    res = run_protocol(samples, folds, make, "ALL", "toy")
    for train, test in folds:
        model = make().fit([segs[i] for i in train], [labels[i] for i in train])
        assert model.n_train_segments_ == 3 * len(train)
        want = model.predict([segs[i] for i in test])
        got = {p[0]: p[2] for p in res.predictions}
        assert [got[samples[i].id] for i in test] == want.tolist()


Cli = Callable[[Sequence[str]], int]


def test_cli_augment_views(cli: Cli, florence: Imported, tmp_path: Path) -> None:
    """``--augment-views`` on evaluate (recorded in the JSON) and train (the model trains on
    the views and keeps the option)."""
    _, ds = florence
    out = tmp_path / "e.json"
    assert cli(["evaluate", str(ds.root), "--variant", "eigenjoints", "--augment-views", "1",
                "--json", str(out), "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert doc["options"]["classifier"]["augment_views"] == 1
    assert doc["results"][0]["accuracy"] > 0.6
    model = tmp_path / "m.npz"
    assert cli(["train", str(ds.root), "--out", str(model), "--variant", "eigenjoints",
                "--augment-views", "1", "--exclude-subjects", "10", "--no-progress"]) == 0
    rec = modelfile.load(model).recogniser
    assert rec.augment_views == 1
    assert rec.n_train_segments_ == 2 * modelfile.load(model).provenance.training["n_segments"]
