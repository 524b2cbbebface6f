"""Backends found by URI scheme and imported lazily (replay and CI never import a hardware SDK).

URI forms: ``replay:PATH`` (or a bare path ending in .mcap), ``dataset:DIR`` / ``dataset:DIR#ID``.
A backend may take options at the end of its URI, ``?key=value&key=value`` (see split_options).

Each backend declares what its sources can do (:class:`Capabilities`) with its registration, so a
caller (the runtime) asks :func:`capabilities` instead of guessing from the URI.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drivers.errors import InvalidOption, UnknownBackend
from drivers.source import FrameSource


@dataclass(frozen=True)
class Capabilities:
    """What a source can do. ``file_backed``: its frames come from a file, the same ones every
    run; ``lossless``: its reader may be made to wait, so a consumer can take every frame (a
    camera cannot wait); ``options``: the factory keywords it takes among ``realtime``, ``loop``,
    ``speed`` (pacing of a file) and ``depth_registered``."""

    file_backed: bool = False
    lossless: bool = False
    options: tuple[str, ...] = ()


@dataclass(frozen=True)
class Backend:
    """``target``: ``"module:factory"``, the factory taking (uri, rest, **options). ``device``:
    what a source naming a device can do; ``file``: one naming a recording (a target ending in
    one of ``file_suffixes`` when the backend has both)."""

    target: str
    device: Capabilities | None = None
    file: Capabilities | None = None
    file_suffixes: tuple[str, ...] = ()


_FILE = Capabilities(file_backed=True, lossless=True, options=("realtime", "loop", "speed"))
_BACKENDS: dict[str, Backend] = {
    "replay": Backend("drivers.replay:open_replay", file=_FILE),
    "dataset": Backend("drivers.dataset_source:open_dataset",
                       file=Capabilities(file_backed=True, lossless=True, options=("realtime",))),
    "openni2": Backend("drivers.openni2:open_openni2",
                       device=Capabilities(options=("depth_registered",)),
                       file=Capabilities(file_backed=True, lossless=True,
                                         options=("realtime", "depth_registered")),
                       file_suffixes=(".oni",)),
    "oak": Backend("drivers.oak:open_oak", device=Capabilities()),
}


def register(scheme: str, target: str, *, device: Capabilities | None = None,
             file: Capabilities | None = None, file_suffixes: tuple[str, ...] = ()) -> None:
    """Add a backend (``"package.module:factory"``), e.g. from a test or a plugin; without a
    declaration it is a device that takes no options."""
    if device is None and file is None:
        device = Capabilities()
    _BACKENDS[scheme] = Backend(target, device, file, file_suffixes)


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


def _backend(uri: str) -> tuple[Backend, str]:
    scheme, rest = split_uri(uri)
    if scheme not in _BACKENDS:
        raise UnknownBackend(f"no backend for scheme {scheme!r} in {uri!r}; known: "
                             f"{', '.join(s + ':' for s in schemes())}")
    return _BACKENDS[scheme], rest


def capabilities(uri: str) -> Capabilities:
    """What the source of ``uri`` can do, as its backend declares it (nothing is imported)."""
    backend, rest = _backend(uri)
    target = rest.partition("?")[0].lower()
    if backend.file is not None and (backend.device is None
                                     or target.endswith(backend.file_suffixes or ("\0",))):
        return backend.file
    return backend.device or Capabilities()


def create_source(uri: str, **options: Any) -> FrameSource:
    """A new, unopened source for ``uri``; the backend module is imported only now."""
    backend, rest = _backend(uri)
    module_name, _, attr = backend.target.partition(":")
    factory: Callable[..., FrameSource] = getattr(importlib.import_module(module_name), attr)
    return factory(uri, rest, **options)
