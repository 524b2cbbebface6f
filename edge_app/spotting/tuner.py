"""The one tuner of stream training: settings (a frozen dataclass) chosen on a grid of values
per field, by a pluggable objective (higher is better; e.g. the pooled F1@0.5 of held-out
streams decoded with those settings, or the verifier's nested F1).

``ascent``: coordinate ascent from the start, one field at a time, for at most ``rounds``
rounds (a round that changes nothing ends it). ``exhaustive``: every point of the grid, in
grid order. Either way a point replaces the best only if it scores more than ``EPS`` better,
so ties keep the earlier (the start, or the first of the grid).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Generic, TypeVar

from edge_app.spotting.interface import SpottingError

T = TypeVar("T")
EPS = 1e-9
Grid = Mapping[str, Sequence[Any]]


@dataclass(frozen=True)
class Tuned(Generic[T]):
    """The best settings found, their objective and how many evaluations it took."""

    settings: T
    score: float
    evaluations: int


def max_evaluations(grid: Grid, rounds: int = 2) -> int:
    """An upper bound of the coordinate ascent's evaluations (a progress bar's total)."""
    return 1 + rounds * sum(len(v) for v in grid.values())


def tune(start: T, grid: Grid, objective: Callable[[T], float], *, rounds: int = 2,
         exhaustive: bool = False, on_evaluation: Callable[[], None] | None = None
         ) -> Tuned[T]:
    """The settings of ``grid`` (field name → values) that maximise ``objective``, from
    ``start`` (see the module docstring); ``on_evaluation`` hears of each evaluation."""
    for name in grid:
        if not hasattr(start, name):
            raise SpottingError(f"tuner grid field {name!r} is not a setting of "
                                f"{type(start).__name__}; use one of its fields")
    count = 0

    def score(settings: T) -> float:
        nonlocal count
        count += 1
        if on_evaluation is not None:
            on_evaluation()
        return objective(settings)

    if exhaustive:
        names = list(grid)
        points = [replace(start, **dict(zip(names, values, strict=True)))  # type: ignore[type-var]
                  for values in itertools.product(*grid.values())]
        best, best_f = points[0], score(points[0])
        for p in points[1:]:
            f = score(p)
            if f > best_f + EPS:
                best, best_f = p, f
        return Tuned(best, best_f, count)
    best, best_f = start, score(start)
    for _ in range(rounds):
        changed = False
        for name, values in grid.items():
            for v in values:
                if v == getattr(best, name):
                    continue
                trial = replace(best, **{name: v})  # type: ignore[type-var]
                f = score(trial)
                if f > best_f + EPS:
                    best, best_f, changed = trial, f, True
        if not changed:
            break
    return Tuned(best, best_f, count)
