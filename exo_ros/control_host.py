"""The control host: the graph's nodes in one process, the control path in memory.

``ros2 run exo_ros control_host`` (or ``exo-launch <config> --composed``) builds, in one
process, the very node classes of the distributed graph, as separate rclpy nodes with
their names, parameters, parameter services and validation:

- ``plant_sim`` (:class:`~exo_ros.nodes.plant_sim.PlantSimNode`): the hardware
  (:class:`~exo_ros.hardware.SimulatedHardware`);
- ``safety_supervisor`` (:class:`~exo_ros.nodes.safety_supervisor.SafetySupervisorNode`,
  built by ``plant_sim`` as in the distributed graph): the safety supervisor between the
  controllers and the hardware (:class:`exo_sim.safety.PlantSupervisor`, the ``safety.*``
  parameters, ``/exo/estop``, ``/exo/reset``, ``/exo/safety_state``);
- one ``pid_<joint>`` (:class:`~exo_ros.nodes.pid_controller.PIDControllerNode`) per
  controlled joint (the plant's ``controlled_joints``);
- ``trajectory`` (:class:`~exo_ros.nodes.trajectory.TrajectoryNode`);
- ``control_host`` itself (this module's :class:`ControlHostNode`: its settings and
  diagnostics).

Each cycle, in memory and in this order (ros2_control's read / update / write):

1. read the hardware (``plant_sim.publish_state``: sensor model, ``/joint_states``);
2. sample the reference (``trajectory.on_state``);
3. clamp it and 4. run every PID update (``pid_<joint>.host_step``: the node's
   ``ControllerGuard`` limits the reference, then the PID law);
5. apply the safety filter to the input and 6. write it to the hardware
   (``plant_sim.advance``: ``safety_supervisor.filter`` then ``hardware.write``).

Every topic of the distributed graph is still published by the same node with the same
type and stamp; the hot-path publications (``/joint_states``, ``/clock``,
``/exo/reference``, ``/exo/<joint>/command``, ``controller_state``) go to a queue that is
drained off the control path: in lockstep after each cycle, in real time in the slack
before the next deadline (bounded: what does not fit waits for the next slack).

Parameters of ``control_host``
------------------------------
publish : bool
    Publish the hot-path topics (default true). False is the benchmark's "publications
    off" (the diagnostics, the safety state and the services stay).
publish_every : int
    Publish the hot-path topics of every n-th cycle only (default 1 = every cycle; an
    explicit decimation, off by default).
queue_capacity : int
    Publications the queue holds (default 200000); beyond it the oldest are dropped and
    counted in ``/diagnostics`` (``publications_dropped``).
record : bool
    Record every topic in this process (default false): the ``recorder`` node
    (:class:`exo_ros.nodes.recorder.Recorder`, its parameters from the params file's
    ``recorder`` section, as for the standalone one) composed into the host, as rosbag2's
    recorder composed with the nodes it records. The hot-path topics go from the
    publication queue to its bag writer in memory (still published on DDS), stamped as
    the recorder stamps what it takes; every other topic (``/diagnostics``, ``/rosout``,
    ...) through its DDS taps. The bag holds what the standalone recorder would record
    from the host (tests/test_control_host_record.py), without a second process taking
    about 11 messages per step. Its bag encoder (MCAP, zstd, the derived ``/tf``) runs
    in a child process fed through a pipe (:mod:`exo_ros.bag.process`), which finishes
    the bag even if the host is killed. Needs ``publish`` true. ``exo-launch --composed
    --record`` sets it.
wait_subscribers : int
    Before the first cycle, wait until every hot-path publisher has at least this many
    matched subscriptions (default 0; ``exo-launch --composed --record`` with a recorder
    among the config's ``nodes``, its own process, sets 1, so that it holds every step).
wait_topics : str[]
    The hot-path topics ``wait_subscribers`` applies to (default ``['']``: all of them),
    e.g. one ``controller_state`` that a plotting client must see from the first cycle.
spin_period_us : float
    Lockstep: process services, parameters and timers at least this often (µs of wall
    time, default 20000: one executor pass costs 0.5-1 ms on a loaded 2-core machine).
spin_margin_us : float
    Real time: stop publishing and processing callbacks this long before each deadline
    (default 150), then busy-wait for it.

The stepping mode, rate, duration, trace file and ``sched_priority`` are ``plant_sim``'s
parameters, as in the distributed graph.

About 780 lines, over the project's 600: the publication queue, the lockstep and real-time
cycles and the host's diagnostics share the cycle's state; the queue
(:class:`PublicationQueue`) is the candidate for its own module.
"""

from __future__ import annotations

import collections
import sys
import time
from typing import Any

