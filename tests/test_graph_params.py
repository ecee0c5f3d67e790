"""Parameters of the graph nodes, over real DDS: validation, gains in use, bumpless change.

The test process talks to real node processes with the standard rcl_interfaces services
(``/<node>/set_parameters``, ``get_parameters``), exactly as the tuner node does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_helpers import GraphClient, NodeGroup, isolated_env, run_node
from std_msgs.msg import Float64MultiArray

from exo_msgs_py import convert, topics

J = "j2"
NODE = topics.pid_node_name(J)
GAINS = {"kp": 7.229, "ki": 10.0, "kd": 0.5594, "b": 0.5, "c": 0.7415, "n": 200.0}


def gain_params(joint: str = J, **override) -> dict:
    return {topics.gain_param(joint, k): float(v) for k, v in {**GAINS, **override}.items()}


def diag_gains(client: GraphClient, after: int = 0) -> dict[str, str]:
    """Key/values of the last /diagnostics status of the PID node, after message ``after``."""
    client.wait_for(
        lambda: any(
            st.name == NODE for m in client.messages(topics.DIAGNOSTICS)[after:] for st in m.status
        ),
        30.0,
        f"diagnostics from {NODE}",
    )
    for m in reversed(client.messages(topics.DIAGNOSTICS)[after:]):
        for st in m.status:
            if st.name == NODE:
                return convert.diagnostic_values(st)
    raise AssertionError("unreachable")


@pytest.fixture(scope="class")
def pid_node(tmp_path_factory):
    """One pid_j2 process (no plant: parameters only) and a client in the test process.

    Class-scoped: it must be gone before other tests start their own ``pid_j2``.
    """
    tmp = tmp_path_factory.mktemp("params")
    with NodeGroup(env=isolated_env(), log_dir=tmp) as g:
        g.start(
            "pid_controller",
            {"robot": "rax1_linear", "joint": J, **gain_params()},
            name=NODE,
        )
        client = GraphClient("test_params_client")
        client.collect(topics.DIAGNOSTICS, DiagnosticArray)
        try:
            client.wait_for_node_ready(NODE, 120.0)
            yield g, client
        finally:
            client.close()


class TestPIDParameters:
    """Updates of a running PID node's parameters over the rcl_interfaces services."""

    @pytest.mark.parametrize(
        ("name", "value", "why"),
        [
            (topics.gain_param(J, "kp"), -1.0, "allowed range"),
            (topics.gain_param(J, "ki"), math.nan, "finite"),
            (topics.gain_param(J, "kd"), math.inf, "finite"),
            (topics.gain_param(J, "kp"), 1e9, "allowed range"),
            (topics.gain_param(J, "b"), 1.5, "allowed range"),
            (topics.gain_param(J, "n"), 0.0, "allowed range"),
            (topics.gain_param(J, "kp"), "fast", "must be a number"),
            ("u_min", 50.0, "u_max"),
            ("anti_windup", "sometimes", "clamping"),
            ("joint", "j1", "read-only"),
        ],
    )
    def test_bad_parameter_update_is_rejected_with_a_reason(self, pid_node, name, value, why):
        _, client = pid_node
        before = client.get_parameters(NODE, [name])[name]
        (res,) = client.set_parameters(NODE, {name: value})
        assert not res.successful
        assert why in res.reason
        if name.startswith("gains."):
            assert name in res.reason  # the reason names the field
        after = client.get_parameters(NODE, [name])[name]
        assert after == before

    def test_accepted_update_is_the_gain_in_use(self, pid_node):
        _, client = pid_node
        kp = topics.gain_param(J, "kp")
        (res,) = client.set_parameters(NODE, {kp: 3.25})
        assert res.successful, res.reason
        assert client.get_parameters(NODE, [kp])[kp] == 3.25
        n_before = len(client.messages(topics.DIAGNOSTICS))
        client.wait_for(
            lambda: diag_gains(client, n_before).get("kp") == repr(3.25), 30.0, "kp = 3.25 in use"
        )
        # a rejected update afterwards leaves both the parameter and the gain in use alone
        (res,) = client.set_parameters(NODE, {kp: -3.0})
        assert not res.successful
        n_before = len(client.messages(topics.DIAGNOSTICS))
        assert diag_gains(client, n_before)["kp"] == repr(3.25)
        assert client.get_parameters(NODE, [kp])[kp] == 3.25
        # atomic update of several gains: all or nothing
        res = client.set_parameters_atomically(NODE, {kp: 4.0, topics.gain_param(J, "ki"): -1.0})
        assert not res.successful and f"gains.{J}.ki" in res.reason
        assert client.get_parameters(NODE, [kp])[kp] == 3.25
        res = client.set_parameters_atomically(NODE, {kp: 4.0, topics.gain_param(J, "ki"): 2.0})
        assert res.successful
        n_before = len(client.messages(topics.DIAGNOSTICS))
        client.wait_for(
            lambda: (lambda d: d.get("kp") == repr(4.0) and d.get("ki") == repr(2.0))(
                diag_gains(client, n_before)
            ),
            30.0,
            "kp = 4, ki = 2 in use",
        )


