"""``--variant auto``: the variant chosen for a training set by leave-one-subject-out inside that
training set's subjects only (every fold of an evaluation chooses again, from its own training
subjects; the test subjects are never passed here).

The candidates (``GRID``, 28) cross the channel sets of the paper (eigenjoints, nf, td, co,
nf+td+co and its fcc weights 0.5 and 2) with mirrored training on/off and the body frame on/off,
at 20 frames per segment; the winner is then also tried at 15 and 30 frames (``FRAMES``). The
highest pooled inner accuracy wins; ties go to the earlier (simpler) candidate.

Speed. Every channel is linear in four frames of the prepared skeleton — the initial, previous,
current and next one — plus the travelled distance: a descriptor row is x = A w with w those
raw rows (K = 4·J·3 + J values) and A a fixed (D, K) matrix per channel set (``channel_map``,
checked against ``describe`` on the data). Block normalisation and PCA of x then follow from the
(K, K) covariance of w, which each inner fold gets by subtracting its held-out subject's sums;
the projection x ↦ PCA is a (K, k) matrix. Nothing of size D is formed per fold, the prepared
skeletons are computed once per frame option (and once mirrored), and each fold's cost is its
NBNN search. The result is the model ``NBNNClassifier`` would fit (exact PCA instead of the
randomized one, which matches it on these spectra; ``tests/test_selection.py`` compares them);
the block scales are ``transform.block_scale``, the rule of the classifier's ``BlockPCA``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cache, partial
from typing import Any

import numpy as np
import numpy.typing as npt
from threadpoolctl import threadpool_limits

from drivers.joints import joint_names
from edge_app.errors import EdgeAppError
from edge_app.parallel import SERIAL, Engine
from edge_app.recognition import eigenjoints as ej
from edge_app.recognition.descriptor import FeatureConfig, block_sizes, describe_prepared, prepare
from edge_app.recognition.ensemble import Recogniser, ensemble_name, make_recogniser
from edge_app.recognition.errors import RecognitionError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.geometry import mirror
from edge_app.recognition.search import ExactSearch
from edge_app.recognition.transform import block_scale
from edge_app.recognition.variants import CLASSIFIER, parse_variant

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

CHANNEL_SETS = ("eigenjoints", "nf", "td", "co", "nf+td+co", "nf+td+co/fcc0.5", "nf+td+co/fcc2")
TOGGLES = ("", "/mirror", "/body", "/body/mirror")
FRAMES = (15, 30)  # tried on the winner at the default 20 frames
ENSEMBLE_SIZES = (1, 2, 3, 5, 8)  # the top-k ensembles tried (k = 1: the winner alone)
DEFAULT = "eigenjoints"  # used when a training set has one subject (no inner folds)

# The grid, simplest first (ties go to the earlier candidate): every channel set with and without
# mirrored training and the body frame, at 20 frames per segment.
GRID: tuple[str, ...] = tuple(c + t for t in TOGGLES for c in CHANNEL_SETS)


def with_frames(name: str, n_frames: int) -> str:
    """The candidate ``name`` at ``n_frames`` frames per segment (modifiers in grid order)."""
    base, *mods = name.split("/")
    extra = [m for m in mods if m not in ("body", "mirror")]
    tail = [m for m in mods if m in ("body", "mirror")]
    return "/".join([base, *extra, f"n{n_frames}", *tail])


@dataclass(frozen=True)
class Selection:
    """What ``auto`` chose for one training set, and why."""

    variant: str
    inner_accuracy: float
    scores: dict[str, float]  # candidate → pooled inner leave-one-subject-out accuracy
    subjects: tuple[str, ...]  # the training set's subjects (or views): the inner folds
    n_samples: int
    seconds: float
    note: str = ""
    hold_out: str = "subject"  # what an inner fold holds out: "subject", or "view" (cross-view)
    members: tuple[str, ...] = ()  # the top-k ensemble chosen (``variant`` first; one: alone)
    ensemble_scores: dict[str, float] = field(default_factory=dict)  # k → inner accuracy

    def to_json(self) -> dict[str, Any]:
        return {"chosen_variant": self.variant, "inner_accuracy": self.inner_accuracy,
                "inner_scores": self.scores, "inner_subjects": list(self.subjects),
                "inner_hold_out": self.hold_out, "n_samples": self.n_samples,
                "seconds": round(self.seconds, 2), "note": self.note,
                "members": list(self.members or (self.variant,)),
                "ensemble_inner_scores": self.ensemble_scores}


# -- the linear structure of the descriptor -------------------------------------------------
_PARTS = 4  # initial, previous, current, next frame


def _prep_key(cfg: FeatureConfig) -> FeatureConfig:
    """The options ``prepare`` and the travelled distance use (channels and weights do not
    change the prepared skeleton)."""
    return replace(cfg, channels=("fcc",), co=False, weights={})


def channel_map(cfg: FeatureConfig, n_joints: int) -> F64:
    """A (D, K): a descriptor row of ``describe_prepared`` is A @ w, with w = [initial, previous,
    current, next frame (J·3 each), travelled distance (J)] of that row (``raw_rows``)."""
    return _channel_map(cfg.channels, cfg.co, n_joints)


@cache
def _channel_map(channels: tuple[str, ...], co: bool, n_joints: int) -> F64:
    cfg = FeatureConfig(channels=channels, co=co)
    lin = [c for c in cfg.channels if c != "td"]
    k_lin = _PARTS * n_joints * 3
    sizes = dict(zip(cfg.channels, block_sizes(cfg, n_joints), strict=True))
    blocks: dict[str, F64] = {}
    if lin:
        basis = np.eye(k_lin, dtype=np.float32).reshape(k_lin, _PARTS, n_joints, 3)
        sub = replace(cfg, channels=tuple(lin))
        # Row 2 of a 4-frame segment sees frame 0 as initial, 1 as previous and 3 as next.
        cols = np.stack([describe_prepared(b, sub)[2] for b in basis], axis=1).astype(np.float64)
        lo = 0
        for c in lin:
            block = np.zeros((sizes[c], k_lin + n_joints))
            block[:, :k_lin] = cols[lo:lo + sizes[c]]
            blocks[c] = block
            lo += sizes[c]
    if "td" in cfg.channels:
        blocks["td"] = np.concatenate([np.zeros((n_joints, k_lin)), np.eye(n_joints)], axis=1)
    out = np.concatenate([blocks[c] for c in cfg.channels])
    out.setflags(write=False)
    return out


def raw_rows(p: F32, td_relative: bool) -> F32:
    """(T, K) rows w of a prepared segment p (T, J, 3) for ``channel_map``."""
    t = p.shape[0]
    prev = np.concatenate([p[:1], p[:-1]])
    nxt = np.concatenate([p[1:], p[-1:]])
    init = np.broadcast_to(p[:1], p.shape)
    flat = [a.reshape(t, -1) for a in (init, prev, p, nxt)]
    return np.concatenate([*flat, ej.td(p, td_relative)], axis=1).astype(np.float32)


@dataclass
class _Rows:
    """Raw rows of every sample under one prepare option, with per-subject sums."""

    w: F32  # (N_rows, K)
    starts: npt.NDArray[np.intp]  # first row of each sample
    counts: npt.NDArray[np.intp]
    stats: dict[str, tuple[float, F64, F64]]  # inner fold (subject or view) → (n, Σw, Σwwᵀ)


def _rows(samples: Sequence[Sample], joint_set: str, cfg: FeatureConfig, flip: bool,
          hold_out: str) -> _Rows:
    """The rows of every sample, with the sums of each inner fold's (``hold_out``'s) rows."""
    ws = []
    for s in samples:
        joints = mirror(s.joints, joint_set) if flip else s.joints
        try:
            ws.append(raw_rows(prepare(joints, joint_set, cfg), cfg.td_relative))
        except EdgeAppError as exc:
            raise type(exc)(f"sample {s.id}: {exc}") from None
    counts = np.array([len(w) for w in ws], np.intp)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    w = np.concatenate(ws)
    stats: dict[str, tuple[float, F64, F64]] = {}
    for subj in sorted({getattr(s, hold_out) for s in samples}):
        rows = np.concatenate([np.arange(starts[i], starts[i] + counts[i])
                               for i, s in enumerate(samples) if getattr(s, hold_out) == subj])
        ww = w[rows].astype(np.float64)
        stats[subj] = (float(len(rows)), ww.sum(axis=0), ww.T @ ww)
    return _Rows(w, starts, counts, stats)


def block_grams(cfg: FeatureConfig, n_joints: int) -> list[tuple[float, F64]]:
    """(weight, A_bᵀ A_b (K, K)) of each channel block b."""
    return _block_grams(cfg.channels, cfg.co, tuple(sorted(cfg.weights.items())), n_joints)


@cache
def _block_grams(channels: tuple[str, ...], co: bool, weights: tuple[tuple[str, float], ...],
                 n_joints: int) -> list[tuple[float, F64]]:
    cfg = FeatureConfig(channels=channels, co=co, weights=dict(weights))
    a = channel_map(cfg, n_joints)
    out = []
    lo = 0
    for c, size in zip(cfg.channels, block_sizes(cfg, n_joints), strict=True):
        ab = a[lo:lo + size]
        out.append((cfg.weights.get(c, 1.0), ab.T @ ab))
        lo += size
    return out


def _factor(n: float, s1: F64, s2: F64) -> tuple[F64, F64, float]:
    """(mean (K,), L (K, K) with cov = L Lᵀ, n) of rows with these sums."""
    mean = s1 / n
    cov = s2 / n - np.outer(mean, mean)
    with threadpool_limits(1):
        lam, v = np.linalg.eigh((cov + cov.T) * 0.5)
    return mean, v * np.sqrt(np.clip(lam, 0.0, None)), n


def _projection(lroot: F64, n: float, grams: Sequence[tuple[float, F64]], d: int,
                n_components: int) -> F64:
    """P (K, k): y = (w − mean) @ P is the block-normalised PCA projection of D-dimensional
    descriptors x = A w whose training rows w have covariance L Lᵀ.

    Block b's total variance is trace(A_b Σ A_bᵀ); with S the block scales, z = S A w has
    covariance C Cᵀ, C = S A L, whose left singular vectors are the principal axes; with
    G = Aᵀ S² A they come from the eigenvectors Q of Cᵀ C = Lᵀ G L, and y = Σ⁻¹ Qᵀ Lᵀ G w."""
    cov = lroot @ lroot.T
    g = np.zeros_like(cov)
    for weight, gb in grams:
        scale = block_scale(float(np.sum(gb * cov)), weight)  # as BlockPCA scales block b
        g += (scale * scale) * gb
    if n_components == 0 or n_components >= d:  # no PCA: distances of the normalised x
        ev, vec = np.linalg.eigh((g + g.T) * 0.5)
        return vec * np.sqrt(np.clip(ev, 0.0, None))
    gl = g @ lroot
    h = lroot.T @ gl
    sig2, q = np.linalg.eigh((h + h.T) * 0.5)
    sig2, q = sig2[::-1], q[:, ::-1]
    keep = min(n_components, int(n), int(np.sum(sig2 > sig2[0] * 1e-10)))
    return gl @ q[:, :keep] / np.sqrt(sig2[:keep])


def _sum_stats(parts: Sequence[tuple[float, F64, F64]]) -> tuple[float, F64, F64]:
    n = sum(p[0] for p in parts)
    s1 = np.sum([p[1] for p in parts], axis=0)
    s2 = np.sum([p[2] for p in parts], axis=0)
    return n, s1, s2


# -- selection ------------------------------------------------------------------------------
@dataclass
class _Group:
    """The rows of one prepare option (original and, when needed, mirrored) with what every
    fold reuses: row labels and subjects, per-fold covariance factors."""

    orig: _Rows
    flipped: _Rows | None
    row_label: npt.NDArray[np.intp]  # class index of each original row
    row_subj: npt.NDArray[np.intp]
    factors: dict[tuple[bool, int], tuple[F64, F64, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class _Cells:
    """What every (candidate, inner fold) cell reads: the prepared rows of each prepare option
    with their fold factors, computed once (and on a cluster sent once to every worker)."""

    groups: dict[str, _Group]  # repr(_prep_key(cfg)) → its rows
    label_code: npt.NDArray[np.intp]  # class index of each sample
    subj_code: npt.NDArray[np.intp]  # inner fold (held-out subject or view) of each sample
    n_joints: int
    n_components: int


def inner_costs(samples: Sequence[Sample], joint_set: str, candidates: Sequence[str],
                n_components: int = 128,
                progress: Callable[[str], None] | None = None,
                hold_out: str = "subject", engine: Engine = SERIAL
                ) -> tuple[dict[str, F64], npt.NDArray[np.intp]]:
    """Each candidate's (n_samples, n_classes) normalised class costs of every sample (each
    row divided by its mean over the classes its inner fold trains; +inf for the others), each
    sample tested by a model fitted on the other subjects' (views') samples; and the samples'
    class indices (sorted labels). Each (candidate, inner fold) cell is one task of
    ``engine``; the prepared rows are computed once, before them."""
    _check_hold_out(hold_out)
    subjects = sorted({getattr(s, hold_out) for s in samples}, key=lambda x: (len(x), x))
    if len(subjects) < 2:
        raise RecognitionError(
            f"inner leave-one-{hold_out}-out needs 2 {hold_out}s; these samples have "
            f"{len(subjects)}")
    classes = sorted({s.label for s in samples})
    label_code = np.array([classes.index(s.label) for s in samples], np.intp)
    subj_code = np.array([subjects.index(getattr(s, hold_out)) for s in samples], np.intp)
    shared = _Cells(_groups(samples, joint_set, candidates, subjects, label_code, subj_code,
                            hold_out),
                    label_code, subj_code, len(joint_names(joint_set)), n_components)
    cells = [(name, h) for name in candidates for h in range(len(subjects))]
    got = engine.map(_cell, cells, shared, label="auto: candidate × inner fold")
    costs = {name: np.full((len(samples), len(classes)), np.inf) for name in candidates}
    for (name, h), c in zip(cells, got, strict=True):
        costs[name][subj_code == h] = c
    if progress:
        for name in candidates:
            progress(f"{name}: inner LOSO {100 * cost_accuracy(costs[name], label_code):.1f}%")
    return costs, label_code


def cost_accuracy(costs: F64, label_code: npt.NDArray[np.intp]) -> float:
    """Share of rows whose lowest cost is their class's."""
    return float(np.mean(np.argmin(costs, axis=1) == label_code))


