"""The frame model a trained recogniser may carry for spotting actions in a stream
(``edge_app.spotting.decoding``): per-frame descriptors (``frame_features``) projected by block
normalisation + PCA, one nearest-neighbour pool of training frames per action and one for the
background, and the decoder's settings.

A frame's cost for class c is its squared distance to the nearest training frame of c (the
frame-level half of NBNN); a segment's evidence for c is the sum over its frames of
(background cost − c's cost), which the decoder reads from running sums: one search per frame,
whatever the number of candidate segments.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.errors import ModelFormatError
from edge_app.recognition.frame_features import FrameFeatureConfig
from edge_app.recognition.search import SEARCHES, ClassSearch, make_search
from edge_app.recognition.state import field_of
from edge_app.recognition.transform import BlockPCA
from edge_app.spotting.interface import SpottingError

BACKGROUND = "_background"
FloatArray = npt.NDArray[np.float32]
ARRAY_NAMES = ("projection", "offset", "train", "class_starts")


@dataclass(frozen=True)
class Duration:
    """An action's duration model: log-normal (mean ``mu`` and deviation ``sd`` of ln seconds),
    allowed between ``lo_s`` and ``hi_s``."""

    mu: float
    sd: float
    lo_s: float
    hi_s: float

    @classmethod
    def fit(cls, seconds: list[float], sd_floor: float = 0.3, widen: float = 1.5) -> Duration:
        """From training durations: their log mean and deviation (at least ``sd_floor``),
        allowed from the shortest / ``widen`` to the longest × ``widen``."""
        v = np.log(np.maximum(np.asarray(seconds, float), 1e-3))
        return cls(float(v.mean()), float(max(v.std(), sd_floor)),
                   float(min(seconds) / widen), float(max(seconds) * widen))


# what the decoder knows of a final segment (edge_app.spotting.decoder), in this order, then
# one indicator per action ("label=<action>"); a verifier uses a subset of them by name
VERIFIER_FEATURES = ("confidence", "relative_evidence", "duration_z", "abs_duration_z",
                     "log_duration_s", "frames_won", "log_gap_s", "same_as_previous")


def verifier_feature_names(actions: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Every feature the decoder computes for a segment, in its order, for these actions."""
    return VERIFIER_FEATURES + tuple(f"label={a}" for a in actions)


