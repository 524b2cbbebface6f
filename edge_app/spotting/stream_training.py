"""Training the decoding spotter (``edge_app.spotting.decoding``): frame pools, and decoder
settings chosen by validation inside the training subjects.

Streams with per-frame truth come from continuous recordings (their unlabelled frames are the
background) and, when asked, from synthetic streams chained from each subject's labelled
segments (``synthetic_streams``). Per-frame descriptors are computed once per stream and reused
by every fold and setting (the projection differs by fold: one matrix product).

Three stages: the pools (``PoolOptions``: which streams' frames, projected and compressed,
become each class's nearest-neighbour pool), the validation folds (the subjects split into
``n_folds`` groups; each group's streams scored by pools of the other groups) and the tuner
(``tuner.tune``, one objective per use): the decoder's settings by coordinate ascent on the
pooled F1@0.5 of the held-out streams; the verifier's feature set and threshold on its nested
F1; the decoder's eagerness again on that nested F1. The final pools come from every subject.
"""

from __future__ import annotations

import collections
import heapq
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from fractions import Fraction
from typing import Any

import numpy as np
import numpy.typing as npt

from edge_app import progress as prog
from edge_app.parallel import SERIAL, Engine, Shared
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig, frame_descriptors
from edge_app.spotting.decoder import Final, decode_finals, judge
from edge_app.spotting.interface import SpottedAction, SpottingError
from edge_app.spotting.prf import PRF, prf
from edge_app.spotting.recordings import Recording
from edge_app.spotting.stream_eval import match
from edge_app.spotting.stream_model import (
    BACKGROUND,
    DecoderParams,
    Duration,
    SegmentVerifier,
    StreamModel,
    fit_pools,
    keep_frames,
    verifier_feature_names,
)
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain
from edge_app.spotting.tuner import Grid, max_evaluations, tune
from edge_app.spotting.verifier import (
    NestedVerifier,
    Row,
    choose_verifier,
    columns,
    fit_verifier,
    hits,
)

OTHER = "_other"  # frames of an action outside the model's vocabulary: neither pool
FloatArray = npt.NDArray[np.float32]


@dataclass(frozen=True)
class LabelledStream:
    """A stream with its truth: joints (T, J, 3) in one joint set, times (T,) ns, frame
    numbers (T,), and actions as (label, first seq, last seq)."""

    subject: str
    joints: FloatArray = field(repr=False)
    times_ns: npt.NDArray[np.int64] = field(repr=False)
    seqs: npt.NDArray[np.int64] = field(repr=False)
    segments: list[tuple[str, int, int]]
    synthetic: bool = False
    name: str = ""

    def frame_labels(self, vocabulary: set[str]) -> npt.NDArray[np.str_]:
        """Per frame: its action, :data:`BACKGROUND`, or :data:`OTHER` (an action the model
        does not learn)."""
        out = np.full(self.seqs.shape[0], BACKGROUND, dtype=object)
        for label, a, b in self.segments:
            m = (self.seqs >= a) & (self.seqs <= b)
            out[m] = label if label in vocabulary else OTHER
        return out.astype(str)

    def kept(self, keep: npt.NDArray[np.bool_]) -> LabelledStream:
        """The frames ``keep`` (T,) marks, with the same truth (frame numbers, so the
        boundaries stay exact in time)."""
        return replace(self, joints=self.joints[keep], times_ns=self.times_ns[keep],
                       seqs=self.seqs[keep])


def from_recording(rec: Recording, joint_set: str, name: str = "") -> LabelledStream:
    """The frames of a recording that have a skeleton, in ``joint_set``."""
    frames = [f for f in rec.frames if f.skeletons]
    if len(frames) < 2:
        raise SpottingError(f"recording {name or rec.subject}: fewer than 2 frames with a skeleton")
    return LabelledStream(rec.subject,
                          np.stack([f.skeletons[0].joints_in(joint_set) for f in frames]),
                          np.array([f.t_ns for f in frames], np.int64),
                          np.array([f.seq for f in frames], np.int64), list(rec.segments),
                          name=name)


def stream_times_ns(n: int, fps: float) -> npt.NDArray[np.int64]:
    """Times (ns) of n frames at ``fps`` from 0, as the dataset source stamps them."""
    r = Fraction(float(fps))
    return np.array([i * 1_000_000_000 * r.denominator // r.numerator for i in range(n)],
                    np.int64)


def from_joints(subject: str, joints: FloatArray, fps: float,
                segments: Sequence[tuple[str, int, int]], synthetic: bool = False,
                name: str = "") -> LabelledStream:
    """A stream of joints at a fixed rate, frames numbered from 0 (the frames the dataset
    source replays for a sequence of its own: same times, same numbers)."""
    n = joints.shape[0]
    return LabelledStream(subject, joints.astype(np.float32), stream_times_ns(n, fps),
                          np.arange(n, dtype=np.int64), list(segments), synthetic, name)


@dataclass(frozen=True)
class PoolOptions:
    """The frame pools: frame features, PCA size, compression (at most ``background_rows`` /
    ``class_rows`` rows for the background / each action, 0 = all frames, as k-means centres or
    a random subset: ``compress``) and the search backend."""

    features: FrameFeatureConfig = field(default_factory=FrameFeatureConfig)
    n_components: int = 64
    background_rows: int = 0
    class_rows: int = 0
    compress: str = "kmeans"
    search: str = "exact"

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "features": self.features.to_json()}