def _groups(samples: Sequence[Sample], joint_set: str, candidates: Sequence[str],
            subjects: Sequence[str], label_code: npt.NDArray[np.intp],
            subj_code: npt.NDArray[np.intp], hold_out: str) -> dict[str, _Group]:
    """The prepared rows of every prepare option the candidates use (mirrored too where a
    candidate trains on mirror images), and the covariance factor of every inner fold."""
    groups: dict[str, _Group] = {}
    for name in candidates:
        var = parse_variant(name)
        prep = _prep_key(var.features)
        group = groups.get(repr(prep))
        if group is None:
            orig = _rows(samples, joint_set, prep, False, hold_out)
            group = _Group(orig, None, np.repeat(label_code, orig.counts),
                           np.repeat(subj_code, orig.counts))
            groups[repr(prep)] = group
            _check_map(samples[0], joint_set, prep, orig)
        if var.mirror and group.flipped is None:
            group.flipped = _rows(samples, joint_set, prep, True, hold_out)
        sources = _sources(group, var.mirror)
        for h in range(len(subjects)):
            if (var.mirror, h) not in group.factors:
                group.factors[(var.mirror, h)] = _factor(*_sum_stats(
                    [src.stats[x] for src in sources for x in subjects if x != subjects[h]]))
    return groups


