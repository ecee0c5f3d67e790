"""Shared helpers of the graph nodes: start-up, parameters, diagnostics, guarded callbacks.

Every node is a thin ``rclpy.node.Node`` over ``exo_sim`` code. :func:`run_node` is the
``main`` of every node: it parses ``--ros-args`` (``-p name:=value``, ``--params-file``),
builds the node, spins it with a fast executor and shuts down cleanly on SIGINT/SIGTERM
(rclpy's signal handlers shut the context down, which wakes the executor).

Exit codes: 0 normal end (or signal), 2 bad configuration (``ConfigError``, message on
stderr and in the log), 1 unexpected error, 128 + signal number when the stop was forced
(a second SIGINT/SIGTERM, or still stopping ``EXO_STOP_DEADLINE_S`` = 10 s after the first:
``exo_ros.nodes.force_exit``, after :meth:`ExoNode.on_forced_exit`).

About 690 lines, over the project's 600: the base class every node derives from (start-up,
parameters, diagnostics, guarded callbacks, input ports' wiring) and :func:`run_node` with its
signal handling; the pieces without ROS live in :mod:`exo_ros.nodes` and
:mod:`exo_ros.nodes.inputs`. A candidate for a split into parameters / diagnostics / run.
"""

from __future__ import annotations

import argparse
import difflib
import gc
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future

from exo_msgs_py import convert, fastdds, qos, topics
from exo_msgs_py.network import DISCOVERY_RANGE_VAR, apply_discovery_default
from exo_msgs_py.validation import DropCounters, counters_status, fault_status, verdict_of
from exo_ros.nodes import (
    STOP,
    install_stop_handlers,
    is_node_process,
    stop_signal_name,
)
from exo_sim.errors import ConfigError

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_CONFIG = 2

#: A message hook: returns the (possibly transformed) value to use, or None to drop the
#: message; raising ``ConfigError`` also drops it (counted and logged, throttled).
Validator = Callable[[Any], Any | None]


