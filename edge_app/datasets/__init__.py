"""Importers of public skeleton datasets into skeleton-dataset/1, found by format name."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

# format -> (module of edge_app.datasets, its import function, the options it takes)
IMPORTERS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "msr-action3d": ("msr_action3d", "import_msr_action3d", ("subset",)),
    "msr-action3d-screen": ("msr_action3d", "import_msr_action3d_screen", ("subset",)),
    "utkinect": ("utkinect", "import_utkinect", ()),
    "florence3d": ("florence3d", "import_florence3d", ()),
    "kard": ("kard", "import_kard", ()),
    "nw-ucla": ("nw_ucla", "import_nw_ucla", ()),
    "pyskl": ("pyskl", "import_pyskl", ("joints", "labels")),
}


def importer(fmt: str) -> Callable[..., Any]:
    """The import function ``(src, dest, progress, **options)`` of format ``fmt``."""
    module, function, _ = IMPORTERS[fmt]
    return getattr(importlib.import_module(f"edge_app.datasets.{module}"), function)