def _sources(group: _Group, mirrored: bool) -> list[_Rows]:
    """The training rows of a candidate: the originals, and their mirror images with mirror."""
    return [group.orig] if group.flipped is None or not mirrored else [group.orig, group.flipped]


def _check_hold_out(hold_out: str) -> None:
    if hold_out not in ("subject", "view"):
        raise RecognitionError(f"inner folds by {hold_out!r}; use 'subject' or 'view'")


def _check_map(sample: Sample, joint_set: str, prep: FeatureConfig, rows: _Rows) -> None:
    """The linear map against the real descriptor, on real data (every channel at once)."""
    full = replace(prep, channels=("fcc", "fcp", "fci", "fcn", "td"))
    n_joints = len(joint_names(joint_set))
    for co in (False, True):
        cfg = replace(full, co=co)
        want = describe_prepared(prepare(sample.joints, joint_set, prep), cfg)
        got = rows.w[:rows.counts[0]] @ channel_map(cfg, n_joints).T
        if not np.allclose(got, want, atol=1e-4 * max(1.0, float(np.abs(want).max()))):
            raise AssertionError(f"selection.channel_map disagrees with describe ({cfg})")


def _cell(shared: _Cells, cell: tuple[str, int]) -> F64:
    """One (candidate, inner fold h) cell: the normalised class costs (n_h, n_classes) of fold
    h's samples, each tested on its original rows by NBNN against the other folds' rows (and
    their mirror images), projected as fitted on them; classes the fold lacks cost +inf."""
    name, h = cell
    var = parse_variant(name)
    cfg = var.features
    group = shared.groups[repr(_prep_key(cfg))]
    orig = group.orig
    sources = _sources(group, var.mirror)
    grams = block_grams(cfg, shared.n_joints)
    d = channel_map(cfg, shared.n_joints).shape[0]
    w = np.concatenate([src.w for src in sources])
    row_label = np.tile(group.row_label, len(sources))
    row_subj = np.tile(group.row_subj, len(sources))
    order = np.argsort(row_label, kind="stable")
    mean, lroot, n = group.factors[(var.mirror, h)]
    with threadpool_limits(1):  # (K, K) LAPACK: threads only thrash at this size
        proj = _projection(lroot, n, grams, d, shared.n_components)
    p32 = proj.astype(np.float32)
    offset = (mean @ proj).astype(np.float32)
    train_rows = order[row_subj[order] != h]
    present, starts = np.unique(row_label[train_rows], return_index=True)
    train = w[train_rows] @ p32 - offset
    test_samples = np.flatnonzero(shared.subj_code == h)
    test_rows = np.flatnonzero(group.row_subj == h)  # original rows only, in sample order
    dist = ExactSearch(train, starts.astype(np.intp)).min_sq_dist(orig.w[test_rows] @ p32
                                                                  - offset)
    counts = orig.counts[test_samples]
    seg = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
    per_seg = np.add.reduceat(dist, seg, axis=0).astype(np.float64) / counts[:, None]
    out = np.full((len(test_samples), int(shared.label_code.max()) + 1), np.inf)
    out[:, present] = per_seg / np.maximum(per_seg.mean(axis=1, keepdims=True), 1e-12)
    return out


