"""Faults with real processes, the graph composed in one control host.

- e-stop then reset: tests/test_faults.py's e-stop checks (zero input in ESTOP, no jump at
  the reset, each PID's reference restarting from the measured position), in real time;
- a reference beyond the range of motion: clamped to the soft ROM by each hosted PID's
  guard, the position never leaves the ROM. (In the host the reference comes from the
  hosted trajectory in memory; a rogue ``/exo/reference`` publisher is foreign and cannot
  reach the controllers, so the request beyond the ROM is made with a soft margin that
  the gait's knee range exceeds.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import test_faults as tf
from graph_helpers import NodeGroup, write_params_file
from test_faults import client, graph  # noqa: F401 - the fixtures of test_faults

from exo_sim.plants import make_plant
from exo_sim.references import GaitReference, reference_array

pytestmark = pytest.mark.timeout(420)
HOST_CMD = [sys.executable, "-m", "exo_ros.nodes.control_host"]


def start_composed(
    g: NodeGroup,
    robot: str,
    joints,
    gains: Path,
    *,
    plant: dict,
    pid: dict | None = None,
    trajectory: dict | None = None,
    pid_per_joint: dict | None = None,
    host: dict | None = None,
) -> None:
    """``test_faults.start_graph`` for the control host: the same parameters per node (the
    supervisor's, given with ``plant``, in its own section), one process labelled
    ``plant_sim`` (its end is the plant's end)."""
    assert trajectory is not None, "the host always hosts its trajectory node"
    common = {"robot": robot, "rate_hz": plant["rate_hz"], "mode": plant.get("mode", "lockstep")}
    from exo_msgs_py import topics
    from exo_ros.nodes.safety_supervisor import SUPERVISOR_PARAMETERS

    safety = {k: v for k, v in plant.items() if k in SUPERVISOR_PARAMETERS}
    sections = {
        "plant_sim": {**common, **{k: v for k, v in plant.items() if k not in safety}},
        # the zero-input ESTOP ('short'), as test_faults checks it; the braking law: test_safe_stop
        topics.SUPERVISOR_NODE: {"safety.safe_stop": "short", **safety},
        "trajectory": {"robot": robot, "rate_hz": plant["rate_hz"], **trajectory},
        "control_host": host or {},
    }
    for j in joints:
        sections[f"pid_{j}"] = {
            **common, "joint": j, **(pid or {}), **((pid_per_joint or {}).get(j, {})),
        }  # fmt: skip
    params = write_params_file(g.log_dir / "host_params.yaml", sections)
    g.start("plant_sim", params_files=[gains, params], cmd=HOST_CMD)


def test_estop_then_reset_without_a_jump_on_the_host(graph, tmp_path):  # noqa: F811
    """tests/test_faults.py's e-stop checks on the host in real time at 1 kHz (SCHED_FIFO
    50 where allowed). The client collects only the safety state, ``/diagnostics`` and a
    decimated ``controller_state`` (every 10th step): a Python subscriber on every 1 kHz
    topic falls behind on a loaded 2-core machine, and its service calls with it."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray, String

    from exo_msgs_py import qos, topics

    rate, seconds, ramp, every = 1000.0, 8.0, 0.5, 10
    dt = 1.0 / rate
    trace = tmp_path / "plant.npz"
    c = tf.GraphClient("estop_client")
    try:
        c.collect("/diagnostics", DiagnosticArray)
        c.collect(topics.SAFETY_STATE, String, qos=qos.SAFETY_STATE_QOS)
        for j in tf.LLE:
            c.collect(f"/exo/{j}/controller_state", Float64MultiArray)
        start_composed(
            graph,
            "lle",
            tf.LLE,
            tf.LLE_GAINS,
            plant={
                "rate_hz": rate, "mode": "realtime", "sched_priority": 50,
                "duration": seconds, "trace_file": str(trace), "safety.ramp_time": ramp,
            },
            pid={"safety.ramp_time": ramp, "controller_state_every": every},
            trajectory={"mode": "gait"},
        )  # fmt: skip

        def step() -> int:
            s = tf.last_status(c, "plant_sim")
            return int(tf.kv(s).get("step", "0")) if s is not None else 0

        c.wait_for(lambda: step() > 1.2 * rate, 240, "1.2 s of gait")
        res = tf.call_trigger(c, "/exo/estop")
        assert res.success, res.message
        k0 = step()
        c.wait_for(lambda: step() > k0 + 0.8 * rate, 120, "0.8 s in ESTOP")
        again = tf.call_trigger(c, "/exo/estop")
        assert again.success and "already" in again.message
        res = tf.call_trigger(c, "/exo/reset")
        assert res.success, res.message
        assert not tf.call_trigger(c, "/exo/reset").success  # nothing to reset any more
        assert graph.wait_exit("plant_sim", 300) == 0, graph.logs()
        d = tf.load_trace(trace)
        u, q = d["u"], d["q"]
        zero = np.all(u == 0.0, axis=1)
        run = np.flatnonzero(zero[1:] != zero[:-1]) + 1
        k_e = int(next(k for k in run if zero[k] and k > 100))  # ESTOP: first zero step
        k_r = int(next(k for k in run if k > k_e and not zero[k]))  # first after the reset
        assert k_r - k_e >= 0.5 * rate
        assert np.all(u[k_e:k_r] == 0.0)  # zero input, exactly, on every joint
        du_run = np.abs(np.diff(u[100:k_e], axis=0)).max()
        du_ramp = np.abs(np.diff(u[k_r - 1 : k_r + int(2 * ramp * rate)], axis=0)).max()
        assert du_ramp <= max(2.0 * du_run, 1e-3), (du_ramp, du_run)  # no jump in the input
        v_max = np.array([lm.v_max for lm in make_plant("lle").limits])
        assert np.all(np.abs(np.diff(q, axis=0)) <= v_max * dt)  # nor in the positions
        t_r = d["t_ns"][k_r - 1] * 1e-9
        for j in tf.LLE:  # each PID restarted its reference from the measured position
            cs = np.array([m.data for m in c.messages(f"/exo/{j}/controller_state")])
            after = cs[cs[:, 0] >= t_r - 0.5 * dt]
            assert after.shape[0] > 10
            r0, y0 = after[0, 1], after[0, 2]
            assert abs(r0 - y0) <= 0.02, (j, r0, y0)
            steps = np.diff(after[: int(ramp * rate / every), 1])
            assert np.abs(steps).max() <= every * v_max[0] * dt + 1e-12
        states = [m.data for m in c.messages(topics.SAFETY_STATE)]
        assert states[-3:] == ["ESTOP", "RAMP_IN", "RUNNING"]
    finally:
        c.close()


def test_reference_beyond_the_rom_is_clamped_on_the_host(graph, tmp_path):  # noqa: F811
    # real time at 500 Hz, controller_state every 5th step, a client on those topics and
    # /diagnostics only: a Python subscriber keeps up on a loaded machine (in lockstep the
    # host outruns it and the reliable keep-last writer overwrites unacknowledged samples)
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    c = tf.GraphClient("rom_client")
    c.collect("/diagnostics", DiagnosticArray)
    for j in tf.LLE:
        c.collect(f"/exo/{j}/controller_state", Float64MultiArray)
    try:
        _rom_clamped(graph, c, tmp_path)
    finally:
        c.close()


def _rom_clamped(g: NodeGroup, c, tmp_path) -> None:
    rate, seconds, margin, every = 500.0, 3.0, 0.25, 5
    trace = tmp_path / "plant.npz"
    start_composed(
        g,
        "lle",
        tf.LLE,
        tf.LLE_GAINS,
        plant={
            "rate_hz": rate, "mode": "realtime", "sched_priority": 50, "duration": seconds,
            "trace_file": str(trace),
        },
        pid={"safety.soft_margin": margin, "controller_state_every": every},
        trajectory={"mode": "gait"},
        # the client's controller_state subscriptions matched before the first cycle (on a
        # loaded machine DDS discovery can outlast the host's start-up)
        host={"wait_subscribers": 1,
              "wait_topics": [f"/exo/{j}/controller_state" for j in tf.LLE]},
    )  # fmt: skip
    assert g.wait_exit("plant_sim", 300) == 0, g.logs()
    d = tf.load_trace(trace)
    q = d["q"]
    n = q.shape[0]
    lim = make_plant("lle").limits
    _, raw, _ = reference_array(GaitReference(f=np.pi), 1.0 / rate, n)
    beyond = 0
    for i, j in enumerate(tf.LLE):
        lo, hi = lim[i].q_min + margin, lim[i].q_max - margin
        asked_out = (raw[:, i] < lo) | (raw[:, i] > hi)
        beyond += int(asked_out.sum())
        states = c.messages(f"/exo/{j}/controller_state")
        refs = np.array([m.data[1] for m in states])
        assert len(refs) > 0.9 * n / every, (j, len(refs))
        assert np.all(refs >= lo - 1e-12) and np.all(refs <= hi + 1e-12), (j, refs.min())
        if asked_out.any():
            assert np.any((refs == lo) | (refs == hi)), j  # it sat at the bound
        assert lim[i].q_min - 1e-9 <= q[:, i].min() and q[:, i].max() <= lim[i].q_max + 1e-9
    assert beyond > 0  # the gait did ask for references beyond the soft ROM
    clamped = [
        int(tf.kv(tf.last_status(c, f"pid_{j}")).get("reference_clamped", "0"))
        for j in tf.LLE
        if tf.last_status(c, f"pid_{j}") is not None
    ]
    assert sum(clamped) > 0
    assert tf.fault_statuses(c) == []  # clamping is not a fault
