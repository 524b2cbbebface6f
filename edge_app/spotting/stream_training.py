"""Training the decoding spotter (``edge_app.spotting.decoding``): frame pools, and decoder
settings chosen by validation inside the training subjects.

Streams with per-frame truth come from continuous recordings (their unlabelled frames are the
background) and, when asked, from synthetic streams chained from each subject's labelled
segments (``synthetic_streams``). Per-frame descriptors are computed once per stream and reused
by every fold and setting (the projection differs by fold: one matrix product).

The subjects are split into ``n_folds`` groups; for each group, pools from the other groups
score the group's streams, and the decoder's settings (``tau``, ``duration_weight``, ``bias``;
optionally per-class biases and per-class boundary shifts) are chosen by coordinate ascent on
the pooled F1@0.5 over those held-out streams. The final pools come from every subject.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from fractions import Fraction
from typing import Any, ClassVar, Protocol

import numpy as np
import numpy.typing as npt

from edge_app.errors import UsageError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.frame_features import FrameFeatureConfig, frame_descriptors
from edge_app.spotting.decoder import decode
from edge_app.spotting.interface import SpottedAction
from edge_app.spotting.recordings import Recording
from edge_app.spotting.stream_eval import match
from edge_app.spotting.stream_model import (
    BACKGROUND,
    DecoderParams,
    Duration,
    SegmentVerifier,
    StreamModel,
    fit_pools,
    verifier_feature_names,
)
from edge_app.spotting.synthetic_streams import ChainOptions, Piece, chain
from edge_app.spotting.verifier import (
    FEATURE_SETS,
    NestedScore,
    columns,
    fit_verifier,
    hits,
    nested_f1,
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


def from_recording(rec: Recording, joint_set: str, name: str = "") -> LabelledStream:
    """The frames of a recording that have a skeleton, in ``joint_set``."""
    frames = [f for f in rec.frames if f.skeletons]
    if len(frames) < 2:
        raise UsageError(f"recording {name or rec.subject}: fewer than 2 frames with a skeleton")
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
class StreamTraining:
    """What to train and how: frame features, PCA size, pool compression (at most
    ``background_rows`` / ``class_rows`` rows for the background / each action, 0 = all
    frames, as k-means centres or a random subset: ``compress``), search backend, synthetic
    passes over each subject's segments (0 = none; :func:`synthesise`) and whether their frames
    join the pools, what the settings are validated on (real recordings, plus synthetic streams with
    ``tune_synthetic``), the lag, the latest a segment may be reported (``max_delay_s``),
    whether per-class biases and boundary shifts are fitted, whether the actions' duration
    model scores a segment (``duration_model``; off: weight 0, only its bounds kept), whether the
    decoder's refractory gap is tuned (``refractory``; off: 0), whether its minimum confidence
    is (``min_confidence``; off: 0), whether each decoded segment takes
    the label of the segment classifier (``relabel``: validated with classifiers fitted without
    the held-out group; a measurement lever only — the decoder does not relabel at run time,
    so a model trained with it is refused), whether a decoded-segment verifier is fitted
    (``verifier``: ``edge_app.spotting.verifier``, validated nested over the groups and kept
    only if that beats the decoder without it on the real held-out recordings; with
    ``verifier_tune`` the decoder's eagerness is tuned again on the verifier's nested F1), the
    number of subject groups."""

    features: FrameFeatureConfig = field(default_factory=FrameFeatureConfig)
    n_components: int = 64
    background_rows: int = 0
    class_rows: int = 0
    compress: str = "kmeans"
    search: str = "exact"
    synthetic_per_subject: int = 0
    synthetic_pools: bool = True
    tune_synthetic: bool = True
    tune_synthetic_max: int = 0  # at most this many synthetic streams to tune on (0: all)
    chain: ChainOptions = field(default_factory=ChainOptions)
    lag_s: float = 0.4
    max_delay_s: float | None = None
    class_bias: bool = False
    boundary: bool = False
    duration_model: bool = True
    refractory: bool = True
    min_confidence: bool = True
    relabel: bool = False
    verifier: bool = False
    verifier_tune: bool = False
    n_folds: int = 5
    seed: int = 0


# The settings evaluate-stream and the shipped model's build use: chosen by the levers'
# validation inside UTKinect's cross-subject training subjects (benchmarks/objects_streams.py):
# hnsw search scored as well as exact search there (inner F1 0.688 vs 0.670) at 1/2-1/4 of its
# CPU per frame on those pools (less as pools grow); the exact search stays its reference
# (tests/test_decoding.py). The verifier, with the decoder's eagerness tuned again for it, is
# fitted and kept only where it wins inside the training subjects (its nested F1 against the
# decoder's own).
CHOSEN = StreamTraining(synthetic_per_subject=2, max_delay_s=0.5, search="hnsw", verifier=True,
                        verifier_tune=True)


@dataclass
class TrainingReport:
    """What training saw: the settings chosen, inner F1 (real / synthetic held-out streams)
    before and after each refinement, timings."""

    params: dict[str, Any] = field(default_factory=dict)
    inner: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"params": self.params, "inner": self.inner, "seconds": self.seconds}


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


def durations_of(samples: Sequence[Sample], vocabulary: set[str]) -> dict[str, Duration]:
    """Duration models (seconds) of the actions from their samples (frames / fps)."""
    secs: dict[str, list[float]] = {}
    for s in samples:
        if s.label in vocabulary and s.fps:
            secs.setdefault(s.label, []).append(s.joints.shape[0] / s.fps)
    missing = sorted(vocabulary - set(secs))
    if missing:
        raise UsageError(f"no training durations for {missing} (samples without a frame rate)")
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
    lab = stream.frame_labels(set())  # every labelled frame is OTHER here
    bg = lab == BACKGROUND
    out = []
    i = 0
    while i < bg.size:
        if not bg[i]:
            i += 1
            continue
        j = i
        while j < bg.size and bg[j]:
            j += 1
        if j - i >= min_frames:
            out.append(Piece(stream.joints[i:j], fps))
        i = j
    return out


Validation = list[tuple[LabelledStream, FloatArray]]  # a held-out stream and its costs


class SegmentClassifier(Protocol):
    """What relabelling needs of a segment classifier (``NBNNClassifier``)."""

    def predict_with_confidence(self, segments: Sequence[npt.ArrayLike]
                                ) -> tuple[npt.NDArray[np.str_], npt.NDArray[np.float32]]:
        ...


Relabel = Callable[[LabelledStream, SpottedAction], SpottedAction]


class Relabeller:
    """A decoded segment relabelled by the segment classifier of its stream's subject (one
    fitted without that subject's group), cached per stream and span."""

    def __init__(self, by_subject: dict[str, SegmentClassifier]) -> None:
        self.by_subject = by_subject
        self._cache: dict[tuple[int, int, int], tuple[str, float]] = {}
        self.calls = 0

    def __call__(self, s: LabelledStream, d: SpottedAction) -> SpottedAction:
        key = (id(s.joints), d.seq_start, d.seq_end)
        hit = self._cache.get(key)
        if hit is None:
            m = (s.seqs >= d.seq_start) & (s.seqs <= d.seq_end)
            if int(m.sum()) < 2:
                return d
            self.calls += 1
            labels, conf = self.by_subject[s.subject].predict_with_confidence([s.joints[m]])
            hit = (str(labels[0]), float(conf[0]))
            self._cache[key] = hit
        return replace(d, label=hit[0], confidence=hit[1])


