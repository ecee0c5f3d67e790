"""Safety supervision core: limits, monitors, watchdogs, e-stop state machine, fault latch.

Pure Python + numpy, no ROS import. The nodes (``plant_sim``, ``pid_controller``,
``trajectory``) call these objects once per control step; every decision that matters for
safety is made here, so that it is unit-tested without DDS. See ``docs/safety.md``.

Time
----
Every monitor takes the time ``t`` (s) explicitly. Windows and timeouts are measured as
*elapsed clock time* between calls, never by counting samples: a monitor called at 100 Hz or
at 1 kHz trips after the same time. Pass the sim clock (lockstep) or a monotonic wall clock
(real time) consistently to one object.

Faults
------
A :class:`Fault` names the joint, the reason and the level. :class:`FaultLatch` keeps every
fault until :meth:`FaultLatch.clear` (the reset) and hands each *new* ``(joint, reason)``
out exactly once through :meth:`FaultLatch.take_new`, so that a node logs and publishes a
fault once, not once per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, MutableMapping, Sequence
from dataclasses import dataclass, replace
from enum import Enum, IntEnum, StrEnum

import numpy as np

from exo_sim.errors import ConfigError, check_range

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
    "EstopStateMachine",
    "RampIn",
    "PlantSupervisor",
    "ControllerGuard",
    "default_command_timeout",
    "default_state_timeout",
    "apply_discovery_default",
    "pid_loop_matrix",
    "loop_growth_rate",
    "plant_loop_growth_rate",
]


# --------------------------------------------------------------------------------------
# Faults
# --------------------------------------------------------------------------------------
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

    def __str__(self) -> str:  # "hard_limit", not "FaultReason.HARD_LIMIT"
        return self.value


#: Joint name used for faults that concern the whole graph (e-stop request).
GRAPH = "all"

#: Defaults of the node graph (see docs/safety.md).
DEFAULT_HARD_MARGIN = 0.15  # rad beyond the ROM before a hard-limit fault (docs/safety.md)
DEFAULT_VELOCITY_FAULT_FACTOR = 2.0  # measured |dq| > 2 v_max is a fault
DEFAULT_TRACKING_THRESHOLD = 0.5  # rad
DEFAULT_TRACKING_WINDOW = 1.0  # s
DEFAULT_TRACKING_RELEASE = 0.25  # s |e| must stay below the threshold to end an exceedance
DEFAULT_RAMP_TIME = 1.0  # s
DEFAULT_COMMAND_TIMEOUT_FLOOR = 0.04  # s: DDS stalls of a loaded machine; < 50 ms kill budget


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


# --------------------------------------------------------------------------------------
# Limits and configuration
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JointSafetyLimits:
    """Safety limits of one joint.

    Three nested bands, from the inside out::

        soft ROM  [q_min + soft_margin, q_max - soft_margin]   references are clamped here
        ROM       [q_min, q_max]                               the joint's range of motion
        hard      [q_min - hard_margin, q_max + hard_margin]   leaving it is a fault

    Attributes
    ----------
    name : str
        Joint name.
    q_min, q_max : float
        Range of motion, rad.
    v_max : float
        Reference velocity limit, rad/s (the reference limiter never exceeds it).
    soft_margin : float
        rad inside the ROM for references (0: references may reach the ROM bounds).
    hard_margin : float
        rad beyond the ROM before a ``hard_limit`` fault (tolerance for overshoot/noise).
    v_fault : float
        Measured-velocity fault limit, rad/s (``velocity_limit`` fault above it).
    tracking_threshold : float
        ``|r - y|`` above this, rad, for longer than ``tracking_window``, is a fault.
    tracking_window : float
        s of elapsed clock time.
    tracking_release : float
        s; see :class:`TrackingErrorMonitor` (0 = any dip below the threshold ends it).
    """

    name: str
    q_min: float
    q_max: float
    v_max: float
    soft_margin: float = 0.0
    hard_margin: float = 0.0
    v_fault: float = math.inf
    tracking_threshold: float = 0.5
    tracking_window: float = 1.0
    tracking_release: float = 0.0

    def __post_init__(self) -> None:
        p = f"safety.{self.name}"
        check_range(f"{p}.q_min", self.q_min, -1e3, 1e3)
        check_range(f"{p}.q_max", self.q_max, self.q_min, 1e3)
        if not self.q_max > self.q_min:
            raise ConfigError(
                f"{p}.q_max", f"= {self.q_max} must be greater than q_min = {self.q_min}"
            )
        check_range(f"{p}.v_max", self.v_max, 1e-9, 1e6)
        half = 0.5 * (self.q_max - self.q_min)
        check_range(f"{p}.soft_margin", self.soft_margin, 0.0, half * 0.999)
        check_range(f"{p}.hard_margin", self.hard_margin, 0.0, 10.0)
        if not (isinstance(self.v_fault, float | int) and self.v_fault > 0):
            raise ConfigError(
                f"{p}.v_fault", f"= {self.v_fault} is outside the allowed range (0, inf]"
            )
        check_range(f"{p}.tracking_threshold", self.tracking_threshold, 1e-9, 1e3)
        check_range(f"{p}.tracking_window", self.tracking_window, 0.0, 1e4)
        check_range(f"{p}.tracking_release", self.tracking_release, 0.0, 1e4)

    @property
    def soft_min(self) -> float:
        """Lower bound of references, rad."""
        return self.q_min + self.soft_margin

    @property
    def soft_max(self) -> float:
        """Upper bound of references, rad."""
        return self.q_max - self.soft_margin

    @property
    def hard_min(self) -> float:
        """Lower hard limit (fault below), rad."""
        return self.q_min - self.hard_margin

    @property
    def hard_max(self) -> float:
        """Upper hard limit (fault above), rad."""
        return self.q_max + self.hard_margin

    @classmethod
    def from_joint_limits(
        cls,
        limits,
        *,
        soft_margin: float = 0.0,
        hard_margin: float = DEFAULT_HARD_MARGIN,
        velocity_fault_factor: float = DEFAULT_VELOCITY_FAULT_FACTOR,
        tracking_threshold: float = DEFAULT_TRACKING_THRESHOLD,
        tracking_window: float = DEFAULT_TRACKING_WINDOW,
        tracking_release: float = DEFAULT_TRACKING_RELEASE,
    ) -> JointSafetyLimits:
        """Build from an ``exo_sim.plants.base.JointLimits`` (duck-typed).

        Parameters
        ----------
        limits
            Any object with ``name``, ``q_min``, ``q_max`` and ``v_max``.
        soft_margin, hard_margin : float
            rad; see the class attributes.
        velocity_fault_factor : float
            ``v_fault = velocity_fault_factor * v_max`` (inf if ``v_max`` is inf).
        tracking_threshold, tracking_window : float
            See the class attributes.
        """
        q_min, q_max = float(limits.q_min), float(limits.q_max)
        v_max = float(limits.v_max)
        check_range(
            f"safety.{limits.name}.velocity_fault_factor", velocity_fault_factor, 1.0, 100.0
        )
        v_fault = velocity_fault_factor * v_max if math.isfinite(v_max) else math.inf
        return cls(
            name=str(limits.name),
            q_min=q_min,
            q_max=q_max,
            v_max=v_max if math.isfinite(v_max) else 1e6,
            soft_margin=float(soft_margin),
            hard_margin=float(hard_margin),
            v_fault=float(v_fault),
            tracking_threshold=float(tracking_threshold),
            tracking_window=float(tracking_window),
            tracking_release=float(tracking_release),
        )


def default_command_timeout(rate_hz: float) -> float:
    """Default command-watchdog timeout: 5 control periods, at least 40 ms.

    The 40 ms floor keeps DDS latency spikes of a loaded machine (measured: real-time PID
    answers 10-20 ms late on this 2-core machine under load) from cutting the input, and
    still zeroes the input of a dead controller within the 50 ms budget.
    """
    check_range("rate_hz", rate_hz, 1e-3, 1e5)
    return max(5.0 / rate_hz, DEFAULT_COMMAND_TIMEOUT_FLOOR)


def default_state_timeout(rate_hz: float) -> float:
    """Default state-staleness timeout of a PID node: as :func:`default_command_timeout`."""
    return default_command_timeout(rate_hz)


@dataclass(frozen=True)
class SafetyConfig:
    """Graph-level safety settings.

    Attributes
    ----------
    command_timeout : float
        s; the plant zeroes a joint's input when its last command is older (real time).
    state_timeout : float
        s; a PID node stops commanding when its last joint state is older (real time).
    ramp_time : float
        s; after a reset the input (plant) and the reference (PID) ramp in over this time.
    estop_on_fault : bool
        If True, any ERROR fault puts the graph in ESTOP (latched until reset).
    command_arm_delay : float
        s; a joint's stale command is a *fault* only once the joint has been commanded for
        this long (start-up: the first commands of a node come irregularly). Before that a
        stale command still gives zero input, without a fault.
    command_estop_after : float
        s; a stale command zeroes that joint's input at once and is reported (ERROR, once);
        if no command comes for ``command_timeout + command_estop_after`` the whole graph
        goes to ESTOP (latched). A brief stall of a loaded machine thus costs a brief
        zero-input dropout of one joint, a dead controller stops the graph.
    """

    command_timeout: float = 0.010
    state_timeout: float = 0.010
    ramp_time: float = DEFAULT_RAMP_TIME
    estop_on_fault: bool = True
    command_arm_delay: float = 0.5
    command_estop_after: float = 0.25

    def __post_init__(self) -> None:
        check_range("safety.command_estop_after", self.command_estop_after, 0.0, 3600.0)
        check_range("safety.command_arm_delay", self.command_arm_delay, 0.0, 3600.0)
        check_range("safety.command_timeout", self.command_timeout, 1e-5, 60.0)
        check_range("safety.state_timeout", self.state_timeout, 1e-5, 60.0)
        check_range("safety.ramp_time", self.ramp_time, 0.0, 60.0)

    @classmethod
    def for_rate(cls, rate_hz: float, **kw) -> SafetyConfig:
        """Defaults for a control rate (timeouts from :func:`default_command_timeout`)."""
        kw.setdefault("command_timeout", default_command_timeout(rate_hz))
        kw.setdefault("state_timeout", default_state_timeout(rate_hz))
        return cls(**kw)


# --------------------------------------------------------------------------------------
# The scalar laws (one joint, plain floats). The array paths below loop over them, so that
# each law has one implementation; a PID node's per-step calls use them directly (no numpy:
# numpy on 1-element arrays cost ~100 us per step, tests/test_safety.py proves the results
# equal the previous numpy implementation bit for bit).
# --------------------------------------------------------------------------------------
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip(x, lo, hi)`` of one float with array bounds, bit for bit.

    numpy's ``max`` then ``min``, each keeping the bound unless the value is strictly past it
    (so with equal values, e.g. ``-0.0`` against a bound ``0.0``, the bound's sign wins) and
    propagating NaN.
    """
    m = x if (x > lo or x != x) else lo
    return m if (m < hi or m != m) else hi


