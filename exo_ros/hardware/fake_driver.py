"""A fake hardware driver: an ``exo_sim`` plant in its own process that speaks only the
driver topics of :class:`~exo_ros.hardware.topic.TopicHardware` (docs/hardware.md).

It is the worked example of a ``TopicHardware`` peer, and what the tests run as "the
robot". A real driver does the same with its amplifier and encoders instead of the plant.

- state out: ``sensor_msgs/JointState`` on ``/exo/hardware/state`` (names, positions rad,
  velocities rad/s, efforts N·m), stamped with the driver's own monotonic clock;
- command in: ``sensor_msgs/JointState`` on ``/exo/hardware/command``, ``effort`` = the
  input per joint (V for the LLE), held until the next command (zero-order hold);
- synchronous, as an EtherCAT-style drive cycled by its master: each command integrates the
  plant one ``1 / rate_hz`` period (zero-order hold) and answers with the new state; until
  the first command (and whenever none came for 0.1 s) a 10 Hz heartbeat publishes the
  current state, so the host can start. A driver killed sends nothing: the host's state
  timeout zeroes the input.

Run: ``python -m exo_ros.hardware.fake_driver --ros-args -p robot:=lle -p rate_hz:=1000.0``

Parameters: ``robot`` (lle), ``rate_hz`` (1000), ``bad_after`` (steps after which every
state sent is bad, 0 = never), ``bad_kind`` (``nan`` | ``unknown_joint``), ``bad_count``
(how many bad states, then good ones again; default 1).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from exo_msgs_py import convert, qos
from exo_ros.hardware.simulated import SimulatedHardware
from exo_ros.hardware.topic import COMMAND_TOPIC, STATE_TOPIC
from exo_sim.plants import make_plant


class FakeDriver(Node):
    """The plant behind the driver topics."""

    def __init__(self) -> None:
        super().__init__("fake_driver")
        robot = self.declare_parameter("robot", "lle").value
        rate = float(self.declare_parameter("rate_hz", 1000.0).value)
        self.bad_after = int(self.declare_parameter("bad_after", 0).value)
        self.bad_kind = self.declare_parameter("bad_kind", "nan").value
        self.bad_count = int(self.declare_parameter("bad_count", 1).value)
        plant = make_plant(robot)
        self.hw = SimulatedHardware(plant, plant.initial_state(), 1.0 / rate, step=plant.stepper())
        self.hw.activate()
        self.u = np.zeros(len(self.hw.joint_names))
        self.k = 0
        self.sent_bad = 0
        self.pub = self.create_publisher(JointState, STATE_TOPIC, qos.DATA_QOS)
        self.create_subscription(JointState, COMMAND_TOPIC, self.on_command, qos.DATA_QOS)
        self.last_command = -math.inf
        self.create_timer(0.1, self.heartbeat)
        self.get_logger().info(f"fake driver: {robot} at {rate:g} Hz on {STATE_TOPIC}")

    def on_command(self, msg: JointState) -> None:
        """Take the input (efforts by name; an unusable value is ignored), integrate one
        period, answer with the state."""
        names = list(msg.name)
        if len(msg.effort) == len(names):
            for name, v in zip(names, msg.effort, strict=True):
                if name in self.hw.joint_names and math.isfinite(v):
                    self.u[self.hw.joint_names.index(name)] = v
        self.last_command = time.monotonic()
        self.hw.write(self.u.copy())
        self.k += 1
        self.publish_state()

    def heartbeat(self) -> None:
        """The current state while no command comes (start-up)."""
        if time.monotonic() - self.last_command > 0.1:
            self.publish_state()

    def publish_state(self) -> None:
        st = self.hw.read(time.monotonic_ns())
        names, q = list(self.hw.joint_names), st.position.copy()
        if self.bad_after and self.k > self.bad_after and self.sent_bad < self.bad_count:
            self.sent_bad += 1
            if self.bad_kind == "nan":
                q[0] = math.nan
            else:
                names[0] = "no_such_joint"
        self.pub.publish(convert.joint_state(names, st.stamp_ns, q, st.velocity, st.effort))


def main(args=None) -> int:
    rclpy.init(args=args)
    node = FakeDriver()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
