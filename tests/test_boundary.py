"""The decoding spotter's boundary model (issue 26, lever 3): labels from exact boundaries
(hand-computed, decimated too), trained on the synthetic streams' exact boundaries only, the
decoder's use of its scores (a hand-made cut moved; online equals offline; weight 0 changes
nothing) and its model-file round trip."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import Imported

from drivers.joints import adapt
from edge_app.errors import ModelFormatError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig
from edge_app.spotting import SpottingError
from edge_app.spotting import stream_training as st
from edge_app.spotting.boundary import (
    BOUNDARY_COLUMNS,
    END,
    NEITHER,
    START,
    BoundaryModel,
    boundary_labels,
)
from edge_app.spotting.decoder import OnlineDecoder, decode
from edge_app.spotting.stream_model import BACKGROUND, DecoderParams, Duration, StreamModel
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain

S = 1_000_000_000


def test_boundary_labels_hand_computed_and_decimated() -> None:
    """30 fps, a over frames 5-9 and b over 10-15, width 0.05 s (one frame each side)."""
    t = (np.arange(20) * S // 30).astype(np.int64)
    segs = [("a", 5, 9), ("b", 10, 15)]
    got = boundary_labels(t, np.arange(20), segs, 0.05)
    n, s, e = NEITHER, START, END
    assert got.tolist() == [n, n, n, n, s, s, s, n, e, e, s, s, n, n, e, e, e, n, n, n]
    # every other frame kept (seqs 0, 2, ..., 18): a starts at its first kept frame (6) and
    # ends at its last (8), b at 10 and 14; the same rule in time
    keep = np.arange(0, 20, 2)
    got = boundary_labels(t[keep], keep, segs, 0.05)
    assert dict(zip(keep.tolist(), got.tolist(), strict=True)) == {
        0: n, 2: n, 4: n, 6: s, 8: e, 10: s, 12: n, 14: e, 16: n, 18: n}


def _params(weight: float = 0.0) -> DecoderParams:
    return DecoderParams({"a": Duration(math.log(2.0), 0.3, 1.0, 4.0),
                          "b": Duration(math.log(1.0), 0.3, 0.5, 2.0)},
                         tau=0.1, duration_weight=1.0, lag_s=0.3, boundary_weight=weight)


def _scores() -> np.ndarray:
    """10 fps; columns a, b, background, start, end: a over frames 20-39 (1 of evidence a
    frame), b over 60-69; the boundary model says an action starts at 23 and ends at 36
    (log-odds 6 there, 0 elsewhere)."""
    c = np.tile([2.0, 2.0, 1.0, 0.0, 0.0], (100, 1))
    c[20:40, :3] = [0.5, 2.0, 1.5]
    c[60:70, :3] = [2.0, 0.5, 1.5]
    c[23, 3] = c[36, 4] = 6.0
    return c


def test_the_decoder_moves_a_cut_to_the_boundary_models_starts_and_ends() -> None:
    cols = ["a", "b", BACKGROUND, *BOUNDARY_COLUMNS]
    times = [i * S // 10 for i in range(100)]

    def cuts(weight: float, columns: list[str], c: np.ndarray) -> list[tuple[str, int, int]]:
        return [(d.label, d.seq_start, d.seq_end)
                for d in decode(times, range(100), c, columns, _params(weight))]

    # off (weight 0), or no boundary columns: the evidence's cut
    assert cuts(0.0, cols, _scores()) == [("a", 20, 39), ("b", 60, 69)]
    assert cuts(0.0, cols[:3], _scores()[:, :3]) == [("a", 20, 39), ("b", 60, 69)]
    # weight 1: starting at 23 gains 6, losing 3 frames' evidence; ending at 36 likewise
    assert cuts(1.0, cols, _scores()) == [("a", 23, 36), ("b", 60, 69)]
    # weight 0.25: 1.5 is less than 3 frames' evidence: the cut stays
    assert cuts(0.25, cols, _scores()) == [("a", 20, 39), ("b", 60, 69)]
    # online, frame by frame, is the same decoder
    dec = OnlineDecoder(cols, _params(1.0))
    online = [d for i, row in enumerate(_scores()) for d in dec.push(times[i], i, row)]
    assert online + dec.finish() == decode(times, range(100), _scores(), cols, _params(1.0))
    with pytest.raises(SpottingError, match="no \\['_start', '_end'\\] columns"):
        OnlineDecoder(cols[:3], _params(1.0))


def _model(boundary: BoundaryModel | None) -> StreamModel:
    k = 4
    return StreamModel(FrameFeatureConfig(), "canonical15", ("a", "b", BACKGROUND),
                       np.eye(315 + 3 * 45, k, dtype=np.float32), np.zeros(k, np.float32),
                       np.eye(3, k, dtype=np.float32), np.arange(3), _params(0.5),
                       boundary=boundary)


def test_the_boundary_model_file_round_trip_and_older_files() -> None:
    bm = BoundaryModel(((0.1, 0.2, 0.3), (-0.1, 0.0, 0.4)), (-2.0, -2.5), (0.0, 1.0, 2.0),
                       (1.0, 0.5, 2.0), 0.15)
    m = _model(bm)
    arrays, meta = m.to_file()
    back = StreamModel.from_file(arrays, meta)
    assert back.boundary == bm and back.columns == ("a", "b", BACKGROUND, "_start", "_end")
    assert back.decoder.boundary_weight == 0.5
    # a file written before the boundary model: none, and the decoder's weight 0
    old = {**meta, "boundary": None}
    del old["boundary"]
    old["decoder"] = {k: v for k, v in meta["decoder"].items() if k != "boundary_weight"}
    back = StreamModel.from_file(arrays, old)
    assert back.boundary is None and back.decoder.boundary_weight == 0.0
    assert back.columns == ("a", "b", BACKGROUND)
    with pytest.raises(ModelFormatError, match="boundary model is malformed"):
        StreamModel.from_file(arrays, {**meta, "boundary": {"coef": [[1.0]]}})
    # the two log-odds of z = (x - mean) / sd = (1, 0, -0.5), and clipped at ±8
    x = np.array([[1.0, 1.0, 1.0], [100.0, 1.0, 2.0]])
    want = [[0.1 - 0.15 - 2.0, -0.1 - 0.2 - 2.5], [8.0, -8.0]]
    np.testing.assert_allclose(bm.scores(x), want)


def test_the_boundary_model_learns_from_the_synthetic_streams_exact_boundaries(
        kard: Imported, monkeypatch: pytest.MonkeyPatch) -> None:
    """Three KARD subjects with a chained 'recording' each: with ``boundary`` on, every
    boundary model (each inner fold's, the final one) is fitted on synthetic streams only, of
    the fold's training subjects, labelled at their segments' exact first and last frames."""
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
    seen: list[tuple[set[str], list[st.LabelledStream]]] = []
    fit = st.PoolSource.fit_boundary

    def spy(self: st.PoolSource, m: StreamModel, streams: list[st.LabelledStream]
            ) -> BoundaryModel:
        seen.append(({s.subject for s in streams}, list(streams)))
        return fit(self, m, streams)

    monkeypatch.setattr(st.PoolSource, "fit_boundary", spy)
    opt = st.StreamTraining(st.PoolOptions(n_components=16), synthetic_per_subject=1,
                            n_folds=3, boundary=True)
    model, report = st.train_stream_model(samples, recs, "canonical15", opt, progress=False)
    assert [sorted(subs) for subs, _ in seen] == [["2", "3"], ["1", "3"], ["1", "2"],
                                                 ["1", "2", "3"]]
    for _, streams in seen:
        for s in streams:
            assert s.synthetic and s.name.startswith("synthetic:")
            lab = boundary_labels(s.times_ns, s.seqs, s.segments, st.BOUNDARY_WIDTH_S)
            for _, first, last in s.segments:
                assert lab[int(np.flatnonzero(s.seqs == first)[0])] == START
                assert lab[int(np.flatnonzero(s.seqs == last)[0])] == END
    assert model.boundary is not None and model.columns[-2:] == BOUNDARY_COLUMNS
    assert "boundary_weight" in report.params
    with pytest.raises(SpottingError, match="synthetic streams' exact boundaries"):
        st.train_stream_model(samples, recs, "canonical15",
                              replace(opt, synthetic_per_subject=0), progress=False)
