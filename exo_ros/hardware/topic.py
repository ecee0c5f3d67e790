"""Hardware behind two standard topics: an external driver process (docs/hardware.md).

The driver publishes the joint state as ``sensor_msgs/JointState`` on the state topic
(names, positions rad, velocities rad/s, efforts N·m, stamped) and takes the input as
``sensor_msgs/JointState`` on the command topic (names, ``effort`` = the input, one value
per joint, stamped with the state it answers).

Faults (each latched, reported once, handed to the supervisor, which then holds the input
at zero until ``/exo/reset``):

- ``state_stale``: no valid state for longer than ``state_timeout`` (the driver stopped);
- ``non_finite``: a NaN/inf position, velocity or effort;
- ``invalid_state``: an unknown joint name, a missing joint, arrays of the wrong length.

A bad message is dropped and counted (``drops``); the controllers keep seeing the last
good state, never the bad value.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from sensor_msgs.msg import JointState

from exo_msgs_py import convert, qos
from exo_msgs_py.validation import DropReason, check_joint_state
from exo_ros.hardware.base import HardwareInterface, HardwareState
from exo_sim.errors import ConfigError
from exo_sim.safety import Fault, FaultLatch, FaultLevel, FaultReason

#: Default topics of the driver.
STATE_TOPIC = "/exo/hardware/state"
COMMAND_TOPIC = "/exo/hardware/command"



#: The ``joint`` of every fault the hardware raises itself (its state cannot be trusted).
HARDWARE_JOINT = "hardware"

class TopicHardware(HardwareInterface):
    """A driver process speaking ``sensor_msgs/JointState`` on two topics.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscription and the publisher.
    joint_names, limits
        See :class:`HardwareInterface`.
    state_topic, command_topic : str
        The driver's topics.
    state_timeout : float
        s without a valid state before the ``state_stale`` fault.
    clock : callable
        Monotonic time, s (default ``time.monotonic``).
    """

    def __init__(
        self,
        node,
        joint_names: Sequence[str],
        limits: Sequence,
        *,
        state_topic: str = STATE_TOPIC,
        command_topic: str = COMMAND_TOPIC,
        state_timeout: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(joint_names, limits)
        self.state_timeout = float(state_timeout)
        self.clock = clock
        self.known = frozenset(self.joint_names)
        n = len(self.joint_names)
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.tau = np.full(n, math.nan)
        self.last_q = self.q
        self.u = np.zeros(n)
        self.last_rx: float | None = None
        self.n_states = 0
        self.drops: dict[str, int] = {}
        self.latch = FaultLatch()
        self._pending: list[Fault] = []
        self._cmd = JointState(name=list(self.joint_names))
        self.logger = node.get_logger()
        self.pub = node.create_publisher(JointState, command_topic, qos.DATA_QOS)
        # every state is checked (DATA_QOS, not keep-last 1): with depth 1 a bad state was
        # overwritten by the next one whenever the executor fell behind, and never counted
        self.sub = node.create_subscription(JointState, state_topic, self.on_state, qos.DATA_QOS)
        self.state_topic, self.command_topic = state_topic, command_topic

    # -- incoming ---------------------------------------------------------------------------
    def _fault(self, reason: FaultReason, value: float, limit: float, detail: str) -> None:
        f = Fault(HARDWARE_JOINT, reason, FaultLevel.ERROR, self.clock(), value, limit, detail)
        if self.latch.raise_fault(f):
            self._pending.append(f)

    def _drop(self, reason: str, detail: str, fault: FaultReason) -> None:
        first = reason not in self.drops
        self.drops[reason] = self.drops.get(reason, 0) + 1
        if first:  # the first drop of each reason is logged, the rest counted
            self.logger.warning(
                f"dropped a state on {self.state_topic} ({reason}): {detail} (further drops"
                " are counted in /diagnostics, hardware_dropped.<reason>)"
            )
        self._fault(fault, math.nan, math.nan, f"{self.state_topic}: {detail} (dropped)")

    def on_state(self, msg: JointState) -> None:
        """A state from the driver: checked, then kept; a bad one is dropped (fault)."""
        verdict = check_joint_state(msg, self.known, self.joint_names)
        if not verdict:
            reason = str(verdict.reason)
            fault = (
                FaultReason.NON_FINITE
                if reason == DropReason.NON_FINITE
                else FaultReason.INVALID_STATE
            )
            self._drop(reason, verdict.detail, fault)
            return
        try:
            _, q, dq, tau = convert.joint_state_to_arrays(msg, self.joint_names)
        except ConfigError as exc:
            reason = "non_finite" if "finite" in str(exc) or "nan" in str(exc) else "invalid"
            fault = FaultReason.NON_FINITE if reason == "non_finite" else FaultReason.INVALID_STATE
            self._drop(reason, str(exc), fault)
            return
        self.q = q
        self.dq = np.zeros_like(q) if dq is None else dq
        self.tau = np.full_like(q, math.nan) if tau is None else tau
        self.last_rx = self.clock()
        self.n_states += 1

    # -- the interface ----------------------------------------------------------------------
    def fresh(self) -> bool:
        """True if a valid state arrived within ``state_timeout``."""
        return self.last_rx is not None and self.clock() - self.last_rx <= self.state_timeout

    def read(self, stamp_ns: int) -> HardwareState:
        """The last valid state; ``state_stale`` fault once it is older than the timeout."""
        if self.last_rx is not None and not self.fresh():
            age = self.clock() - self.last_rx
            self._fault(
                FaultReason.STATE_STALE, age, self.state_timeout, "no state from the driver"
            )
        self.last_q = self.q
        return HardwareState(int(stamp_ns), self.q, self.dq, self.tau)

    def positions(self) -> np.ndarray:
        """Last valid measured positions, rad."""
        return self.q

    def velocities(self) -> np.ndarray:
        """Last valid velocities, rad/s."""
        return self.dq

    def take_faults(self) -> list[Fault]:
        """The faults raised since the last call (each once)."""
        new, self._pending = self._pending, []
        return new

    def write(self, u: np.ndarray, stamp_ns: int = 0) -> None:
        """Publish the input (zero while not active)."""
        if not self.active:
            u = np.zeros(len(self.joint_names))
        self.u = np.asarray(u, dtype=float)
        convert.joint_state(self.joint_names, stamp_ns, [], None, self.u, self._cmd)
        self._cmd.position = self._cmd.position  # empty: the command is the effort
        self.pub.publish(self._cmd)
