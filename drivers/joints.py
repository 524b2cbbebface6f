"""Joint sets and adapters to the canonical joint set.

Each source joint set is an ordered tuple of names from one vocabulary. An adapter is a (C, J)
weight matrix whose rows sum to 1: every canonical joint is a weighted mean of source joints
(e.g. neck = mean of the shoulders when the source has no neck), so adapting is one matrix product,
commutes with rigid motion, and propagates NaN (missing joints) honestly.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
import numpy.typing as npt

from drivers.errors import JointSetError

VOCABULARY: tuple[str, ...] = (
    "head", "nose", "left_eye", "right_eye", "left_ear", "right_ear", "neck", "spine",
    "hip_center", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
    "right_wrist", "left_hand", "right_hand", "left_hip", "right_hip", "left_knee", "right_knee",
    "left_ankle", "right_ankle", "left_foot", "right_foot",
)

CANONICAL = "canonical15"

JOINT_SETS: dict[str, tuple[str, ...]] = {
    # The set every recogniser for live use is trained on: what NiTE, Kinect and COCO/BlazePose
    # pose models all give (directly or by synthesis).
    "canonical15": (
        "head", "neck", "spine", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
        "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "right_hip",
        "right_knee", "right_ankle",
    ),
    # MSR Action3D row order (dataset README; left/right checked on the data there).
    "msr20": (
        "left_shoulder", "right_shoulder", "neck", "spine", "left_hip", "right_hip", "hip_center",
        "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
        "left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot", "head",
    ),
    # Kinect SDK v1 order (UTKinect-Action3D).
    "kinect_v1": (
        "hip_center", "spine", "neck", "head", "left_shoulder", "left_elbow", "left_wrist",
        "left_hand", "right_shoulder", "right_elbow", "right_wrist", "right_hand", "left_hip",
        "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee", "right_ankle",
        "right_foot",
    ),
    # Florence3D (OpenNI/NiTE 15 joints, as its readme names them).
    "florence15": (
        "head", "neck", "spine", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
        "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "right_hip",
        "right_knee", "right_ankle",
    ),
    # KARD (NiTE 15 joints; NiTE's hand/foot sit at the wrist/ankle).
    "kard15": (
        "head", "neck", "right_shoulder", "right_elbow", "right_hand", "left_shoulder",
        "left_elbow", "left_hand", "spine", "right_hip", "right_knee", "right_foot", "left_hip",
        "left_knee", "left_foot",
    ),
    "coco17": (
        "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
        "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
        "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    ),
    "blazepose33": (
        "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
        "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
        "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
        "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
        "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
        "right_heel", "left_foot_index", "right_foot_index",
    ),
    # Kinect v2 (NTU RGB+D, PySKL 3D pickles).
    "kinect_v2": (
        "hip_center", "spine", "neck", "head", "left_shoulder", "left_elbow", "left_wrist",
        "left_hand", "right_shoulder", "right_elbow", "right_wrist", "right_hand", "left_hip",
        "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee", "right_ankle",
        "right_foot", "spine_shoulder", "left_hand_tip", "left_thumb", "right_hand_tip",
        "right_thumb",
    ),
}

# For each canonical joint: alternatives in order of preference; each alternative is a tuple of
# source joints to average. The first alternative whose joints all exist in the source wins;
# in a frame where one of its joints is missing (NaN), the next alternative the source has that
# is complete there (a head from one ear when the other is turned away, then the nose).
_RECIPES: dict[str, tuple[tuple[str, ...], ...]] = {
    "head": (("head",), ("left_ear", "right_ear"), ("left_ear",), ("right_ear",), ("nose",)),
    "neck": (("neck",), ("left_shoulder", "right_shoulder")),
    "spine": (("spine",), ("left_shoulder", "right_shoulder", "left_hip", "right_hip")),
    "left_wrist": (("left_wrist",), ("left_hand",)),
    "right_wrist": (("right_wrist",), ("right_hand",)),
    "left_ankle": (("left_ankle",), ("left_foot",)),
    "right_ankle": (("right_ankle",), ("right_foot",)),
}


def joint_names(joint_set: str) -> tuple[str, ...]:
    """Names of a known joint set, in order."""
    try:
        return JOINT_SETS[joint_set]
    except KeyError:
        raise JointSetError(
            f"unknown joint set {joint_set!r}; known: {', '.join(sorted(JOINT_SETS))}") from None


def identify(names: Sequence[str]) -> str:
    """The name of the known joint set with exactly these names in this order."""
    for key, value in JOINT_SETS.items():
        if tuple(names) == value:
            return key
    raise JointSetError(f"joint names {list(names)[:4]}... match no known joint set; "
                        f"known: {', '.join(sorted(JOINT_SETS))}")


# Every joint name a dataset may list: the vocabulary plus the names of the known joint sets.
KNOWN_NAMES: frozenset[str] = frozenset(VOCABULARY).union(*JOINT_SETS.values())


@dataclass(frozen=True)
class NamedJoints:
    """How a list of joint names (a dataset's, in its file order) is read by name.

    ``joint_set``: the known set with exactly these names (any order), else a custom set of
    them registered under ``custom<N>-<hash>``. ``order[i]``: the listed column holding joint i
    of the set (the identity when the list is in the set's own order)."""

    joint_set: str
    order: tuple[int, ...]
    custom: bool

    @property
    def reordered(self) -> bool:
        return self.order != tuple(range(len(self.order)))

    @property
    def label(self) -> str:
        """``canonical15``, or ``custom (N joints)``."""
        return f"custom ({len(self.order)} joints)" if self.custom else self.joint_set


def read_names(names: Sequence[str], declared: str | None = None) -> NamedJoints:
    """Read joint names by name: a known set in its own order, in another order (``declared``,
    when it names one with these names, is preferred), or a subset/mix of known names (a custom
    set, adapted to canonical15 by name like any other). Names outside KNOWN_NAMES and
    repeated names are a JointSetError naming them."""
    names = tuple(names)
    unknown = [n for n in names if n not in KNOWN_NAMES]
    if unknown:
        raise JointSetError(f"joint names {unknown} are not in the joint vocabulary; rename "
                            f"them to names of drivers.joints.VOCABULARY ({', '.join(VOCABULARY)})")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise JointSetError(f"joint names {repeated} are listed more than once")
    if not names:
        raise JointSetError("the joint list is empty; list the joints' names")
    first = [declared] if declared is not None and declared in JOINT_SETS else []
    candidates = first + [k for k in JOINT_SETS if k != declared]
    for key in candidates:
        if JOINT_SETS[key] == names:
            return NamedJoints(key, tuple(range(len(names))), key.startswith("custom"))
    column = {n: i for i, n in enumerate(names)}
    for key in candidates:
        if set(JOINT_SETS[key]) == set(names):
            return NamedJoints(key, tuple(column[n] for n in JOINT_SETS[key]),
                               key.startswith("custom"))
    return NamedJoints(register_custom(names), tuple(range(len(names))), True)


def register_custom(names: Sequence[str]) -> str:
    """Add a joint set of these names (for this process); its key names the count and a hash
    of the names, so the same list always gets the same key."""
    names = tuple(names)
    digest = hashlib.sha1("\n".join(names).encode()).hexdigest()[:8]
    key = f"custom{len(names)}-{digest}"
    JOINT_SETS.setdefault(key, names)
    return key


@cache
def adapter_matrix(source: str, target: str = CANONICAL) -> npt.NDArray[np.float32]:
    """(len(target), len(source)) weights mapping source joints to target joints."""
    src = joint_names(source)
    dst = joint_names(target)
    index = {name: i for i, name in enumerate(src)}
    weights = np.zeros((len(dst), len(src)), dtype=np.float32)
    for row, name in enumerate(dst):
        recipes = _RECIPES.get(name, ((name,),))
        if (name,) not in recipes:
            recipes = ((name,), *recipes)
        for parts in recipes:
            if all(p in index for p in parts):
                for p in parts:
                    weights[row, index[p]] = 1.0 / len(parts)
                break
        else:
            raise JointSetError(f"joint set {source!r} cannot provide {target!r} joint {name!r}")
    weights.setflags(write=False)
    return weights


def adapt(joints: npt.ArrayLike, source: str, target: str = CANONICAL) -> npt.NDArray[np.float32]:
    """Map joints (..., J_source, 3) to (..., J_target, 3); NaN in a used joint gives NaN."""
    arr = np.asarray(joints, dtype=np.float32)
    n_src = len(joint_names(source))
    if arr.ndim < 2 or arr.shape[-2:] != (n_src, 3):
        raise JointSetError(f"joints of shape {arr.shape} do not fit joint set {source!r} "
                            f"(expected (..., {n_src}, 3))")
    if source == target:
        return arr.copy()
    # Gather, then mean: a weighted matmul would turn 0 * NaN into NaN in unrelated joints.
    out = arr[..., _gather_index(source, target), :].mean(axis=-2).astype(np.float32)
    if not np.isnan(out).any():
        return out
    for row, alternatives in _fallbacks(source, target):
        for parts in alternatives:
            lost = np.isnan(out[..., row, :]).any(axis=-1)
            if not lost.any():
                break
            alt = arr[..., parts, :].mean(axis=-2)
            take = lost & ~np.isnan(alt).any(axis=-1)
            out[..., row, :][take] = alt[take]
    return out


@cache
def _fallbacks(source: str, target: str) -> tuple[tuple[int, tuple[list[int], ...]], ...]:
    """Per target joint with later recipes in the source: (its row, the source indices of each
    later alternative), in order of preference."""
    index = {name: i for i, name in enumerate(joint_names(source))}
    out = []
    for row, name in enumerate(joint_names(target)):
        usable = [[index[p] for p in parts] for parts in _RECIPES.get(name, ())
                  if all(p in index for p in parts)]
        if name in index and [index[name]] not in usable:
            usable.insert(0, [index[name]])
        if len(usable) > 1:
            out.append((row, tuple(usable[1:])))
    return tuple(out)


@cache
def _gather_index(source: str, target: str) -> npt.NDArray[np.intp]:
    """(C, K) source indices; row c repeats its averaged joints to K entries (K = lcm of counts)."""
    weights = adapter_matrix(source, target)
    rows = [np.flatnonzero(w) for w in weights]
    k = int(np.lcm.reduce([len(r) for r in rows]))
    return np.stack([np.tile(r, k // len(r)) for r in rows])
