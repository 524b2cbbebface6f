"""Backends found by URI scheme and imported lazily (replay and CI never import a hardware SDK).

URI forms: ``replay:PATH`` (or a bare path ending in .mcap), ``dataset:DIR`` / ``dataset:DIR#ID``.
A backend may take options at the end of its URI, ``?key=value&key=value`` (see split_options).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from drivers.errors import InvalidOption, UnknownBackend
from drivers.source import FrameSource

# scheme -> "module:factory"; the factory takes (uri, rest, **options).
_BACKENDS: dict[str, str] = {
    "replay": "drivers.replay:open_replay",
    "dataset": "drivers.dataset_source:open_dataset",
    "openni2": "drivers.openni2:open_openni2",
    "oak": "drivers.oak:open_oak",
}


def register(scheme: str, target: str) -> None:
    """Add a backend (``"package.module:factory"``), e.g. from a test or a plugin."""
    _BACKENDS[scheme] = target


def schemes() -> list[str]:
    return sorted(_BACKENDS)


def split_uri(uri: str) -> tuple[str, str]:
    """``"replay:x.mcap"`` → ``("replay", "x.mcap")``; a bare ``*.mcap`` path means replay."""
    scheme, sep, rest = uri.partition(":")
    if not sep or len(scheme) < 2:  # no scheme, or a Windows drive letter
        if uri.endswith(".mcap"):
            return "replay", uri
        raise UnknownBackend(f"source {uri!r} has no scheme; use one of "
                             f"{', '.join(s + ':' for s in schemes())}")
    return scheme, rest


def split_options(uri: str, rest: str, allowed: tuple[str, ...]) -> tuple[str, dict[str, str]]:
    """``"x.oni?depth_registered=on"`` → ``("x.oni", {"depth_registered": "on"})``; a key not in
    ``allowed``, or one without ``=value``, is an InvalidOption naming the allowed keys."""
    target, sep, query = rest.partition("?")
    options: dict[str, str] = {}
    if not sep:
        return rest, options
    for item in query.split("&"):
        key, eq, value = item.partition("=")
        if key not in allowed or not eq or not value:
            raise InvalidOption(f"{item!r} in {uri!r} is not an option of this source; use "
                                f"?{'|'.join(allowed)}=VALUE")
        options[key] = value
    return target, options


def create_source(uri: str, **options: Any) -> FrameSource:
    """A new, unopened source for ``uri``; the backend module is imported only now."""
    scheme, rest = split_uri(uri)
    if scheme not in _BACKENDS:
        raise UnknownBackend(f"no backend for scheme {scheme!r} in {uri!r}; known: "
                             f"{', '.join(s + ':' for s in schemes())}")
    module_name, _, attr = _BACKENDS[scheme].partition(":")
    factory: Callable[..., FrameSource] = getattr(importlib.import_module(module_name), attr)
    return factory(uri, rest, **options)
