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
    """``ours`` is rclpy's bytes up to the end of the CDR content, alignment padding aside;
    rclpy's may run on with bytes its size calculator counts but never writes."""
    assert len(ours) == len(padding) <= len(theirs)
    assert len(theirs) - len(ours) < 8 * 4  # at most one 8-alignment per sequence<double>
    for i, (a, b, p) in enumerate(zip(ours, theirs[: len(ours)], padding, strict=True)):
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


# --- receiving: the template fast path and the parsed views ---------------------------------
def _bad_joint_states():
    """JointStates that validation drops, each for another reason."""
    nan = math.nan
    return [
        JointState(name=list(JOINTS), position=[nan, 0.0, 0.0, 0.0]),
        JointState(name=list(JOINTS), position=[0.0] * 3),
        JointState(name=list(JOINTS), position=[0.0] * 4, velocity=[0.0, math.inf, 0.0, 0.0]),
        JointState(name=["left_hip", "elbow"], position=[0.0, 0.0]),
        JointState(name=["left_hip", "left_hip"], position=[0.0, 0.0]),
        JointState(name=[], position=[]),
        JointState(name=list(JOINTS), position=[0.0] * 4, effort=[1.0] * 2),
    ]


def test_joint_state_match_is_the_fast_path_of_valid_messages():
    enc = fastcdr.JointStateEncoder(JOINTS)
    q, dq, tau = [0.1, -0.2, 0.3, -0.4], [1.0, 2.0, 3.0, 4.0], [-5.0, 6.0, -7.0, 8.0]
    for t_ns in STAMPS:
        assert enc.match(enc.encode(t_ns, q, dq, tau)) == (t_ns, tuple(q), tuple(dq), tuple(tau))
    # anything but exactly this layout with finite values is left to the slow path
    for bad in _bad_joint_states():
        assert enc.match(serialize_message(bad)) is None
    assert enc.match(enc.encode(0, [math.nan, 0, 0, 0], dq, tau)) is None
    assert enc.match(enc.encode(0, q, dq, [0, 0, math.inf, 0])) is None
    other = fastcdr.JointStateEncoder(("left_hip", "left_knee", "right_hip", "right_kne_"))
    assert enc.match(other.encode(0, q, dq, tau)) is None
    assert enc.match(fastcdr.JointStateEncoder(JOINTS, True, False).encode(0, q, dq)) is None
    big = [1e308, 1e308, 0.0, 0.0]  # finite, its sum is not: slow path, never a false drop
    assert enc.match(enc.encode(0, big, dq, tau)) is None
    assert fastcdr.decode_joint_state(enc.encode(0, big, dq, tau))[2] == tuple(big)


def test_command_and_reference_match():
    enc = fastcdr.CommandEncoder("left_knee")
    assert enc.match(enc.encode(12_345, -1.5)) == (12_345, -1.5)
    assert enc.match(serialize_message(convert.command("left_knee", 7, 2.0))) in (None, (7, 2.0))
    assert enc.match(fastcdr.CommandEncoder("left_hip").encode(0, 1.0)) is None
    assert enc.match(enc.encode(0, math.nan)) is None
    assert enc.match(enc.encode(0, math.inf)) is None
    two = JointState(name=["left_knee"], effort=[1.0, 2.0])
    assert enc.match(serialize_message(two)) is None
    ref = fastcdr.ReferenceEncoder(JOINTS)
    pos, vel = [0.1, 0.2, 0.3, 0.4], [0.0, -1.0, 0.5, 0.25]
    assert ref.match(ref.encode(5, pos, vel)) == (5, tuple(pos), tuple(vel))
    assert ref.match(ref.encode(5, [0.1, math.nan, 0.3, 0.4], vel)) is None
    assert ref.match(ref.encode(5, pos, [0.0, 0.0, math.inf, 0.0])) is None
    assert ref.match(fastcdr.ReferenceEncoder(JOINTS, False).encode(5, pos)) is None
    two_points = convert.reference(JOINTS, 5, pos, vel)
    two_points.points.append(two_points.points[0])
    assert ref.match(serialize_message(two_points)) is None


