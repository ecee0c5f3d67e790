"""``safety_supervisor``: the safety supervisor as its own rclpy node (docs/safety.md).

A thin ROS layer over :class:`exo_sim.safety.PlantSupervisor` (limits, command watchdogs,
e-stop, fault latch, ramp-in) and :class:`exo_sim.safe_stop.SafeStop` (the input in ESTOP):
the laws are in :mod:`exo_sim`, this node gives them a name, parameters, parameter services,
the services ``/exo/estop`` and ``/exo/reset``, the topic ``/exo/safety_state`` and a
``/diagnostics`` status of its own.

It sits between the controllers and the hardware in both deployments and runs in the
hardware node's process and executor, never behind a DDS hop: the hardware node
(:class:`exo_ros.nodes.plant_sim.PlantSimNode`, in ``ros2 run exo_ros plant_sim`` and in the
control host) builds it and calls :meth:`SafetySupervisorNode.filter` once per control
step, between the controllers' input and ``HardwareInterface.write``. It keeps its name
(``exo_msgs_py.topics.SUPERVISOR_NODE``) under a ``-r __node:=...`` of the hardware node's
process; a params file section ``safety_supervisor:`` and the process's global ``-p`` reach
it.

Parameters
----------
safety.hard_margin : float
    rad beyond the ROM before a ``hard_limit`` fault (default 0.15, [0, 10]). Settable at
    run time (from the next step; a joint already outside a tightened band faults there).
safety.velocity_fault_factor : float
    Measured ``|dq| > factor * v_max`` is a ``velocity_limit`` fault (default 2, [1, 100]).
    Settable at run time.
safety.command_timeout : float
    Real time, distributed: s after which a joint without a fresh command gets zero input
    (0 = default: 5 control periods, at least 40 ms; [0, 60]). A joint without a command
    for a further 0.25 s puts the graph in ESTOP. Settable at run time. Lockstep and the
    control host have no command watchdog (the setting is kept, without effect).
safety.ramp_time : float
    s of input ramp-in after ``/exo/reset`` (default 1, [0, 60]). Settable at run time:
    from the next reset.
safety.estop_on_fault : bool
    An ERROR fault puts the graph in ESTOP until ``/exo/reset`` (default true). Read-only:
    the fault policy of a run is fixed at start.
safety.safe_stop : str
    The input in ESTOP (``exo_sim.safe_stop``): ``damping`` (default) or ``short``.
    Read-only (its gains are computed at start, 0.1-1 s of linear algebra).

A set outside the range, of the wrong type or of a read-only parameter is refused with the
reason (``ros2 param set`` prints it). The hardware node refuses, at start, one of these
parameters given to itself only (its params file section): ``safety_supervisor`` would not
get it, and a safety setting lost is dangerous (:func:`check_moved_parameters`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from exo_msgs_py import convert, qos, topics
from exo_ros.hardware.topic import HARDWARE_JOINT
from exo_ros.nodes.common import ExoNode, _as_float_value
from exo_sim.errors import ConfigError, check_range
from exo_sim.safe_stop import DEFAULT_SAFE_STOP, SAFE_STOP_MODES, SafeStop, supervised_values
from exo_sim.safety import (
    DEFAULT_HARD_MARGIN,
    DEFAULT_RAMP_TIME,
    DEFAULT_VELOCITY_FAULT_FACTOR,
    JointSafetyLimits,
    PlantSupervisor,
    SafetyConfig,
)

#: The settable parameters: name -> (default, lo, hi, description).
TUNABLE: dict[str, tuple[float, float, float, str]] = {
    "safety.hard_margin": (DEFAULT_HARD_MARGIN, 0.0, 10.0, "rad beyond the ROM: fault"),
    "safety.velocity_fault_factor": (
        DEFAULT_VELOCITY_FAULT_FACTOR, 1.0, 100.0, "measured |dq| > factor * v_max: fault"
    ),
    "safety.command_timeout": (0.0, 0.0, 60.0, "s, real time (0 = 5 periods, >= 40 ms)"),
    "safety.ramp_time": (DEFAULT_RAMP_TIME, 0.0, 60.0, "s"),
}
#: Fixed at start (``ros2 param set`` refuses them).
READ_ONLY = ("safety.estop_on_fault", "safety.safe_stop")
#: Every parameter of the supervisor node (the contract's list: the hardware node refuses
#: them for itself).
SUPERVISOR_PARAMETERS = topics.SUPERVISOR_PARAMETERS


def supervisor_limits(
    joint_limits: Sequence[Any], hard_margin: float, velocity_fault_factor: float
) -> list[JointSafetyLimits]:
    """The supervisor's per-joint limits from the hardware's ``JointLimits`` (rad, rad/s)."""
    return [
        JointSafetyLimits.from_joint_limits(
            lim, hard_margin=hard_margin, velocity_fault_factor=velocity_fault_factor
        )
        for lim in joint_limits
    ]


def supervisor_config(
    rate_hz: float, command_timeout: float, ramp_time: float, estop_on_fault: bool
) -> SafetyConfig:
    """The supervisor's settings (``command_timeout`` 0 = the default for ``rate_hz``)."""
    kw = {"command_timeout": command_timeout} if command_timeout > 0.0 else {}
    return SafetyConfig.for_rate(rate_hz, ramp_time=ramp_time, estop_on_fault=estop_on_fault,
                                 **kw)