def _sign(x: float) -> float:
    """``np.sign`` of one float: 1.0, -1.0, 0.0 for either zero, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x if x != x else 0.0


def _clamp(x: float, lo: float, hi: float) -> tuple[float, bool]:
    """Clamp one position to ``[lo, hi]`` (rad); a non-finite one becomes 0 clipped in.

    Returns
    -------
    (float, bool)
        The clamped position (rad) and whether it was changed (or not finite).
    """
    bad = not math.isfinite(x)
    safe = _clip(0.0, lo, hi) if bad else x
    out = _clip(safe, lo, hi)
    return out, bad or out != safe


def _rate_limit(target: float, previous: float, dt: float, v_max: float) -> tuple[float, bool]:
    """Move from ``previous`` towards ``target`` (rad) by at most ``v_max * dt``.

    ``dt`` (s) <= 0 allows no motion. Returns the limited position (rad; the target itself,
    bit-exact, when it is within reach) and whether it was limited.
    """
    step = v_max * max(float(dt), 0.0)
    delta = target - previous
    if abs(delta) > step:
        return previous + _clip(delta, -step, step), True
    return target, False


def _limit_one(
    t: float,
    pos: float,
    vel: float,
    prev: float | None,
    t_prev: float | None,
    lo: float,
    hi: float,
    v_max: float,
) -> tuple[float, float, bool, bool]:
    """The reference-limiter law of one joint for one sample (see :class:`ReferenceLimiter`).

    Parameters
    ----------
    t : float
        Time of the sample, s.
    pos, vel : float
        Requested position (rad) and velocity (rad/s), possibly not finite.
    prev : float or None
        Previous limited position, rad (None: no previous sample, no rate limit).
    t_prev : float or None
        Its time, s (None: no rate limit on this sample).
    lo, hi : float
        Soft range of motion, rad.
    v_max : float
        Velocity limit, rad/s.

    Returns
    -------
    (float, float, bool, bool)
        Limited position (rad), velocity (rad/s), clamped, rate-limited.
    """
    if not math.isfinite(vel):
        vel = 0.0
    rate = False
    target = pos
    if prev is not None:
        safe_target = pos if math.isfinite(pos) else prev
        if t_prev is None:  # reset without a time: no rate limit on this sample
            target = safe_target
        else:  # dt <= 0 (repeated stamp, clock reset) allows no motion
            target, rate = _rate_limit(safe_target, prev, float(t) - t_prev, v_max)
    out, clamped = _clamp(target, lo, hi)
    vel = _clip(vel, -v_max, v_max)
    # at a bound, no velocity pointing outwards; rate-limited joints move at +-v_max
    if (out >= hi and vel > 0) or (out <= lo and vel < 0):
        vel = 0.0
    if rate and not clamped:
        vel = _sign(out - prev) * v_max
    return out, vel, clamped or not math.isfinite(pos), rate


def _track_one(
    t: float,
    e: float,
    threshold: float,
    window: float,
    release: float,
    since: float,
    last_above: float,
    peak: float,
) -> tuple[float, float, float, bool]:
    """The tracking-error law of one joint for one sample (see :class:`TrackingErrorMonitor`).

    Parameters
    ----------
    t : float
        Time, s.
    e : float
        Tracking error, rad (non-finite counts as above the threshold).
    threshold, window, release : float
        rad, s, s.
    since, last_above, peak : float
        State: start of the exceedance (s, NaN: none), last time above the threshold (s,
        NaN: never), peak ``|e|`` of the exceedance (rad, 0 outside one).

    Returns
    -------
    (float, float, float, bool)
        The new ``since``, ``last_above``, ``peak``, and whether the joint trips now.
    """
    mag = abs(e) if math.isfinite(e) else math.inf
    above = mag > threshold
    if above:
        last_above = t
    if above or (t - last_above <= release and release > 0):  # NaN compares False
        if since != since:
            since = t
        if mag > peak:
            peak = mag
        return since, last_above, peak, t - since > window
    return math.nan, last_above, 0.0, False


def _ramp_blend(q0, s, r):
    """The ramp-in law ``q0 + s (r - q0)`` (rad); floats or float arrays alike (numpy's
    elementwise float64 arithmetic gives the same bits as Python floats)."""
    return q0 + s * (r - q0)


def _read_only(values: Sequence[float]) -> np.ndarray:
    """A read-only float array of ``values`` (a view of settings kept as floats)."""
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


# --------------------------------------------------------------------------------------
# Reference limiting
# --------------------------------------------------------------------------------------
def clamp_to_rom(pos: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamp ``pos`` to ``[lo, hi]`` (rad, broadcast).

    Returns
    -------
    (np.ndarray, np.ndarray)
        Clamped positions and a boolean mask of the entries that were changed. NaN entries
        are replaced by the nearest bound of 0 clipped into the range (and flagged).
    """
    p, lo_, hi_ = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (pos, lo, hi)))
    res = [
        _clamp(x, a, b)
        for x, a, b in zip(
            p.ravel().tolist(), lo_.ravel().tolist(), hi_.ravel().tolist(), strict=True
        )
    ]
    out = np.array([r[0] for r in res], dtype=float).reshape(p.shape)
    return out, np.array([r[1] for r in res], dtype=bool).reshape(p.shape)


