"""Evaluation protocols on a skeleton-dataset/1 folder: cross-subject, episodes, leave one
subject out, cross-view; cross-dataset over shared actions; action-set selection; accuracy and
confusion matrices."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.skeleton_dataset import SkeletonDataset
from edge_app.datasets.label_map import shared_action
from edge_app.errors import EdgeAppError
from edge_app.parallel import SERIAL, Engine
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.geometry import mirror

# MSR Action3D action sets (Li et al. 2010), labels as the importer names them.
ACTION_SETS: dict[str, tuple[str, ...]] = {
    "AS1": ("a02", "a03", "a05", "a06", "a10", "a13", "a18", "a20"),
    "AS2": ("a01", "a04", "a07", "a08", "a09", "a11", "a12", "a14"),
    "AS3": ("a06", "a14", "a15", "a16", "a17", "a18", "a19", "a20"),
}
PROTOCOLS = ("cross-subject", "episodes", "loso", "cross-view")
DEFAULT_TRAIN_VIEWS = "1,2"


@dataclass(frozen=True)
class Sample:
    """One labelled action: its joints (T, J, 3) and where it came from."""

    id: str
    label: str
    subject: str
    episode: str
    joints: npt.NDArray[np.float32] = field(repr=False)
    object: str | None = None  # the manipulated object ("none" for none), None when unknown
    fps: float | None = None  # the dataset's frame rate (Hz), None when unknown
    view: str = ""  # camera of a multi-view dataset; "" when the dataset has none


def load_samples(ds: SkeletonDataset) -> list[Sample]:
    """Every labelled sequence and labelled segment of a dataset, in file order."""
    info = {s.id: s for s in ds.sequences}
    spans: dict[str, list[tuple[int | None, int | None, str]]] = {}
    for o in ds.objects:
        spans.setdefault(o.id, []).append((o.start, o.end, o.object))

    def object_of(seq_id: str, start: int, end: int) -> str | None:
        """The annotated object overlapping most of [start, end]; "none" if the dataset has
        object annotations but none overlaps; None if it has none at all."""
        if not ds.objects:
            return None
        best, best_overlap = "none", 0
        for lo, hi, name in spans.get(seq_id, []):
            lo_, hi_ = start if lo is None else lo, end if hi is None else hi
            overlap = min(end, hi_) - max(start, lo_) + 1
            if overlap > best_overlap:
                best, best_overlap = name, overlap
        return best

    cache: dict[str, npt.NDArray[np.float32]] = {}
    out = []
    for seg in ds.labelled_segments():
        if seg.id not in cache:
            cache[seg.id] = ds.joints(seg.id)
        seq = info[seg.id]
        name = seg.id if seq.label else f"{seg.id}:{seg.start}-{seg.end}"
        out.append(Sample(name, seg.label, seq.subject, seq.episode,
                          cache[seg.id][seg.start:seg.end + 1],
                          object_of(seg.id, seg.start, seg.end), float(ds.fps), seq.view))
    if ds.infinite:
        ids = sorted(ds.infinite)
        warnings.warn(f"{ds.root}: {sum(ds.infinite.values())} joint coordinates in "
                      f"{len(ids)} sequences are ±inf, read as missing (NaN): "
                      f"{', '.join(ids[:5])}{', ...' if len(ids) > 5 else ''}", stacklevel=2)
    return out


def select_classes(samples: Sequence[Sample], classes: str) -> tuple[str, list[Sample]]:
    """``AS1``/``AS2``/``AS3``/``ALL`` or a comma list of labels; unknown labels are an error."""
    present = sorted({s.label for s in samples})
    if classes.upper() == "ALL":
        return "ALL", list(samples)
    if classes.upper() in ACTION_SETS:
        wanted: tuple[str, ...] = ACTION_SETS[classes.upper()]
        name = classes.upper()
    else:
        wanted = tuple(c.strip() for c in classes.split(",") if c.strip())
        name = classes
    missing = [c for c in wanted if c not in present]
    if missing:
        raise RecognitionError(f"--classes {classes}: labels {missing} are not in the dataset "
                         f"(it has {', '.join(present[:12])}{'...' if len(present) > 12 else ''})")
    keep = set(wanted)
    return name, [s for s in samples if s.label in keep]


def parse_ids(text: str | None) -> set[str] | None:
    """A comma list of subject/episode/view ids without zero padding (None: none given)."""
    return None if text is None else {norm_id(t.strip()) for t in text.split(",") if t.strip()}


def norm_id(value: str) -> str:
    """An id without zero padding ('07' -> '7')."""
    return value.lstrip("0") or "0"


def splits(samples: Sequence[Sample], protocol: str, train_subjects: str | None = None,
           train_episodes: str | None = None, train_views: str | None = None
           ) -> list[tuple[list[int], list[int]]]:
    """Train/test index lists: one split, or one per held-out subject for ``loso``.
    ``cross-view``: the views in ``train_views`` (default 1,2) train, every other view tests."""
    if protocol not in PROTOCOLS:
        raise RecognitionError(f"--protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}")
    idx = range(len(samples))
    if protocol == "cross-view":
        train = _view_split(samples, train_views)
    elif protocol == "cross-subject":
        subs = parse_ids(train_subjects)
        if subs is None:
            try:
                subs = {norm_id(s.subject) for s in samples if int(s.subject) % 2 == 1}
            except ValueError:
                raise RecognitionError("subjects are not numbers; give --train-subjects") from None
        train = [i for i in idx if norm_id(samples[i].subject) in subs]
    elif protocol == "episodes":
        eps = parse_ids(train_episodes or "1")
        assert eps is not None
        train = [i for i in idx if norm_id(samples[i].episode) in eps]
    else:
        subjects = sorted({s.subject for s in samples}, key=lambda x: (len(x), x))
        if len(subjects) < 2:
            raise RecognitionError("leave-one-subject-out needs at least 2 subjects")
        return [([i for i in idx if samples[i].subject != s],
                 [i for i in idx if samples[i].subject == s]) for s in subjects]
    test = [i for i in idx if i not in set(train)]
    if not train or not test:
        raise RecognitionError(f"protocol {protocol} leaves {len(train)} training and {len(test)} "
                         "test samples; check --train-subjects / --train-episodes / "
                         "--train-views")
    return [(train, test)]


def _view_split(samples: Sequence[Sample], train_views: str | None) -> list[int]:
    """Indices of the samples filmed by a training view; refuses samples without a view."""
    unviewed = sum(1 for s in samples if not s.view)
    if unviewed:
        raise RecognitionError(
            f"--protocol cross-view: {unviewed} of {len(samples)} samples have no "
            "view (sequences.csv has no view column); use a multi-view dataset "
            "(edge-app dataset import --format nw-ucla) or --protocol cross-subject")
    views = parse_ids(train_views or DEFAULT_TRAIN_VIEWS)
    assert views is not None
    present = sorted({norm_id(s.view) for s in samples}, key=lambda v: (len(v), v))
    unknown = sorted(views - set(present))
    if unknown:
        raise RecognitionError(f"--train-views {train_views or DEFAULT_TRAIN_VIEWS}: view(s) "
                         f"{', '.join(unknown)} are not in the dataset (its views: "
                         f"{', '.join(present)})")
    return [i for i, s in enumerate(samples) if norm_id(s.view) in views]


@dataclass(frozen=True)
class SharedClasses:
    """What a cross-dataset evaluation used: the shared action names, and per dataset the
    labels that were mapped to them ({dataset: {label: shared action}})."""

    classes: tuple[str, ...]
    label_maps: Mapping[str, Mapping[str, str]]

    def to_json(self) -> dict[str, Any]:
        return {"shared_classes": list(self.classes),
                "label_map": {d: dict(m) for d, m in self.label_maps.items()}}


def cross_dataset(train: Sequence[tuple[str, Sequence[Sample]]],
                  test: tuple[str, Sequence[Sample]]
                  ) -> tuple[list[Sample], list[tuple[list[int], list[int]]], SharedClasses]:
    """Samples relabelled with shared action names (``edge_app.datasets.label_map``), kept when
    their action is both in some training dataset and in the test dataset; training samples
    first. ``train``/``test``: (dataset name, samples). Returns the samples, one fold, and what
    was shared."""
    def mapped(name: str, samples: Sequence[Sample]) -> list[tuple[str, Sample]]:
        return [(name, s) for s in samples if shared_action(name, s.label) is not None]

    train_m = [pair for name, samples in train for pair in mapped(name, samples)]
    test_m = mapped(*test)
    have_train = {shared_action(n, s.label) for n, s in train_m}
    have_test = {shared_action(n, s.label) for n, s in test_m}
    classes = tuple(sorted(c for c in have_train & have_test if c is not None))
    if not classes:
        names = ", ".join(name for name, _ in train)
        raise RecognitionError(f"{names} and {test[0]} share no action after the label map "
                         f"(training: {', '.join(sorted(map(str, have_train))) or 'none'}; "
                         f"test: {', '.join(sorted(map(str, have_test))) or 'none'}); see "
                         "edge_app/datasets/label_map.py, or evaluate each with --protocol")
    keep = set(classes)
    out: list[Sample] = []
    maps: dict[str, dict[str, str]] = {}
    n_train = 0
    for part, pairs in ((0, train_m), (1, test_m)):
        for name, s in pairs:
            shared = shared_action(name, s.label)
            if shared in keep:
                assert shared is not None
                maps.setdefault(name, {})[s.label] = shared
                out.append(replace(s, label=shared))
                n_train += part == 0
    sorted_maps = {d: dict(sorted(m.items())) for d, m in maps.items()}
    fold = (list(range(n_train)), list(range(n_train, len(out))))
    return out, [fold], SharedClasses(classes, sorted_maps)


# --variant auto: a fold's training samples → (variant name, model factory, selection details);
# called as choose(train), or choose(train, engine) to spread its own work over a cluster
Choose = Callable[..., tuple[str, Callable[[], Any], dict[str, Any]]]


@dataclass
class Result:
    classes: str
    variant: str
    accuracy: float
    n_train: int
    n_test: int
    labels: list[str]
    confusion: list[list[int]]
    predictions: list[tuple[str, str, str]] = field(default_factory=list)  # id, true, predicted
    folds: list[dict[str, Any]] = field(default_factory=list)  # test subjects, variant used

    def to_json(self) -> dict[str, Any]:
        """``chosen_variant``: the variant used (what ``auto`` chose), one name for a one-split
        protocol, a list in fold order with several folds; ``folds`` adds the details."""
        chosen = [f["chosen_variant"] for f in self.folds]
        return {"classes": self.classes, "variant": self.variant, "accuracy": self.accuracy,
                "n_train": self.n_train, "n_test": self.n_test, "labels": self.labels,
                "confusion": self.confusion,
                "chosen_variant": chosen[0] if len(chosen) == 1 else chosen,
                "folds": self.folds}


def confusion_matrix(true: Sequence[str], pred: Sequence[str], labels: Sequence[str]
                     ) -> list[list[int]]:
    pos = {lab: i for i, lab in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), dtype=int)
    for t, p in zip(true, pred, strict=True):
        m[pos[t], pos[p]] += 1
    return m.tolist()


Progress = Callable[[int, int], None]
"""``progress(more_total, done)``: ``more_total`` sequences of work announced, ``done`` finished
(a terminal bar grows its total and advances; see ``edge-app evaluate``)."""


def describe_all(samples: Sequence[Sample], model: Any,
                 cache: dict[str, npt.NDArray[np.float32]] | None = None,
                 mirrored: bool = False,
                 progress: Progress | None = None) -> list[npt.NDArray[np.float32]]:
    """Descriptors of every sample under ``model``'s features (they do not depend on the split);
    ``cache`` (sample id → descriptors) is filled and reused; ``mirrored``: of the samples'
    left/right mirror images (cached as ``id#mirrored``). A sample that cannot be described (too
    few tracked frames, a joint lost throughout) is an error naming its sequence. ``progress``
    hears of each sequence described (cached ones are no work)."""
    cache = {} if cache is None else cache
    out = []
    if progress:
        progress(sum((f"{s.id}#mirrored" if mirrored else s.id) not in cache for s in samples),
                 0)
    for s in samples:
        key = f"{s.id}#mirrored" if mirrored else s.id
        if key not in cache:
            if progress:
                progress(0, 1)
            try:
                cache[key] = model.describe(mirror(s.joints, model.joint_set) if mirrored
                                            else s.joints)
            except EdgeAppError as exc:
                why = str(exc).removeprefix("segment 0: ")  # describe()'s own index, always 0
                raise type(exc)(f"sequence {s.id} ({s.label}): {why}; remove its row from "
                                "the dataset's sequences.csv or segments.csv") from None
        out.append(cache[key])
    return out


def parse_object_cue(cue: str) -> tuple[str, float]:
    """``none`` | ``oracle`` | ``noisy:P`` → (mode, P)."""
    if cue in ("none", "oracle"):
        return cue, 0.0
    if cue.startswith("noisy:"):
        try:
            p = float(cue.split(":", 1)[1])
        except ValueError:
            p = -1.0
        if 0.0 <= p <= 1.0:
            return "noisy", p
    raise RecognitionError(f"--object-cue {cue!r}; allowed: none, oracle, noisy:P with P in [0, 1]")


def cue_objects(samples: Sequence[Sample], cue: str, seed: int = 0) -> list[str | None] | None:
    """Test-time objects: none (no cue), the annotation (oracle), or the annotation replaced
    with probability P by a wrong object or by "none" (a detector's confusions and misses)."""
    mode, p = parse_object_cue(cue)
    if mode == "none":
        return None
    truth = [s.object for s in samples]
    if mode == "oracle":
        return truth
    vocab = sorted({o for o in truth if o is not None} | {"none"})
    rng = np.random.default_rng(seed)
    out: list[str | None] = []
    for obj in truth:
        if obj is not None and rng.random() < p:
            wrong = [v for v in vocab if v != obj]
            out.append(str(rng.choice(wrong)) if wrong else obj)
        else:
            out.append(obj)
    return out


def _predict(model: Any, test: Sequence[Sample], descs: Sequence[npt.NDArray[np.float32]],
             object_cue: str, seed: int, progress: Progress | None) -> list[str]:
    """The predicted labels of the test samples, told the objects of ``object_cue``."""
    objects = cue_objects(test, object_cue, seed=seed)
    if progress:
        progress(len(test), 0)
    parts = []
    for k in range(0, len(test), 32):  # rows are independent: chunks for progress
        parts.append(model.scores_from_descriptors(
            descs[k:k + 32], None if objects is None else objects[k:k + 32]))
        if progress:
            progress(0, len(descs[k:k + 32]))
    scores = np.concatenate(parts)
    return [str(x) for x in model.classes_[np.argmin(scores, axis=1)]]


def _warn_unseen(unseen: Sequence[str]) -> None:
    """Test labels the fold's model never saw count as errors (it cannot predict them), not
    silently dropped: say so."""
    if unseen:
        warnings.warn(f"test labels {sorted(unseen)} have no training sample in this split; "
                      "their samples count as misclassified", stacklevel=3)


Fold = tuple[list[int], list[int]]


@dataclass(frozen=True)
class _Folds:
    """What every fold task of ``run_protocol`` reads (on a cluster: sent once to each worker):
    the samples, the descriptors of every variant used (computed once, before the tasks), and
    the factories of those variants."""

    samples: Sequence[Sample]
    caches: Mapping[str, Mapping[str, npt.NDArray[np.float32]]]  # variant → sample id → rows
    factories: Mapping[str, Callable[[], Any]]
    object_cue: str
    progress: Progress | None  # serial only: a callback does not travel to a worker


def _choose_fold(shared: tuple[Choose, Sequence[Sample]], train: list[int]
                 ) -> tuple[str, Callable[[], Any], dict[str, Any]]:
    """One fold's ``--variant auto`` choice (a task: the indices of its training samples)."""
    choose, samples = shared
    return choose([samples[i] for i in train])


def _fit_and_test(shared: _Folds, task: tuple[str, Fold, int]
                  ) -> tuple[list[str], list[str]]:
    """One fold: fit the variant on its training samples (from the shared descriptors), then
    predict its test samples; → (predicted labels, test labels the model never saw). ``seed``:
    the object cue's, the number of predictions of the folds before (as one loop would)."""
    name, (train, test), seed = task
    samples = shared.samples
    model = shared.factories[name]()
    cache = shared.caches[name]
    annotated = any(s.object is not None for s in samples)
    objects = [samples[i].object for i in train] if annotated else None
    labels = [samples[i].label for i in train]
    if getattr(model, "augment_views", 0):  # its re-viewed copies drawn and described by fit
        model.fit([samples[i].joints for i in train], labels, objects=objects)
    else:
        model.fit_descriptors(
            [cache[samples[i].id] for i in train], labels,
            lengths=[samples[i].joints.shape[0] for i in train], objects=objects,
            mirrored=[cache[f"{samples[i].id}#mirrored"] for i in train]
            if getattr(model, "mirror", False) else None)
    unseen = sorted({samples[i].label for i in test} - set(model.classes_.tolist()))
    if not test:
        return [], unseen
    return _predict(model, [samples[i] for i in test], [cache[samples[i].id] for i in test],
                    shared.object_cue, seed, shared.progress), unseen


def _choices(samples: Sequence[Sample], folds: list[Fold], make_model: Callable[[], Any] | None,
             variant: str, choose: Choose | None, engine: Engine
             ) -> list[tuple[str, Callable[[], Any], dict[str, Any]]]:
    """(variant, model factory, details) of every fold: ``make_model``'s, or ``choose``'s from
    the fold's training samples alone. Several folds: one task each (their selections run in
    the task); one fold: its selection spreads its own cells over ``engine``."""
    if choose is None:
        assert make_model is not None
        return [(variant, make_model, {}) for _ in folds]
    if len(folds) == 1 and engine.distributed:
        return [choose([samples[i] for i in folds[0][0]], engine)]
    return engine.map(_choose_fold, [train for train, _ in folds], (choose, samples),
                      label="auto: fold selections")


def run_protocol(samples: Sequence[Sample], folds: list[Fold],
                 make_model: Callable[[], Any] | None, classes: str, variant: str,
                 on_fold: Callable[[], None] | None = None,
                 cache: dict[str, npt.NDArray[np.float32]] | None = None,
                 object_cue: str = "none", choose: Choose | None = None,
                 progress: Progress | None = None, engine: Engine = SERIAL) -> Result:
    """Fit a new model per fold and pool the test predictions of all folds. Models learn
    object-action pairs from the training annotations; ``object_cue`` sets what they are told
    at test time (see ``cue_objects``). A model with ``mirror`` also trains on the mirror
    images. ``choose`` (``--variant auto``) picks each fold's variant from that fold's training
    samples alone, instead of ``make_model``. ``on_fold`` hears of each fold done,
    ``progress`` of each sequence described and each test sequence classified. The folds'
    choices, then their fits and tests, are tasks of ``engine``; the descriptors of every
    variant used are computed once, here, between the two."""
    parse_object_cue(object_cue)
    cache = {} if cache is None else cache
    if choose is None:
        if make_model is None:
            raise RecognitionError("run_protocol needs make_model or choose")
        describe_all(samples, make_model(), cache, progress=progress)  # bad data fails early
    chosen = _choices(samples, folds, make_model, variant, choose, engine)
    caches: dict[str, dict[str, npt.NDArray[np.float32]]] = {}
    for (train, _), (name, factory, _) in zip(folds, chosen, strict=True):
        vcache = caches.setdefault(name, {} if choose else cache)
        model = factory()
        describe_all(samples, model, vcache, progress=progress)
        if getattr(model, "mirror", False):
            describe_all([samples[i] for i in train], model, vcache, True, progress=progress)
    seeds = np.cumsum([0] + [len(test) for _, test in folds])[:-1]
    shared = _Folds(samples, caches, {name: f for name, f, _ in chosen}, object_cue,
                    None if engine.distributed else progress)
    tasks = [(name, fold, int(seed)) for (name, _, _), fold, seed in zip(chosen, folds, seeds,
                                                                         strict=True)]
    out = engine.map(_fit_and_test, tasks, shared, label=f"{classes} {variant}: folds")
    true: list[str] = []
    pred: list[str] = []
    ids: list[str] = []
    fold_info: list[dict[str, Any]] = []
    for (_, test), (name, _, info), (got, unseen) in zip(folds, chosen, out, strict=True):
        fold_info.append({"test_subjects": sorted({samples[i].subject for i in test}),
                          "chosen_variant": name, **info})
        _warn_unseen(unseen)
        pred.extend(got)
        true.extend(samples[i].label for i in test)
        ids.extend(samples[i].id for i in test)
        if on_fold:
            on_fold()
    labels = sorted({s.label for s in samples})
    acc = float(np.mean(np.array(true) == np.array(pred))) if true else float("nan")
    n_train = sum(len(train) for train, _ in folds)
    return Result(classes, variant, acc, n_train // max(1, len(folds)), len(true), labels,
                  confusion_matrix(true, pred, labels), list(zip(ids, true, pred, strict=True)),
                  fold_info)