@dataclass(frozen=True)
class StreamTraining:
    """What to train and how: the pools; synthetic passes over each subject's segments (0 =
    none; :func:`synthesise`), whether their frames join the pools, and how many synthetic
    streams the tuning sees besides the real recordings (``tune_synthetic``: None all, 0 none,
    n at most n, a seeded subset); the lag and the latest a segment may be reported
    (``max_delay_s``); decoder settings held at a value instead of tuned (``held``, e.g.
    ``(("duration_weight", 0.0),)``: no duration model); whether a decoded-segment verifier is
    fitted (``edge_app.spotting.verifier``: kept only if its nested F1 beats the decoder's own
    on the real held-out recordings), with the decoder's eagerness tuned again for it
    (``verifier_tune``); the number of subject groups; the internal frame rate (``rate_hz``:
    pools, tuning and the deployed spotter see at most this many frames a second; 0: every
    frame); the most seconds of held-out stream the tuner decodes per evaluation
    (``tune_budget_s``: beyond it, an excerpt of each stream, :func:`within_budget`; 0: all);
    the rate the tuner's evaluations decode the held-out streams at (``tune_rate_hz``: each
    stream's frames kept by ``keep_frames``, with the costs they have in the whole stream;
    the decoder's scores are per second, so its settings do not depend on the rate; 0: the
    model's). The inner figures in the report are decoded at the model's rate."""

    pools: PoolOptions = field(default_factory=PoolOptions)
    synthetic_per_subject: int = 0
    synthetic_pools: bool = True
    tune_synthetic: int | None = None
    chain: ChainOptions = field(default_factory=ChainOptions)
    lag_s: float = 0.4
    max_delay_s: float | None = None
    held: tuple[tuple[str, float], ...] = ()
    verifier: bool = False
    verifier_tune: bool = False
    n_folds: int = 5
    seed: int = 0
    rate_hz: float = 0.0
    tune_budget_s: float = 0.0
    tune_rate_hz: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """Every setting but ``chain`` and ``seed``, in field order."""
        d = {k: v for k, v in asdict(self).items() if k not in ("chain", "seed")}
        return {**d, "pools": self.pools.to_json(), "held": dict(self.held)}


# The settings evaluate-stream and the shipped model's build use: chosen by the levers'
# validation inside UTKinect's cross-subject training subjects (benchmarks/objects_streams.py):
# hnsw search scored as well as exact search there (inner F1 0.688 vs 0.670) at 1/2-1/4 of its
# CPU per frame on those pools (less as pools grow); the exact search stays its reference
# (tests/test_decoding.py). The verifier, with the decoder's eagerness tuned again for it, is
# fitted and kept only where it wins inside the training subjects (its nested F1 against the
# decoder's own). The tuning budget (3600 s of held-out stream per evaluation) bounds the
# tuner's cost whatever the recorded time; every frame is scored (rate_hz 0): an internal rate
# of 15 Hz cost 0.020 inner F1 on 30 fps recordings for 2.2x less CPU
# (benchmarks/stream_scaling.py), so it stays a setting for hours of recordings. The tuner's
# evaluations decode at 15 Hz (tune_rate_hz): the same inner F1 as at every frame on 4 x 0.5
# min of 30 fps recordings (0.968) and 0.990 against 0.980 on 4 x 1.5 min, for 2.4x less
# tuning CPU (the decoder's scores are per second, so its settings carry over to every frame).
CHOSEN = StreamTraining(PoolOptions(search="hnsw"), synthetic_per_subject=2, max_delay_s=0.5,
                        verifier=True, verifier_tune=True, rate_hz=0.0, tune_budget_s=3600.0,
                        tune_rate_hz=15.0)

# the decoder's settings the tuner searches, and the values of each
GRID: dict[str, tuple[float, ...]] = {
    "tau": (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8),
    "duration_weight": (0.5, 1.0, 2.0, 4.0),
    "bias": (-3.0, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0),
    "rate_bias": (-2.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5),
    "refractory_s": (0.0, 1.0, 2.0, 4.0),
    "min_confidence": (0.0, 0.05, 0.1, 0.2, 0.3)}
