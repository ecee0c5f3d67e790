"""Fault injection with real processes over DDS (issue 7, docs/safety.md).

Every test starts the real node executables (``plant_sim``, ``pid_controller``,
``trajectory``) in their own processes, injects one fault, and asserts on what happened:
the plant's applied inputs and positions (its ``trace_file``), ``/joint_states``,
``/diagnostics``, the drop counters and the parameter services. Isolation: the session's
``ROS_DOMAIN_ID`` and localhost-only discovery (``tests/conftest.py``).

The RAX-1 linear model (eq. 9) runs the cheap tests. On it ``/joint_states`` effort *is* the
applied input u, which lets a subscriber see the input. The LLE runs the e-stop test, because
with zero input its legs hang, damped, inside their ROM. The undamped eq. 9 ``j2`` would
swing through its lower bound.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from graph_helpers import REPO_ROOT, GraphClient, NodeGroup, isolated_env

from exo_sim.pid import GAIN_NAMES
from exo_tuner.io import read_gains

pytestmark = pytest.mark.timeout(420)

CONFIG = REPO_ROOT / "exo_ros" / "config"
RAX_GAINS = CONFIG / "rax1_abc_gains.yaml"
LLE_GAINS = CONFIG / "lle_abbo_gains.yaml"
RAX = ("j1", "j2")
LLE = ("left_hip", "left_knee", "right_hip", "right_knee")
GAIN_KEYS = GAIN_NAMES


# --- helpers -------------------------------------------------------------------------------
def gains_of(path: Path, joints) -> np.ndarray:
    """``(n_joints, 6)`` gains of a params file as written by exo-tune."""
    return read_gains([path], joints)


def start_graph(
    g: NodeGroup,
    robot: str,
    joints,
    gains: Path,
    *,
    plant: dict,
    pid: dict | None = None,
    trajectory: dict | None = None,
    pid_per_joint: dict | None = None,
) -> None:
    """Start plant_sim, one pid_controller per joint and (unless None) the trajectory node."""
    common = {"robot": robot, "rate_hz": plant["rate_hz"], "mode": plant.get("mode", "lockstep")}
    # these tests check the zero-input ESTOP ('short'); the braking law: test_safe_stop.py
    g.start("plant_sim", {**common, "safety.safe_stop": "short", **plant})
    for j in joints:
        params = {**common, "joint": j, **(pid or {}), **((pid_per_joint or {}).get(j, {}))}
        g.start("pid_controller", params, name=f"pid_{j}", params_files=[gains])
    if trajectory is not None:
        tparams = {"robot": robot, "rate_hz": plant["rate_hz"], **trajectory}
        g.start("trajectory", tparams)


def statuses(client: GraphClient) -> list:
    """Every DiagnosticStatus received so far, in order."""
    return [s for arr in client.messages("/diagnostics") for s in arr.status]


def kv(status) -> dict[str, str]:
    return {v.key: v.value for v in status.values}


def estop_time(client: GraphClient) -> float | None:
    """Sim time (s) of the last e-stop (its ``estop`` fault on /diagnostics), or None."""
    t = None
    for s in statuses(client):
        v = kv(s)
        if v.get("reason") == "estop" and "t" in v:
            t = float(v["t"])
    return t


def last_state_time(client: GraphClient) -> float:
    """Stamp (s) of the newest /joint_states the client has received (-inf: none)."""
    msgs = client.messages("/joint_states")
    if not msgs:
        return -math.inf
    st = msgs[-1].header.stamp
    return st.sec + st.nanosec * 1e-9


def wait_after_estop(client: GraphClient, seconds: float, timeout: float = 300.0) -> None:
    """Wait until the client has seen ``seconds`` (sim) of states after the e-stop's own
    time: a count of states received since the call returned is not, when the client
    lags behind a fast lockstep plant (it collected /diagnostics and /joint_states)."""
    client.wait_for(lambda: estop_time(client) is not None, timeout,
                    "the e-stop's fault on /diagnostics")
    t_e = estop_time(client)
    client.wait_for(lambda: last_state_time(client) >= t_e + seconds, timeout,
                    f"{seconds:g} s (sim) after the e-stop")


def level(status) -> int:
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def fault_statuses(client: GraphClient, joint: str | None = None, reason: str | None = None):
    """ERROR statuses that carry a fault (``joint``/``reason`` key/values)."""
    out = []
    for s in statuses(client):
        d = kv(s)
        if level(s) == 2 and "reason" in d and "joint" in d:
            if (joint is None or d["joint"] == joint) and (reason is None or d["reason"] == reason):
                out.append(s)
    return out


def last_status(client: GraphClient, name: str):
    found = [s for s in statuses(client) if s.name == name]
    return found[-1] if found else None


def call_trigger(client: GraphClient, service: str, timeout: float = 15.0):
    """Call a ``std_srvs/Trigger`` service; return the response."""
    from std_srvs.srv import Trigger

    cli = client.node.create_client(Trigger, service)
    assert cli.wait_for_service(timeout_sec=timeout), f"{service} not available"
    fut = cli.call_async(Trigger.Request())
    end = time.monotonic() + timeout
    while not fut.done():
        assert time.monotonic() < end, f"no answer from {service}"
        time.sleep(0.005)
    client.node.destroy_client(cli)
    return fut.result()


def load_trace(path: Path) -> dict:
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


@pytest.fixture()
def graph(tmp_path):
    env = isolated_env()
    with NodeGroup(env=env, log_dir=tmp_path / "logs") as g:
        yield g


def make_client(name: str = "fault_injector") -> GraphClient:
    """A client collecting /diagnostics, /joint_states, the safety state, controller states."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from exo_msgs_py import qos, topics

    c = GraphClient(name)
    c.collect("/diagnostics", DiagnosticArray)
    c.collect("/joint_states", JointState)
    c.collect(topics.SAFETY_STATE, String, qos=qos.SAFETY_STATE_QOS)
    for j in RAX + LLE:
        c.collect(f"/exo/{j}/controller_state", Float64MultiArray)
    return c