def rate_limit(
    target: np.ndarray, previous: np.ndarray, dt: float, v_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move from ``previous`` towards ``target`` (rad) by at most ``v_max * dt`` per joint.

    Returns
    -------
    (np.ndarray, np.ndarray)
        The limited positions (rad) and a boolean mask of the joints that were limited.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (target, previous, v_max)))
    shape = arrs[0].shape
    res = [
        _rate_limit(x, p, dt, v)
        for x, p, v in zip(*(a.ravel().tolist() for a in arrs), strict=True)
    ]
    out = np.array([r[0] for r in res], dtype=float).reshape(shape)
    return out, np.array([r[1] for r in res], dtype=bool).reshape(shape)


def smoothstep(a: float) -> float:
    """C1 ramp ``3a^2 - 2a^3`` on ``[0, 1]`` (0 below, 1 above); zero slope at both ends."""
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


@dataclass(frozen=True)
class LimitedReference:
    """Output of :meth:`ReferenceLimiter.apply`.

    Attributes
    ----------
    pos, vel : np.ndarray
        Limited positions (rad, inside the soft ROM) and velocities (rad/s, within v_max).
    clamped : np.ndarray
        Per joint: the requested position was outside the soft ROM (or not finite).
    rate_limited : np.ndarray
        Per joint: the requested motion was faster than ``v_max``.
    """

    pos: np.ndarray
    vel: np.ndarray
    clamped: np.ndarray
    rate_limited: np.ndarray


