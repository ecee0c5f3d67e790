"""The ``recorder`` node: every topic of the graph to a rosbag2-compatible MCAP bag.

- Subscribes to every topic, also those that appear later (the graph is polled every
  ``discovery_period_s``, 0.05 s; rclpy has no graph-change callback), with ``raw=True``:
  the CDR bytes are stored as received.
- A publisher that appears after the recorder: what it sends before the recorder's reader
  is matched is lost if it is volatile (DDS delivers to matched readers only): up to
  ``discovery_period_s`` plus the DDS match time (tens of ms; more under load). A
  transient-local publisher is recorded from its first message that its history still
  holds (the recorder then subscribes transient-local; tests/test_recorder_late_publisher.py).
- The requested QoS follows the publishers' offered QoS (``get_publishers_info_by_topic``),
  as rosbag2 does: reliable if every publisher is reliable, transient-local if every
  publisher is; the history depth is ``max(offered depth, queue_depth)``.
- Taking is polled, not event-driven: the subscriptions live on a helper node
  (``recorder_taps``) that no executor spins, and the main loop takes every waiting message
  of every subscription (``take_message``) every ``drain_period_s`` (2 ms). In rclpy an
  executor callback costs tens of µs per message (the wait set is rebuilt each time); a
  direct take costs a few µs, and messages wait in the DDS reader history meanwhile
  (depth >= ``queue_depth``). Taking only appends ``(topic, time, bytes)`` to a queue; a
  writer thread (:class:`exo_ros.bag.threaded.QueuedBagWriter`) writes the MCAP file.
  Composed into the control host (``record:=true``) the encoder runs in a child process
  instead (:class:`exo_ros.bag.process.ProcessBagWriter`): the host's real-time cycle
  then shares its interpreter lock with nothing but a pipe sender. The node itself is
  spun by an executor thread (parameter services).
- Time: with sim time (``time_source`` ``sim``, or ``auto`` with ``use_sim_time``, the
  graph's ``mode`` = ``lockstep``, or a ``/clock`` publisher at start) the log time is
  the sim time: the header stamp for messages that begin with a ``std_msgs/Header``, the
  clock value for ``/clock``, the last received ``/clock`` for the others. Two identical
  lockstep runs therefore give the same stamped message streams. A header stamp more than
  1 s away from the last ``/clock`` (a node stamping with the wall clock, e.g.
  ``/diagnostics``) is replaced by that clock value. Otherwise the log time is the DDS
  receive time and the publish time the source timestamp (as rosbag2 records them).
- SIGINT: takes what DDS still holds (until 0.3 s quiet, at most 1 s), drains the queue,
  finishes the file (summary, statistics) and ``metadata.yaml`` (by 2 s after the signal
  plus the time to write what is queued), then exits at most 1 s later whatever rclpy or
  DDS do (:mod:`exo_ros.bag.stopping`, with measured figures).
  A SIGTERM or a second SIGINT finishes the file at once. The signal handler takes no lock
  (:class:`StopSignals`). After SIGKILL every closed chunk is on disk; ``exo-bag reindex``
  rebuilds the summary and ``metadata.yaml``.

Parameters: ``output_dir`` (``bags``), ``bag_name`` (default ``exo_<YYYYmmdd_HHMMSS>``),
``split_size_mb``, ``split_duration_s`` (0 = no split), ``chunk_size_kb`` (1024),
``chunk_interval_s`` (1.0, longest time a chunk stays open), ``queue_depth`` (10000),
``discovery_period_s`` (0.05), ``drain_period_s`` (0.002), ``time_source``
(auto|sim|wall), ``topics`` (only these; empty = all), ``exclude_topics``,
``max_duration_s`` (0 = until stopped).

Derived channels: every ``/joint_states`` message is followed in the bag by its ``/tf``
(``tf2_msgs/msg/TFMessage`` from the URDF's forward kinematics, the joint state's stamp),
and the first one by ``/tf_static`` (:mod:`exo_ros.bag.tf`); not when ``exclude_topics``
names ``/tf``, or ``topics`` is set without it.
"""
# About 630 lines, over the project's 600: one node whose parts share its subscription and
# writer state (discovery, taps, the control host's in-memory topics, the bounded stop); the
# bag format itself is in exo_ros.bag. (A comment, not the docstring: --help prints that.)