@pytest.fixture()
def client():
    c = make_client()
    yield c
    c.close()


# --- 1. a PID node killed mid-run, real time -------------------------------------------------
KILL_RATE = 250.0  # Hz, RAX-1 linear: effort on /joint_states is the input u applied


def run_pid_kill(
    graph: NodeGroup, client: GraphClient, trace: Path, command_timeout: float = 0.0
) -> dict:
    """Run the real-time RAX-1 graph, SIGKILL ``pid_j2`` mid-run, hold the ESTOP, stop.

    The graph first runs 1 s with j2 driven and no fault. A stall of a loaded machine
    longer than the command timeout trips the watchdog before the kill; a reset does not
    help then (in ESTOP the frictionless eq. 9 j2 spring keeps swinging, and ramps back in
    to a velocity fault), so the graph is started afresh, up to 4 times. After the kill it
    waits (bounded) for the ``command_timeout`` fault of j2 on /diagnostics, and for a
    plant status that has counted 0.5 s of steps in ESTOP; then it stops the plant with
    SIGINT, which writes its trace. ``command_timeout`` 0 keeps the plant's default.

    Returns ``t_kill_ns`` (``CLOCK_MONOTONIC``: the clock of the plant's ``wall_ns``),
    the trace, the faults and the last plant status after the kill, the states the client
    saw after it, and the number of attempts. Used by this test and by
    ``bench/bench_safety_latency.py``.
    """
    from sensor_msgs.msg import JointState

    from exo_msgs_py import qos, topics

    rate = KILL_RATE
    seen: list[tuple[int, int, float, float]] = []  # (receipt ns, stamp ns, u_j1, u_j2)

    def on_state(m: JointState) -> None:
        if len(m.effort) == 2:
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            seen.append((time.monotonic_ns(), stamp, m.effort[0], m.effort[1]))

    client.node.create_subscription(JointState, "/joint_states", on_state, qos.DATA_QOS)
    plant = {
        "rate_hz": rate,
        "mode": "realtime",
        "trace_file": str(trace),
        "safety.command_timeout": float(command_timeout),
    }
    logs = graph.log_dir
    for attempt in range(4):
        if attempt:
            print(f"attempt {attempt}: a fault before the kill (loaded machine?), restart")
            graph.stop_all()
            graph.procs.clear()
            graph.log_dir = logs / f"attempt{attempt}"
            graph.log_dir.mkdir(parents=True, exist_ok=True)
        n_faults, since = len(fault_statuses(client)), time.time_ns()  # (real-time stamps)
        start_graph(
            graph,
            "rax1_linear",
            RAX,
            RAX_GAINS,
            plant=plant,
            pid={"mode": "realtime"},
            trajectory={"mode": "exercise", "exercise": "abduction", "form": "sine"},
        )
        client.wait_for(  # (states of this plant only: a lagging client still delivers old ones)
            lambda t0=since, nf=n_faults: (
                sum(1 for s in list(seen) if s[1] >= t0 and s[3] != 0.0) > rate
                or len(fault_statuses(client)) > nf
            ),
            180,
            "j2 driven with a non-zero input for 1 s",
        )
        if len(fault_statuses(client)) == n_faults:
            break
    else:
        pytest.fail("the real-time graph never ran 1 s without a fault")
    graph.check_alive()
    n_before, n_diag = len(fault_statuses(client)), len(client.messages("/diagnostics"))
    t_kill_ns = time.monotonic_ns()
    os.kill(graph["pid_j2"].pid, signal.SIGKILL)
    client.wait_for(
        lambda: any(
            kv(s)["joint"] == "j2" and kv(s)["reason"] == "command_timeout"
            for s in fault_statuses(client)[n_before:]
        ),
        60,
        "a command_timeout fault for j2 on /diagnostics after the kill",
    )

    def plant_status():  # the last 1 Hz status of the safety supervisor since the kill
        found = [
            kv(st)
            for arr in client.messages("/diagnostics")[n_diag:]
            for st in arr.status
            if st.name == topics.SUPERVISOR_NODE
        ]
        return found[-1] if found else None

    client.wait_for(
        lambda: (st := plant_status()) is not None
        and st["safety_state"] == "ESTOP"
        and int(st["steps_zero_input"]) >= 0.5 * rate,
        60,
        "a supervisor status counting 0.5 s of steps in ESTOP",
    )
    graph.check_alive(exclude=["pid_j2"])
    assert graph["plant_sim"].stop() == 0, graph.logs()
    return {
        "t_kill_ns": t_kill_ns,
        "trace": load_trace(trace),
        "faults": fault_statuses(client)[n_before:],
        "status": plant_status(),
        "seen": [s for s in list(seen) if s[0] > t_kill_ns],
        "attempts": attempt + 1,
    }