class ReferenceLimiter:
    """Clamps references to the soft range of motion and rate-limits them to ``v_max``.

    The rate limit uses the elapsed time between calls (from the times passed in). The
    output always lies inside ``[q_min + soft_margin, q_max - soft_margin]``: the clamp is
    applied after the rate limiter, so the range of motion wins over the velocity limit.

    Parameters
    ----------
    limits : sequence of JointSafetyLimits
        One per joint, in the order of the arrays passed to :meth:`apply`.

    Notes
    -----
    ``lo``, ``hi`` and ``v_max`` are read-only arrays: the limits are fixed at construction.
    :meth:`apply` (arrays, any number of joints) and :meth:`apply_scalar` (one joint, plain
    floats, the per-step call of a PID node) run the same law on the same state.
    """

    def __init__(self, limits: Sequence[JointSafetyLimits]) -> None:
        self.limits = tuple(limits)
        self._lo = [float(lim.soft_min) for lim in self.limits]
        self._hi = [float(lim.soft_max) for lim in self.limits]
        self._vmax = [float(lim.v_max) for lim in self.limits]
        self.lo = _read_only(self._lo)
        self.hi = _read_only(self._hi)
        self.v_max = _read_only(self._vmax)
        self._prev: list[float] | None = None
        self._t_prev: float | None = None
        self.n_clamped = 0
        self.n_rate_limited = 0

    def reset(self, q: np.ndarray | None = None, t: float | None = None) -> None:
        """Start the next reference from ``q`` (rad, e.g. the current position) at ``t`` (s)."""
        if q is None:
            self._prev, self._t_prev = None, None
            return
        qs = np.asarray(q, dtype=float).reshape(self.lo.shape).tolist()
        self._prev = [
            _clamp(x, lo, hi)[0] for x, lo, hi in zip(qs, self._lo, self._hi, strict=True)
        ]
        self._t_prev = t

    def apply(self, t: float, pos, vel=None) -> LimitedReference:
        """Limit one reference sample for time ``t``.

        Parameters
        ----------
        t : float
            Time the reference is for, s.
        pos : array_like
            Requested positions, rad.
        vel : array_like, optional
            Requested velocities, rad/s (zeros if omitted).
        """
        pos_a = np.asarray(pos, dtype=float).reshape(self.lo.shape)
        ps = pos_a.tolist()
        vs = (
            [0.0] * len(ps)
            if vel is None
            else np.asarray(vel, dtype=float).reshape(pos_a.shape).tolist()
        )
        prev = self._prev or [None] * len(ps)
        res = [
            _limit_one(t, p, v, q, self._t_prev, lo, hi, vm)
            for p, v, q, lo, hi, vm in zip(
                ps, vs, prev, self._lo, self._hi, self._vmax, strict=True
            )
        ]
        out = [r[0] for r in res]
        clamped = [r[2] for r in res]
        rate = [r[3] for r in res]
        self._prev, self._t_prev = out, float(t)
        self.n_clamped += sum(clamped)
        self.n_rate_limited += sum(rate)
        return LimitedReference(
            pos=np.array(out, dtype=float),
            vel=np.array([r[1] for r in res], dtype=float),
            clamped=np.array(clamped, dtype=bool),
            rate_limited=np.array(rate, dtype=bool),
        )

    def apply_scalar(
        self, t: float, pos: float, vel: float = 0.0
    ) -> tuple[float, float, bool, bool]:
        """:meth:`apply` for a one-joint limiter, in plain floats (no numpy, ~1 us).

        Parameters
        ----------
        t : float
            Time the reference is for, s.
        pos : float
            Requested position, rad.
        vel : float
            Requested velocity, rad/s.

        Returns
        -------
        (float, float, bool, bool)
            Limited position (rad), velocity (rad/s), clamped, rate-limited.
        """
        if len(self._lo) != 1:
            raise ValueError(
                f"apply_scalar needs a one-joint limiter, this one has {len(self._lo)}"
            )
        prev = self._prev
        out, v, clamped, rate = _limit_one(
            t,
            float(pos),
            float(vel),
            None if prev is None else prev[0],
            self._t_prev,
            self._lo[0],
            self._hi[0],
            self._vmax[0],
        )
        self._prev, self._t_prev = [out], float(t)
        self.n_clamped += clamped
        self.n_rate_limited += rate
        return out, v, clamped, rate


