"""exo_tuner.io (JSON, ROS 2 parameters YAML) and exo_tuner.stats."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from exo_sim.errors import ConfigError
from exo_tuner import io
from exo_tuner.stats import anova_p, convergence_iteration, summary


def test_ros_params_layout_and_round_trip(tmp_path):
    g = {"left_hip": [0.633, 3.8251, 0.1795, 1.0, 1.0, 38.6768],
         "j2": np.array([7.229, 10.0, 0.5594, 0.9999, 0.7415, 200.0])}
    path = io.write_ros_params(tmp_path / "sub" / "gains.yaml", g, extra={"u_max": 12.0})
    data = yaml.safe_load(path.read_text())
    assert set(data) == {"pid_left_hip", "pid_j2"}
    p = data["pid_left_hip"]["ros__parameters"]
    assert p["gains.left_hip.kp"] == 0.633 and p["gains.left_hip.n"] == 38.6768
    assert p["u_max"] == 12.0
    assert all(isinstance(v, float) for v in p.values())
    back = io.read_ros_params(path)
    np.testing.assert_array_equal(back["j2"], g["j2"])
    np.testing.assert_array_equal(back["left_hip"], g["left_hip"])


def test_ros_params_loadable_by_rclpy(tmp_path):
    rp = pytest.importorskip("rclpy.parameter")
    path = io.write_ros_params(tmp_path / "g.yaml", {"left_knee": [1, 2, 0.1, 1, 1, 50]})
    params = rp.parameter_dict_from_yaml_file(str(path), target_nodes=["pid_left_knee"])
    assert params["gains.left_knee.kd"].value.double_value == pytest.approx(0.1)


@pytest.mark.parametrize(("gains", "field"), [
    ([1, 2, 3, 1, 1], "gains.j1"),
    ([-1, 2, 3, 1, 1, 100], "gains.j1.kp"),
    ([1, 2, 3, 1, 1, 0], "gains.j1.n"),
    ([1, np.nan, 3, 1, 1, 100], "gains.j1"),
])
def test_bad_gains_rejected(tmp_path, gains, field):
    with pytest.raises(ConfigError) as ei:
        io.write_ros_params(tmp_path / "g.yaml", {"j1": gains})
    assert ei.value.field == field


def test_read_rejects_incomplete_block(tmp_path):
    (tmp_path / "g.yaml").write_text("pid_j1:\n  ros__parameters:\n    gains.j1.kp: 1.0\n")
    with pytest.raises(ConfigError, match="gains.j1.ki"):
        io.read_ros_params(tmp_path / "g.yaml")


CONFIG = Path(__file__).resolve().parents[1] / "exo_ros" / "config"


@pytest.mark.parametrize(("name", "node"), [("lle_abbo_gains.yaml", "pid_left_knee"),
                                             ("rax1_abc_gains.yaml", "pid_j2")])
def test_gains_reader_agrees_with_rclpy(name, node):
    """The one gains YAML reader gives the parameters rclpy itself reads from the file
    (nested ``gains: {joint: {kp: ...}}`` under ``/**``: dotted names)."""
    rp = pytest.importorskip("rclpy.parameter")
    from rclpy.parameter import parameter_value_to_python

    path = CONFIG / name
    ours = io.gain_params_in_files([path])
    theirs = {k: parameter_value_to_python(v.value) for k, v in
              rp.parameter_dict_from_yaml_file(str(path), use_wildcard=True,
                                                         target_nodes=[node]).items()
              if k.startswith("gains.")}
    assert ours == theirs and len(ours) >= 12


def test_gains_reader_later_files_win_and_arrays(tmp_path):
    a = io.write_ros_params(tmp_path / "a.yaml", {"j1": [1, 2, 0.1, 1, 1, 100],
                                                  "j2": [3, 4, 0.2, 1, 1, 200]})
    b = tmp_path / "b.yaml"
    b.write_text("/**:\n  ros__parameters:\n    gains:\n      j2: {kp: 5.0}\n")
    assert io.gain_params_in_files([a, b])["gains.j2.kp"] == 5.0
    assert io.gain_params_in_files([b, a])["gains.j2.kp"] == 3.0
    np.testing.assert_array_equal(io.read_gains([a, b], ["j2", "j1"]),
                                  [[5, 4, 0.2, 1, 1, 200], [1, 2, 0.1, 1, 1, 100]])
    with pytest.raises(ConfigError, match=r"^gains\.left_hip\.kp is not set in"):
        io.read_gains([a], ["left_hip"])
    b.write_text("/**:\n  ros__parameters:\n    gains:\n      j2: {kp: -5.0}\n")
    with pytest.raises(ConfigError, match=r"^gains\.j2\.kp"):
        io.read_gains([a, b], ["j2"])  # checked against the PID's allowed ranges


def test_json_handles_numpy_and_non_finite(tmp_path):
    from exo_tuner.optimisers.base import OptimiseResult

    res = OptimiseResult(x=np.array([1.0, 2.0]), cost=np.inf, history=np.array([np.inf, 3.0]),
                         nfev=np.int64(4), nit=2, wall_time=0.1, algorithm="abc",
                         success=False, message="m")
    path = io.write_json(tmp_path / "r.json", {"res": res, "flag": np.bool_(True)})
    d = json.loads(path.read_text())
    assert d["res"]["x"] == [1.0, 2.0] and d["res"]["cost"] is None
    assert d["res"]["history"] == [None, 3.0] and d["res"]["nfev"] == 4 and d["flag"] is True


def test_convergence_iteration():
    h = np.array([10.0, 8.0, 5.0, 3.0, 2.5, 2.0, 2.0])  # improvement 8: 80 % -> <= 3.6
    assert convergence_iteration(h) == 4
    assert convergence_iteration(h, 0.5) == 3  # <= 6
    assert convergence_iteration(h, 1.0) == 6
    assert convergence_iteration([np.inf, 4.0, 4.0, 1.0]) == 4
    assert convergence_iteration([2.0, 2.0]) is None  # never improved: no speed
    assert convergence_iteration([np.inf, 3.0, 3.0]) is None
    with pytest.raises(ConfigError):
        convergence_iteration([np.inf, np.nan])


def test_summary_and_anova():
    s = summary([1.0, 2.0, 3.0, np.inf])
    assert s["mean"] == 2.0 and s["sd"] == pytest.approx(1.0) and s["n_failed"] == 1
    rng = np.random.default_rng(0)
    same = [rng.normal(0, 1, 10) for _ in range(3)]
    diff = [rng.normal(m, 0.1, 10) for m in (0.0, 1.0, 2.0)]
    assert anova_p(diff) < 1e-6
    from scipy.stats import f_oneway

    assert anova_p(same) == pytest.approx(f_oneway(*same).pvalue)
    assert np.isnan(anova_p([[1.0, 1.0], [1.0, 1.0]]))
    assert np.isnan(anova_p([[1.0, 2.0]]))
