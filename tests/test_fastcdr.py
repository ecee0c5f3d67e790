"""exo_msgs_py.fastcdr: equal to rclpy's serializer (except uninitialised padding)."""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from exo_msgs_py import convert, fastcdr
from exo_sim.errors import ConfigError

JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
STAMPS = (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234)


def same_but_padding(ours: bytes, padding: bytes, theirs: bytes) -> None:
    assert len(ours) == len(theirs) == len(padding)
    for i, (a, b, p) in enumerate(zip(ours, theirs, padding, strict=True)):
        assert p or a == b, f"byte {i}: {a:#x} != {b:#x}"


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("names", [JOINTS, ("j1", "j2"), ("a",), ("abc", "defgh", "x")])
def test_joint_state(t_ns, names):
    n = len(names)
    q, dq, tau = [0.1 * i - 1.3 for i in range(n)], [2.5e-3] * n, [-7.0 + i for i in range(n)]
    msg = convert.joint_state(names, t_ns, q, dq, tau)
    for hv, he in ((True, True), (True, False), (False, False)):
        enc = fastcdr.JointStateEncoder(names, hv, he)
        b = enc.encode(t_ns, q, dq if hv else None, tau if he else None)
        ref = convert.joint_state(names, t_ns, q, dq if hv else None, tau if he else None)
        same_but_padding(b, enc.padding, serialize_message(ref))
        assert deserialize_message(b, JointState) == ref
        t, nm, q2, dq2, tau2 = fastcdr.decode_joint_state(serialize_message(ref))
        assert (t, nm, list(q2)) == (t_ns, list(names), q)
        assert list(dq2) == (dq if hv else []) and list(tau2) == (tau if he else [])
    assert deserialize_message(fastcdr.JointStateEncoder(names).encode(t_ns, q, dq, tau),
                               JointState) == msg


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("joint", ["left_hip", "j1", "right_knee"])
def test_command(t_ns, joint):
    enc = fastcdr.CommandEncoder(joint)
    b = enc.encode(t_ns, -3.25)
    ref = convert.command(joint, t_ns, -3.25)
    same_but_padding(b, enc.padding, serialize_message(ref))
    assert deserialize_message(b, JointState) == ref
    assert fastcdr.decode_command(serialize_message(ref), joint) == (t_ns, -3.25)
    with pytest.raises(ConfigError):
        fastcdr.decode_command(b, "other")
    with pytest.raises(ConfigError):
        fastcdr.decode_command(enc.encode(t_ns, math.nan), joint)


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("names", [JOINTS, ("j1", "j2")])
def test_reference(t_ns, names):
    n = len(names)
    pos, vel = [0.3 * i for i in range(n)], [-0.01 * i for i in range(n)]
    for hv in (True, False):
        enc = fastcdr.ReferenceEncoder(names, hv)
        b = enc.encode(t_ns, pos, vel if hv else None)
        ref = convert.reference(names, t_ns, pos, vel if hv else None)
        same_but_padding(b, enc.padding, serialize_message(ref))
        assert deserialize_message(b, JointTrajectory) == ref
        t, nm, p2, v2 = fastcdr.decode_reference(serialize_message(ref))
        assert (t, nm, list(p2), list(v2)) == (t_ns, list(names), pos, vel if hv else [])


def test_controller_state_and_clock():
    vals = [1.5, 0.1, 0.2, -0.1, 3.0, 0.5, -0.25, 3.25, 0.0]
    enc = fastcdr.ControllerStateEncoder()
    b = enc.encode(vals)
    ref = convert.controller_state(vals)
    same_but_padding(b, enc.padding, serialize_message(ref))
    assert deserialize_message(b, Float64MultiArray) == ref
    for t_ns in STAMPS:
        b = fastcdr.ClockEncoder().encode(t_ns)
        assert b == serialize_message(convert.clock(t_ns))
        assert fastcdr.decode_clock(b) == t_ns
        assert deserialize_message(b, Clock) == convert.clock(t_ns)


def test_malformed():
    with pytest.raises(ConfigError):
        fastcdr.decode_joint_state(b"\x00\x01\x00\x00\x01")
    with pytest.raises(ConfigError):
        fastcdr.JointStateEncoder(JOINTS).encode(-1, [0.0] * 4, [0.0] * 4, [0.0] * 4)
    with pytest.raises(ConfigError):
        fastcdr.JointStateEncoder(JOINTS).encode(0, [0.0] * 3, [0.0] * 4, [0.0] * 4)
    b = fastcdr.JointStateEncoder(JOINTS).encode(0, [math.inf] + [0.0] * 3, [0.0] * 4, [0.0] * 4)
    with pytest.raises(ConfigError):
        fastcdr.decode_joint_state(b)