def watchdog_figures(run: dict, joint: int = 1) -> dict:
    """What the plant's own trace says about the kill of ``pid_<RAX[joint]>``.

    Trace layout (real time): state ``k`` is published at ``wall_ns[k]`` (monotonic); the
    input ``u[k]`` applied from state ``k`` on is decided just before state ``k + 1`` is
    published, so ``wall_ns[k + 1]`` is the plant's clock when it applied ``u[k]``.
    Returns the step indices of the kill (first state published after it), of the first
    zero input of ``joint`` and of the ESTOP (from the supervisor's status: the step of its
    ``sim_time`` minus ``steps_zero_input``, counted in one snapshot), and the plant-clock
    latencies.
    """
    tr = run["trace"]
    wall, u = tr["wall_ns"].astype(np.int64), tr["u"]
    n = u.shape[0]
    k_kill = int(np.searchsorted(wall, run["t_kill_ns"]))
    after = np.arange(max(k_kill - 1, 0), n - 1)  # inputs decided after the kill
    zero = after[u[after, joint] == 0.0]
    k_zero = int(zero[0]) if zero.size else -1
    st = run["status"]
    k_estop = round(float(st["sim_time"]) * KILL_RATE) - int(st["steps_zero_input"])

    def at(k: int) -> float:  # plant clock (s) at which the input u[k] was applied
        return float(wall[k + 1]) * 1e-9

    def gap(k: int) -> float:  # plant clock from the step before to the one after u[k]
        return float(wall[k + 1] - wall[max(k - 1, 0)]) * 1e-9

    t_kill = run["t_kill_ns"] * 1e-9
    ok_zero, ok_estop = 0 <= k_zero < n - 1, 0 <= k_estop < n - 1
    return {
        "k_kill": k_kill,
        "k_zero": k_zero,
        "k_estop": k_estop,
        "n_steps": n,
        "steps_to_zero": k_zero + 1 - k_kill,
        "latency_s": at(k_zero) - t_kill if ok_zero else math.inf,
        "estop_latency_s": at(k_estop) - t_kill if ok_estop else math.inf,
        "zero_gap_s": gap(k_zero) if ok_zero else math.nan,
        "estop_gap_s": gap(k_estop) if ok_estop else math.nan,
        "max_period_s": float(np.diff(wall).max()) * 1e-9,
    }