# --------------------------------------------------------------------------------------
# Monitors on the measured state
# --------------------------------------------------------------------------------------
class LimitMonitor:
    """Hard range-of-motion and measured-velocity fault detector (stateless).

    Parameters
    ----------
    limits : sequence of JointSafetyLimits
        One per joint.
    """

    def __init__(self, limits: Sequence[JointSafetyLimits]) -> None:
        self.limits = tuple(limits)
        self.names = tuple(lim.name for lim in self.limits)
        self.q_min = np.array([lim.hard_min for lim in self.limits])
        self.q_max = np.array([lim.hard_max for lim in self.limits])
        self.v_fault = np.array([lim.v_fault for lim in self.limits])
        self._lo, self._hi = self.q_min.tolist(), self.q_max.tolist()
        self._vf = self.v_fault.tolist()

    def check(self, t: float, q, dq=None) -> list[Fault]:
        """Return the faults of this sample (the latch deduplicates repeats).

        Non-finite positions or velocities are reported as ``non_finite`` faults.
        """
        # fast path in plain Python (a handful of joints: far cheaper than numpy calls);
        # every comparison with NaN is False, so NaN falls through to the slow path
        lo, hi, vf = self._lo, self._hi, self._vf
        if all(lo[i] <= qi <= hi[i] for i, qi in enumerate(q)) and (
            dq is None or all(-vf[i] <= v <= vf[i] for i, v in enumerate(dq))
        ):
            return []
        q = np.asarray(q, dtype=float)
        dq = None if dq is None else np.asarray(dq, dtype=float)
        faults: list[Fault] = []
        for i, name in enumerate(self.names):
            qi = float(q[i])
            if not math.isfinite(qi):
                faults.append(Fault(name, FaultReason.NON_FINITE, t=t, value=qi, detail="position"))
            elif qi < self.q_min[i] or qi > self.q_max[i]:
                below = qi < self.q_min[i]
                faults.append(
                    Fault(
                        name,
                        FaultReason.HARD_LIMIT,
                        t=t,
                        value=qi,
                        limit=float(self.q_min[i] if below else self.q_max[i]),
                        detail=f"{'below' if below else 'above'} the hard limit",
                    )
                )
        if dq is not None:
            for i, name in enumerate(self.names):
                vi = float(dq[i])
                if not math.isfinite(vi):
                    faults.append(
                        Fault(name, FaultReason.NON_FINITE, t=t, value=vi, detail="velocity")
                    )
                elif abs(vi) > self.v_fault[i]:
                    faults.append(
                        Fault(
                            name,
                            FaultReason.VELOCITY_LIMIT,
                            t=t,
                            value=vi,
                            limit=float(self.v_fault[i]),
                        )
                    )
        return faults


