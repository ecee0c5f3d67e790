"""``pid_controller``: one joint's 2-DOF PID, one process per joint.

A thin ROS layer over :class:`exo_sim.pid.PIDController` (the same numba kernel the offline
closed loop runs). The node is selected by the ``joint`` parameter and named
``pid_<joint>`` by default.

Parameters
----------
robot : str
    ``lle`` | ``rax1`` | ``rax1_linear`` (default ``lle``); gives the joint list and limits.
joint : str
    Joint to control (required).
rate_hz : float
    Control rate, must equal the plant's (default 1000).
mode : str
    ``lockstep`` (answer a state only with the reference of the same stamp) or ``realtime``
    (answer every state at once, with the latest reference).
gains.<joint>.kp | ki | kd | b | c | n : float
    ``[Kp, Ki, Kd, b, c, N]`` of ``u = Kp(b r − y) + Ki/s e + Kd N s/(s+N)(c r − y)``,
    within :data:`exo_sim.pid.GAIN_BOUNDS`. Updates are validated and applied bumplessly.
u_min, u_max : float
    Output limits (default ∓ the joint's input limit); they must contain zero and lie within
    the input limit: ``-u_limit <= u_min <= 0 <= u_max <= u_limit`` (else refused).
anti_windup : str
    ``clamping`` | ``back_calculation`` | ``none``.
tt : float
    Back-calculation tracking time, s (0 = √(Ti·Td)).
controller_state_every : int
    Publish ``controller_state`` every n-th step (default 1).
safety.soft_margin : float
    rad inside the ROM to which references are clamped (default 0).
safety.tracking_threshold, safety.tracking_window, safety.tracking_release : float
    ``|r - y|`` above the threshold (rad, default 0.5) for longer than the window (s of
    clock time, default 1.0) is a ``tracking_error`` fault: the node holds zero output and
    requests ``/exo/estop``, retried until served (:mod:`exo_ros.nodes.estop_client`).
    The exceedance ends only after ``release`` s below the threshold (default 0.25).
safety.state_timeout : float
    Real time: no state for this long (s) is reported as ``state_stale`` (WARN; 0 = 5
    periods, >= 10 ms); the node only ever answers a state, so it stops commanding.
safety.state_max_age : float
    Real time: a state whose stamp is older than this on arrival (s, against the wall
    clock) is dropped, not answered (default 0 = off: the plant's stamps are its nominal
    schedule, which a late plant lags).
safety.ramp_time : float
    s over which the reference ramps in from the measured position after a reset (default 1).
safety.max_growth_rate : float
    A gain update whose linearised loop grows faster than this (1/s, default 10) is rejected.

Safety (``docs/safety.md``): the reference is rate-limited to the joint's ``v_max`` and
clamped to its ROM; the node follows ``/exo/safety_state`` (zero output and integrator held
in ESTOP, ramp-in from the measured position after a reset).

Parameter files: ``pid_<joint>: {ros__parameters: {...}}`` or ``/**: {ros__parameters: ...}``
(``--ros-args --params-file FILE``), as ``exo-tune`` writes them.

About 690 lines, over the project's 600: one node class, used by both deployments (its own
process, or hosted with :meth:`PIDControllerNode.host_step`); the law is
:mod:`exo_sim.pid`, the guard :mod:`exo_sim.safety`. Its parameter and gain-push handling is
the candidate for a split.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from exo_msgs_py import convert, fastcdr, qos, topics
from exo_msgs_py.inputs import (
    INPUT_DEPTH,
    MAX_STAMP_LEAD_S,
    REALTIME_INPUT_DEPTH,
    from_the_future,
)
from exo_msgs_py.validation import (
    DroppedMessage,
    DropReason,
    Verdict,
    check_joint_state,
    check_trajectory,
    require,
)
from exo_ros.nodes.common import ExoNode, make_plant, run_node
from exo_ros.nodes.estop_client import EstopRequest
from exo_sim.errors import ConfigError
from exo_sim.pid import ANTI_WINDUP, GAIN_NAMES, PIDConfig, PIDController, validate_gains
from exo_sim.safety import (
    DEFAULT_RAMP_TIME,
    DEFAULT_TRACKING_RELEASE,
    DEFAULT_TRACKING_THRESHOLD,
    DEFAULT_TRACKING_WINDOW,
    ControllerGuard,
    ControllerMode,
    JointSafetyLimits,
    SafetyConfig,
    SafetyState,
    plant_loop_growth_rate,
)

#: Gains used when no parameter is given (a pure P = 0 controller would do nothing; these
#: are only placeholders — real gains come from the params YAML).
DEFAULT_GAINS = {"kp": 0.0, "ki": 0.0, "kd": 0.0, "b": 1.0, "c": 1.0, "n": 100.0}
READ_ONLY = ("robot", "joint", "rate_hz", "mode")
_STAMP_OK = Verdict(True)


def input_qos(depth: int) -> QoSProfile:
    """The PID's input subscriptions: best effort, keep-last ``depth`` (exo_msgs_py.inputs:
    a lost state or reference never holds the next one)."""
    d = qos.DATA_QOS
    return QoSProfile(history=d.history, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=d.durability)
#: Default of ``safety.max_growth_rate`` (1/s): faster-growing gain updates are rejected.
DEFAULT_MAX_GROWTH_RATE = 10.0


def _node_name_from_args(args: Sequence[str] | None) -> str:
    """``pid_<joint>`` from ``-p joint:=<joint>`` in ``args`` (else ``pid_controller``)."""
    argv = list(sys.argv if args is None else args)
    for i, a in enumerate(argv[:-1]):
        if a == "-p" and argv[i + 1].startswith("joint:="):
            joint = argv[i + 1].split(":=", 1)[1].strip().strip("'\"")
            if joint in topics.ALL_JOINTS:
                return topics.pid_node_name(joint)
    return "pid_controller"


class PIDControllerNode(ExoNode):
    """One joint's PID node (see the module docstring for the parameters)."""

    #: False: the command and ``controller_state`` are not published, so not even encoded
    #: (the control host's ``publish:=false``); the distributed node always publishes.
    publish_hot = True

    def __init__(self, node_name: str = "pid_controller", *, hosted: bool = False, **kw) -> None:
        super().__init__(node_name, hosted=hosted, **kw)
        self.robot = self.param_choice(
            "robot",
            "lle",
            topics.NODE_ROBOTS,
            "robot model",
        )
        joints = topics.joint_names(self.robot)
        self.joint = self.param("joint", "", "joint to control (required)", read_only=True)
        if self.joint not in joints:
            raise ConfigError(
                "joint", f"= {self.joint!r} is not one of {', '.join(joints)} (robot {self.robot})"
            )
        self.rate_hz = self.param_rate()
        self.dt = 1.0 / self.rate_hz
        self.mode = self.param_choice("mode", "lockstep", topics.MODES, "stepping mode")
        self.model = make_plant(self.robot)
        self.joint_index = joints.index(self.joint)
        lim = self.model.limits[self.joint_index]
        self.gain_params = {g: topics.gain_param(self.joint, g) for g in GAIN_NAMES}
        gains = [self._num_param(self.gain_params[g], DEFAULT_GAINS[g]) for g in GAIN_NAMES]
        u_min = self._num_param("u_min", -float(lim.u_max), "output lower limit")
        u_max = self._num_param("u_max", float(lim.u_max), "output upper limit")
        aw = self.param_choice("anti_windup", "clamping", ANTI_WINDUP, "anti-windup")
        tt = self._num_param("tt", 0.0, "back-calculation tracking time, s (0 = auto)")
        self.state_every = int(self.param("controller_state_every", 1, "state decimation"))
        if self.state_every < 1:
            raise ConfigError("controller_state_every", f"= {self.state_every} must be >= 1")
        self.gains = validate_gains(gains, self.joint)
        self.u_limit = float(lim.u_max)
        self.config = PIDConfig.for_joint(u_min, u_max, self.u_limit, aw, tt, self.joint)
        self.make_guard(lim)
        self.ctrl = PIDController(self.gains, self.dt, self.config, self.joint)
        if not np.any(self.gains[:3]):
            self.get_logger().warning(
                f"gains.{self.joint}.kp/ki/kd are all 0: the output stays 0 (pass a params file)"
            )

        self.started = False
        self.refs: dict[int, float] = {}
        self.latest_ref: float | None = None
        self.pending: tuple[int, float] | None = None
        self.last_stamp: int | None = None
        self.steps = 0
        self.saturated_steps = 0
        # hot path: serialized messages (exo_msgs_py.fastcdr), the graph's own layouts
        self.cmd_enc = fastcdr.CommandEncoder(self.joint)
        self.cmd_bytes = b""
        self.state_enc = fastcdr.ControllerStateEncoder()
        self.joint_states_codec = fastcdr.JointStateEncoder(joints)
        self.reference_codec = fastcdr.ReferenceEncoder(joints)
        self._joint_idx: int | None = None
        self._names: list[str] | None = None

        self.pub_cmd = self.create_publisher(
            JointState, topics.command_topic(self.joint), qos.DATA_QOS
        )
        self.pub_state = self.create_publisher(
            Float64MultiArray, topics.controller_state_topic(self.joint), qos.DATA_QOS
        )
        # lockstep: lose nothing; real time: act on the newest sample, skip stale ones. The
        # depths bound the backlog a flood can build (exo_msgs_py.inputs)
        sub_qos = input_qos(INPUT_DEPTH if self.mode == "lockstep" else REALTIME_INPUT_DEPTH)
        self.lead_ns = int(MAX_STAMP_LEAD_S * 1e9)
        #: hosted: the host's supervisor (``request_estop`` calls it instead of the service)
        self.estop_hook = None
        self.estop: EstopRequest | None = None  # the /exo/estop client (distributed graph)
        if not hosted:  # hosted: state, reference and safety state come in memory
            self.subscribe_graph(sub_qos)
        self.add_on_set_parameters_callback(self.check_parameters)
        self.add_post_set_parameters_callback(self.apply_parameters)
        self.start_diagnostics(self.make_status)
        self.get_logger().info(
            f"{self.joint}: gains {dict(zip(GAIN_NAMES, self.gains.tolist(), strict=True))}, "
            f"u in [{u_min:g}, {u_max:g}], anti_windup {aw}, {self.rate_hz:g} Hz, {self.mode}"
            + (" (hosted)" if hosted else "")
        )

    def subscribe_graph(self, sub_qos) -> None:
        """The distributed graph's inputs: state, reference, safety state, e-stop client."""
        self.raw_subscription(
            JointTrajectory,
            topics.REFERENCE,
            self.fast_reference,
            fastcdr.parse_trajectory,
            self.validate_reference,
            self.take_reference,
            sub_qos,
            period_ns=convert.dt_ns_of_rate(self.rate_hz),
            content_filter=self.reference_codec.content_filter([self.joint]),
        )
        self.raw_subscription(
            JointState,
            topics.JOINT_STATES,
            self.fast_state,
            fastcdr.parse_joint_state,
            self.validate_state,
            self.take_state,
            sub_qos,
            period_ns=convert.dt_ns_of_rate(self.rate_hz),
            content_filter=self.joint_states_codec.content_filter([self.joint]),
        )
        self.create_subscription(
            String, topics.SAFETY_STATE, self.on_safety_state, qos.SAFETY_STATE_QOS
        )
        self.estop = EstopRequest(self, clock=self._steady)  # retried until served
        if self.mode == "realtime":
            self.create_timer(0.005, self.check_staleness, clock=self._steady)

    def _num_param(self, name: str, default: float, description: str = "") -> float:
        """Declare a numeric parameter (int accepted) and return it as a finite float."""
        desc = ParameterDescriptor(description=description, dynamic_typing=True)
        value = self.declare_parameter(name, float(default), desc).value
        return _as_float(name, value)

    # -- parameters -----------------------------------------------------------------------
    def parameter_candidate(self, params: list[Parameter]) -> tuple[np.ndarray, PIDConfig]:
        """Gains and config that would be in use after ``params``; raise ``ConfigError``."""
        by_name = {p.name: p.value for p in params}
        for name in READ_ONLY:
            if name in by_name and by_name[name] != self.get_parameter(name).value:
                raise ConfigError(name, "is read-only (restart the node to change it)")
        gains = self.gains.copy()
        for i, g in enumerate(GAIN_NAMES):
            pname = self.gain_params[g]
            if pname in by_name:
                gains[i] = _as_float(pname, by_name[pname])
        gains = validate_gains(gains, self.joint)
        if not np.array_equal(gains, self.gains):
            self.check_stability(gains)
        cfg = self.config
        u_min = _as_float("u_min", by_name["u_min"]) if "u_min" in by_name else cfg.u_min
        u_max = _as_float("u_max", by_name["u_max"]) if "u_max" in by_name else cfg.u_max
        tt = _as_float("tt", by_name["tt"]) if "tt" in by_name else cfg.Tt
        aw = by_name.get("anti_windup", cfg.anti_windup)
        if "anti_windup" in by_name and aw not in ANTI_WINDUP:
            raise ConfigError("anti_windup", f"= {aw!r} is not one of {', '.join(ANTI_WINDUP)}")
        if "controller_state_every" in by_name:
            v = by_name["controller_state_every"]
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError("controller_state_every", f"= {v!r} must be an integer >= 1")
        return gains, PIDConfig.for_joint(u_min, u_max, self.u_limit, aw, tt, self.joint)

    def apply_parameters(self, params: list[Parameter]) -> None:
        """Apply an accepted update: gains bumplessly, limits at once."""
        gains, cfg = self.parameter_candidate(params)
        if not np.array_equal(gains, self.gains):
            self.ctrl.set_gains(gains)
            self.gains = gains
            self.growth_rate = None  # recomputed (lazily) for the new gains
        if cfg != self.config:
            self.ctrl.config = cfg
            self.ctrl._cfg[:] = cfg.as_array()
            self.config = cfg
        for p in params:
            if p.name == "controller_state_every":
                self.state_every = int(p.value)
        self.get_logger().info(
            "parameters updated: " + ", ".join(f"{p.name} = {p.value}" for p in params)
        )

    # -- message hooks (one per incoming topic; a safety/validation hook goes here) ---------
    def fast_state(self, b: bytes) -> tuple[int, float] | None:
        """``(stamp_ns, y)`` of a state in the plant's exact layout, all finite; else None
        (the message then goes through :meth:`validate_state`)."""
        m = self.joint_states_codec.match(b)
        if m is None or (self.state_max_age > 0.0 and self.mode == "realtime"):
            return None
        return m[0], m[1][self.joint_index]

    def fast_reference(self, b: bytes) -> tuple[int, float] | None:
        """``(stamp_ns, r)`` of a reference in the trajectory's exact layout, else None."""
        m = self.reference_codec.match(b)
        return None if m is None else (m[0], m[1][self.joint_index])

    def validate_state(self, msg: JointState) -> tuple[int, float] | None:
        """Return ``(stamp_ns, y)`` for this joint, or raise ``ConfigError`` to drop."""
        require(topics.JOINT_STATES, check_joint_state(msg, self.known, self.own))
        if self.mode == "realtime" and self.state_max_age > 0.0:  # stamps: wall schedule
            age = (time.time_ns() - convert.time_to_ns(msg.header.stamp)) * 1e-9
            if age > self.state_max_age:
                self.stale_states += 1
                raise DroppedMessage(
                    topics.JOINT_STATES,
                    Verdict(False, DropReason.STALE, f"state {age * 1e3:.1f} ms old"),
                )
        names = msg.name
        if self._names is None or names != self._names:
            if self.joint not in names:
                raise ConfigError("joint_states.name", f"= {list(names)} lacks {self.joint!r}")
            self._names = list(names)
            self._joint_idx = self._names.index(self.joint)
        if len(msg.position) != len(names):
            raise ConfigError(
                "joint_states.position", f"has {len(msg.position)} values, expected {len(names)}"
            )
        y = msg.position[self._joint_idx]
        if not math.isfinite(y):
            raise ConfigError("joint_states.position", f"[{self.joint}] = {y} must be finite")
        return convert.time_to_ns(msg.header.stamp), y

    def validate_reference(self, msg: JointTrajectory) -> tuple[int, float] | None:
        """Return ``(stamp_ns, r)`` for this joint, or raise ``ConfigError`` to drop."""
        require(topics.REFERENCE, check_trajectory(msg, self.known, self.own))
        names = msg.joint_names
        if self.joint not in names:
            raise ConfigError("reference.joint_names", f"= {list(names)} lacks {self.joint!r}")
        if not msg.points or len(msg.points[0].positions) != len(names):
            raise ConfigError("reference.points", "must hold one point with one position per joint")
        r = msg.points[0].positions[names.index(self.joint)]
        if not math.isfinite(r):
            raise ConfigError("reference.positions", f"[{self.joint}] = {r} must be finite")
        return convert.time_to_ns(msg.header.stamp), r

    def stamp_verdict(self, stamp: int, what: str) -> Verdict:
        """A state or reference fits the schedule: not ahead of the wall clock, not older
        than the last state answered, not more than ``exo_msgs_py.inputs.MAX_STAMP_LEAD_S``
        ahead of it."""
        if from_the_future(stamp):
            return Verdict(False, DropReason.WRONG_STAMP,
                           f"{what} stamp {stamp} ns is ahead of the wall clock by more than "
                           f"{MAX_STAMP_LEAD_S:g} s")
        last = self.last_stamp
        if last is None:
            return _STAMP_OK
        if stamp < last:
            return Verdict(False, DropReason.WRONG_STAMP,
                           f"{what} stamp {stamp} ns is older than the last state answered "
                           f"({last} ns)")
        # lockstep only: real-time stamps are the wall clock's schedule, which the check
        # against the wall clock above bounds; a restarted real-time plant's stamps are
        # later than the last state answered by the restart's gap, and must be taken
        if self.mode == "lockstep" and stamp - last > self.lead_ns:
            return Verdict(False, DropReason.WRONG_STAMP,
                           f"{what} stamp {stamp} ns is more than {MAX_STAMP_LEAD_S:g} s ahead "
                           f"of the last state answered ({last} ns)")
        return _STAMP_OK

    def take_state(self, value: tuple[int, float]) -> None:
        """A state from ``/joint_states``: check its stamp, then :meth:`on_state`."""
        verdict = self.stamp_verdict(value[0], "state")
        if not verdict.ok:
            raise DroppedMessage(topics.JOINT_STATES, verdict)
        self.on_state(value)
        self.new_input_cycle()  # one control step: the next one's input budget

    def take_reference(self, value: tuple[int, float]) -> None:
        """A reference from ``/exo/reference``: check its stamp, then :meth:`on_reference`."""
        verdict = self.stamp_verdict(value[0], "reference")
        if not verdict.ok:
            raise DroppedMessage(topics.REFERENCE, verdict)
        self.on_reference(value)

    def on_reference(self, value: tuple[int, float]) -> None:
        """Store a reference; answer a pending state of the same stamp."""
        stamp, r = value
        self.refs[stamp] = r
        self.latest_ref = r
        if len(self.refs) > 4 * qos.DATA_DEPTH:
            for s in sorted(self.refs)[: len(self.refs) - 2 * qos.DATA_DEPTH]:
                del self.refs[s]
        if self.pending is not None and self.pending[0] == stamp:
            t_ns, y = self.pending
            self.pending = None
            self.compute(t_ns, y, r)

    def on_state(self, value: tuple[int, float]) -> None:
        """Answer a state: at once (real time) or when its reference is there (lockstep)."""
        stamp, y = value
        self.guard.on_state(time.monotonic())
        self.last_y = y
        if stamp == self.last_stamp:  # repeated state: re-send the same command, no step
            self.pub_cmd.publish(self.cmd_bytes)
            return
        r = self.refs.get(stamp)
        if r is None and self.mode == "realtime":
            r = self.latest_ref
        if r is None:
            self.pending = (stamp, y)
            return
        self.compute(stamp, y, r)

    def host_step(self, stamp: int, y: float, r: float, now: float | None = None) -> float:
        """Hosted: answer the state ``(stamp, y)`` with the reference ``r``; return ``u``.

        The same :meth:`compute` as a state arriving over DDS (the command and
        ``controller_state`` are still published, through the host's queue). ``now``: the
        cycle's ``time.monotonic()`` (read here if None).
        """
        self.guard.on_state(time.monotonic() if now is None else now)
        self.last_y = y
        return self.compute(stamp, y, r)

    def compute(self, stamp: int, y: float, r: float) -> float:
        """One PID step; publish the command (stamped like the state) and the state.

        Returns the command ``u`` sent.
        """
        t = stamp * 1e-9
        if not self.started:
            self.ctrl.reset(y)
            self.guard.limiter.reset([y], t - self.dt)  # the reference starts from y
            self.started = True
        modes = self.modes
        if modes.state is SafetyState.ESTOP:  # not active: zero output, integrator held
            self.hold(stamp, y, r)
            return 0.0
        if modes.activation_pending and modes.take_activation():  # bumpless: start again
            self.ctrl.reset(y)  # from the measured position
            self.guard.start_ramp(t, y)
        guard = self.guard
        r, _, clamped = guard.limit_reference(t, r)
        self.ref_clamped += clamped
        u, p, i, d, sat, err = self.ctrl.step_values(r, y)
        self.send_command(stamp, u)  # first: the plant waits for it
        steps = self.steps = self.steps + 1
        if sat:
            self.saturated_steps += 1
        if self.publish_hot and steps % self.state_every == 0:
            self.publish_controller_state((t, r, y, err, p, i, d, u, sat))
        # the tracking monitor acts on the next steps (ESTOP), never on this command
        new = guard.check_tracking(t, err)
        if new:
            self.publish_faults(new)
            self.request_estop("; ".join(f.message() for f in new))
        if self.refs:
            self.forget_references(stamp)
        return u

    def send_command(self, stamp: int, u: float) -> None:
        """Publish the command ``u`` answering the state stamped ``stamp``."""
        if self.publish_hot:
            self.cmd_bytes = self.cmd_enc.encode(stamp, u)
            self.pub_cmd.publish(self.cmd_bytes)
        self.last_stamp = stamp

    def publish_controller_state(self, values: tuple[float, ...]) -> None:
        """Publish ``controller_state`` (``CONTROLLER_STATE_FIELDS`` order) if anyone listens.

        The subscriber count is read at every publication, so a recorder gets every sample
        from the moment it is matched (a sample before that could not reach it anyway).
        """
        if self.pub_state.get_subscription_count():
            self.pub_state.publish(self.state_enc.encode(values))

    def forget_references(self, stamp: int) -> None:
        """Drop the stored references up to ``stamp`` (answered)."""
        for s in [s for s in self.refs if s <= stamp]:
            del self.refs[s]

    # -- safety (exo_sim.safety.ControllerGuard; docs/safety.md) --------------------------
    def make_guard(self, lim) -> None:
        """Reference limiter, tracking monitor and staleness watchdog of this joint."""
        p = "safety."
        soft = self.param_float(p + "soft_margin", 0.0, 0.0, 10.0, "rad inside the ROM")
        thr = self.param_float(
            p + "tracking_threshold", DEFAULT_TRACKING_THRESHOLD, 1e-6, 1e3, "rad"
        )
        win = self.param_float(p + "tracking_window", DEFAULT_TRACKING_WINDOW, 0.0, 1e4, "s")
        rel = self.param_float(p + "tracking_release", DEFAULT_TRACKING_RELEASE, 0.0, 1e4, "s")
        timeout = self.param_float(p + "state_timeout", 0.0, 0.0, 60.0, "s (0 = default)")
        ramp = self.param_float(p + "ramp_time", DEFAULT_RAMP_TIME, 0.0, 60.0, "s")
        self.state_max_age = self.param_float(
            p + "state_max_age", 0.0, 0.0, 60.0, "s: older states are dropped (0 = off)"
        )
        self.max_growth = self.param_float(
            p + "max_growth_rate", DEFAULT_MAX_GROWTH_RATE, 0.0, 1e6, "1/s"
        )
        limits = JointSafetyLimits.from_joint_limits(
            lim,
            soft_margin=soft,
            tracking_threshold=thr,
            tracking_window=win,
            tracking_release=rel,
        )
        kw = {"state_timeout": timeout} if timeout > 0.0 else {}
        self.guard = ControllerGuard(
            limits, SafetyConfig.for_rate(self.rate_hz, ramp_time=ramp, **kw)
        )
        self.known = frozenset(topics.joint_names(self.robot))
        self.own = (self.joint,)
        self.modes = ControllerMode()  # exo_sim.safety.modes: follows /exo/safety_state
        self.ref_clamped = 0
        self.stale_states = 0
        self.estop_requests = 0
        self.last_y: float | None = None
        self.growth_rate: float | None = None  # computed at the first diagnostics tick

    @property
    def linearisable(self) -> bool:
        """False for a model that states it has no linearisation (``linearisable = False``):
        a stated configuration, reported in the diagnostics, with no stability check."""
        return bool(getattr(self.model, "linearisable", True)) and callable(
            getattr(self.model, "linearise", None))

    def loop_growth(self, gains: np.ndarray) -> float:
        """Growth rate (1/s) of the loop linearised at the last measured position.

        NaN for a model without linearisation by design (:attr:`linearisable`).

        Raises
        ------
        ConfigError
            If the check cannot run (the linearisation or the eigenvalues fail): a safety
            check that cannot run refuses.
        """
        if not self.linearisable:
            return math.nan
        q0 = [min(max(0.0, lim.q_min), lim.q_max) for lim in self.model.limits]
        if self.last_y is not None:
            q0[self.joint_index] = self.last_y
        try:
            rate = float(plant_loop_growth_rate(self.model, self.joint_index, gains, self.dt,
                                                q0))
        except Exception as exc:  # noqa: BLE001 - any failure: the check did not run
            raise ConfigError(
                f"gains.{self.joint}",
                f"= {np.round(gains, 6).tolist()} refused: the stability check could not run "
                f"({exc.__class__.__name__}: {exc})",
            ) from None
        if math.isnan(rate):
            raise ConfigError(f"gains.{self.joint}", f"= {np.round(gains, 6).tolist()} "
                              "refused: the stability check gave no growth rate (NaN)")
        return rate

    def stability_check_text(self) -> str:
        """What the stability check is, for the diagnostics."""
        if not self.linearisable:
            return (f"none: model {type(self.model).__name__} has no linearisation "
                    "(stated configuration; gains are not checked)")
        return f"linearised loop growth rate <= {self.max_growth:g} 1/s"

    def current_growth_rate(self) -> str:
        """Growth rate of the gains in use, as text (cached; warns once if above the limit)."""
        if self.growth_rate is None:
            try:
                self.growth_rate = self.loop_growth(self.gains)
            except ConfigError as exc:
                self.get_logger().warning(f"stability check unavailable: {exc}", once=True)
                return f"unavailable ({exc})"
            if self.growth_rate > self.max_growth:
                self.get_logger().warning(
                    f"gains.{self.joint} = {self.gains.tolist()}: the linearised loop grows "
                    f"at {self.growth_rate:.3g} 1/s (> safety.max_growth_rate = "
                    f"{self.max_growth:g})"
                )
        return "n/a" if math.isnan(self.growth_rate) else f"{self.growth_rate:.4g}"

    def check_stability(self, gains: np.ndarray) -> None:
        """Raise ``ConfigError`` if ``gains`` make the linearised loop clearly unstable, or
        if the check cannot run (a model without linearisation by design is not checked)."""
        if not self.linearisable:
            return
        rate = self.loop_growth(gains)
        if rate > self.max_growth:
            raise ConfigError(
                f"gains.{self.joint}",
                f"= {np.round(gains, 6).tolist()} would make the loop unstable: linearised "
                f"growth rate {rate:.3g} 1/s is outside the allowed range "
                f"(-inf, {self.max_growth:g}] (safety.max_growth_rate)",
            )

    def hold(self, stamp: int, y: float, r: float) -> None:
        """ESTOP: answer with u = 0, the controller held at rest at ``y`` (no windup)."""
        self.ctrl.reset(y)
        self.send_command(stamp, 0.0)
        if self.steps % self.state_every == 0:
            # the reference in use is the hold position: r = y, every term 0
            self.publish_controller_state((stamp * 1e-9, y, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        self.forget_references(stamp)

    def on_safety_state(self, msg: String) -> None:
        """Follow the plant's ``/exo/safety_state``."""
        try:
            state = SafetyState(msg.data)
        except ValueError:
            self.drops.record(
                topics.SAFETY_STATE, Verdict(False, DropReason.MALFORMED, repr(msg.data))
            )
            return
        if self.estop is not None and self.estop.holds(state):
            return  # our own e-stop request is not seen by the supervisor yet: stay stopped
        self.modes.follow(state)

    def request_estop(self, why: str) -> None:
        """Go to the safe state at once and ask the supervisor for a graph-wide e-stop
        (hosted: in memory; else ``/exo/estop``, retried until served,
        :class:`~exo_ros.nodes.estop_client.EstopRequest`)."""
        self.modes.estop()
        self.estop_requests += 1
        if self.estop_hook is not None:
            self.estop_hook(f"{self.get_name()}: {why}")
        elif self.estop is not None:
            self.estop.request(why)

    def check_staleness(self) -> None:
        """Real time: report once when no joint state came for ``safety.state_timeout``."""
        if self.guard.state_dog.last is None:
            return
        self.guard.state_fresh(time.monotonic())
        new = self.guard.latch.take_new()
        if new:
            self.publish_faults(new)

    # -- diagnostics ----------------------------------------------------------------------
    def make_status(self):
        """Diagnostics: gains and limits in use, step counts."""
        gains = self.ctrl.gains.as_array().tolist()
        values: dict[str, Any] = dict(zip(GAIN_NAMES, gains, strict=True))
        values.update(
            joint=self.joint,
            u_min=self.config.u_min,
            u_max=self.config.u_max,
            anti_windup=self.config.anti_windup,
            steps=self.steps,
            saturated_steps=self.saturated_steps,
            dropped_messages=sum(self.dropped.values()),
            safety_state=str(self.modes.state),
            reference_clamped=self.ref_clamped,
            reference_rate_limited=self.guard.limiter.n_rate_limited,
            stale_states=self.stale_states,
            estop_requests=self.estop_requests,
            estop_request=self.estop.status() if self.estop is not None else "in memory",
            loop_growth_rate=self.current_growth_rate(),
            stability_check=self.stability_check_text(),
            faults_latched=len(self.guard.latch),
        )
        msg = "running" if self.steps else "waiting for state and reference"
        level = convert.LEVEL_OK
        if len(self.guard.latch):  # ERROR for a tracking fault, WARN for a stale state
            level = int(self.guard.latch.level)
            msg = "; ".join(f.message() for f in self.guard.latch.active)
        elif not self.modes.active:
            level, msg = convert.LEVEL_WARN, "ESTOP: output held at zero"
        return [self.status(level, msg, values)]


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"= {value!r} must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(name, f"= {v} must be finite (no NaN or inf)")
    return v


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``pid_controller``."""
    name = _node_name_from_args(args)
    return run_node(lambda: PIDControllerNode(name), args, "pid_controller", "joint PID node")


if __name__ == "__main__":
    raise SystemExit(main())
