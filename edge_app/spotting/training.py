"""Training the proposal spotter on continuous recordings (``edge_app.spotting.proposals``).

For each training subject h, a model trained on the other training subjects (with a background
class cut from their recordings' unlabelled stretches) streams h's recordings; every window
becomes a feature row, positive when its label is right and its temporal IoU with that action
is at least 0.5 (the PKU-MMD hit). A logistic regression on all rows is the scorer; its threshold
is the one that maximises F1 over those held-out recordings with the online suppression. The
final model is trained on every training subject, background included.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.errors import UsageError
from edge_app.recognition.evaluation import Sample
from edge_app.recognition.nbnn import NBNNClassifier
from edge_app.recognition.stream_model import StreamModel
from edge_app.spotting.proposals import (
    BACKGROUND,
    N_FEATURES,
    Candidate,
    CandidateMaker,
    Emitter,
    ProposalScorer,
    window_lengths_s,
)
from edge_app.spotting.stream_eval import interval_iou, match

THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


@dataclass
class Recording:
    """One continuous recording of a training subject: its frames and labelled segments
    (label, first seq, last seq)."""

    subject: str
    frames: Sequence[Frame] = field(repr=False)
    segments: list[tuple[str, int, int]]


def background_chunks(rec: Recording, chunk_s: float, min_s: float, joint_set: str
                      ) -> list[npt.NDArray[np.float32]]:
    """Joints (T, J, 3) in ``joint_set`` of a recording's unlabelled stretches, in chunks."""
    labelled = {q for _, a, b in rec.segments for q in range(a, b + 1)}
    out: list[npt.NDArray[np.float32]] = []
    run: list[Frame] = []

    def close() -> None:
        i = 0
        while i < len(run):
            j = i
            while j < len(run) and run[j].t_ns - run[i].t_ns < chunk_s * 1e9:
                j += 1
            piece = run[i:j]
            if piece and (piece[-1].t_ns - piece[0].t_ns) >= min_s * 1e9:
                out.append(np.stack([_joints(f, joint_set) for f in piece]))
            i = j
        run.clear()

    for f in rec.frames:
        if f.seq in labelled or not f.skeletons:
            close()
        else:
            run.append(f)
    close()
    return out


def _joints(f: Frame, joint_set: str) -> npt.NDArray[np.float32]:
    return f.skeletons[0].joints_in(joint_set)


Fps = float | Callable[[Sample], float]


def mean_durations_s(samples: Sequence[Sample], fps: Fps) -> dict[str, float]:
    """Mean duration (s) of each action; ``fps``: one rate, or a sample's own rate."""
    durations: dict[str, list[float]] = {}
    for s in samples:
        rate = fps(s) if callable(fps) else fps
        durations.setdefault(s.label, []).append(s.joints.shape[0] / rate)
    return {k: float(np.mean(v)) for k, v in durations.items()}


def fit_model(make_model: Callable[[], NBNNClassifier], samples: Sequence[Sample],
              recs: Sequence[Recording], fps: Fps, scorer: ProposalScorer | None = None,
              stream_model: StreamModel | None = None) -> NBNNClassifier:
    """NBNN on the samples (with their object annotations and frame rates: the model learns
    each action's mean duration) plus a background class from the recordings' unlabelled
    stretches, fitted with ``scorer`` and ``stream_model`` when given."""
    mean_s = mean_durations_s(samples, fps)
    chunk_s = float(np.median(list(mean_s.values())))
    model = make_model()
    bg = [c for r in recs
          for c in background_chunks(r, chunk_s, min(mean_s.values()), model.joint_set)]
    rates = [fps(s) if callable(fps) else fps for s in samples] + [1.0] * len(bg)
    return model.fit([s.joints for s in samples] + bg,
                     [s.label for s in samples] + [BACKGROUND] * len(bg),
                     [s.object for s in samples] + [None] * len(bg),
                     fps=rates, proposal_scorer=scorer, stream_model=stream_model)