def test_killed_pid_trips_the_command_watchdog_input_zeroed_held_and_reported(
    graph, client, tmp_path
):
    """SIGKILL a real-time PID node: its joint gets zero input once the command is older
    than the configured timeout, at the first plant step after it; the fault is reported
    once; the graph escalates to ESTOP and holds zero input on every joint.

    Timing is checked against the design, on the plant's own clock (its trace): the age
    of the last command when the input was cut lies between the timeout and the timeout
    plus the two plant periods around that step, whatever the machine's load. The timeout
    is set to 0.2 s (default 40 ms at 250 Hz), which the stalls of a loaded machine do not
    reach before the kill; the watchdog law is the same. The kill-to-zero latency with
    the default timeout (the 50 ms of docs/safety.md) is bench/bench_safety_latency.py's.
    """
    from exo_msgs_py import topics
    from exo_sim.safety import SafetyConfig

    cfg = SafetyConfig.for_rate(KILL_RATE, command_timeout=0.2)
    timeout, estop_after = cfg.command_timeout, cfg.command_estop_after
    run = run_pid_kill(graph, client, tmp_path / "plant.npz", command_timeout=timeout)
    f = watchdog_figures(run)
    u = run["trace"]["u"]
    print(
        f"pid_j2 SIGKILLed: j2 zero input {f['latency_s'] * 1e3:.1f} ms later on the plant's "
        f"clock ({f['steps_to_zero']} steps; timeout {timeout * 1e3:g} ms), ESTOP "
        f"{f['estop_latency_s'] * 1e3:.1f} ms later; largest plant period "
        f"{f['max_period_s'] * 1e3:.1f} ms"
    )
    k_kill, k_zero, k_estop = f["k_kill"], f["k_zero"], f["k_estop"]
    assert k_zero >= 0, "j2 never got zero input after the kill"
    # until the watchdog fired, j2 kept the held (non-zero) last command; from then on its
    # input is exactly zero, to the end of the run (nothing resets it)
    assert np.all(u[k_kill : k_zero, 1] != 0.0)
    assert np.all(u[k_zero:, 1] == 0.0)

    # /diagnostics names the joint and the reason, once, with the configured limit
    faults = [s for s in run["faults"] if kv(s)["reason"] == "command_timeout"]
    assert len(faults) == 1 and faults[0].name == "safety_supervisor: j2", [kv(s) for s in faults]
    d = kv(faults[0])
    assert d["joint"] == "j2" and float(d["limit"]) == pytest.approx(timeout)
    assert "j2: command_timeout" in faults[0].message
    assert "no command; input held at zero" in faults[0].message
    # the age of the last command when the plant cut the input: past the timeout, and by
    # no more than the plant periods around that step (the watchdog runs once a step)
    age = float(d["value"])
    assert timeout < age <= timeout + f["zero_gap_s"] + 1e-6, (age, f)
    # a generous wall bound on the plant's clock from the kill to the zero input: commands
    # still in flight at the kill add their delivery (precise figure: the benchmark)
    assert 0.0 < f["latency_s"] <= timeout + 1.0, f

    # the dead controller stops the graph: ESTOP after a further command_estop_after,
    # latched (no reset): exactly zero input on every joint from then to the end
    assert any(m.data == "ESTOP" for m in client.messages(topics.SAFETY_STATE))
    st = run["status"]  # the supervisor's own count: one ESTOP, latched, no reset
    assert (st["safety_state"], st["estops"], st["resets"]) == ("ESTOP", "1", "0"), st
    assert k_estop >= k_zero, f
    assert np.all(u[k_estop:] == 0.0)
    assert u.shape[0] - k_estop >= 0.4 * KILL_RATE, "the safe state was not held for long"
    held = f["estop_latency_s"] - f["latency_s"]  # plant clock from the zero to the ESTOP
    slack = f["zero_gap_s"] + f["estop_gap_s"]  # one watchdog check a step, at each end
    assert held < estop_after + slack, (held, f)
    if held <= estop_after - slack:
        # earlier only for another ERROR fault at that step: with zero input the eq. 9 j2
        # spring swings back from the exercise, fast (velocity_limit) or below its ROM
        limit_faults = [
            round(float(kv(s)["t"]) * KILL_RATE)
            for s in run["faults"]
            if kv(s)["reason"] in ("velocity_limit", "hard_limit")
        ]
        assert any(abs(k - k_estop) <= 1 for k in limit_faults), (held, f, limit_faults)
    # what a subscriber saw: the killed joint at zero input, and in the end both
    seen = run["seen"]
    assert any(u2 == 0.0 for *_t, _u1, u2 in seen)
    assert seen[-50:] and all(u1 == 0.0 and u2 == 0.0 for *_t, u1, u2 in seen[-50:])


# --- 2. a flood of malformed messages ------------------------------------------------------
def _flood_messages():
    """(topic, message, reason) triples: NaN, wrong length and unknown names on every input."""
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def js(names, pos=(), eff=()):
        return JointState(name=list(names), position=list(pos), effort=list(eff))

    def ref(names, pos):
        return JointTrajectory(
            joint_names=list(names), points=[JointTrajectoryPoint(positions=list(pos))]
        )

    nan = math.nan
    return [
        ("/joint_states", js(RAX, [nan, 0.0]), "non_finite"),
        ("/joint_states", js(RAX, [0.0]), "wrong_length"),
        ("/joint_states", js(("j1", "elbow"), [0.0, 0.0]), "unknown_joint"),
        ("/exo/reference", ref(RAX, [0.1, math.inf]), "non_finite"),
        ("/exo/reference", ref(RAX, [0.1, 0.2, 0.3]), "wrong_length"),
        ("/exo/reference", ref(("j2", "wrist"), [0.1, 0.2]), "unknown_joint"),
        ("/exo/j2/command", js(["j2"], eff=[nan]), "non_finite"),
        ("/exo/j2/command", js(["j2"], eff=[1.0, 2.0]), "wrong_length"),
        ("/exo/j2/command", js(["j1"], eff=[1.0]), "unknown_joint"),
    ]


