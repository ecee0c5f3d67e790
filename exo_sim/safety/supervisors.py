"""What the nodes call once per control step: the plant-side supervisor (between the
controllers and the hardware) and the controller-side guard of one joint."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError
from exo_sim.safety.faults import Fault, FaultLatch, FaultLevel, FaultReason
from exo_sim.safety.limits import JointSafetyLimits, SafetyConfig
from exo_sim.safety.modes import EstopStateMachine, RampIn, SafetyState, machine_running
from exo_sim.safety.monitors import LimitMonitor, TrackingErrorMonitor
from exo_sim.safety.reference import ReferenceLimiter
from exo_sim.safety.watchdogs import CommandWatchdogs, Watchdog, WatchdogStatus


@dataclass
class _Counters:
    steps_zeroed: int = 0
    faults: int = 0


class PlantSupervisor:
    """Everything the plant node needs: limits, watchdogs, e-stop, fault latch.

    Call :meth:`on_command` for each valid command message and :meth:`filter_input` once
    per control step, just before integrating; it returns the input to apply.

    Parameters
    ----------
    limits : sequence of JointSafetyLimits
        One per joint, in plant order.
    config : SafetyConfig
        Timeouts, ramp time, policy.
    watchdogs : bool
        True in real-time mode; in lockstep the plant waits for every command, so the
        command watchdog is off.
    """

    def __init__(
        self,
        limits: Sequence[JointSafetyLimits],
        config: SafetyConfig | None = None,
        *,
        watchdogs: bool = True,
    ) -> None:
        self.limits = tuple(limits)
        self.names = tuple(lim.name for lim in self.limits)
        self.config = config or SafetyConfig()
        self.limit_monitor = LimitMonitor(self.limits)
        self.watchdogs = (
            CommandWatchdogs(self.names, self.config.command_timeout) if watchdogs else None
        )
        self.machine = EstopStateMachine(self.config.ramp_time)
        self.latch = FaultLatch()
        self.counters = _Counters()
        self.last_input: list[float] = [0.0] * len(self.names)

    @property
    def state(self) -> SafetyState:
        """Current :class:`SafetyState`."""
        return self.machine.state

    def reconfigure(
        self,
        limits: Sequence[JointSafetyLimits] | None = None,
        config: SafetyConfig | None = None,
    ) -> None:
        """Change the limits and/or the settings of a running supervisor (a parameter update).

        The latched faults, the mode and the watchdogs' feeding times are kept: new hard and
        velocity limits apply from the next :meth:`filter_values` (a joint already outside a
        tightened band faults there), a new ``command_timeout`` at the next step, a new
        ``ramp_time`` at the next reset (a ramp in progress keeps its duration).

        Raises
        ------
        ConfigError
            If ``limits`` does not name the same joints in the same order.
        """
        if limits is not None:
            limits = tuple(limits)
            names = tuple(lim.name for lim in limits)
            if names != self.names:
                raise ConfigError("limits", f"name {list(names)}, expected {list(self.names)}")
            self.limits = limits
            self.limit_monitor = LimitMonitor(limits)
        if config is not None:
            self.config = config
            if self.watchdogs is not None:
                self.watchdogs.timeout = float(config.command_timeout)
                for dog in self.watchdogs.dogs.values():
                    dog.timeout = float(config.command_timeout)
            self.machine.ramp_time = float(config.ramp_time)

    def on_command(self, joint: str, now: float) -> None:
        """A valid command for ``joint`` arrived at wall/monotonic time ``now``."""
        if self.watchdogs is not None and joint in self.watchdogs.dogs:
            self.watchdogs.feed(joint, now)

    def raise_faults(self, faults: Iterable[Fault]) -> None:
        """Latch faults detected outside the supervisor (e.g. by the hardware interface);
        an ERROR one puts the graph in ESTOP (``estop_on_fault``) before the next input."""
        self._raise(faults)

    def _raise(self, faults: Iterable[Fault]) -> None:
        new = self.latch.extend(faults)
        self.counters.faults += len(new)
        if new and self.config.estop_on_fault and any(f.level >= FaultLevel.ERROR for f in new):
            self.machine.estop("fault: " + "; ".join(f.message() for f in new))

    def filter_input(self, t: float, q, dq, u, now: float | None = None) -> np.ndarray:
        """Check the state, gate the input, apply the e-stop and ramp; return the safe input.

        :meth:`filter_values` (the one implementation) as an array.
        """
        return np.array(self.filter_values(t, q, dq, np.asarray(u, dtype=float).tolist(), now))

    def filter_values(self, t: float, q, dq, u: list, now: float | None = None) -> list:
        """:meth:`filter_input` on plain float lists (the per-cycle call of the nodes).

        Parameters
        ----------
        t : float
            Sim time of the state, s (monitors).
        q, dq : array_like
            Measured positions (rad) and velocities (rad/s).
        u : list of float
            Commanded inputs (latest command per joint).
        now : float, optional
            Monotonic wall time for the command watchdogs (defaults to ``t``).

        Returns
        -------
        list of float
            The safe input (a new list; also kept as :attr:`last_input`).
        """
        now = t if now is None else now
        faults = self.limit_monitor.check(t, q, dq)
        if faults:
            self._raise(faults)
        isfinite = math.isfinite
        out = [v if isfinite(v) else 0.0 for v in u]
        if self.watchdogs is not None:
            for i, name in enumerate(self.names):
                dog = self.watchdogs.dogs[name]
                if dog.last is None:  # never commanded: zero input, not a fault
                    out[i] = 0.0
                elif now - dog.last > dog.timeout:
                    out[i] = 0.0
                    if now - dog.first < self.config.command_arm_delay:
                        continue  # not armed yet: zero input, no fault
                    age = now - dog.last
                    fault = Fault(
                        name,
                        FaultReason.COMMAND_TIMEOUT,
                        t=float(now),
                        value=age,
                        limit=dog.timeout,
                        detail="no command; input held at zero",
                    )
                    if self.latch.raise_fault(fault):  # reported once, latched until reset
                        self.counters.faults += 1
                    if age > dog.timeout + self.config.command_estop_after:
                        if self.config.estop_on_fault and machine_running(self.machine):
                            self.machine.estop(f"fault: {fault.message()}")
        machine = self.machine
        if machine.state is not SafetyState.RUNNING:
            machine.update(t)
            scale = machine.input_scale(t)
            if scale != 1.0:
                out = [scale * v for v in out]
            if machine.state is SafetyState.ESTOP:
                self.counters.steps_zeroed += 1
        self.last_input = out
        return out

    def estop(self, detail: str = "service /exo/estop", t: float = math.nan) -> tuple[bool, str]:
        """E-stop request. Returns ``(success, message)`` for ``std_srvs/Trigger``."""
        self.latch.raise_fault(
            Fault("all", FaultReason.ESTOP, FaultLevel.ERROR, t=t, detail=detail)
        )
        changed = self.machine.estop(detail)
        return True, "ESTOP: input held at zero" if changed else "already in ESTOP"

    def reset(self, t: float, q) -> tuple[bool, str]:
        """Reset request: clear latched faults and ramp in from the current position ``q``.

        Refused (``success=False``) if the state is not ESTOP, or if a hard-limit or
        non-finite condition is still present at ``q``.
        """
        if self.machine.state is not SafetyState.ESTOP:
            return False, f"reset refused: state is {self.machine.state}, not ESTOP"
        still = [
            f
            for f in self.limit_monitor.check(t, q)
            if f.reason in (FaultReason.HARD_LIMIT, FaultReason.NON_FINITE)
        ]
        if still:
            return False, "reset refused: " + "; ".join(f.message() for f in still)
        cleared = self.latch.clear()
        if self.watchdogs is not None:
            self.watchdogs.clear()
        self.machine.reset(t, q)
        return (
            True,
            f"reset: cleared {len(cleared)} fault(s), ramping in over {self.machine.ramp_time:g} s",
        )

    def diagnostic_values(self, now: float | None = None) -> list[tuple[str, str]]:
        """Key/values for ``/diagnostics`` (state, fault count, per-joint command age)."""
        kv = [
            ("safety_state", str(self.machine.state)),
            ("faults_latched", str(len(self.latch))),
            ("faults_total", str(self.counters.faults)),
            ("estops", str(self.machine.n_estops)),
            ("resets", str(self.machine.n_resets)),
            ("steps_zero_input", str(self.counters.steps_zeroed)),
        ]
        if self.watchdogs is not None and now is not None:
            for name, age in self.watchdogs.ages(now).items():
                kv.append((f"{name}.command_age_s", f"{age:.4f}" if math.isfinite(age) else "inf"))
        return kv


class ControllerGuard:
    """What one PID node needs: reference limiter, state-staleness watchdog, ramp-in.

    Parameters
    ----------
    limits : JointSafetyLimits
        The node's joint.
    config : SafetyConfig
        ``state_timeout`` and ``ramp_time`` are used.

    Notes
    -----
    The per-step calls (:meth:`limit_reference`, :meth:`check_tracking`) run the one-joint
    laws in plain Python floats (``ReferenceLimiter.apply_scalar``,
    ``TrackingErrorMonitor.update_scalar``, ``RampIn.blend_scalar``): a few us each, with
    the results of the array paths bit for bit (``bench/bench_safety.py``).
    """

    def __init__(self, limits: JointSafetyLimits, config: SafetyConfig | None = None) -> None:
        self.limits = limits
        self.config = config or SafetyConfig()
        self.limiter = ReferenceLimiter([limits])
        self.state_dog = Watchdog(self.config.state_timeout)
        self.tracking = TrackingErrorMonitor.from_limits([limits])
        self.latch = FaultLatch()
        self.ramp: RampIn | None = None
        self.n_stale = 0

    def limit_reference(self, t: float, r: float, v: float = 0.0) -> tuple[float, float, bool]:
        """Clamp/rate-limit and (after a reset) ramp in the reference for time ``t``.

        Parameters
        ----------
        t : float
            Time of the reference, s.
        r : float
            Requested position, rad.
        v : float
            Requested velocity, rad/s.

        Returns
        -------
        (float, float, bool)
            Position (rad), velocity (rad/s), and whether the request was clamped.
        """
        requested = float(r)
        ramp = self.ramp
        if ramp is not None:  # blend first, then limit: the output obeys v_max
            requested = ramp.blend_scalar(t, requested)
            if ramp.done(t):
                self.ramp = None
        pos, vel, clamped, _ = self.limiter.apply_scalar(t, requested, v)
        return pos, vel, clamped

    def on_state(self, now: float) -> None:
        """A valid joint state arrived at ``now`` (monotonic)."""
        self.state_dog.feed(now)

    def state_fresh(self, now: float) -> bool:
        """False (and a latched ``state_stale`` WARN fault) if the last state is too old.

        The fault is a warning: the node only stops commanding, the plant's command
        watchdog then zeroes the input and raises the ERROR. Like every fault it is
        reported once and stays latched until the reset (``n_stale`` counts the checks that
        found the state stale).
        """
        st = self.state_dog.status(now)
        if st is WatchdogStatus.EXPIRED:
            self.n_stale += 1
            self.latch.raise_fault(
                Fault(
                    self.limits.name,
                    FaultReason.STATE_STALE,
                    FaultLevel.WARN,  # the plant's command watchdog is the safety action
                    t=float(now),
                    value=self.state_dog.age(now),
                    limit=self.state_dog.timeout,
                    detail="joint state stale; commanding stopped",
                )
            )
            return False
        return st is WatchdogStatus.OK

    def check_tracking(self, t: float, e: float) -> list[Fault]:
        """Feed the tracking error ``e`` (rad) at ``t`` (s); return the *new* faults (latched,
        reported once)."""
        fault = self.tracking.update_scalar(t, e)
        if fault is None or not self.latch.raise_fault(fault):
            return []
        return [fault]

    def start_ramp(self, t: float, y: float) -> None:
        """After a reset: restart the reference from the measured position ``y``."""
        self.ramp = RampIn(t, [y], self.config.ramp_time)
        self.limiter.reset([y], t)
        self.tracking.reset()
        self.latch.clear()
        self.state_dog.clear()
