"""QoS profiles of the node graph.

Lockstep must lose nothing, so every data topic is ``RELIABLE`` with a deep ``KEEP_LAST``
history (a reliable Fast DDS writer with ``KEEP_LAST`` never blocks the publisher; a
subscriber that falls more than ``depth`` samples behind loses the oldest ones, which in
lockstep cannot happen because the plant waits for every command).

``/clock`` is published reliable, depth 100: compatible with rclpy's ``TimeSource``
subscription (best effort, depth 1) and with reliable subscribers; the depth lets a reliable
reader (the recorder) that is starved for a few steps catch up without losing clock samples.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Depth of the data topics (``/joint_states``, ``/exo/reference``, commands, states).
DATA_DEPTH = 1000

#: ``/joint_states``, ``/exo/reference``, ``/exo/<joint>/command``,
#: ``/exo/<joint>/controller_state``.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DATA_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Real-time subscribers that act on the newest sample only (the PID nodes in real time):
#: a node that falls behind skips stale states instead of queueing them.
LATEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: ``/clock`` publisher.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: ``/diagnostics`` (as ``diagnostic_updater``: reliable, depth 10).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: ``/exo/safety_state`` (plant_sim): the last state reaches late joiners.
SAFETY_STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: ``/robot_description`` (as ``robot_state_publisher``: ``QoS(1).transient_local()``).
ROBOT_DESCRIPTION_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: Human-readable summary used by the README table.
QOS_SUMMARY: dict[str, str] = {
    "data": f"reliable, keep_last {DATA_DEPTH}, volatile",
    "latest": "reliable, keep_last 1, volatile (real-time PID subscriptions)",
    "clock": "reliable, keep_last 100, volatile",
    "diagnostics": "reliable, keep_last 10, volatile",
    "safety_state": "reliable, keep_last 1, transient_local",
    "robot_description": "reliable, keep_last 1, transient_local",
}
