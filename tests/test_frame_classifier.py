"""The decoding spotter's frame classifier (issue 26, lever 3): its log-probabilities (hand
computed, fitted on separable frames), the decoder's use of them (a hand-made stream whose only
evidence they are; online equals offline; weight 0 changes nothing), its training inside each
fold's subjects and its model-file round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import Imported

from drivers.joints import adapt
from edge_app.errors import ModelFormatError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig
from edge_app.spotting import SpottingError
from edge_app.spotting import stream_training as st
from edge_app.spotting.decoder import OnlineDecoder, decode
from edge_app.spotting.frame_classifier import (
    FrameClassifier,
    fit_frame_classifier,
    frame_columns,
)
from edge_app.spotting.stream_model import BACKGROUND, DecoderParams, Duration, StreamModel
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain

S = 1_000_000_000
CLASSES = ("a", "b", BACKGROUND)


def test_log_probabilities_hand_computed_and_fitted_on_separable_frames() -> None:
    fc = FrameClassifier(CLASSES, ((1.0, 0.0), (0.0, 1.0), (0.0, 0.0)), (0.0, 0.0, 0.0),
                         (0.0, 0.0), (1.0, 2.0))
    # z = (2, 1): logits (2, 1, 0)
    want = np.array([2.0, 1.0, 0.0]) - math.log(math.exp(2) + math.exp(1) + 1)
    np.testing.assert_allclose(fc.log_proba([[2.0, 2.0]]), [want])
    rng = np.random.default_rng(0)
    centres = {"a": (3.0, 0.0), "b": (0.0, 3.0), BACKGROUND: (-3.0, -3.0)}
    y = np.repeat(list(centres), [50, 80, 300])
    x = np.array([centres[c] for c in y]) + rng.normal(0, 0.5, (y.size, 2))
    fit = fit_frame_classifier(x, y, CLASSES)
    assert fit.classes == CLASSES
    pred = np.array(CLASSES)[np.argmax(fit.log_proba(x), axis=1)]
    assert (pred == y).mean() > 0.99
    with pytest.raises(SpottingError, match=r"missing \['b'\]"):
        fit_frame_classifier(x[y != "b"], y[y != "b"], CLASSES)


def _params(weight: float = 0.0) -> DecoderParams:
    return DecoderParams({"a": Duration(math.log(2.0), 0.3, 1.0, 4.0),
                          "b": Duration(math.log(1.0), 0.3, 0.5, 2.0)},
                         tau=0.1, duration_weight=1.0, lag_s=0.3, frame_weight=weight)


def _scores() -> np.ndarray:
    """10 fps; the costs say nothing (equal everywhere); the frame classifier says a over
    frames 20-39 (log p(a) − log p(bg) = 2) and b over 60-69."""
    c = np.zeros((100, 6))
    c[:, :3] = 1.0
    c[:, 3:] = [-3.0, -3.0, -0.1]
    c[20:40, 3:] = [-0.1, -3.0, -2.1]
    c[60:70, 3:] = [-3.0, -0.1, -2.1]
    return c


def test_the_decoder_adds_the_frame_classifiers_evidence() -> None:
    cols = [*CLASSES, *frame_columns(CLASSES)]
    times = [i * S // 10 for i in range(100)]

    def cuts(weight: float, columns: list[str], c: np.ndarray) -> list[tuple[str, int, int]]:
        return [(d.label, d.seq_start, d.seq_end)
                for d in decode(times, range(100), c, columns, _params(weight))]

    # off (weight 0), or no classifier columns: no evidence, nothing found
    assert cuts(0.0, cols, _scores()) == []
    assert cuts(0.0, cols[:3], _scores()[:, :3]) == []
    # weight 1: 2 per second inside each action, −2.9 outside: both found with their frames
    assert cuts(1.0, cols, _scores()) == [("a", 20, 39), ("b", 60, 69)]
    dec = OnlineDecoder(cols, _params(1.0))
    online = [d for i, row in enumerate(_scores()) for d in dec.push(times[i], i, row)]
    assert online + dec.finish() == decode(times, range(100), _scores(), cols, _params(1.0))
    with pytest.raises(SpottingError, match="no \\['_p:a', '_p:b', '_p:_background'\\]"):
        OnlineDecoder(cols[:3], _params(1.0))


def _model(frames: FrameClassifier | None) -> StreamModel:
    k = 4
    return StreamModel(FrameFeatureConfig(), "canonical15", CLASSES,
                       np.eye(315 + 3 * 45, k, dtype=np.float32), np.zeros(k, np.float32),
                       np.eye(3, k, dtype=np.float32), np.arange(3), _params(0.5),
                       frames=frames)


def test_the_frame_classifier_file_round_trip_and_older_files() -> None:
    fc = FrameClassifier(CLASSES, ((0.1,) * 7, (0.2,) * 7, (0.0,) * 7), (1.0, 0.0, -1.0),
                         (0.0,) * 7, (1.0,) * 7)
    m = _model(fc)
    arrays, meta = m.to_file()
    back = StreamModel.from_file(arrays, meta)
    assert back.frames == fc and back.columns == (*CLASSES, "_p:a", "_p:b", "_p:_background")
    assert back.decoder.frame_weight == 0.5
    # scores: the costs, then log-probabilities that sum to 1
    desc = np.random.default_rng(1).normal(0, 1, (5, 450)).astype(np.float32)
    sc = back.scores(desc)
    assert sc.shape == (5, 6)
    np.testing.assert_allclose(sc[:, :3], m.costs(desc))
    np.testing.assert_allclose(np.exp(sc[:, 3:]).sum(axis=1), 1.0, rtol=1e-5)
    # a file written before the frame classifier: none, and the decoder's weight 0
    old = {k: v for k, v in meta.items() if k != "frames"}
    old["decoder"] = {k: v for k, v in meta["decoder"].items() if k != "frame_weight"}
    back = StreamModel.from_file(arrays, old)
    assert back.frames is None and back.decoder.frame_weight == 0.0 and back.columns == CLASSES
    with pytest.raises(ModelFormatError, match="frame classifier is malformed"):
        StreamModel.from_file(arrays, {**meta, "frames": {"coef": [[1.0]]}})


def test_the_frame_classifier_is_fitted_inside_each_folds_subjects(
        kard: Imported, monkeypatch: pytest.MonkeyPatch) -> None:
    """Three KARD subjects with a chained 'recording' each: with ``frame_classifier`` on, each
    inner fold's classifier is fitted on its training subjects' frames only (as many frames as
    its pools have before compression), and the final model carries one."""
    _, ds = kard
    keep = {"walk", "drink", "sit_down"}
    segs = [(s.subject, s.label, adapt(ds.joints(s.id), ds.joint_set, "canonical15"))
            for s in ds.sequences if s.label in keep and s.subject in ("1", "2", "3")]
    samples = [Sample(f"{sub}/{i}", lab, sub, "1", j, fps=ds.fps)
               for i, (sub, lab, j) in enumerate(segs)]
    recs = []
    for sub in ("1", "2", "3"):
        pieces = [Piece(j, ds.fps, lab) for want in sorted(keep)
                  for s, lab, j in [x for x in segs if x[:2] == (sub, want)][:2]]
        cs = chain(pieces, [], "canonical15", np.random.default_rng(int(sub)),
                   ChainOptions(n_actions=len(pieces), fps=ds.fps, joins=("still",)))
        recs.append(st.from_joints(sub, cs.joints, ds.fps, cs.segments, name=f"rec{sub}"))
    frames_of = {r.subject: r.seqs.size for r in recs}
    seen: list[tuple[set[str], int]] = []
    fit = st.PoolSource.fit

    def spy(self: st.PoolSource, subjects: set[str]) -> StreamModel:
        m = fit(self, subjects)
        seen.append((set(subjects), m.train.shape[0]))
        assert m.frames is not None and m.frames.classes == m.classes
        return m

    monkeypatch.setattr(st.PoolSource, "fit", spy)
    opt = st.StreamTraining(st.PoolOptions(n_components=16), n_folds=3, frame_classifier=True)
    model, report = st.train_stream_model(samples, recs, "canonical15", opt, progress=False)
    assert [sorted(s) for s, _ in seen] == [["2", "3"], ["1", "3"], ["1", "2"], ["1", "2", "3"]]
    for subjects, rows in seen:  # uncompressed pools: every frame of the fold's recordings
        assert rows == sum(frames_of[s] for s in subjects)
    assert model.frames is not None and model.columns[4:] == frame_columns(model.classes)
    assert "frame_weight" in report.params
