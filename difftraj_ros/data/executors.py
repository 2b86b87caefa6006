"""Where dataset solves run: a local process pool or a Dask cluster, behind one interface.

Both are context managers with ``map_unordered(fn, items)``, which yields ``fn(item)`` for each
item in completion order. ``fn`` and the items must be picklable (a top-level function or a
``functools.partial`` of one). Workers are long-lived, so per-process caches (the compiled
cvxpy sub-problem) are built once per worker, not once per task.
"""

import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from itertools import islice
from multiprocessing import get_context

DASK_HINT = "the Dask scheduler needs dask.distributed: pip install 'dask[distributed]'"


class LocalExecutor:
    """``workers`` processes on this machine (default ``os.cpu_count()``); 1 runs in-process.

    Processes are spawned (not forked), so they are safe next to threads of the parent.
    At most ``2 * workers`` tasks are in flight, so memory stays flat for any number of items.
    """

    def __init__(self, workers=None):
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self._pool = None

    def __enter__(self):
        if self.workers > 1:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=get_context("spawn"))
        return self

    def __exit__(self, *exc_info):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map_unordered(self, fn, items):
        if self._pool is None:  # in-process: easy to debug and profile
            yield from map(fn, items)
            return
        items = iter(items)
        pending = {self._pool.submit(fn, item) for item in islice(items, 2 * self.workers)}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            pending |= {self._pool.submit(fn, item) for item in islice(items, len(done))}
            for future in done:
                yield future.result()


class DaskExecutor:
    """Tasks on a Dask cluster: ``address`` is a scheduler address (``"tcp://host:8786"``) or
    anything ``dask.distributed.Client`` accepts, such as a ``LocalCluster``."""

    def __init__(self, address):
        self.address = address
        self._client = None

    def __enter__(self):
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ImportError(DASK_HINT) from exc
        self._client = Client(self.address)
        return self

    def __exit__(self, *exc_info):
        self._client.close()
        self._client = None

    def map_unordered(self, fn, items):
        from dask.distributed import as_completed

        # pure=False: every item is a fresh task; each result is released once yielded.
        for future in as_completed(self._client.map(fn, list(items), pure=False)):
            yield future.result()
