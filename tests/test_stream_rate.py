"""Stream training that scales (issue 29): the internal frame rate (hand-computed kept frames,
boundaries exact in time, the live spotter keeping the frames training kept), capped pools that
keep every class, the tuning budget (no action cut), and the decoder's faster offline path and
reporting-rule cache against the frame-by-frame online decoder."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from drivers.types import Frame, Skeleton
from edge_app.recognition.frame_features import FrameFeatureConfig, frame_descriptors
from edge_app.spotting.decoder import OnlineDecoder, decode, decode_finals, judge
from edge_app.spotting.decoding import DecodingSpotter
from edge_app.spotting.stream_model import (
    BACKGROUND,
    DecoderParams,
    Duration,
    fit_pools,
    keep_frames,
)
from edge_app.spotting.stream_training import (
    DescriptorCache,
    Validation,
    from_joints,
    stream_seconds,
    within_budget,
)

JS = "canonical15"
CFG = FrameFeatureConfig()


def test_kept_frames_hand_computed() -> None:
    t30 = (np.arange(10) * 1e9 / 30).astype(np.int64)
    assert keep_frames(t30, 0).all()
    assert np.flatnonzero(keep_frames(t30, 15)).tolist() == [0, 2, 4, 6, 8]
    assert np.flatnonzero(keep_frames(t30, 10)).tolist() == [0, 3, 6, 9]
    # a camera at 7.5 fps is slower than 15 Hz: every frame kept
    assert keep_frames((np.arange(5) * 133_333_333).astype(np.int64), 15).all()
    # jitter: 0, 30, 70, 95, 140 ms at 15 Hz (least gap 50 ms) keeps 0, 70, 140
    jit = np.array([0, 30, 70, 95, 140], np.int64) * 1_000_000
    assert np.flatnonzero(keep_frames(jit, 15)).tolist() == [0, 2, 4]


def _walking(n: int, fps: float = 30.0) -> np.ndarray:
    rng = np.random.default_rng(0)
    base = rng.normal(0, 0.3, (15, 3)).astype(np.float32)
    steps = np.cumsum(rng.normal(0, 0.01, (n, 15, 3)), axis=0).astype(np.float32)
    return base[None] + steps


def test_decimation_keeps_boundaries_exact_in_time_and_the_whole_stream_descriptors() -> None:
    joints = _walking(90)
    s = from_joints("1", joints, 30.0, [("drink", 11, 40), ("walk", 55, 80)], name="r")
    cache = DescriptorCache()
    d = cache.at_rate(s, 15.0, CFG, JS)
    assert d.segments == s.segments  # frame numbers: the same times
    assert d.seqs.tolist() == list(range(0, 90, 2))
    assert np.array_equal(d.times_ns, s.times_ns[::2])
    full = frame_descriptors(joints, s.times_ns / 1e9, JS, CFG)
    assert np.allclose(cache.get(d, CFG, JS), full[::2], equal_nan=True)
    lab_full = s.frame_labels({"drink", "walk"})
    assert (d.frame_labels({"drink", "walk"}) == lab_full[::2]).all()
    assert cache.at_rate(s, 0.0, CFG, JS) is s


def _model(rate_hz: float):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    descs = [rng.normal(0, 1, (60, sum(CFG.block_sizes(15)))).astype(np.float32)]
    labels = [np.array(["a"] * 20 + ["b"] * 20 + [BACKGROUND] * 20)]
    dur = {k: Duration(0.0, 0.5, 0.1, 5.0) for k in ("a", "b")}
    m = fit_pools(descs, labels, CFG, JS, DecoderParams(dur), n_components=8)
    return replace(m, rate_hz=rate_hz)


def test_the_live_spotter_scores_the_frames_training_keeps() -> None:
    joints = _walking(60)
    t = (np.arange(60) * 1e9 / 30).astype(np.int64)
    for rate in (0.0, 15.0, 10.0):
        sp = DecodingSpotter(_model(rate))
        conf = np.ones(15, np.float32)
        for i in range(60):
            list(sp.push(Frame(seq=i, t_ns=int(t[i]), t_host_ns=0,
                               skeletons=(Skeleton(0, JS, joints[i], conf),))))
        assert sp.decoder._count == int(keep_frames(t, rate).sum())


def test_a_capped_pool_never_drops_a_class() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(0, 1, (203, sum(CFG.block_sizes(15)))).astype(np.float32)
    y = np.array(["a"] * 100 + ["b"] * 3 + [BACKGROUND] * 100)
    dur = {k: Duration(0.0, 0.5, 0.1, 5.0) for k in ("a", "b")}
    for compress in ("random", "kmeans"):
        m = fit_pools([x], [y], CFG, JS, DecoderParams(dur), n_components=8,
                      background_rows=10, class_rows=10, compress=compress)
        sizes = np.diff([*m.class_starts.tolist(), m.train.shape[0]])
        assert dict(zip(m.classes, sizes.tolist(), strict=True)) == {
            BACKGROUND: 10, "a": 10, "b": 3}


def test_the_tuning_budget_takes_a_share_of_each_stream_and_cuts_no_action() -> None:
    val: Validation = []
    for k in range(3):
        n = 900  # 30 s at 30 fps
        segs = [(f"x{j % 2}", a, a + 40) for j, a in enumerate(range(20, 860, 70))]
        s = from_joints(str(k), _walking(n), 30.0, segs, name=f"s{k}")
        val.append((s, np.zeros((n, 3), np.float32)))
    assert within_budget(val, 0) is val and within_budget(val, 100) is val
    got = within_budget(val, 30.0, seed=3)
    assert [s.subject for s, _ in got] == ["0", "1", "2"]
    assert 20 <= sum(stream_seconds(s) for s, _ in got) <= 31
    for s, c in got:
        assert c.shape[0] == s.seqs.size
        inside = s.frame_labels(set()) != BACKGROUND
        assert not inside[0] and not inside[-1]  # the window's ends are outside any action
        for _, a, b in s.segments:
            assert s.seqs[0] <= a and b <= s.seqs[-1]


def _costs(seed: int, n: int = 1500) -> tuple[np.ndarray, np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    classes = sorted(["a", "b", "c", BACKGROUND])
    t = np.cumsum(rng.choice([33_333_333, 66_666_667], n, p=[0.8, 0.2])).astype(np.int64)
    c = rng.random((n, len(classes)))
    for s in range(0, n, 90):
        c[s:s + 45, rng.integers(len(classes))] -= 0.6
    c[rng.random(n) < 0.03] = np.nan
    return t, c, classes


@pytest.mark.parametrize("seed", [0, 1])
def test_offline_decoding_and_judging_again_equal_the_online_decoder(seed: int) -> None:
    t, c, classes = _costs(seed)
    dur = {k: Duration(np.log(1.2), 0.4, 0.3, 4.0) for k in ("a", "b", "c")}
    base = DecoderParams(dur, tau=0.4, bias=-0.5)
    every: list[dict[str, Any]] = [{}, {"refractory_s": 2.0}, {"min_confidence": 0.15},
                                   {"max_delay_s": 0.45, "refractory_s": 1.0}]
    for rules in every:
        p = replace(base, **rules)
        online = OnlineDecoder(classes, p)
        want = [a for i in range(t.size) for a in online.push(int(t[i]), i, c[i])]
        want += online.finish()
        assert decode(t, np.arange(t.size), c, classes, p) == want
        _, finals = decode_finals(t, np.arange(t.size), c, classes, base)
        assert [f.action for f in judge(finals, classes, p)] == want


def test_the_tuners_decimated_streams_keep_their_costs_and_exact_boundaries() -> None:
    """``tune_rate_hz``: a 30 fps held-out stream decoded at 15 Hz keeps every other frame with
    that frame's costs; its truth is the same frame numbers (boundaries exact in time)."""
    from edge_app.spotting.stream_training import decimated

    s = from_joints("1", _walking(20), 30.0, [("drink", 3, 11)], name="r")
    c = np.arange(60, dtype=np.float32).reshape(20, 3)
    slow = from_joints("2", _walking(6), 7.5, [("walk", 1, 4)], name="s")
    got = decimated([(s, c), (slow, c[:6])], 15.0)
    (d, dc), (e, ec) = got
    assert d.seqs.tolist() == list(range(0, 20, 2)) and np.array_equal(dc, c[::2])
    assert np.array_equal(d.times_ns, s.times_ns[::2]) and d.segments == s.segments
    assert e is slow and ec is not None and ec.shape == (6, 3)  # 7.5 fps: every frame kept
