"""Synthetic traffic shaped like the LLE lockstep graph, for recorder tests and benchmarks.

Per step k (t_k = k / rate) it publishes, with the graph's names, types and QoS
(``exo_msgs_py``): ``/clock``, ``/joint_states``, ``/exo/reference``, and per joint
``/exo/<joint>/command`` and ``/exo/<joint>/controller_state``: 3 + 2·n_joints messages
(11 for the LLE). ``/diagnostics`` goes out once per simulated second. The content is a
deterministic function of k (gait reference, a lagging "actual" position), so two runs
publish identical streams.

Run ``python -m exo_ros.bag.traffic --rate 1000 --duration 5``: it waits until every topic
has a subscriber (``--wait-subscribers``) and step 0 is acknowledged by every reliable
reader, publishes at the rate (never faster), waits for the acknowledgements, and
prints ``{"started": <unix time>}`` when it starts publishing and, at the end, one JSON
line ``{"sent": {topic: count}, "elapsed_s": ..., "rate_msgs_s": ...}``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_msgs_py import topics
from exo_ros.acked import wait_all_acked

JOINTS = topics.joint_names("lle")
STATE_LABEL = "t,reference,feedback,error,p,i,d,output,saturated"


def _qos() -> tuple[Any, Any, Any]:
    from exo_msgs_py import qos

    return qos.DATA_QOS, qos.CLOCK_QOS, qos.DIAGNOSTICS_QOS


def gait(t: float) -> list[float]:
    """Gait reference of ``001_…`` eqs. 41–44 with f = π (left_hip, left_knee, ...)."""
    f = math.pi
    return [
        max(-0.17 * math.sin(f * t + math.pi), 0.35 * math.sin(f * t)),
        min(0.0, 0.7 * math.sin(f * t + math.pi)),
        max(-0.17 * math.sin(f * t), 0.35 * math.sin(f * t + math.pi)),
        min(0.0, 0.7 * math.sin(f * t)),
    ]


class Traffic:
    """Publishers and message builders of the synthetic graph.

    Parameters
    ----------
    node : rclpy.node.Node
        Node that owns the publishers.
    joints : sequence of str
        Joint names.
    clock_depth : int, optional
        Override the ``/clock`` history depth of the graph's QoS (100; depth 1 loses samples
        for any subscriber whose process is starved of CPU for a step).
    data_depth : int, optional
        Override the data topics' history depth (1000 in the graph: a subscriber starved
        of CPU for more than 1 s at 1 kHz loses samples).
    """

    def __init__(self, node: Any, joints: tuple[str, ...] = JOINTS,
                 clock_depth: int | None = None, data_depth: int | None = None) -> None:
        data_qos, clock_qos, diag_qos = _qos()
        if data_depth is not None:
            data_qos = QoSProfile(history=data_qos.history, depth=data_depth,
                                  reliability=data_qos.reliability,
                                  durability=data_qos.durability)
        if clock_depth is not None:
            clock_qos = QoSProfile(history=clock_qos.history, depth=clock_depth,
                                   reliability=clock_qos.reliability,
                                   durability=clock_qos.durability)
        self.joints = joints
        self.pubs: dict[str, tuple[Any, type]] = {}
        self._add(node, "/clock", Clock, clock_qos)
        self._add(node, "/joint_states", JointState, data_qos)
        self._add(node, "/exo/reference", JointTrajectory, data_qos)
        for j in joints:
            self._add(node, f"/exo/{j}/command", JointState, data_qos)
            self._add(node, f"/exo/{j}/controller_state", Float64MultiArray, data_qos)
        self._add(node, "/diagnostics", DiagnosticArray, diag_qos)
        self.sent = dict.fromkeys(self.pubs, 0)

    def _add(self, node: Any, topic: str, msg_type: type, qos: Any) -> None:
        self.pubs[topic] = (node.create_publisher(msg_type, topic, qos), msg_type)

    def wait_acked(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s in all) until every reliable reader acknowledged
        everything published so far (:func:`exo_ros.acked.wait_all_acked`)."""
        return wait_all_acked([pub for pub, _ in self.pubs.values()], timeout)

    def matched(self) -> bool:
        """True when every topic has at least one subscriber."""
        return all(p.get_subscription_count() > 0 for p, _ in self.pubs.values())

    def messages(self, k: int, rate: float) -> list[tuple[str, Any]]:
        """Build the messages of step ``k``."""
        t = k / rate
        sec, nsec = k // int(rate), int(round((t - k // int(rate)) * 1e9))
        ref = gait(t)
        act = gait(max(0.0, t - 0.05))
        out: list[tuple[str, Any]] = []
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = sec, nsec
        out.append(("/clock", clock))
        js = JointState(name=list(self.joints), position=act, velocity=[0.0] * len(act),
                        effort=[0.0] * len(act))
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
        out.append(("/joint_states", js))
        tr = JointTrajectory(joint_names=list(self.joints),
                             points=[JointTrajectoryPoint(positions=ref,
                                                          velocities=[0.0] * len(ref))])
        tr.header.stamp.sec, tr.header.stamp.nanosec = sec, nsec
        out.append(("/exo/reference", tr))
        for i, j in enumerate(self.joints):
            e = ref[i] - act[i]
            cmd = JointState(name=[j], effort=[12.0 * e])
            cmd.header.stamp.sec, cmd.header.stamp.nanosec = sec, nsec
            out.append((f"/exo/{j}/command", cmd))
            st = Float64MultiArray(data=[t, ref[i], act[i], e, 12.0 * e, 0.0, 0.0, 12.0 * e, 0.0])
            st.layout.dim = [MultiArrayDimension(label=STATE_LABEL, size=9, stride=9)]
            out.append((f"/exo/{j}/controller_state", st))
        if k % int(rate) == 0:
            d = DiagnosticArray(status=[DiagnosticStatus(name="traffic", message="ok")])
            d.header.stamp.sec, d.header.stamp.nanosec = sec, nsec
            out.append(("/diagnostics", d))
        return out

    def publish_step(self, k: int, rate: float) -> int:
        """Publish step ``k`` (pre-serialised bytes); return the number of messages."""
        msgs = self.messages(k, rate)
        for topic, msg in msgs:
            self.pubs[topic][0].publish(serialize_message(msg))
            self.sent[topic] += 1
        return len(msgs)


