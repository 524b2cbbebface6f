"""One way to tune: the precision/recall/F1 helper, the tuner on hand-made objectives, the
block normalisation + PCA transformer against the computations it replaced (real KARD
descriptors and a hand-made case), mirroring inside ``fit``, the retired decoder levers refused
in a model file, and stream training's progress through every stage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from conftest import Imported
from sklearn.decomposition import PCA

from drivers.joints import adapt
from edge_app.errors import ModelFormatError, NotFittedError
from edge_app.recognition.descriptor import block_sizes
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig, frame_descriptors
from edge_app.recognition.geometry import mirror
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.transform import BlockPCA, block_scale
from edge_app.recognition.variants import make_classifier
from edge_app.spotting import SpottingError
from edge_app.spotting.prf import PRF, prf
from edge_app.spotting.stream_model import DecoderParams, Duration
from edge_app.spotting.stream_training import (
    PoolOptions,
    StreamTraining,
    from_joints,
    train_stream_model,
)
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain
from edge_app.spotting.tuner import max_evaluations, tune


def test_prf_hand_computed() -> None:
    assert prf(3, 4, 6) == PRF(0.75, 0.5, pytest.approx(0.6))
    assert prf(0, 0, 5) == PRF(0.0, 0.0, 0.0) and prf(0, 3, 0) == PRF(0.0, 0.0, 0.0)
    assert prf(2, 2, 2).f1 == 1.0


@dataclass(frozen=True)
class _P:
    a: float = 0.0
    b: float = 0.0


def test_coordinate_ascent_on_a_hand_made_objective() -> None:
    """f = −(a − 2)² − (b − a)² / 2: from (0, 0) (−4) the first round moves a to 1 (−1.5; a = 2
    gives −2), then b to 1 (−1); the second round a to 2 (−0.5), then b to 2 (0). Each round
    tries every value but the current one: 1 + 2 × (2 + 2) evaluations."""
    grid = {"a": (0.0, 1.0, 2.0), "b": (0.0, 1.0, 2.0)}
    seen: list[int] = []
    got = tune(_P(), grid, lambda p: -(p.a - 2) ** 2 - (p.b - p.a) ** 2 / 2, rounds=2,
               on_evaluation=lambda: seen.append(1))
    assert got.settings == _P(2.0, 2.0) and got.score == 0.0
    assert got.evaluations == len(seen) == 1 + 2 * 4 <= max_evaluations(grid, 2)
    one = tune(_P(), grid, lambda p: -(p.a - 2) ** 2 - (p.b - p.a) ** 2 / 2, rounds=1)
    assert one.settings == _P(1.0, 1.0) and one.evaluations == 5


def test_exhaustive_search_keeps_the_first_of_equal_scores() -> None:
    """Every grid point once, in grid order; a tie keeps the earlier point."""
    got = tune(_P(), {"a": (0.0, 1.0, 2.0), "b": (5.0, 6.0)},
               lambda p: float(p.a >= 1.0), exhaustive=True)
    assert got.settings == _P(1.0, 5.0) and got.evaluations == 6
    with pytest.raises(SpottingError, match="'c' is not a setting of _P"):
        tune(_P(), {"c": (1.0,)}, lambda p: 0.0)


def _old_nbnn(x: np.ndarray, sizes: list[int], weights: list[float], n_components: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """The classifier's normalisation + PCA as nbnn.py computed it before BlockPCA."""
    mean, var = x.mean(axis=0), x.var(axis=0)
    scale = np.empty(x.shape[1], np.float32)
    lo = 0
    for size, w in zip(sizes, weights, strict=True):
        scale[lo:lo + size] = w / np.sqrt(max(float(var[lo:lo + size].sum()), 1e-12))
        lo += size
    shift = mean.astype(np.float32)
    z = (x - shift) * scale
    k = min(n_components, z.shape[0])
    pca = (PCA(n_components=k, svd_solver="randomized", iterated_power=3, random_state=0)
           if x.shape[1] > 500 else PCA(n_components=k, svd_solver="full")).fit(z)
    comps, pmean = pca.components_.astype(np.float32), pca.mean_.astype(np.float32)
    return ((scale[:, None] * comps.T).astype(np.float32),
            ((shift * scale + pmean) @ comps.T).astype(np.float32))


