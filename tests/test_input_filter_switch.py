"""When an input port switches its DDS content filter (exo_ros.nodes.inputs.InputPort).

The rule (``exo_msgs_py.inputs``): more than ``FILTER_TRIGGER_DROPS`` drops of one topic
within ``FILTER_TRIGGER_WINDOW_S`` switch the filter on, for ``FILTER_HOLD_S``; then it is
off until the drops exceed the trigger again. The port here runs over a stand-in
subscription that records what it was asked (Fast DDS's own evaluation of the expressions is
tests/test_content_filter.py), on the real clock, so the waits are conditions.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from exo_msgs_py import content_filter as cf
from exo_msgs_py import inputs as rules
from exo_msgs_py.validation import DropCounters, DropReason, Verdict
from exo_ros.nodes.inputs import InputPort

EXPR = "name[0] = 'j1'"
BAD = Verdict(False, DropReason.NON_FINITE, "position[0] = nan is not finite")


class StandInSubscription:
    """Records ``set_content_filter`` calls; content filters "enabled" as rmw_fastrtps."""

    is_cft_enabled = True

    def __init__(self) -> None:
        self.calls: list[tuple[str, list[str]]] = []

    def set_content_filter(self, expression: str, parameters: list[str]) -> None:
        self.calls.append((expression, list(parameters)))


class StandInNode:
    def __init__(self) -> None:
        self.dropped: dict[str, int] = {}
        self.drops = DropCounters()
        self.warnings: list[str] = []
        self.context = SimpleNamespace(ok=lambda: True)
        self.options = None

    def get_logger(self):
        return SimpleNamespace(warning=self.warnings.append)

    def create_subscription(self, *_a, content_filter_options=None, **_k):
        self.options = content_filter_options
        return StandInSubscription()


class _EmptyHandle:
    def __enter__(self):
        return self

    def __exit__(self, *_a):
        return False

    def take_message(self, *_a):
        return None


@pytest.fixture()
def port(monkeypatch):
    monkeypatch.setattr(rules, "FILTER_HOLD_S", 0.2)
    import exo_ros.nodes.inputs as mod

    monkeypatch.setattr(mod, "FILTER_HOLD_S", 0.2)
    node = StandInNode()
    p = InputPort(node, object, "/joint_states", fast=lambda b: None, parse=bytes,
                  validate=lambda m: m, handle=lambda v: None, qos_profile=None,
                  period_ns=1_000_000, content_filter=EXPR)
    p.sub.handle = _EmptyHandle()
    return p


def test_created_switched_off(port):
    opts = port.node.options
    assert opts.filter_expression == cf.OFF_EXPRESSION
    assert list(opts.expression_parameters) == list(cf.OFF_PARAMETERS)
    assert not port.filter_on and port.sub.calls == []


def test_drops_at_the_trigger_leave_it_off_one_more_switches_it_on(port):
    for _ in range(rules.FILTER_TRIGGER_DROPS):
        port.drop(BAD)
    assert not port.filter_on and port.sub.calls == []  # window not exceeded
    port.drop(BAD)
    assert port.filter_on and port.sub.calls == [(EXPR, [])]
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
    assert not port.filter_on and port.filter_engaged == 0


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
    assert port.sub.calls[-1] == (cf.OFF_EXPRESSION, list(cf.OFF_PARAMETERS))
    # a flood again: on again (counted), and a poll (no cycle: a waiting node) ends it too
    for _ in range(rules.FILTER_TRIGGER_DROPS + 1):
        port.drop(BAD)
    assert port.filter_on and port.filter_engaged == 2
    while time.monotonic_ns() < port.filter_until:
        time.sleep(0.01)
    port.poll(4)
    assert not port.filter_on


def test_no_filter_when_the_rmw_has_none(monkeypatch):
    node = StandInNode()
    monkeypatch.setattr(StandInSubscription, "is_cft_enabled", False)
    p = InputPort(node, object, "/joint_states", fast=lambda b: None, parse=bytes,
                  validate=lambda m: m, handle=lambda v: None, qos_profile=None,
                  period_ns=1_000_000, content_filter=EXPR)
    for _ in range(10 * rules.FILTER_TRIGGER_DROPS):
        p.drop(BAD)
    assert not p.filter_on and p.sub.calls == []
    assert "input./joint_states.filter" not in dict(p.diagnostic_values())
