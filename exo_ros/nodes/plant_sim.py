"""``plant_sim``: the exoskeleton plant simulator node (lockstep or real time).

A thin ROS layer over :func:`exo_sim.plants.make_plant`: the node only moves numbers between
messages and ``plant.step``. Lockstep protocol and topics: ``exo_msgs_py/README.md``.

Parameters
----------
robot : str
    ``lle`` | ``rax1`` | ``rax1_linear``.
rate_hz : float
    Control rate (default 1000).
mode : str
    ``lockstep`` (default; deterministic, publishes ``/clock``) or ``realtime``.
initial_positions, initial_velocities : float[]
    Initial joint state, rad and rad/s (default zeros); positions must lie in the ROM.
noise_std : float
    Standard deviation of the position sensor noise, rad (default 0).
noise_seed : int
    Seed of the noise generator (default 0; the run stays deterministic).
encoder_resolution : float
    Quantisation step of the measured position, rad (0 = off).
controlled_joints : str[]
    Joints with a PID node; default every joint of ``robot``. The others get u = 0.
duration : float
    Sim (lockstep) or wall (real time) seconds to run, then exit 0 (0 = forever).
trace_file : str
    If set, write ``t, q, dq, u, y`` (and in real time the wall times of every step) to this
    ``.npz`` at the end.
wait_log_period : float
    Seconds between two "waiting for ..." messages (default 2).
spin_margin_us : float
    Real time: busy-wait this long before each deadline instead of processing callbacks
    (default 200). The steps run in the executor's thread, between callbacks.
sched_priority : int
    Real time: run the node's threads (stepping loop, DDS threads) at this ``SCHED_FIFO``
    priority (1..99; needs CAP_SYS_NICE; 0 = normal scheduling, the default).
hardware : str
    What is behind the safety supervisor (``exo_ros.hardware``, docs/hardware.md):
    ``simulated`` (default: the exo_sim plant) or ``topic`` (an external driver over
    ``sensor_msgs/JointState``; real time only).
hardware.state_topic, hardware.command_topic : str
    ``topic``: the driver's topics (default ``/exo/hardware/state``, ``/exo/hardware/command``).
hardware.state_timeout : float
    ``topic``: s without a valid driver state before a latched ``state_stale`` fault (zero
    input; default 0.02).
The safety supervisor is its own node, ``safety_supervisor``
(:class:`exo_ros.nodes.safety_supervisor.SafetySupervisorNode`: the ``safety.*``
parameters, ``/exo/estop``, ``/exo/reset``, ``/exo/safety_state``, the fault diagnostics),
built by this node in its process and executor: every step's input goes through its
``filter`` before ``HardwareInterface.write``, with no DDS hop. A ``safety.*`` parameter of
the supervisor given to this node only (its params file section) is refused at start
(``ConfigError`` naming the parameter and ``safety_supervisor``). See ``docs/safety.md``.
The robot's URDF is published once on ``/robot_description``
(:mod:`exo_ros.robot_description`).

About 770 lines, over the project's 600: one node class used by both deployments, with the
lockstep protocol, the real-time loop and the trace; the laws are
in :mod:`exo_sim` (plants, safety, safe stop) and :mod:`exo_ros.hardware`. The real-time
loop and the trace are the candidates for their own modules.
"""

from __future__ import annotations

import os
import threading
import time
from array import array
from collections.abc import Sequence

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from exo_msgs_py import convert, fastcdr, qos, topics
from exo_msgs_py.inputs import INPUT_DEPTH
from exo_msgs_py.validation import DroppedMessage, DropReason, Verdict, check_command, require
from exo_ros.hardware import SensorModel, SimulatedHardware
from exo_ros.nodes.common import EXIT_OK, ExoNode, make_plant, plant_stepper, run_node
from exo_ros.nodes.safety_supervisor import SafetySupervisorNode
from exo_ros.robot_description import publish_robot_description
from exo_sim.errors import ConfigError, check_range
from exo_sim.metrics import percentiles