class ExoNode(Node):
    """Base class of the graph nodes.

    Adds: ``done`` (a Future the node completes to end :func:`run_node` with
    ``exit_code``), declared-parameter helpers, guarded subscriptions, a 1 Hz wall-clock
    diagnostics publisher, and an ``on_shutdown`` hook.
    """

    def __init__(self, name: str, *, hosted: bool = False, **kw: Any) -> None:
        super().__init__(name, **kw)
        #: True when the node runs inside the control host (exo_ros.control_host): the
        #: control path reaches it in memory, not through its subscriptions.
        self.hosted = hosted
        self.done: Future = Future()
        self.exit_code = EXIT_OK
        self.dropped: dict[str, int] = {}
        self.drops = DropCounters()  # dropped messages by topic and reason (docs/safety.md)
        self.inputs: list = []  # exo_ros.nodes.inputs.InputPort of every input topic
        self._diag_pub = None
        self._diag_timer = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

    # -- parameters ---------------------------------------------------------------------
    def param(self, name: str, default: Any, description: str = "", read_only: bool = False):
        """Declare ``name`` with ``default`` (type from the default) and return its value.

        A double (or double array) parameter also accepts integers, as users type them on
        the command line (``-p rate_hz:=500``, ``-p range_deg:=[0,90]``); they are returned
        as floats. Any other type raises ``ConfigError`` naming the parameter.
        """
        numeric = _is_float_default(default)
        desc = ParameterDescriptor(
            description=description, read_only=read_only, dynamic_typing=numeric
        )
        value = self.declare_parameter(name, default, desc).value
        return _as_float_value(name, value, default) if numeric else value

    def check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a parameter update with :meth:`parameter_candidate`: refuse it with the
        reason (the ``ConfigError`` naming the field and the allowed range), or accept it.
        Nodes register it with ``add_on_set_parameters_callback``."""
        try:
            self.parameter_candidate(params)
        except ConfigError as exc:
            return reject(str(exc))
        return accept()

    def parameter_candidate(self, params: list[Parameter]) -> Any:
        """The node's settings with ``params`` applied; raise ``ConfigError`` to refuse
        them. Override (with :meth:`check_parameters` registered)."""
        raise NotImplementedError

    def _check_undeclared_parameters(self, parameter_list) -> None:
        """Refuse a set of undeclared parameters naming each one and the one it probably meant.

        rclpy's own check (``Node._check_undeclared_parameters``, which every set path and
        the ``set_parameters`` services call) reports an empty list, "undeclared
        parameter(s): []" (it lists an exhausted generator).
        """
        if not self._allow_undeclared_parameters:
            names = [p.name for p in parameter_list
                     if isinstance(p, Parameter) and p.name not in self._parameters]
            if names:
                raise UndeclaredParameterError(self.get_name(), names, self._parameters)
        super()._check_undeclared_parameters(parameter_list)

    def param_choice(self, name: str, default: str, choices: Sequence[str], description=""):
        """Declare a string parameter and check it is one of ``choices``."""
        value = self.param(name, default, f"{description} ({', '.join(choices)})")
        if value not in choices:
            raise ConfigError(name, f"= {value!r} is not one of {', '.join(choices)}")
        return value

    def param_float(
        self, name: str, default: float, lo: float, hi: float, description: str = ""
    ) -> float:
        """Declare a double parameter and check ``lo <= value <= hi`` (finite)."""
        value = self.param(name, float(default), f"{description} [{lo:g}, {hi:g}]")
        from exo_sim.errors import check_range

        return float(check_range(name, value, lo, hi))

    def param_rate(self) -> float:
        """Declare ``rate_hz`` (default 1000, range ``(0, topics.RATE_HZ_MAX]``)."""
        rate = self.param(topics.PARAM_RATE_HZ, topics.DEFAULT_RATE_HZ, "control rate, Hz")
        rate = float(rate)
        if not (0.0 < rate <= topics.RATE_HZ_MAX):
            raise ConfigError(
                "rate_hz", f"= {rate} is outside the allowed range (0, {topics.RATE_HZ_MAX:g}]"
            )
        return rate

    # -- message hooks --------------------------------------------------------------------
    def guarded(self, topic: str, validate: Validator, handle: Callable[[Any], None]):
        """Return a subscription callback ``msg -> handle(validate(msg))``.

        A ``ConfigError`` (e.g. ``exo_msgs_py.validation.DroppedMessage``) or any other
        exception from ``validate``, or a None result, drops the message: it is counted in
        ``dropped[topic]`` and by reason in ``drops``, and the first drop of each reason is
        logged. Nothing a peer sends can crash the node.
        """
        self.dropped.setdefault(topic, 0)
        logger = self.get_logger()
        context = self.context

        def cb(msg: Any) -> None:
            try:
                value = validate(msg)
            except Exception as exc:  # noqa: BLE001 - ConfigError/DroppedMessage, or a converter choking
                self.dropped[topic] += 1
                verdict = verdict_of(exc)
                if self.drops.record(topic, verdict):  # log the first drop of each reason
                    logger.warning(
                        f"dropped a message on {topic} ({verdict.reason}): {verdict.detail}"
                        " (further drops are counted in /diagnostics, not logged)"
                    )
                return
            if value is None:
                self.dropped[topic] += 1
                return
            try:
                handle(value)
            except Exception:
                if context.ok():
                    raise
                # the signal handler shut the context down under us (a publish raises
                # "context is invalid"): the node is stopping, not failing

        return cb

    def raw_subscription(
        self,
        msg_type: type,
        topic: str,
        fast: Callable[[bytes], Any | None],
        parse: Callable[[bytes], Any],
        validate: Validator,
        handle: Callable[[Any], None],
        qos_profile: Any,
        period_ns: int | None = None,
        **kw: Any,
    ):
        """Subscribe to the input ``topic`` with serialized (CDR ``bytes``) messages.

        An :class:`exo_ros.nodes.inputs.InputPort` (issue #17, ``docs/safety.md``): a
        message longer than ``exo_msgs_py.inputs.MAX_INPUT_BYTES`` is dropped unparsed;
        ``fast(b)`` returns the value for ``handle`` when ``b`` is certainly valid (the
        ``exo_msgs_py.fastcdr`` template ``match`` of the graph's own publishers), else None;
        every other message takes the slow path ``handle(validate(parse(b)))`` within the
        topic's budget per control cycle (``period_ns``, default 1 ms; the node renews it at
        each step with :meth:`new_input_cycle`), beyond which it is dropped unparsed.
        ``handle`` may raise ``DroppedMessage`` (a wrong stamp) to drop the value. Every
        message is counted: ``sent = taken + dropped + lost`` per topic in ``/diagnostics``.
        ``content_filter`` (the layout's DDS filter expression) is used unless the node's
        ``input_filter`` parameter is false. Returns the port (its ``sub`` is the rclpy
        subscription).
        """
        from exo_ros.nodes.inputs import InputPort

        if kw.get("content_filter") is not None and not self.input_filter_enabled():
            kw["content_filter"] = None
        port = InputPort(
            self, msg_type, topic, fast=fast, parse=parse, validate=validate, handle=handle,
            qos_profile=qos_profile,
            period_ns=1_000_000 if period_ns is None else period_ns, **kw,
        )
        self.inputs.append(port)
        return port

    def input_filter_enabled(self) -> bool:
        """The read-only parameter ``input_filter`` (declared at the first call): whether
        the input topics switch their DDS content filter on under a flood."""
        if not self.has_parameter("input_filter"):
            self.param(
                "input_filter", True,
                "under a flood (exo_msgs_py.inputs.FILTER_TRIGGER_DROPS drops in "
                "FILTER_TRIGGER_WINDOW_S), a DDS content filter refuses what is not in the "
                "graph's layout with finite values before Python, for FILTER_HOLD_S; what it "
                "refuses is counted as lost, not dropped by reason (docs/safety.md)",
                read_only=True,
            )
        return bool(self.get_parameter("input_filter").value)

    def new_input_cycle(self) -> None:
        """Renew the slow-path budget of every input topic (called at each control step)."""
        for port in self.inputs:
            port.new_cycle()

    def poll_inputs(self, limit: int = 0) -> int:
        """Take what waits in every input reader (at most ``limit`` per topic, default its
        budget of one cycle plus one): see :meth:`exo_ros.nodes.inputs.InputPort.poll`."""
        return sum(port.poll(limit or port.budget + 1) for port in self.inputs)

    def input_values(self) -> list[tuple[str, str]]:
        """``/diagnostics`` key/values of every input topic (sent, taken, dropped, lost)."""
        return [kv for port in self.inputs for kv in port.diagnostic_values()]

    # -- diagnostics ---------------------------------------------------------------------
    def start_diagnostics(
        self,
        make_status: Callable[[], Iterable[DiagnosticStatus]],
        period_s: float = 1.0,
        timer: bool | None = None,
    ) -> None:
        """Publish ``make_status()`` on ``/diagnostics`` every ``period_s`` of wall time.

        ``timer`` (default: not :attr:`hosted`): a timer of the node's executor publishes
        them. Hosted, the control host calls :meth:`publish_diagnostics` itself, in the
        slack of its cycles (:class:`exo_ros.host_diagnostics.DiagnosticsSchedule`): a
        timer callback of about 0.1-1 ms fired by the executor would make a cycle late.
        """
        self._ensure_diag_pub()
        self._make_status = make_status
        self.diagnostics_period_s = period_s
        if timer is None:
            timer = not self.hosted
        if not timer:
            return
        self._diag_timer = self.create_timer(
            period_s, self.publish_diagnostics, clock=self._steady
        )

    def publish_diagnostics(self) -> None:
        """Publish ``make_status()`` (of :meth:`start_diagnostics`) and the drop counters now.

        The timer calls it every period; a node also calls it once at the end of its run, so
        that a run shorter than the period still leaves its final status in the bag.
        """
        for _ in self.diagnostics_stages():
            pass

    def diagnostics_stages(self) -> Iterator[None]:
        """:meth:`publish_diagnostics` in three stages, yielding between them: the inputs
        polled; ``make_status()``; the drop counters and the publication. The control host
        runs one stage per cycle slack (``exo_ros.host_diagnostics``): a whole status
        (0.5-1 ms of Python for the host's own) fits no slack at 1 kHz."""
        try:
            from exo_msgs_py.inputs import INPUT_DEPTH

            self.poll_inputs(INPUT_DEPTH)  # what waits is counted before it is reported
            yield
            statuses = list(self._make_status())
            yield
            statuses.append(
                counters_status(self.get_name(), self.drops, extra=self.input_values())
            )
        except Exception as exc:  # noqa: BLE001 - a diagnostics bug must not stop control
            statuses = [
                convert.diagnostic_status(
                    self.get_name(), convert.LEVEL_ERROR, f"diagnostics failed: {exc}"
                )
            ]
        try:
            self._diag_pub.publish(convert.diagnostic_array(time.time_ns(), statuses))
        except Exception:
            if self.context.ok():
                raise  # else: stopping (context shut down by a signal)

    def _ensure_diag_pub(self) -> None:
        if self._diag_pub is None:
            self._diag_pub = self.create_publisher(
                convert.DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS
            )

    def publish_faults(self, faults: Iterable[Any]) -> None:
        """Log and publish new ``exo_sim.safety.Fault`` s once, at once (level ERROR).

        Callers pass only *new* faults (``FaultLatch.take_new``), so a fault that persists
        is logged and published once, not once per cycle.
        """
        faults = list(faults)
        if not faults:
            return
        self._ensure_diag_pub()
        for f in faults:
            if int(f.level) >= 2:
                self.get_logger().error(f"FAULT {f.message()}")
            else:
                self.get_logger().warning(f"{f.message()}")
        statuses = [fault_status(self.get_name(), f) for f in faults]
        self._diag_pub.publish(convert.diagnostic_array(time.time_ns(), statuses))

    def status(self, level: int, message: str, values: Mapping[str, object]) -> DiagnosticStatus:
        """Return a status named ``<node name>`` (helper for ``make_status``)."""
        return convert.diagnostic_status(self.get_name(), level, message, values, self.get_name())

    # -- ending ---------------------------------------------------------------------------
    def finish(self, code: int = EXIT_OK) -> None:
        """End :func:`run_node` with exit code ``code``."""
        self.exit_code = code
        if not self.done.done():
            self.done.set_result(code)

    def wait_all_acked(self, timeout_s: float = 5.0) -> bool:
        """Wait (at most ``timeout_s`` in all) until every matched reliable reader of this
        node's publishers acknowledged what was published so far.

        A writer that goes away takes its unacknowledged samples with it: a node that ends by
        itself (``plant_sim`` after ``duration``) calls this first, so a recorder that lags
        behind on a loaded machine still receives the last steps.

        Returns
        -------
        bool
            True if everything was acknowledged in time (or the context is already shut down
            and there is nothing left to wait for: False).
        """
        from exo_ros.acked import wait_all_acked

        if not self.context.ok():
            return False
        return wait_all_acked(list(self.publishers), timeout_s)

    def companions(self) -> list[ExoNode]:
        """Other nodes this node built in its process, spun by the same executor
        (:func:`run_node` adds, checks and destroys them; override)."""
        return []

    def on_shutdown(self) -> None:
        """Called once by :func:`run_node` before the node is destroyed (override)."""

    def on_forced_exit(self) -> None:
        """Called (from the stop watcher thread) just before a forced ``os._exit``: a second
        stop signal, or the stop deadline passed (``exo_ros.nodes.force_exit``). Save what
        must not be lost; no ROS calls (the main thread may be stuck in one). Override."""

    def log_info(self, message: str) -> None:
        """Log ``message`` at INFO; once a signal shut the context down, on stderr.

        rclpy's logger would print it, then a "Failed to publish log message to rosout:
        publisher's context is invalid" line (``on_shutdown`` summaries).
        """
        if self.context.ok():
            self.get_logger().info(message)
        else:
            print(f"[INFO] [{self.get_name()}]: {message}", file=sys.stderr, flush=True)

    def running(self) -> bool:
        """True until the node finished or the context was shut down (a signal)."""
        return not self.done.done() and self.context.ok()

    def spin(self, executor) -> None:
        """Process callbacks until :attr:`done` (override to drive the loop yourself).

        EventsExecutor (rclpy 9.1) never returns from ``spin_until_future_complete``
        without a timeout: spin in bounded slices.
        """
        while self.running():
            executor.spin_until_future_complete(self.done, timeout_sec=0.5)

    def spin_until(self, executor, until_ns: int, slack_ns: int = 50_000) -> bool:
        """Process callbacks until ``time.monotonic_ns()`` reaches ``until_ns``.

        The callbacks ready now are processed even when ``until_ns`` has passed (a late
        loop still takes its inputs). Returns early, within ``slack_ns``, rather than pay
        another executor call (about 0.1 ms) for a shorter wait. False once stopped.
        """
        left = until_ns - time.monotonic_ns()
        while self.running():
            # one C++ loop for every event until the timeout (spin_once: one event a call)
            executor.spin_until_future_complete(self.done, timeout_sec=max(left, 0) * 1e-9)
            left = until_ns - time.monotonic_ns()
            if left <= slack_ns:
                return self.running()
        return False


def _is_float_default(default: Any) -> bool:
    """True for a float default or a non-empty list of floats."""
    if isinstance(default, float):
        return True
    return (
        isinstance(default, (list, tuple))
        and len(default) > 0
        and all(isinstance(v, float) for v in default)
    )


def _as_float_value(name: str, value: Any, default: Any) -> Any:
    """Coerce an int (or int list) override of a double parameter to float."""

    def one(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(name, f"= {v!r} is not a number")
        return float(v)

    if isinstance(default, float):
        return one(value)
    if not isinstance(value, (list, tuple)) and not hasattr(value, "__len__"):
        raise ConfigError(name, f"= {value!r} is not a list of numbers")
    return [one(v) for v in value]


class UndeclaredParameterError(ParameterNotDeclaredException):
    """An undeclared parameter was set: the reason names it and the one it probably meant.

    A subclass of rclpy's ``ParameterNotDeclaredException``, so rclpy's parameter services
    turn it into a failed ``SetParametersResult`` whose reason is this message.
    """

    def __init__(self, node: str, names: Sequence[str], declared: Iterable[str]) -> None:
        declared = list(declared)
        parts = []
        for name in names:
            hints = suggest_parameter(name, declared)
            hint = f" (did you mean {' or '.join(repr(h) for h in hints)}?)" if hints else ""
            parts.append(f"{name!r} is not a parameter of {node}{hint}")
        self.names = list(names)
        Exception.__init__(self, "undeclared parameter: " + "; ".join(parts))


def reject(reason: str) -> SetParametersResult:
    """Return a failed ``SetParametersResult`` with ``reason``."""
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    """Return a successful ``SetParametersResult``."""
    return SetParametersResult(successful=True)


def parse_cli(args: Sequence[str] | None, prog: str, description: str) -> argparse.Namespace:
    """Parse the non-ROS arguments (``--executor events|single``); ROS args are left out."""
    argv = list(sys.argv if args is None else args)
    non_ros = rclpy.utilities.remove_ros_args(argv)[1:]
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument(
        "--executor",
        choices=("events", "single"),
        default="events",
        help="rclpy executor: the C++ EventsExecutor (default, fast) or SingleThreadedExecutor",
    )
    return p.parse_args(non_ros)


def make_executor(kind: str, context=None):
    """Return an ``EventsExecutor`` (``kind='events'``) or a ``SingleThreadedExecutor``."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except (ImportError, AttributeError):
            pass
    return SingleThreadedExecutor(context=context)


def run_node(
    factory: Callable[[], ExoNode],
    args: Sequence[str] | None,
    prog: str,
    description: str = "",
) -> int:
    """Build and spin one node; return its exit code (the ``main`` of every node).

    Parameters
    ----------
    factory : callable
        Builds the node (after ``rclpy.init``); may raise ``ConfigError`` for bad parameters.
    args : sequence of str or None
        Command line (``sys.argv`` when None), with ``--ros-args`` handled by rclpy.
    prog, description : str
        For ``--help``.
    """
    argv = list(sys.argv if args is None else args)
    if args is not None and (not argv or argv[0].startswith("-")):
        argv = [prog, *argv]
    opts = parse_cli(argv, prog, description)
    # before rclpy.init: rclpy's signal handler chains to this one (see _on_stop_signal)
    # a node process (not an in-process caller such as a test): before rclpy.init, so that
    # rclpy's signal handler chains to this one (exo_ros.nodes._on_stop_signal)
    if is_node_process():
        install_stop_handlers()
    STOP["spinning"] = False
    return _run_node(factory, argv, prog, opts)


def _run_node(factory: Callable[[], ExoNode], argv: list[str], prog: str, opts) -> int:
    """:func:`run_node` once the stop handlers are in place."""
    # localhost-only discovery unless the user chose a range (docs/safety.md)
    localhost_default = apply_discovery_default(os.environ)
    fastdds.apply_profile_default(os.environ)  # the writers' heartbeat (issue #17)
    rclpy.init(args=argv)
    node = None
    code = EXIT_OK
    try:
        try:
            node = factory()
        except ConfigError as exc:
            print(f"[{prog}] configuration error: {exc}", file=sys.stderr, flush=True)
            rclpy.logging.get_logger(prog).error(f"configuration error: {exc}")
            return EXIT_CONFIG
        companions = node.companions()
        for n in (node, *companions):
            warn_unknown_parameters(n, argv, [m for m in (node, *companions) if m is not n])
        STOP["before_exit"].append(node.on_forced_exit)  # a forced exit leaves state safe
        freeze_heap()
        if localhost_default:
            node.get_logger().info(
                f"{DISCOVERY_RANGE_VAR} unset: discovery is localhost-only "
                "(set SUBNET or ROS_STATIC_PEERS to run across machines, docs/safety.md)"
            )
        executor = make_executor(opts.executor)
        executor.add_node(node)
        for c in companions:
            executor.add_node(c)
        try:
            STOP["spinning"] = True  # from now on a signal only ends the spin
            if stop_signal_name() is not None:
                raise ExternalShutdownException()  # a signal arrived just before
            node.spin(executor)
            code = node.exit_code
        except (KeyboardInterrupt, ExternalShutdownException):
            code = EXIT_OK
        except Exception:  # see _stopped_by_signal
            if not _stopped_by_signal():
                raise
            # a publish or a callback racing the signal handler's context shutdown (rclpy
            # raises RCLError "context is invalid"): still a clean stop
            code = EXIT_OK
        finally:  # STOP["spinning"] stays True: a late signal must not break on_shutdown
            try:
                executor.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001 - best effort at exit
                pass
        name = stop_signal_name()
        if name is not None:
            print(f"[{prog}] stopped by {name}", file=sys.stderr, flush=True)
    finally:
        if node is not None:
            try:
                node.on_shutdown()
            finally:
                for c in node.companions():
                    c.destroy_node()
                node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
        if node is not None and node.on_forced_exit in STOP["before_exit"]:
            STOP["before_exit"].remove(node.on_forced_exit)
    return code


#: The PID settings besides the gains that a ``/**`` gains file gives every node
#: (``exo_ros/config/*_gains.yaml``): not a typo on the plant or the trajectory.
PID_FILE_PARAMETERS = frozenset(
    {"u_min", "u_max", "anti_windup", "tt", "controller_state_every", "joint"}
)


def override_sources(argv: Sequence[str]) -> tuple[set[str], set[str], set[str]]:
    """Names given by ``-p name:=value``, by node sections and by ``/**`` sections of files.

    A section whose key holds a ``*`` is a wildcard (``/**``: every node); any other section
    names one node (rclpy only hands a node the sections that match it).
    """
    explicit: set[str] = set()
    named: set[str] = set()
    wildcard: set[str] = set()
    args = list(argv)
    for i, a in enumerate(args[:-1]):
        nxt = args[i + 1]
        if a in ("-p", "--param") and ":=" in nxt:
            explicit.add(nxt.split(":=", 1)[0])
        elif a == "--params-file":
            try:
                import yaml

                with open(nxt) as f:
                    doc = yaml.safe_load(f) or {}
            except (OSError, ValueError, ImportError):
                continue  # rclpy reports an unreadable file itself
            for section, body in doc.items() if isinstance(doc, dict) else ():
                params = body.get("ros__parameters") if isinstance(body, dict) else None
                if isinstance(params, dict):
                    target = wildcard if "*" in str(section) else named
                    target.update(_flatten_keys(params))
    return explicit, named, wildcard


def _flatten_keys(d: Mapping[str, Any], prefix: str = "") -> list[str]:
    out: list[str] = []
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten_keys(v, name + ".")
        else:
            out.append(name)
    return out


def suggest_parameter(name: str, declared: Iterable[str]) -> list[str]:
    """Declared names ``name`` probably meant (difflib; also by the last dotted part)."""
    declared = sorted(declared)
    close = difflib.get_close_matches(name, declared, n=2, cutoff=0.75)
    if close:
        return close
    leaf = name.rsplit(".", 1)[-1]
    by_leaf: dict[str, list[str]] = {}
    for d in declared:
        by_leaf.setdefault(d.rsplit(".", 1)[-1], []).append(d)
    leaves = difflib.get_close_matches(leaf, list(by_leaf), n=1, cutoff=0.75)
    return by_leaf[leaves[0]][:2] if leaves else []


def unknown_parameters(
    node: Node, argv: Sequence[str], siblings: Iterable[Node] = ()
) -> list[tuple[str, list[str]]]:
    """``[(name, suggestions)]`` of the overrides ``node`` got but does not declare.

    ``siblings``: the other nodes of the process; a ``-p`` or ``/**`` name one of them
    declares is theirs (``-p`` and ``/**`` reach every node of a process), not unknown.

    ``-p`` and node-section keys are all reported. A ``/**`` section serves every node (a
    gains file gives every joint's gains and the PID settings to the plant too), so its
    keys are reported only when they look meant for this node: ``gains.<this joint>.*``
    on a PID node, or a key close to one this node declares (a typo); ``gains.<another
    joint>.*`` belongs to that joint's node, which checks it.
    """
    declared = set(node._parameters)
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    unknown = [n for n in overrides if n not in declared]
    if not unknown:
        return []
    explicit, named, wildcard = override_sources(argv)
    theirs = {n for sib in siblings for n in sib._parameters}
    joint = getattr(node, "joint", None)
    out = []
    for name in sorted(unknown):
        if name in theirs and (name in explicit or name in wildcard):
            continue  # given to the whole process: the sibling that declares it takes it
        hints = suggest_parameter(name, declared)
        if name not in explicit and name not in named and name in wildcard:
            parts = name.split(".")
            mine = bool(joint) and len(parts) >= 3 and parts[0] == "gains" and parts[1] == joint
            if (parts[0] == "gains" and not mine) or name in PID_FILE_PARAMETERS:
                continue
            if not mine and not hints:
                continue  # another node's parameter
        out.append((name, hints))
    return out


def warn_unknown_parameters(
    node: Node, argv: Sequence[str], siblings: Iterable[Node] = ()
) -> list[str]:
    """Log a WARNING for each parameter ``node`` was given but does not declare (nor one of
    the ``siblings``, the other nodes of its process, for ``-p`` and ``/**``).

    ROS ignores such an override silently; the node still starts (ROS convention).
    Returns the names warned about.
    """
    found = unknown_parameters(node, argv, siblings)
    for name, hints in found:
        hint = f" (did you mean {' or '.join(repr(h) for h in hints)}?)" if hints else ""
        node.get_logger().warning(
            f"parameter {name!r} is not a parameter of {node.get_name()}: ignored{hint}"
        )
    return [n for n, _ in found]


def freeze_heap() -> None:
    """Move every object alive now out of the garbage collector's reach (``gc.freeze``).

    A node's heap after start-up (rclpy, numpy, numba, the message types: hundreds of
    thousands of objects) never becomes garbage; without this, each full collection
    traverses all of it (tens of ms: a stall of the control loop). Objects created later
    are collected as usual.
    """
    gc.collect()
    gc.freeze()


def _stopped_by_signal(wait_s: float = 0.5) -> bool:
    """True when the rclpy context is (or within ``wait_s`` becomes) shut down.

    SIGINT/SIGTERM make rclpy's signal handler shut the context down; an exception the
    executor raises in that window belongs to the stop, not to the node.
    """
    if stop_signal_name() is not None:
        return True
    deadline = time.monotonic() + wait_s
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return True


def make_plant(robot: str):
    """Return ``exo_sim.plants.make_plant(robot)`` (the one plant factory)."""
    from exo_sim.plants import make_plant as factory

    return factory(robot)


def plant_stepper(plant) -> Callable[[Any, Any, float], Any]:
    """Return a fast ``plant.step`` (:meth:`exo_sim.plants.base.Plant.stepper`).

    ``Plant.step`` checks its arguments in Python on every call; the stepper calls the very
    same kernels once through a jitted function (bit-identical, self-checked, falls back to
    ``plant.step``). Plants without ``stepper`` get ``plant.step``.
    """
    make = getattr(plant, "stepper", None)
    if make is None:
        return plant.step
    try:
        return make()
    except (ImportError, AttributeError, TypeError):
        return plant.step