# tuned again on the verifier's nested F1 (a decoder that finds more, for the verifier to sort)
EAGERNESS = ("bias", "rate_bias", "min_confidence")
# coordinate-ascent rounds of both tunings (the decoder's, then the eagerness for the verifier)
ROUNDS = 2


@dataclass
class TrainingReport:
    """What training saw: the settings chosen, inner F1 (real / synthetic held-out streams)
    before and after each refinement, timings."""

    params: dict[str, Any] = field(default_factory=dict)
    inner: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"params": self.params, "inner": self.inner, "seconds": self.seconds}

    @contextmanager
    def timed(self, name: str) -> Iterator[None]:
        """Record the wall seconds of a stage under ``name``."""
        t0 = time.perf_counter()
        yield
        self.seconds[name] = time.perf_counter() - t0


def deployed_f1(report: TrainingReport) -> float:
    """Inner F1 of what training deployed: the verifier's nested F1 if it was kept, else the
    decoder's own on the real held-out recordings."""
    if report.inner.get("verifier_kept"):
        return float(report.inner["f1_verifier_nested"])
    return float(report.inner["real"]["f1"])


class DescriptorCache:
    """Frame descriptors per stream, computed once per feature config (kept with a reference
    to the stream's joints, so an entry never answers for another stream)."""

    def __init__(self) -> None:
        self._d: dict[tuple[int, FrameFeatureConfig, str], tuple[FloatArray, FloatArray]] = {}

    def get(self, s: LabelledStream, cfg: FrameFeatureConfig, joint_set: str) -> FloatArray:
        key = (id(s.joints), cfg, joint_set)
        hit = self._d.get(key)
        if hit is None or hit[0] is not s.joints:
            hit = (s.joints, frame_descriptors(s.joints, s.times_ns / 1e9, joint_set, cfg))
            self._d[key] = hit
        return hit[1]

    def at_rate(self, s: LabelledStream, rate_hz: float, cfg: FrameFeatureConfig,
                joint_set: str) -> LabelledStream:
        """The frames of ``s`` a model at ``rate_hz`` scores (``stream_model.keep_frames``),
        with the descriptors they have in the whole stream (the live spotter describes a
        kept frame from every frame before it); the truth is unchanged (frame numbers, so
        the boundaries stay exact in time). ``s`` itself when every frame is kept."""
        keep = keep_frames(s.times_ns, rate_hz)
        if keep.all():
            return s
        out = s.kept(keep)
        self._d[(id(out.joints), cfg, joint_set)] = (out.joints, self.get(s, cfg, joint_set)[keep])
        return out


def durations_of(samples: Sequence[Sample], vocabulary: set[str]) -> dict[str, Duration]:
    """Duration models (seconds) of the actions from their samples (frames / fps)."""
    secs: dict[str, list[float]] = {}
    for s in samples:
        if s.label in vocabulary and s.fps:
            secs.setdefault(s.label, []).append(s.joints.shape[0] / s.fps)
    missing = sorted(vocabulary - set(secs))
    if missing:
        raise SpottingError(f"no training durations for {missing} (samples without a frame rate)")
    return {k: Duration.fit(v) for k, v in sorted(secs.items())}


def synthesise(samples: Sequence[Sample], background: dict[str, list[Piece]], passes: int,
               joint_set: str, options: ChainOptions, seed: int,
               distractors: Sequence[Piece] = ()) -> list[LabelledStream]:
    """Synthetic streams of each subject of ``samples``: ``passes`` times over all its
    segments in a new random order, cut into streams of ``options.n_actions``; at
    ``options.fps`` (0: the subject's samples' own rate); joins cut from that subject's
    ``background`` pieces (and, for the pools, ``distractors``)."""
    out: list[LabelledStream] = []
    by_subject: dict[str, list[Sample]] = {}
    for s in samples:
        by_subject.setdefault(s.subject, []).append(s)
    for k, (subject, group) in enumerate(sorted(by_subject.items())):
        rng = np.random.default_rng([seed, k])
        rate = options.fps or float(np.median([s.fps or 30.0 for s in group]))
        pieces = [Piece(s.joints, float(s.fps or rate), s.label) for s in group]
        bg = list(background.get(subject, [])) + list(distractors)
        for p in range(passes):
            order = rng.permutation(len(pieces))
            for c in range(0, len(order), options.n_actions):
                chunk = [pieces[int(i)] for i in order[c:c + options.n_actions]]
                cs = chain(chunk, bg, joint_set, rng,
                           replace(options, fps=rate, n_actions=len(chunk)))
                out.append(from_joints(subject, cs.joints, rate, cs.segments, True,
                                       f"synthetic:{subject}:{p}:{c}"))
    return out


