"""exo_tuner.service.conclude_run: what a finished tuning run leads to (no ROS, no search).

The run's outcome is built by hand (two RAX-1 joints, their metrics given), so each branch of
the decision is reached on purpose: cancelled, checks failed, tuned (push false), a node
missing, a node rejecting (the others restored), pushed.
"""

from __future__ import annotations

import numpy as np
import pytest

from exo_tuner import service as ts

NEW = {"j1": np.array([5.0, 4.0, 1.0, 1.0, 1.0, 100.0]),
       "j2": np.array([6.0, 3.0, 0.5, 1.0, 1.0, 200.0])}  # fmt: skip
OLD = {"j1": np.array([1.0, 0.0, 0.0, 1.0, 1.0, 100.0]),
       "j2": np.array([2.0, 0.0, 0.0, 1.0, 1.0, 200.0])}  # fmt: skip


def _outcome(ms: float = 1.4, cancelled: bool = False) -> ts.TuningOutcome:
    joints = {
        j: ts.JointResult(joint=j, gains=NEW[j], gains_in_use=OLD[j], nfev=10, nit=2,
                          message="done", success=True,
                          metrics={"stable": True, "ms": ms, "cost": 0.5},
                          metrics_in_use={"stable": True, "ms": 1.2, "cost": 0.9})
        for j in ("j1", "j2")
    }  # fmt: skip
    return ts.TuningOutcome(joints=joints, cancelled=cancelled, wall_time=0.1)


def _settings(**kw) -> ts.TunerSettings:
    return ts.settings_from_params({"ms_max": 2.0, **kw})


INFO = ts.plant_info_from_params({"robot": "rax1_linear", "rate_hz": 1000.0})


class Nodes:
    """PID nodes answering SetParameters: their parameters, and who rejects."""

    def __init__(self, reject: str = "", missing: str = "") -> None:
        self.params: dict[str, dict[str, float]] = {
            f"pid_{j}": ts.gains_to_params(j, OLD[j]) for j in OLD
        }
        self.reject, self.missing, self.calls = reject, missing, []

    def available(self, node: str) -> bool:
        return node != self.missing

    def setter(self, node: str, params: dict[str, float]) -> tuple[bool, str]:
        self.calls.append(node)
        if node == self.reject and params != self.params[node]:
            return False, "rejected by the node"
        self.params[node] = dict(params)
        return True, ""


def _conclude(outcome, settings, nodes, stop=False):
    return ts.conclude_run(settings, INFO, outcome, ["j1", "j2"], OLD,
                           should_stop=lambda: stop, available=nodes.available,
                           setter=nodes.setter)


def test_pushed_when_every_check_passes() -> None:
    nodes = Nodes()
    summary, gains = _conclude(_outcome(), _settings(), nodes)
    assert summary["status"] == "pushed" and summary["status"] in ts.SUCCESS_STATUSES
    assert nodes.params["pid_j2"] == ts.gains_to_params("j2", NEW["j2"])
    assert set(gains) == {"j1", "j2"}
    assert all(c["passed"] for c in summary["checks"])


def test_cancelled_pushes_nothing_and_saves_no_gains() -> None:
    for outcome, stop in ((_outcome(cancelled=True), False), (_outcome(), True)):
        nodes = Nodes()
        summary, gains = _conclude(outcome, _settings(), nodes, stop=stop)
        assert (summary["status"], gains, nodes.calls) == ("cancelled", None, [])


def test_a_failed_check_pushes_nothing() -> None:
    nodes = Nodes()
    summary, gains = _conclude(_outcome(ms=2.5), _settings(), nodes)
    assert summary["status"] == "checks_failed" and nodes.calls == []
    assert "j1: ms failed" in summary["message"] and gains is not None


def test_push_false_stops_after_the_checks() -> None:
    nodes = Nodes()
    summary, _ = _conclude(_outcome(), _settings(push=False), nodes)
    assert summary["status"] == "tuned" and nodes.calls == []


def test_a_missing_node_pushes_nothing() -> None:
    nodes = Nodes(missing="pid_j2")
    summary, _ = _conclude(_outcome(), _settings(), nodes)
    assert summary["status"] == "push_failed" and nodes.calls == []
    assert summary["push"]["failed"] == {"pid_j2": "set_parameters service not available"}


@pytest.mark.parametrize("reject", ["pid_j1", "pid_j2"])
def test_a_rejection_restores_the_nodes_already_changed(reject) -> None:
    nodes = Nodes(reject=reject)
    summary, _ = _conclude(_outcome(), _settings(), nodes)
    assert summary["status"] == "push_failed"
    assert nodes.params == {f"pid_{j}": ts.gains_to_params(j, OLD[j]) for j in OLD}