#: Real time: steps over which ``/diagnostics`` computes the period error percentiles.
DIAGNOSTICS_WINDOW = 2000
#: Lockstep: s without a step after which the current state is re-published (and the
#: readers polled). A flood makes the graph's own samples lost at the best-effort readers
#: (a state, a reference or a command, counted as lost): the re-published state makes the
#: controllers and the trajectory answer again (issue #17, docs/safety.md), so each lost
#: sample costs this long (it was 0.2 s; 5 ms instead of 20 measured no faster under a flood).
LOCKSTEP_RETRY_S = 0.02
#: The command subscriptions: best effort (a lost command never holds the next one; the
#: lockstep retry re-publishes the state, docs/safety.md), keep-last
#: ``exo_msgs_py.inputs.INPUT_DEPTH`` (a flood overwrites at most that backlog, counted as
#: lost; lockstep has one command per joint in flight).
INPUT_QOS = QoSProfile(
    history=qos.DATA_QOS.history,
    depth=INPUT_DEPTH,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=qos.DATA_QOS.durability,
)


_STAMP_OK = Verdict(True)


# --- pure helpers (no ROS) ---------------------------------------------------------------
class LockstepGate:
    """Collects one command per controlled joint for the current step stamp."""

    def __init__(self, joints: Sequence[str]):
        self.joints = tuple(joints)
        self.stamp: int | None = None
        self.u: dict[str, float] = {}

    def open(self, stamp: int) -> None:
        """Start waiting for commands stamped ``stamp``."""
        self.stamp = stamp
        self.u.clear()

    def offer(self, joint: str, stamp: int, u: float) -> bool:
        """Store a command; return True once every joint answered the current stamp."""
        if stamp == self.stamp and joint in self.joints:
            self.u[joint] = u
        return len(self.u) == len(self.joints)

    def missing(self) -> list[str]:
        """Joints that have not answered the current stamp."""
        return [j for j in self.joints if j not in self.u]


def hold_arming(dogs, now: float, since: float) -> bool:
    """Keep the command watchdogs unarmed until every one was fed at or after ``since``.

    Until then (a controller has not answered since the clock started at ``since``) the
    ``first`` feed of every watchdog is moved to ``now``, so that ``command_arm_delay``
    counts from the moment the last controller answered, as lockstep waits for every
    controller: a stale command before that zeroes the joint's input but is no fault
    (``PlantSupervisor.filter_input``). Times in s of ``time.monotonic``. True once armed.
    """
    if all(d.last is not None and d.last >= since for d in dogs):
        return True
    for d in dogs:
        if d.last is not None:
            d.first = now
    return False


def _list_param(node: ExoNode, name: str, kind: type, description: str) -> list | None:
    """Declare a dynamically typed list parameter (unset = None); ints accepted for floats."""
    desc = ParameterDescriptor(description=description, dynamic_typing=True)
    value = node.declare_parameter(name, None, desc).value
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ConfigError(name, f"= {value!r} must be a list")
    try:
        return [kind(v) for v in value]
    except (TypeError, ValueError) as exc:
        raise ConfigError(name, f"= {list(value)!r} must be a list of {kind.__name__}") from exc