import numpy as np
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from exo_msgs_py import convert, topics
from exo_msgs_py.inputs import INPUT_DEPTH
from exo_msgs_py.validation import DroppedMessage, DropReason, Verdict
from exo_ros.acked import wait_all_acked
from exo_ros.host_diagnostics import DiagnosticsSchedule
from exo_ros.nodes.common import EXIT_CONFIG, ExoNode, warn_unknown_parameters
from exo_ros.nodes.pid_controller import PIDControllerNode
from exo_ros.nodes.plant_sim import PlantSimNode
from exo_ros.nodes.trajectory import TrajectoryNode
from exo_sim.errors import ConfigError
from exo_sim.metrics import percentiles

HOST_NODE = "control_host"
#: Cycles over which ``/diagnostics`` computes the cycle-time percentiles.
CYCLE_WINDOW = 2000
#: Real time, running late: one executor pass (services, parameters) at least this often.
LATE_SPIN_NS = 5_000_000
#: Real time with the in-host recorder: the interpreter's thread switch interval, s.
REALTIME_SWITCH_INTERVAL_S = 1e-4
#: Real time: what a diagnostics status leaves of the margin before the deadline, ns.
DIAGNOSTICS_GUARD_NS = 30_000
#: Real time: slack (ns) that the housekeeping of an executor pass needs before it runs.
HOUSEKEEPING_NS = 400_000
#: s between two counts of the foreign publishers on the command topics (diagnostics).
FOREIGN_RECOUNT_S = 5.0
#: Real time with the in-host recorder: s between two looks for new topics.
REALTIME_DISCOVERY_S = 1.0
#: The foreign-command watch: best effort (it matches every writer), keep-last INPUT_DEPTH
#: (what a flood pushes out is counted as lost, from the sequence numbers).
FOREIGN_QOS = QoSProfile(depth=INPUT_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Foreign-command messages taken per command topic per housekeeping pass (real time: at
#: most every ``LATE_SPIN_NS``; lockstep: every ``spin_period_us``) and per diagnostics
#: message. The count stays exact whatever is taken (``sent`` is each writer's highest
#: sequence number, ``lost`` what was not taken): the cost of a flood is this many takes
#: per pass, not one callback per message (issue #17).
FOREIGN_POLL = 4
FOREIGN_VERDICT = Verdict(False, DropReason.FOREIGN,
                          "a command from another process: the host's come in memory")


class PublicationQueue:
    """Publications waiting to be sent: ``(publisher, serialized message, record)`` in order.

    ``record`` is None, or ``(topic id, stamper)`` of the in-host recorder
    (:meth:`exo_ros.nodes.recorder.Recorder.add_memory_topic`): the message then also goes
    to the bag, stamped as the recorder stamps what it takes from DDS.

    Parameters
    ----------
    capacity : int
        Most publications held; beyond it the oldest is dropped (and counted).
    """

    def __init__(self, capacity: int) -> None:
        self.items: collections.deque = collections.deque()
        self.capacity = int(capacity)
        self.enabled = True  # False: this cycle's publications are skipped (decimation)
        self.dropped = 0
        self.sent = 0
        self.max_depth = 0
        #: the in-host recorder's queue (``QueuedBagWriter.queue``), or None
        self.bag: collections.deque | None = None
        self.recorded: collections.Counter = collections.Counter()  # by topic id
        self.failed = 0  # publications the middleware refused
        self.first_failure: str | None = None

    def put(self, pub: Any, data: Any, record: Any = None) -> None:
        """Queue one publication (called on the control path: an append)."""
        if not self.enabled:
            return
        items = self.items
        items.append((pub, data, record))
        if len(items) > self.capacity:
            items.popleft()
            self.dropped += 1

    def _send(self, pub: Any, data: Any, record: Any) -> None:
        try:
            pub.publish(data)
        except Exception as exc:  # noqa: BLE001 - a failed publication never stops the loop
            # (Fast DDS refuses a sample when a reliable reader's acknowledgements lag too
            # far behind: "cannot publish data"); counted in /diagnostics, reported once
            self.failed += 1
            if self.first_failure is None:
                self.first_failure = f"{pub.topic_name}: {exc}"
        if record is not None:
            topic_id, stamp = record
            now = time.time_ns()  # wall-time stamps: the publication is the reception
            log_time, pub_time = stamp(data, {"received_timestamp": now,
                                              "source_timestamp": now})
            self.bag.append((topic_id, log_time, data, pub_time))
            self.recorded[topic_id] += 1

    def drain_n(self, n: int) -> int:
        """Publish the ``n`` oldest (at least one cycle's worth when running late)."""
        items = self.items
        k = min(n, len(items))
        send = self._send
        for _ in range(k):
            send(*items.popleft())
        self.sent += k
        return k

    def drain(self, until_ns: int | None = None) -> int:
        """Publish in order, all of them or until ``time.monotonic_ns()`` reaches
        ``until_ns``; return how many were sent."""
        items = self.items
        depth = len(items)
        if depth > self.max_depth:
            self.max_depth = depth
        send = self._send
        n = 0
        while items:
            if until_ns is not None and time.monotonic_ns() >= until_ns:
                break
            send(*items.popleft())
            n += 1
        self.sent += n
        return n


class QueuedPublisher:
    """Stands in for a node's hot-path publisher: ``publish`` queues, the rest delegates.

    ``get_subscription_count`` is the real publisher's count as of the host's last executor
    pass (:meth:`refresh`; an rclpy call costs several µs, too much for every cycle): a
    recorder that matches gets every sample from the next pass on (at most
    ``spin_period_us`` later in lockstep; with ``wait_subscribers`` it is matched before
    the first cycle, so it gets every sample).
    """

    def __init__(self, pub: Any, queue: PublicationQueue | None) -> None:
        self.pub = pub
        self.queue = queue
        self.record = None  # (topic id, stamper) of the in-host recorder
        self.count = 0
        self.refresh()

    def refresh(self) -> int:
        """Read the real publisher's matched subscriptions (0 when publications are off)."""
        if self.queue is None:
            self.count = 0
        else:  # the in-host recorder is a subscription too, in memory
            self.count = self.pub.get_subscription_count() + (self.record is not None)
        return self.count

    def publish(self, data: Any) -> None:
        """Queue ``data`` for :attr:`pub` (dropped if publications are off)."""
        if self.queue is not None:
            self.queue.put(self.pub, data, self.record)

    def get_subscription_count(self) -> int:
        """Matched subscriptions as of the last :meth:`refresh`."""
        return self.count

    @property
    def topic_name(self) -> str:
        return self.pub.topic_name


class ControlHostNode(ExoNode):
    """The control host (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(HOST_NODE)
        self.publish = bool(self.param("publish", True, "publish the hot-path topics"))
        self.publish_every = int(self.param("publish_every", 1, "publish every n-th cycle"))
        if self.publish_every < 1:
            raise ConfigError("publish_every", f"= {self.publish_every} must be >= 1")
        cap = int(self.param("queue_capacity", 200000, "publications the queue holds"))
        if cap < 100:
            raise ConfigError("queue_capacity", f"= {cap} must be >= 100")
        self.wait_subscribers = int(
            self.param("wait_subscribers", 0, "subscriptions every publisher waits for")
        )
        if not 0 <= self.wait_subscribers <= 100:
            raise ConfigError("wait_subscribers", f"= {self.wait_subscribers} is outside [0, 100]")
        self.wait_topics = [t for t in self.param(
            "wait_topics", [""], "hot-path topics wait_subscribers applies to ([''] = all)"
        ) if t]
        self.spin_period_ns = int(
            self.param_float("spin_period_us", 20000.0, 10.0, 1e6, "lockstep service period")
            * 1e3
        )
        self.margin_ns = int(
            self.param_float("spin_margin_us", 150.0, 0.0, 1e5, "real time: margin") * 1e3
        )
        self.queue = PublicationQueue(cap)
        self.record = bool(self.param("record", False, "record every topic in this process"))
        if self.record and not self.publish:
            raise ConfigError("record", "= true needs publish = true (nothing to record)")
        self.recorder = None

        self.inner: list[ExoNode] = []
        self.foreign_ports: list = []  # exo_ros.nodes.inputs.InputPort per command topic
        self._foreign: dict[str, int] = {}  # cached_foreign_publishers
        self._foreign_next = 0.0
        self.foreign_node = None  # their node, served by no executor (watch_foreign_commands)
        try:
            self.build_nodes()
        except Exception:
            self.destroy_inner()
            raise
        if self.record:
            try:
                self.start_recorder()
            except Exception:
                self.destroy_inner()
                raise
        try:
            self.waited_publishers()  # wait_topics checked at start
        except ConfigError:
            self.destroy_inner()
            raise
        self.cycle_ns = np.zeros(CYCLE_WINDOW, dtype=np.int64)
        self.cycles = 0
        # every hosted node's diagnostics (and the host's own) are published by the host,
        # in the slack of its cycles (exo_ros.host_diagnostics), not by executor timers
        self.start_diagnostics(self.make_status, timer=False)
        self.diagnostics = DiagnosticsSchedule(
            [self, *(n for n in self.inner if getattr(n, "_make_status", None))],
            time.monotonic_ns(),
        )
        self.get_logger().info(
            f"control host: {', '.join(n.get_name() for n in self.inner)} in one process, "
            f"{self.plant.mode} at {self.plant.rate_hz:g} Hz, publications "
            + ("off" if not self.publish else f"every {self.publish_every} cycle(s)")
        )

    # -- construction ---------------------------------------------------------------------
    def build_nodes(self) -> None:
        """The graph's nodes, hosted; their hot-path publishers behind the queue."""
        self.plant = PlantSimNode(hosted=True)
        self.inner.append(self.plant)
        self.supervisor = self.plant.supervisor  # its own node, built by the hardware node
        self.inner.append(self.supervisor)
        self.pids: list[tuple[int, PIDControllerNode]] = []
        for j in self.plant.controlled:
            name = topics.pid_node_name(j)
            pid = PIDControllerNode(
                name, hosted=True, parameter_overrides=[Parameter("joint", value=j)]
            )
            self.inner.append(pid)
            self.check_same(pid, name)
            pid.estop_hook = self.controller_estop
            self.pids.append((self.plant.index[j], pid))
        self.traj = TrajectoryNode(hosted=True)
        self.inner.append(self.traj)
        self.check_same(self.traj, self.traj.get_name())
        q = self.queue if self.publish else None
        if not self.publish:  # nothing published: the nodes do not even encode
            for node in (self.plant, self.traj, *(pid for _, pid in self.pids)):
                node.publish_hot = False
        self.plant.pub_state = QueuedPublisher(self.plant.pub_state, q)
        if self.plant.pub_clock is not None:
            self.plant.pub_clock = QueuedPublisher(self.plant.pub_clock, q)
        self.traj.pub = QueuedPublisher(self.traj.pub, q)
        for _, pid in self.pids:
            pid.pub_cmd = QueuedPublisher(pid.pub_cmd, q)
            pid.pub_state = QueuedPublisher(pid.pub_state, q)
        self.hot_publishers = [self.plant.pub_state, self.traj.pub] + [
            p for _, pid in self.pids for p in (pid.pub_cmd, pid.pub_state)
        ]
        if self.plant.pub_clock is not None:
            self.hot_publishers.append(self.plant.pub_clock)
        self.watch_foreign_commands()
        self.followed = self.plant.safety.state
        self.u = [0.0] * len(self.plant.joints)
        #: publications of one cycle (state, clock, 2 references, command + state per PID)
        self.per_cycle = 4 + 2 * len(self.pids)

    def start_recorder(self) -> None:
        """``record``: the recorder node composed into this process (rosbag2's recorder as
        a component), its parameters from the ``recorder`` section as for the standalone
        one; the hot-path topics go from the publication queue to its bag writer in memory
        (and are still published on DDS), every other topic through its DDS taps."""
        from exo_ros.nodes.recorder import Recorder

        # the bag encoder in a child process (exo_ros.bag.process): on a thread of this
        # process it shared the interpreter lock with the cycle (0.5-5 ms waits at 1 kHz)
        rec = Recorder(writer_process=True)
        self.recorder = rec
        if self.plant.mode == "realtime":
            # a graph query costs 0.1-1 ms, run in the slack of a cycle: new topics are
            # looked for every REALTIME_DISCOVERY_S instead of every discovery_period_s
            rec.discovery_period = max(rec.discovery_period, REALTIME_DISCOVERY_S)
        self.queue.bag = rec.out.queue
        for p in self.hot_publishers:
            p.record = rec.add_memory_topic(p.topic_name)
            p.refresh()
        rec.discover()
        self.get_logger().info(f"recording in this process to {rec.bag_dir}")

    def service_recorder(self) -> None:
        """The in-host recorder's periodic work (executor passes): new topics, DDS taps."""
        rec = self.recorder
        if rec is not None:
            rec.maybe_discover()
            rec.drain()
            if rec.out.error is not None:
                raise RuntimeError(f"bag writer failed: {rec.out.error!r}")

    def finish_recording(self, executor) -> None:
        """Take what DDS still holds for the recorder (until 0.3 s quiet, at most 1 s: the
        final diagnostics), then finish the bag (summary, ``metadata.yaml``)."""
        rec = self.recorder
        if rec is None:
            return
        self.recorder = None
        from exo_ros.bag import stopping
        from exo_ros.nodes.recorder import _BagFinisher

        try:
            t0 = time.monotonic()
            quiet_until = t0 + stopping.QUIET_S
            while self.context.ok() and time.monotonic() < min(quiet_until, t0 + stopping.DRAIN_S):
                executor.spin_until_future_complete(self.done, timeout_sec=0.02)
                if rec.drain():
                    quiet_until = time.monotonic() + stopping.QUIET_S
        except Exception:  # stopping (context shut down): finish the bag; re-raised otherwise
            if self.context.ok():
                raise
        finally:
            for p in self.hot_publishers:  # the in-memory topics' counts, for its summary
                if p.record is not None:
                    rec.received[p.topic_name] = self.queue.recorded[p.record[0]]
            _BagFinisher(rec).finish("the control host")
            try:
                rec.stop_subscriptions()
                rec.destroy_node()
            except Exception:  # noqa: BLE001 - the bag is finished
                pass

    def check_same(self, node: ExoNode, name: str) -> None:
        """A hosted node must run the plant's robot at the plant's rate (ConfigError)."""
        for attr in ("robot", "rate_hz"):
            mine, plant = getattr(node, attr), getattr(self.plant, attr)
            if mine != plant:
                raise ConfigError(
                    f"{name}.{attr}", f"= {mine!r} differs from plant_sim.{attr} = {plant!r}"
                )

    def destroy_inner(self) -> None:
        for node in self.inner:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort
                pass
        self.inner = []

    # -- the control path -----------------------------------------------------------------
    def controller_estop(self, why: str) -> None:
        """A hosted controller requests the e-stop: the supervisor's, at once (the
        distributed graph calls ``/exo/estop`` for this)."""
        self.supervisor.estop(f"controller: {why}")

    def cycle(self) -> bool:
        """One control cycle (read, reference, clamp, PID, safety filter, write).

        Returns False when the run is over (duration reached, or the trajectory failed).
        """
        plant = self.plant
        state = plant.safety.machine.state
        if state is not self.followed:  # the controllers follow the supervisor's mode
            self.followed = state
            for _, pid in self.pids:
                pid.modes.follow(state)
        t_ns, ys = plant.publish_state()  # 1. read the hardware
        r = self.traj.host_reference(t_ns, ys)  # 2. sample the reference (and publish it)
        if r is None:  # the trajectory could not start (it logged why)
            self.finish(self.traj.exit_code if self.traj.exit_code else EXIT_CONFIG)
            return False
        u = self.u
        now = time.monotonic()
        for i, pid in self.pids:  # 3. clamp the reference, 4. the PID update
            u[i] = pid.host_step(t_ns, ys[i], r[i], now)
        plant.advance(u)  # 5. safety filter, 6. write to the hardware (u is copied)
        self.cycles += 1
        if plant.n_steps and plant.k >= plant.n_steps:
            plant.end_run()
            return False
        return True

    def warm_up(self) -> None:
        """Run each PID kernel once before the first cycle (numba loads or compiles it on
        the first call: on the clock that would be a stall of the first cycles). The
        controller is reset at its first real step, so this leaves no trace. Publish every
        node's diagnostics (their first status can take milliseconds: a PID's stability
        check) and measure what the next ones cost."""
        for _, pid in self.pids:
            pid.ctrl.step_values(0.0, 0.0)
            pid.ctrl.reset(0.0)
        self.diagnostics.prime()

    def decimate(self) -> None:
        """Publications of the next cycle on or off (``publish_every``)."""
        if self.publish_every > 1:
            self.queue.enabled = self.plant.k % self.publish_every == 0

    # -- running --------------------------------------------------------------------------
    def spin(self, executor) -> None:
        """Add the hosted nodes to the executor, then run the lockstep or real-time loop."""
        for node in self.inner:
            warn_unknown_parameters(node, sys.argv, [n for n in self.inner if n is not node])
            executor.add_node(node)
        if self.recorder is not None:
            executor.add_node(self.recorder)
        try:
            if not self.wait_for_subscribers(executor):
                return
            if self.recorder is not None:  # its DDS taps matched before the first cycle
                self.spin_until(executor, time.monotonic_ns() + 200_000_000)
                self.service_recorder()
            if self.plant.mode == "lockstep":
                self.lockstep_loop(executor)
            else:
                self.realtime_loop(executor)
        finally:
            self.flush()
            self.finish_recording(executor)
        if self.plant.done.done() and not self.done.done():
            self.finish(self.plant.exit_code)

    def running(self) -> bool:
        return super().running() and not self.plant.done.done()

    def refresh_counts(self) -> None:
        """Re-read the matched subscriptions of every hot-path publisher; take a bounded
        batch (``FOREIGN_POLL`` per topic) of the foreign-command watch."""
        for p in self.hot_publishers:
            p.refresh()
        for port in self.foreign_ports:
            port.poll(FOREIGN_POLL)

    def poll_inputs(self, limit: int = 0) -> int:
        """The foreign-command watch is the host's only input: at most ``FOREIGN_POLL``
        per topic at a time (before each diagnostics message too), never a whole history
        in one pass of the real-time loop's slack."""
        return super().poll_inputs(min(limit or FOREIGN_POLL, FOREIGN_POLL))

    def waited_publishers(self) -> list[QueuedPublisher]:
        """The hot-path publishers ``wait_subscribers`` applies to (``wait_topics``)."""
        hot = {p.topic_name: p for p in self.hot_publishers}
        unknown = [t for t in self.wait_topics if t not in hot]
        if unknown:
            raise ConfigError("wait_topics", f"= {unknown}: not hot-path topics of this host "
                              f"({', '.join(sorted(hot))})")
        return [hot[t] for t in self.wait_topics] if self.wait_topics else list(hot.values())

    def wait_for_subscribers(self, executor) -> bool:
        """``wait_subscribers``: wait until every hot-path publisher is matched that often."""
        if self.wait_subscribers <= 0 or not self.publish:
            return True
        waited = self.waited_publishers()
        last_log = 0.0
        while self.running():
            short = [
                p.topic_name for p in waited if p.refresh() < self.wait_subscribers
            ]
            if not short:
                return True
            now = time.monotonic()
            if now - last_log >= self.plant.wait_log_period:
                last_log = now
                self.get_logger().info(
                    f"waiting for {self.wait_subscribers} subscriber(s) on: " + ", ".join(short)
                )
            self.diagnostics.run_due(time.monotonic_ns())
            self.spin_until(executor, time.monotonic_ns() + 50_000_000)
        return False

    def lockstep_loop(self, executor) -> None:
        """Cycle as fast as possible; publish after each cycle; serve the services and
        timers, and check for a stop (``running``: a few µs of rclpy locks), every
        ``spin_period_us`` of wall time."""
        queue = self.queue
        period = self.spin_period_ns
        clock = time.monotonic_ns
        next_spin = clock() + period
        ring, w = self.cycle_ns, CYCLE_WINDOW
        cycle = self.cycle
        self.warm_up()
        self.refresh_counts()
        if not self.running():
            return
        while True:
            if self.publish_every > 1:
                self.decimate()
            t0 = clock()
            more = cycle()
            t1 = clock()
            ring[self.cycles % w] = t1 - t0
            if queue.items:
                queue.drain()
            if not more:
                break
            if t1 >= next_spin:
                executor.spin_until_future_complete(self.done, timeout_sec=0.0)
                if not self.running():
                    break
                self.refresh_counts()
                self.service_recorder()
                self.diagnostics.run_due(clock())
                next_spin = clock() + period

    def realtime_loop(self, executor) -> None:
        """Cycle on a monotonic clock; publish and serve callbacks in the slack."""
        plant = self.plant
        if plant.sched_priority > 0:  # the DDS threads below the loop: here they only
            # receive foreign commands (issue #17: a flood held the loop's core)
            plant.set_fifo_priority(plant.sched_priority, max(plant.sched_priority - 10, 1))
        if self.recorder is not None:
            # the in-host recorder's bag-sender thread runs Python too: a thread waiting for
            # the GIL gets it after the switch interval (default 5 ms, five periods at
            # 1 kHz); 0.1 ms bounds what the writer can delay a cycle by
            sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
        if not self.spin_until(executor, time.monotonic_ns() + 200_000_000):
            return
        hw, last_log = plant.hw, 0.0
        while getattr(hw, "last_rx", 0.0) is None:  # a driver: its first state first
            if time.monotonic() - last_log >= plant.wait_log_period:
                last_log = time.monotonic()
                self.get_logger().info(f"waiting for the driver's state on {hw.state_topic}")
            if not self.spin_until(executor, time.monotonic_ns() + 20_000_000):
                return
        self.warm_up()
        clock = time.monotonic_ns
        dt_ns = plant.dt_ns
        margin = self.margin_ns
        wall = np.zeros(plant.n_steps or 600 * int(plant.rate_hz), dtype=np.int64)
        plant._wall = wall
        n_cap = len(wall)
        queue = self.queue
        ring, w = self.cycle_ns, CYCLE_WINDOW
        cycle = self.cycle
        plant._t0_ns = time.time_ns()
        self.get_logger().info("real time: started")
        start = clock()
        prev_now = start
        i = 0
        last_spin = next_refresh = start
        self.refresh_counts()
        missed, err_max = plant.missed, plant.err_max_ns
        diagnostics = self.diagnostics
        try:
            while True:
                deadline = start + i * dt_ns
                # the slack: publications first, then callbacks (services, parameters,
                # timers) and the stop check. Late (no slack): still this cycle's
                # publications, and one executor pass every LATE_SPIN_NS, so that
                # /exo/estop and the parameter services are served.
                t = clock()
                if queue.items:
                    if t < deadline - margin:
                        queue.drain(deadline - margin)
                    else:
                        queue.drain_n(self.per_cycle)
                t = clock()
                left = deadline - margin - t
                if left > 50_000:
                    # the housekeeping (subscription counts, the in-host recorder's taps:
                    # ~0.1 ms) first, when the slack holds it: after the pass it would
                    # eat into the margin and delay the cycle
                    if t >= next_refresh and (
                        left > HOUSEKEEPING_NS or t - next_refresh > 10 * LATE_SPIN_NS
                    ):  # (a loop whose slack never holds it: overdue after 50 ms)
                        self.refresh_counts()
                        self.service_recorder()
                        next_refresh = t + LATE_SPIN_NS
                        t = clock()
                        left = deadline - margin - t
                    # one node's diagnostics, if the slack holds it: its cost is measured,
                    # so it may use the margin too (kept for the executor's overruns)
                    if diagnostics.run(t, left + margin - DIAGNOSTICS_GUARD_NS):
                        t = clock()
                        left = deadline - margin - t
                    if left > 50_000:
                        executor.spin_until_future_complete(
                            self.done, timeout_sec=left * 1e-9
                        )
                        if not self.running():
                            break
                    last_spin = t
                elif t - last_spin > LATE_SPIN_NS:
                    executor.spin_until_future_complete(self.done, timeout_sec=0.0)
                    last_spin = t
                    if not self.running():
                        break
                    if t >= next_refresh:
                        self.refresh_counts()
                        self.service_recorder()
                        next_refresh = t + LATE_SPIN_NS
                    diagnostics.run(t, 0)  # only an overdue one
                while clock() < deadline:
                    pass
                now = clock()
                if now - deadline > dt_ns:
                    missed += 1
                    plant.missed = missed
                if i > 0:
                    e = now - prev_now - dt_ns
                    if e < 0:
                        e = -e
                    if e > err_max:
                        err_max = plant.err_max_ns = e
                if self.publish_every > 1:
                    self.decimate()
                more = cycle()
                ring[self.cycles % w] = clock() - now
                if i < n_cap:
                    wall[i] = now - start
                prev_now = now
                i += 1
                if not more:
                    break
        finally:
            plant.missed, plant.err_max_ns = missed, err_max
        if plant.done.done():
            plant.log_info(plant.realtime_summary())

    def flush(self, timeout_s: float = 5.0) -> None:
        """Publish what is queued and wait (bounded) until reliable readers acknowledged it:
        a writer that goes away takes unacknowledged samples with it."""
        if not self.context.ok():
            return
        try:
            self.queue.drain()
            wait_all_acked([p.pub for p in self.hot_publishers], timeout_s)
        except Exception:  # stopping (context shut down by a signal): re-raised otherwise
            if self.context.ok():
                raise

    # -- foreign commands (issue #17) -----------------------------------------------------
    def watch_foreign_commands(self) -> None:
        """Subscribe to every ``/exo/<joint>/command``: a message there from another
        process is *foreign*: counted per message (``input.<topic>.dropped``, reason
        ``foreign``) and ignored; the host's commands come in memory and are never read
        back. The host's own publications are told apart by the writer's GUID prefix (one
        DDS participant per process): they are counted as ``own`` only.

        The subscriptions belong to a node of their own (``<host>_foreign_watch``, same
        process and participant) that no executor serves: a flood costs no callback per
        message; the loops take ``FOREIGN_POLL`` per topic per housekeeping pass
        (:meth:`refresh_counts`), and the count stays exact from the sequence numbers."""
        from rclpy.node import Node

        self.foreign_node = Node(f"{self.get_name()}_foreign_watch", context=self.context,
                                 start_parameter_services=False)
        for _, pid in self.pids:
            topic = topics.command_topic(pid.joint)
            port = self.raw_subscription(
                JointState, topic, bytes, bytes, lambda m: m,
                lambda _m, _t=topic: self.refuse_foreign(_t),
                FOREIGN_QOS, max_bytes=sys.maxsize, ignore=self.is_own_writer,
                sub_node=self.foreign_node,
            )
            self.foreign_ports.append(port)
        self.own_prefix = self.participant_prefix()

    def participant_prefix(self) -> bytes | None:
        """The GUID prefix (first 12 bytes) of this process's DDS participant, from the
        host's own subscription endpoint and the hosted PID's command publisher."""
        if not self.pids:
            return None
        topic = topics.command_topic(self.pids[0][1].joint)
        watch = self.foreign_node.get_name()
        mine = {bytes(e.endpoint_gid)[:12] for e in self.get_subscriptions_info_by_topic(topic)
                if e.node_name == watch}
        pid_name = self.pids[0][1].get_name()
        theirs = {bytes(e.endpoint_gid)[:12] for e in self.get_publishers_info_by_topic(topic)
                  if e.node_name == pid_name}
        both = mine & theirs
        if len(both) != 1:
            self.get_logger().warning(
                f"cannot tell this process's DDS participant ({len(both)} candidates): "
                "the host's own commands are counted as foreign")
            return None
        return both.pop()

    def is_own_writer(self, gid: bytes | None) -> bool:
        """True for a writer of this process (the hosted PIDs' command publishers)."""
        prefix = getattr(self, "own_prefix", None)
        return gid is not None and prefix is not None and gid[:12] == prefix

    def refuse_foreign(self, topic: str) -> None:
        """A foreign command: never applied (raises the ``foreign`` drop)."""
        raise DroppedMessage(topic, FOREIGN_VERDICT)

    # -- diagnostics ----------------------------------------------------------------------
    def cached_foreign_publishers(self) -> dict[str, int]:
        """:meth:`foreign_command_publishers`, re-counted every
        :data:`FOREIGN_RECOUNT_S` at most: a graph query per command topic costs 0.1-0.2
        ms, too much for the slack of every status (the foreign *commands* are counted per
        message, in ``input.<topic>.*``, whatever this count says)."""
        now = time.monotonic()
        if now >= self._foreign_next:
            self._foreign = self.foreign_command_publishers()
            self._foreign_next = now + FOREIGN_RECOUNT_S
        return self._foreign

    def foreign_command_publishers(self) -> dict[str, int]:
        """Publishers on ``/exo/<joint>/command`` other than the host's own (issue #17):
        their commands are ignored (the host's come in memory, it has no subscription)."""
        out = {}
        for _, pid in self.pids:
            topic = topics.command_topic(pid.joint)
            n = self.count_publishers(topic) - 1
            if n > 0:
                out[topic] = n
        return out

    def make_status(self):
        """Diagnostics: cycles, cycle time, publication queue, foreign publishers."""
        n = min(self.cycles, CYCLE_WINDOW)
        ct = self.cycle_ns[:n] * 1e-6 if n else np.zeros(1)
        ct_p50, ct_p99 = percentiles(ct, (50, 99))
        values: dict[str, object] = {
            "mode": self.plant.mode,
            "nodes": ", ".join(node.get_name() for node in self.inner),
            "cycles": self.cycles,
            "cycle_time_p50_ms": f"{float(ct_p50):.4f}",
            "cycle_time_p99_ms": f"{float(ct_p99):.4f}",
            "cycle_time_max_ms": f"{float(ct.max()):.4f}",
            "publish": self.publish,
            "publish_every": self.publish_every,
            "queue_depth": len(self.queue.items),
            "queue_depth_max": self.queue.max_depth,
            "publications_sent": self.queue.sent,
            "publications_dropped": self.queue.dropped,
            "record": self.record,
        }
        if self.record:
            values["messages_recorded_in_memory"] = sum(self.queue.recorded.values())
        # statuses published without the slack for them (a possibly late cycle each)
        values["diagnostics_overdue"] = self.diagnostics.overdue()
        level, msg = convert.LEVEL_OK, "running" if self.cycles else "starting"
        foreign = self.cached_foreign_publishers()
        foreign_msgs = sum(p.dropped + p.lost for p in self.foreign_ports)
        values["foreign_commands"] = foreign_msgs  # per message: input.<topic>.* has them
        if foreign_msgs:
            level = convert.LEVEL_WARN
            msg = f"{foreign_msgs} foreign command(s) on the command topics (ignored)"
        if foreign:
            values["foreign_command_publishers"] = ", ".join(
                f"{t} ({n})" for t, n in foreign.items()
            )
            level = convert.LEVEL_WARN
            msg = "foreign publishers on the command topics (ignored): " + ", ".join(foreign)
        if self.queue.dropped:
            level = convert.LEVEL_WARN
            msg = f"{self.queue.dropped} publications dropped (queue full)"
        values["publications_failed"] = self.queue.failed
        if self.queue.failed:
            level = convert.LEVEL_WARN
            msg = (f"{self.queue.failed} publications refused by the middleware (first: "
                   f"{self.queue.first_failure})")
        return [self.status(level, msg, values)]

    def on_forced_exit(self) -> None:
        """A forced exit: the in-host recorder's bag is finished first."""
        rec = self.recorder
        if rec is not None:
            try:
                rec.out.detach()  # the child finishes the bag when its pipe ends
            except Exception:  # noqa: BLE001 - exiting anyway
                pass
        for node in self.inner:
            node.on_forced_exit()

    def on_shutdown(self) -> None:
        for node in self.inner:
            try:
                node.on_shutdown()
            except Exception as exc:  # noqa: BLE001 - the others still shut down
                print(f"[control_host] {node.get_name()}: {exc}", file=sys.stderr, flush=True)
        self.destroy_inner()
        node, self.foreign_node = self.foreign_node, None
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at exit
                pass


__all__ = ["ControlHostNode", "PublicationQueue", "QueuedPublisher"]
