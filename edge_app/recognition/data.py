"""Samples for training and evaluation from one or more skeleton-dataset/1 folders, optionally
adapted to another joint set (canonical15 for models the live app loads)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace

from drivers.joints import adapt
from drivers.skeleton_dataset import load
from edge_app.recognition.evaluation import Sample, load_samples


def load_training_samples(roots: Sequence[str | os.PathLike[str]], joints: str = "native",
                          prefix_subjects: bool | None = None) -> tuple[list[Sample], str,
                                                                        list[dict[str, object]]]:
    """Samples of every labelled action, their joint set, each dataset's identity; ``joints``:
    "native" or a joint set to adapt to; several datasets prefix subjects with their name."""
    datasets = [load(r) for r in roots]
    sets = {d.joint_set for d in datasets}
    if joints == "native":
        if len(sets) > 1:
            from edge_app.recognition.errors import RecognitionError

            raise RecognitionError(
                f"datasets use joint sets {sorted(sets)}; pass --joints canonical15 "
                "to train across them")
        target = sets.pop()
    else:
        target = joints
    prefix = len(datasets) > 1 if prefix_subjects is None else prefix_subjects
    out: list[Sample] = []
    identity = []
    for ds in datasets:
        samples = load_samples(ds)
        for s in samples:
            j = s.joints if ds.joint_set == target else adapt(s.joints, ds.joint_set, target)
            subject = f"{ds.name}:{s.subject}" if prefix else s.subject
            out.append(replace(s, id=f"{ds.name}/{s.id}" if prefix else s.id,
                               subject=subject, joints=j))
        identity.append({"name": ds.name, "path": str(ds.root), "n_samples": len(samples),
                         "joint_set": ds.joint_set})
    return out, target, identity
