"""Where the graph build's tasks run: in this process, or on a Dask cluster.

The heavy steps of :func:`kinesics.graph.build_graph` are maps of a pure function over a list of
items (frame ranges, window pairs) with one large read-only argument (the screen). An engine
runs such a map and returns the results in the order of the items, so the build's result never
depends on where, in what order or on how many workers the tasks ran:

* :class:`LocalEngine` runs them here, one after the other (no extra dependency);
* :class:`DaskEngine` sends the shared argument once to every worker
  (``Client.scatter(..., broadcast=True)``) and the items as tasks (``Client.map``), then
  gathers the results in order. Dask is the optional extra ``kinesics[dask]``.

:func:`open_engine` makes the engine the command-line options ask for: ``workers=N`` starts a
:class:`distributed.LocalCluster` of ``N`` single-threaded worker processes on this machine,
``scheduler=ADDRESS`` connects to an existing cluster; neither: in process.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from kinesics.errors import GraphError


class LocalEngine:
    """Runs every task in this process, in order."""

    name = "local"
    workers = 1

    def __init__(self, progress: Callable[[str], None] | None = None):
        self.progress = progress
        self.seconds: dict[str, float] = {}

    def map(self, fn: Callable, shared: Any, items: Sequence, what: str = "tasks") -> list:
        """``[fn(shared, item) for item in items]``."""
        t0 = time.perf_counter()
        out = []
        step = max(1, len(items) // 10)
        for n, item in enumerate(items, 1):
            out.append(fn(shared, item))
            if self.progress is not None and len(items) > 4 and (n % step == 0
                                                                 or n == len(items)):
                self.progress(f"{what}: {n}/{len(items)}")
        self.seconds[what] = self.seconds.get(what, 0.0) + time.perf_counter() - t0
        return out


class DaskEngine:
    """Runs tasks on a Dask cluster through a :class:`distributed.Client`.

    Parameters
    ----------
    client : distributed.Client
    progress : callable(str), optional
    """

    name = "dask"

    def __init__(self, client, progress: Callable[[str], None] | None = None):
        self.client = client
        self.progress = progress
        self.seconds: dict[str, float] = {}

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def map(self, fn: Callable, shared: Any, items: Sequence, what: str = "tasks") -> list:
        """The results of ``fn(shared, item)`` for every item, in order; ``shared`` is sent
        once to every worker."""
        from distributed import as_completed

        t0 = time.perf_counter()
        if not items:
            return []
        big = self.client.scatter(shared, broadcast=True, hash=False)
        futures = [self.client.submit(fn, big, item, pure=False) for item in items]
        done = 0
        step = max(1, len(items) // 10)
        for _ in as_completed(futures):
            done += 1
            if self.progress is not None and len(items) > 4 and (done % step == 0
                                                                 or done == len(items)):
                self.progress(f"{what}: {done}/{len(items)} on {self.workers} workers")
        out = self.client.gather(futures)
        del big
        self.seconds[what] = self.seconds.get(what, 0.0) + time.perf_counter() - t0
        return out


@contextlib.contextmanager
def open_engine(workers: int | None = None, scheduler: str | None = None,
                progress: Callable[[str], None] | None = None) -> Iterator:
    """The engine for ``--workers N`` / ``--scheduler ADDRESS`` (neither: in process).

    Raises
    ------
    GraphError
        Both given, a bad count, Dask not installed (``pip install 'kinesics[dask]'``), or no
        scheduler at the address.
    """
    if workers is not None and scheduler is not None:
        raise GraphError("give --workers (a local Dask cluster) or --scheduler (an existing "
                         "one), not both")
    if workers is None and scheduler is None:
        yield LocalEngine(progress)
        return
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise GraphError(f"workers must be a positive integer, got {workers!r}")
    try:
        import distributed
    except ImportError:
        raise GraphError("running the build on Dask needs the optional dependency: pip install "
                         "'kinesics[dask]' (or run without --workers / --scheduler)") from None
    with contextlib.ExitStack() as stack:
        if scheduler is not None:
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout="10s"))
            except (OSError, TimeoutError, ValueError) as exc:
                raise GraphError(f"cannot reach a Dask scheduler at {scheduler!r} ({exc}); "
                                 "start one (dask scheduler) or check the address") from None
        else:
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=None, memory_limit=0, silence_logs=40))
            client = stack.enter_context(distributed.Client(cluster))
        yield DaskEngine(client, progress)