def main(argv: list[str] | None = None) -> int:
    """Publish the synthetic graph; print the per-topic counts as JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="steps per second")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    ap.add_argument("--realtime", type=float, default=1.0,
                    help="pace: 1 = real time (no catch-up bursts when late), 0 = flat out")
    ap.add_argument("--wait-subscribers", type=float, default=20.0,
                    help="wait this long for a subscriber on every topic (0: don't)")
    ap.add_argument("--clock-depth", type=int, default=None,
                    help="override the graph's /clock history depth")
    ap.add_argument("--data-depth", type=int, default=None,
                    help="override the graph's data-topic history depth")
    ap.add_argument("--progress", type=int, default=0,
                    help="print {progress: steps done, time: unix time} every N steps")
    ap.add_argument("--linger", type=float, default=1.0, help="s to stay alive after the end")
    args = ap.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node(f"traffic_{os.getpid()}")
    traffic = Traffic(node, clock_depth=args.clock_depth, data_depth=args.data_depth)
    if args.wait_subscribers > 0:
        deadline = time.monotonic() + args.wait_subscribers
        while not traffic.matched():
            if time.monotonic() > deadline:
                print(json.dumps({"error": "no subscriber on every topic"}), flush=True)
                return 3
            time.sleep(0.05)
    steps = int(round(args.duration * args.rate))
    total = 0
    first = 0
    if args.wait_subscribers > 0 and steps:
        # handshake: step 0 acknowledged by every reader means both sides have matched, so
        # nothing later can be dropped by a reader that does not know the writer yet
        total += traffic.publish_step(0, args.rate)
        first = 1
        if not traffic.wait_acked(args.wait_subscribers):
            print(json.dumps({"error": "step 0 not acknowledged"}), flush=True)
            return 3
    print(json.dumps({"started": time.time()}), flush=True)
    t0 = time.monotonic()
    period = 1.0 / (args.rate * args.realtime) if args.realtime > 0 else 0.0
    due = t0
    for k in range(first, steps):
        if period:
            # like the lockstep graph: one step at a time, never a catch-up burst
            now = time.monotonic()
            if due > now:
                time.sleep(due - now)
            due = max(due + period, time.monotonic() - period)
        total += traffic.publish_step(k, args.rate)
        if args.progress and (k + 1) % args.progress == 0:
            print(json.dumps({"progress": k + 1, "time": time.time()}), flush=True)
    elapsed = time.monotonic() - t0
    acked = traffic.wait_acked(60.0)  # reliable delivery completes before the writers go
    time.sleep(args.linger)
    print(json.dumps({"sent": traffic.sent, "elapsed_s": elapsed, "acked": acked,
                      "rate_msgs_s": total / elapsed if elapsed > 0 else 0.0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
