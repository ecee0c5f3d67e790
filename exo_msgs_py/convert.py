"""numpy <-> message conversions for the node graph.

Every function that builds a message takes an optional pre-built ``msg`` and fills it in
place, so that the hot path of a node allocates nothing but the arrays. Every function that
reads a message validates it and raises :class:`exo_sim.errors.ConfigError` naming the
field, so that a node can drop a malformed message (see ``exo_ros.nodes.common``) instead of
crashing.

Time stamps are integer nanoseconds (``t_ns``) on the wire: in lockstep, step ``k`` is
stamped ``k * dt_ns`` with ``dt_ns = round(1e9 / rate_hz)``.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_sim.errors import ConfigError

__all__ = [
    "CONTROLLER_STATE_FIELDS",
    "CONTROLLER_STATE_LABEL",
    "ns_to_time",
    "time_to_ns",
    "seconds_to_ns",
    "dt_ns_of_rate",
    "clock",
    "clock_to_ns",
    "joint_state",
    "joint_state_to_arrays",
    "command",
    "command_to_value",
    "reference",
    "reference_to_arrays",
    "controller_state",
    "controller_state_to_dict",
    "controller_state_to_array",
    "diagnostic_status",
    "diagnostic_array",
    "diagnostic_values",
    "LEVEL_OK",
    "LEVEL_WARN",
    "LEVEL_ERROR",
    "LEVEL_STALE",
]

#: Layout of ``/exo/<joint>/controller_state`` ``data`` (one value per field, in this order).
CONTROLLER_STATE_FIELDS: tuple[str, ...] = (
    "t",  # s, time of the state this output answers
    "reference",  # rad (r_k)
    "feedback",  # rad (y_k)
    "error",  # rad (r_k - y_k)
    "p",  # P term, input units (V; RAX-1 linear: u)
    "i",  # I term (integrator state after the update)
    "d",  # D term (filtered derivative state)
    "output",  # saturated output u_k
    "saturated",  # 1.0 if the output was clipped to [u_min, u_max], else 0.0
)
CONTROLLER_STATE_LABEL = ",".join(CONTROLLER_STATE_FIELDS)

LEVEL_OK = DiagnosticStatus.OK
LEVEL_WARN = DiagnosticStatus.WARN
LEVEL_ERROR = DiagnosticStatus.ERROR
LEVEL_STALE = DiagnosticStatus.STALE

_NS = 1_000_000_000


# --- time ----------------------------------------------------------------------------------
def ns_to_time(t_ns: int, stamp: Time | None = None) -> Time:
    """Return (or fill) a ``builtin_interfaces/Time`` for ``t_ns`` nanoseconds (>= 0)."""
    t_ns = int(t_ns)
    if t_ns < 0:
        raise ConfigError("stamp", f"= {t_ns} ns must be >= 0")
    stamp = Time() if stamp is None else stamp
    stamp.sec = t_ns // _NS
    stamp.nanosec = t_ns % _NS
    return stamp


def time_to_ns(stamp: Time) -> int:
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds."""
    return stamp.sec * _NS + stamp.nanosec


def seconds_to_ns(t: float) -> int:
    """Return ``t`` seconds as the nearest integer nanoseconds."""
    return int(round(float(t) * _NS))


def dt_ns_of_rate(rate_hz: float) -> int:
    """Return the step in integer nanoseconds for ``rate_hz`` (``round(1e9 / rate_hz)``)."""
    return int(round(_NS / float(rate_hz)))


def clock(t_ns: int, msg: Clock | None = None) -> Clock:
    """Return (or fill) a ``rosgraph_msgs/Clock`` at ``t_ns``."""
    msg = Clock() if msg is None else msg
    ns_to_time(t_ns, msg.clock)
    return msg


def clock_to_ns(msg: Clock) -> int:
    """Return the time of a ``rosgraph_msgs/Clock`` in nanoseconds."""
    return time_to_ns(msg.clock)


# --- helpers -------------------------------------------------------------------------------
def _darr(values) -> array:
    """``values`` as an ``array('d')`` (what rclpy stores; assigning one skips its checks)."""
    if type(values) is np.ndarray and values.dtype == np.float64:
        return array("d", values.tobytes() if values.ndim == 1 else values.ravel().tobytes())
    if type(values) in (list, tuple, array):
        try:
            return array("d", values)
        except TypeError:
            pass
    return array("d", np.ascontiguousarray(values, dtype=np.float64).ravel().tobytes())


