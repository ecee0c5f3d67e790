"""The exo-tune command line."""

from __future__ import annotations

import json

import pytest

from exo_tuner import io
from exo_tuner.cli import main


def test_run_writes_json_yaml_and_plots(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", "--robot", "rax1", "--joint", "j2", "--algorithm", "abc",
               "--objective", "iae", "--seed", "3", "--iterations", "3", "--population", "6",
               "--t-final", "1.0", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "result.json").read_text())
    assert res["result"]["nit"] == 3 and res["problem"]["joint"] == "j2"
    gains = io.read_ros_params(out / "gains.yaml")["j2"]
    assert gains[5] == 200.0
    assert res["result"]["gains"] == pytest.approx(list(gains))
    assert (out / "convergence.png").stat().st_size > 1000
    assert (out / "response.png").stat().st_size > 1000
    assert "iteration 3/3" in capsys.readouterr().err


def test_compare_and_zn(tmp_path, capsys):
    rc = main(["compare", "--robot", "rax1", "--joint", "j1", "--algorithms", "abc,pso",
               "--runs", "2", "--iterations", "2", "--population", "6", "--t-final", "1.0",
               "--out", str(tmp_path / "cmp"), "--quiet", "--no-plots"])
    assert rc == 0
    d = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert [a["algorithm"] for a in d["algorithms"]] == ["abc", "pso"]
    assert len(d["algorithms"][0]["runs"]) == 2
    assert "ANOVA" in capsys.readouterr().out
    rc = main(["zn", "--robot", "rax1", "--joint", "j1", "--t-final", "5",
               "--out", str(tmp_path / "zn")])
    assert rc == 1  # Ku does not exist on the undamped linear model
    assert "no Ziegler-Nichols gains" in capsys.readouterr().out
    assert not (tmp_path / "zn" / "gains.yaml").exists()


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "--robot", "rax1", "--joint", "j1", "--algorithm", "simplex"], "--algorithm"),
    (["run", "--robot", "rax1", "--joint", "j1", "--iterations", "0"], "--iterations"),
    (["run", "--robot", "moon", "--joint", "j1"], "--robot"),
    (["run", "--robot", "rax1", "--joint", "j1", "--seed", "x"], "--seed"),
])
def test_bad_options_exit_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as ei:
        main(argv)
    assert ei.value.code == 2 and needle in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "needle"), [
    (["run", "--robot", "rax1", "--joint", "j3"], "joint"),
    (["run", "--robot", "rax1", "--joint", "j1", "--ms-max", "0.2"], "ms_max"),
    (["run", "--robot", "lle", "--joint", "left_hip", "--t-final", "-1"], "--t-final"),
])
def test_bad_values_exit_2_with_message(argv, needle, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "error" in err
