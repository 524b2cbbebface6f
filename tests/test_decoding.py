"""The decoding spotter: chained training streams (exact labels and boundaries), the online
semi-Markov decoder on a hand-made cost sequence, the approximate and compressed searches
against the exact one, the stream model in the model file, online = batch decoding on real
skeletons, and evaluate-stream's JSON on a subset of UTKinect."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from conftest import Imported
from helpers import load_default_model
from test_segmentation import _frames

from drivers.joints import adapt
from edge_app import modelfile
from edge_app.config import Config, ConfigError, RecognitionConfig
from edge_app.errors import ModelFormatError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig, frame_descriptors
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.search import ExactSearch, HnswSearch
from edge_app.runtime.build import make_spotter
from edge_app.spotting import SpottingError
from edge_app.spotting.decoder import OnlineDecoder, decode
from edge_app.spotting.decoding import DecodingSpotter
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.registry import RETIRED
from edge_app.spotting.stream_model import (
    BACKGROUND,
    VERIFIER_FEATURES,
    DecoderParams,
    Duration,
    SegmentVerifier,
    StreamModel,
    fit_pools,
    kmeans_centres,
)
from edge_app.spotting.stream_training import (
    from_joints,
)
from edge_app.spotting.synthetic_streams import (
    ChainedStream,
    ChainOptions,
    Piece,
    at_rate,
    chain,
)
from edge_app.spotting.verifier import (
    N_FEATURES,
    THRESHOLDS,
    choose_verifier,
    fit_verifier,
    hits,
)

S = 1_000_000_000


# -- chained streams -----------------------------------------------------------------------
def _segment(label_id: int, n: int, joints: int = 15) -> np.ndarray:
    """A segment whose every value says which segment and frame it is."""
    x = np.zeros((n, joints, 3), np.float32)
    x[:, :, 0] = label_id + np.arange(n)[:, None] * 0.01
    x[:, :, 1] = np.linspace(-0.5, 0.5, joints)[None, :]
    x[:, :, 2] = 2.0 + 0.1 * label_id
    return x


def test_chained_stream_labels_and_boundaries_are_exact() -> None:
    """Segments at their own rate and speed 1 appear frame for frame (shifted as a whole in
    x/z so the hips continue) exactly where the stream's labels say; every other frame is a
    join or a blend, labelled background."""
    segs = [Piece(_segment(i + 1, n), 10.0, f"a{i}") for i, n in enumerate((5, 9, 7, 12))]
    opt = ChainOptions(n_actions=4, speed=(1.0, 1.0), gap_s=(0.5, 1.5), blend_s=0.3,
                       joins=("still", "rest"), fps=10.0)
    cs = chain(segs, [], "canonical15", np.random.default_rng(3), opt)
    assert sorted(lab for lab, _, _ in cs.segments) == ["a0", "a1", "a2", "a3"]
    assert [a for _, a, _ in cs.segments] == sorted(a for _, a, _ in cs.segments)
    by_label = {p.label: p.joints for p in segs}
    stream = from_joints("1", cs.joints, 10.0, cs.segments)
    labels = stream.frame_labels({p.label for p in segs if p.label})
    covered = np.zeros(cs.joints.shape[0], bool)
    for label, a, b in cs.segments:
        seg = by_label[label]
        assert b - a + 1 == seg.shape[0]
        shift = cs.joints[a:b + 1] - seg
        np.testing.assert_allclose(shift, np.broadcast_to(shift[0, 0], shift.shape), atol=1e-5)
        assert shift[0, 0, 1] == pytest.approx(0.0, abs=1e-6)  # height kept
        assert (labels[a:b + 1] == label).all()
        covered[a:b + 1] = True
    assert (labels[~covered] == BACKGROUND).all()
    assert (~covered).sum() >= 3 * 3  # a blend of 3 frames before each later segment at least
    np.testing.assert_array_equal(np.diff(stream.times_ns), 100_000_000)


def test_chained_stream_speed_and_background_joins() -> None:
    """Speed changes a segment's length as its duration; a background join is a stretch of a
    background piece; the labels still cover exactly the segment's frames."""
    seg = Piece(_segment(1, 31), 30.0, "drink")  # 1 s at 30 fps
    bg = Piece(_segment(9, 200), 30.0)
    opt = ChainOptions(n_actions=1, speed=(2.0, 2.0), gap_s=(1.0, 1.0), blend_s=0.0,
                       joins=("background",), fps=10.0)
    cs = chain([seg], [bg], "canonical15", np.random.default_rng(0), opt)
    (label, a, b), = cs.segments
    assert label == "drink" and (a, b) == (10, 15)  # 1 s gap at 10 fps, then 6 frames
    # (the 1 s segment played twice as fast is 0.5 s: a frame every 6 source frames, 0..30)
    np.testing.assert_allclose(cs.joints[a:b + 1], at_rate(seg.joints, 30.0, 10.0, 2.0)
                               + (cs.joints[a] - at_rate(seg.joints, 30.0, 10.0, 2.0)[0]),
                               atol=1e-5)
    gap = cs.joints[:a, 0, 0]  # a stretch of the background piece at 10 fps
    np.testing.assert_allclose(np.diff(gap), 0.03, atol=1e-5)
    with pytest.raises(SpottingError, match="background pieces"):
        chain([seg], [], "canonical15", np.random.default_rng(0), opt)


