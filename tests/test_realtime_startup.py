"""Real-time start-up: the command watchdog is armed only once every controller answered
(issue 17 §2). Alone, with no fuzzer, a real-time start latched a ``command_timeout`` in 1
of 2 runs.

The arming rule (``plant_sim.hold_arming``) is tested on the supervisor with explicit
times; then a real-time graph is started 20 times (one plant process each, the PID nodes
and the trajectory kept): no start may report a ``command_timeout`` in its start-up, the
first ``command_arm_delay`` after every controller answered the clocked run.

Measured on the loaded 2-core machine (load average 10, 40 starts): the only timeouts came
0.61-0.92 s after the clock started, after the start-up: 40-60 ms stalls of a loaded
machine, which the 40 ms timeout reports by design (docs/safety.md, *Watchdogs*).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import GraphClient, NodeGroup, isolated_env

from exo_msgs_py import topics
from exo_ros.nodes.plant_sim import hold_arming
from exo_sim.plants import make_plant
from exo_sim.safety import JointSafetyLimits, PlantSupervisor, SafetyConfig


def supervisor() -> PlantSupervisor:
    plant = make_plant("rax1_linear")
    limits = [JointSafetyLimits.from_joint_limits(lim) for lim in plant.limits]
    return PlantSupervisor(limits, SafetyConfig.for_rate(1000.0), watchdogs=True)


def step(sup: PlantSupervisor, now: float) -> np.ndarray:
    return sup.filter_input(now, [0.1, 0.1], [0.0, 0.0], [1.0, 1.0], now)


def test_arming_waits_for_every_controller():
    sup = supervisor()
    dogs = [sup.watchdogs.dogs[j] for j in ("j1", "j2")]
    delay, timeout = sup.config.command_arm_delay, sup.config.command_timeout
    sup.on_command("j1", 0.0)  # warm-up answers, long before the clock starts
    sup.on_command("j2", 0.0)
    start = 2.0
    sup.on_command("j1", start + 0.001)  # j1 answers the clocked run at once, j2 late
    t, armed = start, False
    while t < start + delay + 0.3:  # j2 silent; j1 stalls after its first answer too
        armed = hold_arming(dogs, t, start)
        u = step(sup, t)
        if t > start + 0.001 + timeout:
            assert u[0] == 0.0  # a stale command zeroes the input at once...
        t += 0.001
    assert not armed and not sup.latch.active  # ...but is no fault before arming
    t_all = t
    sup.on_command("j2", t_all)
    sup.on_command("j1", t_all)
    assert hold_arming(dogs, t_all, start)
    step(sup, t_all)
    # armed from the last answer on: a stall shorter than the arm delay is still no fault
    step(sup, t_all + delay - 0.01)
    assert not sup.latch.active
    step(sup, t_all + delay + 0.01)
    assert {f.reason for f in sup.latch.active} == {"command_timeout"}


def test_without_the_hold_a_warm_up_answer_arms_too_early():
    """The failure the hold prevents: the arm delay counted from a warm-up answer."""
    sup = supervisor()
    sup.on_command("j1", 0.0)
    sup.on_command("j2", 0.0)
    sup.on_command("j1", 2.001)
    step(sup, 2.0 + sup.config.command_timeout + 0.01)  # j2 not answered the clock yet
    assert any(f.reason == "command_timeout" for f in sup.latch.active)


def test_twenty_real_time_starts_without_a_command_timeout(tmp_path):
    rate, n_starts = 500.0, 20
    common = {"robot": "rax1_linear", "rate_hz": rate, "mode": "realtime"}
    gains = {f"gains.{j}.{k}": v for j, g in (("j1", (7.0, 1.0, 0.5)), ("j2", (9.0, 5.0, 0.5)))
             for k, v in zip(("kp", "ki", "kd"), g, strict=True)}
    faults: list[list[str]] = []
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        for j in ("j1", "j2"):
            g.start("pid_controller", {**common, "joint": j, **gains}, name=f"pid_{j}")
        g.start("trajectory", {"robot": "rax1_linear", "rate_hz": rate})
        client = GraphClient("test_rt_startup_client")
        client.collect(topics.DIAGNOSTICS, DiagnosticArray)
        try:
            for j in ("j1", "j2"):
                client.wait_for_node_ready(f"pid_{j}", 240.0)
            for k in range(n_starts):
                n0 = len(client.messages(topics.DIAGNOSTICS))
                trace = tmp_path / f"plant_{k}.npz"
                g.start("plant_sim", {**common, "duration": 1.0, "trace_file": str(trace)})
                assert g.wait_exit("plant_sim", 300) == 0, g.logs()
                g.procs[f"plant_sim_{k}"] = g.procs.pop("plant_sim")  # exited; next start
                with np.load(trace) as d:
                    wall0 = float(d["wall_ns"][0]) * 1e-9
                found = [
                    round(float(kv["t"]) - wall0, 4)
                    for arr in client.messages(topics.DIAGNOSTICS)[n0:]
                    for st in arr.status
                    if st.name.startswith(topics.SUPERVISOR_NODE)  # its faults
                    for kv in [{v.key: v.value for v in st.values}]
                    if kv.get("reason") == "command_timeout"
                ]
                faults.append(found)
                print(k, found, flush=True)
        finally:
            client.close()
    # the start-up: arming waits for the clocked answers (at once, unless a controller is
    # late), then command_arm_delay (0.5 s)
    early = [(k, f) for k, f in enumerate(faults) if any(t < 0.5 for t in f)]
    assert not early, f"{len(early)} of {n_starts} starts timed out in start-up: {early}"
    late = [(k, f) for k, f in enumerate(faults) if f]
    print(f"command_timeout after the start-up (load stalls): {len(late)} of {n_starts} "
          f"starts, s after the clock start: {late}")
