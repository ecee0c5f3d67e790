"""The control host (exo_ros.control_host): the graph's nodes in one process.

Real processes over DDS on the session's isolated domain (tests/conftest.py). The host's
lockstep run is compared with exo_sim's offline closed loop and with the distributed graph
(one process per node, tests/test_graph_lockstep.py's runner), bit for bit; the tuner's
parameter service is called on a hosted PID node; a bag recorded from the host through
``exo-launch --composed --record`` holds every step of every hot-path topic.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from graph_helpers import GraphClient, NodeGroup, isolated_env, write_params_file
from mcap_ros2.reader import read_ros2_messages
from std_msgs.msg import Float64MultiArray
from test_graph_lockstep import LLE_GAINS, RAX1_GAINS, gains_from_yaml, run_lockstep

from exo_msgs_py import topics
from exo_ros.bag.reader import Bag
from exo_sim.closed_loop import simulate
from exo_sim.plants import make_plant
from exo_sim.references import (
    ExerciseReference,
    GaitReference,
    ShoulderExercise,
    reference_array,
)

TIMEOUT = 300.0
REPO = Path(__file__).resolve().parents[1]


def host_params(tmp_path: Path, robot: str, plant: dict, traj: dict, host: dict | None = None):
    """A params file with one section per hosted node (as ``exo-launch --composed``)."""
    base = {"robot": robot, "rate_hz": 1000.0}
    sections = {
        "plant_sim": {**base, "mode": "lockstep", **plant},
        "trajectory": {**base, **traj},
        "control_host": dict(host or {}),
    }
    for j in topics.joint_names(robot):
        sections[topics.pid_node_name(j)] = {**base, "mode": "lockstep", "joint": j}
    return write_params_file(tmp_path / f"host_{robot}.yaml", sections)


def run_host(tmp_path: Path, robot: str, gains: Path, plant: dict, traj: dict, tag: str):
    """Run the host until plant_sim's duration; return its trace."""
    trace = tmp_path / f"{tag}.npz"
    params = host_params(tmp_path, robot, {**plant, "trace_file": str(trace)}, traj)
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / f"logs_{tag}") as g:
        g.start("control_host", params_files=[gains, params])
        rc = g.wait_exit("control_host", TIMEOUT)
        assert rc == 0, g.logs()
        log = g["control_host"].output()
    assert "Traceback" not in log
    with np.load(trace) as d:
        return {k: d[k] for k in d.files}


def test_composed_lle_gait_equals_simulate_and_the_distributed_graph(tmp_path):
    robot, duration, dt = "lle", 0.5, 1e-3
    joints = topics.joint_names(robot)
    traj = {"mode": "gait", "gait_freq": float(np.pi)}
    host = run_host(tmp_path, robot, LLE_GAINS, {"duration": duration}, traj, "host")
    n = int(round(duration / dt))
    assert host["q"].shape == (n, 4) and host["u"].shape == (n, 4)
    assert np.array_equal(host["t_ns"], np.arange(n) * 1_000_000)
    gains, cfg = gains_from_yaml(LLE_GAINS, joints)
    _, r, _ = reference_array(GaitReference(f=np.pi), dt, n)
    res = simulate(make_plant(robot), gains, r, dt, pid_config=cfg)
    assert np.abs(host["q"] - res.q[0]).max() <= 1e-12
    assert np.abs(host["u"] - res.u[0]).max() <= 1e-12
    assert np.abs(host["q"]).max() > 1e-3  # it moved
    dist, _ = run_lockstep(tmp_path, robot, LLE_GAINS, traj, duration, tag="dist")
    for key in ("t_ns", "q", "dq", "y", "u"):
        assert np.abs(host[key] - dist[key]).max() <= 1e-12, key