def score_actions(results: Sequence[tuple[Sequence[SpottedAction], Sequence[tuple[str, int, int]]]],
                  theta: float = 0.5) -> tuple[float, float, float]:
    """Pooled (F1, precision, recall) at IoU θ."""
    counts = per_class_counts(results, theta).values()
    tp, n_det, n_gt = (sum(c[k] for c in counts) for k in range(3))
    p, r = tp / max(n_det, 1), tp / max(n_gt, 1)
    return (2 * p * r / (p + r) if p + r else 0.0), p, r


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


def run_decoder(val: Validation, classes: Sequence[str], params: DecoderParams,
                relabel: Relabel | None = None,
                features: list[npt.NDArray[np.float64]] | None = None
                ) -> list[tuple[list[SpottedAction], list[tuple[str, int, int]]]]:
    """Each held-out stream decoded: (detections, truth) per stream; features: if given, each
    stream's detections' verifier features (n, F) are appended to it."""
    out = []
    for s, c in val:
        x: list[npt.NDArray[np.float64]] | None = [] if features is not None else None
        dets = decode(s.times_ns, s.seqs, c, classes, params, features=x)
        if features is not None and x is not None:
            width = len(verifier_feature_names([c for c in classes if c != BACKGROUND]))
            features.append(np.stack(x) if x else np.zeros((0, width)))
        if relabel is not None:
            dets = [relabel(s, d) for d in dets]
        out.append((dets, s.segments))
    return out


