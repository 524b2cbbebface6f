"""The engine: ``Engine.map(fn, items, shared)`` runs ``fn(shared, item)`` for every item and
returns the results in item order, in this process (``SERIAL``) or on a dask cluster.

On a cluster, ``shared`` (the samples, their prepared rows or descriptors: what every task
reads) is sent once to every worker (``Client.scatter(..., broadcast=True)``) and each task
gets it from there; ``fn`` and the items travel with each task, so they should be small (a
module-level function, indices). Data that many ``map`` calls read is sent once with
:meth:`Engine.share` and given to each of them as the :class:`Shared` handle. Tasks must be
deterministic functions of their arguments: the results are then those of the serial run,
whatever worker ran which task. ``dask.distributed`` is imported only when a cluster is asked
for (the optional extra ``cluster``)."""

from __future__ import annotations

import argparse
import logging
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from edge_app import progress
from edge_app.parallel.errors import ParallelError

T = TypeVar("T")
R = TypeVar("R")

EXTRA = "pip install 'edge-app[cluster]'"  # what installs dask[distributed]
CONNECT_TIMEOUT_S = 20


@dataclass(frozen=True)
class EngineOptions:
    """``jobs``: worker processes of a local cluster (1 thread each); ``cluster``: the address
    of a running scheduler (``tcp://host:8786``); neither: serial, in this process."""

    jobs: int | None = None
    cluster: str | None = None

    @property
    def distributed(self) -> bool:
        return self.jobs is not None or self.cluster is not None

    def describe(self) -> str:
        if self.cluster is not None:
            return f"the dask cluster at {self.cluster}"
        if self.jobs is not None:
            return f"a local dask cluster of {self.jobs} worker process{'es' * (self.jobs > 1)}"
        return "this process"


@dataclass(frozen=True)
class Shared:
    """Data sent once to every worker (:meth:`Engine.share`) for many :meth:`Engine.map`
    calls: serially the data itself, on a cluster its future there (released when this
    handle is dropped or the engine closes)."""

    data: Any = field(repr=False)


class Engine:
    """Runs independent tasks where :class:`EngineOptions` say. A context manager: entering
    starts the local cluster or connects to the scheduler (nothing for a serial engine), leaving
    closes them; ``close()`` is safe twice."""

    def __init__(self, options: EngineOptions = EngineOptions(), show: bool = True) -> None:
        self.options = options
        self.show = show
        self._client: Any = None
        self._cluster: Any = None

    @property
    def distributed(self) -> bool:
        return self.options.distributed

    def __enter__(self) -> Engine:
        if self.distributed and self._client is None:
            self._start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start(self) -> None:
        distributed = _import_distributed()
        logging.getLogger("distributed").setLevel(logging.WARNING)  # not its INFO chatter
        if self.options.cluster is not None:
            try:
                self._client = distributed.Client(self.options.cluster,
                                                  timeout=f"{CONNECT_TIMEOUT_S}s",
                                                  set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise ParallelError(f"--cluster {self.options.cluster}: no dask scheduler "
                                    f"answers there ({exc}); start one with 'dask scheduler' "
                                    "and workers with 'dask worker ADDRESS', or use --jobs N "
                                    "for a local cluster") from None
            return
        progress.stage(f"starting {self.options.describe()}", self.show)
        self._cluster = distributed.LocalCluster(
            n_workers=self.options.jobs, threads_per_worker=1, processes=True,
            dashboard_address=None, silence_logs=logging.ERROR)
        self._client = distributed.Client(self._cluster, set_as_default=False)

    def close(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def _started(self) -> Any:
        """The client (a distributed engine's), or the error saying how to start it."""
        if self._client is None:
            raise ParallelError(f"the engine for {self.options.describe()} is not started; use "
                                "it as a context manager ('with Engine(...) as engine:')")
        return self._client

    def slots(self) -> int:
        """How many tasks run at once: 1 serially, else the cluster's worker threads."""
        if not self.distributed:
            return 1
        return max(1, sum(self._started().nthreads().values()))

    def share(self, data: Any) -> Shared:
        """``data`` sent once to every worker, for the ``map`` calls given the handle."""
        if not self.distributed:
            return Shared(data)
        [future] = self._started().scatter([data], broadcast=True, hash=False)
        return Shared(future)

    def map(self, fn: Callable[[Any, T], R], items: Sequence[T], shared: Any = None,
            label: str = "task", show: bool | None = None) -> list[R]:
        """``[fn(shared, item) for item in items]``, in item order (``shared``: the data, or
        a :class:`Shared` handle of data sent before). On a cluster a bar counts the finished
        tasks (``show``: None the engine's choice; serially the callers report their own
        progress); a task's error is raised here, as it was raised there, and the other tasks
        are cancelled."""
        if not self.distributed:
            data = shared.data if isinstance(shared, Shared) else shared
            return [fn(data, item) for item in items]
        self._started()
        return self._map_distributed(fn, items, shared, label,
                                     self.show if show is None else show)

    def _map_distributed(self, fn: Callable[[Any, T], R], items: Sequence[T], shared: Any,
                         label: str, show: bool) -> list[R]:
        from distributed import as_completed

        client = self._client
        owned = not isinstance(shared, Shared)
        if owned:
            [data] = client.scatter([shared], broadcast=True, hash=False)
        else:
            data = shared.data
        token = uuid.uuid4().hex[:8]
        futures = [client.submit(fn, data, item, key=f"{label}-{token}-{i}", pure=False)
                   for i, item in enumerate(items)]
        try:
            with progress.bar(len(futures), label, "task", show) as bar:
                for future in as_completed(futures, loop=client.loop):
                    if future.status == "error":
                        future.result()  # raises the task's own exception
                    bar.update(1)
            return [f.result() for f in futures]
        finally:
            client.cancel([*futures, data] if owned else futures)


SERIAL = Engine()
"""The in-process engine (no options): what callers use when given no engine."""


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ParallelError(f"--jobs/--cluster need dask.distributed, which is not installed: "
                            f"{EXTRA}") from None
    return distributed


def _dask_present() -> None:
    try:
        _import_distributed()
    except ParallelError:
        raise argparse.ArgumentTypeError(f"needs dask.distributed, which is not installed: "
                                         f"{EXTRA}") from None


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a number of worker processes ≥ 1")
    _dask_present()
    return n


def _address(text: str) -> str:
    if "://" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: give the scheduler's address as "
                                         "tcp://HOST:PORT (dask scheduler prints it)")
    _dask_present()
    return text


def add_engine_options(p: argparse.ArgumentParser) -> None:
    """``--jobs N`` and ``--cluster ADDRESS`` (one or the other; neither: serial)."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                       help="run the independent pieces (folds, auto's candidates × inner "
                            "folds, stream training's decodings of its held-out streams) on "
                            "a local dask cluster of N worker processes (needs "
                            f"{EXTRA}); default: one after another in this process")
    group.add_argument("--cluster", type=_address, default=None, metavar="ADDRESS",
                       help="run them on the dask cluster whose scheduler is at ADDRESS "
                            "(tcp://host:8786); its workers must import this edge-app")


def engine_options(args: argparse.Namespace) -> EngineOptions:
    """The engine ``add_engine_options`` asked for."""
    return EngineOptions(getattr(args, "jobs", None), getattr(args, "cluster", None))
