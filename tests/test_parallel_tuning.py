"""Stream training's tuner decoding on a cluster (issue 29): the held-out streams dealt whole
to the workers by frames (hand-computed), sent once and decoded there with the finals of the
serial decoding, and a small training with ``--jobs 2``'s engine choosing what the serial one
chooses (settings, inner figures, verifier)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from conftest import Imported

from drivers.joints import adapt
from edge_app.parallel import SERIAL, Engine, EngineOptions
from edge_app.recognition.evaluation import Sample
from edge_app.spotting.decoder import Final
from edge_app.spotting.stream_model import BACKGROUND, DecoderParams, Duration
from edge_app.spotting.stream_training import (
    Decodings,
    PoolOptions,
    StreamTraining,
    Validation,
    balance,
    from_joints,
    train_stream_model,
)
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain

CLASSES = sorted(["a", "b", "c", BACKGROUND])


def test_streams_are_dealt_longest_first_to_the_least_loaded_part() -> None:
    # 9 → part 0 (9), 7 → part 1 (7), 5 → part 1 (12), 3 → part 0 (12), 2 → part 0 (first of
    # the equals at 12): parts {1, 4, 2} (14 frames) and {3, 0} (12)
    assert balance([5, 9, 2, 7, 3], 2) == [[1, 2, 4], [0, 3]]
    assert balance([4], 3) == [[0]] and balance([1, 1], 3) == [[0], [1]]
    assert balance([3, 3, 3], 1) == [[0, 1, 2]] and balance([], 2) == []


def _val(lengths: list[int], seed: int = 0) -> Validation:
    """Streams of random costs (30 fps with dropped frames, NaN rows, dips of one class)."""
    rng = np.random.default_rng(seed)
    out: Validation = []
    for k, n in enumerate(lengths):
        c = rng.random((n, len(CLASSES)))
        for s in range(0, n, 90):
            c[s:s + 45, rng.integers(len(CLASSES))] -= 0.6
        c[rng.random(n) < 0.03] = np.nan
        s = from_joints(str(k), np.zeros((n, 15, 3), np.float32), 30.0, [], name=f"s{k}")
        keep = rng.random(n) > 0.15
        out.append((replace(s, joints=s.joints[keep], times_ns=s.times_ns[keep],
                            seqs=s.seqs[keep]), c[keep]))
    return out


PARAMS = DecoderParams({k: Duration(np.log(1.2), 0.4, 0.3, 4.0) for k in ("a", "b", "c")},
                       tau=0.4, bias=-0.5)
SETTINGS = [PARAMS, replace(PARAMS, tau=1.0), replace(PARAMS, bias=0.5, rate_bias=-0.5)]


def _same(got: list[list[Final]], want: list[list[Final]]) -> None:
    assert [len(f) for f in got] == [len(f) for f in want]
    for g, w in zip((x for f in got for x in f), (x for f in want for x in f), strict=True):
        assert (g.action, g.k, g.frame_ns) == (w.action, w.k, w.frame_ns)
        assert np.array_equal(g.features, w.features)


def test_a_serial_engine_shares_nothing_and_decodes_here() -> None:
    val = _val([300, 200])
    d = Decodings(engine=SERIAL)
    d.share(val)
    assert d._shared is None
    _same(d.finals(val, CLASSES, PARAMS), Decodings(keep=0).finals(val, CLASSES, PARAMS))


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    """``--jobs 2``'s engine: a local dask cluster of two worker processes."""
    pytest.importorskip("distributed", reason="dask.distributed not installed "
                                              "(pip install 'edge-app[cluster]')")
    with Engine(EngineOptions(jobs=2), show=False) as e:
        yield e


def test_decodings_on_two_workers_equal_the_serial_ones(engine: Engine) -> None:
    val = _val([2400, 300, 900, 600, 1500])
    d = Decodings(engine=engine)
    d.share(val, val[1:3])  # a stream in two validations is sent once
    assert d._shared is not None and len(d._held) == len(val)
    holders = engine._client.who_has([d._shared.data])
    assert len(next(iter(holders.values()))) == 2  # on every worker
    serial = Decodings(keep=0)
    for p in SETTINGS:
        _same(d.finals(val, CLASSES, p), serial.finals(val, CLASSES, p))
        _same(d.finals(val[1:3], CLASSES, p), serial.finals(val[1:3], CLASSES, p))
    other = _val([500], seed=1)  # not shared: decoded here
    _same(d.finals(other, CLASSES, PARAMS), serial.finals(other, CLASSES, PARAMS))


def _kard_training(kard: Imported) -> tuple[list[Sample], list[Any]]:
    """Three KARD subjects' segments of three actions, and a chained 'recording' each."""
    _, ds = kard
    labels = ("walk", "drink", "sit_down")
    segs = [(s.subject, s.label, adapt(ds.joints(s.id), ds.joint_set, "canonical15"))
            for s in ds.sequences if s.label in labels and s.subject in ("1", "2", "3")]
    samples = [Sample(f"{sub}/{i}", lab, sub, "1", j, fps=ds.fps)
               for i, (sub, lab, j) in enumerate(segs)]
    recs = []
    for sub in ("1", "2", "3"):
        pieces = [Piece(j, ds.fps, lab) for want in labels
                  for _, lab, j in [x for x in segs if x[:2] == (sub, want)][:2]]
        cs = chain(pieces, [], "canonical15", np.random.default_rng(int(sub)),
                   ChainOptions(n_actions=len(pieces), fps=ds.fps, joins=("still",)))
        recs.append(from_joints(sub, cs.joints, ds.fps, cs.segments, name=f"rec{sub}"))
    return samples, recs


def test_stream_training_on_two_workers_chooses_what_the_serial_one_does(
        kard: Imported, engine: Engine) -> None:
    """Tuning, the verifier's nested choice and the eagerness tuned again for it: the same
    settings, inner figures and model whether the decodings ran here or on the workers."""
    samples, recs = _kard_training(kard)
    opt = StreamTraining(PoolOptions(n_components=16), n_folds=3, synthetic_per_subject=1,
                         verifier=True, verifier_tune=True,
                         held=(("duration_weight", 1.0), ("tau", 0.5)))  # ~35 s serially
    got = {name: train_stream_model(samples, recs, "canonical15", opt, progress=False,
                                    engine=e) for name, e in (("serial", SERIAL),
                                                              ("jobs", engine))}
    (m0, r0), (m1, r1) = got["serial"], got["jobs"]
    assert r0.inner["evaluations"] > 10 and r0.inner["real"]["streams"] == 3
    assert r0.inner["verifier_kept"] and r0.inner["synthetic"]["streams"] > 0
    assert r1.params == r0.params and r1.inner == r0.inner
    assert m1.decoder.to_json() == m0.decoder.to_json() and m1.info == m0.info
