"""The safety mode machine: states, events, and the one transition table.

The graph is in one of three :class:`SafetyState` s. Every change of state is an
:class:`SafetyEvent` looked up in :data:`TRANSITIONS`; an event that the table does not list
for the current state changes nothing (a reset while RUNNING is refused, a second e-stop is
absorbed)::

    state     event       next       effect on the plant input
    RUNNING   estop       ESTOP      zero
    RAMP_IN   estop       ESTOP      zero
    ESTOP     estop       ESTOP      zero (already)
    ESTOP     reset       RAMP_IN    ramped in from 0 over ramp_time
    RAMP_IN   ramp_done   RUNNING    the commanded input

Two machines run this table:

- :class:`EstopStateMachine`, the supervisor's (between the controllers and the hardware):
  it owns the state, the ramp and the counters.
- :class:`ControllerMode`, each controller's: it follows the supervisor's published state
  (and may enter ESTOP on its own, e.g. a tracking fault). A controller that is not active
  (ESTOP) outputs zero with its integrator held; its activation (leaving ESTOP) is bumpless:
  the controller restarts from the measured position and its reference ramps in from there.

Pure Python, no ROS; ``tests/test_safety_modes.py`` walks the table state by state.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType

import numpy as np

from exo_sim.errors import check_range
from exo_sim.safety.laws import _ramp_blend, smoothstep
from exo_sim.safety.limits import DEFAULT_RAMP_TIME


class SafetyState(StrEnum):
    """State of the graph."""

    RUNNING = "RUNNING"
    ESTOP = "ESTOP"
    RAMP_IN = "RAMP_IN"

    def __str__(self) -> str:
        return self.value


class SafetyEvent(StrEnum):
    """What can change the :class:`SafetyState`."""

    ESTOP = "estop"  # e-stop request or an ERROR fault
    RESET = "reset"  # /exo/reset accepted (faults cleared, ramp-in from the position)
    RAMP_DONE = "ramp_done"  # the ramp-in reached 1

    def __str__(self) -> str:
        return self.value


_S, _E = SafetyState, SafetyEvent
#: ``(state, event) -> next state``; pairs not listed are not transitions (no change).
TRANSITIONS: Mapping[tuple[SafetyState, SafetyEvent], SafetyState] = MappingProxyType(
    {
        (_S.RUNNING, _E.ESTOP): _S.ESTOP,
        (_S.RAMP_IN, _E.ESTOP): _S.ESTOP,
        (_S.ESTOP, _E.ESTOP): _S.ESTOP,
        (_S.ESTOP, _E.RESET): _S.RAMP_IN,
        (_S.RAMP_IN, _E.RAMP_DONE): _S.RUNNING,
    }
)
#: Where every machine starts.
INITIAL_STATE = SafetyState.RUNNING


def next_state(state: SafetyState, event: SafetyEvent) -> SafetyState | None:
    """The state after ``event`` in ``state``, or None if the table has no such transition."""
    return TRANSITIONS.get((state, event))


def controller_active(state: SafetyState) -> bool:
    """True if a controller in ``state`` may command (anything but ESTOP)."""
    return state is not SafetyState.ESTOP


class RampIn:
    """Blend from a held position to a live reference over ``duration`` without a jump.

    ``r_out(t) = q0 + s(t) * (r(t) - q0)``, ``s`` = :func:`smoothstep` of
    ``(t - t0) / duration``: at ``t0`` the output equals ``q0`` (the position at reset).
    """

    def __init__(self, t0: float, q0, duration: float) -> None:
        self.t0 = float(t0)
        self.q0 = np.asarray(q0, dtype=float).copy()
        self._q0 = self.q0.ravel().tolist()
        self.duration = float(check_range("safety.ramp_time", duration, 0.0, 60.0))

    def scale(self, t: float) -> float:
        """Blend factor in ``[0, 1]``."""
        if self.duration <= 0.0:
            return 1.0 if t >= self.t0 else 0.0
        return smoothstep((float(t) - self.t0) / self.duration)

    def done(self, t: float) -> bool:
        """True once the ramp has reached 1."""
        return float(t) >= self.t0 + self.duration

    def blend(self, t: float, r) -> np.ndarray:
        """Blended reference (rad) for time ``t`` (s) and live reference ``r`` (rad)."""
        return _ramp_blend(self.q0, self.scale(t), np.asarray(r, dtype=float))

    def blend_scalar(self, t: float, r: float) -> float:
        """:meth:`blend` of a one-joint ramp, in plain floats (rad; no numpy)."""
        if len(self._q0) != 1:
            raise ValueError(f"blend_scalar needs a one-joint ramp, this one has {len(self._q0)}")
        return _ramp_blend(self._q0[0], self.scale(t), float(r))


class EstopStateMachine:
    """The supervisor's mode machine (:data:`TRANSITIONS`): RUNNING -> ESTOP (zero input)
    -> reset -> RAMP_IN (input ramped in) -> RUNNING.

    Parameters
    ----------
    ramp_time : float
        s of the ramp-in after a reset.
    """

    def __init__(self, ramp_time: float = DEFAULT_RAMP_TIME) -> None:
        self.ramp_time = float(check_range("safety.ramp_time", ramp_time, 0.0, 60.0))
        self.state = INITIAL_STATE
        self.ramp: RampIn | None = None
        self.reason = ""
        self.n_estops = 0
        self.n_resets = 0

    def fire(self, event: SafetyEvent) -> bool:
        """Apply ``event`` through :data:`TRANSITIONS`; True if it is a transition of the
        current state (the state may stay the same: ESTOP + estop)."""
        nxt = next_state(self.state, event)
        if nxt is None:
            return False
        self.state = nxt
        return True

    def estop(self, reason: str = "") -> bool:
        """Enter ESTOP (from any state). Returns True if the state changed."""
        changed = self.state is not SafetyState.ESTOP
        if changed:
            self.n_estops += 1
            self.reason = reason
        self.fire(SafetyEvent.ESTOP)
        self.ramp = None
        return changed

    def reset(self, t: float, q) -> bool:
        """Leave ESTOP: ramp in from the current position ``q`` at time ``t``.

        Returns
        -------
        bool
            True if the machine was in ESTOP (and now is in RAMP_IN), False otherwise.
        """
        if next_state(self.state, SafetyEvent.RESET) is None:
            return False
        self.n_resets += 1
        self.reason = ""
        self.ramp = RampIn(t, q, self.ramp_time)
        self.fire(SafetyEvent.RESET)
        return True

    def update(self, t: float) -> SafetyState:
        """Advance time (RAMP_IN -> RUNNING once the ramp is done); return the state."""
        if self.state is SafetyState.RAMP_IN and self.ramp is not None and self.ramp.done(t):
            self.fire(SafetyEvent.RAMP_DONE)
            self.ramp = None
        return self.state

    def input_scale(self, t: float) -> float:
        """Factor on the plant input: 0 in ESTOP, the ramp in RAMP_IN, 1 in RUNNING."""
        if self.state is SafetyState.ESTOP:
            return 0.0
        if self.state is SafetyState.RAMP_IN and self.ramp is not None:
            return self.ramp.scale(t)
        return 1.0


def machine_running(machine: EstopStateMachine) -> bool:
    """True unless ``machine`` is already in ESTOP."""
    return machine.state is not SafetyState.ESTOP


#: The event that makes a follower reach an observed supervisor state from its own.
def _follow_events(own: SafetyState, observed: SafetyState) -> tuple[SafetyEvent, ...]:
    if observed is SafetyState.ESTOP:
        return (SafetyEvent.ESTOP,)
    if own is SafetyState.ESTOP:  # the supervisor was reset: activation
        return (
            (SafetyEvent.RESET,)
            if observed is SafetyState.RAMP_IN
            else (SafetyEvent.RESET, SafetyEvent.RAMP_DONE)
        )
    if own is SafetyState.RAMP_IN and observed is SafetyState.RUNNING:
        return (SafetyEvent.RAMP_DONE,)
    return ()


class ControllerMode:
    """A controller's mode machine: the same :data:`TRANSITIONS`, driven by the state the
    supervisor publishes (``/exo/safety_state``) and by the controller's own e-stop.

    The controller asks :attr:`active` before each step (not active: output 0, integrator
    held) and :meth:`take_activation` once active (True once after each activation: restart
    from the measured position, ramp the reference in; that is what makes it bumpless).
    """

    def __init__(self) -> None:
        self.state = INITIAL_STATE
        self.activation_pending = False
        self.n_activations = 0

    @property
    def active(self) -> bool:
        """True unless in ESTOP."""
        return controller_active(self.state)

    def follow(self, observed: SafetyState) -> None:
        """The supervisor published ``observed``: take the transitions that lead there."""
        for event in _follow_events(self.state, observed):
            nxt = next_state(self.state, event)
            if nxt is None:  # pragma: no cover - _follow_events only yields transitions
                break
            if event is SafetyEvent.RESET:
                self.activation_pending = True
                self.n_activations += 1
            self.state = nxt
        if self.state is not observed:  # RUNNING seeing RAMP_IN (it missed the ESTOP):
            self.state = observed  # adopt it; it never stopped, so no activation

    def estop(self) -> None:
        """The controller itself goes to the safe state (e.g. its tracking monitor tripped)."""
        self.state = next_state(self.state, SafetyEvent.ESTOP) or self.state

    def take_activation(self) -> bool:
        """True once after each activation (the caller restarts bumplessly)."""
        pending, self.activation_pending = self.activation_pending, False
        return pending
