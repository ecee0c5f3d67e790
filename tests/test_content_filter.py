"""The input topics' DDS content filters, evaluated by Fast DDS itself (exo_msgs_py.content_filter).

Two participants (two rclpy contexts) on the session's isolated domain: a writer publishes
the graph's own messages (the encoders of ``exo_msgs_py.fastcdr``, as the nodes publish
them) and the fuzzer's bad ones (``tests/flood_fuzzer.py``); a reader subscribes with the
filter of that layout, as a flooded node does. The graph's messages pass, and so do the two
kinds the filter language cannot refuse (10,000-element arrays, stamps years ahead, which
the nodes drop by their own rules); NaN, inf, wrong names and empty messages do not reach
the reader.
"""

from __future__ import annotations

import time

import flood_fuzzer
import pytest
from graph_helpers import GraphClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription_content_filter_options import ContentFilterOptions

from exo_msgs_py import fastcdr, topics

#: What passes the switched-on filter of every layout (the rest: refused).
PASS_ON = {"graph", "huge", "wrong_stamp"}


def layouts(robot: str):
    """``(topic, msg_type, filter expression, graph's message, {kind: bad message})``."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    joints = topics.joint_names(robot)
    n = len(joints)
    states = fastcdr.JointStateEncoder(joints)
    refs = fastcdr.ReferenceEncoder(joints)
    cmd = fastcdr.CommandEncoder(joints[-1])
    state_msg = states.encode(2_000_000, [0.1] * n, [0.2] * n, [0.0] * n)
    ref_msg = refs.encode(2_000_000, [0.3] * n, [0.0] * n)
    cmd_msg = cmd.encode(2_000_000, 1.25)

    def bad(make):
        return {k: serialize_message(make(k)) for k in flood_fuzzer.KINDS}

    return [
        # the PID of the last joint: its joint's position; the trajectory: every position
        (topics.JOINT_STATES, JointState, states.content_filter([joints[-1]]), state_msg,
         bad(lambda k: flood_fuzzer.joint_state(joints, k))),
        (topics.JOINT_STATES, JointState, states.content_filter(), state_msg,
         bad(lambda k: flood_fuzzer.joint_state(joints, k))),
        (topics.REFERENCE, JointTrajectory, refs.content_filter([joints[-1]]), ref_msg,
         bad(lambda k: flood_fuzzer.trajectory(joints, k))),
        (topics.command_topic(joints[-1]), JointState, cmd.content_filter(), cmd_msg,
         bad(lambda k: flood_fuzzer.command(joints[-1], k))),
    ]


def passes(pub, got: list[bytes], data: bytes | None, graph_msg: bytes, marker: bytes,
           client) -> bool:
    """Publish ``data``, then ``graph_msg`` until one arrives (``marker``: its bytes as the
    reader gets them); True if ``data`` arrived before it (one writer: its samples arrive in
    order). ``data`` None: the graph's message itself (True once it arrives)."""
    got.clear()
    if data is not None:
        pub.publish(data)
    sent = [0.0]

    def marker_seen() -> bool:
        if time.monotonic() - sent[0] > 0.5:  # best effort: a lost marker is sent again
            pub.publish(graph_msg)
            sent[0] = time.monotonic()
        return marker in got

    client.wait_for(marker_seen, 30, "the graph's message")
    return data is None or got.index(marker) > 0


@pytest.fixture()
def pair():
    with GraphClient("cf_writer") as writer, GraphClient("cf_reader") as reader:
        yield writer, reader


@pytest.mark.parametrize("robot", ["rax1", "lle"])
def test_the_switched_filter_refuses_the_flood_but_not_the_graph(pair, robot):
    writer, reader = pair
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    for k, (topic, msg_type, expr, graph_msg, bad) in enumerate(layouts(robot)):
        got: list[bytes] = []
        sub = reader.node.create_subscription(
            msg_type, topic, got.append, qos, raw=True,
            content_filter_options=ContentFilterOptions(filter_expression=expr,
                                                        expression_parameters=[]))
        assert sub.is_cft_enabled, (topic, expr)
        pub = writer.node.create_publisher(msg_type, topic, 100)
        writer.wait_for(lambda _p=pub: _p.get_subscription_count() >= 1, 30, "a match")
        # the graph's message arrives once the reader is matched; its bytes as received
        # (the padding may differ from the published ones) are the marker
        reader.wait_for(lambda _p=pub, _m=graph_msg, _g=got: (_p.publish(_m), bool(_g))[-1],
                        30, "the graph's message")
        marker = got[0]
        passed = {kind for kind, data in {"graph": None, **bad}.items()
                  if passes(pub, got, data, graph_msg, marker, reader)}
        assert passed == PASS_ON, (robot, k, topic, passed, expr)
        reader.node.destroy_subscription(sub)
        writer.node.destroy_publisher(pub)
