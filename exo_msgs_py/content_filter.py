"""DDS content filters of the input topics, engaged under a flood (issue #17).

A flood of bad messages costs a Python node a take per message (about 0.1 ms, the brief's
round-trip figures), whatever the message holds: in the distributed graph the nodes took
about 26,000 flood messages per second on two cores, and lockstep ran at 0.12x its clean
rate. A DDS content filter (DDS 1.4 §2.2.2.3.3, the SQL subset of its Annex B) is evaluated
by Fast DDS in C++, on the writer's side when the writer can (the flooding process then pays
for it) and on the reader's side otherwise: a refused sample never reaches Python.

Every input subscription of the distributed nodes is created with the filter switched off
(:data:`OFF_EXPRESSION` with :data:`OFF_PARAMETERS`: true for every sample);
``exo_ros.nodes.inputs.InputPort`` switches it on (the layout's expression) when the topic's
slow-path budget overflows, and off again after ``exo_msgs_py.inputs.FILTER_HOLD_S``. The
subscription must be created with a filter: rmw_fastrtps accepts ``set_content_filter`` on a
subscription created without one, but does not filter (checked). Switching the expression
of a filtered subscription takes effect (checked); switching only a parameter of one
expression ("stamp >= %0 OR (layout)") does not do: Fast DDS 3.2 refuses every sample whose
*last* member is shorter than an index the expression reads (``effort[0]`` of an empty
``JointState``), whatever the rest of the expression says (checked), so the "off" form of
the command filter would refuse empty commands.

What the filter refuses is never seen by the node: its sequence numbers show it as *lost*
(``sent = taken + dropped + lost``, per writer in ``lost_by_publisher``), not as dropped by
reason. Sequence lengths cannot be tested in the filter language (an index past the end
makes the whole expression false, so it cannot be negated), nor stamps against a moving
clock: oversize arrays and wrong stamps in the graph's layout still reach the node, which
drops them by its own rules (``exo_msgs_py.inputs``). NaN fails every comparison, and
``BETWEEN`` lets it through in Fast DDS 3.2 (checked), so a value is finite when it equals
itself and lies strictly between -1e308 and 1e308 (doubles beyond are refused as well; no
joint of the graph comes near them).
"""

from __future__ import annotations

from collections.abc import Sequence

#: The filter switched off: true for every sample (``int32`` seconds are never below).
OFF_EXPRESSION = "header.stamp.sec >= %0"
#: Its parameter: the smallest ``int32``.
OFF_PARAMETERS = ("-2147483648",)
#: Largest magnitude a filtered value may have.
LIMIT = "1e308"


def finite(field: str) -> str:
    """Filter clause: ``field`` is a finite double (NaN fails ``field = field``)."""
    return f"{field} = {field} AND {field} > -{LIMIT} AND {field} < {LIMIT}"


def joint_state(joints: Sequence[str], used: Sequence[str],
                fields: Sequence[str] = ("position", "velocity")) -> str:
    """A ``sensor_msgs/JointState`` with ``joints`` in this order (the graph's layout), whose
    ``fields`` are finite for the ``used`` joints.

    Parameters
    ----------
    joints : sequence of str
        The names in the publisher's order (the robot's joints; one joint for a command).
    used : sequence of str
        The joints the reader takes values of (a subset of ``joints``).
    fields : sequence of str
        ``position``, ``velocity`` and/or ``effort``.
    """
    clauses = [f"name[{k}] = '{j}'" for k, j in enumerate(joints)]
    for j in used:
        k = list(joints).index(j)
        clauses += [finite(f"{f}[{k}]") for f in fields]
    return " AND ".join(clauses)


def command(joint: str) -> str:
    """A command on ``/exo/<joint>/command``: ``name = [joint]``, a finite ``effort[0]``."""
    return joint_state([joint], [joint], ("effort",))


def reference(joints: Sequence[str], used: Sequence[str]) -> str:
    """A ``trajectory_msgs/JointTrajectory`` on ``/exo/reference`` with ``joints`` in order
    and a finite first-point position for the ``used`` joints."""
    clauses = [f"joint_names[{k}] = '{j}'" for k, j in enumerate(joints)]
    clauses += [finite(f"points[0].positions[{list(joints).index(j)}]") for j in used]
    return " AND ".join(clauses)


__all__ = ["LIMIT", "OFF_EXPRESSION", "OFF_PARAMETERS", "command", "finite", "joint_state",
           "reference"]
