"""The safety supervisor as its own rclpy node, ``safety_supervisor`` (issue #12 section 3).

Real processes over DDS (``tests/graph_helpers.py``), in both deployments:

- the distributed ``plant_sim`` process and the control host each hold a node
  ``/safety_supervisor`` beside the hardware node, with its own parameter services; a
  ``-r __node:=...`` of the plant's process does not rename it; a global ``-p`` and its own
  params file section reach it;
- a set on it is refused with the range (or as read-only), an accepted one takes effect
  (the ramp time of the next reset, in the reset's answer);
- a supervisor parameter given to ``plant_sim`` only (its params file section, the place of
  these parameters before) is refused at start, naming the parameter and the new node.

The laws' live reconfiguration (``PlantSupervisor.reconfigure``) and the rule that tells a
parameter given to the hardware node only are unit tested first.
"""

from __future__ import annotations

import sys
import time

import pytest
import test_faults as tf
from graph_helpers import NodeGroup, isolated_env, write_params_file
from rclpy.parameter import Parameter

from exo_msgs_py import topics
from exo_ros.nodes.safety_supervisor import (
    READ_ONLY,
    SUPERVISOR_PARAMETERS,
    TUNABLE,
    moved_parameters,
    supervisor_config,
    supervisor_limits,
)
from exo_sim.plants import make_plant
from exo_sim.safety import FaultReason, PlantSupervisor, SafetyState

pytestmark = pytest.mark.timeout(420)
HOST_CMD = [sys.executable, "-m", "exo_ros.nodes.control_host"]
SUP = topics.SUPERVISOR_NODE


# --- the laws (no ROS) --------------------------------------------------------------------
def _supervisor(hard_margin: float = 0.15, ramp: float = 1.0) -> PlantSupervisor:
    plant = make_plant("rax1_linear")
    return PlantSupervisor(
        supervisor_limits(plant.limits, hard_margin, 2.0),
        supervisor_config(250.0, 0.0, ramp, True),
        watchdogs=False,
    )


def test_reconfigure_hard_margin_applies_from_the_next_step():
    plant = make_plant("rax1_linear")
    sup = _supervisor(hard_margin=0.15)
    lim = plant.limits[0]
    q = [lim.q_max + 0.1, 0.0]  # inside the 0.15 rad hard band, outside a 0.05 rad one
    assert sup.filter_values(0.0, q, [0.0, 0.0], [1.0, 1.0]) == [1.0, 1.0]
    assert not sup.latch.active and sup.state is SafetyState.RUNNING
    sup.reconfigure(limits=supervisor_limits(plant.limits, 0.05, 2.0))
    out = sup.filter_values(0.004, q, [0.0, 0.0], [1.0, 1.0])
    assert [f.reason for f in sup.latch.active] == [FaultReason.HARD_LIMIT]
    assert sup.latch.active[0].joint == lim.name
    assert sup.state is SafetyState.ESTOP and out == [0.0, 0.0]


def test_reconfigure_ramp_time_applies_at_the_next_reset_and_keeps_the_faults():
    sup = _supervisor(ramp=1.0)
    sup.estop("test", 0.0)
    sup.reconfigure(config=supervisor_config(250.0, 0.0, 2.5, True))
    assert len(sup.latch.active) == 1 and sup.state is SafetyState.ESTOP  # kept
    ok, message = sup.reset(1.0, [0.0, 0.0])
    assert ok and "over 2.5 s" in message
    assert sup.machine.ramp.duration == 2.5


def test_reconfigure_refuses_limits_of_other_joints():
    sup = _supervisor()
    other = supervisor_limits(make_plant("lle").limits, 0.15, 2.0)
    with pytest.raises(ValueError, match="limits"):
        sup.reconfigure(limits=other)


def test_a_parameter_given_to_the_hardware_node_only_is_moved():
    def p(name, value):
        return Parameter(name, value=value)

    both = {"safety.hard_margin": p("safety.hard_margin", 0.3)}  # a global -p: both got it
    assert moved_parameters(both, both) == []
    mine = {"safety.ramp_time": p("safety.ramp_time", 2.0), "robot": p("robot", "lle")}
    assert moved_parameters(mine, {}) == ["safety.ramp_time"]  # its own section only
    other = {"safety.ramp_time": p("safety.ramp_time", 3.0)}  # the two sections differ
    assert moved_parameters(mine, other) == ["safety.ramp_time"]
    assert moved_parameters({"safety.soft_margin": p("safety.soft_margin", 0.1)}, {}) == []
    # the contract's list is what the node declares, settable or read-only
    assert set(SUPERVISOR_PARAMETERS) == {*TUNABLE, *READ_ONLY}
    assert set(SUPERVISOR_PARAMETERS) == {
        "safety.hard_margin", "safety.velocity_fault_factor", "safety.command_timeout",
        "safety.ramp_time", "safety.estop_on_fault", "safety.safe_stop",
    }  # fmt: skip


