"""The proposal spotter: online suppression by hand, features by hand, stream edges, the shipped
model's scorer on real skeletons. (Its full UTKinect cross-subject evaluate-stream run, many
minutes, is benchmarks/objects_streams.py's; tests/test_decoding.py checks the command's JSON
on a subset.)"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import Imported
from test_segmentation import _frames

from edge_app.commands.run import load_default_model
from edge_app.errors import ModelFormatError, UsageError
from edge_app.spotting import SpottingError
from edge_app.spotting.proposals import (
    BACKGROUND,
    MIN_EXTENT_M,
    Candidate,
    Emitter,
    ProposalScorer,
    ProposalSpotter,
    features,
    motion_stats,
    smoothed_speed,
    trim_still,
)
from edge_app.spotting.training import Recording, background_chunks, simulate

S = 1_000_000_000


def _c(label: str, s0: int, s1: int, p: float) -> Candidate:
    return Candidate(label, s0 * S, s1 * S, s0, s1, p)


def test_emitter_waits_then_lets_the_best_overlapping_candidate_win() -> None:
    em = Emitter(wait_ns=2 * S)
    a, b, c = _c("drink", 0, 10, 0.6), _c("drink", 2, 12, 0.8), _c("walk", 20, 30, 0.7)
    em.add([a])
    assert em.emit(11 * S) == []  # a is not 2 s old yet
    em.add([b])
    assert em.emit(12 * S) == []  # a is ready, but b overlaps it and scores higher
    assert em.emit(14 * S) == [b]  # b's wait is over: b wins, a is suppressed with it
    em.add([_c("sit_down", 11, 16, 0.99)])  # overlaps the emitted b: dropped on arrival
    em.add([c])
    assert em.emit(31 * S) == []
    assert em.emit(32 * S) == [c]
    assert em.emit(None) == []


def test_emitter_at_stream_end_emits_what_is_left_best_first() -> None:
    em = Emitter(wait_ns=5 * S)
    em.add([_c("a", 0, 4, 0.5), _c("b", 3, 8, 0.9), _c("c", 9, 12, 0.4)])
    assert em.emit(9 * S) == []
    assert [x.label for x in em.emit(None)] == ["b", "c"]  # a overlaps b and scores less


def test_simulate_is_the_online_emitter() -> None:
    spans = [(0, 10 * S, 0, 10), (2 * S, 12 * S, 2, 12), (20 * S, 30 * S, 20, 30)]
    out = simulate(spans, ["drink", "drink", "walk"], np.array([0.6, 0.8, 0.7]), 0.65, 2.0,
                   [t * S for t in range(0, 40)])
    assert [(c.label, c.seq_start) for c in out] == [("drink", 2), ("walk", 20)]


def test_features_by_hand() -> None:
    """Two windows, classes (walk, _background, drink); durations walk 2 s, drink 4 s."""
    scores = np.array([[1.0, 3.0, 2.0],    # walk best (1), drink second (2), background 3
                       [4.0, 2.0, 2.0]])   # drink best (2), walk 4, background 2
    x, best = features(scores, ["walk", BACKGROUND, "drink"], [2.0, 8.0],
                       {"walk": 2.0, "drink": 4.0}, [[0.5, 0.1, -0.2], [0.1, 0.0, 0.0]])
    assert best.tolist() == [0, 2]
    np.testing.assert_allclose(x[0], [0.5, 0.0, 0.0, 0.0, np.log(2.0), np.log(3.0),
                                      np.log(0.5), 0.1, -0.2])
    np.testing.assert_allclose(x[1], [0.5, np.log(2.0), np.log(2.0), np.log(2.0), np.log(8.0),
                                      0.0, np.log(0.1), 0.0, 0.0])
    with pytest.raises(SpottingError, match="at least two actions"):
        features(scores[:, :2], ["walk", BACKGROUND], [1.0, 1.0], {"walk": 1.0})


def test_scorer_round_trip_and_bad_settings() -> None:
    sc = ProposalScorer((1.0, -2.0, 0.5, -1.0, 0.0, 3.0, 0.0, 0.0, 2.0), -0.5, 0.6, (1.0, 2.0),
                        0.25, 0.3)
    assert ProposalScorer.from_json(json.loads(json.dumps(sc.to_json()))) == sc
    x = np.array([[0.5, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.25]])
    assert sc.probability(x)[0] == pytest.approx(1 / (1 + np.exp(-(0.5 - 0.5 + 0.3 + 0.5))))
    with pytest.raises(ModelFormatError, match="expected 9"):
        ProposalScorer((1.0,), 0.0, 0.5, (1.0,))
    with pytest.raises(UsageError, match="wait"):
        ProposalScorer(sc.coef, 0.0, 0.5, (1.0,), 0.25, -1.0)


def test_motion_stats_by_hand() -> None:
    """One joint moving 1 cm per frame along x for the last half of 9 frames, one still."""
    seg = np.zeros((9, 2, 3), np.float32)
    seg[5:, 0, 0] = np.arange(1, 5) * 0.01
    extent, start, end = motion_stats(seg)
    # diagonals 0.04 and 0: the 90th percentile of (0, 0.04) is 0.036
    assert extent == pytest.approx(0.036)
    # speeds per frame (mean over 2 joints): 0 ×4, then 0.005 ×4; mean 0.0025
    assert start == pytest.approx(np.log(1e-4 / (0.0025 + 1e-4)))
    assert end == pytest.approx(np.log((0.005 + 1e-4) / (0.0025 + 1e-4)))
    still = np.zeros((30, 15, 3), np.float32)
    assert motion_stats(still)[0] < MIN_EXTENT_M  # gated: a still person is no candidate
    lost = np.full((6, 15, 3), np.nan, np.float32)
    assert motion_stats(lost)[0] == 0.0


def test_still_lead_in_and_tail_are_trimmed() -> None:
    """20 still frames, 20 frames moving 1 cm per frame (0.3 m/s at 30 fps), 20 still: the
    smoothed speed is 0 in the still parts and 0.3 m/s in the moving part; trimming a window
    over all 60 frames keeps the moving part (±2 frames of smoothing), and never goes below
    min_frames."""
    joints = np.zeros((60, 2, 3), np.float32)
    joints[20:40, :, 0] = (np.arange(20) * 0.01)[:, None]
    joints[40:, :, 0] = 0.19
    times = (np.arange(60) * 1e9 / 30).astype(np.int64)
    v = smoothed_speed(joints, times)
    assert v.shape == (60,) and v[0] == 0.0
    assert v[:17].max() == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(v[24:38], 0.3, rtol=1e-4)
    idx = trim_still(np.arange(60), v, min_frames=5)
    assert 17 <= idx[0] <= 22 and 38 <= idx[-1] <= 43
    still = trim_still(np.arange(10), np.zeros(60), min_frames=5)
    np.testing.assert_array_equal(still, np.arange(10))  # nothing moves: left as it is


def test_background_chunks_skip_labelled_frames(kard: Imported) -> None:
    _, ds = kard
    joints = ds.joints("a14_s10_e01")[:120]
    frames = list(_frames(joints, 30.0, ds.joint_set))
    rec = Recording("1", frames, [("walk", 30, 59)])
    chunks = background_chunks(rec, chunk_s=0.5, min_s=0.3, joint_set=ds.joint_set)
    # 0..29 (1 s) and 60..119 (2 s): two + four chunks of 0.5 s (15 frames each)
    assert [c.shape[0] for c in chunks] == [15, 15, 15, 15, 15, 15]
    np.testing.assert_array_equal(chunks[2], joints[60:75])


def test_shipped_scorer_finds_an_unseen_persons_walk_with_a_short_delay(kard: Imported) -> None:
    """KARD subject 10 (held out of the shipped model) walks between two still stretches; the
    walk is reported about wait_s after a window's end, and a still person yields nothing."""
    _, ds = kard
    model = load_default_model()
    if model.proposal_scorer_ is None:
        pytest.fail("the shipped model has no proposal scorer: rebuild it with "
                    "python tools/build_recogniser.py")
    walk = ds.joints("a14_s10_e01")
    rng = np.random.default_rng(0)
    still = np.repeat(walk[:1], 150, axis=0) + rng.normal(scale=0.003, size=(150, *walk.shape[1:]))
    stream = np.concatenate([still, walk, np.repeat(walk[-1:], 150, axis=0)]).astype(np.float32)
    sp = ProposalSpotter(model)
    found = []
    for f in _frames(stream, ds.fps, ds.joint_set):
        for d in sp.push(f):
            found.append(d)
            assert d.t_emit_ns - d.t_end_ns <= int((sp.scorer.wait_s + 0.1) * 1e9)
    found += list(sp.finish())
    walks = [d for d in found if d.label == "walk"]
    assert walks, [d.label for d in found]
    # the still lead-in and tail are trimmed off the windows
    assert all(d.seq_start >= 150 - 15 and d.seq_end <= 150 + len(walk) + 15 for d in walks)
    quiet = ProposalSpotter(model)
    calm = [d for f in _frames(still.astype(np.float32), ds.fps, ds.joint_set)
            for d in quiet.push(f)] + list(quiet.finish())
    assert calm == []
    assert list(ProposalSpotter(model).finish()) == []  # empty stream


