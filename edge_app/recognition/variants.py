"""Named recogniser variants: EigenJoints, each PETRA 2017 extension, their combination, ``best``
(chosen by LOSO inside MSR Action3D's training subjects), all with the same pre-processing.

A name is a base (``VARIANTS``) and ``/``-separated modifiers (``MODIFIERS``), e.g.
``nf+td+co/fcc0.5/n30/body/mirror``; ``auto`` is resolved by ``recognition.selection``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Any

from edge_app.errors import SegmentError
from edge_app.recognition.descriptor import CHANNELS, FeatureConfig
from edge_app.recognition.errors import RecognitionError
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


AUTO = "auto"
MODIFIERS = {
    "mirror": "also train on left/right-mirrored copies of the training segments",
    "body": "gravity-aligned body frame (vertical estimated from the skeleton)",
    "nN": "N frames per segment (e.g. n30)",
    "energy": "frames spread evenly in motion instead of time",
    "no-CH": "drop channel CH (e.g. no-fcc)",
    "CHW": "weight W for channel CH after block normalisation (e.g. fcc0.5, td2)",
}
_WEIGHT = re.compile(r"^(" + "|".join(CHANNELS) + r")(\d+(?:\.\d+)?)$")
_FRAMES = re.compile(r"^n(\d+)$")


@dataclass(frozen=True)
class Variant:
    """A parsed variant name: the descriptor options and whether training is mirrored."""

    name: str
    features: FeatureConfig
    mirror: bool = False


def _unknown(name: str, why: str = "") -> RecognitionError:
    return RecognitionError(f"--variant {name!r}{': ' + why if why else ''}; known: {AUTO}, "
                      f"{', '.join(VARIANTS)}, optionally followed by /modifiers "
                      f"({', '.join(MODIFIERS)}), e.g. nf+td+co/fcc0.5/body/mirror")


def parse_variant(name: str) -> Variant:
    """``BASE[/MOD...]`` → Variant; an unknown base or modifier is a RecognitionError."""
    base, *mods = name.split("/")
    if name == AUTO:
        raise RecognitionError(
            f"--variant {AUTO} is chosen per training set by 'edge-app train' and "
            f"'edge-app evaluate'; here name one variant: {', '.join(VARIANTS)}")
    if name in BEST_CANDIDATES:  # the historical names parse to the same configs (tested)
        return Variant(name, BEST_CANDIDATES[name])
    if base not in VARIANTS:
        raise _unknown(name)
    cfg, mirror = VARIANTS[base], False
    for mod in mods:
        weight, frames = _WEIGHT.match(mod), _FRAMES.match(mod)
        if mod == "mirror":
            mirror = True
        elif mod == "body":
            cfg = replace(cfg, body_frame=True)
        elif mod == "energy":
            cfg = replace(cfg, frames="energy")
        elif frames:
            cfg = replace(cfg, n_frames=int(frames.group(1)))
        elif mod.startswith("no-") and mod[3:] in cfg.channels:
            cfg = replace(cfg, channels=tuple(c for c in cfg.channels if c != mod[3:]))
        elif weight and weight.group(1) in cfg.channels:
            cfg = replace(cfg, weights={**cfg.weights, weight.group(1): float(weight.group(2))})
        else:
            raise _unknown(name, f"modifier {mod!r} does not apply to {base!r}")
    try:
        cfg.validate()
    except SegmentError as exc:
        raise _unknown(name, str(exc)) from None
    return Variant(name, cfg, mirror)


def variant_config(name: str) -> FeatureConfig:
    return parse_variant(name).features


def make_classifier(name: str, joint_set: str, **overrides: Any) -> NBNNClassifier:
    v = parse_variant(name)
    params = {**CLASSIFIER, "mirror": v.mirror, **overrides}
    return NBNNClassifier(features=v.features, joint_set=joint_set, **params)
