"""Continuous recordings of training subjects (:class:`Recording`) and what the recogniser
learns from them: a background class cut from their unlabelled stretches
(:func:`background_chunks`, :func:`fit_model`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.types import Frame
from edge_app.recognition.ensemble import Recogniser
from edge_app.recognition.evaluation import Sample

BACKGROUND = "_background"  # the recogniser's class of unlabelled stretches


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
    """The first person's joints in ``joint_set``."""
    return f.skeletons[0].joints_in(joint_set)


Fps = float | Callable[[Sample], float]


def mean_durations_s(samples: Sequence[Sample], fps: Fps) -> dict[str, float]:
    """Mean duration (s) of each action; ``fps``: one rate, or a sample's own rate."""
    durations: dict[str, list[float]] = {}
    for s in samples:
        rate = fps(s) if callable(fps) else fps
        durations.setdefault(s.label, []).append(s.joints.shape[0] / rate)
    return {k: float(np.mean(v)) for k, v in durations.items()}


def fit_model(make_model: Callable[[], Recogniser], samples: Sequence[Sample],
              recs: Sequence[Recording], fps: Fps) -> Recogniser:
    """NBNN on the samples (with their object annotations and frame rates: the model learns
    each action's mean duration) plus a background class from the recordings' unlabelled
    stretches."""
    mean_s = mean_durations_s(samples, fps)
    chunk_s = float(np.median(list(mean_s.values())))
    model = make_model()
    bg = [c for r in recs
          for c in background_chunks(r, chunk_s, min(mean_s.values()), model.joint_set)]
    rates = [fps(s) if callable(fps) else fps for s in samples] + [1.0] * len(bg)
    return model.fit([s.joints for s in samples] + bg,
                     [s.label for s in samples] + [BACKGROUND] * len(bg),
                     [s.object for s in samples] + [None] * len(bg),
                     fps=rates)
