"""A plain ``pip install .`` (no extras) gives working commands.

Builds a fresh venv with ``pip install <repo>`` (no ``[test]``, so neither
python-control, rosbags nor pytest), then runs ``--help`` of every console script of
pyproject.toml and one real call each of ``exo-bag info``, ``exo-bag metrics`` and
``exo-tune run`` (tiny budget). Slow (a venv and a wheel build; pip's cache makes it a
minute or two): it runs in ``make test``; ``EXO_SKIP_INSTALL_TEST=1`` skips it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = tuple(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"])

pytestmark = pytest.mark.skipif(os.environ.get("EXO_SKIP_INSTALL_TEST") == "1",
                                reason="EXO_SKIP_INSTALL_TEST=1")


@pytest.fixture(scope="module")
def plain_venv(tmp_path_factory) -> Path:
    venv = tmp_path_factory.mktemp("plain") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    pip = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q",
                          str(REPO)], capture_output=True, text=True, timeout=1800)
    assert pip.returncode == 0, pip.stderr[-3000:]
    return venv


def _env(venv: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def _run(venv: Path, *cmd: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "bin" / cmd[0]), *cmd[1:]], capture_output=True,
                          text=True, timeout=timeout, env=_env(venv), cwd=cwd)


def test_no_test_extra_in_the_plain_venv(plain_venv, tmp_path):
    probe = ("import importlib.util as u; "
             "print([m for m in ('control', 'rosbags', 'pytest') if u.find_spec(m)])")
    out = _run(plain_venv, "python", "-c", probe, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_console_script_has_a_help(plain_venv, script, tmp_path):
    out = _run(plain_venv, script, "--help", cwd=tmp_path, timeout=300)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-2000:])
    assert "usage" in out.stdout.lower(), out.stdout[-2000:]


def test_exo_bag_info_and_metrics_run(plain_venv, tmp_path):
    bag = tmp_path / "fixture"
    subprocess.run(["cp", "-r", str(REPO / "tests" / "fixtures" / "rosbag2" / "talker"),
                    str(bag)], check=True)
    out = _run(plain_venv, "exo-bag", "info", "--json", str(bag), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["message_count"] == 20
    session = _session_bag(tmp_path / "session")
    out = _run(plain_venv, "exo-bag", "metrics", "--json", str(session), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    metrics = json.loads(out.stdout)
    assert set(metrics) == {"left_hip", "left_knee"}
    assert metrics["left_hip"]["rmse"] > 0


def test_exo_tune_run_tiny(plain_venv, tmp_path):
    out = _run(plain_venv, "exo-tune", "run", "--robot", "rax1", "--joint", "j1",
               "--algorithm", "pso", "--population", "4", "--iterations", "2",
               "--t-final", "0.5", "--no-plots", "--quiet", "--out", str(tmp_path / "out"),
               cwd=tmp_path, timeout=900)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-2000:])
    assert any((tmp_path / "out").rglob("*")), "exo-tune wrote nothing"


def test_the_installed_package_knows_its_commit(plain_venv, tmp_path):
    probe = ("from exo_ros.bag.provenance import provenance; import json; "
             "print(json.dumps(provenance()))")
    out = _run(plain_venv, "python", "-c", probe, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    p = json.loads(out.stdout)
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    assert p["exo_stack_commit"].split("-")[0] == head
    assert p["exo_stack_version"] != "unknown"


def _session_bag(path: Path) -> Path:
    """A step on the hip, a cosine on the knee, first-order responses, as a bag."""
    import numpy as np
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from exo_ros.bag.writer import BagWriter

    joints = ["left_hip", "left_knee"]
    t = np.arange(1500) * 1e-3
    r = np.stack([np.where(t >= 0.5, 0.5, 0.0), -0.3 * (1 - np.cos(2 * np.pi * t))], 1)
    y = r * (1 - np.exp(-t / 0.05))[:, None]
    w = BagWriter(path)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    ref = w.add_topic("/exo/reference", "trajectory_msgs/msg/JointTrajectory")
    for k, tk in enumerate(t):
        ns = int(round(tk * 1e9))
        m = JointTrajectory(joint_names=joints, points=[JointTrajectoryPoint(
            positions=r[k].tolist())])
        m.header.stamp.sec, m.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        w.write(ref, ns, serialize_message(m))
        s = JointState(name=joints, position=y[k].tolist())
        s.header.stamp = m.header.stamp
        w.write(js, ns, serialize_message(s))
    return w.close()


def test_the_wheel_carries_the_licence(plain_venv, tmp_path):
    probe = ("import importlib.metadata as m; d = m.distribution('exo-stack'); "
             "print(d.metadata['License-Expression'] or d.metadata['License']); "
             "print([str(f) for f in d.files if f.name == 'LICENSE'])")
    out = _run(plain_venv, "python", "-c", probe, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    expression, files = out.stdout.splitlines()
    assert expression == "Apache-2.0"
    assert files != "[]"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text