def test_malformed_flood_is_dropped_counted_and_the_loop_keeps_tracking(graph, client, tmp_path):
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from exo_msgs_py import qos
    from exo_sim.closed_loop import simulate
    from exo_sim.plants import make_plant
    from exo_sim.references import ExerciseReference, ShoulderExercise

    # the plant runs until stopped (not for a fixed time that the flood may outlast): it is
    # stopped once every counter has reached the flood and j2 has run its exercise
    rate, seconds, n_each = 250.0, 3600.0, 40
    trace = tmp_path / "plant.npz"
    start_graph(
        graph,
        "rax1_linear",
        RAX,
        RAX_GAINS,
        plant={"rate_hz": rate, "duration": seconds, "trace_file": str(trace)},
        trajectory={"mode": "exercise", "exercise": "abduction", "form": "sine"},
    )
    pubs = {
        t: client.node.create_publisher(
            JointState if t != "/exo/reference" else JointTrajectory, t, qos.DATA_QOS
        )
        for t in ("/joint_states", "/exo/reference", "/exo/j2/command")
    }
    # every receiver matched (plant: command; 2 PIDs + trajectory: states; 2 PIDs: references)
    need = {"/joint_states": 3, "/exo/reference": 2, "/exo/j2/command": 1}
    client.wait_for(
        lambda: all(
            pubs[t].get_subscription_count() >= need[t] + (t == "/joint_states") for t in need
        ),
        180,
        "every receiver of the flood",
    )
    client.wait_for(lambda: len(client.messages("/joint_states")) > 50, 180, "the loop running")
    flood = _flood_messages()
    published = {(t, r): 0 for t, _m, r in flood}  # what the client wrote, per topic/reason
    for _ in range(n_each):  # paced: a deep-but-finite queue must not overflow
        for topic, msg, reason in flood:
            pubs[topic].publish(msg)
            published[topic, reason] += 1
        time.sleep(0.01)
        graph.check_alive()
    expect = {
        "plant_sim": ["/exo/j2/command"],
        "pid_j1": ["/joint_states", "/exo/reference"],
        "pid_j2": ["/joint_states", "/exo/reference"],
        "trajectory": ["/joint_states"],
    }
    # the client's own writers, as the receivers' ledgers name them (input.<topic>.
    # lost_by_publisher: "<guid>: lost of sent"): the readers are best effort, so a sample the
    # transport or a full keep-last history lost is counted as lost, per writer
    me = client.node.get_name()
    mine = {
        t: {bytes(e.endpoint_gid).hex(".", 4) for e in client.node.get_publishers_info_by_topic(t)
            if e.node_name == me}
        for t in pubs
    }
    assert all(len(g) == 1 for g in mine.values()), mine

    def lost_of_mine(values: dict[str, str], topic: str) -> int:
        row = values.get(f"input.{topic}.lost_by_publisher", "")
        for item in filter(None, row.split(", ")):
            gid, counts = item.split(": ")
            if gid in mine[topic]:
                return int(counts.split(" of ")[0])
        return 0

    short: dict[str, str] = {}  # the last mismatch seen, for the timeout message

    def counted() -> bool:
        """Every bad message the client wrote is accounted for, per node and topic: dropped
        by its reason, or as ``over_budget`` (dropped unparsed: more than the per-cycle
        budget waited, as when a loaded node works through a backlog), or lost before it
        was taken (sequence gap of the client's writer); never more than were sent, and
        none taken."""
        for node, topics in expect.items():
            st = last_status(client, f"{node}: input")
            if st is None:
                short.update(node=node, status="none yet")
                return False
            values = kv(st)
            for topic in topics:
                reasons = [reason for t, _m, reason in flood if t == topic]
                got = [int(values.get(f"dropped.{topic}.{r}", "0")) for r in reasons]
                over = int(values.get(f"dropped.{topic}.over_budget", "0"))
                sent = sum(published[topic, r] for r in reasons)
                by_reason = dict(zip(reasons, got, strict=True))
                assert all(g <= published[topic, r] for r, g in by_reason.items()), values
                lost = lost_of_mine(values, topic)
                if sum(got) + over + lost != sent:
                    short.clear()
                    short.update(node=node, topic=topic, sent=str(sent), lost=str(lost),
                                 over_budget=str(over), **{r: str(g) for r, g in by_reason.items()})
                    return False
        return True

    # a best-effort reader cannot know of the client's last samples if they were lost, or
    # refused by a content filter the flood switched on (no later sequence number shows the
    # gap): while the counts are short, the client writes one more bad message per topic
    # (its first kind) every 3 s, so the gap shows once the filter is off again; 3 s is
    # more than two 1 Hz statuses, so a status that counts the last one comes before the
    # next one is written (with 0.5 s, the count stayed one short for 180 s in one run)
    end = time.monotonic() + 180
    last_extra = time.monotonic()
    while not counted():
        assert time.monotonic() < end, f"drop counters short of the messages sent: {short}"
        if time.monotonic() - last_extra > 3.0:
            for topic in pubs:
                first = next((m, r) for t, m, r in flood if t == topic)
                pubs[topic].publish(first[0])
                published[topic, first[1]] += 1
            last_extra = time.monotonic()
        time.sleep(0.02)
    client.wait_for(lambda: any(len(m.position) == 2 and m.position[1] > 1.2
                                for m in client.messages("/joint_states")),
                    300, "j2 through its 0..90 deg exercise")
    for name in ("pid_j1", "pid_j2", "trajectory"):  # nothing crashed
        assert graph[name].poll() is None, graph[name].tail()
    assert graph["plant_sim"].stop(60) == 0, graph.logs()

    # the loop kept tracking: it equals the offline closed loop of the same gains/reference
    d = load_trace(trace)
    plant = make_plant("rax1_linear")
    n = d["q"].shape[0]
    ex = ExerciseReference(
        ShoulderExercise(exercise="abduction", form="sine"), tuple(d["y"][0].tolist()), RAX
    )
    r = np.asarray(ex.sample(np.arange(n) / rate)[0], dtype=float)
    off = simulate(plant, gains_of(RAX_GAINS, RAX), r, 1.0 / rate)
    np.testing.assert_allclose(d["q"], off.q[0], atol=1e-9)
    assert d["q"][:, 1].max() > 1.2  # and j2 did run the 0..90 deg exercise

    # ... and every bad message was dropped and counted, per node, topic and reason
    assert counted()
    st = last_status(client, "pid_j2: input")
    mine_lost = sum(lost_of_mine(kv(st), t) for t in expect["pid_j2"])
    sent_j2 = sum(n for (t, _r), n in published.items() if t in expect["pid_j2"])
    drops = {k: int(v) for k, v in kv(st).items() if k.startswith("dropped./")}
    flood_reasons = {r for _t, _m, r in flood} | {"over_budget"}
    of_flood = sum(n for k, n in drops.items() if k.rsplit(".", 1)[-1] in flood_reasons)
    assert level(st) == 1 and of_flood == sent_j2 - mine_lost, drops
    # anything else dropped is the graph's own schedule (a lockstep retry's repeated
    # reference arriving after its step: wrong_stamp), never a bad message taken
    rest = int(kv(st)["dropped_total"]) - of_flood
    assert rest == sum(n for k, n in drops.items() if k.endswith(".wrong_stamp")), drops
    assert "not finite" in kv(st)["last_drop./joint_states.non_finite"]