def background_pieces(stream: LabelledStream, fps: float, min_frames: int = 4) -> list[Piece]:
    """The unlabelled stretches of a real stream, as pieces at ``fps``."""
    bg = stream.frame_labels(set()) == BACKGROUND  # every labelled frame is OTHER here
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bg.astype(np.int8), [0]])))
    return [Piece(stream.joints[i:j], fps) for i, j in zip(edges[::2], edges[1::2], strict=True)
            if j - i >= min_frames]


Validation = list[tuple[LabelledStream, FloatArray]]  # a held-out stream and its costs
Results = list[tuple[list[SpottedAction], list[tuple[str, int, int]]]]


def score_actions(results: Sequence[tuple[Sequence[SpottedAction], Sequence[tuple[str, int, int]]]],
                  theta: float = 0.5) -> PRF:
    """Pooled precision, recall and F1 at IoU θ."""
    counts = per_class_counts(results, theta).values()
    tp, n_det, n_gt = (sum(c[k] for c in counts) for k in range(3))
    return prf(tp, n_det, n_gt)


def per_class_counts(results: Sequence[tuple[Sequence[SpottedAction],
                                             Sequence[tuple[str, int, int]]]],
                     theta: float = 0.5) -> dict[str, list[int]]:
    """Per label: [matched, detections, actions] at IoU θ (where the F1 is lost)."""
    out: dict[str, list[int]] = {}
    for dets, truth in results:
        d = [(x.label, x.seq_start, x.seq_end, x.confidence) for x in dets]
        for i, _ in match(d, list(truth), theta):
            out.setdefault(d[i][0], [0, 0, 0])[0] += 1
        for x in d:
            out.setdefault(x[0], [0, 0, 0])[1] += 1
        for g in truth:
            out.setdefault(g[0], [0, 0, 0])[2] += 1
    return dict(sorted(out.items()))


class Decodings:
    """The final segments of held-out streams per decoding, the last ``keep`` decodings kept.
    Which segments become final depends only on ``tau``, ``duration_weight``, ``bias``,
    ``rate_bias``, ``lag_s`` and the durations; the tuner's evaluations that differ only in
    the reporting rules (``refractory_s``, ``min_confidence``, ``max_delay_s``, the verifier)
    are judged on the kept decoding (``decoder.judge``) instead of decoding again.

    With an engine of two or more slots, the streams given to :meth:`share` are sent to its
    workers once, and a decoding of them runs there, whole streams balanced by frames over the
    slots (each stream decoded as serially: the same finals); any other decoding runs here."""

    def __init__(self, keep: int = 16, engine: Engine = SERIAL) -> None:
        self.keep = keep
        self.engine = engine
        self._d: collections.OrderedDict[tuple[Any, ...], tuple[Validation, list[list[Final]]]] \
            = collections.OrderedDict()
        self._shared: Shared | None = None
        self._index: dict[tuple[int, int], int] = {}
        self._held: Validation = []  # the shared streams, kept so that their ids stay theirs
        self._slots = 1

    def share(self, *vals: Validation) -> None:
        """Send every distinct stream of ``vals`` (times, frame numbers, costs: not the
        joints) to the engine's workers, once for all the decodings to come (nothing with
        fewer than two slots)."""
        self._slots = self.engine.slots()
        if self._slots < 2:
            return
        for s, c in (x for val in vals for x in val):
            if (id(s), id(c)) not in self._index:
                self._index[(id(s), id(c))] = len(self._held)
                self._held.append((s, c))
        self._shared = self.engine.share([(s.times_ns, s.seqs, c) for s, c in self._held])

    def finals(self, val: Validation, classes: Sequence[str], p: DecoderParams
               ) -> list[list[Final]]:
        """Every final segment of each stream of ``val`` decoded with ``p``'s cut."""
        key = (id(val), len(val), p.tau, p.duration_weight, p.bias, p.rate_bias, p.lag_s,
               tuple(sorted(p.durations.items())))
        hit = self._d.get(key)
        if hit is not None and hit[0] is val:
            self._d.move_to_end(key)
            return hit[1]
        got = self._decode(val, classes, p)
        self._d[key] = (val, got)
        while len(self._d) > self.keep:
            self._d.popitem(last=False)
        return got

    def _decode(self, val: Validation, classes: Sequence[str], p: DecoderParams
                ) -> list[list[Final]]:
        """The decodings of ``val``: on the workers if every stream was shared, else here."""
        got = [self._index.get((id(s), id(c))) for s, c in val] if self._shared else []
        where = [k for k in got if k is not None]
        if self._shared is None or len(where) < len(val):
            return [decode_finals(s.times_ns, s.seqs, c, classes, p)[1] for s, c in val]
        parts = balance([s.seqs.size for s, _ in val], self._slots)
        jobs = [(p, tuple(classes), [where[i] for i in part]) for part in parts]
        done = self.engine.map(_decode_streams, jobs, self._shared,
                               label="stream training: decodings", show=False)
        out: dict[int, list[Final]] = {}
        for part, finals in zip(parts, done, strict=True):
            out.update(zip(part, finals, strict=True))
        return [out[i] for i in range(len(val))]


