"""A results folder: one JSON per task under ``tasks/``, written atomically.

A result file is written to a temporary file in the same folder, flushed to disk and renamed
over its final name (:func:`os.replace`, atomic on POSIX), so a sweep killed at any moment
leaves either the whole file or none. :meth:`ResultStore.load` reads back only files that
parse and whose recorded task is exactly the task asked for; anything else (a stray
temporary file, a file of another task layout) is not a result and the task runs again.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .tasks import Task, TaskResult


def write_json_atomic(path: Path, obj) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (temporary file + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1, allow_nan=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


class ResultStore:
    """The ``tasks/`` folder of a sweep's output directory."""

    def __init__(self, out_dir) -> None:
        self.out_dir = Path(out_dir)
        self.dir = self.out_dir / "tasks"

    def path(self, task: Task) -> Path:
        return self.dir / f"{task.key}.json"

    def save(self, result: TaskResult) -> Path:
        """Write one result (atomically)."""
        return write_json_atomic(self.dir / f"{result.key}.json", result.to_json())

    def load(self, tasks: Iterable[Task]) -> tuple[dict[str, TaskResult], list[str]]:
        """Finished results of ``tasks`` already in the folder.

        Returns
        -------
        done : dict
            ``{task.key: TaskResult}`` of the tasks with a valid result file. The result of
            a task that raised is not reused: it runs again (a fixed bug needs no new
            folder).
        notes : list of str
            Files that were present but not used, and why.
        """
        done: dict[str, TaskResult] = {}
        notes: list[str] = []
        for task in tasks:
            p = self.path(task)
            if not p.exists():
                continue
            try:
                d = json.loads(p.read_text())
                res = TaskResult.from_json(d)
            except (OSError, ValueError, TypeError, KeyError) as exc:
                notes.append(f"{p.name}: unreadable ({type(exc).__name__}: {exc}); re-run")
                continue
            if res.key != task.key or d.get("task") != task.describe():
                notes.append(f"{p.name}: records another task; re-run")
                continue
            if not res.ok:
                notes.append(f"{p.name}: the task raised last time; re-run")
                continue
            done[task.key] = res
        return done, notes
