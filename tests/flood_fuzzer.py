"""A bad-input fuzzer: floods input topics of the graph with bad messages (issue #17).

Run as its own process on the graph's ``ROS_DOMAIN_ID`` (tests/test_flood*.py,
bench/bench_flood.py)::

    python tests/flood_fuzzer.py --topic /exo/left_hip/command --topic /exo/reference \\
        --rate 2000 --duration 10 --robot lle

Each topic gets, in turn, the kinds of :data:`KINDS`: ``nan``, ``inf``, ``wrong_names``,
``empty``, ``huge`` (10,000-element arrays), ``wrong_stamp`` (the graph's own layout, finite
values, a stamp off the step grid and years ahead). The messages are built with the real
message classes and ``rclpy.serialization`` once, then published serialized. Publishers are
reliable, keep-last 1000 (the data topics' QoS). With ``--wait-match`` the fuzzer waits until
every publisher has a subscription before it starts. At the end it prints one JSON line:
``{"published": {topic: n}, "refused": {topic: n}, "rate_hz": ..., "kinds": [...]}`` (refused:
the middleware refused the publication, "cannot publish data", on a loaded machine).
``--close-count K`` ends the flood with K ``wrong_stamp`` messages (what a node's content
filter lets through: its count then reaches the writer's last sequence number).
``--foreign-valid U`` sends instead well-formed commands ``u = U`` stamped on the grid (the
control host's "foreign commands").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KINDS = ("nan", "inf", "wrong_names", "empty", "huge", "wrong_stamp")
HUGE = 10_000
#: 2036-07 in ns (int32 seconds), plus an odd offset: off every step grid, years ahead.
FAR_STAMP_NS = 2_100_000_000 * 1_000_000_000 + 123_457


def _stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec = int(t_ns // 1_000_000_000)
    msg.header.stamp.nanosec = int(t_ns % 1_000_000_000)


def joint_state(names, kind: str):
    """A bad ``sensor_msgs/JointState`` of ``kind`` for ``names``."""
    from sensor_msgs.msg import JointState

    n = len(names)
    m = JointState()
    _stamp(m, 1_000_000)
    m.name = list(names)
    m.position, m.velocity, m.effort = [0.1] * n, [0.0] * n, [0.0] * n
    if kind == "nan":
        m.position = [math.nan] * n
        m.effort = [math.nan] * n
    elif kind == "inf":
        m.position = [math.inf] * n
        m.effort = [-math.inf] * n
    elif kind == "wrong_names":
        m.name = [f"no_such_joint_{i}" for i in range(n)]
    elif kind == "empty":
        m.name, m.position, m.velocity, m.effort = [], [], [], []
    elif kind == "huge":
        m.position = [0.0] * HUGE
    elif kind == "wrong_stamp":
        _stamp(m, FAR_STAMP_NS)
    return m


def command(joint: str, kind: str):
    """A bad command (``JointState`` on ``/exo/<joint>/command``) of ``kind``."""
    m = joint_state([joint], kind)
    if kind not in ("empty", "huge"):
        m.position, m.velocity = [], []
    if kind == "wrong_stamp":
        m.effort = [1.5]
    return m


def trajectory(names, kind: str):
    """A bad ``trajectory_msgs/JointTrajectory`` of ``kind`` for ``names``."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    n = len(names)
    m = JointTrajectory()
    _stamp(m, 1_000_000)
    m.joint_names = list(names)
    p = JointTrajectoryPoint(positions=[0.1] * n, velocities=[0.0] * n)
    if kind == "nan":
        p.positions = [math.nan] * n
    elif kind == "inf":
        p.positions = [math.inf] * n
    elif kind == "wrong_names":
        m.joint_names = [f"no_such_joint_{i}" for i in range(n)]
    elif kind == "empty":
        m.joint_names = []
        p = None
    elif kind == "huge":
        p.positions = [0.0] * HUGE
    elif kind == "wrong_stamp":
        _stamp(m, FAR_STAMP_NS)
    m.points = [] if p is None else [p]
    return m


