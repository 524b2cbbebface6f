"""NBNN against a brute-force reference, save/load round trips, and bad input."""

from __future__ import annotations

import json
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from edge_app import modelfile
from edge_app.errors import ModelFormatError, NotFittedError, SegmentError
from edge_app.recognition.descriptor import FeatureConfig
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.nbnn import NBNNClassifier, margin_confidence
from edge_app.recognition.search import ExactSearch

CFG = FeatureConfig(channels=("fcc", "fcp", "fci", "fcn", "td"), co=True, center="hip_center",
                    scale="torso", frames="uniform", n_frames=10)


def _toy(n_per_class: int = 6, seed: int = 0) -> tuple[list[np.ndarray], list[str]]:
    """Three synthetic 'actions' on canonical15: raise left wrist, raise right wrist, squat."""
    rng = np.random.default_rng(seed)
    base = rng.normal(scale=0.3, size=(15, 3)).astype(np.float32)
    segs, labels = [], []
    for label, joint, axis in (("raise_left", 5, 1), ("raise_right", 8, 1), ("squat", 0, 1)):
        for _ in range(n_per_class):
            t = rng.integers(12, 30)
            seg = np.repeat(base[None], t, axis=0) + rng.normal(scale=0.02, size=(t, 15, 3))
            seg[:, joint, axis] -= np.linspace(0, 0.6, t)
            segs.append(seg.astype(np.float32))
            labels.append(label)
    return segs, labels


def _brute_force_scores(model: NBNNClassifier, segs: list[np.ndarray]) -> np.ndarray:
    """Video-to-class distance by explicit loops over classes, frames and training rows."""
    bounds = [*model.class_starts_.tolist(), model.train_.shape[0]]
    out = np.zeros((len(segs), len(model.classes_)))
    for i, seg in enumerate(segs):
        q = model.transform(seg).astype(np.float64)
        for c in range(len(model.classes_)):
            rows = model.train_[bounds[c]:bounds[c + 1]].astype(np.float64)
            total = 0.0
            for d in q:
                total += min(float(((d - r) ** 2).sum()) for r in rows)
            out[i, c] = total / len(q)
    return out


def test_exact_search_equals_brute_force() -> None:
    segs, labels = _toy()
    model = NBNNClassifier(features=CFG, n_components=16).fit(segs[::2], labels[::2])
    test = segs[1::2]
    np.testing.assert_allclose(model.decision_scores(test), _brute_force_scores(model, test),
                               rtol=1e-3, atol=1e-4)
    assert (model.predict(test) == np.array(labels[1::2])).mean() == 1.0


def test_exact_search_chunking_gives_same_answer() -> None:
    rng = np.random.default_rng(3)
    data = rng.normal(size=(300, 8)).astype(np.float32)
    starts = np.array([0, 100, 250])
    q = rng.normal(size=(37, 8)).astype(np.float32)
    big = ExactSearch(data, starts).min_sq_dist(q)
    small = ExactSearch(data, starts, max_elems=600).min_sq_dist(q)  # 2 query rows per chunk
    np.testing.assert_allclose(big, small, rtol=1e-5)
    ref = np.stack([((q[:, None] - data[None, lo:hi]) ** 2).sum(-1).min(1)
                    for lo, hi in ((0, 100), (100, 250), (250, 300))], axis=1)
    np.testing.assert_allclose(big, ref, rtol=1e-4, atol=1e-4)


def test_flann_was_retired_and_older_files_load_with_exact_search() -> None:
    """A recogniser state from before FLANN's retirement (its flann_trees/flann_checks kept,
    search "flann") loads as exact search and predicts as the exact model; asking for FLANN
    now is an error that says so."""
    segs, labels = _toy()
    exact = NBNNClassifier(features=CFG, n_components=16).fit(segs, labels)
    state = exact.to_state()
    old = replace(state, params={**state.params, "search": "flann", "flann_trees": 4,
                                 "flann_checks": 128})
    back = NBNNClassifier.from_state(old)
    assert back.search == "exact"
    np.testing.assert_array_equal(back.predict(segs), exact.predict(segs))
    with pytest.raises(RecognitionError, match="FLANN was retired"):
        NBNNClassifier(features=CFG, search="flann").fit(segs, labels)


