"""auto's top-k ensemble (issue 26, lever 1): the cost combination by hand, the choice of k on
hand-made inner costs, the ensemble against its members fitted one by one, and its model file."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import Imported

from edge_app import modelfile
from edge_app.errors import ModelFormatError
from edge_app.recognition.ensemble import EnsembleClassifier, combine, make_recogniser
from edge_app.recognition.evaluation import load_samples
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.selection import ensemble_choice, ranking
from edge_app.recognition.variants import make_classifier


def test_combine_divides_each_row_by_its_mean_then_averages() -> None:
    a = np.array([[1.0, 2.0, 3.0], [10.0, 10.0, 40.0]], np.float32)  # means 2 and 20
    b = np.array([[6.0, 2.0, 4.0], [3.0, 1.0, 2.0]], np.float32)  # means 4 and 2
    want = np.array([[(0.5 + 1.5) / 2, (1.0 + 0.5) / 2, (1.5 + 1.0) / 2],
                     [(0.5 + 1.5) / 2, (0.5 + 0.5) / 2, (2.0 + 1.0) / 2]], np.float32)
    np.testing.assert_allclose(combine([a, b]), want, rtol=1e-6)
    # a scale-free mean: a member whose costs are 1000x larger weighs the same
    np.testing.assert_allclose(combine([1000 * a, b]), want, rtol=1e-6)
    np.testing.assert_array_equal(combine([a]), a / a.mean(axis=1, keepdims=True))


def test_ensemble_choice_ranks_by_inner_score_and_picks_k_by_the_same_folds() -> None:
    """Four samples of classes 0,1,0,1. Ranked: x (3/4), y (2/4), z (2/4, after y: ties go to
    the earlier). x alone gets sample 3 wrong; x+y gets all four; x+y+z two (sample 1 a tie,
    which argmin gives to class 0)."""
    y_true = np.array([0, 1, 0, 1], np.intp)
    costs = {
        "x": np.array([[0.5, 1.5], [1.5, 0.5], [0.6, 1.4], [0.9, 1.1]]),    # 3 wrong
        "y": np.array([[1.2, 0.8], [1.4, 0.6], [1.2, 0.8], [1.4, 0.6]]),    # 0 and 2 wrong
        "z": np.array([[1.9, 0.1], [0.1, 1.9], [0.4, 1.6], [1.5, 0.5]]),    # 0 and 1 wrong
    }
    scores = {c: float(np.mean(np.argmin(v, axis=1) == y_true)) for c, v in costs.items()}
    assert scores == {"x": 0.75, "y": 0.5, "z": 0.5}
    ranked = ranking(scores, "x", ["x", "y", "z"])
    assert ranked == ["x", "y", "z"]
    members, by_k = ensemble_choice(costs, ranked, y_true, sizes=(1, 2, 3, 5))
    assert members == ("x", "y")
    assert by_k == {"1": 0.75, "2": 1.0, "3": 0.5}  # k = 5 is capped at the 3 candidates
    # x+z gets two of four: no better than x alone, which stays alone
    members, _ = ensemble_choice({"x": costs["x"], "z": costs["z"]}, ["x", "z"], y_true,
                                 sizes=(1, 2))
    assert members == ("x",)
    tie = {"x": costs["x"], "w": costs["x"] * 2.0}  # the same ranking twice: a tie, k = 1
    assert ensemble_choice(tie, ["x", "w"], y_true, sizes=(1, 2))[0] == ("x",)
    # the pool: the winner at its frame count first, its other frame counts left out
    sc = {"co": 0.9, "td": 0.8, "nf": 0.85, "co/n15": 0.95, "co/n30": 0.7}
    assert ranking(sc, "co/n15", ["co", "td", "nf", "co/n15", "co/n30"]) == ["co/n15", "nf",
                                                                             "td"]
    assert ranking(sc, "nf", ["co", "td", "nf"]) == ["nf", "co", "td"]


@pytest.fixture(scope="module")
def florence_parts(florence: Imported) -> tuple[list, list]:  # type: ignore[type-arg]
    _, ds = florence
    samples = load_samples(ds)
    train = [s for s in samples if s.subject in {"1", "2", "3", "4", "5", "6"}]
    test = [s for s in samples if s.subject in {"9", "10"}]
    return train, test


def test_the_ensemble_is_its_members_combined_and_its_file_round_trips(
        florence_parts: tuple[list, list], tmp_path: Path) -> None:  # type: ignore[type-arg]
    train, test = florence_parts
    variants = ["co/mirror", "nf+td+co/fcc2", "td"]
    ens = make_recogniser(variants, "canonical15", n_components=32)
    assert isinstance(ens, EnsembleClassifier) and ens.mirror
    assert isinstance(make_recogniser(["co"], "canonical15"), NBNNClassifier)
    args = ([s.joints for s in train], [s.label for s in train], [s.object for s in train])
    ens.fit(*args, fps=30.0)
    alone = [make_classifier(v, "canonical15", n_components=32).fit(*args, fps=30.0)
             for v in variants]
    joints = [s.joints for s in test]
    want = combine([m.decision_scores(joints) for m in alone])
    np.testing.assert_allclose(ens.decision_scores(joints), want, rtol=1e-5)
    labels, conf = ens.predict_with_confidence(joints)
    np.testing.assert_array_equal(labels, ens.classes_[np.argmin(want, axis=1)])
    assert ((conf >= 0) & (conf <= 1)).all()
    assert ens.train_durations_s_ == alone[0].train_durations_s_
    descs = [ens.describe(j) for j in joints]  # the evaluation path: tuples of descriptors
    np.testing.assert_allclose(ens.scores_from_descriptors(descs), want, rtol=1e-5)

    path = modelfile.save(tmp_path / "e.npz", ens, training={"members": variants})
    back = modelfile.load(path).recogniser
    assert isinstance(back, EnsembleClassifier) and back.variants == variants
    np.testing.assert_array_equal(back.predict(joints), ens.predict(joints))
    single = modelfile.load(modelfile.save(tmp_path / "one.npz", alone[0])).recogniser
    assert isinstance(single, NBNNClassifier)

    with np.load(path, allow_pickle=False) as z:  # a member's descriptors changed: refused
        arrays = {k: z[k] for k in z.files}
    arrays["ensemble.2.train"] = arrays["ensemble.2.train"] + np.float32(1e-3)
    bad = tmp_path / "bad.npz"
    np.savez_compressed(bad, **arrays)
    with pytest.raises(ModelFormatError, match="ensemble member 2: its training descriptors"):
        modelfile.load(bad)
    meta = json.loads(arrays["meta"].tobytes().decode())
    meta["ensemble"]["variants"] = variants[:2]
    arrays["ensemble.2.train"] = arrays["ensemble.2.train"] - np.float32(1e-3)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez_compressed(bad, **arrays)
    with pytest.raises(ModelFormatError, match="2 variants for 3 members"):
        modelfile.load(bad)
    assert zipfile.is_zipfile(path)
