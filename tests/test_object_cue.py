"""The object cue in NBNN, objects.csv of the imported datasets, and stream matching."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import Imported

from drivers.skeleton_dataset import Segment
from edge_app.recognition.descriptor import FeatureConfig
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import cue_objects, load_samples, parse_object_cue
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.spotting import SpottedAction as Detection
from edge_app.spotting.stream_eval import interval_iou, match, score

CFG = FeatureConfig(channels=("fcc", "fcp", "fci", "td"), co=True, frames="uniform", n_frames=8)


def _hand_to_mouth(n: int, seed: int) -> list[np.ndarray]:
    """The same movement (right wrist up to the head) for 'drink' and 'eat'."""
    rng = np.random.default_rng(seed)
    base = rng.normal(scale=0.3, size=(15, 3)).astype(np.float32)
    out = []
    for _ in range(n):
        seg = np.repeat(base[None], 20, axis=0) + rng.normal(scale=0.03, size=(20, 15, 3))
        seg[:, 8, 1] -= np.linspace(0, 0.5, 20)
        out.append(seg.astype(np.float32))
    return out


def test_object_cue_separates_actions_with_the_same_movement() -> None:
    segs = _hand_to_mouth(16, 0)
    labels = ["drink"] * 8 + ["eat"] * 8
    objects = ["cup"] * 8 + ["fork"] * 8
    model = NBNNClassifier(features=CFG, n_components=8).fit(segs[::2], labels[::2],
                                                             objects[::2])
    assert model.object_actions_ == {"cup": ["drink"], "fork": ["eat"]}
    test, truth, objs = segs[1::2], labels[1::2], objects[1::2]
    without = (model.predict(test) == np.array(truth)).mean()
    with_cue = (model.predict(test, objs) == np.array(truth)).mean()
    assert with_cue == 1.0 and without < 1.0
    # the cue is soft and only touches classes never seen with the object
    raw = model.decision_scores(test[:1])
    cued = model.decision_scores(test[:1], ["cup"])
    d = list(model.classes_).index("drink")
    assert cued[0, d] == raw[0, d]
    assert cued[0, 1 - d] == pytest.approx(raw[0, 1 - d] * (1 + model.object_penalty))
    # no observation, or an object never seen in training: no change
    np.testing.assert_array_equal(model.decision_scores(test[:1], [None]), raw)
    np.testing.assert_array_equal(model.decision_scores(test[:1], ["remote"]), raw)


def test_cue_modes() -> None:
    from edge_app.recognition.evaluation import Sample

    z = np.zeros((3, 15, 3), np.float32)
    samples = [Sample(str(i), "a", "1", "1", z, obj) for i, obj in
               enumerate(["cup", "none", "bottle"] * 20)]
    assert cue_objects(samples, "none") is None
    assert cue_objects(samples, "oracle") == [s.object for s in samples]
    noisy = cue_objects(samples, "noisy:0.5")
    assert noisy is not None
    wrong = sum(a != s.object for a, s in zip(noisy, samples, strict=True))
    assert 15 <= wrong <= 45  # about half, and a replaced object is always a different one
    assert cue_objects(samples, "noisy:0") == [s.object for s in samples]
    for bad in ("noisy:2", "noisy:x", "always"):
        with pytest.raises(RecognitionError, match="object-cue"):
            parse_object_cue(bad)


def test_imported_datasets_carry_object_annotations(kard: Imported, florence: Imported) -> None:
    for (_, ds), drink_object in ((kard, "cup"), (florence, "bottle")):
        samples = load_samples(ds)
        by_label: dict[str, set[str | None]] = {}
        for s in samples:
            by_label.setdefault(s.label, set()).add(s.object)
        assert by_label["drink"] == {drink_object}
        phone = "phone_call" if "phone_call" in by_label else "answer_phone"
        assert by_label[phone] == {"cell phone"}
        assert by_label["sit_down"] == {"none"}


def test_pku_mmd_matching_on_a_hand_made_case() -> None:
    assert interval_iou((0, 9), (5, 14)) == pytest.approx(5 / 15)
    truth = [("walk", 0, 99), ("sit", 100, 149)]
    dets = [("walk", 10, 99, 0.9), ("walk", 0, 50, 0.5), ("sit", 100, 120, 0.8),
            ("sit", 300, 320, 0.7)]
    pairs = match(dets, truth, 0.5)
    assert sorted(pairs) == [(0, 0)]  # sit (IoU 21/50 < 0.5) and the duplicate walk miss
    assert sorted(match(dets, truth, 0.3)) == [(0, 0), (2, 1)]
    d = [Detection("walk", 0, 0, 0.9, 10, 99, t_emit_ns=int(4.5e9))]
    sc = score([(d, [Segment("r", "walk", 0, 99), Segment("r", "sit", 100, 149)])], fps=25.0)
    assert (sc.precision, sc.recall) == (1.0, 0.5)
    assert sc.f1 == pytest.approx(2 / 3)
    assert sc.latency_s == pytest.approx(4.5 - 99 / 25)