from __future__ import annotations

import importlib
import os
import select
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from exo_msgs_py import topics
from exo_ros.bag import stopping
from exo_ros.bag.process import ProcessBagWriter
from exo_ros.bag.schema import schema_text
from exo_ros.bag.tf import TfBagWriter
from exo_ros.bag.threaded import QueuedBagWriter
from exo_ros.bag.writer import BagWriteError, BagWriter, qos_profiles_yaml

CLOCK_TOPIC = "/clock"
#: A header stamp further than this from the last ``/clock`` is not taken as the sim time.
STAMP_TOLERANCE_NS = 1_000_000_000
_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def default_bag_name(now: datetime | None = None) -> str:
    """Return ``exo_YYYYmmdd_HHMMSS`` for ``now`` (default: the current local time)."""
    return (now or datetime.now()).strftime("exo_%Y%m%d_%H%M%S")


def unique_bag_dir(output_dir: Path, name: str) -> Path:
    """Return ``output_dir/name``, or ``name_<i>`` if that exists already."""
    path = output_dir / name
    i = 1
    while path.exists():
        path = output_dir / f"{name}_{i}"
        i += 1
    return path


def cdr_stamp_ns(data: bytes) -> int | None:
    """Read a ``builtin_interfaces/Time`` at the start of a CDR payload, in ns.

    Parameters
    ----------
    data : bytes
        CDR message whose first field is a Time (``Clock``) or a Header (stamp first).

    Returns
    -------
    int or None
        ``sec * 1e9 + nanosec``; None if the payload is too short.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def starts_with_header(type_name: str) -> bool:
    """True if the first field of ``type_name`` is a ``std_msgs/Header``."""
    try:
        text = schema_text(type_name)
    except LookupError:
        return False
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            return line.split()[0] in ("std_msgs/Header", "Header")
    return False


def import_msg_type(type_name: str) -> type:
    """Import the Python class of ``pkg/msg/Type``.

    Raises
    ------
    ImportError
        If the package is not installed.
    """
    pkg, _, name = type_name.partition("/msg/")
    if not name:
        raise ImportError(f"{type_name} is not a message type")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def request_qos(offered: Sequence[QoSProfile], queue_depth: int) -> QoSProfile:
    """QoS to subscribe with, adapted to the publishers' offers as rosbag2 does.

    Parameters
    ----------
    offered : sequence of QoSProfile
        The publishers' offered profiles.
    queue_depth : int
        Minimum history depth.

    Returns
    -------
    QoSProfile
    """
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    transient = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    depth = max([queue_depth] + [int(q.depth) for q in offered])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def _never_called(_msg: bytes) -> None:
    """Callback of the tap subscriptions; no executor spins them (see ``drain``)."""


def _type_hash_str(info: Any) -> str:
    h = getattr(info, "topic_type_hash", None)
    version = getattr(h, "version", -1)
    value = getattr(h, "value", b"")
    if version == 1 and value:
        return "RIHS01_" + bytes(value).hex()
    return ""


class Recorder(Node):
    """Record every topic to a bag (see the module docstring)."""

    def __init__(self, *, writer_process: bool = False, **kw: Any) -> None:
        super().__init__("recorder", **kw)
        p = self._param
        out_dir = Path(p("output_dir", "bags"))
        name = p("bag_name", "") or default_bag_name()
        self.queue_depth = int(p("queue_depth", 10000))
        self.discovery_period = float(p("discovery_period_s", 0.05))
        self.only = set(p("topics", [""]) or []) - {""}
        self.exclude = set(p("exclude_topics", [""]) or []) - {""}
        self.max_duration = float(p("max_duration_s", 0.0))
        self.drain_period = float(p("drain_period_s", 0.002))
        time_source = p("time_source", "auto")
        if time_source not in ("auto", "sim", "wall"):
            raise ValueError(f"time_source = {time_source!r} is not one of auto, sim, wall")
        split_mb = float(p("split_size_mb", 0.0))
        split_s = float(p("split_duration_s", 0.0))
        self.bag_dir = unique_bag_dir(out_dir, name)
        settings = {
            "chunk_size": int(p("chunk_size_kb", 1024)) * 1024,
            "chunk_interval": float(p("chunk_interval_s", 1.0)),
            "split_size": int(split_mb * 1e6) if split_mb > 0 else None,
            "split_duration": split_s if split_s > 0 else None,
            "custom_data": {"recorder": "exo_ros.nodes.recorder"},
        }
        derive_tf = topics.TF not in self.exclude and (not self.only or topics.TF in self.only)
        self.out: QueuedBagWriter | ProcessBagWriter
        if writer_process:  # the encoder in a child process (exo_ros.bag.process)
            self.out = ProcessBagWriter(
                {"bag_dir": str(self.bag_dir), "derive_tf": derive_tf, **settings}
            )
        else:  # the encoder on a thread of this process; + the derived /tf
            writer = BagWriter(self.bag_dir, **settings)
            self.out = QueuedBagWriter(TfBagWriter(writer, enabled=derive_tf))
        graph_mode = p("mode", "")  # the launcher's global ``mode`` (lockstep|realtime)
        self.sim_time = time_source == "sim" or (
            time_source == "auto"
            and (
                self.get_parameter("use_sim_time").value
                or graph_mode == "lockstep"
                or self._clock_published()
            )
        )
        self._sim_ns = 0
        self.subs: dict[str, Any] = {}
        self.taps: list[tuple[str, int, Any, Callable[[bytes, dict], tuple[int, int]]]] = []
        # its own name, not subject to the process's global remappings: with
        # ``-r __node:=recorder`` it would otherwise be renamed "recorder" too
        self.taps_node = rclpy.create_node(f"{self.get_name()}_taps", context=self.context,
                                           namespace=self.get_namespace(),
                                           use_global_arguments=False,
                                           start_parameter_services=False)
        self.received: dict[str, int] = {}
        #: topics whose messages the process hands over itself (the control host's
        #: publication queue), not taken from DDS: topic -> (topic id, stamper)
        self.memory_topics: dict[str, tuple[int, Callable] | None] = {}
        self._warned: set[str] = set()
        self.started = time.monotonic()
        self._next_discovery = 0.0
        self.get_logger().info(
            f"recording to {self.bag_dir} ({'sim' if self.sim_time else 'wall'} time)"
        )

    def _param(self, name: str, default: Any) -> Any:
        return self.declare_parameter(name, default).value

    def _clock_published(self) -> bool:
        return bool(self.get_publishers_info_by_topic(CLOCK_TOPIC))

    # -- discovery ------------------------------------------------------------------------
    def discover(self) -> None:
        """Subscribe to every topic (with a publisher) not yet subscribed."""
        for topic, types in self.get_topic_names_and_types():
            if (
                topic in self.subs
                or topic in self.exclude
                or (self.only and topic not in self.only)
            ):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # wait for a publisher, so the QoS can follow its offer
            self._subscribe(topic, types, infos)

    def _subscribe(self, topic: str, types: Sequence[str], infos: Sequence[Any]) -> None:
        type_name = types[0]
        if len(types) > 1 and topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warning(f"{topic} has several types {types}; recording {type_name}")
        try:
            msg_type = import_msg_type(type_name)
        except (ImportError, AttributeError):
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().warning(f"{topic}: type {type_name} not installed, skipped")
            return
        offered = [i.qos_profile for i in infos]
        topic_id = self.out.add_topic(
            topic, type_name, qos_profiles_yaml(offered), _type_hash_str(infos[0])
        )
        self.received[topic] = 0
        if topic in self.memory_topics:  # handed over in memory (add_memory_topic)
            self.subs[topic] = None
            self.memory_topics[topic] = (topic_id, self._stamper(topic, type_name))
            return
        sub = self.taps_node.create_subscription(
            msg_type, topic, _never_called, request_qos(offered, self.queue_depth), raw=True
        )
        self.subs[topic] = sub
        tap = (topic, topic_id, sub, self._stamper(topic, type_name))
        if topic == CLOCK_TOPIC:
            self.taps.insert(0, tap)  # drained first: the others see the newest sim time
        else:
            self.taps.append(tap)

    def add_memory_topic(
        self, topic: str
    ) -> tuple[int, Callable[[bytes, dict], tuple[int, int]]] | None:
        """Record ``topic`` from messages this process hands over (:meth:`put_memory`)
        instead of a DDS subscription: registered as :meth:`discover` registers a topic
        (type, offered QoS and type hash of its publishers in the graph), stamped by the
        same :meth:`_stamper`. Returns ``(topic id, stamper)``.

        Raises
        ------
        ValueError
            If the topic has no publisher (nothing to take the type and QoS from).
        """
        self.memory_topics[topic] = None
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            raise ValueError(f"{topic}: no publisher to record from")
        self._subscribe(topic, [infos[0].topic_type], infos)
        reg = self.memory_topics[topic]
        if reg is None:
            raise ValueError(f"{topic}: type {infos[0].topic_type} not installed")
        return reg

    def _stamper(self, topic: str, type_name: str) -> Callable[[bytes, dict], tuple[int, int]]:
        """Return ``f(data, info) -> (log_time, publish_time)`` for one topic."""
        if not self.sim_time:
            return lambda data, info: (info["received_timestamp"], info["source_timestamp"])
        if topic == CLOCK_TOPIC:

            def clock(data: bytes, info: dict) -> tuple[int, int]:
                t = cdr_stamp_ns(data)
                if t is None:
                    t = self._sim_ns
                self._sim_ns = t
                return t, t

            return clock
        if starts_with_header(type_name):

            def stamped(data: bytes, info: dict) -> tuple[int, int]:
                t = cdr_stamp_ns(data)
                if t is None or abs(t - self._sim_ns) > STAMP_TOLERANCE_NS:
                    t = self._sim_ns  # not a sim-time stamp (e.g. wall-clock diagnostics)
                return t, t

            return stamped
        return lambda data, info: (self._sim_ns, self._sim_ns)

    def drain(self) -> int:
        """Take every message waiting on every subscription; return how many."""
        put = self.out.queue.append
        total = 0
        for topic, topic_id, sub, stamp in self.taps:
            handle, msg_type = sub.handle, sub.msg_type
            n = 0
            while True:
                with handle:
                    taken = handle.take_message(msg_type, True)
                if taken is None:
                    break
                data, info = taken
                log_time, pub_time = stamp(data, info)
                put((topic_id, log_time, data, pub_time))
                n += 1
            if n:
                self.received[topic] += n
                total += n
        return total

    def maybe_discover(self) -> None:
        """Run :meth:`discover` if ``discovery_period_s`` has passed since the last run."""
        now = time.monotonic()
        if now >= self._next_discovery:
            self._next_discovery = now + self.discovery_period
            self.discover()

    def stop_subscriptions(self) -> None:
        """Destroy the tap subscriptions and their node."""
        self.taps.clear()
        for sub in self.subs.values():
            if sub is not None:
                self.taps_node.destroy_subscription(sub)
        self.subs.clear()
        self.taps_node.destroy_node()

    def expired(self) -> bool:
        """True once ``max_duration_s`` (wall time) has passed, if set."""
        return self.max_duration > 0 and time.monotonic() - self.started >= self.max_duration


def _spin(executor: Any, node: Recorder) -> None:
    """Spin the node (parameter services) until the executor shuts down."""
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except Exception as exc:  # noqa: BLE001 - recording goes on without the services
        node.get_logger().error(f"executor stopped: {exc!r}")


#: After a SIGTERM or a second signal, the main thread has this long to finish the bag
#: before the stop guard does it, s.
HURRY_GRACE_S = 0.2


class StopSignals:
    """SIGINT/SIGTERM without a lock in the handler: a list append and a self-pipe.

    The handler only appends the signal number to :attr:`received` (atomic under the GIL,
    no lock) and Python's C-level handler writes a byte to the wake-up pipe
    (``signal.set_wakeup_fd``), which wakes a ``select`` in the main loop or in the stop
    guard thread, even while the main thread is blocked in C (rclpy, DDS).
    A handler that takes a lock (``threading.Event.set``) can deadlock against the very
    thread it interrupts, when that thread is inside ``Event.wait`` holding the same lock.
    """

    def __init__(self) -> None:
        self.received: list[int] = []
        self.bytes: list[int] = []  # wake-up bytes read (signal numbers)
        self.read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.read_fd, False)
        os.set_blocking(self.write_fd, False)
        self._old_fd = signal.set_wakeup_fd(self.write_fd, warn_on_full_buffer=False)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._on_signal)

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.received.append(signum)

    def _seen(self) -> list[int]:
        """Signals seen so far: by the Python handler, or as wake-up bytes (the C handler
        writes one byte, the signal number, per signal, even while the main thread is
        blocked in C and the Python handler cannot run yet)."""
        return self.received if len(self.received) >= len(self.bytes) else self.bytes

    @property
    def stopping(self) -> bool:
        """A stop signal has arrived."""
        return bool(self.received) or bool(self.bytes)

    @property
    def hurry(self) -> bool:
        """Finish at once: a SIGTERM, or a second signal."""
        seen = self._seen()
        return len(seen) > 1 or signal.SIGTERM in self.received or signal.SIGTERM in self.bytes

    def wait(self, timeout: float) -> None:
        """Sleep up to ``timeout`` s or until a signal arrives (wake-up byte)."""
        try:
            ready, _, _ = select.select([self.read_fd], [], [], max(0.0, timeout))
        except InterruptedError:
            return
        if ready:
            try:
                self.bytes.extend(os.read(self.read_fd, 512))
            except BlockingIOError:
                pass


def summary_line(bag: Path, taken: dict[str, int], derived: dict[str, int]) -> str:
    """The recorder's closing line: what it took per topic, the derived messages it wrote
    (``/tf``, ``/tf_static``: :class:`exo_ros.bag.tf.TfBagWriter`), and their sum, which is
    what the bag holds (its ``metadata.yaml`` ``message_count``).

    ``bag B: took N messages on T topics (/a 10, /b 3); wrote derived /tf 10, /tf_static 1;
    the bag holds M messages``.
    """
    n_taken = sum(taken.values())
    per_topic = ", ".join(f"{t} {n}" for t, n in sorted(taken.items()))
    wrote = ", ".join(f"{t} {n}" for t, n in derived.items() if n) or "none"
    return (f"bag {bag}: took {n_taken} messages on {len(taken)} topics ({per_topic}); "
            f"wrote derived {wrote}; the bag holds {n_taken + sum(derived.values())} messages")


class _BagFinisher:
    """Finish the bag once, from the main thread or from the stop guard."""

    def __init__(self, node: Recorder) -> None:
        self.node = node
        self.t_first: float | None = None  # monotonic time of the first stop signal
        self._lock = threading.Lock()  # taken by threads only, never by a signal handler
        self.started = False  # someone is finishing (or has finished) the bag
        self.done = False
        self.ok = False

    def finish(self, by: str) -> bool:
        self.started = True
        with self._lock:
            if self.done:
                return self.ok
            node = self.node
            try:
                bag = node.out.close()
                derived = node.out.derived()
                after = ("" if self.t_first is None
                         else f", {time.monotonic() - self.t_first:.3f} s after the stop signal")
                node.get_logger().info(
                    f"{summary_line(bag, node.received, derived)} (largest queue "
                    f"{node.out.max_queue}; finished by {by}{after})"
                )
                self.ok = True
            except Exception as exc:  # noqa: BLE001
                print(f"recorder: could not finish the bag: {exc!r}", file=sys.stderr,
                      flush=True)
            self.done = True  # only now: the guard may end the process once this is set
            return self.ok


def _stop_guard(signals: StopSignals, finisher: _BagFinisher, t_first: float,
                teardown_started: threading.Event, code: list[int]) -> None:
    """Bound the stop whatever rclpy or DDS do (see :mod:`exo_ros.bag.stopping`).

    - the bag is not finished :data:`~exo_ros.bag.stopping.FINISH_S` after the first
      signal, or :data:`HURRY_GRACE_S` after a SIGTERM / second signal (the main thread is
      stuck): finish it here and end the process;
    - the bag is finished and the teardown outlasts
      :data:`~exo_ros.bag.stopping.TEARDOWN_S`, or a signal arrives after the bag was
      finished: end the process (``os._exit``) with the recorder's exit status.
    """
    hurry_since = None
    teardown_deadline = None
    n_at_finish = None
    while True:
        signals.wait(0.05)
        now = time.monotonic()
        if signals.hurry and hurry_since is None:
            hurry_since = now
        if not finisher.done:
            late = now - t_first >= stopping.FINISH_S or (
                hurry_since is not None and now - hurry_since >= HURRY_GRACE_S)
            if late and not finisher.started:  # the main thread is stuck before finishing
                if not finisher.finish("the stop guard"):
                    code[0] = 1
                sys.stderr.flush()
                os._exit(code[0])
            continue
        if n_at_finish is None:
            n_at_finish = len(signals._seen())
        if teardown_started.is_set() and teardown_deadline is None:
            teardown_deadline = now + stopping.TEARDOWN_S
        # the bag is finished: the teardown (which ends the DDS participants cleanly) goes
        # on, bounded; a signal after the bag is finished ends the process at once
        again = len(signals._seen()) > n_at_finish
        if again or (teardown_deadline is not None and now >= teardown_deadline):
            sys.stderr.flush()
            os._exit(code[0] if finisher.ok else 1)


def _parse_cli(argv: Sequence[str]) -> None:
    """``recorder --help``: the module docstring (behaviour, parameters); no other option."""
    import argparse

    argparse.ArgumentParser(
        prog="recorder", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="ROS arguments go after --ros-args (e.g. -p output_dir:=bags -p topics:=[/a]).",
    ).parse_args(rclpy.utilities.remove_ros_args(list(argv))[1:])


def main(argv: list[str] | None = None, exit_process: bool = True) -> int:
    """Run the recorder until SIGINT/SIGTERM (or ``max_duration_s``); finish the bag.

    The stop is bounded (:mod:`exo_ros.bag.stopping`): the bag is finished ``FINISH_S``
    (2 s) after the first SIGINT plus the time to write what is queued, the process gone
    ``TEARDOWN_S`` (1 s) later; a SIGTERM or a second signal finishes the file at once.

    Parameters
    ----------
    argv : list of str, optional
        Command line (default ``sys.argv``).
    exit_process : bool
        End the process with ``os._exit`` once everything is finished (default; the
        console script), so that no destructor can delay the exit.

    Returns
    -------
    int
        0 on a clean stop, 2 on a bad parameter or an unwritable bag, 1 otherwise.
    """
    argv = sys.argv if argv is None else argv
    _parse_cli(argv)  # --help (and a usage error) before anything starts
    signals = StopSignals()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Recorder()
    except (ValueError, BagWriteError, OSError) as exc:
        print(f"recorder: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code = [0]
    finisher = _BagFinisher(node)
    teardown_started = threading.Event()
    spinner = threading.Thread(target=_spin, args=(executor, node), name="spin", daemon=True)
    spinner.start()
    try:
        while not signals.stopping and not node.expired():
            if node.out.error is not None:  # e.g. disk full: stop, finish what can be finished
                raise RuntimeError(f"bag writer failed: {node.out.error!r}")
            node.maybe_discover()
            if node.drain() == 0:
                signals.wait(node.drain_period)
        t_first = finisher.t_first = time.monotonic()
        if signals.stopping:
            what = "+".join(signal.Signals(n).name for n in signals._seen())
            node.get_logger().info(
                f"{what}: finishing the bag" + (" now" if signals.hurry else
                f" after taking what DDS still holds (until {stopping.QUIET_S:g} s quiet, "
                f"at most {stopping.DRAIN_S:g} s)"))
        threading.Thread(target=_stop_guard, name="stop-guard", daemon=True,
                         args=(signals, finisher, t_first, teardown_started, code)).start()
        # keep taking what DDS still holds for us until the topics are quiet (bounded)
        quiet_until = t_first + stopping.QUIET_S
        deadline = t_first + stopping.DRAIN_S
        while not signals.hurry and time.monotonic() < min(quiet_until, deadline):
            if node.drain():
                quiet_until = time.monotonic() + stopping.QUIET_S
            else:
                time.sleep(node.drain_period)
    except Exception as exc:  # noqa: BLE001 - the bag must still be finished
        node.get_logger().error(f"recorder failed: {exc!r}")
        code[0] = 1
    if not finisher.finish("the recorder"):
        code[0] = 1
    teardown_started.set()
    try:
        node.stop_subscriptions()
        executor.shutdown(timeout_sec=stopping.TEARDOWN_S)
        spinner.join(timeout=stopping.TEARDOWN_S)
        node.destroy_node()
    except Exception as exc:  # noqa: BLE001 - the bag is finished; report and exit
        print(f"recorder: teardown: {exc!r}", file=sys.stderr)
    rclpy.try_shutdown()
    if exit_process:
        # the bag is finished and the graph left: end here rather than in interpreter
        # finalisation (rclpy/DDS destructors), which has no bound
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code[0])
    return code[0]


if __name__ == "__main__":
    sys.exit(main())
