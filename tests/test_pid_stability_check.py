"""The PID node's stability check refuses when it cannot run (in-process node, no graph).

A safety check that cannot run must refuse: a gain update whose linearised-loop check
raises is rejected with the reason. A model without a linearisation *by design* is a stated
configuration: updates are not checked, and the diagnostics say so.
"""

from __future__ import annotations

import rclpy
from rclpy.parameter import Parameter

from exo_msgs_py import topics
from exo_ros.nodes import pid_controller as pc

JOINT = "left_hip"


def _node(monkeypatch=None):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["--ros-args", "-p", "robot:=lle", "-p", f"joint:={JOINT}"])
    orig = rclpy.node.Node.__init__

    def init(self, name, **kw):
        orig(self, name, context=ctx, **kw)

    if monkeypatch is not None:
        monkeypatch.setattr(rclpy.node.Node, "__init__", init)
    return ctx, pc.PIDControllerNode("pid_left_hip")


def _kp_update(value: float) -> list[Parameter]:
    return [Parameter(topics.gain_param(JOINT, "kp"), Parameter.Type.DOUBLE, value)]


def test_gains_are_refused_with_the_reason_when_the_check_cannot_run(monkeypatch):
    ctx, node = _node(monkeypatch)
    try:
        assert node.check_parameters(_kp_update(5.0)).successful  # the check runs: accepted

        def broken(*_a, **_k):
            raise FloatingPointError("eigenvalues did not converge")

        monkeypatch.setattr(pc, "plant_loop_growth_rate", broken)
        res = node.check_parameters(_kp_update(6.0))
        assert not res.successful
        assert "stability check could not run" in res.reason
        assert "eigenvalues did not converge" in res.reason
        assert f"gains.{JOINT}" in res.reason
        node.growth_rate = None
        assert node.current_growth_rate().startswith("unavailable")
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_model_without_linearisation_is_a_stated_configuration(monkeypatch):
    ctx, node = _node(monkeypatch)
    try:
        def must_not_run(*_a, **_k):
            raise AssertionError("a model without linearisation is not linearised")

        monkeypatch.setattr(pc, "plant_loop_growth_rate", must_not_run)
        monkeypatch.setattr(type(node.model), "linearisable", False, raising=False)
        assert node.check_parameters(_kp_update(6.0)).successful
        assert "has no linearisation" in node.stability_check_text()
        assert "stated configuration" in node.stability_check_text()
        node.growth_rate = None
        assert node.current_growth_rate() == "n/a"
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
