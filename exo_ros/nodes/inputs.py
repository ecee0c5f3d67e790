"""Bounded, exactly counted input subscriptions (issue #17: a bad-input flood).

:class:`InputPort` is every input topic of the graph's nodes (the plant's commands, the
PID's ``/joint_states`` and ``/exo/reference``, the trajectory's ``/joint_states``, the
control host's foreign-command watch). The rules are those of :mod:`exo_msgs_py.inputs`:
oversized messages are dropped unparsed, the graph's own layout takes the fast path at once,
other messages are validated within a per-cycle budget and dropped unparsed beyond it,
stamps that do not fit the receiver's schedule are dropped.

Exact accounting (``docs/safety.md``): DDS numbers the samples of each writer 1, 2, 3, ...
and rmw hands the number and the writer's GUID to the reader with each sample (rclpy's
message info: ``publication_sequence_number``, ``publisher_gid``). :class:`PublicationLedger`
keeps, per writer, the highest number taken and how many were taken, so that

``sent = taken + dropped + lost``

holds exactly per topic: ``sent`` is what the writers wrote (their highest sequence number),
``taken`` what the node used, ``dropped`` what it refused, ``lost`` what never reached it
(overwritten in the reader's keep-last history by a flood, written before the reader matched,
or lost in transport). Fast DDS 3.2 does not raise the DDS sample-lost event for a sample
overwritten in a keep-last reader history (checked: 495 of 500 samples overwritten, no
event), so the event cannot give this count; the ledger does, and no event handler is
installed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.subscription import Subscription

from exo_msgs_py.inputs import (
    FILTER_HOLD_MAX_S,
    FILTER_HOLD_S,
    FILTER_TRIGGER_DROPS,
    FILTER_TRIGGER_REASONS,
    FILTER_TRIGGER_WINDOW_S,
    MAX_INPUT_BYTES,
    SLOW_PATH_BUDGET,
)
from exo_msgs_py.validation import DroppedMessage, DropReason, Verdict, verdict_of

__all__ = ["InputPort", "PublicationLedger", "gid_bytes", "with_message_info"]


def gid_bytes(info: Any) -> bytes | None:
    """The publisher GUID of a message info dict as ``bytes`` (None if rmw gives none)."""
    if not info:
        return None
    gid = info.get("publisher_gid")
    if gid is None:
        return None
    data = gid.get("data") if isinstance(gid, dict) else gid
    return bytes(data) if data is not None else None


class PublicationLedger:
    """Per-writer sequence numbers of one topic's samples, for exact loss counting.

    ``see(info)`` once per taken sample. A sample without a sequence number (an rmw that
    does not report one) is counted as ``unsequenced``: then ``lost`` is a lower bound.
    """

    def __init__(self) -> None:
        self.high: dict[bytes, int] = {}  # writer GUID -> highest sequence number taken
        self.seen: dict[bytes, int] = {}  # writer GUID -> samples taken
        self.unsequenced = 0

    def see(self, info: Any) -> None:
        gid = gid_bytes(info)
        seq = info.get("publication_sequence_number") if info else None
        if gid is None or seq is None or seq <= 0:
            self.unsequenced += 1
            return
        if seq > self.high.get(gid, 0):
            self.high[gid] = seq
        self.seen[gid] = self.seen.get(gid, 0) + 1

    @property
    def sent(self) -> int:
        """Samples the writers wrote (sum of their highest sequence numbers)."""
        return sum(self.high.values()) + self.unsequenced

    @property
    def received(self) -> int:
        """Samples taken from the reader."""
        return sum(self.seen.values()) + self.unsequenced

    @property
    def lost(self) -> int:
        """Samples written but never taken (sent - received)."""
        return self.sent - self.received

    def lost_by_publisher(self, most: int = 4) -> str:
        """``"<guid>: lost of sent, ..."`` for the ``most`` writers that lost the most
        samples (the GUID in hex, as ``ros2 topic info -v`` prints it); "" if none lost."""
        rows = sorted(((self.high[g] - self.seen.get(g, 0), self.high[g], g)
                       for g in self.high), reverse=True)
        return ", ".join(f"{g.hex('.', 4)}: {n} of {sent}"
                         for n, sent, g in rows[:most] if n > 0)


def with_message_info(sub: Subscription) -> bool:
    """Make ``sub`` hand its callback the message info too; False if rclpy cannot.

    rclpy 9.1's EventsExecutor fails ("null argument to internal routine") on a
    two-argument subscription callback; with the callback type set to ``WithMessageInfo``
    on a one-argument callback it calls ``callback((msg, info))``, while
    ``SingleThreadedExecutor`` calls ``callback(msg, info)``: :meth:`InputPort.on_message`
    takes both forms.
    """
    kind = getattr(Subscription, "CallbackType", None)
    if kind is None or not hasattr(sub, "_callback_type"):
        return False
    sub._callback_type = kind.WithMessageInfo
    return True


class InputPort:
    """One input topic of a node: raw subscription, size check, fast path, budget, counts.

    Parameters
    ----------
    node : ExoNode
        Owner (its ``drops``, ``dropped``, logger and context are used).
    msg_type : type
        ROS message type of the topic.
    topic : str
        Topic name.
    fast : callable ``bytes -> value | None``
        The graph's own layout (certainly valid) -> the value for ``handle``; else None.
    parse : callable ``bytes -> view``
        Builds a view with the message's fields (``exo_msgs_py.fastcdr.parse_*``).
    validate : callable ``view -> value | None``
        Raises ``ConfigError`` / ``DroppedMessage`` (or returns None) to drop.
    handle : callable ``value -> None``
        Uses the value; may raise ``DroppedMessage`` (e.g. a wrong stamp) to drop it.
    qos_profile : QoSProfile
        The subscription's QoS (its depth bounds the backlog a flood can build).
    period_ns : int
        Control period, ns: the budget is renewed at least this often (and at every
        :meth:`new_cycle`).
    budget : int
        Slow-path messages per cycle (``exo_msgs_py.inputs.SLOW_PATH_BUDGET``).
    max_bytes : int
        Longest message parsed (``exo_msgs_py.inputs.MAX_INPUT_BYTES``).
    ignore : callable ``gid -> bool``, optional
        Messages of writers for which it is True are not this port's input (the control
        host's own command publishers): counted in ``own`` only.
    sub_node : rclpy Node, optional
        The node that owns the subscription (default ``node``). The control host's
        foreign-command watch uses one that no executor serves: its messages are taken
        only by :meth:`poll`, a bounded batch per cycle, not one callback per message.
    content_filter : str, optional
        DDS filter expression of the graph's own layout (the encoder's
        ``content_filter()``, ``exo_msgs_py.content_filter``). The subscription is created
        without it; when more than :data:`exo_msgs_py.inputs.FILTER_TRIGGER_DROPS` messages
        (of the ``FILTER_TRIGGER_REASONS``) are dropped within
        :data:`exo_msgs_py.inputs.FILTER_TRIGGER_WINDOW_S` (a flood) it is made again with
        the filter, and again without after the hold (:meth:`switch_filter`), so that the
        flood's samples that the filter refuses never reach Python (counted as lost).
        None: never a filter.
    """

    def __init__(
        self,
        node: Any,
        msg_type: type,
        topic: str,
        *,
        fast: Callable[[bytes], Any | None],
        parse: Callable[[bytes], Any],
        validate: Callable[[Any], Any | None],
        handle: Callable[[Any], None],
        qos_profile: Any,
        period_ns: int,
        budget: int = SLOW_PATH_BUDGET,
        max_bytes: int = MAX_INPUT_BYTES,
        ignore: Callable[[bytes | None], bool] | None = None,
        sub_node: Any | None = None,
        content_filter: str | None = None,
    ) -> None:
        self.node = node
        self.topic = topic
        self.msg_type = msg_type
        self.fast, self.parse, self.validate, self.handle = fast, parse, validate, handle
        self.period_ns = max(int(period_ns), 1)
        self.budget = int(budget)
        self.max_bytes = int(max_bytes)
        self.ignore = ignore
        self.ledger = PublicationLedger()
        self.taken = 0
        self.dropped = 0
        self.own = 0
        self.slow_left = self.budget
        self.window_end = 0
        node.dropped.setdefault(topic, 0)
        # no message-lost event handler: Fast DDS does not raise it for samples overwritten
        # in the reader history (the ledger counts those), and with one on a flooded
        # subscription rclpy 9.1's EventsExecutor stopped delivering the subscription's
        # messages in some runs (seen in tests/test_flood.py)
        self.filter_expression = content_filter
        self.filter_on = False
        self.filter_until = 0  # monotonic ns at which an engaged filter is switched off
        self.filter_engaged = 0
        self.filter_hold_s = FILTER_HOLD_S  # the current hold (doubles while a flood lasts)
        self.filter_off_at = 0  # monotonic ns of the last switch off
        self.window_drops = 0
        self.drop_window_end = 0
        self.qos_profile = qos_profile
        self.sub_owner = node if sub_node is None else sub_node
        self.sub = self._subscribe(None)

    def _subscribe(self, expression: str | None) -> Subscription:
        """A subscription to the topic, with the content filter ``expression`` or none."""
        options = None
        if expression is not None:
            from rclpy.subscription_content_filter_options import ContentFilterOptions

            options = ContentFilterOptions(filter_expression=expression,
                                           expression_parameters=[])
        sub = self.sub_owner.create_subscription(
            self.msg_type, self.topic, self.on_message, self.qos_profile, raw=True,
            content_filter_options=options,
        )
        self.sequenced = with_message_info(sub)
        return sub

    # -- the budget ------------------------------------------------------------------------
    def new_cycle(self) -> None:
        """Renew the slow-path budget (the node calls it at each of its control steps)."""
        self.slow_left = self.budget
        now = time.monotonic_ns()
        self.window_end = now + self.period_ns
        if self.filter_on and now >= self.filter_until:
            self.switch_filter(False)

    # -- the content filter -----------------------------------------------------------------
    def switch_filter(self, on: bool) -> None:
        """Switch the DDS content filter on (only the graph's layout passes) or off.

        The subscription is made again, with the filter or without: a filtered reader costs
        each matched writer an evaluation per sample (about 15 us of the publishing thread in
        Fast DDS 3.2, measured), which the clean graph does not pay; rmw_fastrtps does not
        filter on a subscription made without a filter (``set_content_filter`` is accepted
        and ignored, checked). A new reader matches in about 2 ms on this machine; the
        graph's samples of that gap are counted as lost (a lockstep retry or, in real time,
        a stale command).
        """
        if self.filter_expression is None or on == self.filter_on:
            return
        old = self.sub
        try:
            new = self._subscribe(self.filter_expression if on else None)
        except Exception as exc:  # noqa: BLE001 - stopping, or an rmw that refuses
            if self.node.context.ok():
                self.node.get_logger().warning(
                    f"{self.topic}: could not switch the content filter: {exc}")
            self.filter_expression = None
            return
        if on and not new.is_cft_enabled:  # an rmw without content filters: none
            self.sub_owner.destroy_subscription(new)
            self.filter_expression = None
            return
        self.sub = new
        self.sub_owner.destroy_subscription(old)
        self.filter_on = on
        now = time.monotonic_ns()
        if not on:
            self.filter_off_at = now
        else:
            self.filter_engaged += 1
            # the flood still there one hold after the switch off: hold twice as long
            again = self.filter_off_at and now - self.filter_off_at < self.filter_hold_s * 1e9
            self.filter_hold_s = (min(2.0 * self.filter_hold_s, FILTER_HOLD_MAX_S) if again
                                  else FILTER_HOLD_S)
            self.filter_until = now + int(self.filter_hold_s * 1e9)
            if self.filter_engaged == 1:
                self.node.get_logger().warning(
                    f"input flood on {self.topic} (more than {FILTER_TRIGGER_DROPS} messages "
                    f"dropped in {FILTER_TRIGGER_WINDOW_S:g} s): a DDS content filter now "
                    f"refuses what is not in the graph's layout with finite values, for "
                    f"{FILTER_HOLD_S:g} s at a time (doubled up to {FILTER_HOLD_MAX_S:g} s while "
                    f"the flood lasts); what it refuses is counted as lost "
                    f"(input.{self.topic}.lost)"
                )

    def _slow_allowed(self) -> bool:
        if self.slow_left <= 0:
            now = time.monotonic_ns()
            if now < self.window_end:
                return False
            self.slow_left = self.budget
            self.window_end = now + self.period_ns
        self.slow_left -= 1
        return True

    # -- taking ----------------------------------------------------------------------------
    def poll(self, limit: int) -> int:
        """Take up to ``limit`` waiting messages from the reader now (not through the
        executor); return how many. The nodes call it from their own loops and timers: the
        executor's new-message notifications can fall behind a reader history that a flood
        overflowed (seen with rclpy 9.1's EventsExecutor), and a message left in the history
        is neither used nor counted. Messages of ``ignore``'d writers (the control host's
        own) are not counted in ``limit``, up to ``limit`` more of them."""
        if self.filter_on and time.monotonic_ns() >= self.filter_until:  # no cycle ran
            self.switch_filter(False)
        n = skipped = 0
        handle = self.sub.handle
        with handle:
            while n < limit:
                r = handle.take_message(self.msg_type, True)
                if r is None:
                    break
                own = self.own
                self.on_message(r[0], r[1])
                if self.own == own:
                    n += 1
                else:
                    skipped += 1
                    if skipped >= limit:
                        break
        return n

    def on_message(self, msg: Any, info: Any = None) -> None:
        """The subscription callback: one message (``(bytes, info)`` or ``bytes, info``)."""
        if info is None and isinstance(msg, tuple):
            msg, info = msg
        if self.ignore is not None and self.ignore(gid_bytes(info)):
            self.own += 1
            return
        self.ledger.see(info)
        if len(msg) > self.max_bytes:  # before any parsing: a 10,000-element array
            self.drop(Verdict(False, DropReason.OVERSIZE,
                              f"{len(msg)} bytes (allowed: at most {self.max_bytes})"))
            return
        try:
            value = self.fast(msg)
        except Exception:  # noqa: BLE001 - never trust a peer's bytes: slow path decides
            value = None
        if value is None:
            if not self._slow_allowed():
                self.drop(Verdict(False, DropReason.OVER_BUDGET,
                                  f"more than {self.budget} non-template messages this cycle"))
                return
            try:
                value = self.validate(self.parse(msg))
            except Exception as exc:  # noqa: BLE001 - ConfigError/DroppedMessage, or a parser choking
                self.drop(verdict_of(exc))
                return
            if value is None:
                self.drop(Verdict(False, DropReason.MALFORMED, "refused by the validator"))
                return
        # counted before the handler runs: it may end the run and publish the final
        # diagnostics (plant_sim.end_run) from inside, which must already count this one
        self.taken += 1
        try:
            self.handle(value)
        except DroppedMessage as exc:
            self.taken -= 1
            self.drop(exc.verdict)
        except Exception:
            if self.node.context.ok():
                raise
            # stopping: the context was shut down under us (see ExoNode.guarded)

    def drop(self, verdict: Verdict) -> None:
        """Count a dropped message (by reason; the first of each reason is logged); more
        than ``FILTER_TRIGGER_DROPS`` of the ``FILTER_TRIGGER_REASONS`` in
        ``FILTER_TRIGGER_WINDOW_S`` switch the content filter on (a flood)."""
        self.dropped += 1
        if (self.filter_expression is not None and not self.filter_on
                and verdict.reason in FILTER_TRIGGER_REASONS):
            now = time.monotonic_ns()
            if now >= self.drop_window_end:
                self.drop_window_end = now + int(FILTER_TRIGGER_WINDOW_S * 1e9)
                self.window_drops = 0
            self.window_drops += 1
            if self.window_drops > FILTER_TRIGGER_DROPS:
                self.switch_filter(True)
        node = self.node
        node.dropped[self.topic] = node.dropped.get(self.topic, 0) + 1
        if node.drops.record(self.topic, verdict):
            node.get_logger().warning(
                f"dropped a message on {self.topic} ({verdict.reason}): {verdict.detail}"
                " (further drops are counted in /diagnostics, not logged)"
            )

    # -- diagnostics -----------------------------------------------------------------------
    @property
    def sent(self) -> int:
        return self.ledger.sent

    @property
    def lost(self) -> int:
        return self.ledger.lost

    def diagnostic_values(self) -> list[tuple[str, str]]:
        """``input.<topic>.sent|taken|dropped|lost|publishers`` (and ``own``)."""
        p = f"input.{self.topic}."
        kv = [
            (p + "sent", self.ledger.sent),
            (p + "taken", self.taken),
            (p + "dropped", self.dropped),
            (p + "lost", self.ledger.lost),
            (p + "publishers", len(self.ledger.high)),
        ]
        lost_by = self.ledger.lost_by_publisher()
        if lost_by:
            kv.append((p + "lost_by_publisher", lost_by))
        if self.ignore is not None:
            kv.append((p + "own", self.own))
        if self.filter_expression is not None:
            kv.append((p + "filter", "on" if self.filter_on else "off"))
            kv.append((p + "filter_engaged", self.filter_engaged))
            kv.append((p + "filter_hold_s", f"{self.filter_hold_s:g}"))
        if not self.sequenced or self.ledger.unsequenced:
            kv.append((p + "unsequenced", self.ledger.unsequenced))
        return [(k, str(v)) for k, v in kv]