SharedStream = tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], FloatArray]


def _decode_streams(streams: Sequence[SharedStream],
                    job: tuple[DecoderParams, tuple[str, ...], list[int]]) -> list[list[Final]]:
    """A task of :class:`Decodings`: the finals of the shared streams ``job`` names."""
    p, classes, which = job
    return [decode_finals(*streams[i], classes, p)[1] for i in which]


def balance(sizes: Sequence[int], n: int) -> list[list[int]]:
    """The indices of ``sizes`` dealt into at most ``n`` parts of about equal total: the
    largest first, each to the part with the least so far (the first of equals); the parts
    that got something, each in index order."""
    parts: list[list[int]] = [[] for _ in range(max(1, min(n, len(sizes))))]
    heap = [(0, k) for k in range(len(parts))]
    for i in sorted(range(len(sizes)), key=lambda i: (-sizes[i], i)):
        total, k = heapq.heappop(heap)
        parts[k].append(i)
        heapq.heappush(heap, (total + sizes[i], k))
    return [sorted(part) for part in parts if part]


def run_decoder(val: Validation, classes: Sequence[str], params: DecoderParams,
                features: list[npt.NDArray[np.float64]] | None = None,
                decodings: Decodings | None = None) -> Results:
    """Each held-out stream decoded: (detections, truth) per stream; features: if given, each
    stream's detections' verifier features (n, F) are appended to it; decodings: the cache
    of earlier decodings to judge again (none: decode each stream)."""
    out: Results = []
    width = len(verifier_feature_names([c for c in classes if c != BACKGROUND]))
    finals = (decodings or Decodings(keep=0)).finals(val, classes, params)
    for (s, _), fs in zip(val, finals, strict=True):
        kept = judge(fs, classes, params)
        if features is not None:
            features.append(np.stack([f.features for f in kept]) if kept
                            else np.zeros((0, width)))
        out.append(([f.action for f in kept], s.segments))
    return out


# -- the pools and the validation folds ------------------------------------------------------
@dataclass(frozen=True)
class PoolSource:
    """Every stream whose frames may be pooled, and how pools are fitted from a subset of
    subjects (descriptors from ``cache``)."""

    streams: list[LabelledStream]
    vocabulary: frozenset[str]
    joint_set: str
    options: PoolOptions
    decoder: DecoderParams
    cache: DescriptorCache
    seed: int = 0

    def fit(self, subjects: set[str]) -> StreamModel:
        """Pools of the streams of ``subjects``."""
        o = self.options
        streams = [s for s in self.streams if s.subject in subjects]
        descs = [self.cache.get(s, o.features, self.joint_set) for s in streams]
        labels = [s.frame_labels(set(self.vocabulary)) for s in streams]
        m = fit_pools(descs, labels, o.features, self.joint_set, self.decoder, o.n_components,
                      o.background_rows, o.class_rows, self.seed, o.compress)
        return m.with_search(o.search) if o.search != "exact" else m


@dataclass(frozen=True)
class Folds:
    """The subject groups, and each held-out stream (real recordings, synthetic streams) with
    its costs under pools of the other groups."""

    groups: list[list[str]]
    real: Validation
    synthetic: Validation


def subject_groups(subjects: Sequence[str], n_folds: int) -> list[list[str]]:
    """The subjects (sorted) dealt into ``n_folds`` groups (fewer if there are fewer)."""
    ordered = sorted(subjects)
    return [ordered[i::n_folds] for i in range(min(n_folds, len(ordered)))]


def validation_folds(source: PoolSource, recordings: Sequence[LabelledStream],
                     synthetic: Sequence[LabelledStream], groups: list[list[str]],
                     show: bool = True) -> Folds:
    """Each group's recordings and synthetic streams scored by pools of the other groups
    (none with fewer than two groups); every fold must pool every class."""
    real: Validation = []
    syn: Validation = []
    if len(groups) < 2:
        return Folds(groups, real, syn)
    every = {s for g in groups for s in g}
    classes = list(pools_classes(set(source.vocabulary)))
    o = source.options
    with prog.bar(len(groups), "stream training: inner folds", "fold", show) as b:
        for g in groups:
            b.set_postfix_str(f"held out {','.join(g)}")
            m = source.fit(every - set(g))
            if list(m.classes) != classes:
                raise SpottingError(f"the inner fold without subjects {g} lacks frames of some "
                                 f"actions: {list(m.classes)} vs {classes}")
            for into, streams in ((real, recordings), (syn, synthetic)):
                into += [(s, m.costs(source.cache.get(s, o.features, source.joint_set)))
                         for s in streams if s.subject in g]
            b.update(1)
    return Folds(groups, real, syn)


