"""exo_msgs_py: names, QoS and numpy <-> message conversions (no DDS needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from exo_msgs_py import convert, qos, topics
from exo_sim.errors import ConfigError


def test_topic_names_follow_the_contract():
    assert topics.command_topic("left_hip") == "/exo/left_hip/command"
    assert topics.controller_state_topic("j2") == "/exo/j2/controller_state"
    assert topics.pid_node_name("right_knee") == "pid_right_knee"
    assert topics.gain_param("j1", "kp") == "gains.j1.kp"
    assert topics.joint_names("lle") == ("left_hip", "left_knee", "right_hip", "right_knee")
    assert topics.joint_names("rax1_linear") == ("j1", "j2")
    with pytest.raises(ConfigError, match="robot"):
        topics.joint_names("rax2")
    with pytest.raises(ConfigError, match="joint"):
        topics.command_topic("elbow")
    with pytest.raises(ConfigError, match="gain"):
        topics.gain_param("j1", "kx")


def test_data_qos_is_reliable_and_deep():
    assert qos.DATA_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.DATA_QOS.depth >= 100
    assert qos.CLOCK_QOS.reliability == ReliabilityPolicy.RELIABLE


@pytest.mark.parametrize("t_ns", [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012])
def test_time_round_trip(t_ns):
    assert convert.time_to_ns(convert.ns_to_time(t_ns)) == t_ns
    assert convert.clock_to_ns(convert.clock(t_ns)) == t_ns
    with pytest.raises(ConfigError, match="stamp"):
        convert.ns_to_time(-1)


def test_dt_ns_of_rate():
    assert convert.dt_ns_of_rate(1000.0) == 1_000_000
    assert convert.dt_ns_of_rate(500.0) == 2_000_000
    assert convert.seconds_to_ns(0.25) == 250_000_000


def _wire(msg, cls):
    """Serialise and deserialise like DDS does."""
    return deserialize_message(serialize_message(msg), cls)


def test_joint_state_round_trip_is_bit_exact_and_reorders():
    names = ("left_hip", "left_knee", "right_hip", "right_knee")
    rng = np.random.default_rng(1)
    q, dq, tau = rng.normal(size=(3, 4))
    msg = _wire(convert.joint_state(names, 5_000_000, q, dq, tau), JointState)
    t_ns, q2, dq2, tau2 = convert.joint_state_to_arrays(msg)
    assert t_ns == 5_000_000
    assert np.array_equal(q, q2) and np.array_equal(dq, dq2) and np.array_equal(tau, tau2)
    _, q3, _, _ = convert.joint_state_to_arrays(msg, names[::-1])
    assert np.array_equal(q3, q[::-1])
    # in-place refill of a pre-built message
    msg2 = convert.joint_state(names, 6_000_000, q + 1, None, None, msg)
    assert msg2 is msg and len(msg.velocity) == 0
    assert convert.joint_state_to_arrays(msg)[2] is None


def test_joint_state_rejects_bad_messages_naming_the_field():
    msg = convert.joint_state(("j1", "j2"), 0, [0.1, 0.2])
    msg.position = [0.1]
    with pytest.raises(ConfigError, match="joint_states.position"):
        convert.joint_state_to_arrays(msg)
    msg.position = [0.1, math.nan]
    with pytest.raises(ConfigError, match="finite"):
        convert.joint_state_to_arrays(msg)
    msg.position = [0.1, 0.2]
    with pytest.raises(ConfigError, match="joint_states.name"):
        convert.joint_state_to_arrays(msg, ("j1", "j3"))


def test_command_round_trip_and_validation():
    msg = _wire(convert.command("j2", 42, -3.5), JointState)
    assert list(msg.name) == ["j2"]
    assert convert.command_to_value(msg, "j2") == (42, -3.5)
    with pytest.raises(ConfigError, match="command.name"):
        convert.command_to_value(msg, "j1")
    msg.effort = [math.inf]
    with pytest.raises(ConfigError, match="command.effort"):
        convert.command_to_value(msg)
    msg.effort = [1.0, 2.0]
    with pytest.raises(ConfigError, match="expected 1"):
        convert.command_to_value(msg)


def test_reference_round_trip():
    names = ("j1", "j2")
    msg = _wire(convert.reference(names, 7, [0.1, 0.2], [1.0, 2.0]), JointTrajectory)
    assert len(msg.points) == 1
    t_ns, pos, vel = convert.reference_to_arrays(msg)
    assert t_ns == 7 and pos.tolist() == [0.1, 0.2] and vel.tolist() == [1.0, 2.0]
    t_ns, pos, vel = convert.reference_to_arrays(msg, ("j2", "j1"))
    assert pos.tolist() == [0.2, 0.1]
    msg.points = []
    with pytest.raises(ConfigError, match="reference.points"):
        convert.reference_to_arrays(msg)


def test_controller_state_layout():
    values = np.arange(9, dtype=float) + 0.5
    msg = _wire(convert.controller_state(values), Float64MultiArray)
    assert msg.layout.dim[0].label == "t,reference,feedback,error,p,i,d,output,saturated"
    assert msg.layout.dim[0].size == 9 and msg.layout.dim[0].stride == 9
    d = convert.controller_state_to_dict(msg)
    assert list(d) == list(convert.CONTROLLER_STATE_FIELDS)
    assert d["output"] == 7.5 and d["saturated"] == 8.5
    with pytest.raises(ConfigError, match="controller_state.data"):
        convert.controller_state(values[:8])
    msg.layout.dim[0].label = "x"
    with pytest.raises(ConfigError, match="layout"):
        convert.controller_state_to_array(msg)


def test_diagnostics():
    st = convert.diagnostic_status("plant_sim", convert.LEVEL_WARN, "waiting", {"step": 3})
    arr = convert.diagnostic_array(10, [st])
    assert arr.status[0].level == convert.LEVEL_WARN
    assert convert.diagnostic_values(arr.status[0]) == {"step": "3"}
    assert convert.time_to_ns(arr.header.stamp) == 10


@pytest.mark.parametrize(
    "values",
    [
        [0.5, -1.0, 2.0, 3.25],
        (0.5, -1.0, 2.0, 3.25),
        np.array([0.5, -1.0, 2.0, 3.25]),
        np.array([[0.5, -1.0], [2.0, 3.25]]),
        np.array([0.5, -1.0, 2.0, 3.25])[::1],
        np.array([0.5, -1.0, 2.0, 3.25], dtype=np.float32),
        [1, 2, 3, 4],
        [np.float64(0.5), -1.0, 2.0, 3.25],
    ],
)
def test_fill_accepts_every_array_like(values):
    names = ("a", "b", "c", "d")
    expect = np.asarray(values, dtype=float).ravel()
    msg = convert.joint_state(names, 5, values, values, values)
    for field in (msg.position, msg.velocity, msg.effort):
        assert np.array_equal(np.asarray(field), expect)
    t, q, dq, tau = convert.joint_state_to_arrays(msg, names)
    assert t == 5 and np.array_equal(q, expect) and np.array_equal(tau, expect)
    ref = convert.reference(list(names), 5, values, values)
    _, pos, vel = convert.reference_to_arrays(ref, names)
    assert np.array_equal(pos, expect) and np.array_equal(vel, expect)
    # a reused message keeps the names and refills the values
    msg2 = convert.joint_state(names, 6, expect * 2, None, None, msg)
    assert msg2 is msg and list(msg.name) == list(names) and len(msg.velocity) == 0
    assert np.array_equal(np.asarray(msg.position), expect * 2)


def test_read_returns_copies_and_rejects_non_finite():
    msg = convert.joint_state(("a", "b"), 1, [1.0, 2.0], [3.0, 4.0])
    _, q, _, _ = convert.joint_state_to_arrays(msg)
    q[0] = 9.0
    assert msg.position[0] == 1.0
    msg.position[1] = math.nan
    with pytest.raises(ConfigError, match="joint_states.position"):
        convert.joint_state_to_arrays(msg)
    ref = convert.reference(("a", "b"), 1, [1.0, math.inf])
    with pytest.raises(ConfigError, match="reference.positions"):
        convert.reference_to_arrays(ref)