def _read(field: str, seq, n: int, *, allow_empty: bool = False) -> np.ndarray | None:
    if len(seq) == 0 and allow_empty:
        return None
    if len(seq) != n:
        raise ConfigError(field, f"has {len(seq)} values, expected {n}")
    if type(seq) is array and seq.typecode == "d":
        arr = np.frombuffer(seq, dtype=np.float64).copy()
    else:
        arr = np.array(seq, dtype=float)
    if not all(map(math.isfinite, seq if type(seq) is array else arr.tolist())):
        raise ConfigError(field, f"= {arr} must be finite (no NaN or inf)")
    return arr


def _order(field: str, msg_names: Sequence[str], names: Sequence[str] | None) -> np.ndarray | None:
    """Index array mapping ``names`` into ``msg_names`` (None when identical)."""
    msg_names = list(msg_names)
    if names is None or msg_names == list(names):
        return None
    try:
        return np.array([msg_names.index(n) for n in names], dtype=int)
    except ValueError as exc:
        raise ConfigError(
            field, f"= {msg_names} does not hold every expected joint {list(names)}"
        ) from exc


# --- joint states --------------------------------------------------------------------------
def joint_state(
    names: Sequence[str],
    t_ns: int,
    position,
    velocity=None,
    effort=None,
    msg: JointState | None = None,
) -> JointState:
    """Return (or fill) a ``sensor_msgs/JointState``.

    Parameters
    ----------
    names : sequence of str
        Joint names; only written when ``msg`` is new or its names differ.
    t_ns : int
        ``header.stamp`` in nanoseconds.
    position, velocity, effort : array_like
        rad, rad/s, N·m; ``velocity``/``effort`` may be None (left empty).
    msg : JointState, optional
        Pre-built message to fill in place.
    """
    msg = JointState() if msg is None else msg
    names = names if type(names) is list else list(names)
    if msg.name != names:
        msg.name = list(names)
    ns_to_time(t_ns, msg.header.stamp)
    msg.position = _darr(position)
    msg.velocity = _darr(velocity) if velocity is not None else array("d")
    msg.effort = _darr(effort) if effort is not None else array("d")
    return msg