# --- the node ---------------------------------------------------------------------------------
class PlantSimNode(ExoNode):
    """The plant simulator node (see the module docstring for the parameters)."""

    #: False: the hot-path topics are not published, so not even encoded (the control
    #: host's ``publish:=false``); the distributed node always publishes.
    publish_hot = True

    def __init__(self, *, hosted: bool = False, **kw) -> None:
        super().__init__(topics.PLANT_NODE, hosted=hosted, **kw)
        self.robot = self.param_choice("robot", "lle", topics.NODE_ROBOTS, "robot model")
        self.rate_hz = self.param_rate()
        self.mode = self.param_choice("mode", "lockstep", topics.MODES, "stepping mode")
        self.dt = 1.0 / self.rate_hz
        self.dt_ns = convert.dt_ns_of_rate(self.rate_hz)
        self.plant = make_plant(self.robot)
        self.plant_step = plant_stepper(self.plant)
        self.joints = tuple(self.plant.joint_names)
        n = len(self.joints)

        q0 = _list_param(self, "initial_positions", float, "initial joint positions, rad")
        dq0 = _list_param(self, "initial_velocities", float, "initial joint velocities, rad/s")
        for field, v in (("initial_positions", q0), ("initial_velocities", dq0)):
            if v is not None and len(v) != n:
                raise ConfigError(field, f"has {len(v)} values, expected {n} ({list(self.joints)})")
        q0 = np.zeros(n) if q0 is None else np.array(q0)
        dq0 = np.zeros(n) if dq0 is None else np.array(dq0)
        for j, lim in enumerate(self.plant.limits):
            check_range(f"initial_positions[{j}] ({lim.name})", q0[j], lim.q_min, lim.q_max)
            check_range(f"initial_velocities[{j}] ({lim.name})", dq0[j], -lim.v_max, lim.v_max)
        self.sensor = SensorModel(
            n,
            self.param("noise_std", 0.0, "position noise std, rad"),
            self.param("noise_seed", 0, "noise seed"),
            self.param("encoder_resolution", 0.0, "position quantisation, rad (0 = off)"),
        )
        # the hardware behind the supervisor (exo_ros.hardware): the simulated plant, or an
        # external driver over two topics (docs/hardware.md)
        self.hardware = self.param_choice(
            "hardware", "simulated", ("simulated", "topic"), "what is behind the supervisor"
        )
        if self.hardware == "topic":
            if self.mode != "realtime":
                raise ConfigError("hardware", "= 'topic' needs mode 'realtime'")
            from exo_ros.hardware.topic import COMMAND_TOPIC, STATE_TOPIC, TopicHardware

            self.hw = TopicHardware(
                self,
                self.joints,
                self.plant.limits,
                state_topic=self.param("hardware.state_topic", STATE_TOPIC, "driver state"),
                command_topic=self.param(
                    "hardware.command_topic", COMMAND_TOPIC, "driver command"
                ),
                state_timeout=self.param_float(
                    "hardware.state_timeout", 0.02, 1e-4, 60.0, "s without a driver state"
                ),
            )
        else:
            self.hw = SimulatedHardware(
                self.plant,
                self.plant.initial_state(q0, dq0),
                self.dt,
                self.sensor,
                self.plant_step,
            )
        self.hw.activate()
        ctl = _list_param(self, "controlled_joints", str, "joints with a PID node (default all)")
        ctl = list(self.joints) if ctl is None else ctl
        for j in ctl:
            if j not in self.joints:
                raise ConfigError(
                    "controlled_joints", f"holds {j!r}, not a joint of {self.robot} {self.joints}"
                )
        self.controlled = tuple(j for j in self.joints if j in ctl)
        duration = self.param_float("duration", 0.0, 0.0, 1e7, "run time, s (0 = forever)")
        self.n_steps = int(round(duration * self.rate_hz)) if duration > 0 else 0
        self.trace_file = self.param("trace_file", "", "npz trace written at the end")
        self.wait_log_period = self.param_float("wait_log_period", 2.0, 0.05, 3600.0)
        self.spin_margin = self.param_float("spin_margin_us", 200.0, 0.0, 1e5) * 1e-6
        self.sched_priority = int(self.param("sched_priority", 0, "SCHED_FIFO priority, 0 = off"))
        if not 0 <= self.sched_priority <= 99:
            raise ConfigError("sched_priority", f"= {self.sched_priority} is outside [0, 99]")
        self.supervisor = self.make_supervisor()
        #: the supervisor's laws (``exo_sim.safety.PlantSupervisor``) and its lock
        self.safety = self.supervisor.supervisor
        self._safety_lock = self.supervisor.lock

        # state of the run
        self.k = 0
        self.u_latest = np.zeros(n)
        self.u_stamp = np.full(n, -1, dtype=np.int64)
        self.index = {j: i for i, j in enumerate(self.joints)}
        # flat typed buffers, one row of n values per step: no object per step for the
        # garbage collector to traverse (lists of a 60 s run made full collections of
        # tens of ms, stalls of the real-time loop)
        self.trace_t = array("q")
        self.trace_q = array("d")
        self.trace_dq = array("d")
        self.trace_y = array("d")
        self.trace_u = array("d")
        self.trace_wall = array("q")
        self.trace_lag: list[int] = []  # real time: steps the oldest command lagged
        self.stale = 0
        self.missed = 0
        self.err_max_ns = 0  # real time: largest period error so far
        self._written = False

        # ROS interfaces; the hot path publishes serialized messages (exo_msgs_py.fastcdr)
        self.state_enc = fastcdr.JointStateEncoder(self.joints)
        self.clock_enc = fastcdr.ClockEncoder()
        self.state_bytes = b""
        self.clock_bytes = b""
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES, qos.DATA_QOS)
        # hosted, lockstep runs several times faster than over DDS: a /clock writer history
        # of 100 is overwritten before a recorder's acknowledgements come back (samples
        # lost); the data topics' depth keeps every one (same reliability, compatible)
        clock_qos = qos.CLOCK_QOS
        if hosted:
            clock_qos = QoSProfile(
                history=clock_qos.history,
                depth=qos.DATA_DEPTH,
                reliability=clock_qos.reliability,
                durability=clock_qos.durability,
            )
        self.pub_clock = (
            self.create_publisher(ClockMsg, topics.CLOCK, clock_qos)
            if self.mode == "lockstep"
            else None
        )
        self.gate = LockstepGate(self.controlled)
        # the command inputs (exo_ros.nodes.inputs: bounded per cycle, counted exactly)
        for j in () if hosted else self.controlled:  # hosted: commands come in memory
            codec = fastcdr.CommandEncoder(j)
            self.raw_subscription(
                JointState,
                topics.command_topic(j),
                codec.match,
                fastcdr.parse_joint_state,
                lambda m, _j=j: self.validate_command(_j, m),
                lambda v, _j=j: self.take_command(_j, *v),
                INPUT_QOS,
                period_ns=self.dt_ns,
                content_filter=codec.content_filter(),
            )
        self.pub_description = publish_robot_description(self, self.robot)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_progress = time.monotonic()
        self._last_wait_log = 0.0
        self.start_diagnostics(self.make_status)

        self.get_logger().info(
            f"{self.robot} {self.mode} at {self.rate_hz:g} Hz, joints {list(self.joints)}, "
            f"controlled {list(self.controlled)}, "
            + (f"{self.n_steps} steps" if self.n_steps else "no end")
        )
        if hosted:
            pass  # the control host drives the steps (exo_ros.control_host)
        elif self.mode == "lockstep":
            self.gate.open(0)
            self.publish_state()
            self._wait_timer = self.create_timer(
                LOCKSTEP_RETRY_S, self.lockstep_watchdog, clock=self._steady)
        else:
            if self.sched_priority > 0:
                self.set_fifo_priority(self.sched_priority)

    def set_fifo_priority(self, priority: int, others: int | None = None) -> None:
        """Run every thread of the process (the stepping loop, the DDS receive threads) and
        those started later at ``SCHED_FIFO`` ``priority``; warn if refused.

        ``others``: the other threads (DDS) at ``SCHED_FIFO`` ``others`` instead, below the
        calling thread (the control host's loop, whose inputs come in memory: its DDS
        threads, which a flood keeps busy with foreign samples, must not hold the loop's
        core at its priority; issue #17)."""
        try:
            me = threading.get_native_id()
            for tid in os.listdir("/proc/self/task"):
                p = priority if others is None or int(tid) == me else others
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(p))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
            self.get_logger().info(f"real time: SCHED_FIFO {priority}"
                                   + ("" if others is None else f" (other threads {others})"))
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(f"real time: SCHED_FIFO {priority} refused ({exc})")

    # -- message hooks (one per incoming topic; a safety/validation hook goes here) --------
    def validate_command(self, joint: str, msg: JointState) -> tuple[int, float] | None:
        """Return ``(stamp_ns, u)`` of a command, or raise ``ConfigError`` to drop it."""
        require(topics.command_topic(joint), check_command(msg, joint))
        return convert.command_to_value(msg, joint)

    # -- safety (the safety_supervisor node; docs/safety.md) -----------------------------
    def make_supervisor(self) -> SafetySupervisorNode:
        """The ``safety_supervisor`` node of this process, over the hardware's limits.

        The command watchdogs run in real time, distributed (hosted, the commands come in
        memory in the same cycle: they cannot be stale; a stall of the host is a missed
        step). Raises ``ConfigError`` if a supervisor parameter was given to this node only
        (:func:`~exo_ros.nodes.safety_supervisor.check_moved_parameters`).
        """
        return SafetySupervisorNode(
            self.plant,
            self.rate_hz,
            watchdogs=self.mode == "realtime" and not self.hosted,
            positions=lambda: self.hw.positions(),
            sim_time=self.sim_time,
            joint_limits=self.hw.limits,
            hardware=self,
            hosted=self.hosted,
            context=self.context,
        )

    def sim_time(self) -> float:
        """Time of the current step ``k``, s (from 0: the supervisor's stamps)."""
        return self.k * self.dt

    def companions(self) -> list[ExoNode]:
        """The other nodes of this node's process: the supervisor (run_node spins them)."""
        return [] if self.hosted else [self.supervisor]

    # -- stepping ------------------------------------------------------------------------
    def stamp_ns(self) -> int:
        """Stamp of the current step ``k``."""
        return self.k * self.dt_ns + (0 if self.mode == "lockstep" else self._t0_ns)

    @property
    def x(self) -> np.ndarray:
        """The simulated plant's state (:attr:`hw`)."""
        return self.hw.x

    @x.setter
    def x(self, value) -> None:
        self.hw.x = np.asarray(value, dtype=float)

    @property
    def u(self) -> np.ndarray:
        """The last input applied to the hardware."""
        return self.hw.u

    def publish_state(self, trace: bool = True) -> tuple[int, list]:
        """Measure, record and publish the state of step ``k`` (and ``/clock`` in lockstep).

        Returns
        -------
        (int, list of float)
            The stamp (ns) and the measured positions (rad) that were published.
        """
        t_ns = self.k * self.dt_ns + (0 if self.mode == "lockstep" else self._t0_ns)
        hot = self.publish_hot  # the control host with its publications off: no encoding
        y, dq, tau = self.hw.read_values(t_ns, effort=hot)
        if hot:
            pub_clock = self.pub_clock
            if pub_clock is not None:
                self.clock_bytes = self.clock_enc.encode(t_ns)
                if pub_clock.get_subscription_count():  # read every step: none is lost
                    pub_clock.publish(self.clock_bytes)
            self.state_bytes = self.state_enc.encode(t_ns, y, dq, tau)
            self.pub_state.publish(self.state_bytes)
        if trace and self.trace_file:
            self.trace_t.append(t_ns)
            self.trace_q.extend(self.hw.last_q)
            self.trace_dq.extend(dq)
            self.trace_y.extend(y)
            self.trace_wall.append(time.monotonic_ns())
        return t_ns, y

    def take_command(self, joint: str, stamp: int, u: float) -> None:
        """A command from the topic: check its stamp (:meth:`command_stamp_verdict`), then
        :meth:`on_command`; a wrong stamp raises ``DroppedMessage`` (counted, not used)."""
        verdict = self.command_stamp_verdict(joint, stamp)
        if not verdict.ok:
            raise DroppedMessage(topics.command_topic(joint), verdict)
        self.on_command(joint, stamp, u)

    def command_stamp_verdict(self, joint: str, stamp: int) -> Verdict:
        """A command answers a state this plant published: its stamp is on the step grid,
        not later than the current step, and (real time) not older than the joint's last
        command taken. Anything else is a ``wrong_stamp`` (a foreign or replayed command)."""
        t0 = 0 if self.mode == "lockstep" else getattr(self, "_t0_ns", None)
        if t0 is None:
            return Verdict(False, DropReason.WRONG_STAMP, f"stamp {stamp} ns: no state yet")
        now = self.k * self.dt_ns + t0
        if (stamp - t0) % self.dt_ns or stamp > now:
            return Verdict(False, DropReason.WRONG_STAMP,
                           f"stamp {stamp} ns is not a published state's (step grid "
                           f"{t0} + k * {self.dt_ns} ns, k <= {self.k})")
        if self.mode != "lockstep" and stamp < self.u_stamp[self.index[joint]]:
            return Verdict(False, DropReason.WRONG_STAMP,
                           f"stamp {stamp} ns is older than the last command taken")
        return _STAMP_OK

    def on_command(self, joint: str, stamp: int, u: float) -> None:
        """Store a command; in lockstep, step once every joint answered the current stamp."""
        i = self.index[joint]
        self.u_latest[i] = u
        self.u_stamp[i] = stamp
        self.safety.on_command(joint, time.monotonic())
        if self.mode != "lockstep" or self.done.done():
            return
        if self.gate.offer(joint, stamp, u):
            u_k = np.zeros(len(self.joints))
            for j, v in self.gate.u.items():
                u_k[self.index[j]] = v
            self.advance(u_k)
            self._last_progress = time.monotonic()
            if self.n_steps and self.k >= self.n_steps:
                self.end_run()
                return
            self.gate.open(self.stamp_ns())
            self.new_input_cycle()  # the next step's input budget
            self.publish_state()

    def advance(self, u_k) -> None:
        """Integrate one control step with input ``u_k`` (ZOH; the plant saturates it).

        The safety supervisor first checks the state (hard limits, velocity), the command
        watchdogs (real time) and the e-stop state, and may replace ``u_k`` (zero, ramp).
        ``u_k``: one float per joint (a list or an array; not modified).
        """
        hw = self.hw
        q, dq = hw.supervised_state()
        hw_faults = hw.take_faults()
        u = u_k.tolist() if type(u_k) is np.ndarray else list(u_k)
        # the safety supervisor: hardware faults, checks, safe stop, faults, mode
        u = self.supervisor.filter(self.k * self.dt, q, dq, u, time.monotonic(), hw_faults)
        if self.trace_file:
            self.trace_u.extend(u)
        hw.write(u, self.k * self.dt_ns + (0 if self.mode == "lockstep" else self._t0_ns))
        self.k += 1

    def wait_states_acked(self, timeout_s: float = 10.0) -> None:
        """At the end of a run, wait (bounded) until every reliable reader of this node's
        topics (``/joint_states``, ``/clock``, ...) acknowledged what was published: a
        writer that goes away takes the unacknowledged samples with it (a recorder that a
        flood or a loaded machine delayed lost the last steps)."""
        if self.hosted:
            return  # the control host flushes its queue and waits itself (flush)
        try:
            self.wait_all_acked(timeout_s)
        except Exception:  # stopping (context shut down by a signal): re-raised otherwise
            if self.context.ok():
                raise

    def lockstep_watchdog(self) -> None:
        """Re-publish the current state while waiting; log who is missing, periodically."""
        if self.done.done():
            return
        now = time.monotonic()
        if now - self._last_progress < LOCKSTEP_RETRY_S:
            return
        self.poll_inputs(INPUT_DEPTH)  # a command the executor was not told about
        if self.done.done() or now - self._last_progress < LOCKSTEP_RETRY_S:
            return  # (it completed the step)
        if self.gate.stamp is not None and self.state_bytes:
            self.pub_state.publish(self.state_bytes)
            if self.pub_clock is not None:
                self.pub_clock.publish(self.clock_bytes)
        if now - self._last_progress >= self.wait_log_period and (
            now - self._last_wait_log >= self.wait_log_period
        ):
            self._last_wait_log = now
            self.get_logger().warning(self.waiting_message())

    def waiting_message(self) -> str:
        """Describe what the plant waits for (missing nodes, missing publishers)."""
        missing = self.gate.missing() if self.mode == "lockstep" else list(self.controlled)
        parts = []
        for j in missing:
            n_pub = self.count_publishers(topics.command_topic(j))
            parts.append(
                f"{topics.pid_node_name(j)} ("
                + ("not running: no publisher on " if n_pub == 0 else "no answer on ")
                + f"{topics.command_topic(j)})"
            )
        if self.count_publishers(topics.REFERENCE) == 0:
            parts.append(f"trajectory (no publisher on {topics.REFERENCE})")
        t = self.k * self.dt
        return f"lockstep waiting at step {self.k} (t = {t:.6f} s) for: " + ", ".join(parts)

    def end_run(self) -> None:
        """Write the trace, log a summary and end the node with exit code 0."""
        self.get_logger().info(f"done: {self.k} steps ({self.k * self.dt:g} s)")
        self.write_trace()
        self.publish_diagnostics()  # the final status, also of a run shorter than 1 s
        self.wait_states_acked()
        self.finish(EXIT_OK)

    # -- real time -----------------------------------------------------------------------
    def spin(self, executor) -> None:
        """Lockstep: callbacks drive the steps. Real time: :meth:`realtime_loop`."""
        if self.mode == "realtime":
            self.realtime_loop(executor)
        else:
            super().spin(executor)

    def realtime_loop(self, executor) -> None:
        """Step on a monotonic clock, in the executor's thread.

        Between two steps the thread processes callbacks (commands, services, timers) until
        ``spin_margin_us`` before the deadline, then busy-waits for it. One thread does
        everything, so no GIL hand-over (nor a preempted GIL holder) delays a step.
        """
        if not self.wait_for_peers(executor):
            return
        if not self.spin_until(executor, time.monotonic_ns() + 500_000_000):
            return  # (0.5 s: let the last matched endpoints settle)
        self._t0_ns = time.time_ns()
        ctl_idx = np.array([self.index[j] for j in self.controlled], dtype=int)
        if not self.warm_up(executor, ctl_idx):
            return
        if self.step_on_clock(executor, ctl_idx):
            self.get_logger().info(self.realtime_summary())
            self.write_trace()
            self.publish_diagnostics()  # the final status
            self.wait_states_acked()
            self.finish(EXIT_OK)

    def step_on_clock(self, executor, ctl_idx: np.ndarray) -> bool:
        """The real-time stepping loop; True when ``duration`` was reached."""
        dt_ns = self.dt_ns
        margin_ns = int(self.spin_margin * 1e9)
        wall = np.zeros(self.n_steps or 600 * int(self.rate_hz), dtype=np.int64)
        self._wall = wall
        n_cap = len(wall)
        self.get_logger().info("real time: started")
        dogs = [self.safety.watchdogs.dogs[j] for j in self.controlled]
        armed = False  # once every controller answered the clocked run (hold_arming)
        start = time.monotonic_ns()
        prev_now = start
        i = 0  # step index; self.k == i after the step
        while self.spin_until(executor, start + i * dt_ns - margin_ns):
            deadline = start + i * dt_ns
            while time.monotonic_ns() < deadline:
                pass
            now = time.monotonic_ns()
            if not armed:
                with self._safety_lock:
                    armed = hold_arming(dogs, now * 1e-9, start * 1e-9)
            if i > 0:
                # u answering the previous state, zero-order hold
                prev = self.stamp_ns()  # stamp of state i - 1
                got = self.u_stamp[ctl_idx]
                lag = (prev - got) // dt_ns  # 0 = answered in time
                self.stale += int(np.count_nonzero(lag))
                if self.trace_file:  # -1: a joint has sent no command yet
                    self.trace_lag.append(-1 if got.min() < 0 else int(lag.max()))
                self.advance(self.u_latest.copy())
                self.err_max_ns = max(self.err_max_ns, abs(now - prev_now - dt_ns))
            if now - deadline > dt_ns:
                self.missed += 1
            self.publish_state()
            if i < n_cap:
                wall[i] = now - start
            prev_now = now
            i += 1
            self.new_input_cycle()  # the next period's input budget
            if self.n_steps and i >= self.n_steps:
                return True
        return False

    def wait_for_peers(self, executor) -> bool:
        """Wait until every PID node and the trajectory are there; False if stopped."""
        log = self.get_logger()
        while self.running():
            pubs = {j: self.count_publishers(topics.command_topic(j)) for j in self.controlled}
            subs = self.pub_state.get_subscription_count()
            refs = self.count_publishers(topics.REFERENCE)
            if all(pubs.values()) and subs >= len(self.controlled) and refs:
                return True
            now = time.monotonic()
            if now - self._last_wait_log >= self.wait_log_period:
                self._last_wait_log = now
                log.warning(
                    "real time: waiting for "
                    + ", ".join(topics.pid_node_name(j) for j, c in pubs.items() if not c)
                    + ("" if refs else ", trajectory")
                    + f" ({subs} subscribers on {topics.JOINT_STATES})"
                )
            self.spin_until(executor, time.monotonic_ns() + 50_000_000)
        return False

    def warm_up(self, executor, ctl_idx: np.ndarray) -> bool:
        """Offer state 0 until every PID node has answered it once, before the clock starts.

        A PID node's first answer may take long (numba compiling its kernel on a cold
        cache, its first reference); on the wall clock that would show as hundreds of
        stale steps. A PID node answers a repeated state with the same command and no
        step, so state 0 can be offered as often as needed. It is not traced here: the
        stepping loop publishes and traces it again as step 0. False if stopped.
        """
        log = self.get_logger()
        stamp0 = self.stamp_ns()
        while self.running():
            answered = self.u_stamp[ctl_idx] == stamp0
            if answered.all():
                return True
            self.publish_state(trace=False)
            now = time.monotonic()
            if now - self._last_wait_log >= self.wait_log_period:
                self._last_wait_log = now
                log.warning(
                    "real time: waiting for the first command of "
                    + ", ".join(
                        topics.pid_node_name(self.controlled[m])
                        for m in np.flatnonzero(~answered)
                    )
                )
            self.spin_until(executor, time.monotonic_ns() + 50_000_000)
        return False

    def realtime_stats(self, window: int = 0) -> dict[str, float]:
        """Achieved rate and period error statistics of the real-time run so far.

        Parameters
        ----------
        window : int
            Percentiles over the last ``window`` steps only (0 = the whole run). The rate,
            the maximum period error and the counters always cover the whole run.
            ``/diagnostics`` uses a window, so that its 1 Hz tick stays short (it runs
            between two steps), the end-of-run summary and the trace the whole run.
        """
        wall = getattr(self, "_wall", None)
        n = min(self.k, len(wall)) if wall is not None else 0
        if n < 3:
            return {}
        lo = max(0, n - window) if window else 0
        w = wall[lo:n].astype(float) * 1e-9
        err = np.abs(np.diff(w) - self.dt) * 1e3
        late = (w - np.arange(lo, n) * self.dt) * 1e3
        err_p50, err_p99 = percentiles(err, (50, 99))  # np.percentile's, 8x faster
        return {
            "rate_target_hz": self.rate_hz,
            "rate_achieved_hz": (n - 1) / ((wall[n - 1] - wall[0]) * 1e-9),
            "period_error_p50_ms": float(err_p50),
            "period_error_p99_ms": float(err_p99),
            "period_error_max_ms": self.err_max_ns * 1e-6,
            "lateness_p99_ms": float(percentiles(late, 99)[0]),
            "missed_steps": self.missed,
            "stale_commands": self.stale,
        }

    def realtime_summary(self) -> str:
        """One-line summary of the real-time statistics."""
        s = self.realtime_stats()
        return "real time: " + ", ".join(f"{k} = {v:.4g}" for k, v in s.items())

    # -- diagnostics / end ------------------------------------------------------------------
    def make_status(self):
        """Diagnostics: step, time, and (real time) achieved rate and jitter."""
        values: dict[str, object] = {
            "robot": self.robot,
            "mode": self.mode,
            "step": self.k,
            "sim_time": self.k * self.dt,
        }
        level, message = convert.LEVEL_OK, "running"
        if self.mode == "realtime":
            values.update(self.realtime_stats(window=DIAGNOSTICS_WINDOW))
            if self.missed:
                level, message = convert.LEVEL_WARN, f"{self.missed} missed steps"
        elif time.monotonic() - self._last_progress > self.wait_log_period:
            level, message = convert.LEVEL_WARN, "waiting"
            values["waiting_for"] = ", ".join(self.gate.missing())
        if self.done.done():
            message = "finished"
        values["dropped_messages"] = sum(self.dropped.values())
        values["hardware"] = self.hardware
        hw_drops = getattr(self.hw, "drops", None)
        if hw_drops is not None:
            values["hardware_states"] = self.hw.n_states
            values["hardware_dropped"] = sum(hw_drops.values())
            for reason, n in hw_drops.items():
                values[f"hardware_dropped.{reason}"] = n
        values["safety_state"] = str(self.safety.state)  # details: safety_supervisor's status
        return [self.status(level, message, values)]

    def write_trace(self) -> None:
        """Write the ``trace_file`` npz (once)."""
        if not self.trace_file or self._written:
            return
        self._written = True
        m = len(self.joints)  # (n, m) also when the plant stopped before its first step
        n = len(self.trace_u) // m

        def rows(buf: array) -> np.ndarray:
            return np.frombuffer(buf, dtype=float)[: n * m].reshape(n, m).copy()

        kw = {
            "t_ns": np.array(self.trace_t[:n], dtype=np.int64),
            "q": rows(self.trace_q),
            "dq": rows(self.trace_dq),
            "y": rows(self.trace_y),
            "u": rows(self.trace_u),
            "joints": np.array(self.joints),
            "dt": self.dt,
        }
        kw["wall_ns"] = np.array(self.trace_wall[:n], dtype=np.int64)
        if self.mode == "realtime":
            kw["command_lag"] = np.array(self.trace_lag, dtype=np.int64)
            kw.update({k: np.float64(v) for k, v in self.realtime_stats().items()})
        np.savez(self.trace_file, **kw)

    def on_forced_exit(self) -> None:
        """A forced exit (second signal, stop deadline): the trace is written first."""
        self.write_trace()

    def on_shutdown(self) -> None:
        """Stop the real-time thread and write the trace."""
        if self.mode == "realtime" and not self.done.done() and self.k > 2:
            self.log_info(self.realtime_summary())  # stopped before the end
        self.write_trace()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``plant_sim``."""
    return run_node(PlantSimNode, args, "plant_sim", "exoskeleton plant simulator node")


if __name__ == "__main__":
    raise SystemExit(main())
