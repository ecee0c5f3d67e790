"""When the control host publishes its nodes' diagnostics: in the slack of its cycles.

In the distributed graph each node publishes ``/diagnostics`` from a 1 Hz timer of its
executor. In the control host the same timers would fire inside the executor pass that
runs in a cycle's slack, and one status costs about 0.1-1 ms of Python (a
``DiagnosticArray`` of tens of key-values, percentiles of the cycle times): at 1 kHz that
is a late cycle, several times a second. The host therefore publishes them itself, one
node at a time, only when the slack left before the next deadline holds that node's
measured cost; a node whose status never fits is published anyway once it is
:data:`OVERDUE_S` late (a bounded delay of the diagnostics, one late cycle at worst).

Pure bookkeeping over ``(node, due time, cost)``: no ROS here; the host passes its nodes
(anything with ``publish_diagnostics()``) and its clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

#: A status this late is published whatever the slack, s.
OVERDUE_S = 2.0
#: The cost assumed for a node before its first publication (:meth:`prime`), ns.
INITIAL_COST_NS = 1_000_000
#: Weight of the newest measurement in the cost estimate (exponential average).
COST_GAIN = 0.3
#: The slack must hold this multiple of the estimated cost.
COST_MARGIN = 1.15


@dataclass
class _Entry:
    node: Any
    period_ns: int
    due_ns: int
    cost_ns: float = INITIAL_COST_NS
    published: int = 0
    overdue: int = 0  # published late, without the slack for it


class DiagnosticsSchedule:
    """Round-robin of the hosted nodes' diagnostics, each every ``diagnostics_period_s``.

    Parameters
    ----------
    nodes : sequence
        Objects with ``publish_diagnostics()`` and ``diagnostics_period_s`` (s).
    now_ns : int
        The clock's current value (ns); the first publications are spread over the first
        period, one node after the other.
    clock : callable
        The clock (ns), default ``time.monotonic_ns``.
    """

    def __init__(self, nodes: Sequence[Any], now_ns: int,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.clock = clock
        n = max(len(nodes), 1)
        self.entries = []
        for i, node in enumerate(nodes):
            period = int(getattr(node, "diagnostics_period_s", 1.0) * 1e9)
            self.entries.append(_Entry(node, period, now_ns + period * (i + 1) // n))
        self._first_due = self._earliest()

    def _earliest(self) -> float:
        """The earliest due time (ns; inf without nodes): the loops' one comparison per
        cycle while nothing is due."""
        return min((e.due_ns for e in self.entries), default=float("inf"))

    def prime(self) -> None:
        """Publish every node's diagnostics now, twice, before the loop starts: the first
        status of a node can cost much more than the next ones (a PID's stability check,
        caches); the second one's cost is the estimate the slack is compared with."""
        for e in self.entries:
            e.node.publish_diagnostics()
            t0 = self.clock()
            e.node.publish_diagnostics()
            e.cost_ns = float(self.clock() - t0)
            e.published += 2

    def run(self, now_ns: int, slack_ns: float | None = None) -> bool:
        """Publish one due node's diagnostics: the first due whose cost ``slack_ns`` (None:
        unbounded) holds, else the first one :data:`OVERDUE_S` late; True if one was.

        A node whose status never fits does not hold up the others (each is due on its own
        period)."""
        if now_ns < self._first_due:
            return False
        chosen, late = None, False
        overdue_ns = OVERDUE_S * 1e9
        for e in sorted(self.entries, key=lambda e: e.due_ns):
            if now_ns < e.due_ns:
                break
            if slack_ns is None or e.cost_ns * COST_MARGIN <= slack_ns:
                chosen = e
                break
            if chosen is None and now_ns - e.due_ns >= overdue_ns:
                chosen, late = e, True  # unless a later due one fits
        if chosen is None:
            return False
        e = chosen
        t0 = self.clock()
        e.node.publish_diagnostics()
        took = self.clock() - t0
        e.cost_ns += COST_GAIN * (took - e.cost_ns)
        e.published += 1
        if late:
            e.overdue += 1
        e.due_ns += e.period_ns
        if e.due_ns <= now_ns:  # far behind (a stall): next period from now
            e.due_ns = now_ns + e.period_ns
        self._first_due = self._earliest()
        return True

    def run_due(self, now_ns: int) -> int:
        """Publish every node that is due (lockstep's executor pass); return how many."""
        n = 0
        while self.run(now_ns):
            n += 1
        return n

    def overdue(self) -> int:
        """Publications made without the slack for them (each a possibly late cycle)."""
        return sum(e.overdue for e in self.entries)