def test_params_file_is_loaded(tmp_path):
    """A params YAML of the exo-tune format (``pid_<joint>`` key) sets the gains."""
    from graph_helpers import write_params_file

    node = topics.pid_node_name("j1")  # not the module fixture's node
    kp = topics.gain_param("j1", "kp")
    f = write_params_file(
        tmp_path / "gains.yaml",
        {node: {"robot": "rax1_linear", "joint": "j1", "gains": {"j1": {**GAINS, "kp": 1.5}}}},
    )
    with NodeGroup(env=isolated_env(), log_dir=tmp_path) as g:
        g.start("pid_controller", {}, name=node, params_files=[f])
        client = GraphClient("test_params_file_client")
        try:
            client.wait_for_node_ready(node, 120.0)
            got = client.get_parameters(node, [kp, "joint"])
        finally:
            client.close()
    assert got == {kp: 1.5, "joint": "j1"}


def test_gain_change_is_bumpless_in_a_running_loop(tmp_path):
    """Raise kp mid-run in a lockstep RAX-1 loop: the command does not jump."""
    base = {"robot": "rax1_linear", "rate_hz": 1000.0}
    with NodeGroup(env=isolated_env(), log_dir=tmp_path) as g:
        for j in ("j1", "j2"):
            g.start("pid_controller", {**base, "joint": j, **gain_params(j)}, name=f"pid_{j}")
        g.start("trajectory", {**base, "mode": "exercise", "exercise": "abduction"})
        g.start("plant_sim", {**base, "duration": 0.0})
        client = GraphClient("test_bumpless_client")
        topic = topics.controller_state_topic(J)
        client.collect(topic, Float64MultiArray)
        try:
            # the change must land while b r - y is clearly non-zero (t in 0.1..0.9 s; it
            # crosses zero near t = 1 s, where no naive bump would show): the loop runs on
            # while the client catches up and the call travels, so ask early
            client.wait_for_messages(topic, 300, 180.0)
            (res,) = client.set_parameters(NODE, {topics.gain_param(J, "kp"): 3 * GAINS["kp"]})
            assert res.successful, res.reason
            n = len(client.messages(topic))
            client.wait_for_messages(topic, n + 200, 120.0)
            states = np.array(
                [convert.controller_state_to_array(m) for m in client.messages(topic)]
            )
        finally:
            client.close()
    t, r, y, e, p, i, d, u, sat = states.T
    assert np.all(np.diff(t) > 0)  # one state per step, in order
    assert not sat.any()
    with np.errstate(divide="ignore", invalid="ignore"):  # r = y at the first step
        kp_seen = p / (GAINS["b"] * r - y)
    changed = np.flatnonzero(np.abs(kp_seen - 3 * GAINS["kp"]) < 1e-6 * GAINS["kp"])
    assert changed.size, "the new kp never showed up in the P term"
    k = int(changed[0])
    assert k > 10
    assert np.allclose(kp_seen[k:], 3 * GAINS["kp"], rtol=1e-9)  # new gain in use from k on
    assert np.allclose(kp_seen[10:k], GAINS["kp"], rtol=1e-9)
    du = np.abs(np.diff(u))
    typical = np.max(du[k - 50 : k - 1])
    naive_jump = abs(2 * GAINS["kp"] * (GAINS["b"] * r[k] - y[k]))
    assert naive_jump > 20 * typical, "test set-up: the P change must be a visible bump"
    assert du[k - 1] <= 3 * typical + 1e-12, (du[k - 1], typical, naive_jump)


