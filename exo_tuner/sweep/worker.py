"""Dask worker set-up: :class:`NumbaThreads`, the plugin that gives each task its numba
threads (see :mod:`exo_tuner.sweep.executors`). Imports :mod:`distributed`."""

from __future__ import annotations

import os

from distributed import WorkerPlugin

from .executors import host_of
from .tasks import set_worker_numba_threads


class NumbaThreads(WorkerPlugin):
    """Dask worker plugin: the numba threads each task of the worker uses.

    Parameters
    ----------
    by_host : dict
        ``{host: threads}``; a worker on a host not listed (one that joined later) uses
        ``default``.
    default : int
    """

    idempotent = False
    name = "exo-numba-threads"

    def __init__(self, by_host: dict[str, int], default: int = 1) -> None:
        self.by_host, self.default = dict(by_host), int(default)

    def setup(self, worker) -> None:
        host = host_of(worker.address)
        n = self.by_host.get(host, self.default)
        set_worker_numba_threads(n)
        os.environ["NUMBA_NUM_THREADS"] = str(n)  # if numba is not imported yet there
        worker.exo_numba_threads = n

    def teardown(self, worker) -> None:
        set_worker_numba_threads(None)