def messages_for(topic: str, robot: str, foreign_valid: float | None = None):
    """``(msg_type, [serialized message per kind])`` for ``topic``."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from exo_msgs_py import topics

    joints = topics.joint_names(robot)
    if topic == topics.REFERENCE:
        return JointTrajectory, [serialize_message(trajectory(joints, k)) for k in KINDS]
    if topic == topics.JOINT_STATES:
        return JointState, [serialize_message(joint_state(joints, k)) for k in KINDS]
    for j in topics.ALL_JOINTS:
        if topic == topics.command_topic(j):
            if foreign_valid is not None:
                m = command(j, "wrong_names")
                m.name, m.effort = [j], [float(foreign_valid)]
                return JointState, [serialize_message(m)]
            return JointState, [serialize_message(command(j, k)) for k in KINDS]
    raise SystemExit(f"flood_fuzzer: no bad messages for topic {topic!r}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--topic", action="append", required=True, help="input topic (repeat)")
    p.add_argument("--robot", default="lle", help="robot whose joint names are used")
    p.add_argument("--rate", type=float, default=2000.0, help="messages/s per topic (0 = max)")
    p.add_argument("--duration", type=float, default=0.0, help="s to flood (0: use --count)")
    p.add_argument("--count", type=int, default=0, help="messages per topic (0: --duration)")
    p.add_argument("--wait-match", action="store_true",
                   help="start once every publisher has a subscription")
    p.add_argument("--start-delay", type=float, default=0.0, help="s to wait before flooding")
    p.add_argument("--linger", type=float, default=1.0,
                   help="s to stay after the flood (reliable delivery of the last samples)")
    p.add_argument("--close-count", type=int, default=0,
                   help="after the flood, this many wrong_stamp messages (the graph's layout, "
                        "which a node's content filter passes), 10 ms apart: the node then "
                        "sees the writer's last sequence number and counts every earlier "
                        "sample (counted in published)")
    p.add_argument("--foreign-valid", type=float, default=None,
                   help="send well-formed commands u = this value instead of bad ones")
    a = p.parse_args(argv)
    if not a.duration and not a.count:
        p.error("give --duration or --count")

    import signal

    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from exo_msgs_py.qos import DATA_DEPTH

    stop = []  # SIGINT/SIGTERM end the flood; the summary is still printed
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"flood_fuzzer_{os.getpid()}")
    qos = QoSProfile(depth=DATA_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
    pubs = []
    for topic in a.topic:
        msg_type, payloads = messages_for(topic, a.robot, a.foreign_valid)
        pubs.append((topic, node.create_publisher(msg_type, topic, qos), payloads))
    published = {t: 0 for t in a.topic}
    refused = {t: 0 for t in a.topic}
    try:
        if a.wait_match:
            while not stop and not all(pub.get_subscription_count() for _, pub, _ in pubs):
                time.sleep(0.02)
            time.sleep(0.3)  # the other side's matching completes too
        time.sleep(a.start_delay)
        period = 1.0 / a.rate if a.rate > 0 else 0.0
        t0 = time.monotonic()
        end = t0 + a.duration if a.duration else math.inf
        i = 0
        while not stop:
            if a.count and i >= a.count:
                break
            now = time.monotonic()
            if now >= end:
                break
            for topic, pub, payloads in pubs:
                try:
                    pub.publish(payloads[i % len(payloads)])
                except RCLError:  # "cannot publish data": Fast DDS refused it (loaded machine)
                    refused[topic] += 1
                    continue
                published[topic] += 1
            i += 1
            if period:
                nxt = t0 + i * period
                while time.monotonic() < nxt:  # sleep the bulk, spin the rest
                    left = nxt - time.monotonic()
                    if left > 0.002:
                        time.sleep(left - 0.001)
        wall = max(time.monotonic() - t0, 1e-9)
        closing = KINDS.index("wrong_stamp")
        for _ in range(a.close_count if a.foreign_valid is None else 0):
            if stop:
                break
            time.sleep(0.01)
            for topic, pub, payloads in pubs:
                try:
                    pub.publish(payloads[closing])
                except RCLError:
                    refused[topic] += 1
                    continue
                published[topic] += 1
        if not stop:
            time.sleep(a.linger)
            from rclpy.duration import Duration

            for _, pub, _ in pubs:  # a writer that goes away takes unacknowledged samples
                if pub.get_subscription_count():
                    pub.wait_for_all_acked(Duration(seconds=10.0))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps({
        "published": published,
        "refused": refused,
        "rate_hz": {t: n / wall for t, n in published.items()},
        "kinds": list(KINDS) if a.foreign_valid is None else ["foreign_valid"],
    }), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