def select_variant(samples: Sequence[Sample], joint_set: str,
                   candidates: Sequence[str] = GRID, frames: Sequence[int] = FRAMES,
                   n_components: int | None = None,
                   progress: Callable[[str], None] | None = None,
                   hold_out: str = "subject", engine: Engine = SERIAL,
                   sizes: Sequence[int] = ENSEMBLE_SIZES) -> Selection:
    """The candidate with the best inner leave-one-subject-out accuracy on ``samples`` (a
    training set; pass nothing of its test subjects), then the winner at each of ``frames``
    frames per segment, and the top-k ensemble of ``sizes`` whose inner accuracy is best
    (``members``; ``sizes=(1,)``: the winner alone). One subject: ``DEFAULT``, with a note.
    ``hold_out="view"`` (the cross-view protocol, whose test is an unseen camera): leave-one-
    view-out over the training views instead. ``engine`` runs the (candidate, inner fold)
    cells (``inner_costs``)."""
    t0 = time.perf_counter()
    k = CLASSIFIER["n_components"] if n_components is None else n_components
    _check_hold_out(hold_out)
    subjects = tuple(sorted({getattr(s, hold_out) for s in samples}, key=lambda x: (len(x), x)))
    if len(subjects) < 2:
        return Selection(DEFAULT, float("nan"), {}, subjects, len(samples),
                         time.perf_counter() - t0,
                         note=f"{len(subjects)} {hold_out}: no inner folds; {DEFAULT} used",
                         hold_out=hold_out)
    costs, label_code = inner_costs(samples, joint_set, candidates, k, progress, hold_out,
                                    engine)
    first = _best({c: cost_accuracy(v, label_code) for c, v in costs.items()})
    more = [m for m in (with_frames(first, n) for n in frames) if m not in costs]
    if more:
        costs.update(inner_costs(samples, joint_set, more, k, progress, hold_out, engine)[0])
    scores = {c: cost_accuracy(v, label_code) for c, v in costs.items()}
    best = _best(scores)
    members, by_k = ensemble_choice(costs, ranking(scores, best, candidates), label_code, sizes)
    return Selection(best, scores[best], scores, subjects, len(samples),
                     time.perf_counter() - t0, hold_out=hold_out, members=members,
                     ensemble_scores=by_k)


