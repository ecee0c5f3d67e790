"""Faults: what was detected, how severe, and the latch that reports each once.

A :class:`Fault` names the joint, the reason and the level. :class:`FaultLatch` keeps every
fault until :meth:`FaultLatch.clear` (the reset) and hands each *new* ``(joint, reason)``
out exactly once through :meth:`FaultLatch.take_new`, so that a node logs and publishes a
fault once, not once per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum, StrEnum


class FaultLevel(IntEnum):
    """Severity, numerically equal to ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2


class FaultReason(StrEnum):
    """Why a fault was raised (the string goes verbatim into ``/diagnostics``)."""

    HARD_LIMIT = "hard_limit"
    VELOCITY_LIMIT = "velocity_limit"
    TRACKING_ERROR = "tracking_error"
    COMMAND_TIMEOUT = "command_timeout"
    STATE_STALE = "state_stale"
    ESTOP = "estop"
    NON_FINITE = "non_finite"
    INVALID_STATE = "invalid_state"  # a hardware driver's state that cannot be used

    def __str__(self) -> str:  # "hard_limit", not "FaultReason.HARD_LIMIT"
        return self.value


#: Joint name used for faults that concern the whole graph (e-stop request).
GRAPH = "all"


@dataclass(frozen=True)
class Fault:
    """One fault of one joint.

    Attributes
    ----------
    joint : str
        Joint name, or ``"all"`` for a graph-wide fault (e-stop service).
    reason : FaultReason
        What was detected.
    level : FaultLevel
        Severity; ERROR faults stop the graph (see :class:`PlantSupervisor`).
    t : float
        Time of detection, s (the clock passed to the monitor).
    value : float
        The offending value (position rad, velocity rad/s, error rad, age s), or NaN.
    limit : float
        The limit it crossed, or NaN.
    detail : str
        Free text (e.g. who requested an e-stop).
    """

    joint: str
    reason: FaultReason
    level: FaultLevel = FaultLevel.ERROR
    t: float = math.nan
    value: float = math.nan
    limit: float = math.nan
    detail: str = ""

    @property
    def key(self) -> tuple[str, str]:
        """``(joint, reason)``: a fault with the same key is the same fault."""
        return (self.joint, str(self.reason))

    def message(self) -> str:
        """Human-readable one-line description (joint, reason, value, limit, time)."""
        parts = [f"{self.joint}: {self.reason}"]
        if not math.isnan(self.value):
            parts.append(f"value {self.value:.6g}")
        if not math.isnan(self.limit):
            parts.append(f"limit {self.limit:.6g}")
        if not math.isnan(self.t):
            parts.append(f"at t={self.t:.4f} s")
        if self.detail:
            parts.append(self.detail)
        return ", ".join(parts)


class FaultLatch:
    """Latches faults until reset and reports each new one exactly once.

    A fault is identified by ``(joint, reason)``. Raising the same fault again while it is
    latched changes nothing (the first occurrence, with its time and value, is kept), so a
    condition that persists for thousands of cycles produces one report.
    """

    def __init__(self) -> None:
        self._active: dict[tuple[str, str], Fault] = {}
        self._new: list[Fault] = []

    def raise_fault(self, fault: Fault) -> bool:
        """Latch ``fault``.

        Returns
        -------
        bool
            True if the fault is new (not already latched), False otherwise.
        """
        if fault.key in self._active:
            return False
        self._active[fault.key] = fault
        self._new.append(fault)
        return True

    def extend(self, faults: Iterable[Fault]) -> list[Fault]:
        """Latch several faults; return the ones that were new."""
        return [f for f in faults if self.raise_fault(f)]

    @property
    def has_new(self) -> bool:
        """True if :meth:`take_new` has faults to hand out (a cheap per-cycle test)."""
        return bool(self._new)

    def take_new(self) -> list[Fault]:
        """Return the faults latched since the last call (each fault is returned once)."""
        new, self._new = self._new, []
        return new

    @property
    def active(self) -> tuple[Fault, ...]:
        """Every latched fault, in the order they were raised."""
        return tuple(self._active.values())

    def is_latched(self, joint: str | None = None, reason: FaultReason | str | None = None) -> bool:
        """True if a fault matching ``joint`` and/or ``reason`` (None = any) is latched."""
        return any(
            (joint is None or f.joint == joint) and (reason is None or str(f.reason) == str(reason))
            for f in self._active.values()
        )

    @property
    def level(self) -> FaultLevel:
        """Highest latched level (OK if nothing is latched)."""
        return max((f.level for f in self._active.values()), default=FaultLevel.OK)

    def release(self, joint: str, reason: FaultReason | str) -> bool:
        """Unlatch one self-clearing fault (a warning whose condition ended).

        Returns True if it was latched; raised again, it is reported again.
        """
        return self._active.pop((joint, str(reason)), None) is not None

    def clear(self) -> list[Fault]:
        """Unlatch everything (the reset); return what was cleared."""
        cleared = list(self._active.values())
        self._active.clear()
        self._new.clear()
        return cleared

    def __len__(self) -> int:
        return len(self._active)