def test_the_launcher_gives_the_supervisor_the_plants_safety_parameters(tmp_path):
    """``exo-launch``: a supervisor parameter of the plant_sim node reaches the supervisor in
    both deployments: ``-p`` of the plant's process (distributed), the supervisor's own
    section of the host's params file (``--composed``), not plant_sim's (refused there)."""
    import yaml

    from exo_ros.graph_commands import composed_commands, graph_commands
    from exo_ros.graph_config import load_config

    cfg = load_config("lle_gait", ["nodes.plant_sim.parameters.safety.hard_margin=0.3",
                                   "nodes.plant_sim.parameters.safety.safe_stop=short"])
    [plant] = [c for s, c in graph_commands(cfg, "/bin") if s.name == "plant_sim"]
    assert "safety.hard_margin:=0.3" in plant and "safety.safe_stop:=short" in plant
    host = composed_commands(cfg, tmp_path, "/bin")[-1][1]
    doc = yaml.safe_load(open([host[i + 1] for i, a in enumerate(host)
                               if a == "--params-file"][-1]).read())
    assert doc[SUP]["ros__parameters"] == {"safety.hard_margin": 0.3, "safety.safe_stop": "short"}
    assert not set(doc["plant_sim"]["ros__parameters"]) & set(SUPERVISOR_PARAMETERS)


# --- real processes -------------------------------------------------------------------------
@pytest.fixture()
def graph(tmp_path):
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        yield g


@pytest.fixture()
def client():
    from diagnostic_msgs.msg import DiagnosticArray

    c = tf.GraphClient("supervisor_client")
    c.collect(topics.DIAGNOSTICS, DiagnosticArray)
    yield c
    c.close()


def host_sections(plant: dict, supervisor: dict | None = None) -> dict:
    """Params file sections of a real-time RAX-1 control host at 100 Hz, running until
    stopped (``plant``: extra ``plant_sim`` parameters)."""
    common = {"robot": "rax1_linear", "rate_hz": 100.0, "mode": "realtime"}
    sections = {
        "plant_sim": {**common, **plant},
        "trajectory": {"robot": "rax1_linear", "rate_hz": 100.0, "mode": "exercise",
                       "exercise": "abduction", "form": "sine"},
        "control_host": {},
        **{f"pid_{j}": {**common, "joint": j} for j in tf.RAX},
    }  # fmt: skip
    if supervisor is not None:
        sections[SUP] = supervisor
    return sections


def list_parameters(client, node: str, timeout: float = 30.0) -> list[str]:
    """The names ``/<node>/list_parameters`` returns."""
    from rcl_interfaces.srv import ListParameters

    cli = client.node.create_client(ListParameters, f"/{node}/list_parameters")
    try:
        assert cli.wait_for_service(timeout_sec=timeout), f"/{node}/list_parameters"
        fut = cli.call_async(ListParameters.Request())
        end = time.monotonic() + timeout
        while not fut.done():
            assert time.monotonic() < end, f"no answer from /{node}/list_parameters"
            time.sleep(0.005)
        return list(fut.result().result.names)
    finally:
        client.node.destroy_client(cli)