class TrackingErrorMonitor:
    """``|e| > threshold`` for longer than ``window`` (elapsed clock time) is a fault.

    Parameters
    ----------
    names : sequence of str
        Joint names.
    thresholds, windows : array_like
        Per joint, rad and s.
    release : array_like
        Per joint, s (default 0). An exceedance only ends once ``|e|`` has stayed at or
        below the threshold for longer than ``release``; with ``release > 0`` a growing
        oscillation, whose ``|e|`` dips below the threshold at every zero crossing, is
        still seen as one exceedance. 0 gives the strict reading (any dip ends it).

    Notes
    -----
    The monitor remembers, per joint, the time at which the exceedance began; it trips when
    ``t - since > window`` while the exceedance lasts. Samples may arrive at any rate or
    irregularly; only the times matter. A non-finite error counts as above the threshold.
    If time runs backwards (clock reset), every exceedance restarts.

    ``thresholds``, ``windows`` and ``release`` are read-only arrays (fixed at construction);
    ``since``, ``last_above`` and ``peak`` are copies of the per-joint state. :meth:`update`
    (arrays) and :meth:`update_scalar` (one joint, plain floats, the per-step call of a PID
    node) run the same law on the same state.
    """

    def __init__(self, names: Sequence[str], thresholds, windows, release=0.0) -> None:
        self.names = tuple(names)
        n = len(self.names)
        thr = np.broadcast_to(np.asarray(thresholds, dtype=float), (n,)).tolist()
        win = np.broadcast_to(np.asarray(windows, dtype=float), (n,)).tolist()
        rel = np.broadcast_to(np.asarray(release, dtype=float), (n,)).tolist()
        for i, name in enumerate(self.names):
            check_range(f"safety.{name}.tracking_threshold", thr[i], 1e-9, 1e3)
            check_range(f"safety.{name}.tracking_window", win[i], 0.0, 1e4)
            check_range(f"safety.{name}.tracking_release", rel[i], 0.0, 1e4)
        self._thr, self._win, self._rel = thr, win, rel
        self.thresholds = _read_only(thr)
        self.windows = _read_only(win)
        self.release = _read_only(rel)
        self._since = [math.nan] * n
        self._last_above = [math.nan] * n
        self._peak = [0.0] * n
        self._t_last = -math.inf

    @classmethod
    def from_limits(cls, limits: Sequence[JointSafetyLimits]) -> TrackingErrorMonitor:
        """Build from the per-joint tracking settings (threshold, window, release)."""
        return cls(
            [lim.name for lim in limits],
            [lim.tracking_threshold for lim in limits],
            [lim.tracking_window for lim in limits],
            [lim.tracking_release for lim in limits],
        )

    @property
    def since(self) -> np.ndarray:
        """Per joint: start of the current exceedance, s (NaN: none)."""
        return np.array(self._since, dtype=float)

    @property
    def last_above(self) -> np.ndarray:
        """Per joint: last time ``|e|`` was above the threshold, s (NaN: never)."""
        return np.array(self._last_above, dtype=float)

    @property
    def peak(self) -> np.ndarray:
        """Per joint: peak ``|e|`` of the current exceedance, rad (0 outside one)."""
        return np.array(self._peak, dtype=float)

    def reset(self) -> None:
        """Forget every exceedance (after a reset)."""
        n = len(self.names)
        self._since = [math.nan] * n
        self._last_above = [math.nan] * n
        self._peak = [0.0] * n
        self._t_last = -math.inf

    def _fault(self, i: int, t: float) -> Fault:
        return Fault(
            self.names[i],
            FaultReason.TRACKING_ERROR,
            t=t,
            value=self._peak[i],  # peak |e| of the exceedance
            limit=self._thr[i],
            detail=f"for more than {self._win[i]:g} s",
        )

    def update(self, t: float, e) -> list[Fault]:
        """Feed the errors ``e`` (rad) at time ``t`` (s); return the faults of this sample."""
        t = float(t)
        if t < self._t_last:
            self.reset()
        self._t_last = t
        es = np.asarray(e, dtype=float).reshape(self.thresholds.shape).tolist()
        faults = []
        for i, ei in enumerate(es):
            self._since[i], self._last_above[i], self._peak[i], trip = _track_one(
                t,
                ei,
                self._thr[i],
                self._win[i],
                self._rel[i],
                self._since[i],
                self._last_above[i],
                self._peak[i],
            )
            if trip:
                faults.append(self._fault(i, t))
        return faults

    def update_scalar(self, t: float, e: float) -> Fault | None:
        """:meth:`update` for a one-joint monitor, in plain floats (no numpy, ~1 us).

        Parameters
        ----------
        t : float
            Time, s.
        e : float
            Tracking error, rad.

        Returns
        -------
        Fault or None
            The fault of this sample, if the joint trips.
        """
        if len(self._thr) != 1:
            raise ValueError(
                f"update_scalar needs a one-joint monitor, this one has {len(self._thr)}"
            )
        t = float(t)
        if t < self._t_last:
            self.reset()
        self._t_last = t
        self._since[0], self._last_above[0], self._peak[0], trip = _track_one(
            t,
            float(e),
            self._thr[0],
            self._win[0],
            self._rel[0],
            self._since[0],
            self._last_above[0],
            self._peak[0],
        )
        return self._fault(0, t) if trip else None


