"""References from measured gait data: GCD and CSV loaders on small files the tests write,
the LLE sign mapping, periodic smoothness, ROM clamping, refusals naming the field, and a
tuning against such a reference end to end in a lockstep graph of real processes."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from exo_sim import metrics
from exo_sim.errors import ConfigError
from exo_sim.plants.lle import HIP_ROM, KNEE_ROM
from exo_sim.references.gait_data import (
    GaitDataReference,
    find_normal_gcd,
    gait_data_curves,
    load_gait_csv,
    load_gait_file,
    load_gcd,
)

PCT = np.linspace(0.0, 100.0, 51)  # the usual 2 % grid, 0 and 100 % included


def hip_deg(pct):
    ph = np.asarray(pct) / 100.0
    return 10.0 + 22.0 * np.cos(2 * np.pi * ph) + 3.0 * np.sin(4 * np.pi * ph)


def knee_deg(pct):
    ph = np.asarray(pct) / 100.0
    return 30.0 - 25.0 * np.cos(2 * np.pi * (ph - 0.05)) + 10.0 * np.sin(4 * np.pi * ph)


def write_gcd(path: Path, hip=None, knee=None, sd=(3.0, 4.0), pct_column=False,
              pct=PCT) -> Path:
    """A GCD file in the Vicon layout: header, $PREFIXES block, scalars, ``!Name 3`` curves."""
    hip = hip_deg(pct) if hip is None else hip
    knee = knee_deg(pct) if knee is None else knee
    lines = ["#!DST-0.1 GCD written by the tests", "$PREFIXES", "Left", "Right",
             "!Cadence 3", "110.0 4.0", "!HipFlexExt 3"]
    for p, v in zip(pct, hip, strict=True):
        lines.append((f"{p:g} " if pct_column else "") + f"{v:.6f} {sd[0]}")
    lines.append("!HipAbAdduct 3")
    lines += [f"{-2 + 0.01 * i:.3f} 1.0" for i in range(len(pct))]
    if knee is not False:
        lines.append("!KneeFlexExt 3")
        for p, v in zip(pct, knee, strict=True):
            lines.append((f"{p:g} " if pct_column else "") + f"{v:.6f} {sd[1]}")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_csv(path: Path, pct=PCT, hip=None, knee=None) -> Path:
    hip = hip_deg(pct) if hip is None else hip
    knee = knee_deg(pct) if knee is None else knee
    rows = ["# normal gait, deg, flexion positive", "cycle_pct,HipFlexExt,HipFlexExt_sd,"
            "KneeFlexExt,KneeFlexExt_sd"]
    rows += [f"{p:g},{h:.6f},3,{k:.6f},4" for p, h, k in zip(pct, hip, knee, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_gcd_loads_and_maps_hip_and_knee_to_the_lle_signs(tmp_path):
    curves = load_gcd(write_gcd(tmp_path / "n.gcd"))
    assert curves.cycle.shape == (50,)  # 100 % is the 0 % instant: merged
    np.testing.assert_allclose(curves.hip_mean[1:], np.round(hip_deg(PCT[1:-1]), 6))
    ref = GaitDataReference(curves, stride_time=2.0)
    tb = ref.blend_time
    # on the samples, after the blend: hip = +rad(HipFlexExt), knee = −rad(KneeFlexExt)
    for pct in (10.0, 24.0, 62.0, 88.0):
        t = tb + 2.0 * pct / 100.0
        pos, _ = ref.sample(t)
        assert pos[0] == pytest.approx(np.deg2rad(hip_deg(pct)), abs=1e-6)
        assert pos[1] == pytest.approx(-np.deg2rad(knee_deg(pct)), abs=1e-6)
        # the right leg runs half a stride later
        right, _ = ref.sample(t + 1.0)
        assert right[2] == pytest.approx(pos[0], abs=1e-9)
        assert right[3] == pytest.approx(pos[1], abs=1e-9)
    knee = ref.sample(tb + np.linspace(0, 2, 2001))[0][:, 1]
    assert knee.max() <= 0.0 + 1e-9 < -knee.min()  # knee flexion is negative


def test_csv_and_gcd_with_a_cycle_column_give_the_same_reference(tmp_path):
    a = GaitDataReference(load_gait_file(write_gcd(tmp_path / "a.gcd")), 1.6)
    b = GaitDataReference(load_gait_file(write_csv(tmp_path / "b.csv")), 1.6)
    c = GaitDataReference(load_gcd(write_gcd(tmp_path / "c.gcd", pct_column=True)), 1.6)
    t = np.linspace(0, 5, 777)
    for other in (b, c):
        np.testing.assert_allclose(other.sample(t)[0], a.sample(t)[0], atol=1e-12)
        np.testing.assert_allclose(other.sample(t)[1], a.sample(t)[1], atol=1e-12)


def test_cycle_repeats_smoothly_and_the_velocity_is_the_derivative(tmp_path):
    ref = GaitDataReference(load_gcd(write_gcd(tmp_path / "n.gcd")), stride_time=1.5)
    T, tb = ref.stride_time, ref.blend_time
    eps = 1e-7
    for k in (1, 2, 5):  # across stride boundaries: position, velocity continuous
        t0 = tb + k * T
        p0, v0 = ref.sample(t0 - eps)
        p1, v1 = ref.sample(t0 + eps)
        np.testing.assert_allclose(p0, p1, atol=1e-5)
        np.testing.assert_allclose(v0, v1, atol=1e-4)
    # one stride later, the same posture (periodic at the stride period)
    t = tb + 1e-3 + np.linspace(0.0, 3 * T, 3001)  # after the blend's end
    np.testing.assert_allclose(ref.sample(t + T)[0], ref.sample(t)[0], atol=1e-12)
    # the velocity is the derivative of the position (central differences)
    h = 1e-6
    p_plus, p_minus = ref.sample(t + h)[0], ref.sample(t - h)[0]
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), ref.sample(t)[1], atol=1e-4)


def test_start_blend_begins_at_the_current_posture(tmp_path):
    curves = load_gcd(write_gcd(tmp_path / "n.gcd"))
    q0 = (0.3, -0.4, -0.1, -0.05)
    ref = GaitDataReference(curves, 2.0, q_start=q0)
    pos, vel = ref.sample(np.array([-1.0, 0.0]))
    np.testing.assert_allclose(pos, [q0, q0])
    np.testing.assert_allclose(vel, 0.0)
    t = np.linspace(0.0, ref.blend_time, 500, endpoint=False)
    v = ref.sample(t)[1]
    assert np.abs(v).max() <= ref.blend_v_max + 1e-9
    np.testing.assert_allclose(ref.sample(ref.blend_time)[0], ref.sample(ref.blend_time +
                                                                         2.0)[0], atol=1e-12)


def test_reference_stays_in_the_rom_and_is_clamped(tmp_path):
    # a hip flexing to 140 deg and a knee hyperextending by 20 deg: beyond the LLE's ROM
    hip = 60.0 + 80.0 * np.sin(2 * np.pi * PCT / 100.0)
    knee = 20.0 - 40.0 * np.cos(2 * np.pi * PCT / 100.0)
    ref = GaitDataReference(load_gcd(write_gcd(tmp_path / "x.gcd", hip=hip, knee=knee)), 6.0)
    t = np.linspace(0.0, 30.0, 30001)
    pos, vel = ref.sample(t)
    for j, (lo, hi) in enumerate((HIP_ROM, KNEE_ROM, HIP_ROM, KNEE_ROM)):
        assert pos[:, j].min() >= lo and pos[:, j].max() <= hi
        at_limit = (pos[:, j] == lo) | (pos[:, j] == hi)
        assert at_limit.any()  # really clamped
        assert np.all(vel[at_limit, j] == 0.0)
    assert pos[:, 0].max() == HIP_ROM[1] and pos[:, 1].max() == KNEE_ROM[1]


def test_a_stride_too_fast_for_the_speed_limit_is_refused(tmp_path):
    curves = load_gcd(write_gcd(tmp_path / "n.gcd"))
    with pytest.raises(ConfigError, match=r"stride_time = 0.3 s .* beyond v_max = 6 rad/s; "
                                          r"allowed range \[\d"):
        GaitDataReference(curves, 0.3)
    with pytest.raises(ConfigError,
                       match=r"stride_time = 100.0 is outside the allowed range \[0.2, 60\]"):
        GaitDataReference(curves, 100.0)


def test_bad_files_are_refused_naming_the_field(tmp_path):
    nan_hip = hip_deg(PCT)
    nan_hip[7] = np.nan
    with pytest.raises(ConfigError, match=r"n\.gcd: HipFlexExt has a non-finite value .* 7"):
        load_gcd(write_gcd(tmp_path / "n.gcd", hip=nan_hip))
    with pytest.raises(ConfigError, match=r"KneeFlexExt is missing"):
        load_gcd(write_gcd(tmp_path / "m.gcd", knee=False))
    bad_pct = PCT.copy()
    bad_pct[10], bad_pct[11] = bad_pct[11], bad_pct[10]
    with pytest.raises(ConfigError, match=r"cycle_pct is not strictly increasing"):
        load_gcd(write_gcd(tmp_path / "p.gcd", pct_column=True, pct=bad_pct))
    with pytest.raises(ConfigError, match=r"b\.csv: cycle_pct is not strictly increasing"):
        load_gait_csv(write_csv(tmp_path / "b.csv", pct=bad_pct))
    with pytest.raises(ConfigError, match=r"cycle_pct spans \[0, 120\]"):
        load_gait_csv(write_csv(tmp_path / "w.csv", pct=np.linspace(0, 120, 51)))
    (tmp_path / "k.csv").write_text("cycle_pct,HipFlexExt\n0,1\n50,2\n")
    with pytest.raises(ConfigError, match=r"k\.csv: KneeFlexExt column is missing"):
        load_gait_csv(tmp_path / "k.csv")
    (tmp_path / "e.csv").write_text("cycle_pct,HipFlexExt,KneeFlexExt\n0,1,2\n50,,3\n"
                                    "60,1,2\n70,1,2\n")
    with pytest.raises(ConfigError, match=r"e\.csv: HipFlexExt has a non-finite value"):
        load_gait_csv(tmp_path / "e.csv")
    with pytest.raises(ConfigError, match=r"gait_file = .* is not a file"):
        load_gait_file(tmp_path / "none.gcd")
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(ConfigError, match=r"gait_file = .* allowed: \.gcd, \.csv"):
        load_gait_file(tmp_path / "x.txt")
    with pytest.raises(ConfigError, match=r"gait_file is empty"):
        gait_data_curves("")


def test_band_is_mean_plus_minus_k_sd_in_lle_signs(tmp_path):
    ref = GaitDataReference(load_gcd(write_gcd(tmp_path / "n.gcd", sd=(3.0, 4.0))), 2.0)
    t = ref.blend_time + np.array([0.2, 0.48, 1.24])  # 10, 24, 62 % of the cycle
    lo, hi = ref.band(t, k=2.0)
    pct = np.array([10.0, 24.0, 62.0])
    np.testing.assert_allclose(lo[:, 0], np.deg2rad(hip_deg(pct) - 6.0), atol=1e-6)
    np.testing.assert_allclose(hi[:, 0], np.deg2rad(hip_deg(pct) + 6.0), atol=1e-6)
    np.testing.assert_allclose(lo[:, 1], -np.deg2rad(knee_deg(pct) + 8.0), atol=1e-6)
    np.testing.assert_allclose(hi[:, 1], -np.deg2rad(knee_deg(pct) - 8.0), atol=1e-6)
    assert np.all(np.isnan(ref.band(np.array([0.0]))[0]))  # no data during the blend


def test_gaitutils_normal_data_when_the_optional_extra_is_installed():
    path = find_normal_gcd()
    if path is None:
        with pytest.raises(ConfigError, match=r"gait_file = 'normal' needs the gaitutils"):
            gait_data_curves("normal")
        pytest.skip("gaitutils (optional extra exo-stack[gait]) is not installed")
    ref = GaitDataReference(gait_data_curves("normal"), 2.0)
    pos, _ = ref.sample(np.linspace(0, 10, 5001))
    assert pos[:, 0].max() > 0.4 and pos[:, 1].min() < -0.9  # hip flexion, knee flexion


def test_tuning_problem_against_gait_data(tmp_path):
    from exo_tuner.problems import make_problem

    gcd = write_gcd(tmp_path / "n.gcd")
    prob = make_problem("lle", "left_knee", "iae", reference="gait_data", gait_file=str(gcd),
                        stride_time=1.5)
    ref = GaitDataReference(load_gcd(gcd), 1.5)
    assert prob.t[-1] == pytest.approx(ref.blend_time + 1.5, abs=2 * prob.dt)
    np.testing.assert_array_equal(prob.r, ref.sample(prob.t)[0][:, :2])
    assert prob.settings["stride_time"] == 1.5
    with pytest.raises(ConfigError, match="gait_data"):
        make_problem("rax1", "j1", reference="gait_data", gait_file=str(gcd))


# --------------------------------------------------------------------------- graph
RATE = 500.0
DT = 1.0 / RATE
T_FINAL = 0.6
N_STEPS = int(round(T_FINAL * RATE))
JOINTS = ("left_hip", "left_knee")
TUNED = "left_knee"
WEAK = {"left_hip": [0.3, 0.5, 0.01, 1.0, 1.0, 38.0],
        "left_knee": [0.2, 0.3, 0.01, 1.0, 1.0, 68.0]}


@pytest.mark.timeout(420)
def test_tuning_against_gait_data_end_to_end_in_the_graph(tmp_path):
    """Lockstep LLE graph (plant_sim, two PID nodes, tuner with ``reference: gait_data``):
    the tuner pushes its gains; then the trajectory node in ``mode: gait_data`` with the same
    file drives the session, whose recorded IAE equals the tuner's predicted cost."""
    from graph_helpers import GraphClient, NodeGroup, isolated_env
    from std_msgs.msg import Float64MultiArray
    from test_tuner_node import Calls, wait_graph

    from exo_sim.pid import GAIN_NAMES

    gcd = str(write_gcd(tmp_path / "normal_test.gcd"))
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g, \
            GraphClient("gait_data_client") as c:
        for j in JOINTS:
            c.collect(f"/exo/{j}/controller_state", Float64MultiArray)
        k = Calls(c)
        g.start("plant_sim", {"robot": "lle", "rate_hz": RATE, "duration": T_FINAL,
                              "controlled_joints": list(JOINTS), "wait_log_period": 30.0})
        for j in JOINTS:
            params = {"robot": "lle", "joint": j, "rate_hz": RATE}
            params.update({f"gains.{j}.{n}": float(v)
                           for n, v in zip(GAIN_NAMES, WEAK[j], strict=True)})
            g.start("pid_controller", params, name=f"pid_{j}")
        g.start("tuner", {"results_dir": str(tmp_path / "results"), "service_timeout": 3.0,
                          "reference": "gait_data", "gait_file": gcd, "stride_time": 1.5,
                          "t_final": T_FINAL, "objective": "iae", "algorithm": "pso",
                          "population": 8, "iterations": 3, "joints": [TUNED]})
        wait_graph(g, c, k, JOINTS)
        r = k.trigger("/tuner/tune", timeout=240.0)
        summary = json.loads(r.message)
        assert r.success and summary["status"] == "pushed", json.dumps(summary)[:3000]
        assert summary["settings"]["reference"] == "gait_data"
        js = summary["joints"][TUNED]
        assert js["cost"] < js["cost_in_use"]
        assert k.gains_of(TUNED) == [js["gains"][n] for n in GAIN_NAMES]

        t0 = time.monotonic()
        g.start("trajectory", {"robot": "lle", "rate_hz": RATE, "mode": "gait_data",
                               "gait_file": gcd, "stride_time": 1.5})
        assert g.wait_exit("plant_sim", 200.0) == 0, g.logs()
        topic = f"/exo/{TUNED}/controller_state"
        c.wait_for(lambda: len(c.messages(topic)) >= N_STEPS, 30.0, "the session's states")
        data = np.array([m.data for m in c.messages(topic)])
        assert data.shape[0] == N_STEPS
        iae = float(metrics.iae(data[:, 0], data[:, 3]))  # the project's one definition
        print(f"session {time.monotonic() - t0:.1f} s: IAE {iae:.12g}, predicted "
              f"{js['cost']:.12g}, in use {js['cost_in_use']:.6g}")
        assert iae == pytest.approx(js["cost"], rel=1e-9, abs=1e-12)
        # the reference the PID node tracked is the measured gait's (knee flexion negative)
        ref = GaitDataReference(load_gcd(gcd), 1.5)
        r_knee = ref.sample(np.arange(N_STEPS) * DT)[0][:, 1]
        np.testing.assert_allclose(data[:, 1], r_knee, atol=1e-12)