def ranking(scores: dict[str, float], best: str, candidates: Sequence[str]) -> list[str]:
    """The ensemble's pool in order: ``best`` (the winner, at its chosen frame count), then the
    other ``candidates`` by inner score (ties to the earlier); the frame-count variants tried on
    the winner are the winner again, not other members."""
    pool = [c for c in candidates if c != best and with_base(c) != with_base(best)]
    return [best, *sorted(pool, key=lambda c: (-scores[c], candidates.index(c)))]


def with_base(name: str) -> str:
    """``name`` without its frame count (``co/n15/mirror`` → ``co/mirror``)."""
    return "/".join(m for m in name.split("/") if not (m[:1] == "n" and m[1:].isdigit()))


def ensemble_choice(costs: dict[str, F64], ranked: Sequence[str],
                    label_code: npt.NDArray[np.intp], sizes: Sequence[int] = ENSEMBLE_SIZES
                    ) -> tuple[tuple[str, ...], dict[str, float]]:
    """The first k of ``ranked`` (:func:`ranking`) whose averaged normalised inner costs score
    best over the inner folds that ranked them (ties: the smaller k), and each k's inner
    accuracy. The held-out subjects' figure of this choice is ``benchmarks/ensemble_topk.py``'s
    "k chosen inside" column."""
    by_k: dict[str, float] = {}
    for size in sorted({min(max(1, n), len(ranked)) for n in sizes}):
        mean = np.mean([costs[c] for c in ranked[:size]], axis=0)
        by_k[str(size)] = cost_accuracy(mean, label_code)
    best_k = max(by_k, key=lambda n: (by_k[n], -int(n)))
    return tuple(ranked[:int(best_k)]), by_k