# --------------------------------------------------------------------------------------
# Watchdogs
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# E-stop state machine and ramp-in
# --------------------------------------------------------------------------------------
class SafetyState(StrEnum):
    """State of the graph."""

    RUNNING = "RUNNING"
    ESTOP = "ESTOP"
    RAMP_IN = "RAMP_IN"

    def __str__(self) -> str:
        return self.value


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
    """RUNNING -> ESTOP (zero input) -> reset -> RAMP_IN (from current position) -> RUNNING.

    Parameters
    ----------
    ramp_time : float
        s of the ramp-in after a reset.
    """

    def __init__(self, ramp_time: float = DEFAULT_RAMP_TIME) -> None:
        self.ramp_time = float(check_range("safety.ramp_time", ramp_time, 0.0, 60.0))
        self.state = SafetyState.RUNNING
        self.ramp: RampIn | None = None
        self.reason = ""
        self.n_estops = 0
        self.n_resets = 0

    def estop(self, reason: str = "") -> bool:
        """Enter ESTOP (from any state). Returns True if the state changed."""
        changed = self.state is not SafetyState.ESTOP
        if changed:
            self.n_estops += 1
            self.reason = reason
        self.state = SafetyState.ESTOP
        self.ramp = None
        return changed

    def reset(self, t: float, q) -> bool:
        """Leave ESTOP: ramp in from the current position ``q`` at time ``t``.

        Returns
        -------
        bool
            True if the machine was in ESTOP (and now is in RAMP_IN), False otherwise.
        """
        if self.state is not SafetyState.ESTOP:
            return False
        self.n_resets += 1
        self.reason = ""
        self.ramp = RampIn(t, q, self.ramp_time)
        self.state = SafetyState.RAMP_IN
        return True

    def update(self, t: float) -> SafetyState:
        """Advance time (RAMP_IN -> RUNNING once the ramp is done); return the state."""
        if self.state is SafetyState.RAMP_IN and self.ramp is not None and self.ramp.done(t):
            self.state = SafetyState.RUNNING
            self.ramp = None
        return self.state

    def input_scale(self, t: float) -> float:
        """Factor on the plant input: 0 in ESTOP, the ramp in RAMP_IN, 1 in RUNNING."""
        if self.state is SafetyState.ESTOP:
            return 0.0
        if self.state is SafetyState.RAMP_IN and self.ramp is not None:
            return self.ramp.scale(t)
        return 1.0


