"""When an input port switches its DDS content filter (exo_ros.nodes.inputs.InputPort).

The rule (``exo_msgs_py.inputs``): more than ``FILTER_TRIGGER_DROPS`` drops of one topic
within ``FILTER_TRIGGER_WINDOW_S`` switch the filter on, for ``FILTER_HOLD_S``; then it is
off until the drops exceed the trigger again; switching makes the subscription again, with
the filter or without. The port here runs over a stand-in node that records the
subscriptions it was asked for (Fast DDS's own evaluation of the expressions is
tests/test_content_filter.py), on the real clock, so the waits are conditions.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from exo_msgs_py import inputs as rules
from exo_msgs_py.validation import DropCounters, DropReason, Verdict
from exo_ros.nodes.inputs import InputPort

EXPR = "name[0] = 'j1'"
BAD = Verdict(False, DropReason.NON_FINITE, "position[0] = nan is not finite")


class StandInSubscription:
    """A subscription; content filters "enabled" as rmw_fastrtps when it has one."""

    cft_supported = True

    def __init__(self, options) -> None:
        self.options = options
        self.is_cft_enabled = options is not None and self.cft_supported
        self.handle = _EmptyHandle()


class StandInNode:
    def __init__(self) -> None:
        self.dropped: dict[str, int] = {}
        self.drops = DropCounters()
        self.warnings: list[str] = []
        self.context = SimpleNamespace(ok=lambda: True)
        self.live: list[StandInSubscription] = []
        self.made: list[str | None] = []  # the filter expression of each subscription made

    def get_logger(self):
        return SimpleNamespace(warning=self.warnings.append)

    def create_subscription(self, *_a, content_filter_options=None, **_k):
        sub = StandInSubscription(content_filter_options)
        self.made.append(None if content_filter_options is None
                         else content_filter_options.filter_expression)
        self.live.append(sub)
        return sub

    def destroy_subscription(self, sub) -> None:
        self.live.remove(sub)


class _EmptyHandle:
    def __enter__(self):
        return self

    def __exit__(self, *_a):
        return False

    def take_message(self, *_a):
        return None


@pytest.fixture()
def port(monkeypatch):
    import exo_ros.nodes.inputs as mod

    monkeypatch.setattr(mod, "FILTER_HOLD_S", 0.2)
    monkeypatch.setattr(mod, "FILTER_HOLD_MAX_S", 0.3)
    return make_port()


def make_port() -> InputPort:
    return InputPort(StandInNode(), object, "/joint_states", fast=lambda b: None, parse=bytes,
                     validate=lambda m: m, handle=lambda v: None, qos_profile=None,
                     period_ns=1_000_000, content_filter=EXPR)


def test_created_without_a_filter(port):
    assert port.node.made == [None] and port.node.live == [port.sub]
    assert not port.filter_on


def test_drops_at_the_trigger_leave_it_off_one_more_switches_it_on(port):
    for _ in range(rules.FILTER_TRIGGER_DROPS):
        port.drop(BAD)
    assert not port.filter_on and port.node.made == [None]  # window not exceeded
    port.drop(BAD)
    assert port.filter_on and port.node.made == [None, EXPR]
    assert port.node.live == [port.sub]  # the plain one destroyed
    assert port.filter_engaged == 1
    assert any("input flood on /joint_states" in w for w in port.node.warnings)
    values = dict(port.diagnostic_values())
    assert values["input./joint_states.filter"] == "on"
    assert values["input./joint_states.filter_engaged"] == "1"


def test_sparse_drops_never_switch_it_on(port):
    """One window's drops at the trigger, then a new window: the count starts again."""
    for _ in range(rules.FILTER_TRIGGER_DROPS):
        port.drop(BAD)
    end = port.drop_window_end
    while time.monotonic_ns() < end:
        time.sleep(0.01)
    for _ in range(rules.FILTER_TRIGGER_DROPS):
        port.drop(BAD)
    assert not port.filter_on and port.filter_engaged == 0 and port.node.made == [None]


def test_switched_off_after_the_hold_by_a_cycle_or_a_poll(port):
    for _ in range(rules.FILTER_TRIGGER_DROPS + 1):
        port.drop(BAD)
    assert port.filter_on
    port.new_cycle()  # before the hold ends: stays on
    assert port.filter_on
    while time.monotonic_ns() < port.filter_until:
        time.sleep(0.01)
    port.new_cycle()
    assert not port.filter_on
    assert port.node.made == [None, EXPR, None] and port.node.live == [port.sub]
    # a flood again: on again (counted), and a poll (no cycle: a waiting node) ends it too
    for _ in range(rules.FILTER_TRIGGER_DROPS + 1):
        port.drop(BAD)
    assert port.filter_on and port.filter_engaged == 2
    while time.monotonic_ns() < port.filter_until:
        time.sleep(0.01)
    port.poll(4)
    assert not port.filter_on and port.node.made == [None, EXPR, None, EXPR, None]


def flood(port) -> None:
    for _ in range(rules.FILTER_TRIGGER_DROPS + 1):
        port.drop(BAD)
    assert port.filter_on


def until_off(port) -> None:
    while time.monotonic_ns() < port.filter_until:
        time.sleep(0.01)
    port.new_cycle()
    assert not port.filter_on


def test_a_lasting_flood_doubles_the_hold_up_to_the_cap_a_pause_resets_it(port):
    flood(port)
    assert port.filter_hold_s == 0.2
    until_off(port)
    flood(port)  # at once: the flood lasts
    assert port.filter_hold_s == 0.3  # doubled, capped (0.4 > 0.3)
    assert dict(port.diagnostic_values())["input./joint_states.filter_hold_s"] == "0.3"
    until_off(port)
    off = port.filter_off_at
    while time.monotonic_ns() - off < 0.31e9:  # more than one hold without a flood
        time.sleep(0.01)
    flood(port)
    assert port.filter_hold_s == 0.2


def test_the_schedules_own_drops_do_not_count(port):
    """A loaded real-time graph drops its own late samples (stale, wrong stamp): no flood."""
    late = [Verdict(False, DropReason.STALE, "state 40.0 ms old"),
            Verdict(False, DropReason.WRONG_STAMP, "older than the last command")]
    for _ in range(10 * rules.FILTER_TRIGGER_DROPS):
        for v in late:
            port.drop(v)
    assert not port.filter_on and port.node.made == [None]
    over = Verdict(False, DropReason.OVER_BUDGET, "more than 8 non-template messages")
    for _ in range(rules.FILTER_TRIGGER_DROPS + 1):
        port.drop(over)
    assert port.filter_on


def test_no_filter_when_the_rmw_has_none(monkeypatch):
    monkeypatch.setattr(StandInSubscription, "cft_supported", False)
    p = make_port()
    for _ in range(10 * rules.FILTER_TRIGGER_DROPS):
        p.drop(BAD)
    assert not p.filter_on and p.node.made == [None, EXPR]  # tried once, then none
    assert p.node.live == [p.sub] and p.sub.options is None
    assert "input./joint_states.filter" not in dict(p.diagnostic_values())