# -- the decoder ---------------------------------------------------------------------------
def _params(lag_s: float = 0.3) -> DecoderParams:
    return DecoderParams({"a": Duration(math.log(2.0), 0.3, 1.0, 4.0),
                          "b": Duration(math.log(1.0), 0.3, 0.5, 2.0)},
                         tau=0.1, duration_weight=1.0, bias=0.0, lag_s=lag_s)


def _costs() -> np.ndarray:
    """10 fps; columns a, b, background. Background everywhere except: a over frames 20-39
    (2 s), b over 60-69 (1 s), a 2-frame blip of a at 80-81 (0.2 s: shorter than any a)."""
    c = np.tile([2.0, 2.0, 1.0], (100, 1))
    c[20:40] = [0.5, 2.0, 1.5]
    c[60:70] = [2.0, 0.5, 1.5]
    c[80:82] = [0.5, 2.0, 1.5]
    return c


def test_decoder_on_a_hand_made_cost_sequence() -> None:
    """Each action is found with its exact frames and reported at the first frame at least
    lag_s after its end; the blip is too short for a; the confidence is the relative margin of
    the mean costs ((2 − 0.5) / 2)."""
    classes = ["a", "b", BACKGROUND]
    dec = OnlineDecoder(classes, _params())
    times = [i * S // 10 for i in range(100)]
    got = []
    for i, row in enumerate(_costs()):
        for d in dec.push(times[i], i, row):
            got.append((i, d))
    assert dec.finish() == []
    assert [(i, d.label, d.seq_start, d.seq_end) for i, d in got] == [
        (42, "a", 20, 39), (72, "b", 60, 69)]
    for i, d in got:
        assert d.t_emit_ns == times[i] and d.t_emit_ns - d.t_end_ns == int(0.3 * S)
        assert (d.t_start_ns, d.t_end_ns) == (times[d.seq_start], times[d.seq_end])
        assert d.confidence == pytest.approx(0.75)
    # offline decoding is the same decoder: the same actions; a longer lag reports later
    assert [(d.label, d.seq_start) for d in decode(times, range(100), _costs(), classes,
                                                   _params())] == [("a", 20), ("b", 60)]
    late = decode(times, range(100), _costs(), classes, _params(), lag_s=1.0)
    assert [d.t_emit_ns - d.t_end_ns for d in late] == [S, S]
    # a minimum confidence above theirs (0.75) fixes both segments but reports neither
    dec = OnlineDecoder(classes, replace(_params(), min_confidence=0.8))
    assert [d for i, row in enumerate(_costs()) for d in dec.push(times[i], i, row)] == []
    assert dec.finish() == [] and dec.unsure == 2
    assert len(decode(times, range(100), _costs(), classes,
                      replace(_params(), min_confidence=0.7))) == 2
    with pytest.raises(SpottingError, match=r"min_confidence=1\.5"):
        replace(_params(), min_confidence=1.5)
    # without the duration model (weight 0) only its bounds remain: the same two actions
    flat = decode(times, range(100), _costs(), classes, replace(_params(), duration_weight=0.0))
    assert [(d.label, d.seq_start, d.seq_end) for d in flat] == [("a", 20, 39), ("b", 60, 69)]


def test_decoder_refractory_gap_merges_a_repeat_of_the_same_action() -> None:
    """a over 20-39, 0.6 s of background, a again over 46-65: two actions without the
    refractory gap; with a 1 s gap the second is the first one's continuation (not reported,
    counted in ``merged``); b right after a is a new action whatever the gap; a after 2 s is
    new too."""
    classes = ["a", "b", BACKGROUND]
    c = np.tile([2.0, 2.0, 1.0], (120, 1))
    c[20:40] = c[46:66] = [0.5, 2.0, 1.5]
    c[68:78] = [2.0, 0.5, 1.5]  # b, 0.2 s after the second a
    c[98:118] = [0.5, 2.0, 1.5]  # a again, 3.2 s after the second a's end
    times = [i * S // 10 for i in range(120)]
    plain = decode(times, range(120), c, classes, _params())
    assert [(d.label, d.seq_start, d.seq_end) for d in plain] == [
        ("a", 20, 39), ("a", 46, 65), ("b", 68, 77), ("a", 98, 117)]
    dec = OnlineDecoder(classes, replace(_params(), refractory_s=1.0))
    out = [d for i, row in enumerate(c) for d in dec.push(times[i], i, row)] + dec.finish()
    assert [(d.label, d.seq_start, d.seq_end) for d in out] == [
        ("a", 20, 39), ("b", 68, 77), ("a", 98, 117)]
    assert dec.merged == 1
    with pytest.raises(SpottingError, match="refractory_s=-1"):
        replace(_params(), refractory_s=-1.0)
    p = replace(_params(), refractory_s=2.0, min_confidence=0.1)
    assert DecoderParams.from_json(p.to_json()) == p


def segment_features(seqs: npt.NDArray[np.int64], costs: npt.NDArray[np.floating],
                     classes: Sequence[str], params: DecoderParams, d: SpottedAction,
                     prev: tuple[str, int] | None = None) -> npt.NDArray[np.float64]:
    """The reference: every verifier feature (``verifier_feature_names``) of one decoded
    segment, computed from the costs (T, C) in ``classes`` order of frames ``seqs`` (T,)
    directly; prev: the label and end (ns) of the final segment before it."""
    actions = [c for c in classes if c != BACKGROUND]
    m = (seqs >= d.seq_start) & (seqs <= d.seq_end)
    c = np.asarray(costs, np.float64)[m]
    bg = c[:, list(classes).index(BACKGROUND)]
    acts = c[:, [list(classes).index(a) for a in actions]]
    own = c[:, list(classes).index(d.label)]
    ok = np.isfinite(bg) & np.isfinite(own)
    rel = float(np.mean((bg[ok] - own[ok]) / np.maximum(bg[ok], 1e-9))) if ok.any() else 0.0
    winner = np.argmin(np.where(np.isfinite(acts), acts, np.inf), axis=1)
    won = ((np.array(actions)[winner] == d.label) & (own < bg))[ok]
    dur_s = max((d.t_end_ns - d.t_start_ns) / 1e9, 1e-3)
    dm = params.durations[d.label]
    z = (np.log(dur_s) - dm.mu) / dm.sd
    gap = 30.0 if prev is None else min(max((d.t_start_ns - prev[1]) / 1e9, 0.0), 30.0)
    head = [d.confidence, rel, z, abs(z), np.log(dur_s), float(won.mean()) if ok.any() else 0.0,
            np.log(0.1 + gap), float(prev is not None and prev[0] == d.label)]
    return np.concatenate([head, [float(a == d.label) for a in actions]])


def test_verifier_features_hits_and_nested_f1() -> None:
    """Hand-computed features of the decoded a (frames 20-39 of the hand-made costs: margin
    0.75, (1.5 − 0.5) / 1.5 per frame, 1.9 s under a's log-normal of median 2 s and sd 0.3);
    its hit against the truth; and a nested verifier that keeps exactly the true detections
    when one feature separates them in every group."""
    classes = ["a", "b", BACKGROUND]
    times = [i * S // 10 for i in range(100)]
    dets = decode(times, range(100), _costs(), classes, _params())
    f = segment_features(np.arange(100), _costs(), classes, _params(), dets[0])
    z = (math.log(1.9) - math.log(2.0)) / 0.3
    np.testing.assert_allclose(f, [0.75, 1 / 1.5, z, abs(z), math.log(1.9), 1.0,
                                   math.log(30.1), 0.0, 1.0, 0.0], rtol=1e-9)
    f = segment_features(np.arange(100), _costs(), classes, _params(), dets[1],
                         prev=("a", dets[0].t_end_ns))  # b starts 2.1 s after a's end
    np.testing.assert_allclose(f[5:], [1.0, math.log(2.2), 0.0, 0.0, 1.0], rtol=1e-9)
    assert hits(dets, [("a", 20, 39), ("b", 0, 5)]).tolist() == [True, False]
    rng = np.random.default_rng(0)
    rows = []
    for g in range(3):
        y = np.array([True, False] * 5)
        x = rng.normal(size=(10, N_FEATURES))
        x[:, 0] = np.where(y, 0.8, 0.1) + rng.normal(0, 0.02, 10)  # the margin separates
        rows.append((str(g), True, x, y, 6))
    nested = choose_verifier(rows, 2, sets=["+ context"])
    assert nested.score.f1 == pytest.approx(2 * 1.0 * (15 / 18) / (1.0 + 15 / 18))
    assert nested.score.precision == 1.0 and nested.choice.threshold in THRESHOLDS
    assert nested.by_features == {"+ context": nested.score.f1}


def test_decoder_verifier_features_from_running_sums_equal_the_direct_ones() -> None:
    """The features the decoder computes from its running sums (what the verifier sees at run
    time) against :func:`segment_features` computed from the costs of each reported segment,
    on random costs with gaps (NaN rows) and a frame rate that varies."""
    rng = np.random.default_rng(5)
    classes = ["a", "b", BACKGROUND]
    n = 400
    c = np.tile([2.0, 2.0, 1.0], (n, 1)) + rng.uniform(0, 0.3, (n, 3))
    for a, b in ((30, 50), (120, 131), (200, 225), (300, 309)):
        c[a:b, int(rng.integers(2))] = 0.4 + rng.uniform(0, 0.2, b - a)
        c[a:b, 2] = 1.6
    c[40:43] = np.nan
    times = np.cumsum(rng.integers(80, 130, n)) * 1_000_000
    feats: list[np.ndarray] = []
    dets = decode(times, np.arange(n), c, classes, _params(), features=feats)
    assert len(dets) >= 3 and len(feats) == len(dets)
    prev = None
    for d, x in zip(dets, feats, strict=True):
        np.testing.assert_allclose(x, segment_features(np.arange(n), c, classes, _params(), d,
                                                       prev), rtol=1e-9, atol=1e-12)
        prev = (d.label, d.t_end_ns)


def test_decoder_runs_the_verifier_and_its_file_round_trip() -> None:
    """A verifier that trusts only segments longer than 1.5 s (p = σ(10 (ln d − ln 1.5)))
    reports the 1.9 s a and rejects the 0.9 s b; one fitted on detections whose first feature
    separates the hits keeps its threshold and says so on the right side; DecoderParams with a
    verifier round-trips through JSON, and a malformed one names the remedy."""
    classes = ["a", "b", BACKGROUND]
    times = [i * S // 10 for i in range(100)]
    v = SegmentVerifier(("log_duration_s",), (10.0,), 0.0, (math.log(1.5),), (1.0,), 0.5)
    p = replace(_params(), verifier=v)
    dec = OnlineDecoder(classes, p)
    out = [d for i, row in enumerate(_costs()) for d in dec.push(times[i], i, row)]
    out += dec.finish()
    assert [(d.label, d.seq_start, d.seq_end) for d in out] == [("a", 20, 39)]
    assert dec.rejected == 1
    assert DecoderParams.from_json(json.loads(json.dumps(p.to_json()))) == p
    rng = np.random.default_rng(1)
    y = np.array([True, False] * 20)
    x = rng.normal(size=(40, N_FEATURES))
    x[:, 0] = np.where(y, 0.7, 0.2)
    rows = [("0", True, x[:20], y[:20], 10), ("1", False, x[20:], y[20:], 10)]
    fitted = fit_verifier(rows, 0.4, ["a", "b"], [0, 1])
    assert fitted is not None and fitted.threshold == 0.4 and fitted.coef[0] > 0
    assert fitted.features == VERIFIER_FEATURES[:2]
    assert fitted.probability(x[0, :2]) > 0.5 > fitted.probability(x[1, :2])
    assert fit_verifier([("0", True, x, np.ones(40, bool), 40)], 0.4, ["a", "b"], [0]) is None
    bad = p.to_json()
    del bad["verifier"]["coef"]
    with pytest.raises(ModelFormatError, match="rebuild the model"):
        DecoderParams.from_json(bad)
    with pytest.raises(SpottingError, match="one coefficient"):
        SegmentVerifier(("confidence",), (1.0, 2.0), 0.0, (0.0,), (1.0,), 0.5)
    other = replace(p, verifier=replace(v, features=("label=c",)))
    with pytest.raises(SpottingError, match="rebuild the model"):
        OnlineDecoder(classes, other)
    with_label = replace(p, verifier=replace(v, features=("label=b",), mean=(0.5,)))
    out = decode(times, range(100), _costs(), classes, with_label)  # b only: σ(10 (1 − 0.5))
    assert [d.label for d in out] == ["b"]


def test_decoder_reports_an_action_running_into_the_end_and_refuses_bad_input() -> None:
    classes = ["a", "b", BACKGROUND]
    c = _costs()[:68]  # b has run 0.8 s when the stream stops
    times = [i * S // 10 for i in range(68)]
    out = decode(times, range(68), c, classes, _params())
    assert [(d.label, d.seq_start, d.seq_end) for d in out] == [("a", 20, 39), ("b", 60, 67)]
    assert out[-1].t_emit_ns == times[-1]
    nan = np.full((30, 3), np.nan)  # no skeleton: no evidence, nothing found
    assert decode(times[:30], range(30), nan, classes, _params()) == []
    with pytest.raises(SpottingError, match="_background"):
        OnlineDecoder(["a", "b"], _params())
    with pytest.raises(SpottingError, match="durations for"):
        OnlineDecoder(["a", "b", "c", BACKGROUND], _params())
    dec = OnlineDecoder(classes, _params())
    dec.push(S, 0, c[0])
    with pytest.raises(SpottingError, match="increase"):
        dec.push(S, 1, c[1])


# -- cheaper search ------------------------------------------------------------------------
def _clustered(rng: np.random.Generator, n: int, d: int = 32) -> np.ndarray:
    centres = rng.normal(scale=3.0, size=(40, d))
    return (centres[rng.integers(40, size=n)] + rng.normal(size=(n, d))).astype(np.float32)


def test_hnsw_search_against_the_exact_one() -> None:
    """Per-class nearest distances of the approximate graph search against exact BLAS search:
    never below the exact minimum (it returns a real training row), equal for almost every
    query and class, and close where not."""
    rng = np.random.default_rng(0)
    data = _clustered(rng, 6000)
    starts = np.array([0, 1500, 2000, 4500], np.intp)
    q = _clustered(rng, 300)
    exact = ExactSearch(data, starts).min_sq_dist(q)
    approx = HnswSearch(data, starts, m=16, ef_construction=100, ef=64).min_sq_dist(q)
    assert approx.shape == exact.shape
    assert np.all(approx >= exact * (1 - 1e-4) - 1e-3)
    same = np.isclose(approx, exact, rtol=1e-4, atol=1e-3)
    assert same.mean() >= 0.97
    assert np.median(approx / np.maximum(exact, 1e-6)) == pytest.approx(1.0, abs=1e-4)


def test_compressed_background_pool_against_the_full_one() -> None:
    """k-means centres stand in for a large background pool: the pool has exactly that many
    rows, the actions' pools are untouched, and frames of an action still find their own
    action nearer than the background about as often as with the full pool."""
    rng = np.random.default_rng(1)
    cfg = FrameFeatureConfig(lags_s=(0.1,))
    n_joints = 15
    dim = sum(cfg.block_sizes(n_joints))
    base = rng.normal(size=(3, dim)).astype(np.float32)
    descs = [base[k] + 0.3 * rng.normal(size=(n, dim)).astype(np.float32)
             for k, n in enumerate((300, 300, 1500))]
    labels = [np.full(300, "a"), np.full(300, "b"), np.full(1500, BACKGROUND)]
    params = _params()
    full = fit_pools(descs, labels, cfg, "canonical15", params, n_components=16)
    small = fit_pools(descs, labels, cfg, "canonical15", params, n_components=16,
                      background_rows=100)
    assert small.train.shape[0] == 600 + 100 and full.train.shape[0] == 2100
    assert small.classes == full.classes == (BACKGROUND, "a", "b")
    assert small.class_starts.tolist() == [0, 100, 400]
    np.testing.assert_array_equal(small.train[100:], full.train[1500:])
    test = base[0] + 0.3 * rng.normal(size=(200, dim)).astype(np.float32)
    a = full.classes.index("a")
    hit_full = np.mean(np.argmin(full.costs(test), axis=1) == a)
    hit_small = np.mean(np.argmin(small.costs(test), axis=1) == a)
    assert hit_full > 0.9 and hit_small >= hit_full - 0.05
    assert kmeans_centres(full.train[:600], 50).shape == (50, full.train.shape[1])


# -- the model file and the spotter on real skeletons ---------------------------------------
def _kard_stream_model(kard: Imported) -> tuple[StreamModel, ChainedStream]:
    """A small stream model from KARD subjects 1-9 (walk, drink, sit down) with still frames
    as background, and a chained stream of subject 10's same actions."""
    _, ds = kard
    cfg = FrameFeatureConfig()
    wanted = {"walk", "drink", "sit_down"}
    descs, labels, durations = [], [], {}
    test: list[Piece] = []
    for s in ds.sequences:
        if s.label not in wanted:
            continue
        j = adapt(ds.joints(s.id), ds.joint_set, "canonical15")
        if s.subject == "10":
            test.append(Piece(j, ds.fps, s.label))
            continue
        if s.episode != "1":
            continue
        still = np.repeat(j[:1], 15, axis=0)
        x = np.concatenate([still, j])
        t = np.arange(x.shape[0]) / ds.fps
        descs.append(frame_descriptors(x, t, "canonical15", cfg))
        labels.append(np.array([BACKGROUND] * 15 + [s.label] * j.shape[0]))
        durations.setdefault(s.label, []).append(j.shape[0] / ds.fps)
    params = DecoderParams({k: Duration.fit(v) for k, v in durations.items()}, tau=0.5,
                           duration_weight=1.0, bias=0.0, lag_s=0.4)
    model = fit_pools(descs, labels, cfg, "canonical15", params, n_components=32)
    cs = chain(test[:6], [], "canonical15", np.random.default_rng(0),
               ChainOptions(n_actions=6, fps=ds.fps, joins=("still",)))
    return model, cs


def test_spotter_online_equals_batch_decoding_and_the_model_file_round_trip(
        kard: Imported, tmp_path: Path) -> None:
    """Frame by frame through the live spotter, a chained stream of an unseen person gives
    the same actions as its costs decoded in one go; the stream model survives save/load;
    a file without one (the models before it) loads with none, and the spotter says what to
    do."""
    _, ds = kard
    model, cs = _kard_stream_model(kard)
    stream = from_joints("10", cs.joints, ds.fps, cs.segments)
    online = DecodingSpotter(model)
    got = [d for f in _frames(cs.joints, ds.fps, "canonical15") for d in online.push(f)]
    got += list(online.finish())
    costs = model.costs(frame_descriptors(cs.joints, stream.times_ns / 1e9, "canonical15",
                                          model.features))
    batch = decode(stream.times_ns, stream.seqs, costs, model.classes, model.decoder)
    assert [(d.label, d.seq_start, d.seq_end, d.t_emit_ns) for d in got] == \
        [(d.label, d.seq_start, d.seq_end, d.t_emit_ns) for d in batch]
    assert {"drink", "walk"} <= {d.label for d in got}  # the unseen person's actions
    # most are final 0.4 s after their decoded end (one the best cut took up later, later)
    assert np.median([d.t_emit_ns - d.t_end_ns for d in got]) <= 0.4 * S + S // 30
    nb = NBNNClassifier(joint_set="canonical15", n_components=8)
    j = adapt(ds.joints("a14_s01_e01"), ds.joint_set, "canonical15")
    k = adapt(ds.joints("a16_s01_e01"), ds.joint_set, "canonical15")
    nb.fit([j, k], ["walk", "drink"], fps=ds.fps)
    path = modelfile.save(tmp_path / "m.npz", nb, modelfile.SpotterPart("decoding", 1, model))
    back = modelfile.load(path)
    part = back.spotter_part("decoding")
    d40 = frame_descriptors(cs.joints[:40], stream.times_ns[:40] / 1e9, "canonical15",
                            model.features)
    np.testing.assert_array_equal(part.costs(d40), model.costs(d40))
    assert part.decoder == model.decoder
    bare = modelfile.load(modelfile.save(tmp_path / "bare.npz", nb))
    assert bare.spotter is None
    with pytest.raises(SpottingError, match=r"no spotter section.*edge-app train --recipe"):
        bare.spotter_part("decoding")
    with pytest.raises(SpottingError, match="runs on a stream model"):
        DecodingSpotter(nb)  # type: ignore[arg-type]
    # the runtime (recognition.spotter: auto, the default): the decoding spotter on the file's
    # part, the shipped /1 file through the migration; a file without a spotter section (a
    # segments-only model from before voting was retired) is refused with its rebuild, and so
    # is 'decoding' asked of it
    cfg = Config()
    assert isinstance(make_spotter(cfg, back), DecodingSpotter)
    shipped = load_default_model()
    assert shipped.provenance.migrated_from == "edge-app-nbnn/1" or \
        shipped.provenance.recipe is not None
    assert isinstance(make_spotter(cfg, shipped), DecodingSpotter)
    with pytest.raises(ModelFormatError, match=r"^model bare.npz: no spotter section .*voting.*"
                                               r"retired.*'edge-app train DATASET\.\.\. --out "
                                               r"bare.npz'$"):
        make_spotter(cfg, bare, "bare.npz")
    decoding = Config(recognition=RecognitionConfig(spotter="decoding"))
    with pytest.raises(ConfigError, match=r"recognition.spotter: 'decoding' cannot run: "
                                          r"model bare.npz has no spotter section"):
        make_spotter(decoding, bare, "bare.npz")


def test_the_model_file_checks_its_digests_and_migrates_v1_in_one_place(
        kard: Imported, tmp_path: Path) -> None:
    """A /1 file (the format before this one) loads through migrate_v1 with the same
    recogniser and stream model; a damaged training array, a retired spotter kind and another
    training set are refused, naming the way out."""
    import json as _json

    _, ds = kard
    model, _ = _kard_stream_model(kard)
    j = adapt(ds.joints("a14_s01_e01"), ds.joint_set, "canonical15")
    k = adapt(ds.joints("a16_s01_e01"), ds.joint_set, "canonical15")
    nb = NBNNClassifier(joint_set="canonical15", n_components=8).fit([j, k], ["walk", "drink"],
                                                                     fps=ds.fps)
    samples = [Sample("w", "walk", "1", "1", j, fps=ds.fps), Sample("d", "drink", "1", "1", k,
                                                                    fps=ds.fps)]
    path = modelfile.save(tmp_path / "m.npz", nb, modelfile.SpotterPart("decoding", 1, model),
                          samples=samples)
    assert modelfile.load(path).provenance.data_sha256 == modelfile.data_digest(samples)
    with np.load(path) as z:
        arrays = {n: z[n] for n in z.files}
    meta = _json.loads(arrays.pop("meta").tobytes())
    # the same model written as edge-app-nbnn/1 wrote it
    v1 = {n[len("recogniser."):]: v for n, v in arrays.items() if n.startswith("recogniser.")}
    v1 |= {"stream_" + n[len("spotter."):]: v for n, v in arrays.items()
           if n.startswith("spotter.")}
    r = meta["recogniser"]
    old = {"format": "edge-app-nbnn/1", "package_version": "0.1.0", "created": "then",
           "params": r["params"], "joint_set": r["joint_set"], "classes": r["classes"],
           "train_lengths": r["train_lengths"], "n_train_segments": r["n_train_segments"],
           "train_sha256": meta["provenance"]["train_sha256"], "training": {"x": 1},
           "extra": {"train_durations_s": r["train_durations_s"], "n_background": 0,
                     "proposal_scorer": {"coef": [0.0]},
                     "stream_model": meta["spotter"]["payload"]},
           "object_actions": {}}
    np.savez(tmp_path / "v1.npz", **v1, meta=np.frombuffer(_json.dumps(old).encode(), np.uint8))
    got = modelfile.load(tmp_path / "v1.npz")
    assert got.provenance.migrated_from == "edge-app-nbnn/1" and got.provenance.training == \
        {"x": 1}
    np.testing.assert_array_equal(got.recogniser.decision_scores([j]), nb.decision_scores([j]))
    assert got.spotter_part("decoding").decoder == model.decoder
    assert got.provenance.data_sha256 is None  # a /1 file records no training-data digest
    bad = dict(arrays)
    bad["recogniser.train"] = bad["recogniser.train"] + 1.0
    np.savez(tmp_path / "bad.npz", **bad, meta=np.frombuffer(_json.dumps(meta).encode(),
                                                              np.uint8))
    with pytest.raises(ModelFormatError, match="do not match their sha256"):
        modelfile.load(tmp_path / "bad.npz")
    retired = dict(meta, spotter={**meta["spotter"], "kind": "proposals"})
    np.savez(tmp_path / "ret.npz", **arrays, meta=np.frombuffer(_json.dumps(retired).encode(),
                                                                np.uint8))
    with pytest.raises(ModelFormatError, match=r"spotter 'proposals' was retired.*rebuild it "
                                               r"with 'edge-app train --recipe"):
        modelfile.load(tmp_path / "ret.npz")
    # a segments-only model from before issue 24 item 1: its voting section names the rebuild
    voting = dict(meta, spotter={"kind": "voting", "version": 1, "payload": {}})
    kept = {k: v for k, v in arrays.items() if not k.startswith("spotter.")}
    np.savez(tmp_path / "vote.npz", **kept, meta=np.frombuffer(_json.dumps(voting).encode(),
                                                               np.uint8))
    where = str(tmp_path / "vote.npz")
    with pytest.raises(ModelFormatError) as refused:
        modelfile.load(where)
    assert str(refused.value) == (f"{where}: spotter 'voting' was retired (issue 24: "
                                  f"{RETIRED['voting']}); rebuild it with 'edge-app train "
                                  f"DATASET... --out {where}'")
    del meta["recogniser"]["n_background"]
    np.savez(tmp_path / "gap.npz", **arrays, meta=np.frombuffer(_json.dumps(meta).encode(),
                                                                np.uint8))
    with pytest.raises(ModelFormatError, match="'n_background' is missing"):
        modelfile.load(tmp_path / "gap.npz")


def test_evaluate_stream_on_a_utkinect_subset_writes_its_json(
        utk: Imported, cli: Callable[[Sequence[str]], int], tmp_path: Path) -> None:
    """Two training subjects, one test subject (two recordings): the decoding spotter's JSON
    carries per-class figures and the F1 at the three waits; the full cross-subject run is
    benchmarks/objects_streams.py."""
    _, ds = utk
    out = tmp_path / "stream.json"
    assert cli(["evaluate-stream", str(ds.root), "--train-subjects", "1,3",
                "--test-subjects", "2", "--json", str(out), "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert doc["options"]["spotter"] == "decoding"
    assert doc["n_ground_truth"] == 20
    assert set(doc["f1_at_wait"]) == {"0.25", "0.5", "1.0"}
    assert set(doc["per_class"]) <= {g.label for g in ds.segments}
    for c in doc["per_class"].values():
        assert {"precision", "recall", "f1", "n_detections", "n_ground_truth"} <= set(c)
    assert doc["f1"] > 0.3
    assert doc["latency_s"] < 0.6  # the decoder's 0.4 s lag after the decoded end