def test_composed_rax1_abduction_equals_simulate_and_the_distributed_graph(tmp_path):
    robot, duration, dt = "rax1_linear", 0.6, 1e-3
    joints = topics.joint_names(robot)
    ex = {"exercise": "abduction", "form": "sine", "range_deg": [0.0, 90.0], "freq_hz": 0.25}
    q0 = [0.1, 0.2]
    plant = {"duration": duration, "initial_positions": q0}
    traj = {"mode": "exercise", **ex}
    host = run_host(tmp_path, robot, RAX1_GAINS, plant, traj, "host")
    n = int(round(duration / dt))
    gains, cfg = gains_from_yaml(RAX1_GAINS, joints)
    ref = ExerciseReference(
        ShoulderExercise(ex["exercise"], ex["form"], tuple(ex["range_deg"]), ex["freq_hz"]),
        tuple(q0),
        joints,
    )
    _, r, _ = reference_array(ref, dt, n)
    p = make_plant(robot)
    res = simulate(p, gains, r, dt, p.initial_state(np.array(q0)), pid_config=cfg)
    assert host["q"].shape == (n, 2)
    assert np.abs(host["q"] - res.q[0]).max() <= 1e-12
    assert np.abs(host["u"] - res.u[0]).max() <= 1e-12
    assert abs(host["q"][-1, 1] - host["q"][0, 1]) > 1e-3
    dist, _ = run_lockstep(
        tmp_path, robot, RAX1_GAINS, traj, duration, plant_params={"initial_positions": q0},
        tag="dist",
    )
    for key in ("t_ns", "q", "dq", "y", "u"):
        assert np.abs(host[key] - dist[key]).max() <= 1e-12, key


def test_gain_push_reaches_the_hosted_pid_and_shows_in_its_next_steps(tmp_path):
    """SetParametersAtomically on /pid_left_hip (the tuner's call): accepted, and the
    controller_state stream switches once to the new Kp; a gain outside its bounds is
    refused and changes nothing (the tuner's rollback relies on that)."""
    params = host_params(tmp_path, "lle", {"duration": 0.0}, {"mode": "gait"})
    topic = topics.controller_state_topic("left_hip")
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        g.start("control_host", params_files=[LLE_GAINS, params])
        with GraphClient("test_client_push") as client:
            client.collect(topic, Float64MultiArray)
            client.wait_for_messages(topic, 200, TIMEOUT)
            kp_new = 1.25
            res = client.set_parameters_atomically(
                "pid_left_hip", {"gains.left_hip.kp": kp_new}, timeout=60.0
            )
            assert res.successful, res.reason

            def new_gain_seen() -> bool:
                return any(_kp(m) == pytest.approx(kp_new, rel=1e-9) for m in
                           client.messages(topic)[-500:])  # fmt: skip

            client.wait_for(new_gain_seen, TIMEOUT, "a controller_state with the new Kp")
            bad = client.set_parameters_atomically(
                "pid_left_hip", {"gains.left_hip.kp": -5.0}, timeout=60.0
            )
            assert not bad.successful and "gains.left_hip" in bad.reason
            got = client.get_parameters("pid_left_hip", ["gains.left_hip.kp"])
            n = len(client.messages(topic))
            client.wait_for(lambda: len(client.messages(topic)) > n + 100, TIMEOUT, "more")
            msgs = client.messages(topic)
        g.check_alive()
    assert got["gains.left_hip.kp"] == kp_new  # the refused update changed nothing
    # the stream switches once, from the old Kp to the new one, and stays there
    kps = np.array([_kp(m) for m in msgs])
    known = np.isfinite(kps)
    old = np.isclose(kps, 0.633, rtol=1e-9) & known
    new = np.isclose(kps, kp_new, rtol=1e-9) & known
    assert np.all(old | new | ~known)
    first_new = int(np.flatnonzero(new)[0])
    assert old[:first_new].sum() > 50 and not new[:first_new].any()
    assert not old[first_new:].any() and new[first_new:].sum() > 50
    times = np.array([m.data[0] for m in msgs])
    assert np.all(np.diff(times) > 0)  # in step order, nothing repeated


def _kp(m) -> float:
    """Kp seen in a controller_state (t, r, y, e, p, i, d, u, sat): p = Kp (b r - y), b = 1."""
    _, r, y, _, p = m.data[:5]
    return p / (r - y) if abs(r - y) > 1e-6 else float("nan")