# --- 3. a reference beyond the range of motion ---------------------------------------------
def test_reference_beyond_rom_is_clamped_never_followed(graph, client, tmp_path):
    """A rogue reference publisher asks both joints for 1-2 rad below their ROM."""
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from exo_msgs_py import qos
    from exo_sim.plants import make_plant

    rate, seconds, margin = 250.0, 6.0, 0.1
    trace = tmp_path / "plant.npz"
    lim = {lm.name: lm for lm in make_plant("rax1_linear").limits}
    asked = {"j1": lim["j1"].q_min - 2.0, "j2": lim["j2"].q_min - 1.0}
    pub = client.node.create_publisher(JointTrajectory, "/exo/reference", qos.DATA_QOS)

    def rogue(msg: JointState) -> None:  # answer every state with the same out-of-ROM point
        out = JointTrajectory(
            joint_names=list(RAX),
            points=[
                JointTrajectoryPoint(positions=[asked["j1"], asked["j2"]], velocities=[0.0, 0.0])
            ],
        )
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    client.node.create_subscription(JointState, "/joint_states", rogue, qos.DATA_QOS)
    start_graph(
        graph,
        "rax1_linear",
        RAX,
        RAX_GAINS,
        plant={"rate_hz": rate, "duration": seconds, "trace_file": str(trace)},
        pid={"safety.soft_margin": margin},
        trajectory=None,
    )
    assert graph.wait_exit("plant_sim", 300) == 0
    d = load_trace(trace)
    q = d["q"]
    refs_at_bound: dict[str, bool] = {}
    for i, j in enumerate(RAX):
        states = client.messages(f"/exo/{j}/controller_state")
        refs = np.array([m.data[1] for m in states])
        assert len(refs) > 0.9 * q.shape[0]
        lo, hi = lim[j].q_min + margin, lim[j].q_max - margin
        refs_at_bound[j] = bool(np.any(refs == (lo if asked[j] < lo else hi)))
        assert np.all(refs >= lo - 1e-12) and np.all(refs <= hi + 1e-12), (
            j,
            refs.min(),
            refs.max(),
        )
        # the position never leaves the range of motion
        assert lim[j].q_min - 1e-9 <= q[:, i].min() and q[:, i].max() <= lim[j].q_max + 1e-9
    # the clamped value is what was followed: the reference in use sat at the soft bound,
    # and both joints settled there
    assert refs_at_bound["j1"] and refs_at_bound["j2"]
    assert q[-1] == pytest.approx([lim[j].q_min + margin for j in RAX], abs=0.02)
    client.wait_for(
        lambda: (
            last_status(client, "pid_j2") is not None
            and int(kv(last_status(client, "pid_j2"))["reference_clamped"]) > 0
        ),
        15,
        "pid_j2 diagnostics counting clamped references",
    )
    assert fault_statuses(client) == []  # clamping is not a fault


