"""Run a list of tasks on an executor, with an optional results folder (resume)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from .progress import SweepProgress
from .store import ResultStore
from .tasks import Task, TaskResult


@dataclass
class SweepRun:
    """Outcome of :func:`run_tasks`: every task's result, in task order."""

    tasks: list[Task]
    results: list[TaskResult]
    skipped: int = 0
    ran: int = 0
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    executor: str = ""
    dashboard: str | None = None

    @property
    def failed(self) -> list[TaskResult]:
        return [r for r in self.results if not r.ok]

    @property
    def nfev(self) -> int:
        return sum(r.nfev for r in self.results)


def run_tasks(
    tasks: Sequence[Task],
    executor,
    *,
    out_dir=None,
    quiet: bool = False,
    progress: SweepProgress | None = None,
    on_iteration=None,
    label: str = "sweep",
) -> SweepRun:
    """Run ``tasks`` (duplicates by :attr:`Task.key` once) and return their results.

    Parameters
    ----------
    tasks : sequence of Task
    executor : SerialExecutor or DaskExecutor
        Started on demand; not closed here.
    out_dir : path, optional
        Results folder: each result is written to ``out_dir/tasks/<key>.json`` as soon as it
        arrives, and tasks whose result is already there are not run again (resume).
    quiet : bool
        No progress lines.
    on_iteration : callable, optional
        Passed to the executor (serial only): ``on_iteration(index, IntermediateResult)``,
        ``index`` into ``tasks``.
    """
    import time

    t0 = time.perf_counter()
    unique: dict[str, Task] = {}
    for t in tasks:
        unique.setdefault(t.key, t)
    store = ResultStore(out_dir) if out_dir is not None else None
    done: dict[str, TaskResult] = {}
    notes: list[str] = []
    if store is not None:
        done, notes = store.load(unique.values())
    todo = [t for k, t in unique.items() if k not in done]
    prog = progress or SweepProgress(len(unique), len(done), quiet=quiet, label=label)
    for n in notes:
        prog.say(f"{label}: {n}")
    if done and store is not None:
        prog.say(
            f"{label}: skipped {len(done)} of {len(unique)} tasks already finished in "
            f"{store.dir}; running the {len(todo)} missing"
        )
    if todo:
        if hasattr(executor, "start"):
            executor.start()
        prog.t0 = time.perf_counter()  # rates and ETA over the tasks, not the cluster start
        prog.say(f"{label}: {len(todo)} tasks on {executor.describe()}")
        link = getattr(executor, "dashboard_link", None)
        if link:
            prog.say(f"{label}: Dask dashboard {link}")
    index = {id(t): i for i, t in enumerate(tasks)}

    def on_result(res: TaskResult) -> None:
        if store is not None:
            store.save(res)
        done[res.key] = res
        prog.update(res)

    it = None
    if on_iteration is not None:

        def it(i, info):
            return on_iteration(index[id(todo[i])], info)

    executor.run(todo, on_result, it)
    return SweepRun(
        tasks=list(tasks),
        results=[done[t.key] for t in tasks],
        skipped=len(unique) - len(todo),
        ran=len(todo),
        notes=notes,
        wall_time=time.perf_counter() - t0,
        executor=executor.name,
        dashboard=getattr(executor, "dashboard_link", None),
    )