def test_bag_recorded_from_the_composed_host_holds_every_step(tmp_path):
    """``exo-launch lle_gait --composed --record``: every step of every hot-path topic."""
    steps = 1000
    out = tmp_path / "bags"
    cmd = [
        sys.executable, "-m", "exo_ros.launcher", "lle_gait", "--composed", "--record",
        "--set", f"nodes.plant_sim.parameters.duration={steps / 1000.0}",
        "--set", f"recorder.parameters.output_dir={out}",
        "--set", "recorder.parameters.bag_name=host",
    ]  # fmt: skip
    res = subprocess.run(
        cmd, env=isolated_env(), capture_output=True, text=True, timeout=TIMEOUT, cwd=REPO
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    assert "Traceback" not in res.stdout + res.stderr
    bag_dir = out / "host"
    meta = Bag(bag_dir).metadata
    stamps: dict[str, list[int]] = {}
    for rel in meta["relative_file_paths"]:
        for m in read_ros2_messages(str(bag_dir / rel), log_time_order=False):
            topic = m.channel.topic
            if topic == "/clock":
                s = m.ros_msg.clock
            elif hasattr(m.ros_msg, "header"):
                s = m.ros_msg.header.stamp
            else:
                stamps.setdefault(topic, []).append(m.log_time_ns)
                continue
            stamps.setdefault(topic, []).append(s.sec * 1_000_000_000 + s.nanosec)
    every = list(range(0, steps * 1_000_000, 1_000_000))
    assert sorted(stamps[topics.JOINT_STATES]) == every
    assert sorted(stamps["/clock"]) == every
    for j in topics.joint_names("lle"):
        assert sorted(stamps[topics.command_topic(j)]) == every, j
        assert len(stamps[topics.controller_state_topic(j)]) == steps, j
    # the trajectory publishes each step once, one step ahead (so the last one too)
    assert sorted(set(stamps[topics.REFERENCE])) == [*every, steps * 1_000_000]
    assert "/diagnostics" in stamps and "/exo/safety_state" in stamps


def test_launcher_composed_puts_the_control_nodes_in_one_host(tmp_path):
    """``exo-launch --composed``: one control_host command, each hosted node's parameters
    in its own section (global ones merged in, the config's params file first), with
    --record the recorder's too; a PID node not named pid_<joint> is refused with its field."""
    import yaml

    from exo_ros.launcher import composed_commands, load_config
    from exo_sim.errors import ConfigError

    cfg = load_config("lle_gait", ["global.mode=realtime"])
    cmds = composed_commands(cfg, tmp_path, "/bin", record=True)
    names = [spec.name for spec, _ in cmds]
    assert names == ["control_host"]  # the recorder in the host (record: true)
    host = cmds[-1][1]
    assert host[0] == "/bin/control_host" and "__node" not in " ".join(host)
    files = [host[i + 1] for i, a in enumerate(host) if a == "--params-file"]
    assert files[0].endswith("lle_abbo_gains.yaml")
    doc = yaml.safe_load(Path(files[-1]).read_text())
    assert set(doc) == {
        "plant_sim", "trajectory", "control_host", "recorder",
        "pid_left_hip", "pid_left_knee", "pid_right_hip", "pid_right_knee",
    }  # fmt: skip
    assert doc["plant_sim"]["ros__parameters"]["mode"] == "realtime"
    assert doc["trajectory"]["ros__parameters"]["mode"] == "gait"  # its own wins
    assert doc["pid_left_knee"]["ros__parameters"]["joint"] == "left_knee"
    assert doc["control_host"]["ros__parameters"] == {"record": True}
    bad = load_config("lle_gait", ["nodes.pid_left_hip.parameters.joint=right_hip"])
    with pytest.raises(ConfigError, match="nodes.pid_left_hip"):
        composed_commands(bad, tmp_path)


def test_wait_topics_that_are_not_hot_path_topics_are_refused_at_start(tmp_path):
    """``wait_topics`` names a topic the host does not publish on its hot path: a
    configuration error naming the parameter and the topics it may hold, not a hang."""
    from exo_ros.nodes.common import EXIT_CONFIG

    params = host_params(tmp_path, "lle", {"duration": 0.1}, {"mode": "gait"},
                         host={"wait_subscribers": 1, "wait_topics": ["/exo/typo/state"]})
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        g.start("control_host", params_files=[REPO / "exo_ros/config/lle_abbo_gains.yaml",
                                              params])
        assert g.wait_exit("control_host", TIMEOUT) == EXIT_CONFIG
        log = g["control_host"].output()
    assert "wait_topics" in log and "/exo/typo/state" in log and "/joint_states" in log
    assert "Traceback" not in log
