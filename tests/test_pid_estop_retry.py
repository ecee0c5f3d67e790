"""A PID node's own e-stop request is not dropped when ``/exo/estop`` is not up yet.

A real ``pid_left_hip`` process (lockstep, a tight tracking monitor) is fed states and
references by this test; its tracking fault makes it request ``/exo/estop`` while no
server exists (the plant or supervisor appears late, or not at all). The PID must hold zero
output meanwhile, also when a late plant's first ``RUNNING`` reaches it (that state was
published before the supervisor knew of the request), keep retrying, and be served once
the server appears. Real processes on the session's isolated domain (tests/conftest.py).
"""

from __future__ import annotations

import threading

import pytest
from graph_helpers import GraphClient, NodeGroup, isolated_env
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from exo_msgs_py import convert, qos, topics

TIMEOUT = 120.0
JOINTS = topics.joint_names("lle")
JOINT = "left_hip"
DT_NS = 1_000_000
COMMANDS = topics.command_topic(JOINT)
PARAMS = {
    "robot": "lle", "joint": JOINT, "mode": "lockstep", "rate_hz": 1000.0,
    f"gains.{JOINT}.kp": 10.0,
    # |r - y| = 0.3 rad from the first step: a tracking fault within a few steps
    "safety.tracking_threshold": 0.01, "safety.tracking_window": 0.002,
}  # fmt: skip


class Feeder:
    """This test's side of the PID: publishes a state and a reference per step, collects
    the commands, and (later) serves ``/exo/estop`` as the supervisor does."""

    def __init__(self, client: GraphClient) -> None:
        node = client.node
        self.client = client
        self.states = node.create_publisher(JointState, topics.JOINT_STATES, qos.DATA_QOS)
        self.refs = node.create_publisher(JointTrajectory, topics.REFERENCE, qos.DATA_QOS)
        self.safety = node.create_publisher(String, topics.SAFETY_STATE, qos.SAFETY_STATE_QOS)
        client.collect(COMMANDS, JointState, qos=QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=10000,
            reliability=ReliabilityPolicy.RELIABLE))
        self.k = 0
        self.calls = 0
        self._lock = threading.Lock()

    def matched(self) -> bool:
        return (self.states.get_subscription_count() > 0
                and self.refs.get_subscription_count() > 0
                and self.client.node.count_publishers(COMMANDS) > 0)

    def commands(self) -> dict[int, float]:
        return dict(convert.command_to_value(m) for m in self.client.messages(COMMANDS))

    def step(self) -> float:
        """One lockstep step (r = 0.3, y = 0 on every joint); return the PID's command."""
        t = self.k * DT_NS
        self.refs.publish(convert.reference(JOINTS, t, [0.3] * len(JOINTS)))
        self.states.publish(convert.joint_state(JOINTS, t, [0.0] * len(JOINTS)))
        self.client.wait_for(lambda: t in self.commands(), TIMEOUT, f"the command of {t} ns")
        self.k += 1
        return self.commands()[t]

    def publish_state(self, state: str) -> None:
        self.safety.publish(String(data=state))

    def serve_estop(self) -> None:
        def on_estop(_req, res):
            with self._lock:
                self.calls += 1
            self.publish_state("ESTOP")  # as the supervisor: the state first, then the answer
            res.success, res.message = True, "ESTOP: input held at zero"
            return res

        self.service = self.client.node.create_service(Trigger, topics.ESTOP, on_estop)


@pytest.fixture()
def pid(tmp_path):
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g, \
            GraphClient("estop_retry_feeder") as client:
        feeder = Feeder(client)
        proc = g.start("pid_controller", PARAMS, name=f"pid_{JOINT}")
        client.wait_for(feeder.matched, TIMEOUT, "the PID's topics matched")
        yield feeder, proc
        assert "Traceback" not in proc.output(), proc.tail()


def test_estop_request_is_retried_until_a_late_server_serves_it(pid):
    feeder, proc = pid
    u = [feeder.step() for _ in range(3)]
    assert u[0] != 0.0  # running: it commands
    while u[-1] != 0.0:  # its tracking monitor trips: its own safe state, zero output
        assert feeder.k < 50, u
        u.append(feeder.step())
    feeder.client.wait_for(lambda: "unavailable; holding zero output and retrying"
                           in proc.output(), TIMEOUT, "the PID logs the unserved request")
    # a late plant's first state: RUNNING (published before it knew of the request); the
    # PID must not leave its safe state for it
    feeder.publish_state("RUNNING")
    assert feeder.safety.wait_for_all_acked(_duration(TIMEOUT))
    held = [feeder.step() for _ in range(10)]
    assert held == [0.0] * 10, held
    # not served: it keeps trying (a WARN every LOG_EVERY_S)
    feeder.client.wait_for(lambda: "still not served after" in proc.output(), TIMEOUT,
                           "the PID still retrying")
    feeder.serve_estop()  # the server appears
    feeder.client.wait_for(lambda: feeder.calls >= 1, TIMEOUT, "the late server called")
    feeder.client.wait_for(lambda: "/exo/estop served after" in proc.output(), TIMEOUT,
                           "the PID logs the request served")
    assert [feeder.step() for _ in range(5)] == [0.0] * 5
    assert proc.poll() is None, proc.tail()


def test_no_server_at_all_holds_zero_output_and_keeps_running(pid):
    feeder, proc = pid
    u = [feeder.step()]
    while u[-1] != 0.0:
        assert feeder.k < 50, u
        u.append(feeder.step())
    for state in ("RUNNING", "RAMP_IN", "RUNNING"):  # whatever it observes but ESTOP
        feeder.publish_state(state)
        assert feeder.safety.wait_for_all_acked(_duration(TIMEOUT))
        assert [feeder.step() for _ in range(3)] == [0.0] * 3
    feeder.client.wait_for(lambda: "still not served after" in proc.output(), TIMEOUT,
                           "the PID still retrying")
    assert proc.poll() is None, proc.tail()


def _duration(seconds: float):
    from rclpy.duration import Duration

    return Duration(seconds=seconds)
