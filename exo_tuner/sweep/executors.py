"""Executors of a sweep: ``serial`` (this process, one task after the other) and ``dask``.

Both take the same :class:`~exo_tuner.sweep.tasks.Task` list and hand every
:class:`~exo_tuner.sweep.tasks.TaskResult` to ``on_result`` as it finishes (in task order for
``serial``, in completion order for ``dask``).

``dask`` (Dask.distributed, https://distributed.dask.org):

* no ``scheduler``: a :class:`distributed.LocalCluster` on this machine, worker *processes*
  (numba's kernels hold the GIL-free cores; threads would share one interpreter) on
  127.0.0.1, one single-threaded worker per core unless ``workers`` says otherwise, the
  dashboard on ``127.0.0.1`` (``dashboard=False`` turns it off);
* ``scheduler='tcp://host:8786'``: the workers of an existing cluster (dask-jobqueue,
  Kubernetes, SSH, ``dask scheduler`` / ``dask worker`` started by hand). Those workers must
  have this package installed.

Numba threads on the workers: each worker gets ``max(1, cores // dask_threads_on_its_host)``
numba threads, where ``cores`` is the CPU affinity of the worker process and
``dask_threads_on_its_host`` sums the task threads of every worker of that host, so that
workers × threads never exceed the cores. A LocalCluster also starts its workers with
``NUMBA_NUM_THREADS`` set to that number; on any cluster the :class:`NumbaThreads` worker
plugin records it and every task calls :func:`numba.set_num_threads` with it (the setting is
per thread, so the task thread sets it itself). ``numba_threads`` overrides the computed
value.

Fault tolerance is Dask's: a task whose worker dies is given to another worker (the
scheduler's ``distributed.scheduler.allowed-failures``, 3 by default, bounds how many
workers may die under one task before it is reported as failed, ``KilledWorker``); with a
LocalCluster the nanny restarts the dead worker process. A task that raises does not stop
the others: :func:`~exo_tuner.sweep.tasks.run_task` returns its traceback as the result.
"""

from __future__ import annotations

import os
import traceback
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from exo_sim.errors import ConfigError

from .tasks import Task, TaskResult, run_task

EXECUTORS = ("serial", "dask")
#: Above this many tasks ``executor='auto'`` chooses ``dask``.
AUTO_DASK_MIN_TASKS = 8

OnResult = Callable[[TaskResult], None]
OnIteration = Callable[[int, Any], Any]


