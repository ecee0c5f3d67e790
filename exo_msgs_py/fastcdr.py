"""Hand-written CDR encoders/decoders of the graph's hot-path messages (serialized publishing).

``rclpy`` publishers accept serialized ``bytes`` (``Publisher.publish(b)`` calls
``publish_raw``) and subscriptions created with ``raw=True`` hand the callback ``bytes``.
Skipping rclpy's Python <-> C message conversion saves roughly 10–25 µs per publish and
20–40 µs per received message (measured in one process, loaded 2-core machine).

Wire format: the 4-byte encapsulation header ``00 01 00 00`` (CDR little endian), then
XCDR1 with every primitive aligned to its size relative to the end of the header; strings
are ``uint32 length (with NUL) + bytes + NUL``; a ``sequence<double>`` is its ``uint32``
length followed by an alignment to 8 when it has elements. The output is the exact CDR
content: it equals ``rclpy.serialization.serialize_message`` byte for byte up to the end of
the content, except the alignment padding, which rmw leaves uninitialised and which we
write as zeros. rmw's serialised length can run on past the content: its size calculator
counts an alignment to 8 for every ``sequence<double>``, also an empty one, and the buffer
keeps that length with the extra bytes never written (uninitialised memory: a JointState
command with empty ``position`` and ``velocity`` is 68 bytes where the content ends at 60).
Readers that require the exact length (rosbags: "CDR message size mismatch") refuse
those; rclpy, mcap-ros2-support and rosbags all read the exact content, so that is what we
publish (``tests/test_fastcdr.py`` checks the bytes, ``tests/test_bag_third_party.py`` that
every message of a recorded graph decodes in all three).

Encoders are *templates*: everything but the stamp and the doubles is built once; a call
only packs the numbers into a copy of the template.

Receiving: ``Encoder.match(b)`` is the fast path for the graph's own messages. It returns
the numbers only when ``b`` has exactly the encoder's layout (same names, same array
lengths, zero padding) and every value is finite, i.e. when the message certainly passes
``exo_msgs_py.validation``; otherwise None. Anything else (another publisher's padding,
other names, NaN, a malformed buffer) goes through ``parse_*``, which builds a light view
with the fields of the ROS message (``header.stamp.sec``, ``name``, ``position``, ...), so
that the very same ``validation.check_*`` and ``convert.*_to_*`` functions judge it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from exo_sim.errors import ConfigError

__all__ = [
    "CdrWriter",
    "JointStateEncoder",
    "CommandEncoder",
    "ReferenceEncoder",
    "ControllerStateEncoder",
    "ClockEncoder",
    "decode_joint_state",
    "decode_command",
    "decode_reference",
    "decode_clock",
    "parse_joint_state",
    "parse_trajectory",
    "JointStateView",
    "JointTrajectoryView",
]

_ENCAP = b"\x00\x01\x00\x00"
_NS = 1_000_000_000
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_isfinite = math.isfinite


class CdrWriter:
    """Minimal XCDR1 little-endian writer; records which bytes are alignment padding."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAP)
        self.pad = bytearray(4)  # 1 = padding byte

    @property
    def pos(self) -> int:
        """Offset in the payload (after the encapsulation header)."""
        return len(self.buf) - 4

    def align(self, n: int) -> None:
        k = (-self.pos) % n
        self.buf += b"\x00" * k
        self.pad += b"\x01" * k

    def _raw(self, b: bytes) -> None:
        self.buf += b
        self.pad += b"\x00" * len(b)

    def u32(self, v: int) -> int:
        self.align(4)
        off = len(self.buf)
        self._raw(_U32.pack(v))
        return off

    def stamp(self, sec: int, nsec: int) -> int:
        self.align(4)
        off = len(self.buf)
        self._raw(_STAMP.pack(sec, nsec))
        return off

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self._raw(b + b"\x00")

    def strings(self, seq: Sequence[str]) -> None:
        self.u32(len(seq))
        for s in seq:
            self.string(s)

    def doubles(self, values: Sequence[float]) -> int:
        """Write a ``sequence<double>``; return the byte offset of its first element.

        Fast CDR aligns the elements to 8 only when there are some.
        """
        self.u32(len(values))
        if values:
            self.align(8)
        off = len(self.buf)
        self._raw(struct.pack(f"<{len(values)}d", *values))
        return off

    def data(self) -> bytes:
        """The message: the exact CDR content, no trailing bytes."""
        return bytes(self.buf)


