"""The recorder on the real LLE lockstep graph (plant_sim, 4 pid_controller, trajectory).

Each node runs in its own process (``tests/graph_helpers.py``). The bag must hold what the
plant actually did (its own ``trace_file``), with sim-time log times, and ``exo-bag``
must evaluate it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from graph_helpers import NodeGroup, isolated_env
from mcap_ros2.reader import read_ros2_messages

from exo_msgs_py import topics
from exo_ros.bag.reader import Bag
from exo_sim import metrics as sm
from exo_sim.references import gait_reference

GAINS = Path(__file__).resolve().parents[1] / "exo_ros" / "config" / "lle_abbo_gains.yaml"
DURATION = 1.0


def test_lle_lockstep_session_is_recorded_as_the_plant_ran(tmp_path):
    joints = topics.joint_names("lle")
    base = {"robot": "lle", "rate_hz": 1000.0}
    trace = tmp_path / "trace.npz"
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        g.start("recorder", {"output_dir": str(tmp_path / "bags"), "bag_name": "gait",
                             "mode": "lockstep"})
        time.sleep(1.0)
        for j in joints:
            g.start("pid_controller", {**base, "joint": j, "mode": "lockstep"},
                    name=topics.pid_node_name(j), params_files=[GAINS])
        g.start("trajectory", {**base, "mode": "gait", "gait_freq": float(np.pi)})
        g.start("plant_sim", {**base, "mode": "lockstep", "duration": DURATION,
                              "trace_file": str(trace)})
        assert g.wait_exit("plant_sim", 400) == 0, g.logs()
        time.sleep(0.5)
        codes = g.stop_all()
    assert codes["recorder"] == 0, g.logs()
    bag_dir = tmp_path / "bags" / "gait"
    meta = Bag(bag_dir).metadata
    with np.load(trace) as d:
        t_ns, y, u = d["t_ns"], d["y"], d["u"]
    # read back with the third-party decoder; counts agree with metadata.yaml
    counts: dict[str, int] = {}
    states: dict[int, list[float]] = {}
    commands: dict[str, dict[int, float]] = {j: {} for j in joints}
    for rel in meta["relative_file_paths"]:
        for m in read_ros2_messages(str(bag_dir / rel), log_time_order=False):
            topic = m.channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            msg = m.ros_msg
            if topic == "/joint_states":
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                assert m.log_time_ns == stamp  # log time = sim time
                states[stamp] = list(msg.position)
            elif topic.endswith("/command"):
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                commands[topic.split("/")[2]][stamp] = msg.effort[0]
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in meta["topics_with_message_count"]}
    assert {t: meta_counts[t] for t in counts} == counts
    # every step from the first recorded one on is there and equals the plant's own trace
    # (the first few may precede the recorder's discovery of the new topics)
    index = {int(t): k for k, t in enumerate(t_ns)}
    recorded = sorted(states)
    first = index[recorded[0]]
    assert first <= 100, recorded[0]
    assert recorded == [int(t) for t in t_ns[first:]]
    np.testing.assert_array_equal(np.array([states[int(t)] for t in t_ns[first:]]), y[first:])
    for i, j in enumerate(joints):
        got = [commands[j][int(t)] for t in t_ns[first:] if int(t) in commands[j]]
        want = [u[index[int(t)], i] for t in t_ns[first:] if int(t) in commands[j]]
        assert len(got) >= len(t_ns) - first - 1
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the session is evaluated by exo-bag
    res = subprocess.run([sys.executable, "-m", "exo_ros.bag.cli", "metrics", str(bag_dir),
                          "--json"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    metrics = json.loads(res.stdout)
    assert sorted(metrics) == sorted(joints)
    # against the plant's trace and the gait reference of eqs. 41-44 at the same steps
    t = t_ns[first:] * 1e-9
    r, _ = gait_reference(t, np.pi)
    e = r - y[first:]
    for i, j in enumerate(joints):
        assert metrics[j]["rmse"] == pytest.approx(float(sm.rmse(e[:, i])), rel=1e-6)
        assert metrics[j]["me"] == pytest.approx(float(sm.max_error(e[:, i])), rel=1e-6)
        assert metrics[j]["ae"] == pytest.approx(float(sm.mean_abs_error(e[:, i])), rel=1e-6)
