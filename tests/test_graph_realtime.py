"""Real-time node graph: the plant steps on the wall clock and reports rate and jitter.

A short (3 s) LLE run at 500 Hz in real processes over DDS. Timing figures on a shared,
loaded machine are noisy, so the thresholds here are functional (the benchmark
bench/bench_graph.py measures the targets): the schedule holds on average, the PID nodes
answer the states as they arrive, the legs follow the gait, and /diagnostics carries the
achieved rate and jitter.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import GraphClient, NodeGroup, isolated_env

from exo_msgs_py import convert, topics
from exo_sim.closed_loop import simulate
from exo_sim.pid import PIDConfig
from exo_sim.plants import make_plant
from exo_sim.references import GaitReference, reference_array
from exo_tuner.io import read_gains

GAINS = Path(__file__).resolve().parents[1] / "exo_ros" / "config" / "lle_abbo_gains.yaml"
RATE, DURATION = 500.0, 3.0


def test_realtime_lle_graph_holds_the_rate_and_reports_jitter(tmp_path):
    base = {"robot": "lle", "rate_hz": RATE}
    trace = tmp_path / "rt.npz"
    client = GraphClient("test_realtime_client")
    client.collect(topics.DIAGNOSTICS, DiagnosticArray)
    try:
        with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
            for j in topics.joint_names("lle"):
                g.start(
                    "pid_controller",
                    {**base, "joint": j, "mode": "realtime"},
                    name=topics.pid_node_name(j),
                    params_files=[GAINS],
                )
            g.start("trajectory", {**base, "mode": "gait"})
            plant = g.start(
                "plant_sim",
                {**base, "mode": "realtime", "duration": DURATION, "trace_file": str(trace)},
            )
            assert g.wait_exit("plant_sim", 240.0) == 0, g.logs()
            out = plant.output()
        diags = [
            convert.diagnostic_values(st)
            for m in client.messages(topics.DIAGNOSTICS)
            for st in m.status
            if st.name == topics.PLANT_NODE
        ]
    finally:
        client.close()

    with np.load(trace) as d:
        tr = {k: d[k] for k in d.files}
    n = int(RATE * DURATION)
    assert abs(len(tr["wall_ns"]) - n) <= 1
    wall = tr["wall_ns"] * 1e-9
    achieved = (len(wall) - 1) / (wall[-1] - wall[0])
    assert abs(achieved - RATE) <= 0.10 * RATE, f"achieved {achieved:.2f} Hz"
    # stamps are on the schedule (k * dt_ns from the start), whatever the jitter
    assert np.array_equal(np.diff(tr["t_ns"]), np.full(len(tr["t_ns"]) - 1, 2_000_000))

    # the PID nodes answer the states as they arrive: a command usually answers one of the
    # last few states (0 = the previous one; a loaded machine adds a few steps of lag)
    # (the plant starts its clock only once every PID node has answered state 0, so even
    # a cold numba cache costs no step: every joint has a command from the first step)
    lag = tr["command_lag"]
    assert lag.min() >= 0, f"a joint had sent no command at step {int(np.argmin(lag))}"
    assert lag[0] == 0, f"first step answered {lag[0]} steps late"
    answered = float(np.mean(lag == 0))
    assert np.median(lag) <= 10, f"median command lag {np.median(lag)} steps"
    assert np.percentile(lag, 90) <= 50

    # the legs follow the gait like the offline closed loop of the same gains does (the
    # real-time loop differs by its command lag, so only the shape is compared)
    n_q = len(tr["q"])
    _, r, _ = reference_array(GaitReference(), 1.0 / RATE, n_q)
    g = read_gains([GAINS], topics.joint_names("lle"))[None]
    offline = simulate(make_plant("lle"), g, r, 1.0 / RATE, pid_config=PIDConfig(-12.0, 12.0))
    hip = tr["q"][:, 0]
    assert np.ptp(hip) > 0.2
    assert np.corrcoef(hip, offline.q[0][:, 0])[0, 1] > 0.7

    # rate and jitter are reported on /diagnostics and in the final log line
    rt = [d for d in diags if "rate_achieved_hz" in d]
    assert rt, "plant_sim published no real-time statistics on /diagnostics"
    last = rt[-1]
    assert last["mode"] == "realtime"
    assert abs(float(last["rate_achieved_hz"]) - RATE) <= 0.10 * RATE
    for key in ("period_error_p50_ms", "period_error_p99_ms", "missed_steps"):
        assert math.isfinite(float(last[key]))
    assert "rate_achieved_hz" in out and "period_error_p99_ms" in out
    p99 = float(tr["period_error_p99_ms"])
    print(
        f"real time {RATE:g} Hz: achieved {achieved:.2f} Hz, p99 period error {p99:.3f} ms, "
        f"missed {int(tr['missed_steps'])}, answered in time {answered:.1%}"
    )