def tuning_set(folds: Folds, opt: StreamTraining) -> Validation:
    """What the decoder is tuned on: the real held-out recordings and the synthetic streams
    ``tune_synthetic`` asks for (all of them when there are no real ones)."""
    syn = folds.synthetic
    n = opt.tune_synthetic
    if folds.real and n == 0:
        syn = []
    elif n and len(syn) > n:
        pick = np.random.default_rng(opt.seed).choice(len(syn), n, replace=False)
        syn = [syn[int(i)] for i in sorted(pick)]
    val = within_budget(folds.real + syn, opt.tune_budget_s, opt.seed)
    return decimated(val, opt.tune_rate_hz) if opt.tune_rate_hz > 0 else val


def decimated(val: Validation, rate_hz: float) -> Validation:
    """Each held-out stream's frames that ``keep_frames`` keeps at ``rate_hz``, with their
    costs (the truth unchanged: frame numbers, so boundaries stay exact in time)."""
    out: Validation = []
    for s, c in val:
        keep = keep_frames(s.times_ns, rate_hz)
        out.append((s, c) if keep.all() else (s.kept(keep), c[keep]))
    return out


def stream_seconds(s: LabelledStream) -> float:
    return float(s.times_ns[-1] - s.times_ns[0]) / 1e9 if s.times_ns.size else 0.0


def within_budget(val: Validation, budget_s: float, seed: int = 0) -> Validation:
    """At most about ``budget_s`` seconds of held-out stream (0: all): when there is more, the
    same share of each stream, one window at a seeded offset whose ends are moved out of any
    action (no action is cut; the window keeps the actions wholly inside it)."""
    total = sum(stream_seconds(s) for s, _ in val)
    if budget_s <= 0 or total <= budget_s:
        return val
    share = budget_s / total
    rng = np.random.default_rng(seed)
    out: Validation = []
    for s, c in val:
        n = s.seqs.size
        width = min(n, max(2, round(n * share)))
        a = int(rng.integers(0, n - width + 1))
        inside = s.frame_labels(set()) != BACKGROUND
        b = a + width
        while a < b and inside[a]:
            a += 1
        while b > a and inside[b - 1]:
            b -= 1
        if b - a >= 2:
            out.append((excerpt(s, a, b), c[a:b]))
    return out


def excerpt(s: LabelledStream, a: int, b: int) -> LabelledStream:
    """Frames a..b-1 of a stream, with the actions wholly inside them."""
    first, last = int(s.seqs[a]), int(s.seqs[b - 1])
    return replace(s, joints=s.joints[a:b], times_ns=s.times_ns[a:b], seqs=s.seqs[a:b],
                   segments=[g for g in s.segments if g[1] >= first and g[2] <= last],
                   name=f"{s.name}[{a}:{b}]")


# -- the tuner's uses --------------------------------------------------------------------------
def tune_decoder(val: Validation, classes: Sequence[str], start: DecoderParams, grid: Grid,
                 show: bool = True, rounds: int = ROUNDS, decodings: Decodings | None = None
                 ) -> tuple[DecoderParams, float, int]:
    """The decoder's settings of ``grid`` with the best pooled F1@0.5 over ``val``: (settings,
    F1, evaluations)."""
    with prog.bar(max_evaluations(grid, rounds), "stream training: tuning the decoder",
                  "setting", show) as b:
        got = tune(start, grid,
                   lambda p: score_actions(run_decoder(val, classes, p, None, decodings)).f1,
                   rounds=rounds, on_evaluation=lambda: b.update(1))
    return got.settings, got.score, got.evaluations


def nested_verifier(val: Validation, classes: Sequence[str], params: DecoderParams,
                    groups: Sequence[Sequence[str]], decodings: Decodings | None = None
                    ) -> tuple[NestedVerifier, list[Row]]:
    """The verifier's feature set and threshold chosen on its nested F1 over the real held-out
    streams (each group's detections judged by one fitted on the other groups' real and
    synthetic detections), and the rows it was chosen on. The features are the decoder's own
    (what it computes at run time)."""
    group_of = {subject: k for k, g in enumerate(groups) for subject in g}
    feats: list[npt.NDArray[np.float64]] = []
    res = run_decoder(val, classes, replace(params, verifier=None), feats, decodings)
    rows: list[Row] = [(str(group_of[s.subject]), not s.synthetic, x, hits(dets, truth),
                        len(truth)) for (s, _), (dets, truth), x in zip(val, res, feats,
                                                                        strict=True)]
    n_actions = len([c for c in classes if c != BACKGROUND])
    return choose_verifier(rows, n_actions), rows


def fit_deployed_verifier(rows: Sequence[Row], nested: NestedVerifier,
                          classes: Sequence[str]) -> SegmentVerifier | None:
    """The chosen verifier fitted on every group's detections."""
    actions = [c for c in classes if c != BACKGROUND]
    return fit_verifier(rows, nested.choice.threshold, actions,
                        columns(nested.choice.features, len(actions)))