def _messages_for_views():
    from trajectory_msgs.msg import JointTrajectoryPoint

    good = convert.joint_state(JOINTS, 1_500_000_000, [0.1] * 4, [0.2] * 4, [0.3] * 4)
    framed = JointState(name=["j1", "j2"], position=[1.0, 2.0])
    framed.header.frame_id = "base_link"
    states = [good, framed, *_bad_joint_states()]
    p = JointTrajectoryPoint
    refs = [
        convert.reference(JOINTS, 3, [0.1] * 4, [0.0] * 4),
        convert.reference(("j1", "j2"), 3, [0.1, 0.2]),
        JointTrajectory(joint_names=["j1", "j2"], points=[p(positions=[0.1, math.inf])]),
        JointTrajectory(joint_names=["j1", "j2"], points=[p(positions=[0.1, 0.2, 0.3])]),
        JointTrajectory(joint_names=["j2", "wrist"], points=[p(positions=[0.1, 0.2])]),
        JointTrajectory(joint_names=["j1"], points=[]),
        JointTrajectory(
            joint_names=["j1"],
            points=[p(positions=[0.1]), p(positions=[0.2], accelerations=[math.nan])],
        ),
    ]
    return states, refs


def test_parsed_views_get_the_verdicts_and_values_of_the_messages():
    """The slow path judges a parsed view exactly as the ROS message (same functions)."""
    from exo_msgs_py.validation import check_joint_state, check_trajectory

    states, refs = _messages_for_views()
    known = frozenset(JOINTS) | {"j1", "j2"}
    for msg in states:
        view = fastcdr.parse_joint_state(serialize_message(msg))
        assert check_joint_state(view, known) == check_joint_state(msg, known)
        assert view.header.frame_id == msg.header.frame_id
        if check_joint_state(msg, known):
            ours, theirs = convert.joint_state_to_arrays(view), convert.joint_state_to_arrays(msg)
            assert ours[0] == theirs[0]
            for a, b in zip(ours[1:], theirs[1:], strict=True):
                assert (a is None and b is None) or list(a) == list(b)
    for msg in refs:
        view = fastcdr.parse_trajectory(serialize_message(msg))
        assert check_trajectory(view, known) == check_trajectory(msg, known)
        if check_trajectory(msg, known):
            ours, theirs = convert.reference_to_arrays(view), convert.reference_to_arrays(msg)
            assert ours[0] == theirs[0] and list(ours[1]) == list(theirs[1])


def test_garbage_never_raises_anything_but_config_error():
    """Every prefix and many corruptions of valid messages: None / ConfigError, no crash."""
    import random

    rnd = random.Random(4)
    enc, cmd, ref = (
        fastcdr.JointStateEncoder(JOINTS),
        fastcdr.CommandEncoder("left_hip"),
        fastcdr.ReferenceEncoder(JOINTS),
    )
    samples = [
        (enc, fastcdr.parse_joint_state, enc.encode(1, [0.0] * 4, [0.0] * 4, [0.0] * 4)),
        (cmd, fastcdr.parse_joint_state, cmd.encode(1, 2.0)),
        (ref, fastcdr.parse_trajectory, ref.encode(1, [0.0] * 4, [0.0] * 4)),
    ]
    for codec, parse, b in samples:
        corrupted = [b[:k] for k in range(len(b))]
        for _ in range(300):
            c = bytearray(b)
            for _ in range(rnd.randint(1, 4)):
                c[rnd.randrange(len(c))] = rnd.randrange(256)
            corrupted.append(bytes(c))
        for c in corrupted:
            m = codec.match(c)
            assert m is None or c[:4] == b[:4]
            try:
                parse(c)
            except ConfigError:
                pass
