"""PID output limits must contain zero and lie within the joint's input limit (issue 17 §1).

A controller whose limits exclude zero cannot output zero when it is stopped: ``u_min = 5``
on the LLE hip drove it at +5 V and swung the leg over the top. The rule lives in
:meth:`exo_sim.pid.PIDConfig.for_joint` (and the zero part in ``PIDConfig`` itself); the PID
node applies it at start and on every parameter update.
"""

from __future__ import annotations

import math

import pytest

from exo_sim.errors import ConfigError
from exo_sim.pid import PIDConfig
from exo_sim.plants import make_plant


@pytest.mark.parametrize(("u_min", "u_max", "field"), [(5.0, 12.0, "u_min"), (0.5, 1.0, "u_min"),
                                                      (-3.0, -1.0, "u_max")])
def test_limits_that_exclude_zero_are_refused_everywhere(u_min, u_max, field):
    with pytest.raises(ConfigError) as exc:
        PIDConfig(u_min, u_max)
    assert exc.value.field == field and "contain 0" in str(exc.value)


@pytest.mark.parametrize("robot", ["lle", "rax1", "rax1_linear"])
def test_joint_limits_accept_exactly_the_band_from_minus_to_plus_the_input_limit(robot):
    for lim in make_plant(robot).limits:
        u = lim.u_max
        for lo, hi in ((-u, u), (0.0, u), (-u, 0.0), (-0.5 * u, 0.25 * u)):
            cfg = PIDConfig.for_joint(lo, hi, u, joint=lim.name)
            assert (cfg.u_min, cfg.u_max) == (lo, hi)
        bad = [("u_min", 5.0, u), ("u_min", -u * (1 + 1e-9), u), ("u_max", -u, -1.0),
               ("u_max", -u, u * 1.5), ("u_min", math.nan, u), ("u_max", -u, math.inf),
               ("u_min", -math.inf, u)]
        for field, lo, hi in bad:
            with pytest.raises(ConfigError) as exc:
                PIDConfig.for_joint(lo, hi, u, joint=lim.name)
            msg = str(exc.value)
            assert exc.value.field == field, msg
            # the reason names the field, the allowed range and the joint
            rng = f"[{-u:g}, 0]" if field == "u_min" else f"[0, {u:g}]"
            assert rng in msg and lim.name in msg and "u_max" in msg, msg


def test_the_pid_node_refuses_the_issue_value_at_start_and_on_update():
    """In-process PID node: ``-p u_min:=5.0`` stops the start; ``set_parameters`` refuses."""
    import rclpy
    from rclpy.parameter import Parameter

    from exo_ros.nodes.pid_controller import PIDControllerNode

    rclpy.init(args=["pid", "--ros-args", "-p", "joint:=left_hip", "-p", "u_min:=5.0"])
    try:
        with pytest.raises(ConfigError, match=r"u_min = 5\.0 is outside the allowed range "
                                              r"\[-12, 0\]"):
            PIDControllerNode("pid_left_hip")
    finally:
        rclpy.shutdown()
    rclpy.init(args=["pid", "--ros-args", "-p", "joint:=left_hip"])
    try:
        node = PIDControllerNode("pid_left_hip")
        for name, value, rng in (("u_min", 5.0, "[-12, 0]"), ("u_max", 13.0, "[0, 12]"),
                                 ("u_max", -0.1, "[0, 12]"), ("u_min", -20.0, "[-12, 0]")):
            (res,) = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful and name in res.reason and rng in res.reason, res.reason
            assert node.get_parameter(name).value == (-12.0 if name == "u_min" else 12.0)
            assert (node.config.u_min, node.config.u_max) == (-12.0, 12.0)
        (res,) = node.set_parameters([Parameter("u_min", value=-6.0)])
        assert res.successful and node.config.u_min == -6.0
        node.destroy_node()
    finally:
        rclpy.shutdown()
