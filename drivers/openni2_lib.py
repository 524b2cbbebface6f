"""Loading the OpenNI2 C library through the PyPI ``openni`` bindings (shared by the ``openni2:``
backend and the optional NiTE2 tracker).

Debian's ``libopenni2-0`` ships only ``libOpenNI2.so.0`` in the multiarch lib dir (the unversioned
``libOpenNI2.so`` comes with ``-dev``), while the bindings look for ``libOpenNI2.so``; so the
library file is found here and handed to the bindings' ctypes loader. The bindings' own
``initialize(dir)`` changes the working directory while loading: this module restores it.
"""

from __future__ import annotations

import os
import sys
import sysconfig
import threading
from pathlib import Path
from types import ModuleType

from drivers.errors import BackendUnavailable

_LIB_NAMES = ("libOpenNI2.so", "libOpenNI2.so.0")
_lock = threading.Lock()

INSTALL_HINT = ("install it with 'apt-get install libopenni2-0' and "
                "'pip install edge-app[openni2]' (or set OPENNI2_REDIST64 to the folder "
                "holding libOpenNI2.so)")


def library_dirs() -> list[Path]:
    """Folders searched for libOpenNI2, in order: $OPENNI2_REDIST64, $OPENNI2_REDIST, the
    multiarch lib dir (Debian), /usr/lib, /usr/local/lib."""
    dirs = [os.environ.get("OPENNI2_REDIST64"), os.environ.get("OPENNI2_REDIST")]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs += [f"/usr/lib/{multiarch}", f"/lib/{multiarch}"]
    dirs += ["/usr/lib", "/usr/local/lib"]
    out: list[Path] = []
    for d in dirs:
        if d and Path(d) not in out:
            out.append(Path(d))
    return out


def find_library() -> Path | None:
    """The first libOpenNI2 file in library_dirs(), or None."""
    for d in library_dirs():
        for name in _LIB_NAMES:
            if (d / name).is_file():
                return d / name
    return None


def load() -> ModuleType:
    """The initialised ``openni.openni2`` module; BackendUnavailable with the remedy when the
    bindings or the C library are missing. Safe to call many times."""
    try:
        from openni import _openni2 as c_api
        from openni import openni2
    except ImportError as exc:
        raise BackendUnavailable(f"the OpenNI2 Python bindings are not installed ({exc}); "
                                 f"{INSTALL_HINT}") from None
    with _lock:
        if openni2.is_initialized():
            return openni2
        lib = find_library()
        if lib is None:
            searched = ", ".join(str(d) for d in library_dirs())
            raise BackendUnavailable(f"libOpenNI2 not found (searched {searched}); "
                                     f"{INSTALL_HINT}")
        prev = os.getcwd()
        try:
            if openni2.loaded_dll_directory is None:
                # OpenNI2 finds its Drivers/ folder relative to the library file.
                os.chdir(lib.parent)
                c_api.load_dll(str(lib))
                openni2.loaded_dll_directory = str(lib.parent)
            openni2.initialize()
        except OSError as exc:
            raise BackendUnavailable(f"{lib} could not be loaded ({exc}); {INSTALL_HINT}"
                                     ) from None
        except openni2.OpenNIError as exc:
            raise BackendUnavailable(f"OpenNI2 at {lib} failed to initialise ({exc}); are its "
                                     f"drivers in {lib.parent / 'OpenNI2' / 'Drivers'}?"
                                     ) from None
        finally:
            os.chdir(prev)
    return openni2


def drivers_dir() -> Path | None:
    """Where the loaded (or loadable) OpenNI2 looks for its device drivers."""
    lib = find_library()
    return lib.parent / "OpenNI2" / "Drivers" if lib is not None else None


def is_available() -> bool:
    """True when both the bindings and the C library can be found (nothing is loaded)."""
    if sys.modules.get("openni") is None:
        try:
            import openni  # noqa: F401
        except ImportError:
            return False
    return find_library() is not None