class _Tuner:
    """Coordinate ascent of the decoder's settings on the held-out streams' pooled F1."""

    GRID: ClassVar[dict[str, tuple[float, ...]]] = {"tau": (0.25, 0.35, 0.5, 0.7, 1.0, 1.4,
                                                            2.0, 2.8),
                                          "duration_weight": (0.5, 1.0, 2.0, 4.0),
                                          "bias": (-3.0, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5,
                                                   1.0),
                                          "rate_bias": (-2.0, -1.0, -0.5, -0.25, 0.0, 0.25,
                                                        0.5),
                                          "refractory_s": (0.0, 1.0, 2.0, 4.0),
                                          "min_confidence": (0.0, 0.05, 0.1, 0.2, 0.3)}

    def __init__(self, val: Validation, classes: Sequence[str],
                 tune_durations: bool = True, refractory: bool = True,
                 relabel: Relabel | None = None, min_confidence: bool = True) -> None:
        self.val = val
        self.classes = classes
        self.relabel = relabel
        self.evaluations = 0
        self.grid = {k: v for k, v in self.GRID.items()
                     if (tune_durations or k != "duration_weight")
                     and (refractory or k != "refractory_s")
                     and (min_confidence or k != "min_confidence")}

    def f1(self, params: DecoderParams) -> float:
        self.evaluations += 1
        return score_actions(run_decoder(self.val, self.classes, params, self.relabel))[0]

    def fit(self, params: DecoderParams, rounds: int = 2) -> tuple[DecoderParams, float]:
        best, best_f = params, self.f1(params)
        for _ in range(rounds):
            changed = False
            for name, values in self.grid.items():
                for v in values:
                    if v == getattr(best, name):
                        continue
                    trial = _with(best, name, v)
                    f = self.f1(trial)
                    if f > best_f + 1e-9:
                        best, best_f, changed = trial, f, True
            if not changed:
                break
        return best, best_f

    def fit_class_bias(self, params: DecoderParams, base_f: float
                       ) -> tuple[DecoderParams, float]:
        best, best_f = params, base_f
        for label in params.durations:
            for step in (-1.0, -0.5, 0.5, 1.0):
                cb = dict(best.class_bias)
                cb[label] = cb.get(label, 0.0) + step
                trial = replace(best, class_bias=cb)
                f = self.f1(trial)
                if f > best_f + 1e-9:
                    best, best_f = trial, f
        return best, best_f


def _nested_class_bias(val: Validation, classes: Sequence[str], params: DecoderParams,
                       groups: Sequence[Sequence[str]]) -> float:
    """F1 of per-class biases fitted on the other subject groups' streams, each group's real
    recordings decoded with the biases fitted without them (pooled): what the biases give on
    recordings they were not fitted on."""
    results = []
    for g in groups:
        rest = [v for v in val if v[0].subject not in g]
        own = [v for v in val if v[0].subject in g and not v[0].synthetic]
        if not own or not rest:
            continue
        t = _Tuner(rest, classes)
        fitted, _ = t.fit_class_bias(params, t.f1(params))
        results += run_decoder(own, classes, fitted)
    return score_actions(results)[0]


class _VerifierTuner(_Tuner):
    """Coordinate ascent of the decoder's eagerness (``bias``, ``rate_bias``,
    ``min_confidence``) on the verifier's nested F1: a decoder that finds more, for the
    verifier to sort."""

    EAGERNESS = ("bias", "rate_bias", "min_confidence")

    def __init__(self, val: Validation, classes: Sequence[str],
                 groups: Sequence[Sequence[str]], relabel: Relabel | None) -> None:
        super().__init__(val, classes, relabel=relabel)
        self.groups = groups
        self.grid = {k: v for k, v in self.grid.items() if k in self.EAGERNESS}

    def f1(self, params: DecoderParams) -> float:
        self.evaluations += 1
        by_set, best, _ = _verifier(self.val, self.classes, params, self.groups, self.relabel,
                                    fit=False)
        return by_set[best].f1