def _windows(model: NBNNClassifier, rec: Recording, lengths_s: Sequence[float], stride_s: float
             ) -> tuple[list[tuple[int, int, int, int]], npt.NDArray[np.float64],
                        npt.NDArray[np.intp]]:
    return windows_of(model, rec.frames, lengths_s, stride_s)


def windows_of(model: NBNNClassifier, frames: Sequence[Frame], lengths_s: Sequence[float],
               stride_s: float) -> tuple[list[tuple[int, int, int, int]],
                                         npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    """Every window of a stream as the online spotter sees it: spans, features, best action
    index."""
    maker = CandidateMaker(model, lengths_s, stride_s)
    classes = [str(c) for c in model.classes_]
    spans: list[tuple[int, int, int, int]] = []
    xs, labs = [], []
    for f in frames:
        win = maker.push(f)
        if win is None:
            continue
        x, best = win.features(classes, model.train_durations_s_)
        spans += win.spans
        xs.append(x)
        labs.append(best)
    if not xs:
        return [], np.zeros((0, N_FEATURES)), np.zeros(0, np.intp)
    return spans, np.vstack(xs), np.concatenate(labs)


def simulate(spans: Sequence[tuple[int, int, int, int]], labels: Sequence[str],
             p: npt.NDArray[np.float64], threshold: float, wait_s: float,
             frame_ns: Sequence[int]) -> list[Candidate]:
    """What the online spotter emits from these windows: a window is known from its end (the
    frame that made it), and the emitter runs at every frame time in ``frame_ns``."""
    em = Emitter(int(wait_s * 1e9))
    by_end: dict[int, list[Candidate]] = {}
    for i, (t0, t1, s0, s1) in enumerate(spans):
        if p[i] >= threshold:
            by_end.setdefault(t1, []).append(Candidate(labels[i], t0, t1, s0, s1, float(p[i])))
    out: list[Candidate] = []
    for t in frame_ns:
        em.add(by_end.get(t, []))
        out += em.emit(t)
    return out + em.emit(None)


def train_spotting_model(make_model: Callable[[], NBNNClassifier], samples: Sequence[Sample],
                         recs: Sequence[Recording], fps: Fps, *, stride_s: float = 0.25,
                         wait_s: float = 1.0, progress: Callable[[str], None] | None = None,
                         stream_model: StreamModel | None = None
                         ) -> tuple[NBNNClassifier, dict[str, float]]:
    """The final model fitted with its scorer (``proposal_scorer_``; and ``stream_model`` when
    given), and the inner F1 at each candidate threshold. Needs recordings of at least two
    training subjects."""
    from sklearn.linear_model import LogisticRegression

    subjects = sorted({r.subject for r in recs})
    if len(subjects) < 2:
        raise UsageError(f"proposal training needs continuous recordings of two or more "
                         f"subjects; got {subjects}")
    lengths = window_lengths_s(mean_durations_s(samples, fps))
    rows = []  # per held-out recording: spans, x, label names, segments
    for h in subjects:
        if progress:
            progress(f"inner fold: subject {h}")
        m = fit_model(make_model, [s for s in samples if s.subject != h],
                      [r for r in recs if r.subject != h], fps)
        classes = [str(c) for c in m.classes_]
        for r in (r for r in recs if r.subject == h):
            spans, x, best = _windows(m, r, lengths, stride_s)
            rows.append((spans, x, [classes[k] for k in best], r.segments,
                         [f.t_ns for f in r.frames]))
    x_all = np.vstack([row[1] for row in rows])
    y_all = np.concatenate([_hits(row[0], row[2], row[3]) for row in rows])
    clf = LogisticRegression(C=1.0, max_iter=3000).fit(x_all, y_all)
    coef = tuple(float(v) for v in clf.coef_[0])
    intercept = float(clf.intercept_[0])
    sc = ProposalScorer(coef, intercept, 0.5, lengths, stride_s, wait_s)
    probs = [sc.probability(row[1]) for row in rows]
    inner = {f"{th:.1f}": _pooled(rows, probs, th, wait_s)[0] for th in THRESHOLDS}
    best_th = float(max(inner, key=lambda k: inner[k]))
    if progress:
        progress("final model")
    scorer = ProposalScorer(coef, intercept, best_th, lengths, stride_s, wait_s)
    return fit_model(make_model, samples, recs, fps, scorer, stream_model), inner


Rows = list[tuple[list[tuple[int, int, int, int]], npt.NDArray[np.float64], list[str],
                  list[tuple[str, int, int]], list[int]]]


def _pooled(rows: Rows, probs: Sequence[npt.NDArray[np.float64]], threshold: float,
            wait_s: float) -> tuple[float, float, float]:
    """Pooled (F1, precision, recall) at IoU 0.5 of the online emitter over held-out
    recordings' windows (spans, features, labels, truth, frame times) with these window
    probabilities."""
    tp = n_det = n_gt = 0
    for (sp, _x, lab, segs, times), p in zip(rows, probs, strict=True):
        dets = simulate(sp, lab, p, threshold, wait_s, times)
        d = [(c.label, c.seq_start, c.seq_end, c.p) for c in dets]
        tp += len(match(d, segs, 0.5))
        n_det += len(d)
        n_gt += len(segs)
    pr, rc = tp / max(n_det, 1), tp / max(n_gt, 1)
    return (2 * pr * rc / (pr + rc) if pr + rc else 0.0), pr, rc


def nested_proposal_f1(make_model: Callable[[], NBNNClassifier], samples: Sequence[Sample],
                       recs: Sequence[Recording], fps: Fps,
                       groups: Sequence[Sequence[str]], *, stride_s: float = 0.25,
                       wait_s: float = 1.0, progress: Callable[[str], None] | None = None
                       ) -> dict[str, tuple[float, float, float]]:
    """The proposal spotter validated as the decoding spotter is (``stream_training``): each
    group of subjects' recordings streamed by a model fitted without that group, each window
    scored by a logistic scorer fitted on the other groups' windows; per threshold, the pooled
    (F1, precision, recall) over all the recordings."""
    from sklearn.linear_model import LogisticRegression

    lengths = window_lengths_s(mean_durations_s(samples, fps))
    rows: Rows = []
    group_of: list[int] = []
    for k, g in enumerate(groups):
        mine = [r for r in recs if r.subject in g]
        if not mine:
            continue
        if progress:
            progress(f"proposals without subjects {','.join(g)}")
        m = fit_model(make_model, [s for s in samples if s.subject not in g],
                      [r for r in recs if r.subject not in g], fps)
        classes = [str(c) for c in m.classes_]
        for r in mine:
            spans, x, best = _windows(m, r, lengths, stride_s)
            rows.append((spans, x, [classes[i] for i in best], r.segments,
                         [f.t_ns for f in r.frames]))
            group_of.append(k)
    if len(set(group_of)) < 2:
        raise UsageError("nested proposal validation needs recordings in two or more groups")
    probs = []
    for k, row in zip(group_of, rows, strict=True):
        other = [i for i, kk in enumerate(group_of) if kk != k]
        clf = LogisticRegression(C=1.0, max_iter=3000).fit(
            np.vstack([rows[i][1] for i in other]),
            np.concatenate([_hits(rows[i][0], rows[i][2], rows[i][3]) for i in other]))
        probs.append(clf.predict_proba(row[1])[:, 1] if row[1].shape[0] else np.zeros(0))
    return {f"{th:.1f}": _pooled(rows, probs, th, wait_s) for th in THRESHOLDS}


def _hits(spans: Sequence[tuple[int, int, int, int]], labels: Sequence[str],
          segments: Sequence[tuple[str, int, int]]) -> npt.NDArray[np.bool_]:
    """Whether each window is a hit: right label and IoU ≥ 0.5 with that action."""
    return np.array([any(g == lab and interval_iou((s0, s1), (a, b)) >= 0.5
                         for g, a, b in segments)
                     for (_, _, s0, s1), lab in zip(spans, labels, strict=True)], bool)
