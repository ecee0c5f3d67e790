"""The ``exo-sim`` console script (interim main job)."""

from __future__ import annotations

import json
import subprocess
import sys

import control as ct
import numpy as np
import pytest

from exo_sim.cli import RAX1_N, RAX1_TABLES, main


def _run_json(capsys, *argv):
    status = main([*argv, "--format", "json"])
    out = json.loads(capsys.readouterr().out)
    return status, out, {row["joint"]: row for row in out["metrics"]}


def test_help_explains_robots_metrics_and_exercises():
    proc = subprocess.run(
        [sys.executable, "-m", "exo_sim.cli", "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0
    for word in ("--robot", "rax1_linear", "--exercise", "--form", "RMSE", "IAE", "settling"):
        assert word in proc.stdout


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--robot", "foo"], "invalid choice"),
        (["--robot", "rax1_linear", "--form", "square"], "invalid choice"),
        (["--robot", "lle", "--reference", "exercise"], "needs --robot rax1"),
        (["--robot", "rax1_linear", "--reference", "gait"], "needs --robot lle"),
        (["--robot", "lle", "--gains", "abc-iae"], "--gains"),
        (["--robot", "lle", "--dt", "-1"], "--dt"),
        (
            ["--robot", "rax1_linear", "--exercise", "rotation", "--range-deg", "-60", "90"],
            "range_deg = (-60, 90) deg is outside the rotation range of motion [-50, 90] deg",
        ),
        (["--robot", "rax1_linear", "--freq-hz", "2"], "v_max"),
    ],
)
def test_bad_options_exit_2_with_message(capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_bad_option_in_subprocess_gives_nonzero_exit():
    proc = subprocess.run(
        [sys.executable, "-m", "exo_sim.cli", "--robot", "rax1_linear", "--exercise", "flexion",
         "--range-deg", "0", "200"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "range_deg" in proc.stderr and "[0, 180] deg" in proc.stderr


def test_lle_gait_table_has_every_joint(capsys):
    status = main(["--robot", "lle", "--reference", "gait", "--duration", "2"])
    out = capsys.readouterr().out
    assert status == 0
    lines = out.strip().splitlines()
    assert "RMSE" in lines[1] and "settle" in lines[1]
    for joint in ("left_hip", "left_knee", "right_hip", "right_knee"):
        assert any(line.startswith(joint) for line in lines[3:])


def test_lle_gait_metrics_are_consistent(capsys):
    status, out, rows = _run_json(capsys, "--robot", "lle", "--reference", "gait",
                                  "--duration", "2")
    assert status == 0 and not out["unstable"]
    assert list(rows) == ["left_hip", "left_knee", "right_hip", "right_knee"]
    amplitude = {"left_hip": 0.35, "left_knee": 0.7, "right_hip": 0.35, "right_knee": 0.7}
    for joint, row in rows.items():
        # AE <= RMSE <= ME always; IAE = AE * duration up to the quadrature rule
        assert 0.0 < row["ae"] <= row["rmse"] <= row["me"]
        assert row["iae"] == pytest.approx(row["ae"] * out["duration"], rel=0.02)
        assert row["me"] < amplitude[joint]  # bounded tracking error: the loop follows
    # the two legs run the same curve half a stride apart: same error statistics
    assert rows["left_hip"]["rmse"] == pytest.approx(rows["right_hip"]["rmse"], rel=0.2)


@pytest.mark.parametrize("robot", ["rax1_linear", "rax1"])
def test_rax1_exercise_moves_only_the_exercise_joint(capsys, robot):
    status, out, rows = _run_json(capsys, "--robot", robot, "--exercise", "abduction",
                                  "--form", "sine", "--duration", "4")
    assert status == 0 and out["joint"] == "j2"
    assert rows["j2"]["overshoot"] is not None and rows["j2"]["overshoot"] >= 0.0
    assert rows["j1"]["overshoot"] is None  # constant reference: undefined
    assert rows["j1"]["me"] < rows["j2"]["me"]


def _continuous_2dof_step_info(joint: int, gains_name: str, duration: float):
    """python-control step info of the continuous 2-DOF loop of 000_… eq. 11 on eq. 9."""
    kp, ki, kd, b, c = RAX1_TABLES[gains_name][joint]
    n = RAX1_N[joint]
    s = ct.tf("s")
    plant = [31.66 / (s**2 + 5.551e-13), 6.376 / (s**2 + 25.86)][joint]
    c_y = kp + ki / s + kd * n * s / (s + n)
    c_r = kp * b + ki / s + kd * n * c * s / (s + n)
    t = np.linspace(0.0, duration, 20001)
    return ct.step_info(ct.minreal(plant * c_r / (1 + plant * c_y), verbose=False), T=t)


def test_rax1_linear_step_matches_continuous_closed_loop(capsys):
    # A 0.01 rad step keeps |u| below the saturation, so the loop is LTI; at dt = 1e-4 the
    # discrete PID is close to the continuous one (j1's crossover, ~180 rad/s, is too
    # fast for 1 kHz to match it: 25 % overshoot there instead of 20.5 %).
    duration = 2.0
    status, _, rows = _run_json(capsys, "--robot", "rax1_linear", "--reference", "step",
                                "--step", "0.01", "--duration", str(duration), "--dt", "1e-4")
    assert status == 0
    for j, joint in enumerate(("j1", "j2")):
        ref = _continuous_2dof_step_info(j, "abc-iae", duration)
        assert rows[joint]["overshoot"] == pytest.approx(ref["Overshoot"], abs=0.5)
        assert rows[joint]["rise_time"] == pytest.approx(ref["RiseTime"], rel=0.05)
        if np.isnan(ref["SettlingTime"]):  # not settled within the record in either
            assert rows[joint]["settling_time"] is None
        else:
            assert rows[joint]["settling_time"] == pytest.approx(ref["SettlingTime"], rel=0.02)
