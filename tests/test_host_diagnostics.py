"""The control host's diagnostics schedule (exo_ros.host_diagnostics), on a simulated clock."""

from __future__ import annotations

from exo_ros.host_diagnostics import COST_MARGIN, OVERDUE_S, DiagnosticsSchedule

MS = 1_000_000
S = 1_000_000_000


class Clock:
    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t


class FakeNode:
    """A node whose status costs ``cost_ns`` on the clock (its first one ``first_ns``)."""

    def __init__(self, clock: Clock, name: str, cost_ns: int, first_ns: int | None = None):
        self.clock, self.name, self.cost_ns = clock, name, cost_ns
        self.first_ns = cost_ns if first_ns is None else first_ns
        self.diagnostics_period_s = 1.0
        self.times: list[int] = []

    def publish_diagnostics(self) -> None:
        self.times.append(self.clock.t)
        self.clock.t += self.first_ns if len(self.times) == 1 else self.cost_ns


def run_cycles(sched: DiagnosticsSchedule, clock: Clock, seconds: float, slack_ns: int,
               period_ns: int = MS) -> None:
    """A 1 kHz loop: each cycle offers ``slack_ns`` to the schedule once."""
    end = clock.t + int(seconds * S)
    while clock.t < end:
        start = clock.t
        sched.run(clock.t, slack_ns)
        clock.t = max(clock.t, start + period_ns)


def test_each_node_once_per_period_when_the_slack_holds_it():
    clock = Clock()
    nodes = [FakeNode(clock, f"n{i}", 200_000) for i in range(7)]
    sched = DiagnosticsSchedule(nodes, clock.t, clock=clock)
    sched.prime()
    run_cycles(sched, clock, 10.0, slack_ns=600_000)
    for node in nodes:
        assert len(node.times) == 2 + 10  # primed twice, then once per second
        gaps = [b - a for a, b in zip(node.times[2:], node.times[3:], strict=False)]
        assert all(abs(g - S) <= MS for g in gaps)  # on its period, to the cycle
    assert sched.overdue() == 0


def test_a_status_that_never_fits_does_not_hold_up_the_others():
    """The host's own status (too long for any slack) is due first; the others are still
    published on time, and it goes out once OVERDUE_S late, counted."""
    clock = Clock()
    big = FakeNode(clock, "host", 900_000)
    small = [FakeNode(clock, f"n{i}", 200_000) for i in range(3)]
    sched = DiagnosticsSchedule([big, *small], clock.t, clock=clock)
    sched.prime()
    run_cycles(sched, clock, 10.0, slack_ns=600_000)
    for node in small:
        assert len(node.times) == 2 + 10
    assert 900_000 * COST_MARGIN > 600_000
    published_late = len(big.times) - 2
    assert published_late >= 10 / (1 + OVERDUE_S) - 1
    assert sched.overdue() == published_late
    late_gaps = [b - a for a, b in zip(big.times[2:], big.times[3:], strict=False)]
    assert all(g >= OVERDUE_S * S for g in late_gaps)


def test_prime_measures_the_second_status_not_the_first():
    """A PID's first status runs its stability check (milliseconds); the estimate is the
    second one's cost, so the next ones fit the slack."""
    clock = Clock()
    pid = FakeNode(clock, "pid", 200_000, first_ns=20 * MS)
    sched = DiagnosticsSchedule([pid], clock.t, clock=clock)
    sched.prime()
    assert sched.entries[0].cost_ns == 200_000
    run_cycles(sched, clock, 3.0, slack_ns=300_000)
    assert len(pid.times) == 2 + 3 and sched.overdue() == 0


def test_lockstep_run_due_publishes_every_due_node():
    clock = Clock()
    nodes = [FakeNode(clock, f"n{i}", 100_000) for i in range(4)]
    sched = DiagnosticsSchedule(nodes, clock.t, clock=clock)
    clock.t += 5 * S  # a long pass without a look: all due, far behind
    assert sched.run_due(clock.t) == 4
    assert sched.run_due(clock.t) == 0  # next period from now, not a burst of catch-ups
    assert all(e.due_ns > clock.t for e in sched.entries)


class StagedNode(FakeNode):
    """A status in stages (``diagnostics_stages``), each costing its ``stages_ns`` entry."""

    def __init__(self, clock: Clock, name: str, stages_ns: list[int]):
        super().__init__(clock, name, sum(stages_ns))
        self.stages_ns = stages_ns

    def diagnostics_stages(self):
        for i, ns in enumerate(self.stages_ns):
            if i == len(self.stages_ns) - 1:
                self.times.append(self.clock.t)  # published in the last stage
            self.clock.t += ns
            if i < len(self.stages_ns) - 1:
                yield


def test_a_status_longer_than_any_slack_goes_out_on_time_in_stages():
    """The host's own status: 1.2 ms in three stages of 0.4 ms, a 0.6 ms slack per cycle:
    once per period, never overdue (as one stage it would be, every time)."""
    clock = Clock()
    host = StagedNode(clock, "host", [400_000, 400_000, 400_000])
    others = [FakeNode(clock, f"n{i}", 200_000) for i in range(3)]
    sched = DiagnosticsSchedule([host, *others], clock.t, clock=clock)
    sched.prime()
    assert sched.entries[0].stage_costs == [400_000, 400_000, 400_000]
    run_cycles(sched, clock, 10.0, slack_ns=600_000)
    for node in (host, *others):
        assert len(node.times) == 2 + 10, node.name
    assert sched.overdue() == 0
    gaps = [b - a for a, b in zip(host.times[2:], host.times[3:], strict=False)]
    assert all(abs(g - S) <= 5 * MS for g in gaps)  # a few cycles for its stages


def test_a_stage_that_never_fits_does_not_hold_up_the_others():
    """A status whose second stage never fits: it goes out OVERDUE_S late, counted; the
    other nodes are published on time while it waits."""
    clock = Clock()
    stuck = StagedNode(clock, "stuck", [100_000, 900_000])
    small = [FakeNode(clock, f"n{i}", 200_000) for i in range(3)]
    sched = DiagnosticsSchedule([stuck, *small], clock.t, clock=clock)
    sched.prime()
    run_cycles(sched, clock, 10.0, slack_ns=600_000)
    for node in small:
        assert len(node.times) == 2 + 10, node.name
    late = len(stuck.times) - 2
    assert late >= 10 / (1 + OVERDUE_S) - 1 and sched.overdue() == late
