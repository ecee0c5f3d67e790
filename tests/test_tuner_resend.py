"""The tuner's parameter calls survive a lost response (exo_ros.nodes.tuner.call_with_resend).

rmw_fastrtps drops a service response when the client's response reader has not matched
within 100 ms (ros2/rmw_fastrtps#467); the fresh-clone run once failed with
``/pid_left_knee/get_parameters did not answer within 30 s``. The server here is a real
process on the session's isolated domain that takes every request and answers only from the
``n``-th on, as a server whose first responses were dropped.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from graph_helpers import GraphClient, isolated_env
from rcl_interfaces.srv import GetParameters

from exo_ros.nodes.tuner import call_with_resend

SERVICE = "/dropping_server/get_parameters"
SERVER = textwrap.dedent(
    f"""\
    import sys, time
    import rclpy
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import GetParameters
    answer_from = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("dropping_server")
    srv = node.create_service(GetParameters, "{SERVICE}", lambda req, res: res)
    print("ready", flush=True)
    taken = 0
    while True:  # not spun: every request is taken here, the first ones never answered
        with srv.handle:
            got = srv.handle.service_take_request(GetParameters.Request)
        if got is None or got[0] is None:
            time.sleep(0.005)
            continue
        taken += 1
        if taken >= answer_from:
            res = GetParameters.Response(values=[ParameterValue(type=2, integer_value=taken)])
            srv.send_response(res, got[1])
    """
)


@pytest.fixture()
def server(request, tmp_path):
    script = tmp_path / "server.py"
    script.write_text(SERVER)
    proc = subprocess.Popen([sys.executable, str(script), str(request.param)],
                            env=isolated_env(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    yield proc
    proc.kill()
    proc.wait(10)


@pytest.fixture()
def client():
    c = GraphClient("resend_client")
    yield c
    c.close()


@pytest.mark.parametrize("server", [3], indirect=True)
def test_a_request_whose_answer_was_lost_is_sent_again(server, client):
    """The first two requests are never answered: the third is, and its answer returned."""
    cli = client.node.create_client(GetParameters, SERVICE)
    res = call_with_resend(cli, GetParameters.Request(names=["kp"]), timeout=60.0,
                           first_wait=0.2)
    assert [v.integer_value for v in res.values] == [3]
    assert server.poll() is None


@pytest.mark.parametrize("server", [10**9], indirect=True)
def test_a_server_that_never_answers_times_out_naming_the_service(server, client):
    cli = client.node.create_client(GetParameters, SERVICE)
    with pytest.raises(TimeoutError, match=f"{SERVICE} did not answer within 2 s"):
        call_with_resend(cli, GetParameters.Request(names=["kp"]), timeout=2.0, first_wait=0.2)