# --------------------------------------------------------------------------------------
# Node-level supervisors (what the nodes call)
# --------------------------------------------------------------------------------------
@dataclass
class _Counters:
    steps_zeroed: int = 0
    faults: int = 0


def machine_running(machine: EstopStateMachine) -> bool:
    """True unless ``machine`` is already in ESTOP."""
    return machine.state is not SafetyState.ESTOP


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
        self.last_input = np.zeros(len(self.names))

    @property
    def state(self) -> SafetyState:
        """Current :class:`SafetyState`."""
        return self.machine.state

    def on_command(self, joint: str, now: float) -> None:
        """A valid command for ``joint`` arrived at wall/monotonic time ``now``."""
        if self.watchdogs is not None and joint in self.watchdogs.dogs:
            self.watchdogs.feed(joint, now)

    def _raise(self, faults: Iterable[Fault]) -> None:
        new = self.latch.extend(faults)
        self.counters.faults += len(new)
        if new and self.config.estop_on_fault and any(f.level >= FaultLevel.ERROR for f in new):
            self.machine.estop("fault: " + "; ".join(f.message() for f in new))

    def filter_input(self, t: float, q, dq, u, now: float | None = None) -> np.ndarray:
        """Check the state, gate the input, apply the e-stop and ramp; return the safe input.

        Parameters
        ----------
        t : float
            Sim time of the state, s (monitors).
        q, dq : array_like
            Measured positions (rad) and velocities (rad/s).
        u : array_like
            Commanded inputs (latest command per joint).
        now : float, optional
            Monotonic wall time for the command watchdogs (defaults to ``t``).
        """
        now = t if now is None else now
        faults = self.limit_monitor.check(t, q, dq)
        if faults:
            self._raise(faults)
        out = [v if math.isfinite(v) else 0.0 for v in np.asarray(u, dtype=float).tolist()]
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
        u = np.array(out)
        self.last_input = u
        return u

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


def with_overrides(limits: JointSafetyLimits, **kw) -> JointSafetyLimits:
    """Copy of ``limits`` with some fields replaced (validated again)."""
    return replace(limits, **kw)


# --------------------------------------------------------------------------------------
# Network isolation
# --------------------------------------------------------------------------------------
DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def apply_discovery_default(env: MutableMapping[str, str]) -> bool:
    """Make DDS discovery localhost-only unless the user chose a range.

    Sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in ``env`` (e.g. ``os.environ``, before
    ``rclpy.init``) when neither it nor the deprecated ``ROS_LOCALHOST_ONLY`` is set, so that
    another machine on the network does not discover (and cannot command) the joints by
    default. An explicit ``SUBNET``, ``OFF`` or ``SYSTEM_DEFAULT`` is kept; ``ROS_STATIC_PEERS``
    still works with ``LOCALHOST`` (see docs/safety.md).

    Returns
    -------
    bool
        True if the default was applied.
    """
    if env.get(DISCOVERY_RANGE_VAR, "").strip() or env.get("ROS_LOCALHOST_ONLY", "").strip():
        return False
    env[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    return True


# --------------------------------------------------------------------------------------
# Stability of a gain set: the sampled loop of one joint (exo_sim.robustness)
# --------------------------------------------------------------------------------------
def pid_loop_matrix(A, B, C, joint: int, gains, dt: float) -> np.ndarray:
    """Discrete closed-loop matrix of one joint under the ``exo_sim.pid`` law, r = 0:
    :func:`exo_sim.robustness.pid_loop_matrix` (the one implementation)."""
    from exo_sim import robustness

    return robustness.pid_loop_matrix(A, B, C, joint, gains, dt)


def loop_growth_rate(A, B, C, joint: int, gains, dt: float) -> float:
    """``ln(rho) / dt`` (1/s) of the sampled loop of ``joint``: < 0 stable, > 0 unstable
    (:func:`exo_sim.robustness.discrete_growth_rate`, the one implementation; the other
    joints are held at their operating point, their decoupled modes do not count).

    A growth rate of ``s`` multiplies the amplitude of the slowest mode by ``e^s`` per second.
    """
    from exo_sim import robustness

    return robustness.discrete_growth_rate(A, B, C, joint, gains, dt)


def plant_loop_growth_rate(plant, joint: int, gains, dt: float, q0=None) -> float:
    """:func:`loop_growth_rate` of ``plant`` linearised at rest at ``q0`` (default: the
    ROM point nearest 0), with the plant's ``linearise``/``equilibrium_*`` methods."""
    if q0 is None:
        q0 = [min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits]
    from exo_sim import robustness

    A, B, C = robustness.linearise_at(plant, np.asarray(q0, dtype=float))
    return loop_growth_rate(A, B, C, joint, gains, dt)
