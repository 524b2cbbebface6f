"""Where independent pieces of work run: in this process one after another (the default), or
as tasks of a ``dask.distributed`` cluster (``--jobs N``: a local cluster of N worker
processes; ``--cluster ADDRESS``: an existing scheduler). One code path: every caller maps a
function over its items with :meth:`Engine.map`, and only the engine knows where they run."""

from edge_app.parallel.engine import (
    EXTRA,
    SERIAL,
    Engine,
    EngineOptions,
    Shared,
    add_engine_options,
    engine_options,
)
from edge_app.parallel.errors import ParallelError

__all__ = ["EXTRA", "SERIAL", "Engine", "EngineOptions", "ParallelError", "Shared",
           "add_engine_options", "engine_options"]
