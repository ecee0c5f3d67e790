"""An undeclared parameter is refused naming it and the one it probably meant (issue 17 §3).

rclpy alone answers ``set_parameters`` for an undeclared ``kp`` with "Invalid access to
undeclared parameter(s): []" (an empty list). The reason must name ``kp`` and suggest
``gains.<joint>.kp``, on every path: the node's own ``set_parameters`` /
``set_parameters_atomically`` and the ``/<node>/set_parameters`` services.
"""

from __future__ import annotations

import pytest
import rclpy
from graph_helpers import GraphClient, NodeGroup, isolated_env
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter


def test_in_process_set_of_an_undeclared_gain_names_it_and_the_probable_one():
    from exo_ros.nodes.pid_controller import PIDControllerNode

    rclpy.init(args=["pid", "--ros-args", "-p", "joint:=left_hip"])
    try:
        node = PIDControllerNode("pid_left_hip")
        for call in (node.set_parameters, node.set_parameters_atomically):
            with pytest.raises(ParameterNotDeclaredException) as exc:
                call([Parameter("kp", value=1.0)])
            msg = str(exc.value)
            assert "'kp'" in msg and "'gains.left_hip.kp'" in msg and "[]" not in msg, msg
        # a declared parameter next to it is not reported
        with pytest.raises(ParameterNotDeclaredException) as exc:
            node.set_parameters_atomically([Parameter("u_max", value=5.0),
                                            Parameter("anti_windp", value="none")])
        msg = str(exc.value)
        assert "'anti_windp'" in msg and "'anti_windup'" in msg and "'u_max'" not in msg, msg
        assert node.get_parameter("u_max").value == 12.0
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_parameter_service_reason_names_the_parameter_and_the_probable_one(tmp_path):
    """A real ``pid_j2`` process, its ``set_parameters`` service, as ``ros2 param set`` uses."""
    node = "pid_j2"
    with NodeGroup(env=isolated_env(), log_dir=tmp_path) as g:
        g.start("pid_controller", {"robot": "rax1_linear", "joint": "j2"}, name=node)
        client = GraphClient("test_undeclared_client")
        try:
            client.wait_for_node_ready(node, 120.0)
            (res,) = client.set_parameters(node, {"kp": 1.0})
            assert not res.successful
            assert "'kp'" in res.reason and "'gains.j2.kp'" in res.reason, res.reason
            res = client.set_parameters_atomically(node, {"gains.j2.kd": 0.1, "kp": 1.0})
            assert not res.successful
            assert "'gains.j2.kp'" in res.reason and "gains.j2.kd" not in res.reason, res.reason
        finally:
            client.close()
