"""When the control host publishes its nodes' diagnostics: in the slack of its cycles.

In the distributed graph each node publishes ``/diagnostics`` from a 1 Hz timer of its
executor. In the control host the same timers would fire inside the executor pass that
runs in a cycle's slack, and one status costs about 0.1-1 ms of Python (a
``DiagnosticArray`` of tens of key-values, percentiles of the cycle times): at 1 kHz that
is a late cycle, several times a second. The host therefore publishes them itself, one
node at a time and one *stage* of its status at a time (``diagnostics_stages()``: the inputs
polled, the status built, the counters added and the message published; the host's own
status is 0.5-1 ms of Python in all, more than any slack at 1 kHz, its stages 0.1-0.5 ms
each), each stage only when the slack left before the next deadline holds that stage's
measured cost. A status whose next stage never fits goes on anyway once the status is
:data:`OVERDUE_S` late (a bounded delay of the diagnostics, one late cycle at worst).

Pure bookkeeping over ``(node, due time, stage costs)``: no ROS here; the host passes its
nodes (anything with ``diagnostics_stages()``, a generator that yields between stages, or
only ``publish_diagnostics()``: one stage) and its clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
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
    cost_ns: float = INITIAL_COST_NS  # a whole status; the estimate of a stage not yet timed
    published: int = 0
    overdue: int = 0  # published late, a stage without the slack for it
    stage_costs: list[float] = field(default_factory=list)  # per stage, ns
    running: Iterator[None] | None = None  # the status under way
    stage: int = 0  # the next stage of it
    late: bool = False  # a stage of it ran without the slack

    def stage_cost(self) -> float:
        """The estimated cost of the next stage, ns."""
        if self.stage < len(self.stage_costs):
            return self.stage_costs[self.stage]
        return self.cost_ns

    def stages(self) -> Iterator[None]:
        make = getattr(self.node, "diagnostics_stages", None)
        return make() if make is not None else _one_stage(self.node)


def _one_stage(node: Any) -> Iterator[None]:
    """``publish_diagnostics()`` as a status of one stage."""
    node.publish_diagnostics()
    return
    yield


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
        caches); the second one's stage costs are the estimates the slack is compared
        with."""
        for e in self.entries:
            for _ in e.stages():
                pass
            costs: list[float] = []
            it, finished = e.stages(), False
            while not finished:
                finished, took = self._stage(it)
                costs.append(float(took))
            e.stage_costs = costs
            e.cost_ns = sum(costs)
            e.published += 2

    def run(self, now_ns: int, slack_ns: float | None = None) -> bool:
        """Run one stage of a due node's status: of the first due (or under way) whose next
        stage ``slack_ns`` (None: unbounded) holds, else of the first one :data:`OVERDUE_S`
        late; True if a stage ran.

        A node whose status, or the next stage of it, never fits does not hold up the
        others: each is due on its own period, and several statuses may be under way."""
        if now_ns < self._first_due:
            return False
        chosen, late = None, False
        overdue_ns = OVERDUE_S * 1e9
        for e in sorted(self.entries, key=lambda e: e.due_ns):
            if now_ns < e.due_ns:
                break
            if slack_ns is None or e.stage_cost() * COST_MARGIN <= slack_ns:
                chosen = e
                break
            if chosen is None and now_ns - e.due_ns >= overdue_ns:
                chosen, late = e, True  # unless a later due one fits
        if chosen is None:
            return False
        if chosen.running is None:
            chosen.running, chosen.late = chosen.stages(), False
        self._advance(chosen, now_ns, late)
        return True

    def _stage(self, it: Iterator[None]) -> tuple[bool, int]:
        """Run the next stage of the status ``it``: (True if it was the last, ns it took)."""
        t0 = self.clock()
        try:
            next(it)
        except StopIteration:
            return True, self.clock() - t0
        return False, self.clock() - t0

    def _advance(self, e: _Entry, now_ns: int, late: bool) -> None:
        """Run the next stage of ``e``'s status; on its last, book the publication."""
        e.late = e.late or late
        finished, took = self._stage(e.running)
        if e.stage < len(e.stage_costs):
            e.stage_costs[e.stage] += COST_GAIN * (took - e.stage_costs[e.stage])
        else:
            e.stage_costs.append(float(took))
        e.stage += 1
        if not finished:
            return
        e.cost_ns = sum(e.stage_costs[:e.stage])
        e.running, e.stage = None, 0
        e.published += 1
        if e.late:
            e.overdue += 1
        e.due_ns += e.period_ns
        if e.due_ns <= now_ns:  # far behind (a stall): next period from now
            e.due_ns = now_ns + e.period_ns
        self._first_due = self._earliest()

    def run_due(self, now_ns: int) -> int:
        """Publish every node that is due, whole (lockstep's executor pass); return how
        many."""
        before = sum(e.published for e in self.entries)
        while self.run(now_ns):
            pass
        return sum(e.published for e in self.entries) - before

    def overdue(self) -> int:
        """Publications made without the slack for them (each a possibly late cycle)."""
        return sum(e.overdue for e in self.entries)
