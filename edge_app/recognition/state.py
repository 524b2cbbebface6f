"""A fitted recogniser as data (:class:`RecogniserState`: a model file's recogniser section); a
missing or mistyped field is a :class:`~edge_app.errors.ModelFormatError` naming it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from edge_app.errors import ModelFormatError

ARRAYS = ("projection", "offset", "train", "class_starts")
T = TypeVar("T")


def field_of(d: Any, key: str, kind: Callable[[Any], T], where: str) -> T:
    """``d[key]`` converted by ``kind``; a missing key or a value ``kind`` refuses is an error
    naming the key (a model file's metadata is never read with silent defaults)."""
    if not isinstance(d, dict) or key not in d:
        raise ModelFormatError(f"{where}: '{key}' is missing; the file is damaged or not an "
                               "edge-app model: rebuild it with 'edge-app train'")
    try:
        return kind(d[key])
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise ModelFormatError(f"{where}: '{key}' = {d[key]!r} is unreadable ({exc}); the file "
                               "is damaged: rebuild it with 'edge-app train'") from None


def str_floats(v: Any) -> dict[str, float]:
    """A JSON object of numbers."""
    return {str(k): float(x) for k, x in dict(v).items()}


def str_lists(v: Any) -> dict[str, list[str]]:
    """A JSON object of string lists."""
    return {str(k): [str(a) for a in x] for k, x in dict(v).items()}


@dataclass(frozen=True)
class RecogniserState:
    """A fitted NBNN recogniser: arrays (:data:`ARRAYS`), parameters, joint set, classes, mean
    length (frames) and duration (s) per class, counts and object → actions pairs."""

    arrays: dict[str, npt.NDArray[Any]]
    params: dict[str, Any]
    joint_set: str
    classes: list[str]
    train_lengths: dict[str, float]
    train_durations_s: dict[str, float]
    n_train_segments: int
    n_background: int
    object_actions: dict[str, list[str]]

    def to_json(self) -> dict[str, Any]:
        """Everything but the arrays."""
        return {"params": self.params, "joint_set": self.joint_set, "classes": self.classes,
                "train_lengths": self.train_lengths,
                "train_durations_s": self.train_durations_s,
                "n_train_segments": self.n_train_segments, "n_background": self.n_background,
                "object_actions": self.object_actions}

    @classmethod
    def from_json(cls, d: Any, arrays: dict[str, npt.NDArray[Any]], where: str
                  ) -> RecogniserState:
        """The state from :meth:`to_json`'s object and the arrays (validated)."""
        missing = [a for a in ARRAYS if a not in arrays]
        if missing:
            raise ModelFormatError(f"{where}: arrays {missing} missing; the file is damaged: "
                                   "rebuild it with 'edge-app train'")
        return cls(arrays={a: np.asarray(arrays[a]) for a in ARRAYS},
                   params=field_of(d, "params", dict, where),
                   joint_set=field_of(d, "joint_set", str, where),
                   classes=field_of(d, "classes", lambda v: [str(c) for c in v], where),
                   train_lengths=field_of(d, "train_lengths", str_floats, where),
                   train_durations_s=field_of(d, "train_durations_s", str_floats, where),
                   n_train_segments=field_of(d, "n_train_segments", int, where),
                   n_background=field_of(d, "n_background", int, where),
                   object_actions=field_of(d, "object_actions", str_lists, where))