# --- 4. unstable gains pushed through the parameter service -----------------------------------
def test_unstable_gains_rejected_or_caught_before_leaving_the_rom(graph, client, tmp_path):
    from exo_sim.plants import make_plant
    from exo_sim.safety import plant_loop_growth_rate

    # the plant runs until stopped, once the e-stop has held for 2 s of sim time (a fixed
    # duration raced the fault against the wall-clock time of the service calls)
    rate, seconds = 250.0, 3600.0
    trace = tmp_path / "plant.npz"
    plant = make_plant("rax1_linear")
    lim = plant.limits[0]
    # j1 runs the rotation exercise; its tracking monitor is set tighter than the default
    start_graph(
        graph,
        "rax1_linear",
        RAX,
        RAX_GAINS,
        plant={"rate_hz": rate, "duration": seconds, "trace_file": str(trace)},
        pid_per_joint={"j1": {"safety.tracking_threshold": 0.1, "safety.tracking_window": 0.2}},
        trajectory={
            "mode": "exercise",
            "exercise": "rotation",
            "form": "sine",
            "range_deg": [0.0, 60.0],
        },
    )
    client.wait_for(
        lambda: len(client.messages("/exo/j1/controller_state")) > 2 * rate,
        180,
        "2 s of j1 control",
    )
    before = client.get_parameters("pid_j1", [f"gains.j1.{k}" for k in GAIN_KEYS], 30)

    # (a) violently unstable (pure I on the double integrator): rejected by validation
    wild = {"gains.j1.kp": 0.0, "gains.j1.ki": 1e4, "gains.j1.kd": 0.0}
    res = client.set_parameters_atomically("pid_j1", wild, 30)
    assert not res.successful and "unstable" in res.reason and "gains.j1" in res.reason
    assert client.get_parameters("pid_j1", list(before), 30) == before
    res = client.set_parameters("pid_j1", {"gains.j1.kp": -1.0}, 30)  # out of bounds
    assert not res[0].successful and "gains.j1.kp" in res[0].reason

    # (b) mildly unstable (PI on the double integrator): within what validation lets
    # through, so the tracking-error monitor has to catch it, before the ROM is left
    pi = [10.0, 9.9485, 0.0, 0.9521, 0.9198, 100.0]
    growth = plant_loop_growth_rate(plant, 0, pi, 1.0 / rate)
    assert 0.1 < growth < 10.0  # unstable, below safety.max_growth_rate
    t_set = time.time()
    res = client.set_parameters_atomically("pid_j1", {"gains.j1.kd": 0.0}, 30)
    assert res.successful, res.reason
    client.wait_for(lambda: fault_statuses(client, "j1"), 120, "a j1 fault")
    print(f"fault {time.time() - t_set:.1f} s after the gain change (growth {growth:.2f} 1/s)")
    first = fault_statuses(client, "j1")[0]
    assert kv(first)["reason"] == "tracking_error" and first.name == "pid_j1: j1", kv(first)
    client.wait_for(
        lambda: any(m.data == "ESTOP" for m in client.messages("/exo/safety_state")),
        180,
        "the graph in ESTOP",
    )
    # 2 s (sim) after the fault's own time (a count of states received since the client saw
    # ESTOP is not, when the client lags behind the fast lockstep plant)
    t_fault = float(kv(first)["t"])
    client.wait_for(lambda: last_state_time(client) >= t_fault + 2.0, 300,
                    "2 s (sim) of the plant in ESTOP")
    assert graph["plant_sim"].stop(60) == 0, graph.logs()
    d = load_trace(trace)
    u, q1 = d["u"], d["q"][:, 0]
    k_stop = int(np.flatnonzero(np.any(u != 0.0, axis=1))[-1]) + 1  # start of the final zeros
    assert k_stop < u.shape[0] - rate, "the graph was not stopped"
    assert np.all(u[k_stop:] == 0.0)  # zero input from the e-stop on, latched
    # before the monitor stopped it the joint never left its range of motion (after it, the
    # frictionless eq. 9 double integrator coasts: zero input does not brake it)
    assert lim.q_min <= q1[: k_stop + 1].min() and q1[: k_stop + 1].max() <= lim.q_max


