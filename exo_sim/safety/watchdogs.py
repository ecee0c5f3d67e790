"""Watchdogs: age of the last event against a timeout, measured on a clock.

Timeouts are elapsed clock time between calls, never counted samples: a watchdog fed at
100 Hz or at 1 kHz expires after the same time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import Enum

import numpy as np

from exo_sim.errors import check_range
from exo_sim.safety.faults import Fault, FaultReason


class WatchdogStatus(Enum):
    """State of a :class:`Watchdog`."""

    WAITING = "waiting"  # never fed: nothing to act on yet (start-up), not a fault
    OK = "ok"
    EXPIRED = "expired"


class Watchdog:
    """Age of the last event, measured on a clock, against a timeout.

    Parameters
    ----------
    timeout : float
        s; the watchdog is EXPIRED when ``now - last_feed > timeout``.
    """

    def __init__(self, timeout: float) -> None:
        self.timeout = float(check_range("watchdog.timeout", timeout, 1e-6, 3600.0))
        self.last: float | None = None
        self.first: float | None = None

    def feed(self, now: float) -> None:
        """Record an event at time ``now``."""
        self.last = float(now)
        if self.first is None:
            self.first = self.last

    def age(self, now: float) -> float:
        """s since the last event (inf if never fed; 0 if the clock ran backwards)."""
        if self.last is None:
            return math.inf
        return max(float(now) - self.last, 0.0)

    def status(self, now: float) -> WatchdogStatus:
        """WAITING (never fed), OK or EXPIRED."""
        if self.last is None:
            return WatchdogStatus.WAITING
        return WatchdogStatus.EXPIRED if self.age(now) > self.timeout else WatchdogStatus.OK

    def ok(self, now: float) -> bool:
        """True only if fed and not expired."""
        return self.status(now) is WatchdogStatus.OK

    def clear(self) -> None:
        """Back to WAITING."""
        self.last = None
        self.first = None


class CommandWatchdogs:
    """One command watchdog per joint; gates the input to zero when a command is stale.

    Parameters
    ----------
    names : sequence of str
        Joint names, in input order.
    timeout : float
        s.
    """

    def __init__(self, names: Sequence[str], timeout: float) -> None:
        self.names = tuple(names)
        self.dogs = {name: Watchdog(timeout) for name in self.names}
        self.timeout = float(timeout)

    def feed(self, joint: str, now: float) -> None:
        """A command for ``joint`` arrived at ``now``."""
        self.dogs[joint].feed(now)

    def gate(self, now: float, u) -> tuple[np.ndarray, list[Fault]]:
        """Zero the input of every joint without a fresh command.

        Returns
        -------
        (np.ndarray, list of Fault)
            The gated input, and a ``command_timeout`` fault per expired joint (a joint that
            never received a command gets zero input but no fault).
        """
        u = np.array(u, dtype=float, copy=True)
        faults = []
        for i, name in enumerate(self.names):
            dog = self.dogs[name]
            st = dog.status(now)
            if st is not WatchdogStatus.OK:
                u[i] = 0.0
            if st is WatchdogStatus.EXPIRED:
                faults.append(
                    Fault(
                        name,
                        FaultReason.COMMAND_TIMEOUT,
                        t=float(now),
                        value=dog.age(now),
                        limit=dog.timeout,
                        detail="no command; input held at zero",
                    )
                )
        return u, faults

    def ages(self, now: float) -> dict[str, float]:
        """Age of the last command per joint, s."""
        return {name: dog.age(now) for name, dog in self.dogs.items()}

    def clear(self) -> None:
        """Every watchdog back to WAITING (after a reset: wait for fresh commands)."""
        for dog in self.dogs.values():
            dog.clear()