def moved_parameters(
    hardware_overrides: Mapping[str, Any], supervisor_overrides: Mapping[str, Any]
) -> list[str]:
    """Supervisor parameters the hardware node was given that the supervisor was not given
    with the same value (its own params file section: a setting that would be lost).

    A global ``-p`` or a ``/**`` section reaches both nodes with the same value: not moved.
    The values are ``rclpy.parameter.Parameter`` s (the nodes' ``_parameter_overrides``).
    """
    out = []
    for name in SUPERVISOR_PARAMETERS:
        if name in hardware_overrides:
            theirs = supervisor_overrides.get(name)
            if theirs is None or theirs.value != hardware_overrides[name].value:
                out.append(name)
    return out


def check_moved_parameters(hardware: Any, supervisor: Any) -> None:
    """Refuse (``ConfigError``) the supervisor parameters given to the hardware node only.

    ``hardware``, ``supervisor``: the two rclpy nodes (their ``_parameter_overrides``).
    """
    moved = moved_parameters(hardware._parameter_overrides, supervisor._parameter_overrides)
    if not moved:
        return
    name, new = hardware.get_name(), supervisor.get_name()
    raise ConfigError(
        f"{name}.{moved[0]}",
        f"is a parameter of the {new} node, not of {name}: move it to the params file "
        f"section '{new}:' (or give it with -p to the whole process); a safety setting is "
        "never ignored" + (f" (also: {', '.join(moved[1:])})" if len(moved) > 1 else ""),
    )


