"""Input budgets of the graph's nodes: how much work one input topic may cost per cycle.

Issue #17: a flood of bad messages on an input topic (``/exo/<joint>/command``,
``/joint_states``, ``/exo/reference``) must never starve the control loop. Every input
subscription of a node (``exo_ros.nodes.inputs.InputPort``) follows these rules, in this
order, for each message it takes (``docs/safety.md``, "Bad-input floods"):

1. *Size*: a message longer than :data:`MAX_INPUT_BYTES` is dropped before it is parsed
   (reason ``oversize``). The graph's messages carry at most a few joints: the largest
   valid one (an LLE ``JointState`` with four joints) is under 200 bytes; 8 KiB leaves room
   for frame ids, other publishers' padding and multi-point references.
2. *Control path first*: a message in the exact layout of the graph's own publisher
   (``exo_msgs_py.fastcdr`` ``match``) is used at once, whatever the budget.
3. *Budget*: any other message takes the slow path (parse, then ``exo_msgs_py.validation``);
   at most :data:`SLOW_PATH_BUDGET` of them per topic per control cycle (a step of the node,
   or one control period of wall time, whichever comes first). The rest of the cycle's
   slow-path messages are dropped unparsed (reason ``over_budget``).
4. *Stamps*: a message whose stamp does not fit the receiver's schedule (older than the
   newest one it used, more than :data:`MAX_STAMP_LEAD_S` ahead of it, or ahead of the wall
   clock by more than that: :func:`from_the_future`) is dropped (reason ``wrong_stamp``).
   Lockstep stamps are sim time from 0, real-time stamps the wall clock's schedule: neither
   is ever ahead of the wall clock, so the first message a node takes cannot lock it onto a
   stamp years ahead. The lead check against the newest stamp used applies to lockstep
   (sim-time) schedules only: real-time stamps are bounded by the wall clock already, and a
   restarted real-time plant's first stamps are later than the last one used by the gap.

5. *Content filter under a flood*: more than :data:`FILTER_TRIGGER_DROPS` drops of one topic
   (for the :data:`FILTER_TRIGGER_REASONS`) within :data:`FILTER_TRIGGER_WINDOW_S` switch
   the topic's DDS content filter on for
   :data:`FILTER_HOLD_S` (``exo_msgs_py.content_filter``): Fast DDS then refuses, before
   Python, what is not in the graph's layout with finite values (NaN, inf, wrong names,
   empty messages), counted as lost. Oversize arrays and wrong stamps still pass to rules
   1-4.

The reader of an input subscription is best effort (a lost sample never holds the next
one, as a reliable reader's in-order delivery does: under a flood that made the lockstep
graph crawl), with a history of :data:`INPUT_DEPTH` samples (lockstep) or
:data:`REALTIME_INPUT_DEPTH` (real-time PID readers): what a flood pushes out of it before
the node takes it is *lost*, and counted exactly from the publication sequence numbers
(``sent = taken + dropped + lost`` per topic in ``/diagnostics``).
"""

from __future__ import annotations

from exo_msgs_py.validation import DropReason

#: Longest input message taken to the parser, bytes (longer: dropped as ``oversize``).
MAX_INPUT_BYTES = 8192
#: Slow-path (non-template) messages validated per input topic per control cycle.
SLOW_PATH_BUDGET = 8
#: Reader history of an input subscription, samples (lockstep, and the plant's commands).
INPUT_DEPTH = 100
#: Reader history of the real-time PID's inputs (it acts on the newest state).
REALTIME_INPUT_DEPTH = 8
#: A stamp more than this ahead of the newest one used is dropped as ``wrong_stamp``, s.
MAX_STAMP_LEAD_S = 1.0
#: A flood: more than this many messages of one input topic dropped within
#: :data:`FILTER_TRIGGER_WINDOW_S` switch its DDS content filter on
#: (``exo_msgs_py.content_filter``; the graph's own publishers cause no drops).
FILTER_TRIGGER_DROPS = 20
#: The window of :data:`FILTER_TRIGGER_DROPS`, s (more than 200 drops/s, or a burst).
FILTER_TRIGGER_WINDOW_S = 0.1
#: The drop reasons :data:`FILTER_TRIGGER_DROPS` counts: bad content, and any message past
#: the budget. Not the schedule's (``stale``, ``wrong_stamp``: a loaded real-time graph
#: drops its own late samples so, and the filter could not refuse them) nor ``foreign``.
FILTER_TRIGGER_REASONS = frozenset(DropReason) - {
    DropReason.STALE, DropReason.WRONG_STAMP, DropReason.FOREIGN}
#: s an input's content filter stays on once a flood switched it on; then it is off until
#: the drops exceed the trigger again. Switched on again within one hold of the switch off
#: (the flood lasts), it holds twice as long, up to :data:`FILTER_HOLD_MAX_S`.
FILTER_HOLD_S = 5.0
#: Longest hold of a content filter, s.
FILTER_HOLD_MAX_S = 60.0


def from_the_future(stamp_ns: int, now_ns: int | None = None) -> bool:
    """True if ``stamp_ns`` is more than :data:`MAX_STAMP_LEAD_S` ahead of the wall clock
    ``now_ns`` (default ``time.time_ns()``): no publisher of the graph stamps so."""
    if now_ns is None:
        import time

        now_ns = time.time_ns()
    return stamp_ns - now_ns > MAX_STAMP_LEAD_S * 1e9


__all__ = [
    "FILTER_HOLD_MAX_S",
    "FILTER_HOLD_S",
    "FILTER_TRIGGER_DROPS",
    "FILTER_TRIGGER_REASONS",
    "FILTER_TRIGGER_WINDOW_S",
    "from_the_future",
    "INPUT_DEPTH",
    "MAX_INPUT_BYTES",
    "MAX_STAMP_LEAD_S",
    "REALTIME_INPUT_DEPTH",
    "SLOW_PATH_BUDGET",
]