def test_trajectory_node_refuses_a_bad_gait_file(tmp_path):
    from graph_helpers import run_node

    bad = hip_deg(PCT)
    bad[3] = np.nan
    gcd = write_gcd(tmp_path / "bad.gcd", hip=bad)
    res = run_node("trajectory", {"robot": "lle", "mode": "gait_data", "gait_file": str(gcd)},
                   timeout=120)
    assert res.returncode == 2
    assert "HipFlexExt has a non-finite value" in res.stdout + res.stderr


def test_demo_plan_with_measured_gait(tmp_path):
    """exo-demo --gait-file: the session graph's trajectory and the tuner use gait_data."""
    from exo_ros.demo import build_parser, make_plan, session_commands, tune_commands

    gcd = write_gcd(tmp_path / "n.gcd")
    parser = build_parser()
    plan = make_plan(parser.parse_args(["--gait-file", str(gcd), "--stride-time", "1.5",
                                        "--output-dir", str(tmp_path)]), parser)
    ref = GaitDataReference(load_gcd(gcd), 1.5)
    assert plan.setup.reference == "gait_data"
    assert plan.session_s >= ref.blend_time + 1.5  # the blend and one whole stride
    traj = [spec for spec, _ in session_commands(plan, tmp_path / "b", tmp_path / "gate")
            if spec.executable == "trajectory"]
    assert traj[0].parameters["mode"] == "gait_data"
    assert traj[0].parameters["gait_file"] == str(gcd.resolve())
    assert traj[0].parameters["stride_time"] == 1.5
    tuner = [spec for spec, _ in tune_commands(plan, tmp_path / "t")
             if spec.executable == "tuner"][0]
    assert tuner.parameters["reference"] == "gait_data"
    assert tuner.parameters["gait_file"] == str(gcd.resolve())
    with pytest.raises(SystemExit):
        make_plan(parser.parse_args(["--gait-file", str(gcd), "--stride-time", "0.3"]), parser)
    with pytest.raises(SystemExit):
        make_plan(parser.parse_args(["--robot", "rax1", "--gait-file", str(gcd)]), parser)


def test_exo_tune_against_gait_data(tmp_path, capsys):
    from exo_tuner.cli import main as exo_tune

    gcd = str(write_gcd(tmp_path / "n.gcd"))
    base = ["run", "--robot", "lle", "--joint", "left_knee", "--reference", "gait_data"]
    assert exo_tune(base) == 2
    assert "--gait-file is required with --reference gait_data" in capsys.readouterr().err
    assert exo_tune(base + ["--gait-file", gcd, "--stride-time", "0.3"]) == 2
    assert "stride_time = 0.3 s" in capsys.readouterr().err
    out = tmp_path / "out"
    assert exo_tune(base + ["--gait-file", gcd, "--stride-time", "1.5", "--t-final", "0.3",
                            "--population", "4", "--iterations", "2", "--no-plots", "--quiet",
                            "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["problem"]["reference"] == "gait_data"
    assert result["problem"]["stride_time"] == 1.5
    assert result["problem"]["gait_file"] == gcd