def retune_for_verifier(val: Validation, classes: Sequence[str], params: DecoderParams,
                        groups: Sequence[Sequence[str]], grid: Grid, show: bool = True,
                        decodings: Decodings | None = None) -> tuple[DecoderParams, int]:
    """The decoder's eagerness (``grid``) tuned on the verifier's nested F1, :data:`ROUNDS` as
    the decoder's (one stopped the everyday build at bias −3, nested F1 0.568, where the second
    round's bias −1 gives 0.620; on UTKinect the second changes nothing):
    (settings, evaluations)."""
    with prog.bar(max_evaluations(grid, ROUNDS), "stream training: eagerness for the verifier",
                  "setting", show) as b:
        got = tune(params, grid,
                   lambda p: nested_verifier(val, classes, p, groups, decodings)[0].score.f1,
                   rounds=ROUNDS, on_evaluation=lambda: b.update(1))
    return got.settings, got.evaluations


# -- training --------------------------------------------------------------------------------
def train_stream_model(samples: Sequence[Sample], recordings: Sequence[LabelledStream],
                       joint_set: str, options: StreamTraining | None = None, *,
                       isolated: Sequence[Sample] = (), distractors: Sequence[Piece] = (),
                       cache: DescriptorCache | None = None, progress: bool = True,
                       engine: Engine = SERIAL) -> tuple[StreamModel, TrainingReport]:
    """A stream model with validated decoder settings.

    samples: every labelled action of the training subjects (their durations, and the
    segments synthetic streams are chained from); recordings: continuous recordings of the
    training subjects with truth (pools and validation); isolated: samples whose frames are in
    no recording (pooled as they are, or through synthetic streams); distractors: background
    movement for the pools' synthetic joins; progress: show each stage on stderr
    (``edge_app.progress``); engine: where the tuner's decodings run (``Decodings``; the
    same model and report wherever).
    """
    opt = options or StreamTraining()
    opt.pools.features.validate()
    vocabulary = {s.label for s in samples}
    if len(vocabulary) < 2:
        raise SpottingError(f"stream training needs two or more actions; got {sorted(vocabulary)}")
    unknown = sorted(set(dict(opt.held)) - set(GRID))
    if unknown:
        raise SpottingError(f"held settings {unknown}: not decoder settings the tuner knows; "
                         f"allowed: {', '.join(GRID)}")
    report = TrainingReport()
    with report.timed("synthesise"):
        synth, pooled = _streams(samples, recordings, opt, joint_set, isolated, distractors,
                                 progress)
    held: dict[str, Any] = dict(opt.held)
    start = replace(DecoderParams(durations_of(samples, vocabulary), lag_s=opt.lag_s,
                                  max_delay_s=opt.max_delay_s), **held)
    cache = cache or DescriptorCache()
    with report.timed("descriptors"):
        recordings, synth, pooled = at_rate([list(recordings), synth, pooled], opt.rate_hz,
                                            cache, opt.pools.features, joint_set, progress)
    source = PoolSource(pooled, frozenset(vocabulary), joint_set, opt.pools, start, cache,
                        opt.seed)
    subjects = {s.subject for s in samples} | {r.subject for r in recordings}
    with report.timed("inner_folds"):
        folds = validation_folds(source, recordings, synth,
                                 subject_groups(sorted(subjects), opt.n_folds), progress)
    with report.timed("tuning"):
        params = _tune(folds, list(pools_classes(vocabulary)), start, opt, report, progress,
                       engine)
    report.params = params.to_json()
    prog.stage("stream training: final pools", progress)
    with report.timed("final"):
        final = source.fit(subjects).with_decoder(params)
    info = {"n_frames": int(final.train.shape[0]), "inner": report.inner,
            "options": opt.to_json()}
    return replace(final, info=info, rate_hz=opt.rate_hz), report


def at_rate(groups: Sequence[Sequence[LabelledStream]], rate_hz: float, cache: DescriptorCache,
            cfg: FrameFeatureConfig, joint_set: str, show: bool = True
            ) -> list[list[LabelledStream]]:
    """Each group of streams at the internal rate (``DescriptorCache.at_rate``; descriptors
    computed here, once per stream, a stream in several groups decimated once)."""
    done: dict[int, LabelledStream] = {}
    n = len({id(s) for g in groups for s in g})
    rate = f"{rate_hz:g} Hz" if rate_hz > 0 else "every frame"
    with prog.bar(n, f"stream training: descriptors ({rate})", "stream", show) as b:
        for g in groups:
            for s in g:
                if id(s) not in done:
                    done[id(s)] = cache.at_rate(s, rate_hz, cfg, joint_set)
                    cache.get(done[id(s)], cfg, joint_set)
                    b.update(1)
    return [[done[id(s)] for s in g] for g in groups]


