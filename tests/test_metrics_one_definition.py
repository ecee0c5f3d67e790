"""One definition of each metric: the tuner's cost and ``exo-bag metrics`` agree on one run.

The tuner reports :func:`exo_tuner.service.evaluate_gains` (the cost kernel,
:func:`exo_sim.closed_loop.simulate_costs`); ``exo-bag metrics`` computes
:func:`exo_ros.bag.analysis.joint_metrics` from a bag. The same closed-loop run, recorded
to a bag as the graph would (``/joint_states`` and ``/exo/reference`` stamped t_k), must
give the same numbers to 1e-12: IAE (trapezoidal), RMSE, ME, AE, and for a step the
overshoot, rise and settling time (inf in both when not reached within the run). For a
non-step reference the step metrics are left out, with the reason, in both.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_ros.bag.analysis import joint_metrics, load_session
from exo_ros.bag.reader import Bag
from exo_ros.bag.writer import BagWriter
from exo_sim.closed_loop import simulate
from exo_tuner import service as ts
from exo_tuner.problems import make_problem

PAIRS = (("iae", "iae"), ("rmse", "rmse"), ("me", "me"), ("ae", "ae"),
         ("overshoot", "overshoot_pct"), ("rise_time", "rise_time_s"),
         ("settling_time", "settling_time_s"))


def _bag_of_run(prob, gains, path: Path) -> Path:
    """The closed loop of ``prob`` under ``gains``, recorded as the graph records it."""
    res = simulate(prob.plant, gains[None], prob.r, prob.dt, prob.x0)
    names = list(prob.plant.joint_names)
    w = BagWriter(path)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    ref = w.add_topic("/exo/reference", "trajectory_msgs/msg/JointTrajectory")
    for k in range(prob.r.shape[0]):
        ns = k * int(round(prob.dt * 1e9))
        m = JointTrajectory(joint_names=names, points=[JointTrajectoryPoint(
            positions=prob.r[k].tolist())])
        m.header.stamp.sec, m.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        w.write(ref, ns, serialize_message(m))
        s = JointState(name=names, position=res.q[0, k].tolist())
        s.header.stamp = m.header.stamp
        w.write(js, ns, serialize_message(s))
    return w.close()


def _both(prob, tmp_path: Path) -> tuple[dict, dict]:
    gains = np.array(prob.hold_gains, dtype=float)
    tuner = ts.evaluate_gains(prob, gains)
    bag = joint_metrics(load_session(Bag(_bag_of_run(prob, gains, tmp_path / "b"))).joints[
        prob.joint])
    return tuner, bag


@pytest.mark.parametrize(("robot", "joint", "t_final"),
                         [("lle", "left_hip", 3.0), ("rax1", "j1", 10.0)])
def test_tuner_cost_and_bag_metrics_are_equal_on_one_step_run(robot, joint, t_final, tmp_path):
    prob = make_problem(robot, joint, "iae", reference="step", t_final=t_final)
    tuner, bag = _both(prob, tmp_path)
    assert tuner["step_metrics"] == "step" == bag["step_metrics"]
    assert tuner["cost"] == tuner["iae"]
    for t_key, b_key in PAIRS:
        a, b = tuner[t_key], bag[b_key]
        assert math.isfinite(a), (t_key, a)
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), (t_key, a, b)


def test_not_settled_within_the_run_is_inf_in_both(tmp_path):
    prob = make_problem("lle", "left_hip", "iae", reference="step", t_final=0.05)
    tuner, bag = _both(prob, tmp_path)
    assert tuner["settling_time"] == math.inf == bag["settling_time_s"]
    for t_key, b_key in PAIRS[:4]:
        assert bag[b_key] == pytest.approx(tuner[t_key], rel=1e-12, abs=1e-12)


def test_step_metrics_are_left_out_with_the_reason_for_a_gait(tmp_path):
    prob = make_problem("lle", "left_hip", "iae", reference="gait", t_final=1.0)
    tuner, bag = _both(prob, tmp_path)
    for t_key, b_key in PAIRS[4:]:
        assert tuner[t_key] is None and bag[b_key] is None
    assert tuner["step_metrics"].startswith("not applicable: not a step reference")
    assert bag["step_metrics"].startswith("not applicable: not a step reference")
    for t_key, b_key in PAIRS[:4]:
        assert bag[b_key] == pytest.approx(tuner[t_key], rel=1e-12, abs=1e-12)
    costs = prob.costs(prob.bounds.mean(axis=1)[None])
    assert np.isnan(costs.overshoot[0, prob.joint_index])  # the kernel: NaN, not a number
