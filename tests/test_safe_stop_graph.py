"""Issue 17 §1 with real processes: ``u_min = 5.0`` is refused in a running LLE lockstep
graph, and the e-stop output the plant produces is the safe-stop law.

The issue's run: ``SetParameters u_min=5.0`` on ``/pid_left_hip`` was accepted, the hip was
driven at +5 V, and after the velocity fault's e-stop (zero input) the leg swung over the
top. Here the update is refused with the reason (field and allowed range), the gait goes on,
and an e-stop then brakes with the ``damping`` law (``exo_sim.safe_stop``) of the plant
node, the very law applied to the recorded velocities.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import GraphClient, NodeGroup, isolated_env
from sensor_msgs.msg import JointState
from test_faults import call_trigger, wait_after_estop

from exo_msgs_py import topics

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "exo_ros" / "config" / "lle_abbo_gains.yaml"


def test_u_min_5_is_refused_in_a_running_lle_graph_and_the_estop_brakes(tmp_path):
    from exo_sim.plants import make_plant
    from exo_sim.safe_stop import SafeStop
    from exo_sim.safety import DEFAULT_HARD_MARGIN

    # the plant runs until stopped, 1 s (sim) after the e-stop: a fixed duration let the fast
    # lockstep plant end its run before the client's e-stop call on a loaded machine
    rate, seconds = 1000.0, 3600.0
    trace = tmp_path / "plant.npz"
    common = {"robot": "lle", "rate_hz": rate, "mode": "lockstep"}
    node = topics.pid_node_name("left_hip")
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        g.start("plant_sim", {**common, "duration": seconds, "trace_file": str(trace),
                              "controlled_joints": ["left_hip"]})
        g.start("pid_controller", {**common, "joint": "left_hip"}, name=node,
                params_files=[GAINS])
        g.start("trajectory", {"robot": "lle", "rate_hz": rate, "mode": "gait"})
        client = GraphClient("test_issue17_client")
        client.collect(topics.JOINT_STATES, JointState)
        client.collect(topics.DIAGNOSTICS, DiagnosticArray)
        try:
            client.wait_for(lambda: len(client.messages(topics.JOINT_STATES)) > 0.5 * rate,
                            300, "0.5 s of gait")
            (res,) = client.set_parameters(node, {"u_min": 5.0})
            assert not res.successful
            assert "u_min = 5.0 is outside the allowed range [-12, 0]" in res.reason, res.reason
            res = client.set_parameters_atomically(node, {"u_min": 5.0, "u_max": 12.0})
            assert not res.successful and "u_min" in res.reason, res.reason
            assert client.get_parameters(node, ["u_min"])["u_min"] == -12.0
            n = len(client.messages(topics.JOINT_STATES))
            client.wait_for(lambda: len(client.messages(topics.JOINT_STATES)) > n + 0.5 * rate,
                            300, "the gait goes on")
            stop = call_trigger(client, topics.ESTOP, timeout=30.0)
            assert stop.success, stop.message
            wait_after_estop(client, 1.0)  # from the e-stop's own time, not a lagging count
            assert g["plant_sim"].stop(60) == 0, g.logs()
        finally:
            client.close()
    with np.load(trace) as d:
        q, dq, u = d["q"], d["dq"], d["u"]
    plant = make_plant("lle")
    law = SafeStop.for_plant(plant, 1.0 / rate, "damping")
    # the ESTOP steps: from the first step whose input is the law's (and stays so)
    expected = np.array([law.input(v) for v in dq])
    is_law = np.all(u == expected, axis=1)
    k_e = int(np.flatnonzero(~is_law)[-1]) + 1
    assert k_e < len(u) - 0.5 * rate, "no ESTOP held for 0.5 s at the end of the run"
    assert np.any(u[k_e:] != 0.0)  # a brake, not zero input: the hip was moving
    # before the e-stop, the gait ran normally: the hip tracked inside its ROM
    for i, lim in enumerate(plant.limits):
        assert lim.q_min - DEFAULT_HARD_MARGIN <= q[:, i].min()
        assert q[:, i].max() <= lim.q_max + DEFAULT_HARD_MARGIN
    assert np.abs(dq[-1]).max() < 0.5  # braked
