"""Safety supervision core: limits, monitors, watchdogs, the mode machine, fault latch.

Pure Python + numpy, no ROS import. The nodes (``plant_sim``, ``pid_controller``,
``trajectory``, the ``control_host``) call these objects once per control step; every
decision that matters for safety is made here, so that it is unit-tested without DDS. See
``docs/safety.md``.

One module per concern:

- :mod:`~exo_sim.safety.faults`: :class:`Fault`, :class:`FaultLatch`, levels and reasons;
- :mod:`~exo_sim.safety.limits`: :class:`JointSafetyLimits`, :class:`SafetyConfig`, defaults;
- :mod:`~exo_sim.safety.laws`: the scalar laws (clamp, rate limit, tracking, ramp blend);
- :mod:`~exo_sim.safety.reference`: :class:`ReferenceLimiter`;
- :mod:`~exo_sim.safety.monitors`: :class:`LimitMonitor`, :class:`TrackingErrorMonitor`;
- :mod:`~exo_sim.safety.watchdogs`: :class:`Watchdog`, :class:`CommandWatchdogs`;
- :mod:`~exo_sim.safety.modes`: the mode machine (:data:`TRANSITIONS`,
  :class:`EstopStateMachine`, :class:`ControllerMode`) and :class:`RampIn`;
- :mod:`~exo_sim.safety.supervisors`: :class:`PlantSupervisor` (between the controllers and
  the hardware) and :class:`ControllerGuard` (one joint's controller side);
- :mod:`~exo_sim.safety.stability`: the growth rate of a gain set's sampled loop.

Time
----
Every monitor takes the time ``t`` (s) explicitly. Windows and timeouts are measured as
*elapsed clock time* between calls, never by counting samples: a monitor called at 100 Hz or
at 1 kHz trips after the same time. Pass the sim clock (lockstep) or a monotonic wall clock
(real time) consistently to one object.

Every name is importable from ``exo_sim.safety`` itself, as before the split, except the
discovery default (a ROS concern), now :mod:`exo_msgs_py.network`.
"""

from exo_sim.safety.faults import GRAPH, Fault, FaultLatch, FaultLevel, FaultReason
from exo_sim.safety.laws import (
    _clamp,
    _clip,
    _limit_one,
    _ramp_blend,
    _rate_limit,
    _read_only,
    _sign,
    _track_one,
    clamp_to_rom,
    rate_limit,
    smoothstep,
)
from exo_sim.safety.limits import (
    DEFAULT_COMMAND_TIMEOUT_FLOOR,
    DEFAULT_HARD_MARGIN,
    DEFAULT_RAMP_TIME,
    DEFAULT_TRACKING_RELEASE,
    DEFAULT_TRACKING_THRESHOLD,
    DEFAULT_TRACKING_WINDOW,
    DEFAULT_VELOCITY_FAULT_FACTOR,
    JointSafetyLimits,
    SafetyConfig,
    default_command_timeout,
    default_state_timeout,
    with_overrides,
)
from exo_sim.safety.modes import (
    INITIAL_STATE,
    TRANSITIONS,
    ControllerMode,
    EstopStateMachine,
    RampIn,
    SafetyEvent,
    SafetyState,
    controller_active,
    machine_running,
    next_state,
)
from exo_sim.safety.monitors import LimitMonitor, TrackingErrorMonitor
from exo_sim.safety.reference import LimitedReference, ReferenceLimiter
from exo_sim.safety.stability import loop_growth_rate, pid_loop_matrix, plant_loop_growth_rate
from exo_sim.safety.supervisors import ControllerGuard, PlantSupervisor, _Counters
from exo_sim.safety.watchdogs import CommandWatchdogs, Watchdog, WatchdogStatus

__all__ = [
    "FaultLevel",
    "FaultReason",
    "Fault",
    "FaultLatch",
    "JointSafetyLimits",
    "SafetyConfig",
    "clamp_to_rom",
    "rate_limit",
    "smoothstep",
    "LimitedReference",
    "ReferenceLimiter",
    "LimitMonitor",
    "TrackingErrorMonitor",
    "WatchdogStatus",
    "Watchdog",
    "CommandWatchdogs",
    "SafetyState",
    "SafetyEvent",
    "TRANSITIONS",
    "INITIAL_STATE",
    "next_state",
    "controller_active",
    "ControllerMode",
    "EstopStateMachine",
    "RampIn",
    "PlantSupervisor",
    "ControllerGuard",
    "default_command_timeout",
    "default_state_timeout",
    "pid_loop_matrix",
    "loop_growth_rate",
    "plant_loop_growth_rate",
]

# names of the single module kept importable (tests, benchmarks, other branches)
_COMPAT = (
    GRAPH,
    DEFAULT_COMMAND_TIMEOUT_FLOOR,
    DEFAULT_HARD_MARGIN,
    DEFAULT_RAMP_TIME,
    DEFAULT_TRACKING_RELEASE,
    DEFAULT_TRACKING_THRESHOLD,
    DEFAULT_TRACKING_WINDOW,
    DEFAULT_VELOCITY_FAULT_FACTOR,
    with_overrides,
    machine_running,
    _Counters,
    _clamp,
    _clip,
    _limit_one,
    _ramp_blend,
    _rate_limit,
    _read_only,
    _sign,
    _track_one,
)