class SafetySupervisorNode(ExoNode):
    """The safety supervisor node (see the module docstring).

    Parameters
    ----------
    plant : exo_sim plant
        The model of the hardware: its ``limits`` (one ``JointLimits`` per joint) and, for
        the ``damping`` safe stop, its dynamics.
    rate_hz : float
        Control rate, Hz.
    watchdogs : bool
        Run the command watchdogs (real time, distributed: commands come over DDS).
    positions : callable
        ``() -> q``: the hardware's current positions, rad (``/exo/reset`` checks them and
        ramps in from them).
    sim_time : callable
        ``() -> t``: the time of the current step, s (stamps of e-stops and resets).
    joint_limits : sequence, optional
        The hardware's ``JointLimits`` (default ``plant.limits``).
    hardware : rclpy Node, optional
        The hardware node that builds this one: a supervisor parameter given to it only is
        refused (``ConfigError``, :func:`moved_parameters`), before anything starts.
    """

    def __init__(
        self,
        plant: Any,
        rate_hz: float,
        *,
        watchdogs: bool,
        positions: Callable[[], Sequence[float]],
        sim_time: Callable[[], float],
        joint_limits: Sequence[Any] | None = None,
        hardware: Any = None,
        hosted: bool = False,
        **kw: Any,
    ) -> None:
        # a local remapping wins over the process's: ``-r __node:=x`` given to the hardware
        # node's process does not rename this one; its params still reach it (global -p,
        # its own params file section, /**)
        kw.setdefault("cli_args", ["--ros-args", "-r", f"__node:={topics.SUPERVISOR_NODE}"])
        super().__init__(topics.SUPERVISOR_NODE, hosted=hosted, **kw)
        if hardware is not None:
            try:
                check_moved_parameters(hardware, self)
            except ConfigError:
                self.destroy_node()
                raise
        self.rate_hz = float(rate_hz)
        self.positions = positions
        self.sim_time = sim_time
        self.joint_limits = tuple(plant.limits if joint_limits is None else joint_limits)
        self.settings = {
            name: self.param_float(name, default, lo, hi, desc)
            for name, (default, lo, hi, desc) in TUNABLE.items()
        }
        self.estop_on_fault = self.param("safety.estop_on_fault", True, "fault -> ESTOP",
                                         read_only=True)
        if not isinstance(self.estop_on_fault, bool):
            raise ConfigError("safety.estop_on_fault", f"= {self.estop_on_fault!r} is not a bool")
        mode = self.param("safety.safe_stop", DEFAULT_SAFE_STOP,
                          f"input in ESTOP ({', '.join(SAFE_STOP_MODES)})", read_only=True)
        if mode not in SAFE_STOP_MODES:
            raise ConfigError("safety.safe_stop",
                              f"= {mode!r} is not one of {', '.join(SAFE_STOP_MODES)}")
        self.safe_stop = SafeStop.for_plant(plant, 1.0 / self.rate_hz, mode)
        limits, config = self._build(self.settings)
        self.watchdogs = bool(watchdogs)
        self.supervisor = PlantSupervisor(limits, config, watchdogs=self.watchdogs)
        #: held by every caller of the supervisor (the step, the services, the diagnostics)
        self.lock = threading.Lock()

        self.pub_safety = self.create_publisher(String, topics.SAFETY_STATE, qos.SAFETY_STATE_QOS)
        self._published_state = ""
        self._published_enum = None
        self.publish_safety_state()
        self.create_service(Trigger, topics.ESTOP, self.on_estop)
        self.create_service(Trigger, topics.RESET, self.on_reset)
        self.add_on_set_parameters_callback(self.check_parameters)
        self.add_post_set_parameters_callback(self.apply_parameters)
        self.start_diagnostics(self.make_status)
        self.get_logger().info(
            f"safe stop {mode}, estop_on_fault {self.estop_on_fault}, command watchdogs "
            + ("on" if self.watchdogs else "off")
            + ", " + ", ".join(f"{k} = {v:g}" for k, v in self.settings.items())
        )

    # -- parameters -------------------------------------------------------------------------
    def _build(self, settings: Mapping[str, float]) -> tuple[list[JointSafetyLimits],
                                                             SafetyConfig]:
        limits = supervisor_limits(self.joint_limits, settings["safety.hard_margin"],
                                   settings["safety.velocity_fault_factor"])
        config = supervisor_config(self.rate_hz, settings["safety.command_timeout"],
                                   settings["safety.ramp_time"], self.estop_on_fault)
        return limits, config

    def parameter_candidate(self, params: list[Parameter]) -> dict[str, float]:
        """The settings after ``params``; raise ``ConfigError`` naming a bad one."""
        settings = dict(self.settings)
        for p in params:
            if p.name in READ_ONLY and p.value != self.get_parameter(p.name).value:
                raise ConfigError(p.name, "is read-only (restart the node to change it)")
            if p.name in TUNABLE:
                _, lo, hi, _ = TUNABLE[p.name]
                value = _as_float_value(p.name, p.value, 0.0)
                settings[p.name] = float(check_range(p.name, value, lo, hi))
        self._build(settings)  # the laws' own checks
        return settings

    def apply_parameters(self, params: list[Parameter]) -> None:
        """Apply an accepted update to the running supervisor (between two steps)."""
        settings = self.parameter_candidate(params)
        if settings == self.settings:
            return
        limits, config = self._build(settings)
        with self.lock:
            self.supervisor.reconfigure(limits, config)
        self.settings = settings
        self.get_logger().info(
            "parameters updated: " + ", ".join(
                f"{p.name} = {p.value}" for p in params if p.name in TUNABLE)
        )

    # -- the step (the hardware node calls it once per control period) ----------------------
    def filter(self, t: float, q, dq, u: list, now: float, hw_faults=None) -> list:
        """The safe input of one step: what the hardware node writes.

        The hardware's own faults first (``hw_faults``: this input is then already safe),
        then the supervisor's checks (limits, watchdogs, mode, ramp-in) and, in ESTOP, the
        safe stop (:func:`exo_sim.safe_stop.supervised_values`); zero input while a
        hardware fault is latched (a faulted hardware state cannot be trusted: not the
        damping law on its velocity). New faults go to ``/diagnostics`` once, a new mode to
        ``/exo/safety_state``.

        Parameters
        ----------
        t : float
            Time of the state, s.
        q, dq : sequence of float
            Measured positions (rad) and velocities (rad/s).
        u : list of float
            The controllers' inputs (not modified).
        now : float
            ``time.monotonic()``, s (command watchdogs).
        hw_faults : list of Fault, optional
            Faults the hardware reported since the last step.

        Returns
        -------
        list of float
            The input to write, one per joint.
        """
        sup = self.supervisor
        with self.lock:
            if hw_faults:
                sup.raise_faults(hw_faults)
            u = supervised_values(sup, self.safe_stop, t, q, dq, u, now)
            latch = sup.latch
            if len(latch) and latch.is_latched(joint=HARDWARE_JOINT):
                u = [0.0] * len(u)
            new = latch.take_new() if latch.has_new else None
        if new:
            self.publish_faults(new)
        if sup.machine.state is not self._published_enum:
            self.publish_safety_state()
        return u

    def on_command(self, joint: str, now: float) -> None:
        """A valid command for ``joint`` arrived at ``now`` (``time.monotonic``, s)."""
        self.supervisor.on_command(joint, now)

    # -- e-stop / reset ---------------------------------------------------------------------
    def publish_safety_state(self) -> None:
        """Publish ``/exo/safety_state`` when it changed."""
        self._published_enum = self.supervisor.state
        state = str(self._published_enum)
        if state != self._published_state:
            self._published_state = state
            self.pub_safety.publish(String(data=state))
            self.get_logger().info(f"safety state: {state}")

    def estop(self, detail: str) -> tuple[bool, str]:
        """Enter ESTOP now (the service, or a hosted controller); report the fault."""
        with self.lock:
            ok, message = self.supervisor.estop(detail, self.sim_time())
            new = self.supervisor.latch.take_new()
        self.publish_faults(new)
        self.publish_safety_state()
        return ok, message

    def on_estop(self, request: Trigger.Request, response: Trigger.Response):
        """``/exo/estop``: the safe stop on every joint until ``/exo/reset``."""
        response.success, response.message = self.estop(f"service {topics.ESTOP}")
        return response

    def on_reset(self, request: Trigger.Request, response: Trigger.Response):
        """``/exo/reset``: clear the faults, ramp in from the current position."""
        q = self.positions()
        with self.lock:
            ok, message = self.supervisor.reset(self.sim_time(), q)
        self.get_logger().info(message) if ok else self.get_logger().warning(message)
        self.publish_safety_state()
        response.success, response.message = ok, message
        return response

    # -- diagnostics ------------------------------------------------------------------------
    def make_status(self):
        """Diagnostics: the safety state, the fault counts, the settings; ERROR while a
        fault is latched."""
        values: dict[str, object] = {
            "sim_time": self.sim_time(),
            "safe_stop": self.safe_stop.mode,
            "estop_on_fault": self.estop_on_fault,
            "command_watchdogs": self.watchdogs,
        }
        values.update(self.settings)
        with self.lock:
            values.update(self.supervisor.diagnostic_values(time.monotonic()))
            latched = self.supervisor.latch.active
            state = self.supervisor.state
        level, message = convert.LEVEL_OK, str(state)
        if latched:  # the status stays ERROR while faults are latched
            level = convert.LEVEL_ERROR
            message = f"{state}: " + "; ".join(f.message() for f in latched)
        return [self.status(level, message, values)]


__all__ = [
    "READ_ONLY",
    "SUPERVISOR_PARAMETERS",
    "TUNABLE",
    "SafetySupervisorNode",
    "check_moved_parameters",
    "moved_parameters",
    "supervisor_config",
    "supervisor_limits",
]
