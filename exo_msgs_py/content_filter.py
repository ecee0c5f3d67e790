"""DDS content filters of the input topics, engaged under a flood (issue #17).

A flood of bad messages costs a Python node a take per message (about 0.1 ms, the brief's
round-trip figures), whatever the message holds: in the distributed graph the nodes took
about 26,000 flood messages per second on two cores, and lockstep ran at 0.09-0.12x its
clean rate. A DDS content filter (DDS 1.4 §2.2.2.3.3, the SQL subset of its Annex B) is evaluated
by Fast DDS in C++, on the writer's side when the writer can (the flooding process then pays
for it) and on the reader's side otherwise: a refused sample never reaches Python.

An input subscription of the distributed nodes has no filter until a flood:
``exo_ros.nodes.inputs.InputPort`` then makes the subscription again with the layout's
expression (when more than ``exo_msgs_py.inputs.FILTER_TRIGGER_DROPS`` messages of the topic
are dropped within ``FILTER_TRIGGER_WINDOW_S``), and again without one after
``FILTER_HOLD_S``. Not a filter that is always there and switched: a filtered reader costs
each writer an evaluation per sample in its publishing thread (Fast DDS 3.2 evaluates on the
writer's side when it can: a Python publish to five filtered readers took 75-90 us instead
of 16, measured), and with one the clean distributed lockstep fell to 698 steps/s in the
flood benchmark (874-1,160 without, the same day).
Nor ``set_content_filter`` on a plain subscription: rmw_fastrtps accepts it and does not
filter (checked).

What the filter refuses is never seen by the node: its sequence numbers show it as *lost*
(``sent = taken + dropped + lost``, per writer in ``lost_by_publisher``), not as dropped by
reason. Sequence lengths cannot be tested in the filter language (an index past the end
makes the whole expression false, so it cannot be negated), nor stamps against a moving
clock: oversize arrays and wrong stamps in the graph's layout still reach the node, which
drops them by its own rules (``exo_msgs_py.inputs``). A value is finite when it lies
strictly between -1e308 and 1e308 (NaN fails both comparisons; doubles beyond are refused
as well, and no joint of the graph comes near them). In Fast DDS 3.2 (checked) neither
``x BETWEEN a AND b`` nor ``x = x`` refuses NaN, and an index past the end of the struct's
*last* member (``effort[0]`` of an empty ``JointState``) makes the whole expression false
whatever else it says.
"""

from __future__ import annotations

from collections.abc import Sequence

#: Largest magnitude a filtered value may have.
LIMIT = "1e308"


def finite(field: str) -> str:
    """Filter clause: ``field`` is a finite double (NaN fails both comparisons)."""
    return f"{field} > -{LIMIT} AND {field} < {LIMIT}"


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


__all__ = ["LIMIT", "command", "finite", "joint_state", "reference"]