def _header(w: CdrWriter, frame_id: str = "") -> int:
    off = w.stamp(0, 0)
    w.string(frame_id)
    return off


def _check_stamp(t_ns: int) -> int:
    t_ns = int(t_ns)
    if t_ns < 0:
        raise ConfigError("stamp", f"= {t_ns} ns must be >= 0")
    return t_ns


class JointStateEncoder:
    """Serialized ``sensor_msgs/JointState`` for fixed ``names`` (position, velocity, effort).

    ``encode(t_ns, position, velocity, effort)``: each array has ``len(names)`` values;
    ``has_velocity`` / ``has_effort`` False leave those fields empty.
    """

    def __init__(self, names: Sequence[str], has_velocity: bool = True, has_effort: bool = True):
        self.names = tuple(names)
        n = len(self.names)
        self.n = n
        self.has_velocity, self.has_effort = has_velocity, has_effort
        w = CdrWriter()
        so = _header(w)
        w.strings(self.names)
        po = w.doubles([0.0] * n)
        vo = w.doubles([0.0] * (n if has_velocity else 0))
        eo = w.doubles([0.0] * (n if has_effort else 0))
        self.template = w.data()
        self.padding = bytes(w.pad)
        self._so = so
        nv, ne = (n if has_velocity else 0), (n if has_effort else 0)
        # stamp ... position | const | velocity | const | effort
        t = self.template
        fmt = f"<iI{po - so - 8}s{n}d"
        consts = [t[so + 8 : po]]
        end = po + 8 * n
        if nv:
            fmt += f"{vo - end}s{nv}d"
            consts.append(t[end:vo])
            end = vo + 8 * nv
        if ne:
            fmt += f"{eo - end}s{ne}d"
            consts.append(t[end:eo])
            end = eo + 8 * ne
        layout = struct.Struct(fmt)
        self._pack, self._unpack = layout.pack, layout.unpack_from
        self._head, self._tail = t[:so], t[end:]
        self._consts = consts
        # where the constant chunks and the arrays sit in the unpacked tuple
        self._const_at, spans, i = [2], [(3, 3 + n)], 3 + n
        for size in (nv, ne):
            if size:
                self._const_at.append(i)
                spans.append((i + 1, i + 1 + size))
                i += 1 + size
            else:
                spans.append((0, 0))
        self._spans = tuple(spans)

    def match(self, b: bytes) -> tuple[int, tuple, tuple, tuple] | None:
        """``(t_ns, position, velocity, effort)`` if ``b`` has exactly this layout and only
        finite values (then it passes ``validation.check_joint_state``), else None."""
        if len(b) != len(self.template) or not b.startswith(self._head):
            return None
        v = self._unpack(b, len(self._head))
        for i, c in zip(self._const_at, self._consts, strict=True):
            if v[i] != c:
                return None
        if b[len(b) - len(self._tail) :] != self._tail:
            return None
        (a0, b0), (a1, b1), (a2, b2) = self._spans
        q, dq, tau = v[a0:b0], v[a1:b1], v[a2:b2]
        # a sum of finite values that overflows only sends a valid message to the slow path
        if not _isfinite(sum(q) + sum(dq) + sum(tau)):
            return None
        return v[0] * _NS + v[1], q, dq, tau

    def encode(self, t_ns: int, position, velocity=None, effort=None) -> bytes:
        t_ns = _check_stamp(t_ns)
        c = self._consts
        n = self.n
        args = [t_ns // _NS, t_ns % _NS, c[0], *_floats("joint_states.position", position, n)]
        if self.has_velocity:
            args += [c[1], *_floats("joint_states.velocity", velocity, n)]
        if self.has_effort:
            args += [c[-1], *_floats("joint_states.effort", effort, n)]
        return self._head + self._pack(*args) + self._tail

    def content_filter(self, used: Sequence[str] | None = None,
                       fields: Sequence[str] = ("position",)) -> str:
        """DDS filter expression of this layout (``exo_msgs_py.content_filter``): these
        names in this order, ``fields`` finite for the ``used`` joints (default all)."""
        from exo_msgs_py import content_filter

        return content_filter.joint_state(self.names, self.names if used is None else used,
                                          fields)


def _floats(field: str, values, n: int) -> list[float]:
    vals = values.tolist() if hasattr(values, "tolist") else list(values)
    if len(vals) != n:
        raise ConfigError(field, f"has {len(vals)} values, expected {n}")
    return vals


class CommandEncoder:
    """Serialized command of one joint: ``JointState(name=[joint], effort=[u])``."""

    def __init__(self, joint: str):
        self.joint = joint
        w = CdrWriter()
        so = _header(w)
        w.strings([joint])
        w.doubles([])
        w.doubles([])
        eo = w.doubles([0.0])
        self.template = w.data()
        self.padding = bytes(w.pad)
        t = self.template
        layout = struct.Struct(f"<iI{eo - so - 8}sd")
        self._pack, self._unpack = layout.pack, layout.unpack_from
        self._head, self._mid, self._tail = t[:so], t[so + 8 : eo], t[eo + 8 :]

    def match(self, b: bytes) -> tuple[int, float] | None:
        """``(t_ns, u)`` if ``b`` is exactly this joint's command with a finite ``u`` (then it
        passes ``validation.check_command``), else None."""
        if len(b) != len(self.template) or not b.startswith(self._head):
            return None
        sec, nsec, mid, u = self._unpack(b, len(self._head))
        if mid != self._mid or not _isfinite(u) or not b.endswith(self._tail):
            return None
        return sec * _NS + nsec, u

    def encode(self, t_ns: int, u: float) -> bytes:
        t_ns = _check_stamp(t_ns)
        return self._head + self._pack(t_ns // _NS, t_ns % _NS, self._mid, float(u)) + self._tail

    def content_filter(self) -> str:
        """DDS filter expression of this layout (``exo_msgs_py.content_filter.command``)."""
        from exo_msgs_py import content_filter

        return content_filter.command(self.joint)


class ControllerStateEncoder:
    """Serialized ``/exo/<joint>/controller_state`` (``Float64MultiArray``, 9 values)."""

    def __init__(self) -> None:
        from exo_msgs_py.convert import CONTROLLER_STATE_FIELDS, CONTROLLER_STATE_LABEL

        n = len(CONTROLLER_STATE_FIELDS)
        self.n = n
        w = CdrWriter()
        w.u32(1)
        w.string(CONTROLLER_STATE_LABEL)
        w.u32(n)
        w.u32(n)
        w.u32(0)  # data_offset
        do = w.doubles([0.0] * n)
        self.template = w.data()
        self.padding = bytes(w.pad)
        self._head = self.template[:do]
        self._pack = struct.Struct(f"<{n}d").pack

    def encode(self, values) -> bytes:
        return self._head + self._pack(*_floats("controller_state.data", values, self.n))


class ClockEncoder:
    """Serialized ``rosgraph_msgs/Clock``."""

    def encode(self, t_ns: int) -> bytes:
        t_ns = _check_stamp(t_ns)
        return _ENCAP + _STAMP.pack(t_ns // _NS, t_ns % _NS)


class ReferenceEncoder:
    """Serialized one-point ``trajectory_msgs/JointTrajectory`` for fixed ``names``.

    Positions and velocities (``has_velocity``); accelerations and effort empty,
    ``time_from_start = 0``.
    """

    def __init__(self, names: Sequence[str], has_velocity: bool = True):
        self.names = tuple(names)
        n = len(self.names)
        self.n = n
        self.has_velocity = has_velocity
        w = CdrWriter()
        so = _header(w)
        w.strings(self.names)
        w.u32(1)  # one point
        po = w.doubles([0.0] * n)
        vo = w.doubles([0.0] * (n if has_velocity else 0))
        w.doubles([])  # accelerations
        w.doubles([])  # effort
        w.stamp(0, 0)  # time_from_start (Duration: int32 sec, uint32 nanosec)
        self.template = w.data()
        self.padding = bytes(w.pad)
        t = self.template
        fmt = f"<iI{po - so - 8}s{n}d"
        self._consts = [t[so + 8 : po]]
        end = po + 8 * n
        if has_velocity:
            fmt += f"{vo - end}s{n}d"
            self._consts.append(t[end:vo])
            end = vo + 8 * n
        layout = struct.Struct(fmt)
        self._pack, self._unpack = layout.pack, layout.unpack_from
        self._head, self._tail = t[:so], t[end:]

    def match(self, b: bytes) -> tuple[int, tuple, tuple] | None:
        """``(t_ns, positions, velocities)`` if ``b`` has exactly this layout (one point, no
        accelerations or effort, ``time_from_start`` 0) and only finite values (then it
        passes ``validation.check_trajectory``), else None."""
        if len(b) != len(self.template) or not b.startswith(self._head):
            return None
        v = self._unpack(b, len(self._head))
        n = self.n
        if v[2] != self._consts[0] or not b.endswith(self._tail):
            return None
        pos = v[3 : 3 + n]
        vel = ()
        if self.has_velocity:
            if v[3 + n] != self._consts[1]:
                return None
            vel = v[4 + n : 4 + 2 * n]
        if not _isfinite(sum(pos) + sum(vel)):
            return None
        return v[0] * _NS + v[1], pos, vel

    def encode(self, t_ns: int, position, velocity=None) -> bytes:
        t_ns = _check_stamp(t_ns)
        n = self.n
        pos = _floats("reference.positions", position, n)
        args = [t_ns // _NS, t_ns % _NS, self._consts[0], *pos]
        if self.has_velocity:
            args += [self._consts[1], *_floats("reference.velocities", velocity, n)]
        return self._head + self._pack(*args) + self._tail

    def content_filter(self, used: Sequence[str] | None = None) -> str:
        """DDS filter expression of this layout (``exo_msgs_py.content_filter.reference``)."""
        from exo_msgs_py import content_filter

        return content_filter.reference(self.names, self.names if used is None else used)


# --- decoding --------------------------------------------------------------------------------
class _Reader:
    __slots__ = ("b", "p", "what")

    def __init__(self, b: bytes, what: str):
        if len(b) < 4 or b[1] != 1:
            raise ConfigError(what, "is not little-endian CDR")
        self.b, self.p, self.what = b, 4, what

    def _align(self, n: int) -> None:
        self.p += (-(self.p - 4)) % n

    def u32(self) -> int:
        self._align(4)
        try:
            (v,) = _U32.unpack_from(self.b, self.p)
        except struct.error as exc:
            raise ConfigError(self.what, "is truncated") from exc
        self.p += 4
        return v

    def stamp(self) -> tuple[int, int]:
        self._align(4)
        try:
            sec, nsec = _STAMP.unpack_from(self.b, self.p)
        except struct.error as exc:
            raise ConfigError(self.what, "is truncated") from exc
        self.p += 8
        return sec, nsec

    def stamp_ns(self) -> int:
        sec, nsec = self.stamp()
        return sec * _NS + nsec

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.p + n > len(self.b):
            raise ConfigError(self.what, "holds a malformed string")
        try:
            s = bytes(self.b[self.p : self.p + n - 1]).decode()
        except UnicodeDecodeError as exc:
            raise ConfigError(self.what, "holds a string that is not UTF-8") from exc
        self.p += n
        return s

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.count())]

    def count(self) -> int:
        """A sequence length, checked against the bytes left (each element >= 1 byte)."""
        n = self.u32()
        if n > len(self.b) - self.p:
            raise ConfigError(self.what, f"holds a sequence of {n} elements in {len(self.b)} bytes")
        return n

    def doubles(self) -> tuple[float, ...]:
        n = self.u32()
        if n:
            self._align(8)
        if self.p + 8 * n > len(self.b):
            raise ConfigError(self.what, "is truncated")
        v = struct.unpack_from(f"<{n}d", self.b, self.p)
        self.p += 8 * n
        return v


def _finite(field: str, values: tuple[float, ...], n: int, allow_empty: bool = False):
    if allow_empty and not values:
        return values
    if len(values) != n:
        raise ConfigError(field, f"has {len(values)} values, expected {n}")
    for v in values:
        if not math.isfinite(v):
            raise ConfigError(field, f"= {list(values)} must be finite (no NaN or inf)")
    return values


class Stamp:
    """``builtin_interfaces/Time`` (or ``Duration``) of a parsed message."""

    __slots__ = ("sec", "nanosec")

    def __init__(self, sec: int, nanosec: int) -> None:
        self.sec, self.nanosec = sec, nanosec


class Header:
    """``std_msgs/Header`` of a parsed message."""

    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp: Stamp, frame_id: str) -> None:
        self.stamp, self.frame_id = stamp, frame_id


class JointStateView:
    """A parsed ``sensor_msgs/JointState``: the message's fields, arrays as tuples."""

    __slots__ = ("header", "name", "position", "velocity", "effort")

    def __init__(self, header: Header, name: list[str], position, velocity, effort) -> None:
        self.header, self.name = header, name
        self.position, self.velocity, self.effort = position, velocity, effort


class JointTrajectoryPointView:
    """A parsed ``trajectory_msgs/JointTrajectoryPoint``."""

    __slots__ = ("positions", "velocities", "accelerations", "effort", "time_from_start")

    def __init__(self, positions, velocities, accelerations, effort, time_from_start) -> None:
        self.positions, self.velocities = positions, velocities
        self.accelerations, self.effort = accelerations, effort
        self.time_from_start = time_from_start


class JointTrajectoryView:
    """A parsed ``trajectory_msgs/JointTrajectory``."""

    __slots__ = ("header", "joint_names", "points")

    def __init__(self, header: Header, joint_names: list[str], points: list) -> None:
        self.header, self.joint_names, self.points = header, joint_names, points


def _parse_header(r: _Reader) -> Header:
    return Header(Stamp(*r.stamp()), r.string())


def parse_joint_state(b: bytes) -> JointStateView:
    """Parse a serialized ``JointState`` (any names and lengths, values not checked).

    Raises
    ------
    ConfigError
        If ``b`` is not little-endian CDR of a ``JointState`` (truncated, bad strings).
    """
    r = _Reader(b, "joint_states")
    header = _parse_header(r)
    names = r.strings()
    return JointStateView(header, names, r.doubles(), r.doubles(), r.doubles())


def parse_trajectory(b: bytes) -> JointTrajectoryView:
    """Parse a serialized ``JointTrajectory`` (every point; values not checked).

    Raises
    ------
    ConfigError
        If ``b`` is not little-endian CDR of a ``JointTrajectory``.
    """
    r = _Reader(b, "reference")
    header = _parse_header(r)
    names = r.strings()
    points = []
    for _ in range(r.count()):
        arrays = (r.doubles(), r.doubles(), r.doubles(), r.doubles())
        points.append(JointTrajectoryPointView(*arrays, Stamp(*r.stamp())))
    return JointTrajectoryView(header, names, points)


def _ns(stamp: Stamp) -> int:
    return stamp.sec * _NS + stamp.nanosec


def decode_joint_state(b: bytes):
    """``(t_ns, names, position, velocity, effort)`` of a serialized ``JointState``.

    Tuples of floats; ``velocity`` / ``effort`` may be empty. Lengths and finiteness are
    checked like :func:`exo_msgs_py.convert.joint_state_to_arrays` (``ConfigError``).
    """
    m = parse_joint_state(b)
    n = len(m.name)
    q = _finite("joint_states.position", m.position, n)
    dq = _finite("joint_states.velocity", m.velocity, n, True)
    tau = _finite("joint_states.effort", m.effort, n, True)
    return _ns(m.header.stamp), m.name, q, dq, tau


def decode_command(b: bytes, joint: str | None = None) -> tuple[int, float]:
    """``(t_ns, u)`` of a serialized command, checked by ``convert.command_to_value``."""
    from exo_msgs_py.convert import command_to_value

    return command_to_value(parse_joint_state(b), joint)


def decode_reference(b: bytes):
    """``(t_ns, joint_names, positions, velocities)`` of a serialized one-point reference."""
    m = parse_trajectory(b)
    if not m.points:
        raise ConfigError("reference.points", "is empty, expected one point")
    n = len(m.joint_names)
    pos = _finite("reference.positions", m.points[0].positions, n)
    vel = _finite("reference.velocities", m.points[0].velocities, n, True)
    return _ns(m.header.stamp), m.joint_names, pos, vel


def decode_clock(b: bytes) -> int:
    """Time of a serialized ``rosgraph_msgs/Clock`` in nanoseconds."""
    return _Reader(b, "clock").stamp_ns()
