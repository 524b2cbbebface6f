"""NBNN action recogniser (Boiman et al. 2008; Yang & Tian's EigenJoints-NBNN) as an estimator.

fit(segments, labels): per-frame descriptors → block normalisation → PCA → class-sorted index.
A segment's class is argmin_c mean_d ‖d − NN_c(d)‖² (video-to-class distance; the mean over its
frames instead of the sum leaves the argmin unchanged and makes scores comparable across lengths).
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.joints import joint_names
from edge_app.errors import ModelFormatError, NotFittedError, SegmentError
from edge_app.recognition.descriptor import FeatureConfig, block_sizes, describe
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.geometry import mirror
from edge_app.recognition.search import ClassSearch, make_search
from edge_app.recognition.state import RecogniserState
from edge_app.recognition.transform import NORMALISATIONS, BlockPCA
from edge_app.recognition.viewpoint import with_views

FloatArray = npt.NDArray[np.float32]
Rates = float | Sequence[float]


class NBNNClassifier:
    """Naive-Bayes nearest-neighbour classifier on EigenJoints-style descriptors.

    Parameters: features (FeatureConfig), joint_set (name; segments must be of it),
    normalisation ("block": each channel scaled to unit total variance, then its weight),
    n_components (PCA size, 0 = no PCA), search ("exact"; FLANN was retired),
    max_train_frames (subsample training descriptors per class, 0 = all),
    object_penalty (the object cue's distance factor − 1), mirror (fit also on left/right-mirrored
    copies of the training segments, ``geometry.mirror``), augment_views (fit also on that many
    copies of each training segment seen from a robot's camera drawn for it, with seed
    augment_seed: ``viewpoint.with_views``).

    Learned by ``fit`` (read-only afterwards): ``features_``, ``classes_``, the normalisation and
    PCA folded into ``projection_``/``offset_``, the class-sorted training descriptors
    ``train_``/``class_starts_``, ``train_lengths_`` (mean frames per class),
    ``train_durations_s_`` (mean seconds per action, when fit was given frame rates; the
    spotters size their windows from it), ``object_actions_`` (object → actions seen with it)
    and ``n_train_segments_``/``n_background_``. A spotter's model (e.g. the decoding
    spotter's frame pools) is not the recogniser's: ``edge_app.modelfile`` keeps both.
    """

    def __init__(self, features: FeatureConfig | None = None, joint_set: str = "canonical15",
                 normalisation: str = "block", n_components: int = 128, search: str = "exact",
                 max_train_frames: int = 0, object_penalty: float = 0.25,
                 mirror: bool = False, augment_views: int = 0, augment_seed: int = 0) -> None:
        self.features = features
        self.joint_set = joint_set
        self.normalisation = normalisation
        self.n_components = n_components
        self.search = search
        self.max_train_frames = max_train_frames
        self.object_penalty = object_penalty
        self.mirror = mirror
        self.augment_views = augment_views
        self.augment_seed = augment_seed

    # -- parameters -------------------------------------------------------------------------
    def get_params(self) -> dict[str, Any]:
        """The constructor's arguments, in its order."""
        return {k: getattr(self, k) for k in inspect.signature(type(self)).parameters}

    def _validate(self) -> FeatureConfig:
        cfg = self.features or FeatureConfig()
        cfg.validate()
        joint_names(self.joint_set)
        if self.normalisation not in NORMALISATIONS:
            raise RecognitionError(f"normalisation={self.normalisation!r}; allowed: "
                             f"{', '.join(NORMALISATIONS)}")
        if self.search != "exact":
            raise RecognitionError(f"search={self.search!r}; allowed: exact (FLANN was retired, "
                                   "issue 24: slower than exact search at these sizes)")
        if self.n_components < 0:
            raise RecognitionError(f"n_components={self.n_components}; must be >= 0 (0 = no PCA)")
        if self.augment_views < 0:
            raise RecognitionError(f"augment_views={self.augment_views}; must be >= 0 "
                                   "(0 = no augmentation)")
        return cfg

    # -- fitting ----------------------------------------------------------------------------
    def fit(self, segments: Sequence[npt.ArrayLike], labels: Sequence[str],
            objects: Sequence[str | None] | None = None, *, fps: Rates | None = None
            ) -> NBNNClassifier:
        """Fit on segments (T, J, 3) with labels; ``objects`` (the manipulated object of each
        segment, "none" for none, None for unknown) teaches which objects go with which
        actions; ``fps`` (one rate or one per segment) teaches each action's mean
        duration. With ``augment_views`` the re-viewed copies train beside the originals."""
        cfg = self._validate()
        if len(segments) != len(labels):
            raise RecognitionError(f"{len(segments)} segments but {len(labels)} labels")
        if len(segments) == 0:
            raise RecognitionError("no training segments")
        if self.augment_views:
            segments, src = with_views(segments, self.augment_views, self.augment_seed)
            labels = [labels[i] for i in src]
            objects = None if objects is None else [objects[i] for i in src]
            if fps is not None and not isinstance(fps, int | float):
                fps = [fps[i] for i in src]
        descs = [self._describe(s, cfg, i) for i, s in enumerate(segments)]
        flipped = ([self._describe(mirror(s, self.joint_set), cfg, i)
                    for i, s in enumerate(segments)] if self.mirror else None)
        return self.fit_descriptors(descs, labels,
                                    lengths=[np.asarray(s).shape[0] for s in segments],
                                    objects=objects, fps=fps, mirrored=flipped,
                                    augmented=bool(self.augment_views))

    def describe(self, segment: npt.ArrayLike) -> FloatArray:
        """Raw descriptors (N, D) of one segment under this model's (or the given) features."""
        cfg = getattr(self, "features_", None) or self._validate()
        return self._describe(segment, cfg)

    def fit_descriptors(self, descs: Sequence[FloatArray], labels: Sequence[str],
                        lengths: Sequence[int] | None = None,
                        objects: Sequence[str | None] | None = None, *,
                        fps: Rates | None = None,
                        mirrored: Sequence[FloatArray] | None = None,
                        augmented: bool = False) -> NBNNClassifier:
        """:meth:`fit` from precomputed ``describe()`` outputs (once per variant, not per
        split); ``mirrored``: those of the mirror images, which a ``mirror`` model trains on;
        ``augmented``: ``descs`` already hold the ``augment_views`` views of each segment
        (``viewpoint.with_views``' order), which an ``augment_views`` model needs."""
        cfg = self._validate()
        if len(descs) != len(labels) or not descs:
            raise RecognitionError(f"{len(descs)} descriptor sets for {len(labels)} labels")
        if self.augment_views and not augmented:
            raise RecognitionError(f"augment_views={self.augment_views} needs the views' "
                                   "descriptors too: call fit() on the segments, or pass "
                                   "viewpoint.with_views' descriptors with augmented=True")
        if self.mirror:
            descs, labels, lengths, objects, fps = self._with_mirrored(
                descs, labels, lengths, objects, fps, mirrored)
        classes = sorted(set(labels))
        if len(classes) < 2:
            raise RecognitionError(
                f"training data has {len(classes)} class(es) {classes}; NBNN needs "
                "at least 2")
        x = np.concatenate(descs)
        y = np.concatenate([np.full(len(d), lab, dtype=object) for d, lab in
                            zip(descs, labels, strict=True)])
        self.features_ = cfg
        self.classes_ = np.array(classes)
        transformer = self._transformer(cfg).fit(x)
        self.projection_, self.offset_ = transformer.projection_, transformer.offset_
        proj = transformer.transform(x)
        order: list[npt.NDArray[np.intp]] = []
        starts: list[int] = []
        counts: list[int] = []
        rng = np.random.default_rng(0)
        for c in classes:
            rows = np.flatnonzero(y == c)
            if self.max_train_frames and rows.size > self.max_train_frames:
                rows = np.sort(rng.choice(rows, self.max_train_frames, replace=False))
            starts.append(sum(counts))
            counts.append(rows.size)
            order.append(rows)
        self.train_ = proj[np.concatenate(order)]
        self.class_starts_ = np.array(starts, dtype=np.intp)
        self.n_train_segments_ = len(descs)
        lens = np.array(lengths if lengths is not None else [len(d) for d in descs], float)
        lab_arr = np.asarray(labels)
        self.train_lengths_ = {c: float(lens[lab_arr == c].mean()) for c in classes}
        self.train_durations_s_ = self._durations(lens, lab_arr, classes, fps)
        self.n_background_ = int(np.sum([str(lab).startswith("_") for lab in labels]))
        self.object_actions_ = _object_actions(objects, labels)
        self._index: ClassSearch | None = None
        return self

    def _with_mirrored(self, descs: Sequence[FloatArray], labels: Sequence[str],
                       lengths: Sequence[int] | None, objects: Sequence[str | None] | None,
                       fps: Rates | None, mirrored: Sequence[FloatArray] | None
                       ) -> tuple[list[FloatArray], list[str], list[int], list[str | None] | None,
                                  Rates | None]:
        """The training set with the mirror images after the originals (same labels, lengths,
        objects and rates)."""
        if mirrored is None or len(mirrored) != len(descs):
            got = "none" if mirrored is None else len(mirrored)
            raise RecognitionError(f"mirror=True needs the descriptors of the {len(descs)} "
                                   f"segments' mirror images (mirrored=); got {got}")
        lens = list(lengths) if lengths is not None else [len(d) for d in descs]
        if fps is not None and not isinstance(fps, int | float):
            fps = [*fps, *fps]
        return ([*descs, *mirrored], [*labels, *labels], lens * 2,
                None if objects is None else [*objects, *objects], fps)

    @staticmethod
    def _durations(lens: npt.NDArray[np.float64], labels: npt.NDArray[Any], classes: list[str],
                   fps: Rates | None) -> dict[str, float]:
        """Mean duration (s) of each action class (not the "_…" classes) at the given rates."""
        if fps is None:
            return {}
        rates = np.broadcast_to(np.asarray(fps, float), lens.shape)
        if not np.all(np.isfinite(rates) & (rates > 0)):
            raise RecognitionError(f"fps: frame rates must be positive and finite, got "
                             f"{sorted(set(rates.tolist()))[:5]}")
        secs = lens / rates
        return {c: float(np.mean(list(secs[labels == c]))) for c in classes
                if not c.startswith("_")}

    def _describe(self, segment: npt.ArrayLike, cfg: FeatureConfig, i: int = 0) -> FloatArray:
        arr = np.asarray(segment, dtype=np.float32)
        n = len(joint_names(self.joint_set))
        if arr.ndim != 3 or arr.shape[1:] != (n, 3):
            raise SegmentError(f"segment {i} has shape {arr.shape}; this model expects (T, {n}, 3)"
                               f" joints of joint set {self.joint_set!r}")
        try:
            return describe(arr, self.joint_set, cfg)
        except SegmentError as exc:
            raise SegmentError(f"segment {i}: {exc}") from None

    def _transformer(self, cfg: FeatureConfig) -> BlockPCA:
        """The block normalisation + PCA of this model's descriptors (unfitted)."""
        sizes = block_sizes(cfg, len(joint_names(self.joint_set)))
        blocks = [(size, cfg.weights.get(name, 1.0))
                  for name, size in zip(cfg.channels, sizes, strict=True)]
        return BlockPCA(blocks, self.normalisation, self.n_components)

    # -- prediction -------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "train_"):
            raise NotFittedError("this NBNNClassifier is not fitted; call fit() or load() first")

    def _search(self) -> ClassSearch:
        if getattr(self, "_index", None) is None:
            self._index = make_search(self.search, self.train_, self.class_starts_)
        assert self._index is not None
        return self._index

    def transform(self, segment: npt.ArrayLike) -> FloatArray:
        """Projected descriptors (N, k) of one segment."""
        self._check_fitted()
        d = self._describe(segment, self.features_)
        return (d @ self.projection_ - self.offset_).astype(np.float32)

    def apply_objects(self, scores: FloatArray, objects: Sequence[str | None] | None
                      ) -> FloatArray:
        """The object cue: a class never seen with the observed object in training has its
        distance multiplied by (1 + object_penalty). An object the model never saw, or None
        (no observation), changes nothing. Soft, so that clear movement still wins over a
        detector's mistake."""
        if objects is None or not getattr(self, "object_actions_", None):
            return scores
        if len(objects) != scores.shape[0]:
            raise RecognitionError(f"{len(objects)} objects for {scores.shape[0]} segments")
        out = scores.copy()
        for i, obj in enumerate(objects):
            allowed = self.object_actions_.get(obj) if obj is not None else None
            if allowed is not None:
                out[i, ~np.isin(self.classes_, allowed)] *= 1.0 + self.object_penalty
        return out

    def decision_scores(self, segments: Sequence[npt.ArrayLike],
                        objects: Sequence[str | None] | None = None) -> FloatArray:
        """(n_segments, n_classes) video-to-class distances (lower is better), with the object
        cue applied when ``objects`` is given."""
        self._check_fitted()
        search = self._search()
        out = np.empty((len(segments), self.classes_.size), np.float32)
        for i, seg in enumerate(segments):
            q = self._describe(seg, self.features_, i) @ self.projection_ - self.offset_
            out[i] = search.min_sq_dist(q).mean(axis=0)
        return self.apply_objects(out, objects)

    def scores_from_descriptors(self, descs: Sequence[FloatArray],
                                objects: Sequence[str | None] | None = None) -> FloatArray:
        """decision_scores() for precomputed ``describe()`` outputs."""
        self._check_fitted()
        search = self._search()
        scores = np.stack([search.min_sq_dist(d @ self.projection_ - self.offset_).mean(axis=0)
                           for d in descs]).astype(np.float32)
        return self.apply_objects(scores, objects)

    def predict(self, segments: Sequence[npt.ArrayLike],
                objects: Sequence[str | None] | None = None) -> npt.NDArray[np.str_]:
        self._check_fitted()
        return best_actions(self.classes_, self.decision_scores(segments, objects))[0]

    def predict_with_confidence(self, segments: Sequence[npt.ArrayLike],
                                objects: Sequence[str | None] | None = None
                                ) -> tuple[npt.NDArray[np.str_], FloatArray]:
        """Labels and confidence = (d2 − d1) / d2 in [0, 1], d1 ≤ d2 the two best action
        distances."""
        labels, scores = best_actions(self.classes_, self.decision_scores(segments, objects))
        return labels, margin_confidence(scores)

    # -- persistence (the file itself is edge_app.modelfile's) ----------------------------
    def to_state(self) -> RecogniserState:
        """What was learned, as the recogniser section of a model file."""
        self._check_fitted()
        params = self.get_params()
        params["features"] = self.features_.to_json()
        return RecogniserState(
            arrays={"projection": self.projection_, "offset": self.offset_,
                    "train": self.train_, "class_starts": self.class_starts_},
            params=params, joint_set=self.joint_set, classes=[str(c) for c in self.classes_],
            train_lengths=dict(self.train_lengths_),
            train_durations_s=dict(self.train_durations_s_),
            n_train_segments=self.n_train_segments_, n_background=self.n_background_,
            object_actions=dict(self.object_actions_))

    @classmethod
    def from_state(cls, state: RecogniserState, where: str = "model") -> NBNNClassifier:
        """A fitted recogniser from :meth:`to_state`'s output (``where`` names the file in
        errors); arrays that do not fit the features and joint set are an error."""
        params = dict(state.params)
        # FLANN was retired (issue 24): a file's FLANN settings go, its search is exact (the
        # same nearest neighbours or nearer ones)
        params.pop("flann_trees", None)
        params.pop("flann_checks", None)
        if params.get("search") == "flann":
            params["search"] = "exact"
        try:
            params["features"] = FeatureConfig.from_json(params["features"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFormatError(f"{where}: its feature options are unreadable ({exc}); "
                                   "rebuild the model with 'edge-app train'") from None
        unknown = sorted(set(params) - set(cls().get_params()))
        if unknown:
            raise ModelFormatError(f"{where}: unknown recogniser parameters {unknown}; it was "
                                   "written by a newer edge-app: upgrade, or rebuild it")
        model = cls(**params)
        model.features_ = model.features or FeatureConfig()
        model.classes_ = np.array(state.classes)
        model.projection_ = state.arrays["projection"]
        model.offset_ = state.arrays["offset"]
        model.train_ = state.arrays["train"]
        model.class_starts_ = state.arrays["class_starts"].astype(np.intp)
        model.train_lengths_ = dict(state.train_lengths)
        model.train_durations_s_ = dict(state.train_durations_s)
        model.n_train_segments_ = state.n_train_segments
        model.n_background_ = state.n_background
        model.object_actions_ = {k: list(v) for k, v in state.object_actions.items()}
        model._index = None
        model._check_dimensions(where)
        return model

    def _check_dimensions(self, where: str) -> None:
        n_joints = len(joint_names(self.joint_set))
        dim = sum(block_sizes(self.features_, n_joints))
        if self.projection_.ndim != 2 or self.projection_.shape[0] != dim:
            raise ModelFormatError(
                f"{where}: its projection has shape {self.projection_.shape}, but features "
                f"{'+'.join(self.features_.channels)} of joint set {self.joint_set!r} "
                f"({n_joints} joints) have {dim} dimensions; the file is damaged or was "
                "written by another program: retrain it with 'edge-app train'")


def _object_actions(objects: Sequence[str | None] | None, labels: Sequence[str]
                    ) -> dict[str, list[str]]:
    """Object → the actions seen with it in training (empty without object annotations)."""
    if objects is None:
        return {}
    if len(objects) != len(labels):
        raise RecognitionError(f"{len(objects)} objects for {len(labels)} labels")
    pairs: dict[str, set[str]] = {}
    for obj, lab in zip(objects, labels, strict=True):
        if obj is not None:
            pairs.setdefault(obj, set()).add(lab)
    return {o: sorted(v) for o, v in sorted(pairs.items())}


def best_actions(classes: npt.NDArray[np.str_], scores: FloatArray
                 ) -> tuple[npt.NDArray[np.str_], FloatArray]:
    """The lowest-cost real action of each row of (n, C) ``scores`` and the rows' (n, A) action
    columns: a class named "_…" (the spotter's ``_background``) is scored, never predicted."""
    act = np.array([i for i, c in enumerate(classes) if not str(c).startswith("_")], np.intp)
    picked = scores[:, act]
    return classes[act[np.argmin(picked, axis=1)]], picked


def margin_confidence(scores: FloatArray) -> FloatArray:
    """Relative margin between the best and second-best class distance, per row."""
    if scores.shape[1] < 2:
        return np.ones(scores.shape[0], np.float32)
    two = np.partition(scores, 1, axis=1)[:, :2]
    return ((two[:, 1] - two[:, 0]) / np.maximum(two[:, 1], 1e-12)).astype(np.float32)