def available_cores() -> int:
    """CPU cores this process may run on (its affinity, else ``os.cpu_count``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class SerialExecutor:
    """Run the tasks one after the other in this process (today's behaviour)."""

    name = "serial"
    dashboard_link: str | None = None
    n_workers = 1

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return "serial (this process)"

    def run(
        self, tasks: Sequence[Task], on_result: OnResult, on_iteration: OnIteration | None = None
    ) -> None:
        """Run ``tasks``; ``on_iteration(task_index, IntermediateResult)`` after every
        iteration (returning True stops that task's run)."""
        for i, task in enumerate(tasks):
            cb = None if on_iteration is None else (lambda info, i=i: on_iteration(i, info))
            on_result(run_task(task, cb))


def host_of(address: str) -> str:
    """Host part of a Dask address ``tcp://host:port``."""
    a = address.split("://", 1)[-1]
    return a.rsplit(":", 1)[0]


def numba_threads_by_host(workers: dict[str, dict], cores: dict[str, int]) -> dict[str, int]:
    """``{host: max(1, cores // task threads of the workers of that host)}``.

    ``workers``: ``Client.scheduler_info()['workers']``; ``cores``: ``{address: cores}``.
    """
    threads: dict[str, int] = {}
    host_cores: dict[str, int] = {}
    for addr, w in workers.items():
        h = host_of(addr)
        threads[h] = threads.get(h, 0) + int(w.get("nthreads", 1))
        host_cores[h] = max(host_cores.get(h, 0), int(cores.get(addr, 1)))
    return {h: max(1, host_cores[h] // max(1, threads[h])) for h in threads}


def _check_scheduler(address: str) -> str:
    if not isinstance(address, str) or "://" not in address and ":" not in address:
        raise ConfigError(
            "scheduler",
            f"= {address!r} is not a scheduler address "
            "(expected tcp://host:port, e.g. tcp://10.0.0.5:8786)",
        )
    return address if "://" in address else f"tcp://{address}"


class DaskExecutor:
    """Run the tasks on a Dask.distributed cluster (see the module docstring).

    Parameters
    ----------
    workers : int, optional
        LocalCluster worker processes (default: one per core). Not used with ``scheduler``.
    scheduler : str, optional
        Address of a running scheduler, ``tcp://host:port``.
    numba_threads : int, optional
        Numba threads per task (default: cores // task threads on the host).
    dashboard : bool
        LocalCluster: serve the dashboard on 127.0.0.1 (a free port).
    timeout : float
        Seconds to wait for the scheduler.
    """

    name = "dask"

    def __init__(
        self,
        workers: int | None = None,
        scheduler: str | None = None,
        *,
        numba_threads: int | None = None,
        dashboard: bool = True,
        timeout: float = 30.0,
    ) -> None:
        if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
            raise ConfigError("workers", f"= {workers!r} is outside the allowed range [1, inf)")
        if workers is not None and scheduler:
            raise ConfigError(
                "workers",
                "cannot be combined with scheduler: the cluster's "
                "workers are set where the cluster is started",
            )
        if numba_threads is not None and int(numba_threads) < 1:
            raise ConfigError(
                "numba_threads", f"= {numba_threads!r} is outside the allowed range [1, inf)"
            )
        self.workers = None if workers is None else int(workers)
        self.scheduler = _check_scheduler(scheduler) if scheduler else None
        self.numba_threads = numba_threads
        self.dashboard = dashboard
        self.timeout = timeout
        self.cluster: Any = None  # distributed.LocalCluster (distributed has no types)
        self.client: Any = None  # distributed.Client
        self.threads_by_host: dict[str, int] = {}

    # -- life cycle -----------------------------------------------------------------------
    def __enter__(self) -> DaskExecutor:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start the LocalCluster (or connect to the scheduler) and set up the workers."""
        if self.client is not None:
            return
        from distributed import Client, LocalCluster

        from .worker import NumbaThreads

        if self.scheduler is None:
            n = self.workers or available_cores()
            per = self.numba_threads or max(1, available_cores() // n)
            self.cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0" if self.dashboard else None,
                env={"NUMBA_NUM_THREADS": str(per)},
            )
            self.client = Client(self.cluster, timeout=self.timeout)
        else:
            try:
                self.client = Client(self.scheduler, timeout=self.timeout)
            except OSError as exc:
                raise ConfigError(
                    "scheduler",
                    f"= {self.scheduler!r}: cannot connect within {self.timeout:g} s ({exc})",
                ) from exc
            try:
                self.client.wait_for_workers(1, timeout=self.timeout)
            except TimeoutError as exc:
                self.close()
                raise ConfigError(
                    "scheduler",
                    f"= {self.scheduler!r} has no worker after "
                    f"{self.timeout:g} s (start some with `dask worker "
                    f"{self.scheduler}`)",
                ) from exc
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        cores = self.client.run(available_cores)
        self.threads_by_host = numba_threads_by_host(info, cores)
        if self.numba_threads:
            self.threads_by_host = {h: int(self.numba_threads) for h in self.threads_by_host}
        default = min(self.threads_by_host.values(), default=1)
        self.client.register_plugin(NumbaThreads(self.threads_by_host, default))

    def close(self) -> None:
        """Close the client and a LocalCluster this executor started."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    @property
    def dashboard_link(self) -> str | None:
        """The dashboard URL, when one is running."""
        if self.client is None:
            return None
        try:
            import bokeh  # noqa: F401 - the dashboard needs it
        except ImportError:
            return None
        try:
            return self.client.dashboard_link
        except Exception:  # noqa: BLE001 - no dashboard
            return None

    @property
    def n_workers(self) -> int:
        if self.client is None:
            return 0
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def describe(self) -> str:
        where = self.scheduler or "LocalCluster on 127.0.0.1"
        threads = ", ".join(f"{h}: {n}" for h, n in self.threads_by_host.items())
        return f"dask ({where}, {self.n_workers} workers, numba threads per task {threads})"

    # -- running ----------------------------------------------------------------------------
    def run(
        self, tasks: Sequence[Task], on_result: OnResult, on_iteration: OnIteration | None = None
    ) -> None:
        """Submit every task and hand each result over as it completes.

        ``on_iteration`` is not called (iterations run on the workers). A task whose future
        fails (``KilledWorker`` after ``allowed-failures`` dead workers, a task that cannot
        be unpickled there) is reported as a failed result with the Dask error.
        """
        from distributed import as_completed

        self.start()
        futures = {}
        for task in tasks:
            f = self.client.submit(
                run_task, task, key=f"exo-task-{task.key}-{uuid.uuid4().hex[:8]}", retries=0
            )
            futures[f.key] = (f, task)
        try:
            for f in as_completed([f for f, _ in futures.values()]):
                task = futures[f.key][1]
                try:
                    res = f.result()
                except Exception as exc:  # noqa: BLE001 - reported as the task's failure
                    res = TaskResult(
                        key=task.key,
                        task=task.describe(),
                        error="".join(traceback.format_exception(exc)),
                    )
                f.release()
                on_result(res)
        finally:
            for f, _ in futures.values():
                if not f.done():
                    f.cancel()


def make_executor(
    name: str = "serial",
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    n_tasks: int | None = None,
    dashboard: bool = True,
    numba_threads: int | None = None,
):
    """An executor by name: ``serial``, ``dask`` or ``auto`` (``dask`` when a scheduler is
    given or the sweep has at least :data:`AUTO_DASK_MIN_TASKS` tasks and this machine
    more than one core).

    Raises
    ------
    ConfigError
        Naming ``executor``, ``workers`` or ``scheduler``.
    """
    if name == "auto":
        big = n_tasks is not None and n_tasks >= AUTO_DASK_MIN_TASKS and available_cores() > 1
        name = "dask" if scheduler or workers or big else "serial"
    if name not in EXECUTORS:
        raise ConfigError("executor", f"= {name!r} is not one of {', '.join(EXECUTORS)}, auto")
    if name == "serial":
        if scheduler:
            raise ConfigError("scheduler", "needs executor = dask")
        if workers is not None:
            raise ConfigError("workers", "needs executor = dask")
        return SerialExecutor()
    return DaskExecutor(
        workers=workers, scheduler=scheduler, dashboard=dashboard, numba_threads=numba_threads
    )