def _verifier(val: Validation, classes: Sequence[str], params: DecoderParams,
              groups: Sequence[Sequence[str]], relabel: Relabel | None, fit: bool = True
              ) -> tuple[dict[str, NestedScore], str, SegmentVerifier | None]:
    """The decoded-segment verifier: the nested F1 over the real held-out streams of each of
    :data:`FEATURE_SETS` (each group's detections judged by one fitted on the other groups'
    real and synthetic detections, at the threshold best for it), the best set, and the
    verifier of that set fitted on every group's detections. The features are the decoder's
    own (what it computes at run time)."""
    group_of = {subject: k for k, g in enumerate(groups) for subject in g}
    feats: list[npt.NDArray[np.float64]] = []
    res = run_decoder(val, classes, replace(params, verifier=None), relabel, feats)
    rows = [(str(group_of[s.subject]), not s.synthetic, x, hits(dets, truth), len(truth))
            for (s, _), (dets, truth), x in zip(val, res, feats, strict=True)]
    actions = [c for c in classes if c != BACKGROUND]
    scores = {name: nested_f1(rows, columns(name, len(actions))) for name in FEATURE_SETS}
    best = max(scores, key=lambda k: scores[k].f1)  # the first (smallest) set on a tie
    return scores, best, (fit_verifier(rows, scores[best].threshold, actions,
                                       columns(best, len(actions))) if fit else None)


def _with(p: DecoderParams, name: str, value: float) -> DecoderParams:
    if name == "tau":
        return replace(p, tau=value)
    if name == "duration_weight":
        return replace(p, duration_weight=value)
    if name == "rate_bias":
        return replace(p, rate_bias=value)
    if name == "refractory_s":
        return replace(p, refractory_s=value)
    if name == "min_confidence":
        return replace(p, min_confidence=value)
    return replace(p, bias=value)


def boundary_shifts(results: Sequence[tuple[Sequence[SpottedAction],
                                            Sequence[tuple[str, int, int]]]],
                    times: Sequence[dict[int, int]]) -> dict[str, tuple[float, float]]:
    """Per action, the median start and end offset (s) from decoded to true boundaries over
    the detections of the right label that overlap their action (IoU ≥ 0.1)."""
    off: dict[str, list[tuple[float, float]]] = {}
    for (dets, truth), t_of in zip(results, times, strict=True):
        d = [(x.label, x.seq_start, x.seq_end, x.confidence) for x in dets]
        for i, j in match(d, list(truth), 0.1):
            label, a, b = truth[j]
            x = dets[i]
            if a in t_of and b in t_of:
                off.setdefault(label, []).append(((t_of[a] - x.t_start_ns) / 1e9,
                                                  (t_of[b] - x.t_end_ns) / 1e9))
    return {k: (float(np.median([o[0] for o in v])), float(np.median([o[1] for o in v])))
            for k, v in off.items() if len(v) >= 3}