# --- 5. e-stop, then reset ---------------------------------------------------------------------
def test_estop_then_reset_resumes_from_the_current_position_without_a_jump(graph, client, tmp_path):
    from exo_sim.plants import make_plant

    # the plant runs until stopped, once the client has seen 1.5 s (sim) after the reset: a
    # fixed duration let a fast lockstep plant end its run (and its e-stop/reset services)
    # before the client's calls came, on a loaded machine
    rate, seconds, ramp = 1000.0, 3600.0, 0.5
    dt = 1.0 / rate
    trace = tmp_path / "plant.npz"
    start_graph(
        graph,
        "lle",
        LLE,
        LLE_GAINS,
        plant={
            "rate_hz": rate,
            "duration": seconds,
            "trace_file": str(trace),
            "safety.ramp_time": ramp,
        },
        pid={"safety.ramp_time": ramp},
        trajectory={"mode": "gait"},
    )

    def n_states() -> int:
        return len(client.messages("/joint_states"))

    client.wait_for(lambda: n_states() > 1.2 * rate, 240, "1.2 s of gait")
    res = call_trigger(client, "/exo/estop")
    assert res.success, res.message

    wait_after_estop(client, 0.8, 120)  # 0.8 s (sim) in ESTOP
    again = call_trigger(client, "/exo/estop")
    assert again.success and "already" in again.message
    res = call_trigger(client, "/exo/reset")
    assert res.success, res.message
    assert not call_trigger(client, "/exo/reset").success  # nothing to reset any more
    t_reset = last_state_time(client)  # sim time the client had seen at the reset

    def controllers_past(t: float) -> bool:
        for j in LLE:
            cs = client.messages(f"/exo/{j}/controller_state")
            if not cs or cs[-1].data[0] < t:
                return False
        return True

    client.wait_for(lambda: controllers_past(t_reset + 1.5), 300, "1.5 s after the reset")
    assert graph["plant_sim"].stop(60) == 0, graph.logs()

    d = load_trace(trace)
    u, q = d["u"], d["q"]
    zero = np.all(u == 0.0, axis=1)
    run = np.flatnonzero(zero[1:] != zero[:-1]) + 1  # run boundaries
    k_e = int(next(k for k in run if zero[k] and k > 100))  # ESTOP: first zero step
    k_r = int(next(k for k in run if k > k_e and not zero[k]))  # first step after the reset
    assert k_r - k_e >= 0.5 * rate  # zero input, exactly, on every joint while in ESTOP
    assert np.all(u[k_e:k_r] == 0.0)
    # no jump: the input ramps from zero, increments no larger than in normal running
    du_run = np.abs(np.diff(u[100:k_e], axis=0)).max()
    du_ramp = np.abs(np.diff(u[k_r - 1 : k_r + int(2 * ramp * rate)], axis=0)).max()
    assert du_ramp <= max(2.0 * du_run, 1e-3), (du_ramp, du_run)
    # positions continuous: no step beyond the joints' velocity limit
    v_max = np.array([lm.v_max for lm in make_plant("lle").limits])
    assert np.all(np.abs(np.diff(q, axis=0)) <= v_max * dt)
    # each PID restarted its reference from the measured position at the reset
    for j in LLE:
        cs = np.array([m.data for m in client.messages(f"/exo/{j}/controller_state")])
        t_r = d["t_ns"][k_r - 1] * 1e-9 if "t_ns" in d else (k_r - 1) * dt
        after = cs[cs[:, 0] >= t_r - 0.5 * dt]
        assert after.shape[0] > 10
        r0, y0 = after[0, 1], after[0, 2]
        assert abs(r0 - y0) <= 0.02, (j, r0, y0)  # the first reference after reset ~ position
        assert np.abs(np.diff(after[: int(ramp * rate), 1])).max() <= v_max[0] * dt + 1e-12
    states = [m.data for m in client.messages("/exo/safety_state")]
    assert states[-3:] == ["ESTOP", "RAMP_IN", "RUNNING"] or states[-2:] == ["RAMP_IN", "RUNNING"]
