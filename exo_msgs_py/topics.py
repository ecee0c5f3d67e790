"""Topic, service, node and parameter names, and joint names per robot.

This module is the single place where names of the node graph are spelled. Every node, the
recorder, the tuner, the launcher and the tests import them from here (see
``exo_msgs_py/README.md`` for the full message contract).
"""

from __future__ import annotations

from exo_sim.errors import ConfigError, check_choice
from exo_sim.pid import GAIN_NAMES  # the gain vector layout, defined with the PID law

# --- topics -------------------------------------------------------------------------------
CLOCK = "/clock"
JOINT_STATES = "/joint_states"
REFERENCE = "/exo/reference"
DIAGNOSTICS = "/diagnostics"
#: ``std_msgs/String`` RUNNING | ESTOP | RAMP_IN, latched (docs/safety.md).
SAFETY_STATE = "/exo/safety_state"
#: ``std_msgs/String`` URDF, transient local (as ``robot_state_publisher``); plant_sim.
ROBOT_DESCRIPTION = "/robot_description"
#: ``tf2_msgs/TFMessage``: derived in the bags from ``/joint_states`` (``exo_ros.bag.tf``);
#: tf2_msgs has no PyPI wheel, so no node publishes them.
TF = "/tf"
TF_STATIC = "/tf_static"

# --- services -----------------------------------------------------------------------------
ESTOP = "/exo/estop"
RESET = "/exo/reset"
TUNER_TUNE = "/tuner/tune"
TUNER_CANCEL = "/tuner/cancel"

# --- node names ---------------------------------------------------------------------------
PLANT_NODE = "plant_sim"
#: The safety supervisor (``exo_ros.nodes.safety_supervisor``): its own node, in the process
#: of the hardware node (``plant_sim``, or the control host), in both deployments.
SUPERVISOR_NODE = "safety_supervisor"
TRAJECTORY_NODE = "trajectory"
TUNER_NODE = "tuner"
RECORDER_NODE = "recorder"

# --- joint names per robot (order = exo_sim plant order) ---------------------------------
ROBOT_JOINTS: dict[str, tuple[str, ...]] = {
    "lle": ("left_hip", "left_knee", "right_hip", "right_knee"),
    "lle_leg": ("left_hip", "left_knee"),
    "rax1": ("j1", "j2"),
    "rax1_linear": ("j1", "j2"),
}
#: Robots the ``plant_sim`` node accepts (``lle_leg`` is an offline-only plant).
NODE_ROBOTS: tuple[str, ...] = ("lle", "rax1", "rax1_linear")
ALL_JOINTS: tuple[str, ...] = ("left_hip", "left_knee", "right_hip", "right_knee", "j1", "j2")

# --- parameter names ----------------------------------------------------------------------
PARAM_ROBOT = "robot"
PARAM_RATE_HZ = "rate_hz"
PARAM_MODE = "mode"
PARAM_JOINT = "joint"
PARAM_U_MIN = "u_min"
PARAM_U_MAX = "u_max"
PARAM_ANTI_WINDUP = "anti_windup"
#: The parameters of the ``safety_supervisor`` node (``exo_ros.nodes.safety_supervisor``);
#: the hardware node refuses them for itself, the launcher routes them to its section.
SUPERVISOR_PARAMETERS: tuple[str, ...] = (
    "safety.hard_margin",
    "safety.velocity_fault_factor",
    "safety.command_timeout",
    "safety.ramp_time",
    "safety.estop_on_fault",
    "safety.safe_stop",
)
MODES: tuple[str, ...] = ("lockstep", "realtime")
#: The ``trajectory`` node's ``mode`` (its reference kind, not the stepping mode).
TRAJECTORY_MODES: tuple[str, ...] = ("exercise", "gait", "gait_data")
DEFAULT_RATE_HZ = 1000.0
#: Largest control rate any node, the launcher or the tuner accepts, Hz; the allowed range of
#: ``rate_hz`` is ``(0, RATE_HZ_MAX]``.
RATE_HZ_MAX = 20000.0


def joint_names(robot: str) -> tuple[str, ...]:
    """Return the joint names of ``robot`` in plant order.

    Raises
    ------
    ConfigError
        If ``robot`` is unknown.
    """
    check_choice("robot", robot, ROBOT_JOINTS)
    return ROBOT_JOINTS[robot]


def robot_of_joint(joint: str) -> tuple[str, ...]:
    """Return the robots that have a joint called ``joint``."""
    return tuple(r for r, js in ROBOT_JOINTS.items() if joint in js)


def command_topic(joint: str) -> str:
    """Return ``/exo/<joint>/command`` (``sensor_msgs/JointState``, effort = input u)."""
    _check_joint(joint)
    return f"/exo/{joint}/command"


def controller_state_topic(joint: str) -> str:
    """Return ``/exo/<joint>/controller_state`` (``std_msgs/Float64MultiArray``)."""
    _check_joint(joint)
    return f"/exo/{joint}/controller_state"


def pid_node_name(joint: str) -> str:
    """Return the PID node name ``pid_<joint>``."""
    _check_joint(joint)
    return f"pid_{joint}"


def gain_param(joint: str, gain: str) -> str:
    """Return the parameter name ``gains.<joint>.<gain>``."""
    _check_joint(joint)
    check_choice("gain", gain, GAIN_NAMES)
    return f"gains.{joint}.{gain}"


def _check_joint(joint: str) -> None:
    if joint not in ALL_JOINTS:
        raise ConfigError("joint", f"= {joint!r} is not one of {', '.join(ALL_JOINTS)}")