def _best(scores: dict[str, float]) -> str:
    """Highest score; ties go to the earliest (dicts keep insertion order)."""
    order = list(scores)
    return max(order, key=lambda c: (scores[c], -order.index(c)))


def chooser(joint_set: str, candidates: Sequence[str] = GRID, frames: Sequence[int] = FRAMES,
            progress: Callable[[str], None] | None = None, hold_out: str = "subject",
            **classifier: Any) -> Chooser:
    """``run_protocol``'s ``choose`` for ``auto``: each fold's training samples → (chosen
    variant, its model factory with ``classifier`` options, the selection's details);
    ``hold_out``: what the inner folds hold out (see ``select_variant``). A module-level
    ``Chooser`` (not a closure), so that a cluster's worker can run it for a fold."""
    return Chooser(joint_set, tuple(candidates), tuple(frames), progress, hold_out,
                   tuple(sorted(classifier.items())))


@dataclass(frozen=True)
class Chooser:
    """``chooser``'s result: call it with a training set (and an engine for its cells)."""

    joint_set: str
    candidates: tuple[str, ...]
    frames: tuple[int, ...]
    progress: Callable[[str], None] | None
    hold_out: str
    classifier: tuple[tuple[str, Any], ...]

    def __call__(self, train: list[Sample], engine: Engine = SERIAL
                 ) -> tuple[str, Callable[[], Recogniser], dict[str, Any]]:
        """(the chosen variant or ensemble's name, its factory, the selection's details)."""
        classifier = dict(self.classifier)
        sel = select_variant(train, self.joint_set, self.candidates, self.frames,
                             classifier.get("n_components"), self.progress, self.hold_out,
                             engine)
        members = sel.members or (sel.variant,)
        return (ensemble_name(members),
                partial(make_recogniser, members, self.joint_set, **classifier), sel.to_json())