def test_confidence_is_relative_margin() -> None:
    conf = margin_confidence(np.array([[1.0, 4.0, 2.0], [3.0, 3.0, 5.0]], np.float32))
    np.testing.assert_allclose(conf, [0.5, 0.0])
    segs, labels = _toy()
    model = NBNNClassifier(features=CFG, n_components=16).fit(segs, labels)
    pred, conf = model.predict_with_confidence(segs[:3])
    assert pred.shape == (3,) and np.all((conf >= 0) & (conf <= 1))


def test_save_load_round_trip(tmp_path: Path) -> None:
    segs, labels = _toy()
    model = NBNNClassifier(features=CFG, n_components=16).fit(segs, labels)
    path = modelfile.save(tmp_path / "m.npz", model, training={"dataset": "toy", "n": len(segs)})
    trained = modelfile.load(path)
    loaded = trained.recogniser
    assert loaded.joint_set == "canonical15"
    np.testing.assert_array_equal(model.decision_scores(segs), loaded.decision_scores(segs))
    assert loaded.get_params()["features"] == CFG
    assert trained.provenance.training["dataset"] == "toy" and trained.spotter is None
    assert loaded.classes_.tolist() == ["raise_left", "raise_right", "squat"]
    with zipfile.ZipFile(path) as z:  # arrays only: nothing a pickle could hide in
        assert all(name.endswith(".npy") for name in z.namelist())


def test_load_refuses_another_version(tmp_path: Path) -> None:
    segs, labels = _toy()
    path = modelfile.save(tmp_path / "m.npz",
                          NBNNClassifier(features=CFG, n_components=16).fit(segs, labels))
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    meta["format"] = "edge-app-model/999"
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "future.npz", **arrays)
    with pytest.raises(ModelFormatError, match="edge-app-model/999"):
        modelfile.load(tmp_path / "future.npz")


def test_truncated_or_garbage_model_file(tmp_path: Path) -> None:
    segs, labels = _toy()
    path = modelfile.save(tmp_path / "m.npz",
                          NBNNClassifier(features=CFG, n_components=16).fit(segs, labels))
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFormatError, match=r"cut\.npz"):
        modelfile.load(tmp_path / "cut.npz")
    with pytest.raises(ModelFormatError, match="does not exist"):
        modelfile.load(tmp_path / "nope.npz")


def test_not_fitted_and_bad_params() -> None:
    with pytest.raises(NotFittedError, match="not fitted"):
        NBNNClassifier().predict([np.zeros((5, 15, 3), np.float32)])
    segs, labels = _toy(2)
    with pytest.raises(RecognitionError, match="normalisation='max'"):
        NBNNClassifier(normalisation="max").fit(segs, labels)
    with pytest.raises(RecognitionError, match="at least 2"):
        NBNNClassifier(features=CFG).fit(segs[:2], labels[:2])  # one class only
    with pytest.raises(RecognitionError, match="3 segments but 2 labels"):
        NBNNClassifier(features=CFG).fit(segs[:3], labels[:2])


def test_bad_segments_are_specific_errors() -> None:
    segs, labels = _toy()
    model = NBNNClassifier(features=CFG, n_components=16).fit(segs, labels)
    with pytest.raises(SegmentError, match=r"expects \(T, 15, 3\)"):
        model.predict([np.zeros((10, 20, 3), np.float32)])
    with pytest.raises(SegmentError, match="at least 2"):
        model.predict([segs[0][:1]])
    with pytest.raises(SegmentError, match="at least 2"):
        model.predict([np.zeros((0, 15, 3), np.float32)])
    nan = segs[0].copy()
    nan[3:5, 5] = np.nan  # a briefly lost wrist is interpolated, not an error
    assert model.predict([nan])[0] == model.predict([segs[0]])[0]
