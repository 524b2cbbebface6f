"""Load a pickle that may hold only plain containers, numbers, strings and numpy arrays.

A pickle can call any importable callable while loading; this unpickler resolves only the
globals numpy arrays need and refuses the rest before anything runs.
"""

from __future__ import annotations

import importlib
import pickle
from pathlib import Path
from typing import Any

from edge_app.errors import ImportFormatError, UnsafePickleError

ALLOWED: frozenset[tuple[str, str]] = frozenset({
    # ndarray.__reduce__ (protocols 2-4) and __reduce_ex__(5), numpy 1.x and 2.x module names
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("collections", "OrderedDict"),
    # protocol 2 (mmcv.dump's default, so most PySKL files) writes bytes as encode(str, 'latin1')
    ("_codecs", "encode"),
})


class RestrictedUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` whose ``find_class`` allows only ``ALLOWED``."""

    source = "<pickle>"

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED:
            raise UnsafePickleError(
                f"{self.source}: the pickle asks for {module}.{name}, refused (nothing was run); "
                "only plain containers, numbers, strings and numpy arrays are allowed. "
                "If you trust the file, re-save it as plain data (dicts, lists, ndarrays)")
        if module.startswith("numpy.core."):
            try:  # numpy >= 2 moved numpy.core to numpy._core (the old name warns)
                return getattr(importlib.import_module("numpy._core." + module[11:]), name)
            except ImportError:
                pass
        return super().find_class(module, name)


def safe_load(path: Path) -> Any:
    """Unpickle ``path`` with ``RestrictedUnpickler``; a clear error when it is no pickle."""
    path = Path(path)
    if not path.is_file():
        raise ImportFormatError(f"{path}: no such file; expected a PySKL annotation pickle "
                                "(.pkl)")
    with path.open("rb") as f:
        unpickler = RestrictedUnpickler(f)
        unpickler.source = str(path)
        try:
            return unpickler.load()
        except UnsafePickleError:
            raise
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError,
                IndexError, KeyError) as exc:
            raise ImportFormatError(f"{path}: not a readable pickle ({type(exc).__name__}: "
                                    f"{exc}); expected a PySKL annotation pickle") from None
