"""Safety limits of a joint, the graph-level settings and their defaults (docs/safety.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from exo_sim.errors import ConfigError, check_range

#: Defaults of the node graph (see docs/safety.md).
DEFAULT_HARD_MARGIN = 0.15  # rad beyond the ROM before a hard-limit fault (docs/safety.md)
DEFAULT_VELOCITY_FAULT_FACTOR = 2.0  # measured |dq| > 2 v_max is a fault
DEFAULT_TRACKING_THRESHOLD = 0.5  # rad
DEFAULT_TRACKING_WINDOW = 1.0  # s
DEFAULT_TRACKING_RELEASE = 0.25  # s |e| must stay below the threshold to end an exceedance
DEFAULT_RAMP_TIME = 1.0  # s
DEFAULT_COMMAND_TIMEOUT_FLOOR = 0.04  # s: DDS stalls of a loaded machine; < 50 ms kill budget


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


def with_overrides(limits: JointSafetyLimits, **kw) -> JointSafetyLimits:
    """Copy of ``limits`` with some fields replaced (validated again)."""
    return replace(limits, **kw)
