"""Tuning sweeps: many independent tuning runs, serially or on a Dask.distributed cluster.

A sweep is data: a list of :class:`Task` ``(problem, algorithm, seed, budget)``. An executor
runs it (:class:`SerialExecutor` in this process, :class:`DaskExecutor` on a LocalCluster or
a cluster's scheduler); :func:`run_tasks` adds the results folder (one JSON per task, written
atomically; a second run in the same folder only runs the missing tasks) and progress.
:func:`~exo_tuner.sweep.spec.load_sweep` reads a sweep file for ``exo-tune sweep`` and
:func:`~exo_tuner.sweep.report.write_report` writes
its summary, ANOVA tables and convergence figures. See ``docs/tuning.md`` (sweeps) and
``docs/scaling.md``.

No ROS import; :mod:`distributed` is imported only by the Dask executor.
"""

from .executors import EXECUTORS, DaskExecutor, SerialExecutor, available_cores, make_executor
from .runner import SweepRun, run_tasks
from .store import ResultStore, write_json_atomic
from .tasks import ProblemSpec, Task, TaskResult, run_task

__all__ = [
    "EXECUTORS",
    "DaskExecutor",
    "ProblemSpec",
    "ResultStore",
    "SerialExecutor",
    "SweepRun",
    "Task",
    "TaskResult",
    "available_cores",
    "make_executor",
    "run_task",
    "run_tasks",
    "write_json_atomic",
]