def test_nested_proposal_validation_fits_without_each_group(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """The proposal spotter validated over subject groups: each group's recordings are
    windowed by a classifier fitted without any sample or recording of that group, and each
    window is scored by a scorer fitted on the other groups' windows only. Windows here are
    hand-made (the classifier and its windows are spied on, the scorer and the emitter are
    real): per action one true window and one wrong-labelled one, told apart by feature 0 in
    every group, so the middle threshold keeps exactly the true ones (F1 1)."""
    import edge_app.spotting.training as tr
    from edge_app.recognition.evaluation import Sample
    from edge_app.spotting.proposals import N_FEATURES

    fitted_without: list[set[str]] = []

    class _Model:
        classes_ = np.array(["a", "b", BACKGROUND])

    def fake_fit(make: object, samples: list[Sample], recs: list[Recording], fps: object
                 ) -> _Model:
        fitted_without.append({s.subject for s in samples} | {r.subject for r in recs})
        return _Model()

    def fake_windows(m: _Model, rec: Recording, lengths: object, stride: object
                     ) -> tuple[list[tuple[int, int, int, int]], np.ndarray, np.ndarray]:
        spans, xs, best = [], [], []
        for label, a, b in rec.segments:
            spans += [(a * S, b * S, a, b), ((b + 2) * S, (b + 3) * S, b + 2, b + 3)]
            x = np.zeros((2, N_FEATURES))
            x[0, 0], x[1, 0] = 3.0, -3.0
            xs.append(x)
            best += [["a", "b"].index(label), 1 - ["a", "b"].index(label)]
        return spans, np.vstack(xs), np.array(best)

    monkeypatch.setattr(tr, "fit_model", fake_fit)
    monkeypatch.setattr(tr, "_windows", fake_windows)
    joints = np.zeros((4, 15, 3), np.float32)
    samples = [Sample(f"{s}-{k}", lab, s, "e1", joints, fps=10.0)
               for s in ("p1", "p2", "p3", "p4") for k, lab in enumerate("ab")]
    frames = list(_frames(np.zeros((60, 15, 3), np.float32), 1.0, "canonical15"))
    recs = [Recording(s, frames, [("a", 5, 10), ("b", 20, 30), ("a", 40, 45)])
            for s in ("p1", "p2", "p3", "p4")]
    groups = [["p1", "p3"], ["p2", "p4"]]
    by_th = tr.nested_proposal_f1(lambda: None, samples, recs, 10.0, groups)  # type: ignore
    assert fitted_without == [{"p2", "p4"}, {"p1", "p3"}]
    assert set(by_th) == {"0.3", "0.4", "0.5", "0.6", "0.7", "0.8"}
    assert by_th["0.5"] == pytest.approx((1.0, 1.0, 1.0))
    with pytest.raises(UsageError, match="two or more groups"):
        tr.nested_proposal_f1(lambda: None, samples, recs[:1], 10.0, groups)  # type: ignore
