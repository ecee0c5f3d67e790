"""Unit tests of exo_msgs_py.validation on real ROS message objects (no DDS)."""

from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_msgs_py.validation import (
    DropCounters,
    DropReason,
    Verdict,
    check_command,
    check_joint_state,
    check_trajectory,
    counters_status,
    fault_status,
)
from exo_sim.safety import Fault, FaultReason

LLE = ("left_hip", "left_knee", "right_hip", "right_knee")


def js(names, pos=(), vel=(), eff=()):
    return JointState(name=list(names), position=list(pos), velocity=list(vel), effort=list(eff))


def traj(names, positions, velocities=()):
    pt = JointTrajectoryPoint(positions=list(positions), velocities=list(velocities))
    return JointTrajectory(joint_names=list(names), points=[pt])


def test_valid_joint_state_passes():
    v = check_joint_state(js(LLE, [0.0] * 4, [0.1] * 4, [0.0] * 4), LLE, ("left_knee",))
    assert v.ok and v.reason is None and bool(v)
    assert check_joint_state(js(LLE, [0.0] * 4), LLE).ok  # empty velocity/effort allowed


@pytest.mark.parametrize(
    "msg, reason, field",
    [
        (js(LLE, [0.0, math.nan, 0.0, 0.0], [0.0] * 4), DropReason.NON_FINITE, "position[1]"),
        (js(LLE, [0.0] * 4, [0.0, 0.0, math.inf, 0.0]), DropReason.NON_FINITE, "velocity[2]"),
        (js(LLE, [0.0] * 4, [0.0] * 4, [-math.inf] * 4), DropReason.NON_FINITE, "effort[0]"),
        (js(LLE, [0.0] * 3), DropReason.WRONG_LENGTH, "position has 3 values for 4"),
        (js(LLE, [0.0] * 4, [0.0] * 5), DropReason.WRONG_LENGTH, "velocity has 5 values"),
        (js(LLE, []), DropReason.WRONG_LENGTH, "position has 0 values"),
        (js(("left_hip", "elbow"), [0.0, 0.0]), DropReason.UNKNOWN_JOINT, "'elbow'"),
        (js(("left_hip", "left_hip"), [0.0, 0.0]), DropReason.DUPLICATE_JOINT, "twice"),
        (js(("left_hip",), [0.0]), DropReason.MISSING_JOINT, "'left_knee'"),
        (js((), ()), DropReason.EMPTY, "name is empty"),
    ],
)
def test_bad_joint_states_are_dropped_with_reason(msg, reason, field):
    v = check_joint_state(msg, LLE, ("left_knee",))
    assert not v.ok and v.reason is reason
    assert field in v.detail


def test_not_a_message_is_malformed_not_an_exception():
    assert check_joint_state(object(), LLE).reason is DropReason.MALFORMED
    assert check_trajectory(js(LLE, [0.0] * 4), LLE).reason is DropReason.MALFORMED


def test_command_checks():
    assert check_command(js(["j1"], eff=[1.5]), "j1").ok
    assert check_command(js(["j1"], [0.2], [0.0], [1.5]), "j1").ok
    cases = {
        DropReason.UNKNOWN_JOINT: js(["j2"], eff=[1.0]),
        DropReason.NON_FINITE: js(["j1"], eff=[math.nan]),
        DropReason.WRONG_LENGTH: js(["j1"], eff=[1.0, 2.0]),
        DropReason.EMPTY: js([], eff=[1.0]),
    }
    for reason, msg in cases.items():
        assert check_command(msg, "j1").reason is reason
    assert check_command(js(["j1"], eff=[]), "j1").reason is DropReason.WRONG_LENGTH


def test_trajectory_checks():
    assert check_trajectory(traj(LLE, [0.1] * 4, [0.0] * 4), LLE, ("left_hip",)).ok
    assert check_trajectory(traj(["j1", "j2"], [0.1, 0.2]), ("j1", "j2")).ok
    bad = {
        DropReason.NON_FINITE: traj(LLE, [0.1, math.nan, 0.0, 0.0]),
        DropReason.WRONG_LENGTH: traj(LLE, [0.1] * 2),
        DropReason.UNKNOWN_JOINT: traj(["left_hip", "neck"], [0.0, 0.0]),
        DropReason.EMPTY: JointTrajectory(joint_names=list(LLE)),
    }
    for reason, msg in bad.items():
        v = check_trajectory(msg, LLE)
        assert v.reason is reason, (reason, v)
    v = check_trajectory(traj(LLE, [0.0] * 4, [0.0, math.inf, 0.0, 0.0]), LLE)
    assert v.reason is DropReason.NON_FINITE and "points[0].velocities[1]" in v.detail


def test_drop_counters_count_by_reason_and_flag_first_of_each():
    c = DropCounters()
    flood = (
        [js(LLE, [math.nan] * 4)] * 50
        + [js(LLE, [0.0] * 2)] * 30
        + [js(("x",), [0.0])] * 20
        + [js(LLE, [0.0] * 4)] * 7
    )
    flagged = []
    for m in flood:
        v = check_joint_state(m, LLE)
        if c.record("/joint_states", v):
            flagged.append(v.reason)
    assert flagged == [DropReason.NON_FINITE, DropReason.WRONG_LENGTH, DropReason.UNKNOWN_JOINT]
    assert c.total == 100 and c.accepted["/joint_states"] == 7
    assert c.by_reason() == {"non_finite": 50, "wrong_length": 30, "unknown_joint": 20}
    kv = dict(c.diagnostic_values())
    assert kv["dropped_total"] == "100"
    assert kv["dropped.non_finite"] == "50" and kv["dropped.duplicate_joint"] == "0"
    assert kv["dropped./joint_states.unknown_joint"] == "20"
    assert "'x'" in kv["last_drop./joint_states.unknown_joint"]


def test_fault_and_counter_statuses():
    f = Fault("left_knee", FaultReason.COMMAND_TIMEOUT, t=3.5, value=0.012, limit=0.01)
    st = fault_status("plant_sim", f)
    assert st.level == DiagnosticStatus.ERROR
    kv = {k.key: k.value for k in st.values}
    assert kv["joint"] == "left_knee" and kv["reason"] == "command_timeout"
    assert float(kv["value"]) == pytest.approx(0.012) and "left_knee" in st.name
    c = DropCounters()
    assert counters_status("pid_j1", c).level == DiagnosticStatus.OK
    c.record("/exo/reference", Verdict(False, DropReason.NON_FINITE, "x"))
    st = counters_status("pid_j1", c, extra=[("steps", 5)])
    assert st.level == DiagnosticStatus.WARN and "1 message" in st.message
    kv = {k.key: k.value for k in st.values}
    assert kv["dropped./exo/reference.non_finite"] == "1" and kv["steps"] == "5"


def test_require_raises_a_config_error_carrying_the_verdict():
    from exo_msgs_py.validation import DroppedMessage, require, verdict_of
    from exo_sim.errors import ConfigError

    require("/joint_states", check_joint_state(js(LLE, [0.0] * 4), LLE))  # ok: no raise
    with pytest.raises(ConfigError) as info:
        require("/joint_states", check_joint_state(js(LLE, [0.0] * 3), LLE))
    assert isinstance(info.value, DroppedMessage)
    assert verdict_of(info.value).reason is DropReason.WRONG_LENGTH
    assert "/joint_states" in str(info.value) and "wrong_length" in str(info.value)
    other = verdict_of(ConfigError("reference.points", "must hold one point"))
    assert other.reason is DropReason.MALFORMED and "reference.points" in other.detail
