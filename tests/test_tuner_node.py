"""The ``tuner`` node (issue 5) in a running lockstep graph of real processes over DDS.

Graph: ``plant_sim`` (LLE, lockstep, 500 Hz, the left leg controlled), ``pid_left_hip``,
``pid_left_knee`` (deliberately weak gains) and ``tuner``, which tunes the left hip (the knee
held by its gains in use). The ``trajectory`` node is started only after the push: until then
the lockstep plant waits at step 0 (the PID nodes need the reference of t_0), so the session
recorded after the push starts from the same initial state, on the same model, rate and gait
reference as the tuner's objective, and its tracking error (IAE from
``/exo/<joint>/controller_state``) must equal the tuner's predicted cost.

The killed-node test uses its own graph: RAX-1 linear (``j1``, ``j2``, decoupled), both joints
tuned on a step, ``pid_j2`` killed (SIGKILL) while the tuner works.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from graph_helpers import GraphClient, NodeGroup, isolated_env

from exo_sim import metrics
from exo_sim.errors import ConfigError
from exo_sim.pid import GAIN_NAMES
from exo_tuner import service as ts

pytestmark = pytest.mark.timeout(240)

RATE = 500.0
DT = 1.0 / RATE
T_FINAL = 0.2
N_STEPS = int(round(T_FINAL * RATE))
JOINTS = ("left_hip", "left_knee")
TUNED = "left_hip"
RAX_JOINTS = ("j1", "j2")
#: Gains in use before tuning: stable but weak, so that the tuner finds better ones.
WEAK = {"left_hip": [0.3, 0.5, 0.01, 1.0, 1.0, 38.0], "left_knee": [0.2, 0.3, 0.01, 1.0, 1.0, 68.0],
        "j1": [0.5, 0.1, 0.2, 1.0, 1.0, 100.0], "j2": [0.5, 0.5, 0.05, 1.0, 1.0, 200.0]}
GAIN_KEYS = GAIN_NAMES


def pid_params(joint: str, robot: str = "lle") -> dict[str, Any]:
    params: dict[str, Any] = {"robot": robot, "joint": joint, "rate_hz": RATE}
    params.update({f"gains.{joint}.{g}": float(v) for g, v in zip(GAIN_KEYS, WEAK[joint],
                                                                    strict=True)})
    return params


class Calls:
    """Service calls from the test's :class:`GraphClient` node, one cached client per service.

    (Creating and destroying a client per call, as ``GraphClient.get_parameters`` does, makes
    a later call to a node that was called before go unanswered once another node was called
    in between; cached clients do not have that problem.)
    """

    def __init__(self, client: GraphClient) -> None:
        self.client = client
        self._clients: dict[str, Any] = {}

    def _cli(self, srv_type: type, service: str, timeout: float):
        cli = self._clients.get(service)
        if cli is None:
            cli = self.client.node.create_client(srv_type, service)
            self._clients[service] = cli
        if not cli.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"{service} not available after {timeout} s")
        return cli

    def call_async(self, srv_type: type, service: str, request: Any, timeout: float = 30.0):
        return self._cli(srv_type, service, timeout).call_async(request)

    def call(self, srv_type: type, service: str, request: Any, timeout: float = 30.0):
        return wait_future(self.call_async(srv_type, service, request, timeout), timeout,
                           service)

    def get_parameters(self, node: str, names: list[str], timeout: float = 30.0
                       ) -> dict[str, Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        req = GetParameters.Request()
        req.names = list(names)
        values = self.call(GetParameters, f"/{node}/get_parameters", req, timeout).values
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}

    def set_parameters(self, node: str, params: dict[str, Any], timeout: float = 30.0):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        return list(self.call(SetParameters, f"/{node}/set_parameters", req, timeout).results)

    def trigger_async(self, service: str, timeout: float = 30.0):
        from std_srvs.srv import Trigger

        return self.call_async(Trigger, service, Trigger.Request(), timeout)

    def trigger(self, service: str, timeout: float = 120.0):
        return wait_future(self.trigger_async(service), timeout, service)

    def gains_of(self, joint: str) -> list[float]:
        names = [f"gains.{joint}.{g}" for g in GAIN_KEYS]
        values = self.get_parameters(f"pid_{joint}", names)
        return [values[n] for n in names]


def wait_future(future, timeout: float, what: str):
    end = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > end:
            raise TimeoutError(f"no answer to {what} within {timeout} s")
        time.sleep(0.01)
    return future.result()


def progress(client: GraphClient) -> list[dict[str, Any]]:
    return [json.loads(m.data) for m in client.messages("/tuner/progress")]


def start_graph(g: NodeGroup, results: Path, duration: float) -> None:
    """LLE graph: plant (left leg controlled), two PID nodes, tuner set for the left hip."""
    g.start("plant_sim", {"robot": "lle", "rate_hz": RATE, "duration": duration,
                          "controlled_joints": list(JOINTS), "wait_log_period": 30.0})
    for j in JOINTS:
        g.start("pid_controller", pid_params(j), name=f"pid_{j}")
    g.start("tuner", {"results_dir": str(results), "service_timeout": 3.0,
                      "reference": "gait", "t_final": T_FINAL, "objective": "iae",
                      "algorithm": "pso", "population": 8, "iterations": 3,
                      "joints": [TUNED]})


def wait_graph(g: NodeGroup, c: GraphClient, k: Calls, joints=JOINTS) -> None:
    for name in ("plant_sim", *(f"pid_{j}" for j in joints), "tuner"):
        try:
            c.wait_for_node(name, 90.0)
        except TimeoutError as exc:
            raise TimeoutError(f"{exc}\n{g.logs()}") from exc
    # every parameter service is up before the tests talk to it
    k.get_parameters("plant_sim", ["robot"], timeout=60.0)
    for j in joints:
        k.get_parameters(f"pid_{j}", [f"gains.{j}.kp"], timeout=60.0)
    k.get_parameters("tuner", ["algorithm"], timeout=60.0)


@pytest.fixture(scope="class")
def graph(tmp_path_factory):
    """The lockstep graph without trajectory (the plant waits at step 0).

    Class scope: it is stopped before the test with its own graph starts (same domain).
    """
    from std_msgs.msg import Float64MultiArray, String

    tmp = tmp_path_factory.mktemp("tuner_graph")
    with NodeGroup(env=isolated_env(), log_dir=tmp / "logs") as g, \
            GraphClient("tuner_test_client") as c:
        c.collect("/tuner/progress", String)
        for j in JOINTS:
            c.collect(f"/exo/{j}/controller_state", Float64MultiArray)
        k = Calls(c)
        start_graph(g, tmp / "results", T_FINAL)
        wait_graph(g, c, k)
        yield g, c, k, tmp


# --------------------------------------------------------------------------- pure settings
def test_settings_errors_name_the_field_and_the_range() -> None:
    with pytest.raises(ConfigError, match=r"algorithm = 'nope' is not one of abc, pso"):
        ts.check_setting("algorithm", "nope")
    with pytest.raises(ConfigError, match=r"iterations = 0 is outside the allowed range "
                                          r"\[1, 100000\]"):
        ts.check_setting("iterations", 0)
    with pytest.raises(ConfigError, match=r"joints holds 'left_ankle', not a joint"):
        ts.check_setting("joints", ["left_ankle"])
    with pytest.raises(ConfigError, match=r"ms_max = 0.5 is outside the allowed range"):
        ts.check_setting("ms_max", 0.5)
    s = ts.settings_from_params({"joints": ["j2"], "iterations": 3})
    info = ts.plant_info_from_params({"robot": "lle", "rate_hz": 1000.0})
    with pytest.raises(ConfigError, match=r"joints holds 'j2', not a joint of the running "
                                          r"robot 'lle'"):
        ts.check_joints(s, info)
    assert ts.check_joints(ts.settings_from_params({}), info) == info.joints


def test_problem_uses_the_plant_rate_and_initial_state() -> None:
    """The objective runs at plant_sim's rate from plant_sim's initial state (pure logic)."""
    info = ts.plant_info_from_params({"robot": "rax1_linear", "rate_hz": 200.0,
                                      "initial_positions": [0.2, 0.3]})
    gains = {"j1": np.array([10.0, 9.9485, 5.8094, 0.9521, 0.9198, 100.0]),
             "j2": np.array([7.229, 10.0, 0.5594, 0.9999, 0.7415, 200.0])}
    step = ts.build_problem(ts.settings_from_params({"t_final": 0.5, "step": 0.4}), info, "j2",
                            gains)
    assert step.dt == 1.0 / 200.0 and step.r.shape == (100, 2)
    np.testing.assert_allclose(step.plant.positions(step.x0), [0.2, 0.3])
    np.testing.assert_allclose(step.r[0], [0.2, 0.7])  # the step starts where the plant is
    np.testing.assert_array_equal(step.hold_gains, [gains["j1"], gains["j2"]])
    ex = ts.build_problem(ts.settings_from_params({"reference": "exercise", "t_final": 0.5}),
                          info, "j2", gains)
    np.testing.assert_allclose(ex.r[0], [0.2, 0.3])  # no jump at the start
    assert ex.settings["model"] == "linear"
    # a joint without a PID node is held by zero gains (plant_sim gives it u = 0)
    info1 = ts.plant_info_from_params({"robot": "rax1_linear", "rate_hz": 200.0,
                                       "controlled_joints": ["j2"]})
    p = ts.build_problem(ts.settings_from_params({}), info1, "j2", gains)
    np.testing.assert_array_equal(p.hold_gains[0], ts.ZERO_GAINS)


# --------------------------------------------------------------------------- graph tests
class TestTunerInLockstepGraph:
    """One graph for these tests, in this order: errors, refusal and cancel, push."""

    def test_bad_settings_get_clear_errors(self, graph) -> None:
        g, c, k, _ = graph
        results = k.set_parameters("tuner", {"algorithm": "nope", "iterations": 0,
                                             "joints": ["left_ankle"]})
        reasons = [r.reason for r in results]
        assert [r.successful for r in results] == [False, False, False]
        assert "algorithm = 'nope' is not one of abc, pso, abbo" in reasons[0]
        assert reasons[1] == "iterations = 0 is outside the allowed range [1, 100000]"
        assert "joints holds 'left_ankle', not a joint of any robot" in reasons[2]
        assert k.get_parameters("tuner", ["algorithm", "iterations"]) == {"algorithm": "pso",
                                                                          "iterations": 3}
        # a joint the running robot does not have: accepted as a name, refused by the call
        assert k.set_parameters("tuner", {"joints": ["j1"]})[0].successful
        try:
            r = k.trigger("/tuner/tune")
        finally:
            assert k.set_parameters("tuner", {"joints": [TUNED]})[0].successful
        summary = json.loads(r.message)
        assert not r.success and summary["status"] == "error"
        assert "joints holds 'j1', not a joint of the running robot 'lle'" in summary["message"]
        assert [k.gains_of(j) for j in JOINTS] == [WEAK[j] for j in JOINTS]

    def test_concurrent_call_is_refused_and_cancel_stops_without_push(self, graph) -> None:
        g, c, k, _ = graph
        assert all(r.successful for r in k.set_parameters("tuner", {"iterations": 100000}))
        n0 = len(progress(c))
        try:
            first = k.trigger_async("/tuner/tune")
            c.wait_for(lambda: sum(p["state"] == "running" for p in progress(c)[n0:]) >= 2, 120.0,
                       "two progress messages")
            t0 = time.monotonic()
            second = k.trigger("/tuner/tune", timeout=30.0)
            refused_in = time.monotonic() - t0
            assert not second.success
            refused = json.loads(second.message)
            assert refused["status"] == "refused"
            assert "already in progress" in refused["message"]
            assert "/tuner/cancel" in refused["message"]
            # the node keeps answering parameter calls while it tunes
            t0 = time.monotonic()
            assert k.get_parameters("tuner", ["iterations"])["iterations"] == 100000
            params_in = time.monotonic() - t0
            cancel = k.trigger("/tuner/cancel", timeout=30.0)
            assert cancel.success, cancel.message
            at_cancel = max(p["iteration"] for p in progress(c)[n0:] if p["state"] == "running")
            resp = wait_future(first, 60.0, "the cancelled tune")
        finally:
            k.set_parameters("tuner", {"iterations": 3})
        summary = json.loads(resp.message)
        assert not resp.success and summary["status"] == "cancelled", summary["message"]
        assert summary["push"] == {"attempted": False}
        running = [p for p in progress(c)[n0:] if p["state"] == "running"]
        # at least one message per iteration, and stopped within one iteration of the cancel
        its = [p["iteration"] for p in running]
        assert its == list(range(1, len(its) + 1)) and {p["joint"] for p in running} == {TUNED}
        assert max(its) <= at_cancel + 1
        assert all(p["iteration"] <= 100000 and p["evaluations"] > 0 and p["elapsed"] >= 0
                   for p in running)
        c.wait_for(lambda: progress(c)[-1]["state"] == "cancelled", 10.0,
                   "the final progress message")
        assert [k.gains_of(j) for j in JOINTS] == [WEAK[j] for j in JOINTS]
        print(f"refused in {refused_in:.3f} s, parameters answered in {params_in:.3f} s, "
              f"cancelled at iteration {at_cancel}")

    def test_tune_pushes_and_session_error_equals_predicted_cost(self, graph) -> None:
        g, c, k, tmp = graph
        t0 = time.monotonic()
        r = k.trigger("/tuner/tune", timeout=150.0)
        t_tune = time.monotonic() - t0
        summary = json.loads(r.message)
        assert r.success and summary["status"] == "pushed", json.dumps(summary, indent=1)[:3000]
        assert all(ch["passed"] for ch in summary["checks"])
        assert summary["warnings"] == []  # the PID nodes run the offline default limits
        assert {ch["check"] for ch in summary["checks"]} == {"found", "stable", "ms", "better"}
        assert summary["plant"]["robot"] == "lle" and summary["plant"]["rate_hz"] == RATE
        assert summary["push"]["changed"] == [f"pid_{TUNED}"]
        js = summary["joints"][TUNED]
        new = [js["gains"][g] for g in GAIN_KEYS]
        assert k.gains_of(TUNED) == new  # the PID node's parameters changed to the new gains
        assert new != WEAK[TUNED]
        assert k.gains_of("left_knee") == WEAK["left_knee"]  # not tuned, not touched
        assert js["cost"] < js["cost_in_use"]
        assert js["ms"] <= summary["settings"]["ms_max"]
        assert js["evaluations"] > 0
        # results folder: the same summary and a params YAML the PID nodes can load
        saved = json.loads(Path(summary["results"]["summary"]).read_text())
        assert saved["joints"] == summary["joints"]
        params = yaml.safe_load(Path(summary["results"]["params"]).read_text())
        block = params[f"pid_{TUNED}"]["ros__parameters"]
        assert [block[f"gains.{TUNED}.{g}"] for g in GAIN_KEYS] == new

        # the session after the push: same model, rate, reference and initial state
        t0 = time.monotonic()
        g.start("trajectory", {"robot": "lle", "rate_hz": RATE, "mode": "gait"})
        assert g.wait_exit("plant_sim", 150.0) == 0
        print(f"tune call {t_tune:.1f} s (tuner wall time {summary['wall_time']:.1f} s), "
              f"session of {N_STEPS} steps {time.monotonic() - t0:.1f} s")
        topic = "/exo/{}/controller_state"
        c.wait_for(lambda: all(len(c.messages(topic.format(j))) >= N_STEPS for j in JOINTS), 30.0,
                   "the controller states of the session")
        for j in JOINTS:
            data = np.array([m.data for m in c.messages(topic.format(j))])
            assert data.shape == (N_STEPS, 9)
            np.testing.assert_allclose(data[:, 0], np.arange(N_STEPS) * DT, rtol=0, atol=1e-9)
        data = np.array([m.data for m in c.messages(topic.format(TUNED))])
        iae = float(metrics.iae(data[:, 0], data[:, 3]))  # the project's one definition
        predicted = js["cost"]
        print(f"{TUNED}: recorded IAE {iae:.12g}, predicted {predicted:.12g}, "
              f"in use {js['cost_in_use']:.6g}")
        assert iae == pytest.approx(predicted, rel=1e-9, abs=1e-12)


def test_hung_or_killed_pid_node_leaves_the_others_unchanged(tmp_path) -> None:
    """A PID node that does not answer (SIGSTOP), then one killed (SIGKILL), before the push.

    Hung: ``pid_j1`` takes the new gains, ``pid_j2`` times out, ``pid_j1`` is restored; once
    ``pid_j2`` runs again it handles the queued push and then the tuner's restore, so it
    too ends with its old gains. (The push comes a few seconds after the SIGSTOP, well
    before the ~20 s DDS lease after which a hung node counts as gone and nothing is pushed
    at all.) Killed: the others are left unchanged, whether the tuner sees ``pid_j2`` gone
    (nothing pushed) or not yet (``pid_j1`` changed, ``pid_j2`` times out, ``pid_j1``
    restored).
    """
    import signal

    from std_msgs.msg import String

    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g, \
            GraphClient("tuner_kill_client") as c:
        c.collect("/tuner/progress", String)
        k = Calls(c)
        g.start("plant_sim", {"robot": "rax1_linear", "rate_hz": RATE, "wait_log_period": 30.0})
        for j in RAX_JOINTS:
            g.start("pid_controller", pid_params(j, "rax1_linear"), name=f"pid_{j}")
        g.start("tuner", {"results_dir": str(tmp_path / "results"), "service_timeout": 2.0,
                          "reference": "step", "t_final": 0.4, "population": 8,
                          "iterations": 4, "joints": list(RAX_JOINTS)})
        wait_graph(g, c, k, RAX_JOINTS)
        pid_j2 = g["pid_j2"].proc

        def tune_with(action) -> dict[str, Any]:
            n0 = len(progress(c))
            first = k.trigger_async("/tuner/tune")
            c.wait_for(lambda: any(p["state"] == "running" for p in progress(c)[n0:]), 120.0,
                       "the tuning to start")
            action()
            resp = wait_future(first, 150.0, "the tune")
            summary = json.loads(resp.message)
            assert not resp.success
            assert summary["status"] == "push_failed", json.dumps(summary, indent=1)[:3000]
            assert all(ch["passed"] for ch in summary["checks"])  # it would have pushed
            assert "pid_j2" in summary["push"]["failed"] and "pid_j2" in summary["message"]
            assert summary["push"]["restore_failed"] == {}
            print(summary["message"])
            return summary

        # hung: the service is there but never answers
        hung = tune_with(lambda: pid_j2.send_signal(signal.SIGSTOP))
        assert hung["push"]["changed"] == ["pid_j1"] and hung["push"]["restored"] == ["pid_j1"]
        assert "no answer" in hung["push"]["failed"]["pid_j2"]
        assert k.gains_of("j1") == WEAK["j1"]
        pid_j2.send_signal(signal.SIGCONT)
        c.wait_for(lambda: k.gains_of("j2") == WEAK["j2"], 30.0, "pid_j2 back at its gains")

        # killed: no goodbye on DDS
        def kill() -> None:
            pid_j2.kill()
            pid_j2.wait(10.0)

        tune_with(kill)
        assert k.gains_of("j1") == WEAK["j1"]


_WARM_THEN_TUNE = """
import sys, tempfile
from exo_tuner import service as ts
pv = {"robot": sys.argv[1], "rate_hz": 1000.0}
print("warmed", ts.warm_up(pv, {}), flush=True)
print("=== FIRST CALL", flush=True)
info = ts.plant_info_from_params(pv)
with tempfile.TemporaryDirectory() as d:
    raw = {k: s.default for k, s in ts.SETTINGS.items()}
    raw.update(population=4, iterations=2, push=False, results_dir=d)
    st = ts.settings_from_params(raw)
    gains = ts.warm_gains(info.robot, info.controlled)
    out = ts.run_tuning(st, info, ts.check_joints(st, info), gains)
    print("nfev", out.nfev, flush=True)
"""


@pytest.mark.timeout(900)
def test_warm_up_compiles_what_the_first_tune_call_runs(tmp_path) -> None:
    # cold numba cache: after warm_up(plant of the graph), the first tuning (the node's code
    # path, default settings) compiles no cached kernel (it used to compile the batched
    # closed loop of the LLE: ~50 s)
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), NUMBA_DEBUG_CACHE="1")
    res = subprocess.run([sys.executable, "-c", _WARM_THEN_TUNE, "lle"], env=env,
                         capture_output=True, text=True, timeout=880)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    before, marker, after = res.stdout.partition("=== FIRST CALL")
    assert marker and "warmed ['lle']" in before, res.stdout[-2000:]
    assert before.count("data saved") > 0  # the cache really was cold
    compiled = [ln for ln in after.splitlines() if "data saved" in ln]
    assert not compiled, compiled
    assert "nfev" in after