def test_trajectory_refuses_a_range_outside_the_rom(tmp_path):
    res = run_node(
        "trajectory",
        {"robot": "rax1", "mode": "exercise", "exercise": "rotation", "range_deg": [-60.0, 90.0]},
        env=isolated_env(),
        timeout=120.0,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    msg = res.stderr
    assert "range_deg" in msg and "range of motion" in msg and "-50" in msg


@pytest.mark.parametrize(
    ("params", "field", "allowed"),
    [
        ({"robot": "lle", "mode": "gait", "form": "zigzag"}, "form", "ramp, sine, pulse"),
        ({"robot": "lle", "exercise": "jumping"}, "exercise", "rotation, abduction, flexion"),
        ({"robot": "lle", "exercise_joint": "j3"}, "exercise_joint", "j1, j2"),
    ],
)
def test_trajectory_checks_every_choice_whatever_the_mode(params, field, allowed):
    # gait mode does not use form/exercise/exercise_joint, yet a typo there is refused
    res = run_node("trajectory", params, env=isolated_env(), timeout=120.0)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"configuration error: {field} " in res.stderr, res.stderr
    assert allowed in res.stderr and "Traceback" not in res.stderr


def test_bad_plant_parameter_exits_with_the_reason():
    res = run_node(
        "plant_sim",
        {"robot": "lle", "initial_positions": [0.0, 0.0, 3.0, 0.0]},
        env=isolated_env(),
        timeout=120.0,
    )
    assert res.returncode == 2
    assert "initial_positions[2] (right_hip)" in res.stderr and "allowed range" in res.stderr
    res = run_node("plant_sim", {"robot": "rax2"}, env=isolated_env(), timeout=120.0)
    assert res.returncode == 2 and "robot" in res.stderr


def test_integer_values_of_double_parameters_are_accepted():
    # `-p range_deg:=[-60,90] -p rate_hz:=500` as typed on a command line: the integers reach
    # the range check (the ROM refusal), instead of a parameter-type crash.
    res = run_node(
        "trajectory",
        {"robot": "rax1", "mode": "exercise", "exercise": "rotation", "range_deg": [-60, 90],
         "rate_hz": 500},
        env=isolated_env(),
        timeout=120.0,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    assert "range_deg" in res.stderr and "range of motion" in res.stderr
    assert "Traceback" not in res.stderr
    res = run_node("trajectory", {"robot": "rax1", "rate_hz": "fast"}, env=isolated_env(),
                   timeout=120.0)
    assert res.returncode == 2 and "rate_hz = 'fast' is not a number" in res.stderr


def _start_until(tmp_path, node: str, params: dict, needle: str, params_files=(),
                 timeout: float = 120.0):
    """Start ``node``, wait until its log shows ``needle``, then SIGINT it: (code, log)."""
    import signal
    import subprocess
    import time

    from graph_helpers import REPO_ROOT, node_command, ros_args

    argv = node_command(node) + ros_args(params, params_files=params_files)
    log_path = tmp_path / f"{node}.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(argv, env=isolated_env(), cwd=str(REPO_ROOT), stdout=log,
                                stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + timeout
            while (needle not in log_path.read_text() and time.monotonic() < deadline
                   and proc.poll() is None):
                time.sleep(0.1)
            time.sleep(0.5)  # the rest of the start-up log
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return code, log_path.read_text()


GAINS_FILE = Path(__file__).resolve().parents[1] / "exo_ros" / "config" / "lle_abbo_gains.yaml"


def test_unknown_parameters_are_warned_with_the_probable_name(tmp_path):
    # -p kp:=abc (the real name is gains.left_hip.kp) and a typo in this joint's gains are
    # warned about; the other joints' gains and the PID settings of the /** file are not
    code, log = _start_until(
        tmp_path, "pid_controller",
        {"robot": "lle", "joint": "left_hip", "kp": "abc", "gains.left_hip.kq": 1.0},
        "gains {", params_files=[GAINS_FILE],
    )
    assert code == 0, log
    warned = [ln for ln in log.splitlines() if "is not a parameter of" in ln]
    assert len(warned) == 2, log
    assert any("'kp'" in ln and "did you mean 'gains.left_hip.kp'" in ln and "WARN" in ln
               for ln in warned), warned
    assert any("'gains.left_hip.kq'" in ln and "'gains.left_hip.kp'" in ln for ln in warned)
    assert "stopped by SIGINT" in log and "Traceback" not in log
    # the trajectory gets the same /** gains file: u_max (close to its v_max) and the gains
    # are the PID nodes' parameters, not typos; a -p typo of its own is
    code, log = _start_until(
        tmp_path, "trajectory", {"robot": "lle", "gait_frq": 3.0}, "gait f =",
        params_files=[GAINS_FILE],
    )
    assert code == 0, log
    warned = [ln for ln in log.splitlines() if "is not a parameter of" in ln]
    assert len(warned) == 1 and "'gait_frq'" in warned[0] and "'gait_freq'" in warned[0], log