def train_stream_model(samples: Sequence[Sample], recordings: Sequence[LabelledStream],
                       joint_set: str, options: StreamTraining | None = None, *,
                       isolated: Sequence[Sample] = (), distractors: Sequence[Piece] = (),
                       cache: DescriptorCache | None = None,
                       progress: Callable[[str], None] | None = None,
                       classifier: Callable[[Sequence[Sample]], SegmentClassifier] | None = None,
                       measure_only: bool = False
                       ) -> tuple[StreamModel, TrainingReport]:
    """A stream model with validated decoder settings.

    samples: every labelled action of the training subjects (their durations, and the
    segments synthetic streams are chained from); recordings: continuous recordings of the
    training subjects with truth (pools and validation); isolated: samples whose frames are in
    no recording (pooled as they are, or through synthetic streams); distractors: background
    movement for the pools' synthetic joins; classifier: fits a segment classifier on samples
    (needed by ``relabel``: one per subject group, fitted without it); measure_only: the
    model is for measuring inner figures, never deployed (``relabel`` needs it).
    """
    opt = options or StreamTraining()
    opt.features.validate()
    if opt.relabel and not measure_only:
        raise UsageError("relabel is a validation lever (benchmarks/everyday_stream.py): the "
                         "decoding spotter does not relabel at run time; train without it")
    cache = cache or DescriptorCache()
    report = TrainingReport()
    vocabulary = {s.label for s in samples}
    if len(vocabulary) < 2:
        raise UsageError(f"stream training needs two or more actions; got {sorted(vocabulary)}")
    t0 = time.perf_counter()
    bg_of: dict[str, list[Piece]] = {}
    for r in recordings:
        fps = 1e9 / float(np.median(np.diff(r.times_ns)))
        bg_of.setdefault(r.subject, []).extend(background_pieces(r, fps))
    chain_opts = opt.chain
    synth: list[LabelledStream] = []
    if opt.synthetic_per_subject:
        # validation streams: joins from the subject's own recordings only
        synth = synthesise(samples, bg_of, opt.synthetic_per_subject, joint_set, chain_opts,
                           opt.seed)
    pool_synth: list[LabelledStream] = []
    if opt.synthetic_per_subject and opt.synthetic_pools:
        pool_synth = (synth if not distractors else
                      synthesise(samples, bg_of, opt.synthetic_per_subject, joint_set,
                                 chain_opts, opt.seed + 1, distractors))
    report.seconds["synthesise"] = time.perf_counter() - t0
    durations = durations_of(samples, vocabulary)
    start = DecoderParams(durations, lag_s=opt.lag_s, max_delay_s=opt.max_delay_s)
    if not opt.duration_model:
        start = replace(start, duration_weight=0.0)
    isolated_streams = [from_joints(s.subject, s.joints, float(s.fps or 30.0),
                                    [(s.label, 0, s.joints.shape[0] - 1)], name=s.id)
                        for s in isolated]

    def pools(subjects: set[str]) -> StreamModel:
        streams = [r for r in recordings if r.subject in subjects]
        streams += [s for s in pool_synth if s.subject in subjects]
        if not opt.synthetic_pools or not opt.synthetic_per_subject:
            streams += [s for s in isolated_streams if s.subject in subjects]
        descs = [cache.get(s, opt.features, joint_set) for s in streams]
        labels = [s.frame_labels(vocabulary) for s in streams]
        m = fit_pools(descs, labels, opt.features, joint_set, start, opt.n_components,
                      opt.background_rows, opt.class_rows, opt.seed, opt.compress)
        return m.with_search(opt.search) if opt.search != "exact" else m

    subjects = sorted({s.subject for s in samples} | {r.subject for r in recordings})
    groups = [subjects[i::opt.n_folds] for i in range(min(opt.n_folds, len(subjects)))]
    val_real: Validation = []
    val_syn: Validation = []
    fold_classes: list[str] = []
    t1 = time.perf_counter()
    for g in groups:
        if len(groups) < 2:
            break
        if progress:
            progress(f"inner fold: subjects {','.join(g)}")
        m = pools(set(subjects) - set(g))
        fold_classes = list(m.classes)
        for r in recordings:
            if r.subject in g:
                val_real.append((r, m.costs(cache.get(r, opt.features, joint_set))))
        for s in synth:
            if s.subject in g:
                val_syn.append((s, m.costs(cache.get(s, opt.features, joint_set))))
    report.seconds["inner_folds"] = time.perf_counter() - t1
    relabel: Relabeller | None = None
    if opt.relabel:
        if classifier is None:
            raise UsageError("relabel needs a segment classifier to fit per subject group")
        t_r = time.perf_counter()
        by_subject: dict[str, SegmentClassifier] = {}
        for g in groups:
            if progress:
                progress(f"segment classifier without subjects {','.join(g)}")
            clf = classifier([s for s in samples if s.subject not in g])
            by_subject.update({subject: clf for subject in g})
        relabel = Relabeller(by_subject)
        report.seconds["relabel_fit"] = time.perf_counter() - t_r
    classes = list(pools_classes(vocabulary))
    if fold_classes and fold_classes != classes:
        raise UsageError(f"an inner fold lacks frames of some actions: {fold_classes} vs "
                         f"{classes}")
    params = start
    t2 = time.perf_counter()
    if val_real or val_syn:
        syn = val_syn if opt.tune_synthetic or not val_real else []
        if opt.tune_synthetic_max and len(syn) > opt.tune_synthetic_max:
            pick = np.random.default_rng(opt.seed).choice(len(syn), opt.tune_synthetic_max,
                                                          replace=False)
            syn = [syn[int(i)] for i in sorted(pick)]
        val = val_real + syn
        tuner = _Tuner(val, classes, tune_durations=opt.duration_model,
                       refractory=opt.refractory, relabel=relabel,
                       min_confidence=opt.min_confidence)
        params, f_tuned = tuner.fit(start)
        report.inner["f1_tuned"] = f_tuned
        if opt.class_bias:
            report.inner["f1_class_bias_nested"] = _nested_class_bias(val, classes, params,
                                                                      groups)
            params, f_cb = tuner.fit_class_bias(params, f_tuned)
            report.inner["f1_class_bias"] = f_cb
        if opt.boundary:
            res = run_decoder(val, classes, params, relabel)
            shifts = boundary_shifts(res, [dict(zip(s.seqs.tolist(), s.times_ns.tolist(),
                                                    strict=True)) for s, _ in val])
            shifted = replace(params, shift_s=shifts)
            f_b = tuner.f1(shifted)
            report.inner["f1_boundary"] = f_b
            if val_real:
                report.inner["real_boundary"] = score_actions(
                    run_decoder(val_real, classes, shifted, relabel))[0]
            if f_b > tuner.f1(params):
                params = shifted
        for name, v in (("real", val_real), ("synthetic", val_syn)):
            if v:
                res = run_decoder(v, classes, params, relabel)
                f, pr, rc = score_actions(res)
                report.inner[name] = {"f1": round(f, 4), "precision": round(pr, 4),
                                      "recall": round(rc, 4), "streams": len(v),
                                      "actions": sum(len(s.segments) for s, _ in v),
                                      "per_class": per_class_counts(res)}
        if opt.verifier and val_real and len(groups) >= 2:
            vparams = params
            if opt.verifier_tune:
                vt = _VerifierTuner(val, classes, groups, relabel)
                # one round: a second changed nothing on the everyday build (19 against 36
                # evaluations, the same settings) and costs evaluate-stream ~13 s
                vparams, _ = vt.fit(params, rounds=1)
                report.inner["verifier_evaluations"] = vt.evaluations
            by_set, best, verifier = _verifier(val, classes, vparams, groups, relabel)
            vs = by_set[best]
            kept = verifier is not None and vs.f1 > report.inner["real"]["f1"] + 1e-9
            report.inner.update(f1_verifier_nested=round(vs.f1, 4),
                                verifier_precision=round(vs.precision, 4),
                                verifier_recall=round(vs.recall, 4),
                                verifier_threshold=vs.threshold, verifier_features=best,
                                verifier_by_features={k: round(x.f1, 4)
                                                      for k, x in by_set.items()},
                                verifier_kept=kept)
            if kept:
                if vparams != params:
                    report.inner["verifier_retuned"] = {k: getattr(vparams, k)
                                                        for k in _VerifierTuner.EAGERNESS}
                params = replace(vparams, verifier=verifier)
                report.inner["real_verified"] = round(score_actions(
                    run_decoder(val_real, classes, params, relabel))[0], 4)
        if relabel is not None and val_real:
            report.inner["real_decoder_labels"] = round(
                score_actions(run_decoder(val_real, classes, params))[0], 4)
            report.inner["relabelled_segments"] = relabel.calls
        report.inner["evaluations"] = tuner.evaluations
    report.seconds["tuning"] = time.perf_counter() - t2
    report.params = params.to_json()
    if progress:
        progress("final pools")
    t3 = time.perf_counter()
    final = pools(set(subjects)).with_decoder(params)
    report.seconds["final"] = time.perf_counter() - t3
    info = {"n_frames": int(final.train.shape[0]), "inner": report.inner,
            "options": _options_json(opt)}
    return replace_info(final, info), report


def pools_classes(vocabulary: set[str]) -> tuple[str, ...]:
    return tuple(sorted([*vocabulary, BACKGROUND]))


def replace_info(m: StreamModel, info: dict[str, Any]) -> StreamModel:
    return StreamModel(m.features, m.joint_set, m.classes, m.projection, m.offset, m.train,
                       m.class_starts, m.decoder, m.search, dict(m.search_options), info)


def _options_json(o: StreamTraining) -> dict[str, Any]:
    return {"features": o.features.to_json(), "n_components": o.n_components,
            "background_rows": o.background_rows, "class_rows": o.class_rows,
            "compress": o.compress,
            "search": o.search, "synthetic_per_subject": o.synthetic_per_subject,
            "synthetic_pools": o.synthetic_pools, "tune_synthetic": o.tune_synthetic,
            "tune_synthetic_max": o.tune_synthetic_max,
            "lag_s": o.lag_s, "max_delay_s": o.max_delay_s, "class_bias": o.class_bias,
            "boundary": o.boundary, "duration_model": o.duration_model,
            "refractory": o.refractory, "min_confidence": o.min_confidence,
            "relabel": o.relabel, "verifier": o.verifier, "verifier_tune": o.verifier_tune,
            "n_folds": o.n_folds}
