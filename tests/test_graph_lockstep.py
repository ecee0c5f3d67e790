"""Lockstep node graph: real processes over DDS equal exo_sim's offline closed loop.

Each test starts plant_sim, one pid_controller per joint and trajectory as separate
processes on the session's isolated domain (tests/conftest.py), runs a short lockstep
episode and compares the plant's trace (and the /joint_states received over DDS) with
:func:`exo_sim.closed_loop.simulate` of the same gains and reference.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_helpers import GraphClient, NodeGroup, isolated_env
from sensor_msgs.msg import JointState

from exo_msgs_py import convert, topics
from exo_sim.closed_loop import simulate
from exo_sim.pid import PIDConfig
from exo_sim.plants import make_plant
from exo_sim.references import (
    ExerciseReference,
    GaitReference,
    ShoulderExercise,
    reference_array,
)
from exo_tuner.io import read_gains

CONFIG = Path(__file__).resolve().parents[1] / "exo_ros" / "config"
LLE_GAINS = CONFIG / "lle_abbo_gains.yaml"
RAX1_GAINS = CONFIG / "rax1_abc_gains.yaml"
TIMEOUT = 240.0


def gains_from_yaml(path: Path, joints) -> tuple[np.ndarray, PIDConfig]:
    """(1, n_joints, 6) gains and the PIDConfig of a ``/**`` params file."""
    p = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    return read_gains([path], joints)[None], PIDConfig(p["u_min"], p["u_max"], p["anti_windup"])


def run_lockstep(
    tmp_path: Path,
    robot: str,
    gains_file: Path,
    traj_params: dict,
    duration: float,
    plant_params: dict | None = None,
    tag: str = "run",
    collect: bool = False,
) -> tuple[dict, list]:
    """Run one lockstep episode; return the plant trace and (optionally) /joint_states."""
    joints = topics.joint_names(robot)
    trace = tmp_path / f"{tag}.npz"
    base = {"robot": robot, "rate_hz": 1000.0}
    client = GraphClient(f"test_client_{tag}") if collect else None
    if client:
        client.collect(topics.JOINT_STATES, JointState)
    try:
        with NodeGroup(env=isolated_env(), log_dir=tmp_path / f"logs_{tag}") as g:

            def start_plant() -> None:
                g.start(
                    "plant_sim",
                    {
                        **base,
                        "mode": "lockstep",
                        "duration": duration,
                        "trace_file": str(trace),
                        **(plant_params or {}),
                    },
                )

            if client:
                # the plant first: it holds step 0 (re-publishing its state) until every
                # PID answers, so the client, once it has a state, has them all (started
                # last, the graph could run 40 steps before the client matched)
                start_plant()
                client.wait_for_messages(topics.JOINT_STATES, 1, TIMEOUT)
            for j in joints:
                g.start(
                    "pid_controller",
                    {**base, "joint": j, "mode": "lockstep"},
                    name=topics.pid_node_name(j),
                    params_files=[gains_file],
                )
            g.start("trajectory", {**base, **traj_params})
            if not client:
                start_plant()
            rc = g.wait_exit("plant_sim", TIMEOUT)
            assert rc == 0, g.logs()
            g.check_alive(exclude=["plant_sim"])  # the other nodes are still fine
        states = client.messages(topics.JOINT_STATES) if client else []
    finally:
        if client:
            client.close()
    with np.load(trace) as d:
        return {k: d[k] for k in d.files}, states


def unique_states(states: list, joints) -> dict[int, np.ndarray]:
    """Positions by stamp (the plant re-publishes a state while it waits)."""
    out: dict[int, np.ndarray] = {}
    for m in states:
        t_ns, q, _, _ = convert.joint_state_to_arrays(m, joints)
        if t_ns in out:
            assert np.array_equal(out[t_ns], q), "a re-published state differs"
        out[t_ns] = q
    return out


def test_lle_gait_lockstep_equals_offline_closed_loop(tmp_path):
    robot, duration, dt = "lle", 0.5, 1e-3
    joints = topics.joint_names(robot)
    trace, states = run_lockstep(
        tmp_path,
        robot,
        LLE_GAINS,
        {"mode": "gait", "gait_freq": float(np.pi)},
        duration,
        collect=True,
    )
    n = int(round(duration / dt))
    assert trace["q"].shape == (n, 4) and trace["u"].shape == (n, 4)
    assert np.array_equal(trace["t_ns"], np.arange(n) * 1_000_000)

    plant = make_plant(robot)
    gains, cfg = gains_from_yaml(LLE_GAINS, joints)
    _, r, _ = reference_array(GaitReference(f=np.pi), dt, n)
    res = simulate(plant, gains, r, dt, pid_config=cfg)
    err_q = np.abs(trace["q"] - res.q[0]).max()
    err_u = np.abs(trace["u"] - res.u[0]).max()
    assert err_q <= 1e-9, f"joint trajectories differ from exo_sim by {err_q:g} rad"
    assert err_u <= 1e-7, f"commands differ from exo_sim by {err_u:g} V"
    # the graph really moved (not a trivially zero trajectory)
    assert np.abs(trace["q"]).max() > 1e-3

    # what went over DDS is what the plant integrated: every step, bit for bit
    got = unique_states(states, joints)
    assert sorted(got) == trace["t_ns"].tolist()
    dds_q = np.array([got[t] for t in trace["t_ns"].tolist()])
    assert np.array_equal(dds_q, trace["y"])
    assert np.array_equal(trace["y"], trace["q"])  # no sensor noise configured


def test_rax1_abduction_lockstep_equals_offline_closed_loop(tmp_path):
    robot, duration, dt = "rax1_linear", 0.6, 1e-3
    joints = topics.joint_names(robot)
    ex = {"exercise": "abduction", "form": "sine", "range_deg": [0.0, 90.0], "freq_hz": 0.25}
    q0 = [0.1, 0.2]
    trace, _ = run_lockstep(
        tmp_path,
        robot,
        RAX1_GAINS,
        {"mode": "exercise", **ex},
        duration,
        plant_params={"initial_positions": q0},
    )
    n = int(round(duration / dt))
    plant = make_plant(robot)
    gains, cfg = gains_from_yaml(RAX1_GAINS, joints)
    ref = ExerciseReference(
        ShoulderExercise(ex["exercise"], ex["form"], tuple(ex["range_deg"]), ex["freq_hz"]),
        tuple(q0),
        joints,
    )
    _, r, _ = reference_array(ref, dt, n)
    x0 = plant.initial_state(np.array(q0))
    res = simulate(plant, gains, r, dt, x0, pid_config=cfg)
    err_q = np.abs(trace["q"] - res.q[0]).max()
    assert trace["q"].shape == (n, 2)
    assert err_q <= 1e-9, f"joint trajectories differ from exo_sim by {err_q:g} rad"
    assert np.abs(trace["u"] - res.u[0]).max() <= 1e-7
    assert np.allclose(trace["q"][0], q0, atol=1e-12)  # started where asked
    assert abs(trace["q"][-1, 1] - trace["q"][0, 1]) > 1e-3  # j2 follows the exercise


def test_lockstep_runs_are_bit_identical(tmp_path):
    """Two runs, with seeded sensor noise and quantisation, give identical trajectories."""
    plant_params = {"noise_std": 1e-4, "noise_seed": 7, "encoder_resolution": 1e-5}
    traces = [
        run_lockstep(
            tmp_path,
            "lle",
            LLE_GAINS,
            {"mode": "gait"},
            0.3,
            plant_params=plant_params,
            tag=f"det{i}",
        )[0]
        for i in range(2)
    ]
    a, b = traces
    for key in ("t_ns", "q", "dq", "y", "u"):
        assert np.array_equal(a[key], b[key]), f"{key} differs between two lockstep runs"
    assert not np.array_equal(a["y"], a["q"])  # noise and quantisation were applied
    steps = a["y"] / 1e-5
    assert np.allclose(steps, np.round(steps), atol=1e-6)


@pytest.mark.timeout(300)
def test_missing_node_makes_the_plant_wait_then_start(tmp_path):
    """Without pid_right_knee the plant waits, saying so; once it joins, the run completes."""
    base = {"robot": "lle", "rate_hz": 1000.0}
    trace = tmp_path / "late.npz"
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs_late") as g:
        for j in ("left_hip", "left_knee", "right_hip"):
            g.start(
                "pid_controller",
                {**base, "joint": j},
                name=topics.pid_node_name(j),
                params_files=[LLE_GAINS],
            )
        g.start("trajectory", {**base, "mode": "gait"})
        plant = g.start(
            "plant_sim",
            {**base, "duration": 0.2, "trace_file": str(trace), "wait_log_period": 0.5},
        )
        client = GraphClient("test_client_late")
        try:
            # The three running PID nodes answer once they have started (seconds on a cold
            # numba cache); from then on every waiting log names the missing node alone.
            def only_knee_named() -> bool:
                last = plant.output().split("waiting")[-1]
                return "pid_right_knee (not running" in last and not any(
                    f"pid_{j}" in last for j in ("left_hip", "left_knee", "right_hip")
                )

            client.wait_for(only_knee_named, 120.0, "a waiting log naming only pid_right_knee")
        finally:
            client.close()
        assert plant.poll() is None, "the plant must wait, not exit"
        g.start(
            "pid_controller",
            {**base, "joint": "right_knee"},
            name="pid_right_knee",
            params_files=[LLE_GAINS],
        )
        assert g.wait_exit("plant_sim", TIMEOUT) == 0
    with np.load(trace) as d:
        assert d["q"].shape == (200, 4)


def test_plant_stopped_before_its_first_step_writes_an_empty_trace(tmp_path):
    """Ctrl-C while the plant still waits for its nodes: exit 0 and an empty (0, 4) trace."""
    trace = tmp_path / "empty.npz"
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs_empty") as g:
        plant = g.start(
            "plant_sim", {"robot": "lle", "trace_file": str(trace), "wait_log_period": 0.2}
        )
        deadline = time.monotonic() + TIMEOUT
        while "lockstep waiting at step 0" not in plant.output():
            assert plant.poll() is None and time.monotonic() < deadline, plant.tail()
            time.sleep(0.1)
        assert plant.stop() == 0, plant.tail()
    with np.load(trace) as d:
        assert d["q"].shape == d["u"].shape == (0, 4) and d["t_ns"].shape == (0,)
        assert list(d["joints"]) == ["left_hip", "left_knee", "right_hip", "right_knee"]
    assert "Traceback" not in plant.log_path.read_text(errors="replace")