@dataclass(frozen=True)
class SegmentVerifier:
    """A logistic model of whether a final segment is a whole true action, from the named
    ``features`` x (F,) (of :func:`verifier_feature_names`): p = σ(coef · (x − mean) / sd +
    intercept). A segment with p below ``threshold`` is fixed but not reported."""

    features: tuple[str, ...]
    coef: tuple[float, ...]
    intercept: float
    mean: tuple[float, ...]
    sd: tuple[float, ...]
    threshold: float

    def __post_init__(self) -> None:
        n = len(self.features)
        if not n or not (len(self.coef) == len(self.mean) == len(self.sd) == n):
            raise SpottingError(f"verifier needs one coefficient, mean and deviation per feature "
                             f"({n} features); got {len(self.coef)}, {len(self.mean)}, "
                             f"{len(self.sd)}: rebuild the model")
        if min(self.sd) <= 0 or not 0 <= self.threshold <= 1:
            raise SpottingError(f"verifier sd={self.sd}, threshold={self.threshold}: deviations "
                             "must be positive and the threshold in [0, 1]; rebuild the model")

    def probability(self, x: npt.ArrayLike) -> float:
        """P(a whole true action) of features x (F,), in ``features`` order."""
        z = (np.asarray(x, np.float64) - np.asarray(self.mean)) / np.asarray(self.sd)
        return float(1.0 / (1.0 + np.exp(-(float(np.dot(self.coef, z)) + self.intercept))))

    def to_json(self) -> dict[str, Any]:
        """The verifier as a JSON object (:meth:`from_json` reads it)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> SegmentVerifier:
        """The verifier of :meth:`to_json` (every field required)."""
        try:
            return cls(tuple(str(x) for x in d["features"]),
                       tuple(float(x) for x in d["coef"]), float(d["intercept"]),
                       tuple(float(x) for x in d["mean"]), tuple(float(x) for x in d["sd"]),
                       float(d["threshold"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ModelFormatError(f"the stream model's verifier is malformed ({e!r}): "
                                   "rebuild the model with 'edge-app train'") from e


@dataclass(frozen=True)
class DecoderParams:
    """The decoder's settings: ``tau`` (seconds of evidence per unit of score: larger, less
    eager), ``duration_weight`` (λ of the duration log-prior), ``bias`` (score added to every
    action segment), ``rate_bias`` (score added per second of action: a per-frame threshold,
    which does not favour long segments over short ones as ``bias`` does), ``lag_s`` (seconds
    after a segment's end before it is final), ``durations`` per action, ``max_delay_s``
    (a segment final later than this after its end is not reported; None: always reported),
    ``refractory_s`` (a segment of the action last reported, starting less than this after
    that one's end, is taken as its continuation: fixed, not reported again; 0: off),
    ``min_confidence`` (a final segment whose confidence — the relative margin of its mean
    costs — is below this is fixed but not reported; 0: off), ``verifier`` (a final segment
    it rejects is fixed but not reported; None: off)."""

    durations: dict[str, Duration]
    tau: float = 0.5
    duration_weight: float = 2.0
    bias: float = 0.0
    lag_s: float = 0.4
    max_delay_s: float | None = None
    rate_bias: float = 0.0
    refractory_s: float = 0.0
    min_confidence: float = 0.0
    verifier: SegmentVerifier | None = None

    def __post_init__(self) -> None:
        if not self.durations:
            raise SpottingError("decoder needs the duration of at least one action")
        if (self.tau <= 0 or self.lag_s < 0 or self.duration_weight < 0
                or self.refractory_s < 0 or not 0 <= self.min_confidence <= 1):
            raise SpottingError(f"tau={self.tau}, lag_s={self.lag_s}, duration_weight="
                             f"{self.duration_weight}, refractory_s={self.refractory_s}, "
                             f"min_confidence={self.min_confidence}: tau must be positive, "
                             "min_confidence in [0, 1], the others not negative")

    def to_json(self) -> dict[str, Any]:
        """The settings as a JSON object (:meth:`from_json` reads it)."""
        return {"tau": self.tau, "duration_weight": self.duration_weight, "bias": self.bias,
                "lag_s": self.lag_s,
                "durations": {k: [d.mu, d.sd, d.lo_s, d.hi_s]
                              for k, d in self.durations.items()},
                "max_delay_s": self.max_delay_s, "rate_bias": self.rate_bias,
                "refractory_s": self.refractory_s, "min_confidence": self.min_confidence,
                "verifier": None if self.verifier is None else self.verifier.to_json()}

    @classmethod
    def from_json(cls, d: dict[str, Any], where: str = "decoder") -> DecoderParams:
        """The settings of :meth:`to_json`; every field is required (a missing one is an error
        naming it); the retired levers (per-class biases, boundary shifts) are refused."""
        retired = [k for k in ("class_bias", "shift_s") if d.get(k)]  # levers no longer run
        if retired:
            raise ModelFormatError(f"{where}: the decoder settings use {retired}, which the "
                                   "decoder no longer applies; rebuild the model with "
                                   "'edge-app train'")

        def durations(v: Any) -> dict[str, Duration]:
            return {str(k): Duration(*(float(x) for x in dv)) for k, dv in dict(v).items()}

        def optional(kind: Any) -> Any:
            return lambda v: None if v is None else kind(v)

        try:
            return cls(field_of(d, "durations", durations, where),
                       field_of(d, "tau", float, where),
                       field_of(d, "duration_weight", float, where),
                       field_of(d, "bias", float, where),
                       field_of(d, "lag_s", float, where),
                       field_of(d, "max_delay_s", optional(float), where),
                       field_of(d, "rate_bias", float, where),
                       field_of(d, "refractory_s", float, where),
                       field_of(d, "min_confidence", float, where),
                       field_of(d, "verifier", optional(SegmentVerifier.from_json), where))
        except SpottingError as exc:
            raise ModelFormatError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class StreamModel:
    """Frame features, their projection (D, k) and offset (k,) (y = x @ P − offset), the
    class-sorted training frames ``train`` (N, k) with ``class_starts`` (C,) for ``classes``
    (the actions and :data:`BACKGROUND`), the search backend, the decoder's settings and the
    internal frame rate (``rate_hz``: the stream is scored and decoded at most this often,
    whatever the camera's rate; :func:`keep_frames`)."""

    features: FrameFeatureConfig
    joint_set: str
    classes: tuple[str, ...]
    projection: FloatArray = field(repr=False)
    offset: FloatArray = field(repr=False)
    train: FloatArray = field(repr=False)
    class_starts: npt.NDArray[np.intp] = field(repr=False)
    decoder: DecoderParams
    search: str = "exact"
    search_options: dict[str, int] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)  # how it was trained (kept in the file)
    rate_hz: float = 0.0  # the frames it scores: at most this rate (keep_frames); 0: every one
    _index: list[ClassSearch] = field(default_factory=list, init=False, repr=False,
                                      compare=False)

    def __post_init__(self) -> None:
        if BACKGROUND not in self.classes or len(self.classes) < 3:
            raise ModelFormatError(f"stream model classes {list(self.classes)}: need two or "
                                   f"more actions and {BACKGROUND!r}; retrain the model")
        if self.search not in SEARCHES:
            raise ModelFormatError(f"stream model search {self.search!r}; allowed: "
                                   f"{', '.join(SEARCHES)}")
        if (self.train.ndim != 2 or self.projection.shape[1] != self.train.shape[1]
                or self.class_starts.shape != (len(self.classes),)):
            raise ModelFormatError(f"stream model arrays do not fit: projection "
                                   f"{self.projection.shape}, train {self.train.shape}, "
                                   f"{self.class_starts.shape} class starts for "
                                   f"{len(self.classes)} classes; retrain the model")

    @property
    def actions(self) -> list[str]:
        return [c for c in self.classes if c != BACKGROUND]

    def project(self, desc: npt.ArrayLike) -> FloatArray:
        out: FloatArray = (np.asarray(desc, np.float32) @ self.projection
                           - self.offset).astype(np.float32)
        return out

    def index(self) -> ClassSearch:
        if not self._index:
            self._index.append(make_search(self.search, self.train, self.class_starts,
                                           **self.search_options))
        return self._index[0]

    def costs(self, desc: npt.ArrayLike) -> FloatArray:
        """(n, C) squared distance of each frame descriptor (n, D) to each class's nearest
        training frame; rows of NaN descriptors are NaN."""
        d = np.asarray(desc, np.float32)
        ok = np.all(np.isfinite(d), axis=1)
        out = np.full((d.shape[0], len(self.classes)), np.nan, np.float32)
        if ok.any():
            out[ok] = self.index().min_sq_dist(self.project(d[ok]))
        return out

    def with_decoder(self, decoder: DecoderParams) -> StreamModel:
        return replace(self, decoder=decoder, info=dict(self.info))

    def with_search(self, search: str, **options: int) -> StreamModel:
        return replace(self, search=search, search_options=options, info=dict(self.info))

    def keep(self, times_ns: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Which frames of a stream at times (T,) ns this model scores (:func:`keep_frames`
        at its ``rate_hz``)."""
        return keep_frames(times_ns, self.rate_hz)

    # -- the spotter section of a model file (edge_app.modelfile): arrays and a JSON object
    def to_file(self) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
        """The arrays (:data:`ARRAY_NAMES`) and the JSON payload of the spotter section."""
        arrays = {k: getattr(self, k) for k in ARRAY_NAMES}
        return arrays, {"features": self.features.to_json(), "joint_set": self.joint_set,
                        "classes": list(self.classes), "decoder": self.decoder.to_json(),
                        "search": self.search, "search_options": self.search_options,
                        "info": self.info, "rate_hz": self.rate_hz}

    @classmethod
    def from_file(cls, arrays: dict[str, npt.NDArray[Any]], meta: dict[str, Any],
                  where: str = "spotter section") -> StreamModel:
        """The stream model of :meth:`to_file`'s arrays and payload (every field required)."""
        missing = [k for k in ARRAY_NAMES if k not in arrays]
        if missing:
            raise ModelFormatError(f"{where}: arrays {missing} missing; the file is damaged: "
                                   "rebuild it with 'edge-app train'")
        a = {k: arrays[k] for k in ARRAY_NAMES}
        try:
            return cls(field_of(meta, "features", FrameFeatureConfig.from_json, where),
                       field_of(meta, "joint_set", str, where),
                       field_of(meta, "classes", lambda v: tuple(str(c) for c in v), where),
                       a["projection"].astype(np.float32), a["offset"].astype(np.float32),
                       a["train"].astype(np.float32), a["class_starts"].astype(np.intp),
                       DecoderParams.from_json(field_of(meta, "decoder", dict, where),
                                               f"{where}: decoder"),
                       field_of(meta, "search", str, where),
                       field_of(meta, "search_options",
                                lambda v: {str(k): int(x) for k, x in dict(v).items()}, where),
                       field_of(meta, "info", dict, where),
                       field_of(meta, "rate_hz", float, where))
        except SpottingError as exc:
            raise ModelFormatError(f"{where}: {exc}; rebuild the model with 'edge-app train'"
                                   ) from None


def min_gap_ns(rate_hz: float) -> int:
    """The least time (ns) between two frames kept at ``rate_hz`` (0: none): 3/4 of a period,
    so a camera's jitter does not skip a frame."""
    return int(0.75e9 / rate_hz) if rate_hz > 0 else 0


def keep_frames(times_ns: npt.ArrayLike, rate_hz: float) -> npt.NDArray[np.bool_]:
    """The frames (T,) of a stream at times ``times_ns`` (increasing) kept at an internal rate
    of at most ``rate_hz`` (0: every frame): the first, then each one at least 3/4 of a period
    after the last kept. The rule needs only the past, so the live spotter keeps exactly the
    frames training kept (30 fps → 15 Hz: every other frame; → 10 Hz: every third)."""
    t = np.asarray(times_ns, np.int64)
    keep = np.zeros(t.shape[0], bool)
    if rate_hz <= 0 or t.size == 0:
        keep[:] = True
        return keep
    gap_ns = min_gap_ns(rate_hz)
    last = None
    for i, ti in enumerate(t.tolist()):
        if last is None or ti - last >= gap_ns:
            keep[i] = True
            last = ti
    return keep


def fit_pools(descs: list[FloatArray], labels: list[npt.NDArray[np.str_]],
              features: FrameFeatureConfig, joint_set: str, decoder: DecoderParams,
              n_components: int = 64, background_rows: int = 0, class_rows: int = 0,
              seed: int = 0, compress: str = "kmeans") -> StreamModel:
    """A stream model from frame descriptors (T_i, D) and per-frame labels (T_i,) (an action,
    or :data:`BACKGROUND`; other "_" labels are dropped): block normalisation (each block to
    unit total variance, the pose block then weighted) and PCA to ``n_components``
    (``transform.BlockPCA``), pools per
    class; ``background_rows``/``class_rows`` (0 = all) compress the background / each action
    pool to that many rows: k-means centres (``compress="kmeans"``) or a random subset
    (``"random"``, much cheaper to fit)."""
    x = np.concatenate(descs).astype(np.float32)
    y = np.concatenate(labels).astype(str)
    keep = np.all(np.isfinite(x), axis=1) & ((y == BACKGROUND) | ~np.char.startswith(y, "_"))
    x, y = x[keep], y[keep]
    classes = tuple(sorted(set(y.tolist())))
    if BACKGROUND not in classes or len(classes) < 3:
        raise SpottingError(f"frame pools need two or more actions and background frames; got "
                         f"{list(classes)}")
    sizes = features.block_sizes(len(joint_names(joint_set)))
    if sum(sizes) != x.shape[1]:
        raise SpottingError(f"descriptors have {x.shape[1]} dimensions, the features "
                            f"{sum(sizes)}")
    blocks = [(size, features.pose_weight if name == "pose" else 1.0)
              for name, size in zip(features.blocks, sizes, strict=True)]
    # the spectrum is estimated on at most ~30k frames
    transformer = BlockPCA(blocks, "block", n_components, randomized_above=0,
                           max_fit_rows=30000, random_state=seed).fit(x)
    projection, offset = transformer.projection_, transformer.offset_
    proj = transformer.transform(x)
    pools, starts = [], []
    n = 0
    for c in classes:
        rows = proj[y == c]
        cap = background_rows if c == BACKGROUND else class_rows
        if cap and rows.shape[0] > cap:
            if compress == "kmeans":
                rows = kmeans_centres(rows, cap, seed)
            elif compress == "random":
                pick = np.random.default_rng(seed).choice(rows.shape[0], cap, replace=False)
                rows = rows[np.sort(pick)]
            else:
                raise SpottingError(f"compress={compress!r}; allowed: kmeans, random")
        starts.append(n)
        n += rows.shape[0]
        pools.append(rows)
    return StreamModel(features, joint_set, classes, projection, offset,
                       np.concatenate(pools).astype(np.float32), np.array(starts, np.intp),
                       decoder)


def kmeans_centres(rows: FloatArray, k: int, seed: int = 0) -> FloatArray:
    """``k`` k-means centres of ``rows`` (mini-batch k-means, one k-means++ start, fixed
    seed)."""
    from sklearn.cluster import MiniBatchKMeans

    km = MiniBatchKMeans(n_clusters=k, random_state=seed, n_init=1, max_iter=30,
                         batch_size=max(2048, 3 * k)).fit(rows)
    out: FloatArray = km.cluster_centers_.astype(np.float32)
    return out
