"""The hardware boundary with real processes: the control host in real time, its plant_sim
node on ``hardware:=topic``, the fake driver (exo_ros.hardware.fake_driver, the worked
example of docs/hardware.md) as the robot in its own process.

- the driver killed: the input is zero from the first step after the state timeout (+2
  periods), held, and a latched ``state_stale`` fault is on ``/diagnostics``;
- NaN or an unknown joint from the driver: dropped and counted, a fault, the bad value never
  reaches the controllers (the positions they see stay finite and known).

Times are the host's own step clock (its trace), never the test's wall clock.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import GraphClient, NodeGroup, isolated_env, write_params_file
from sensor_msgs.msg import JointState

from exo_msgs_py import topics

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "exo_ros" / "config" / "lle_abbo_gains.yaml"
TIMEOUT = 240.0
RATE = 250.0  # the LLE model diverges (NaN) at <= 200 Hz with these gains; 250 Hz is cheap
STATE_TIMEOUT = 0.5  # s: far beyond the stalls of a loaded machine


def host_params(tmp_path: Path, trace: Path) -> Path:
    base = {"robot": "lle", "rate_hz": RATE}
    sections = {
        "plant_sim": {
            **base, "mode": "realtime", "hardware": "topic",
            "hardware.state_timeout": STATE_TIMEOUT, "trace_file": str(trace),
        },
        "trajectory": {**base, "mode": "gait"},
        "control_host": {},
    }  # fmt: skip
    for j in topics.joint_names("lle"):
        sections[topics.pid_node_name(j)] = {**base, "mode": "realtime", "joint": j}
    return write_params_file(tmp_path / "host.yaml", sections)


def plant_statuses(client: GraphClient, node: str = topics.PLANT_NODE) -> list:
    """The 1 Hz statuses of ``node`` (default the hardware node, ``plant_sim``)."""
    return [
        s
        for m in client.messages(topics.DIAGNOSTICS)
        for s in m.status
        if s.name == node
    ]


def supervisor_statuses(client: GraphClient) -> list:
    """The 1 Hz statuses of the safety supervisor (faults, safety state)."""
    return plant_statuses(client, topics.SUPERVISOR_NODE)


def level(status) -> int:
    """``DiagnosticStatus.level`` (a byte in rclpy) as an int."""
    lv = status.level
    return lv[0] if isinstance(lv, bytes) else int(lv)


def values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def start(g: NodeGroup, tmp_path: Path, driver_params: dict) -> Path:
    trace = tmp_path / "trace.npz"
    g.start(
        "fake_driver",
        {"robot": "lle", "rate_hz": RATE, **driver_params},
        cmd=[sys.executable, "-m", "exo_ros.hardware.fake_driver"],
    )
    g.start("control_host", params_files=[GAINS, host_params(tmp_path, trace)])
    return trace


def wait_running(client: GraphClient, steps: int) -> None:
    def enough() -> bool:
        sts = plant_statuses(client)
        return bool(sts) and int(values(sts[-1]).get("step", "0")) >= steps

    client.wait_for(enough, TIMEOUT, f"plant_sim past step {steps}")


def load(trace: Path) -> dict:
    with np.load(trace) as d:
        return {k: d[k] for k in d.files}


def test_driver_killed_zero_input_within_two_periods_and_latched_fault(tmp_path):
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        with GraphClient("test_client_kill") as client:
            client.collect(topics.DIAGNOSTICS, DiagnosticArray)
            trace = start(g, tmp_path, {})
            wait_running(client, 200)
            os.kill(g["fake_driver"].pid, signal.SIGKILL)

            def stale_latched() -> bool:
                return any("state_stale" in s.message for s in supervisor_statuses(client))

            client.wait_for(stale_latched, TIMEOUT, "a state_stale fault on /diagnostics")
            n = len(supervisor_statuses(client))
            client.wait_for(lambda: len(supervisor_statuses(client)) > n + 1, TIMEOUT, "2 more")
            later = supervisor_statuses(client)[-1]
        assert g["control_host"].stop() == 0, g.logs()
    assert level(later) == 2 and "state_stale" in later.message  # still latched
    assert values(later)["safety_state"] == "ESTOP"
    tr = load(trace)
    y, u = tr["y"], tr["u"]
    assert np.isfinite(y).all()
    # the last step that saw a new driver state; after it the positions are held
    changed = np.flatnonzero(np.any(np.diff(y, axis=0) != 0.0, axis=1))
    k_last = int(changed[-1]) + 1
    assert np.abs(u[:k_last]).max() > 0.0  # it was controlling
    budget = math.ceil(STATE_TIMEOUT * RATE) + 2  # the timeout plus 2 periods, in steps
    zero = np.flatnonzero(np.all(u == 0.0, axis=1))
    first_zero = int(zero[zero >= k_last][0])
    assert first_zero <= k_last + budget, (k_last, first_zero, budget)
    assert np.all(u[first_zero:] == 0.0)  # held at zero


@pytest.mark.parametrize("kind,reason", [("nan", "non_finite"), ("unknown_joint", "unknown_joint")])
def test_bad_driver_state_dropped_counted_fault_not_propagated(tmp_path, kind, reason):
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        with GraphClient(f"test_client_{kind}") as client:
            client.collect(topics.DIAGNOSTICS, DiagnosticArray)
            client.collect(topics.JOINT_STATES, JointState)
            trace = start(g, tmp_path, {"bad_after": 500, "bad_kind": kind, "bad_count": 1})

            def dropped() -> bool:
                sts = plant_statuses(client)
                return bool(sts) and int(values(sts[-1]).get("hardware_dropped", "0")) >= 1

            client.wait_for(dropped, TIMEOUT, "a dropped driver state counted")
            n, m = len(plant_statuses(client)), len(supervisor_statuses(client))
            client.wait_for(
                lambda: len(plant_statuses(client)) > n and len(supervisor_statuses(client)) > m,
                TIMEOUT, "one more of each",
            )
            last = plant_statuses(client)[-1]
            safety = supervisor_statuses(client)[-1]
            states = client.messages(topics.JOINT_STATES)
        assert g["control_host"].stop() == 0, g.logs()
        assert g["fake_driver"].stop() == 0
    v = values(last)
    assert int(v["hardware_dropped"]) == 1
    assert int(v[f"hardware_dropped.{reason}"]) == 1
    want = "non_finite" if kind == "nan" else "invalid_state"  # the supervisor's fault
    assert level(safety) == 2 and want in safety.message
    assert values(safety)["safety_state"] == "ESTOP" and v["safety_state"] == "ESTOP"
    # nothing bad reached the controllers: every published state is finite, known joints
    joints = topics.joint_names("lle")
    assert states and all(list(m.name) == list(joints) for m in states)
    assert all(np.isfinite(m.position).all() for m in states)
    tr = load(trace)
    assert np.isfinite(tr["y"]).all() and np.isfinite(tr["u"]).all()
    assert np.all(tr["u"][-10:] == 0.0)  # ESTOP: zero input
