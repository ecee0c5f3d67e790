"""Progress of a sweep on stderr: tasks done / total, evaluations/s, time left, dashboard."""

from __future__ import annotations

import sys
import time
from typing import TextIO

from .tasks import TaskResult


def _hms(seconds: float) -> str:
    s = int(round(max(seconds, 0.0)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class SweepProgress:
    """One throttled progress line per update (a new line each time: logs stay readable).

    Parameters
    ----------
    total : int
        Tasks of the sweep.
    skipped : int
        Tasks already finished (resume); counted as done, not in the rates.
    quiet : bool
        Print nothing (CI).
    every : float
        Least interval between two lines, s (the last task always prints).
    """

    def __init__(
        self,
        total: int,
        skipped: int = 0,
        *,
        quiet: bool = False,
        every: float = 2.0,
        stream: TextIO | None = None,
        label: str = "sweep",
    ):
        self.total, self.skipped, self.quiet, self.every = total, skipped, quiet, every
        self.stream = stream or sys.stderr
        self.label = label
        self.t0 = time.perf_counter()
        self.done = 0
        self.failed = 0
        self.nfev = 0
        self.last = -1e9

    def say(self, text: str) -> None:
        """A line of its own (unless quiet)."""
        if not self.quiet:
            self.stream.write(text + "\n")
            self.stream.flush()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    @property
    def rate(self) -> float:
        """Evaluations per second of the tasks run by this session."""
        return self.nfev / self.elapsed if self.elapsed > 0 else 0.0

    def eta(self) -> float | None:
        """Seconds left: the remaining tasks at this session's mean time per task."""
        if self.done == 0:
            return None
        left = self.total - self.skipped - self.done
        return left * self.elapsed / self.done

    def line(self) -> str:
        n = self.skipped + self.done
        eta = self.eta()
        parts = [f"{self.label}: {n}/{self.total} tasks"]
        if self.skipped:
            parts[0] += f" ({self.skipped} from a previous run)"
        if self.failed:
            parts.append(f"{self.failed} failed")
        parts.append(f"{self.rate:,.0f} evaluations/s")
        parts.append(f"{_hms(self.elapsed)} elapsed")
        parts.append("ETA " + ("-" if eta is None else _hms(eta)))
        return ", ".join(parts)

    def update(self, result: TaskResult) -> None:
        """Count one finished task and print a line if due."""
        self.done += 1
        self.nfev += int(result.nfev)
        if not result.ok:
            self.failed += 1
            first = (result.error or "").strip().splitlines()[-1:] or [""]
            self.say(
                f"{self.label}: task failed: {result.task.get('algorithm')} seed "
                f"{result.task.get('seed')}: {first[0]}"
            )
        now = time.perf_counter()
        last = self.skipped + self.done >= self.total
        if now - self.last >= self.every or last:
            self.last = now
            self.say(self.line())