def check_supervisor_node(client, hardware: str, expect: dict) -> None:
    """``/safety_supervisor`` beside ``hardware``: its parameters (``expect``), a set out of
    range and one of a read-only parameter refused with the reason, an accepted set
    (``safety.ramp_time``) used by the next reset."""
    client.wait_for_node_ready(SUP, 240.0)
    client.wait_for_node_ready(hardware, 240.0)
    names = client.node.get_node_names()
    assert SUP in names and hardware in names, names
    got = client.get_parameters(SUP, list(expect))
    assert got == expect, got
    [bad] = client.set_parameters(SUP, {"safety.hard_margin": 20.0})
    assert not bad.successful and "safety.hard_margin = 20.0" in bad.reason, bad.reason
    assert "[0, 10]" in bad.reason, bad.reason
    [ro] = client.set_parameters(SUP, {"safety.safe_stop": "short"})
    assert not ro.successful and "safety.safe_stop" in ro.reason and "read-only" in ro.reason
    assert client.get_parameters(SUP, ["safety.safe_stop"])["safety.safe_stop"] == "damping"
    [ok] = client.set_parameters(SUP, {"safety.ramp_time": 2.5})
    assert ok.successful, ok.reason
    assert client.get_parameters(SUP, ["safety.ramp_time"]) == {"safety.ramp_time": 2.5}
    # the hardware node has none of them (they are the supervisor's)
    mine = list_parameters(client, hardware)
    assert "robot" in mine and not set(mine) & set(SUPERVISOR_PARAMETERS), mine
    res = tf.call_trigger(client, topics.ESTOP)
    assert res.success, res.message
    # the e-stop's fault, at once, and the 1 Hz status: the supervisor's, by its name
    client.wait_for(lambda: any(s.name == f"{SUP}: all" and tf.kv(s)["reason"] == "estop"
                                for s in tf.fault_statuses(client)), 60, "the estop fault")
    client.wait_for(lambda: (st := tf.last_status(client, SUP)) is not None
                    and tf.kv(st)["safety_state"] == "ESTOP" and tf.level(st) == 2, 60,
                    "the supervisor's status in ESTOP")
    assert tf.kv(tf.last_status(client, SUP))["safety.ramp_time"] == "2.5"
    res = tf.call_trigger(client, topics.RESET)
    assert res.success and "ramping in over 2.5 s" in res.message, res.message


def test_distributed_plant_sim_holds_the_supervisor_node(graph, client, tmp_path):
    """``plant_sim`` renamed by ``-r __node:=``: the supervisor keeps its name; a global
    ``-p`` and its own params file section reach it."""
    params = write_params_file(tmp_path / "sup.yaml", {SUP: {"safety.velocity_fault_factor": 3}})
    graph.start(
        "plant_sim",
        {"robot": "rax1_linear", "rate_hz": 250.0, "safety.hard_margin": 0.3},
        name="my_plant",
        params_files=[params],
    )
    check_supervisor_node(client, "my_plant", {
        "safety.hard_margin": 0.3, "safety.velocity_fault_factor": 3.0,
        "safety.ramp_time": 1.0, "safety.estop_on_fault": True,
    })  # fmt: skip
    graph.check_alive()
    assert graph["my_plant"].stop(60) == 0, graph.logs()
    log = graph["my_plant"].log_path.read_text(errors="replace")
    assert "is not a parameter of" not in log, log  # -p safety.*: the supervisor's, no warning


def test_control_host_holds_the_supervisor_node(graph, client, tmp_path):
    """The control host: ``/safety_supervisor`` is one of its nodes, its section reaches it."""
    params = write_params_file(
        tmp_path / "host.yaml", host_sections({}, {"safety.hard_margin": 0.25})
    )
    graph.start("control_host", params_files=[tf.RAX_GAINS, params], cmd=HOST_CMD)
    check_supervisor_node(client, "plant_sim", {
        "safety.hard_margin": 0.25, "safety.velocity_fault_factor": 2.0,
        "safety.estop_on_fault": True,
    })  # fmt: skip
    names = client.node.get_node_names()
    assert {"control_host", "trajectory", "pid_j1", "pid_j2"} <= set(names), names
    graph.check_alive()
    assert graph["control_host"].stop(60) == 0, graph.logs()


@pytest.mark.parametrize("deployment", ["distributed", "host"])
def test_a_supervisor_parameter_given_to_plant_sim_is_refused_at_start(graph, tmp_path,
                                                                       deployment):
    """The old place (``plant_sim``'s own section) is refused, naming the new node."""
    plant = {"safety.hard_margin": 0.3}
    if deployment == "distributed":
        params = write_params_file(tmp_path / "p.yaml", {"plant_sim": {"robot": "rax1_linear",
                                                                      **plant}})
        proc = graph.start("plant_sim", params_files=[params])
    else:
        params = write_params_file(tmp_path / "h.yaml", host_sections(plant))
        proc = graph.start("plant_sim", params_files=[tf.RAX_GAINS, params], cmd=HOST_CMD)
    code = graph.wait_exit("plant_sim", 240)  # by itself: no stop is sent
    out = proc.output()
    assert code == 2, (code, out)
    assert (
        "plant_sim.safety.hard_margin is a parameter of the safety_supervisor node" in out
    ), out
    assert "'safety_supervisor:'" in out, out
