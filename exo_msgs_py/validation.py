"""Validation of incoming messages, drop counters, and fault/counter diagnostics.

Every subscriber callback of the graph runs its message through one of the ``check_*``
functions first. A bad message (NaN or inf values, wrong array lengths, unknown, missing or
duplicate joint names, no trajectory point) is *dropped*: the callback returns without
touching the controller or the plant, and :class:`DropCounters` counts it by reason. The
counters are rendered as ``/diagnostics`` key/values; the first drop of each reason is
flagged for logging, so that a flood of bad messages logs once per reason, not once per
message.

The checks are pure: they read the message fields (``name``, ``position``, ``velocity``,
``effort``, ``joint_names``, ``points``) and never publish, log or raise. Only
:func:`fault_status` and :func:`counters_status` build ``diagnostic_msgs`` messages.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache

from exo_sim.errors import ConfigError

__all__ = [
    "DropReason",
    "Verdict",
    "check_joint_state",
    "check_command",
    "check_trajectory",
    "DropCounters",
    "DroppedMessage",
    "require",
    "verdict_of",
    "fault_status",
    "counters_status",
]


class DropReason(StrEnum):
    """Why a message was dropped (used verbatim as the counter key)."""

    NON_FINITE = "non_finite"
    WRONG_LENGTH = "wrong_length"
    UNKNOWN_JOINT = "unknown_joint"
    MISSING_JOINT = "missing_joint"
    DUPLICATE_JOINT = "duplicate_joint"
    EMPTY = "empty"
    STALE = "stale"
    MALFORMED = "malformed"
    #: exo_msgs_py.inputs: longer than MAX_INPUT_BYTES (dropped unparsed)
    OVERSIZE = "oversize"
    #: exo_msgs_py.inputs: beyond the topic's slow-path budget of the cycle (unparsed)
    OVER_BUDGET = "over_budget"
    #: exo_msgs_py.inputs: a stamp that does not fit the receiver's schedule
    WRONG_STAMP = "wrong_stamp"
    #: a command from another process on the control host's command topics (ignored)
    FOREIGN = "foreign"


@dataclass(frozen=True)
class Verdict:
    """Result of a check.

    Attributes
    ----------
    ok : bool
        True if the message may be used.
    reason : DropReason or None
        Why it must be dropped (None if ok).
    detail : str
        The field and what was wrong with it, e.g. ``position has 3 values for 4 names``.
    """

    ok: bool
    reason: DropReason | None = None
    detail: str = ""

    def __bool__(self) -> bool:
        return self.ok


_OK = Verdict(True)


def _drop(reason: DropReason, detail: str) -> Verdict:
    return Verdict(False, reason, detail)


def _floats(field: str, values) -> Verdict:
    # plain-Python loop: for a handful of values it is ~20x faster than going through numpy
    try:
        for k, v in enumerate(values):
            if not math.isfinite(v):
                return _drop(DropReason.NON_FINITE, f"{field}[{k}] = {v} is not finite")
    except TypeError:
        return _drop(DropReason.MALFORMED, f"{field} is not numeric")
    return _OK


@lru_cache(maxsize=256)
def _names_verdict(
    field: str, names: tuple[str, ...], known: frozenset[str], required: tuple[str, ...]
) -> Verdict:
    if not names:
        return _drop(DropReason.EMPTY, f"{field} is empty")
    seen: set[str] = set()
    for n in names:
        if n not in known:
            return _drop(
                DropReason.UNKNOWN_JOINT,
                f"{field} has unknown joint {n!r} (allowed: {', '.join(sorted(known))})",
            )
        if n in seen:
            return _drop(DropReason.DUPLICATE_JOINT, f"{field} has joint {n!r} twice")
        seen.add(n)
    for r in required:
        if r not in seen:
            return _drop(DropReason.MISSING_JOINT, f"{field} lacks joint {r!r}")
    return _OK


def _check_names(
    field: str, names: Sequence[str], known: Collection[str], required: Iterable[str]
) -> Verdict:
    try:
        key = tuple(names)
        hash(key)
    except TypeError:
        return _drop(DropReason.MALFORMED, f"{field} is not a list of strings")
    known = known if isinstance(known, frozenset) else frozenset(known)
    return _names_verdict(field, key, known, tuple(required))


_STATE_FIELDS = ("position", "velocity", "effort")
_POINT_FIELDS = ("positions", "velocities", "accelerations", "effort")


def _check_arrays(n: int, fields, arrays, required: Collection[str], prefix: str = "") -> Verdict:
    for name, values in zip(fields, arrays, strict=True):
        size = len(values)
        if size == 0 and name not in required:
            continue
        if size != n:
            return _drop(
                DropReason.WRONG_LENGTH,
                f"{prefix}{name} has {size} values for {n} joint names (allowed: {n}"
                + ("" if name in required else " or 0")
                + ")",
            )
        verdict = _floats(f"{prefix}{name}", values) if n else _OK
        if not verdict:
            return verdict
    return _OK


def check_joint_state(
    msg,
    known_joints: Collection[str],
    required_joints: Iterable[str] = (),
    required_fields: Collection[str] = ("position",),
) -> Verdict:
    """Check a ``sensor_msgs/JointState`` (``/joint_states``).

    Parameters
    ----------
    msg
        The message (anything with ``name``, ``position``, ``velocity``, ``effort``).
    known_joints : collection of str
        Joint names that may appear (the robot's joints).
    required_joints : iterable of str
        Joints that must appear (a PID node's own joint).
    required_fields : collection of str
        Arrays that must have one value per name; the others may be empty (REP: an empty
        array means "not reported") or have one value per name.

    Returns
    -------
    Verdict
    """
    try:
        names = msg.name
        arrays = (msg.position, msg.velocity, msg.effort)
        n = len(names)
    except (AttributeError, TypeError):
        return _drop(DropReason.MALFORMED, "not a JointState")
    verdict = _check_names("name", names, known_joints, required_joints)
    if not verdict:
        return verdict
    try:
        return _check_arrays(n, _STATE_FIELDS, arrays, required_fields)
    except TypeError:
        return _drop(DropReason.MALFORMED, "an array of the JointState is not a sequence")


def check_command(msg, joint: str) -> Verdict:
    """Check a command (``sensor_msgs/JointState`` on ``/exo/<joint>/command``).

    The contract: ``name == [joint]``, ``effort == [u]`` with ``u`` finite; ``position``
    and ``velocity`` empty or of length 1 and finite.
    """
    return check_joint_state(msg, (joint,), (joint,), ("effort",))


def check_trajectory(
    msg, known_joints: Collection[str], required_joints: Iterable[str] = ()
) -> Verdict:
    """Check a ``trajectory_msgs/JointTrajectory`` (``/exo/reference``).

    Every point must have one finite position per joint name; velocities, accelerations and
    efforts must be empty or have one finite value per name.
    """
    try:
        names = msg.joint_names
        points = msg.points
        n = len(names)
    except (AttributeError, TypeError):
        return _drop(DropReason.MALFORMED, "not a JointTrajectory")
    verdict = _check_names("joint_names", names, known_joints, required_joints)
    if not verdict:
        return verdict
    if not points:
        return _drop(DropReason.EMPTY, "points is empty")
    for k, p in enumerate(points):
        try:
            arrays = (p.positions, p.velocities, p.accelerations, p.effort)
            verdict = _check_arrays(n, _POINT_FIELDS, arrays, ("positions",), f"points[{k}].")
        except (AttributeError, TypeError):
            return _drop(DropReason.MALFORMED, f"points[{k}] is not a JointTrajectoryPoint")
        if not verdict:
            return verdict
    return _OK


class DroppedMessage(ConfigError):
    """Raised by :func:`require` for a bad message; carries the :class:`Verdict`.

    It is a :class:`~exo_sim.errors.ConfigError`, so a node's guarded callback that drops
    messages on ``ConfigError`` drops it too, and can count it by ``verdict.reason``.
    """

    def __init__(self, topic: str, verdict: Verdict) -> None:
        self.verdict = verdict
        super().__init__(topic, f"dropped ({verdict.reason}): {verdict.detail}")


def require(topic: str, verdict: Verdict) -> None:
    """Raise :class:`DroppedMessage` unless ``verdict`` is ok."""
    if not verdict.ok:
        raise DroppedMessage(topic, verdict)


def verdict_of(exc: Exception) -> Verdict:
    """The :class:`Verdict` of a drop: the carried one, or MALFORMED with the message."""
    v = getattr(exc, "verdict", None)
    return v if isinstance(v, Verdict) else Verdict(False, DropReason.MALFORMED, str(exc))


class DropCounters:
    """Per-node counters of dropped messages, by topic and reason.

    Examples
    --------
    >>> c = DropCounters()
    >>> v = Verdict(False, DropReason.NON_FINITE, "position[0] = nan is not finite")
    >>> c.record("/joint_states", v)
    True
    >>> c.record("/joint_states", v)   # same reason again: counted, not flagged for logging
    False
    >>> c.total
    2
    """

    def __init__(self) -> None:
        self.counts: dict[tuple[str, str], int] = {}
        self.accepted: dict[str, int] = {}
        self.last_detail: dict[tuple[str, str], str] = {}

    def record(self, topic: str, verdict: Verdict) -> bool:
        """Count ``verdict`` for ``topic``.

        Returns
        -------
        bool
            True if this is the first drop of this (topic, reason): the caller logs it.
            False for accepted messages and for repeated drops.
        """
        if verdict.ok:
            self.accepted[topic] = self.accepted.get(topic, 0) + 1
            return False
        key = (topic, str(verdict.reason))
        first = key not in self.counts
        self.counts[key] = self.counts.get(key, 0) + 1
        self.last_detail[key] = verdict.detail
        return first

    @property
    def total(self) -> int:
        """Total dropped messages."""
        return sum(self.counts.values())

    def by_reason(self) -> dict[str, int]:
        """Dropped messages per reason, all topics together."""
        out: dict[str, int] = {}
        for (_, reason), n in self.counts.items():
            out[reason] = out.get(reason, 0) + n
        return out

    def diagnostic_values(self) -> list[tuple[str, str]]:
        """``/diagnostics`` key/values: ``dropped_total``, ``dropped.<reason>`` (every
        reason, zeros included), ``dropped.<topic>.<reason>`` and ``last_drop.<topic>``.
        """
        kv = [("dropped_total", str(self.total))]
        per_reason = self.by_reason()
        kv += [(f"dropped.{r.value}", str(per_reason.get(r.value, 0))) for r in DropReason]
        for (topic, reason), n in sorted(self.counts.items()):
            kv.append((f"dropped.{topic}.{reason}", str(n)))
        for (topic, reason), detail in sorted(self.last_detail.items()):
            kv.append((f"last_drop.{topic}.{reason}", detail))
        return kv


# ----------------------------------------------------------------------------------------
# diagnostic_msgs builders (the only ROS-typed part of this module)
# ----------------------------------------------------------------------------------------
def _status(level: int, name: str, message: str, hardware_id: str, values):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(
        level=bytes([int(level)]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values],
    )


def fault_status(node: str, fault, hardware_id: str = ""):
    """``DiagnosticStatus`` for one :class:`exo_sim.safety.Fault`.

    ``name`` is ``<node>: <joint>``; ``values`` hold ``joint``, ``reason``, ``value``,
    ``limit`` and ``t``; ``level`` is the fault's level (ERROR for faults).
    """
    values = [("joint", fault.joint), ("reason", str(fault.reason))]
    for key in ("value", "limit", "t"):
        v = getattr(fault, key)
        if not (isinstance(v, float) and math.isnan(v)):
            values.append((key, f"{v:.6g}"))
    if fault.detail:
        values.append(("detail", fault.detail))
    return _status(
        int(fault.level),
        f"{node}: {fault.joint}",
        fault.message(),
        hardware_id or fault.joint,
        values,
    )


def counters_status(
    node: str,
    counters: DropCounters,
    extra=(),
    level: int | None = None,
    message: str | None = None,
):
    """``DiagnosticStatus`` ``<node>: input`` with the drop counters (and ``extra`` kv).

    Level WARN if anything was dropped, OK otherwise (unless ``level`` is given).
    """
    if level is None:
        level = 1 if counters.total else 0
    if message is None:
        message = f"{counters.total} message(s) dropped" if counters.total else "input ok"
    return _status(
        level, f"{node}: input", message, node, list(counters.diagnostic_values()) + list(extra)
    )
