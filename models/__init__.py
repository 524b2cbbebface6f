"""Versioned model artifacts shipped with edge-app, listed in ``manifest.json`` with their
licence, provenance and sha256; ``path(name)`` verifies the checksum before anything loads."""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

MANIFEST_FORMAT = "edge-app-models/1"


class ModelsError(Exception):
    """Root error of the models package."""


class ArtifactError(ModelsError, ValueError):
    """An artifact is unknown, missing, or fails its checksum."""


def folder() -> Path:
    return Path(str(resources.files("models")))


def manifest() -> dict[str, Any]:
    path = folder() / "manifest.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: cannot read the model manifest ({exc}); reinstall edge-app"
                            ) from None
    if data.get("format") != MANIFEST_FORMAT:
        raise ArtifactError(f"{path}: format {data.get('format')!r}, expected {MANIFEST_FORMAT!r}")
    return data


def entry(name: str) -> dict[str, Any]:
    models = manifest()["models"]
    if name not in models:
        raise ArtifactError(f"no model {name!r} in models/manifest.json; shipped: "
                            f"{', '.join(sorted(models))}")
    return dict(models[name])


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def path(name: str) -> Path:
    """The verified file of a shipped artifact."""
    info = entry(name)
    p = folder() / info["file"]
    if not p.is_file():
        raise ArtifactError(f"model file {p} for {name!r} is missing; rebuild it with "
                            f"{info.get('built_by', 'its build script')} or reinstall")
    digest = sha256(p)
    if digest != info["sha256"]:
        raise ArtifactError(f"model file {p} is corrupted (sha256 {digest[:12]}…, manifest says "
                            f"{info['sha256'][:12]}…); reinstall or rebuild with "
                            f"{info.get('built_by', 'its build script')}")
    return p


def register(name: str, info: dict[str, Any]) -> None:
    """Add or replace a manifest entry (used by the build scripts); computes the sha256."""
    mpath = folder() / "manifest.json"
    data: dict[str, Any] = (json.loads(mpath.read_text()) if mpath.is_file()
                            else {"format": MANIFEST_FORMAT, "models": {}})
    info = dict(info)
    info["sha256"] = sha256(folder() / info["file"])
    data["models"][name] = info
    mpath.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