def _old_stream(x: np.ndarray, sizes: list[int], weights: list[float], n_components: int,
                seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The stream model's normalisation + PCA as stream_model.fit_pools computed it before."""
    mean, var = x.mean(axis=0), x.var(axis=0)
    scale = np.empty(x.shape[1], np.float32)
    lo = 0
    for size, w in zip(sizes, weights, strict=True):
        scale[lo:lo + size] = w / np.sqrt(max(float(var[lo:lo + size].sum()), 1e-12))
        lo += size
    z = (x - mean) * scale
    k = min(n_components, z.shape[1], z.shape[0])
    step = max(1, z.shape[0] // 30000)
    pca = PCA(n_components=k, svd_solver="randomized", iterated_power=3,
              random_state=seed).fit(z[::step])
    comps = pca.components_.astype(np.float32)
    return ((scale[:, None] * comps.T).astype(np.float32),
            ((mean * scale + pca.mean_) @ comps.T).astype(np.float32))


def _kard_segments(kard: Imported, labels: set[str]) -> list[tuple[str, str, np.ndarray]]:
    _, ds = kard
    return [(s.subject, s.label, adapt(ds.joints(s.id), ds.joint_set, "canonical15"))
            for s in ds.sequences if s.label in labels]


def test_block_pca_equals_the_computations_it_replaced(kard: Imported) -> None:
    """On real KARD descriptors: the classifier's (two variants, PCA and none) and the stream
    model's projection and offset, bit for bit."""
    segs = _kard_segments(kard, {"walk", "drink", "sit_down", "high_throw"})
    for variant in ("nf+td+co/fcc0.5", "eigenjoints"):
        m = make_classifier(variant, "canonical15")
        cfg = m._validate()
        x = np.concatenate([m.describe(j) for _, _, j in segs])
        sizes = block_sizes(cfg, 15)
        weights = [cfg.weights.get(c, 1.0) for c in cfg.channels]
        t = BlockPCA(list(zip(sizes, weights, strict=True)), "block", m.n_components).fit(x)
        want = _old_nbnn(x, sizes, weights, m.n_components)
        assert np.array_equal(t.projection_, want[0]) and np.array_equal(t.offset_, want[1])
        fitted = m.fit([j for *_, j in segs], [lab for _, lab, _ in segs])
        assert np.array_equal(fitted.projection_, want[0])
    fcfg = FrameFeatureConfig(pose_weight=0.5)
    xs = np.concatenate([frame_descriptors(j, np.arange(len(j)) / 30.0, "canonical15", fcfg)
                         for _, _, j in segs]).astype(np.float32)
    xs = xs[np.all(np.isfinite(xs), axis=1)]
    sizes = fcfg.block_sizes(15)
    weights = [0.5 if b == "pose" else 1.0 for b in fcfg.blocks]
    t = BlockPCA(list(zip(sizes, weights, strict=True)), "block", 32, randomized_above=0,
                 max_fit_rows=30000, random_state=3).fit(xs)
    want = _old_stream(xs, sizes, weights, 32, 3)
    assert np.array_equal(t.projection_, want[0]) and np.array_equal(t.offset_, want[1])


def test_block_pca_hand_made() -> None:
    """Two blocks: columns of variance 1 and 3 (block total 4, weight 2: scale 1) and one
    column of variance 4 (scale 1/2); without PCA, y = (x − mean) · scale."""
    x = np.array([[-1, -np.sqrt(3), 2], [1, np.sqrt(3), -2]] * 3, np.float32) + 5
    t = BlockPCA([(2, 2.0), (1, 1.0)], "block", n_components=0).fit(x)
    np.testing.assert_allclose(t.scale_, [1.0, 1.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(t.transform(x[:2]), [[-1, -np.sqrt(3), 1], [1, np.sqrt(3), -1]],
                               rtol=1e-5)
    assert block_scale(4.0, 2.0) == 1.0
    with pytest.raises(NotFittedError):
        BlockPCA().transform(x)
    with pytest.raises(RecognitionError, match="the blocks 2"):
        BlockPCA([(2, 1.0)]).fit(x)


def test_mirroring_happens_inside_fit(kard: Imported) -> None:
    """A /mirror model fitted on segments equals the same model fitted on their descriptors
    and their mirror images' descriptors; the mirror images are required."""
    segs = _kard_segments(kard, {"walk", "drink", "sit_down"})[::6]
    joints, labels = [j for *_, j in segs], [lab for _, lab, _ in segs]
    a = make_classifier("eigenjoints/mirror", "canonical15").fit(joints, labels, fps=30.0)
    b = make_classifier("eigenjoints/mirror", "canonical15")
    b.fit_descriptors([b.describe(j) for j in joints], labels, fps=30.0,
                      mirrored=[b.describe(mirror(j, "canonical15")) for j in joints])
    assert np.array_equal(a.train_, b.train_) and a.n_train_segments_ == 2 * len(joints)
    with pytest.raises(RecognitionError, match="mirror images"):
        b.fit_descriptors([b.describe(j) for j in joints], labels)
    plain = NBNNClassifier(n_components=16).fit(joints, labels)
    assert plain.n_train_segments_ == len(joints)


def test_a_model_file_with_retired_decoder_levers_is_refused() -> None:
    d = DecoderParams({"a": Duration(0.0, 0.3, 0.1, 5.0)}).to_json()
    assert "class_bias" not in d and "shift_s" not in d
    assert DecoderParams.from_json({**d, "class_bias": {}, "shift_s": {}}) == \
        DecoderParams.from_json(d)
    with pytest.raises(ModelFormatError, match=r"\['class_bias'\].*rebuild the model"):
        DecoderParams.from_json({**d, "class_bias": {"a": 0.5}})


def test_stream_training_shows_every_stage(kard: Imported,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """Three KARD subjects, each with a chained 'recording' of its segments: training says
    each stage on a stderr that is not a terminal, and a held setting is not tuned."""
    _, ds = kard
    segs = [s for s in _kard_segments(kard, {"walk", "drink", "sit_down"})
            if s[0] in ("1", "2", "3")]
    samples = [Sample(f"{sub}/{i}", lab, sub, "1", j, fps=ds.fps)
               for i, (sub, lab, j) in enumerate(segs)]
    recs = []
    for sub in ("1", "2", "3"):
        pieces = [Piece(j, ds.fps, lab) for want in ("walk", "drink", "sit_down")
                  for s, lab, j in [x for x in segs if x[:2] == (sub, want)][:2]]
        cs = chain(pieces, [], "canonical15", np.random.default_rng(int(sub)),
                   ChainOptions(n_actions=len(pieces), fps=ds.fps, joins=("still",)))
        recs.append(from_joints(sub, cs.joints, ds.fps, cs.segments, name=f"rec{sub}"))
    opt = StreamTraining(PoolOptions(n_components=16), n_folds=3,
                         held=(("duration_weight", 0.0),))
    model, report = train_stream_model(samples, recs, "canonical15", opt)
    err = capsys.readouterr().err
    for stage in ("inner folds: 3/3 fold", "tuning the decoder:", "final pools"):
        assert stage in err
    assert model.decoder.duration_weight == 0.0 and report.inner["real"]["streams"] == 3
    assert set(report.seconds) == {"synthesise", "descriptors", "inner_folds", "tuning", "final"}
    with pytest.raises(SpottingError, match="held settings \\['lag'\\]"):
        train_stream_model(samples, recs, "canonical15", StreamTraining(held=(("lag", 1.0),)))