def _streams(samples: Sequence[Sample], recordings: Sequence[LabelledStream],
             opt: StreamTraining, joint_set: str, isolated: Sequence[Sample],
             distractors: Sequence[Piece], show: bool
             ) -> tuple[list[LabelledStream], list[LabelledStream]]:
    """The synthetic validation streams (joins from the subject's own recordings only), and
    every stream the pools may take frames from."""
    bg_of: dict[str, list[Piece]] = {}
    for r in recordings:
        fps = 1e9 / float(np.median(np.diff(r.times_ns)))
        bg_of.setdefault(r.subject, []).extend(background_pieces(r, fps))
    synth: list[LabelledStream] = []
    pooled = list(recordings)
    if opt.synthetic_per_subject:
        prog.stage(f"stream training: {opt.synthetic_per_subject} synthetic passes over "
                   f"{len(samples)} segments", show)
        synth = synthesise(samples, bg_of, opt.synthetic_per_subject, joint_set, opt.chain,
                           opt.seed)
    if opt.synthetic_per_subject and opt.synthetic_pools:
        pooled += (synth if not distractors else
                   synthesise(samples, bg_of, opt.synthetic_per_subject, joint_set, opt.chain,
                              opt.seed + 1, distractors))
    else:
        pooled += [from_joints(s.subject, s.joints, float(s.fps or 30.0),
                               [(s.label, 0, s.joints.shape[0] - 1)], name=s.id)
                   for s in isolated]
    return synth, pooled


def _tune(folds: Folds, classes: list[str], start: DecoderParams, opt: StreamTraining,
          report: TrainingReport, show: bool, engine: Engine = SERIAL) -> DecoderParams:
    """The decoder's settings tuned on the held-out streams, then the verifier where it wins
    (the inner figures into ``report``); ``start`` without held-out streams. The decodings
    run on ``engine`` (its workers get the held-out streams once)."""
    val = tuning_set(folds, opt)
    if not val:
        return start
    grid = {k: v for k, v in GRID.items() if k not in dict(opt.held)}
    decodings = Decodings(engine=engine)
    decodings.share(val, folds.real, folds.synthetic)
    params, report.inner["f1_tuned"], report.inner["evaluations"] = tune_decoder(
        val, classes, start, grid, show, decodings=decodings)
    for name, v in (("real", folds.real), ("synthetic", folds.synthetic)):
        if v:
            res = run_decoder(v, classes, params, None, decodings)
            sc = score_actions(res)
            report.inner[name] = {"f1": round(sc.f1, 4), "precision": round(sc.precision, 4),
                                  "recall": round(sc.recall, 4), "streams": len(v),
                                  "actions": sum(len(s.segments) for s, _ in v),
                                  "per_class": per_class_counts(res)}
    if opt.verifier and folds.real and len(folds.groups) >= 2:
        params = _with_verifier(val, classes, params, folds, opt, report, show, decodings)
    return params


def _with_verifier(val: Validation, classes: list[str], params: DecoderParams, folds: Folds,
                   opt: StreamTraining, report: TrainingReport, show: bool,
                   decodings: Decodings) -> DecoderParams:
    """The decoder with the verifier if its nested F1 beats the decoder's own on the real
    held-out recordings, else as it was."""
    vparams = params
    if opt.verifier_tune:
        eager = {k: GRID[k] for k in EAGERNESS if k not in dict(opt.held)}
        vparams, report.inner["verifier_evaluations"] = retune_for_verifier(
            val, classes, params, folds.groups, eager, show, decodings)
    prog.stage("stream training: the verifier", show)
    nested, rows = nested_verifier(val, classes, vparams, folds.groups, decodings)
    verifier = fit_deployed_verifier(rows, nested, classes)
    kept = verifier is not None and nested.score.f1 > report.inner["real"]["f1"] + 1e-9
    report.inner.update(f1_verifier_nested=round(nested.score.f1, 4),
                        verifier_precision=round(nested.score.precision, 4),
                        verifier_recall=round(nested.score.recall, 4),
                        verifier_threshold=nested.choice.threshold,
                        verifier_features=nested.choice.features,
                        verifier_by_features={k: round(x, 4)
                                              for k, x in nested.by_features.items()},
                        verifier_kept=kept)
    if not kept:
        return params
    if vparams != params:
        report.inner["verifier_retuned"] = {k: getattr(vparams, k) for k in EAGERNESS}
    params = replace(vparams, verifier=verifier)
    report.inner["real_verified"] = round(score_actions(
        run_decoder(folds.real, classes, params, None, decodings)).f1, 4)
    return params


def pools_classes(vocabulary: set[str]) -> tuple[str, ...]:
    return tuple(sorted([*vocabulary, BACKGROUND]))
