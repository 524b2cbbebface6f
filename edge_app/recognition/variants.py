"""Named recogniser variants: the original EigenJoints, each PETRA 2017 extension, their
combination, and ``best``.

All variants share the same pre-processing (hip-centred on the first frame, scaled by the mean
neck–hip length, resampled to 20 frames, block normalisation, PCA 128) so that differences
between them are due to the feature channels alone.

``best`` was chosen without the test subjects: leave-one-subject-out inside the cross-subject
training subjects (1, 3, 5, 7, 9) of MSR Action3D, all 20 classes, over the candidates in
``BEST_CANDIDATES`` (``benchmarks/select_best.py``; its output is in benchmarks/RESULTS.md).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from edge_app.errors import UsageError
from edge_app.recognition.descriptor import FeatureConfig
from edge_app.recognition.nbnn import NBNNClassifier

BASE = FeatureConfig(channels=("fcc", "fcp", "fci"), co=False, center="hip_center",
                     scale="torso", frames="uniform", n_frames=20)
CLASSIFIER: dict[str, Any] = {"normalisation": "block", "n_components": 128}

_NFTDCO = replace(BASE, channels=("fcc", "fcp", "fci", "fcn", "td"), co=True)

VARIANTS: dict[str, FeatureConfig] = {
    "eigenjoints": BASE,
    "nf": replace(BASE, channels=("fcc", "fcp", "fci", "fcn")),
    "td": replace(BASE, channels=("fcc", "fcp", "fci", "td")),
    "co": replace(BASE, co=True),
    "nf+td+co": _NFTDCO,
}

# Candidates for ``best`` (scored by inner leave-one-subject-out; see module docstring).
BEST_CANDIDATES: dict[str, FeatureConfig] = {
    "nf+td+co": _NFTDCO,
    "nf+td+co/energy": replace(_NFTDCO, frames="energy"),
    "nf+td+co/n30": replace(_NFTDCO, n_frames=30),
    "nf+td+co/energy/n30": replace(_NFTDCO, frames="energy", n_frames=30),
    "nf+td+co/no-fcc": replace(_NFTDCO, channels=("fcp", "fci", "fcn", "td")),
    "nf+td+co/fcc0.5": replace(_NFTDCO, weights={"fcc": 0.5}),
    "nf+td+co/fci2": replace(_NFTDCO, weights={"fci": 2.0}),
    "nf+td+co/td2": replace(_NFTDCO, weights={"td": 2.0}),
}
BEST = "nf+td+co/fcc0.5"
VARIANTS["best"] = BEST_CANDIDATES[BEST]


def variant_config(name: str) -> FeatureConfig:
    if name in VARIANTS:
        return VARIANTS[name]
    if name in BEST_CANDIDATES:
        return BEST_CANDIDATES[name]
    raise UsageError(f"--variant {name!r}; known: {', '.join(VARIANTS)}")


def make_classifier(name: str, joint_set: str, **overrides: Any) -> NBNNClassifier:
    params = {**CLASSIFIER, **overrides}
    return NBNNClassifier(features=variant_config(name), joint_set=joint_set, **params)