def joint_state_to_arrays(
    msg: JointState, names: Sequence[str] | None = None
) -> tuple[int, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Return ``(t_ns, position, velocity, effort)`` of a ``JointState``.

    Parameters
    ----------
    msg : JointState
    names : sequence of str, optional
        Expected joints; the arrays are returned in this order.

    Raises
    ------
    ConfigError
        If a field has the wrong length, holds NaN/inf, or a joint is missing.
    """
    n = len(msg.name)
    q = _read("joint_states.position", msg.position, n)
    dq = _read("joint_states.velocity", msg.velocity, n, allow_empty=True)
    tau = _read("joint_states.effort", msg.effort, n, allow_empty=True)
    idx = _order("joint_states.name", msg.name, names)
    if idx is not None:
        q = q[idx]
        dq = None if dq is None else dq[idx]
        tau = None if tau is None else tau[idx]
    return time_to_ns(msg.header.stamp), q, dq, tau


# --- commands ------------------------------------------------------------------------------
def command(joint: str, t_ns: int, u: float, msg: JointState | None = None) -> JointState:
    """Return (or fill) the command of one joint: ``name [joint]``, ``effort [u]``.

    ``header.stamp`` is the stamp of the state the command answers.
    """
    msg = JointState() if msg is None else msg
    if len(msg.name) != 1 or msg.name[0] != joint:
        msg.name = [joint]
    ns_to_time(t_ns, msg.header.stamp)
    msg.effort = array("d", (float(u),))
    return msg


def command_to_value(msg: JointState, joint: str | None = None) -> tuple[int, float]:
    """Return ``(t_ns, u)`` of a command message.

    Raises
    ------
    ConfigError
        If it names another joint, carries not exactly one effort, or a non-finite one.
    """
    names = msg.name
    if joint is not None and (len(names) != 1 or names[0] != joint):
        raise ConfigError("command.name", f"= {list(names)}, expected [{joint!r}]")
    effort = msg.effort
    if len(effort) != 1:
        raise ConfigError("command.effort", f"has {len(effort)} values, expected 1")
    u = effort[0]
    if not math.isfinite(u):
        raise ConfigError("command.effort", f"= {u} must be finite (no NaN or inf)")
    stamp = msg.header.stamp
    return stamp.sec * _NS + stamp.nanosec, u


# --- reference -----------------------------------------------------------------------------
def reference(
    names: Sequence[str],
    t_ns: int,
    position,
    velocity=None,
    msg: JointTrajectory | None = None,
) -> JointTrajectory:
    """Return (or fill) a one-point ``trajectory_msgs/JointTrajectory``.

    ``header.stamp`` is the time the reference is for; the point has
    ``time_from_start = 0``, positions in rad and velocities in rad/s.
    """
    msg = JointTrajectory() if msg is None else msg
    names = names if type(names) is list else list(names)
    if msg.joint_names != names:
        msg.joint_names = list(names)
    ns_to_time(t_ns, msg.header.stamp)
    if len(msg.points) != 1:
        msg.points = [JointTrajectoryPoint()]
    pt = msg.points[0]
    pt.positions = _darr(position)
    pt.velocities = _darr(velocity) if velocity is not None else array("d")
    return msg


def reference_to_arrays(
    msg: JointTrajectory, names: Sequence[str] | None = None
) -> tuple[int, np.ndarray, np.ndarray | None]:
    """Return ``(t_ns, position, velocity)`` of a one-point reference.

    Raises
    ------
    ConfigError
        If the message has no point, wrong lengths, NaN/inf, or misses a joint.
    """
    if len(msg.points) < 1:
        raise ConfigError("reference.points", "is empty, expected one point")
    n = len(msg.joint_names)
    pt = msg.points[0]
    pos = _read("reference.positions", pt.positions, n)
    vel = _read("reference.velocities", pt.velocities, n, allow_empty=True)
    idx = _order("reference.joint_names", msg.joint_names, names)
    if idx is not None:
        pos = pos[idx]
        vel = None if vel is None else vel[idx]
    return time_to_ns(msg.header.stamp), pos, vel


# --- controller state ----------------------------------------------------------------------
def controller_state(values, msg: Float64MultiArray | None = None) -> Float64MultiArray:
    """Return (or fill) a controller state; ``values`` in :data:`CONTROLLER_STATE_FIELDS` order.

    The layout has one dimension labelled :data:`CONTROLLER_STATE_LABEL`, size = stride = 9.
    """
    n = len(CONTROLLER_STATE_FIELDS)
    if msg is None:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=CONTROLLER_STATE_LABEL, size=n, stride=n)]
        msg.layout.data_offset = 0
    data = _darr(values)
    if len(data) != n:
        raise ConfigError("controller_state.data", f"has {len(data)} values, expected {n}")
    msg.data = data
    return msg


def controller_state_to_array(msg: Float64MultiArray) -> np.ndarray:
    """Return the 9 controller-state values, checking the layout label."""
    dims = msg.layout.dim
    if len(dims) != 1 or dims[0].label != CONTROLLER_STATE_LABEL:
        raise ConfigError("controller_state.layout", f"label must be {CONTROLLER_STATE_LABEL!r}")
    n = len(CONTROLLER_STATE_FIELDS)
    if len(msg.data) != n:
        raise ConfigError("controller_state.data", f"has {len(msg.data)} values, expected {n}")
    return np.array(msg.data, dtype=float)


def controller_state_to_dict(msg: Float64MultiArray) -> dict[str, float]:
    """Return the controller state as ``{field: value}``."""
    return dict(zip(CONTROLLER_STATE_FIELDS, controller_state_to_array(msg).tolist(), strict=True))


# --- diagnostics ---------------------------------------------------------------------------
def diagnostic_status(
    name: str,
    level: int | bytes,
    message: str,
    values: Mapping[str, object] | None = None,
    hardware_id: str = "",
) -> DiagnosticStatus:
    """Return a ``diagnostic_msgs/DiagnosticStatus``; values are written with ``str``."""
    st = DiagnosticStatus()
    st.level = level if isinstance(level, bytes) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return st


def _fmt(v: object) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


def diagnostic_array(t_ns: int, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """Return a ``diagnostic_msgs/DiagnosticArray`` stamped ``t_ns``."""
    msg = DiagnosticArray()
    ns_to_time(t_ns, msg.header.stamp)
    msg.status = list(statuses)
    return msg


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """Return the key/value pairs of a ``DiagnosticStatus`` as a dict."""
    return {kv.key: kv.value for kv in status.values}
