"""``exo-bag`` end to end, as a user runs it (subprocess): info, export, metrics, report,
reindex, and clear errors (no traceback, non-zero exit) on bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_ros.bag.writer import BagWriter
from exo_sim import metrics

FIXTURES = Path(__file__).parent / "fixtures" / "rosbag2"
JOINTS = ["left_hip", "left_knee"]
DT = 0.001


def exo_bag(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exo_ros.bag.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def stamp(msg, t: float) -> None:
    ns = int(round(t * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def session(n: int = 3000) -> dict[str, np.ndarray]:
    """A second-order step response per joint (hip) and a sine tracking (knee)."""
    t = np.arange(n) * DT
    r_hip = np.where(t >= 0.5, 0.5, 0.0)
    wn, z = 12.0, 0.4
    ts = np.clip(t - 0.5, 0.0, None)
    wd = wn * math.sqrt(1 - z * z)
    y_hip = np.where(t >= 0.5, 0.5 * (1 - np.exp(-z * wn * ts) * (
        np.cos(wd * ts) + z / math.sqrt(1 - z * z) * np.sin(wd * ts))), 0.0)
    r_knee = -0.3 * (1 - np.cos(2 * np.pi * t))
    y_knee = -0.3 * (1 - np.cos(2 * np.pi * (t - 0.02)))
    return {"t": t, "r": np.stack([r_hip, r_knee], 1), "y": np.stack([y_hip, y_knee], 1)}


@pytest.fixture(scope="module")
def session_bag(tmp_path_factory) -> tuple[Path, dict[str, np.ndarray]]:
    data = session()
    path = tmp_path_factory.mktemp("bags") / "exo_session"
    w = BagWriter(path, chunk_size=64 * 1024)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    ref = w.add_topic("/exo/reference", "trajectory_msgs/msg/JointTrajectory")
    cmd = {j: w.add_topic(f"/exo/{j}/command", "sensor_msgs/msg/JointState") for j in JOINTS}
    pe = w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")
    for k, t in enumerate(data["t"]):
        ns = int(round(t * 1e9))
        m = JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
            positions=data["r"][k].tolist())])
        stamp(m, t)
        w.write(ref, ns, serialize_message(m))
        s = JointState(name=JOINTS, position=data["y"][k].tolist())
        stamp(s, t)
        w.write(js, ns, serialize_message(s))
        for i, j in enumerate(JOINTS):
            c = JointState(name=[j], effort=[10.0 * (data["r"][k, i] - data["y"][k, i])])
            stamp(c, t)
            w.write(cmd[j], ns, serialize_message(c))
        if k == 1500:
            ev = ParameterEvent(node="/pid_left_hip", changed_parameters=[Parameter(
                name="gains.left_hip.kp", value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE, double_value=42.0))])
            ev.stamp.sec, ev.stamp.nanosec = 1, 500_000_000
            w.write(pe, ns, serialize_message(ev))
    w.close()
    return path, data


def test_info_on_rosbag2_fixtures():
    for name, total in (("talker", 20), ("cdr_test", 7), ("wbag", 6074)):
        res = exo_bag("info", FIXTURES / name, "--json")
        assert res.returncode == 0, res.stderr
        info = json.loads(res.stdout)
        assert info["message_count"] == total
    res = exo_bag("info", FIXTURES / "wbag")
    assert res.returncode == 0
    assert "wbag_4.mcap" in res.stdout and "std_msgs/msg/String" in res.stdout
    assert "AAA" in res.stdout and "804" in res.stdout


def test_export_flattens_and_names_joint_columns(session_bag, tmp_path):
    path, data = session_bag
    res = exo_bag("export", path, "-o", tmp_path / "csv")
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "csv" / "joint_states.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(data["t"])
    assert "position.left_hip" in rows[0] and "position.left_knee" in rows[0]
    assert "name.0" not in rows[0]
    q = np.array([float(r["position.left_hip"]) for r in rows])
    np.testing.assert_allclose(q, data["y"][:, 0])
    with open(tmp_path / "csv" / "exo_reference.csv") as fh:
        ref = next(csv.DictReader(fh))
    assert "points.0.positions.left_knee" in ref
    res = exo_bag("export", FIXTURES / "cdr_test", "-o", tmp_path / "cdr")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "cdr" / "array_topic.csv").read_text().count("\n") == 5


def test_metrics_match_exo_sim_metrics(session_bag):
    path, data = session_bag
    res = exo_bag("metrics", path, "--json")
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    t, r, y = data["t"], data["r"], data["y"]
    e = r - y
    for i, j in enumerate(JOINTS):
        assert got[j]["rmse"] == pytest.approx(float(metrics.rmse(e[:, i])))
        assert got[j]["iae"] == pytest.approx(float(metrics.iae(t, e[:, i])))
        assert got[j]["me"] == pytest.approx(float(metrics.max_error(e[:, i])))
        assert got[j]["ae"] == pytest.approx(float(metrics.mean_abs_error(e[:, i])))
    k = 500  # the hip step, evaluated from the step on
    assert got["left_hip"]["overshoot_pct"] == pytest.approx(
        float(metrics.overshoot(y[k:, 0], 0.5, 0.0)))
    assert got["left_hip"]["overshoot_pct"] > 10  # zeta = 0.4 overshoots ~25 %
    assert got["left_hip"]["settling_time_s"] == pytest.approx(
        float(metrics.settling_time(t[k:] - t[k], y[k:, 0], 0.5, 0.0)))
    assert got["left_hip"]["step_metrics"] == "step"
    # the knee tracks a cosine: no step metrics, the reason, and the tracking metrics
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s"):
        assert got["left_knee"][key] is None
    assert got["left_knee"]["step_metrics"].startswith("not applicable: not a step")
    assert got["left_knee"]["tracking_overshoot_pct"] == pytest.approx(
        float(metrics.tracking_overshoot(y[:, 1], r[:, 1])))
    table = exo_bag("metrics", path)
    assert table.returncode == 0 and "left_knee" in table.stdout and "RMSE" in table.stdout
    assert "left_knee: overshoot, rise and settling time not applicable" in table.stdout


@pytest.mark.parametrize("fmt", ["md", "html"])
def test_report_writes_plots_and_page(session_bag, tmp_path, fmt):
    path, _ = session_bag
    res = exo_bag("report", path, "-o", tmp_path / "r", "--format", fmt)
    assert res.returncode == 0, res.stderr
    page = (tmp_path / "r" / f"report.{fmt}").read_text()
    for j in JOINTS:
        png = tmp_path / "r" / f"{j}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert f"{j}.png" in page
    assert "RMSE" in page and "left_hip" in page


def test_metrics_without_reference_is_a_clear_error():
    res = exo_bag("metrics", FIXTURES / "talker")
    assert res.returncode == 1
    assert "error" in res.stderr and "/joint_states" in res.stderr
    assert "Traceback" not in res.stderr


def bad_inputs(tmp_path: Path, session_path: Path) -> dict[str, Path]:
    good = (session_path / "exo_session_0.mcap").read_bytes()
    out = {}
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"SQLite format 3\x00" + bytes(200))
    out["foreign"] = foreign
    trunc = tmp_path / "trunc"
    trunc.mkdir()
    (trunc / "trunc_0.mcap").write_bytes(good[: len(good) // 2])
    out["truncated"] = trunc
    corrupt = tmp_path / "corrupt.mcap"
    body = bytearray(good)
    with open(session_path / "exo_session_0.mcap", "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[1]
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    body[mid: mid + 64] = bytes(range(64))  # garbage inside a compressed chunk
    corrupt.write_bytes(bytes(body))
    out["corrupt"] = corrupt
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    out["empty"] = empty
    yaml_garbage = tmp_path / "yamlbag"
    yaml_garbage.mkdir()
    (yaml_garbage / "metadata.yaml").write_text("{{{ not: yaml")
    out["bad metadata"] = yaml_garbage
    out["missing"] = tmp_path / "does_not_exist"
    return out


@pytest.mark.parametrize("command", ["info", "export", "metrics"])
def test_bad_input_gives_clear_error_and_nonzero_exit(session_bag, tmp_path, command):
    for what, path in bad_inputs(tmp_path, session_bag[0]).items():
        extra = ["-o", str(tmp_path / "out")] if command == "export" else []
        res = exo_bag(command, path, *extra)
        assert res.returncode == 1, (what, res.stdout, res.stderr)
        assert res.stderr.startswith("exo-bag: error: "), (what, res.stderr)
        assert "Traceback" not in res.stderr, (what, res.stderr)
        assert len(res.stderr.strip().splitlines()) == 1, (what, res.stderr)


def test_truncated_bag_says_reindex_and_reindex_repairs(session_bag, tmp_path):
    trunc = bad_inputs(tmp_path, session_bag[0])["truncated"]
    res = exo_bag("export", trunc, "-o", tmp_path / "x")
    assert res.returncode == 1 and "reindex" in res.stderr
    res = exo_bag("reindex", trunc)
    assert res.returncode == 0, res.stderr
    assert "rebuilt summary" in res.stdout
    info = json.loads(exo_bag("info", trunc, "--json").stdout)
    assert info["truncated_files"] == []
    assert 0 < info["message_count"] < 3000 * 5
    meta = (trunc / "metadata.yaml").read_text()
    assert f"message_count: {info['message_count']}" in meta


def test_gain_changes_are_read_from_parameter_events(session_bag):
    from exo_ros.bag.analysis import load_session
    from exo_ros.bag.reader import Bag

    session = load_session(Bag(session_bag[0]))
    assert session.joints["left_hip"].gain_changes == [(pytest.approx(1.5), "kp=42")]
    assert session.joints["left_knee"].gain_changes == []
    assert len(session.joints["left_hip"].command) == len(session_bag[1]["t"])


def _gain(name: str, value: float) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def test_declarations_are_not_gain_changes_and_one_push_is_one_change(tmp_path):
    """A node declaring its gains at start-up (``new_parameters``) is no change; the six
    gains of one atomic push (one event) are one change, with every value in its label."""
    from exo_ros.bag.analysis import load_session
    from exo_ros.bag.reader import Bag
    from exo_ros.bag.report import plot_joint

    path = tmp_path / "pushed"
    w = BagWriter(path)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    ref = w.add_topic("/exo/reference", "trajectory_msgs/msg/JointTrajectory")
    pe = w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")
    events = {
        0: ParameterEvent(node="/pid_left_hip", new_parameters=[
            _gain("gains.left_hip.kp", 0.633), _gain("gains.left_hip.ki", 3.8251)]),
        1000: ParameterEvent(node="/pid_left_hip", changed_parameters=[
            _gain("gains.left_hip.kp", 62.5), _gain("gains.left_hip.ki", 77.25)]),
    }
    for k in range(2000):
        t, ns = k * DT, k * 1_000_000
        m = JointTrajectory(joint_names=["left_hip"],
                            points=[JointTrajectoryPoint(positions=[0.1])])
        stamp(m, t)
        w.write(ref, ns, serialize_message(m))
        s = JointState(name=["left_hip"], position=[0.0])
        stamp(s, t)
        w.write(js, ns, serialize_message(s))
        if k in events:
            w.write(pe, ns, serialize_message(events[k]))
    w.close()
    hip = load_session(Bag(path)).joints["left_hip"]
    assert hip.gain_changes == [(pytest.approx(1.0), "kp=62.5, ki=77.25")]
    png = plot_joint(hip, tmp_path / "left_hip.png")
    assert png.stat().st_size > 1000


def test_before_after_figure_overlays_both_sessions(session_bag, tmp_path):
    import matplotlib.image as mpimg

    from exo_ros.bag.analysis import load_session
    from exo_ros.bag.reader import Bag
    from exo_ros.bag.report import plot_comparison

    s = load_session(Bag(session_bag[0])).joints["left_knee"]
    png = plot_comparison({"before": s, "after": s}, tmp_path / "cmp.png", "left_knee")
    img = mpimg.imread(png)
    assert img.shape[:2] == (600, 900)  # 9 x 6 in at 100 dpi: two panels
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_info_rate_is_undefined_for_messages_at_one_log_time(tmp_path):
    """Start-up events of a sim-time bag, all logged at t = 0: no rate (was "0.00 Hz")."""
    path = tmp_path / "startup"
    w = BagWriter(path)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    pe = w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")
    for _ in range(3):
        w.write(pe, 0, serialize_message(ParameterEvent(node="/pid_left_hip")))
    for k in range(101):
        s = JointState(name=["left_hip"], position=[0.0])
        stamp(s, k * 0.01)
        w.write(js, k * 10_000_000, serialize_message(s))
    w.close()
    res = exo_bag("info", path, "--json")
    assert res.returncode == 0, res.stderr
    rates = {t["name"]: t["rate_hz"] for t in json.loads(res.stdout)["topics"]}
    assert rates == {"/joint_states": pytest.approx(100.0), "/parameter_events": None}
    text = exo_bag("info", path).stdout
    line = next(ln for ln in text.splitlines() if "/parameter_events" in ln)
    assert "count         3" in line and "rate          - (one log time)" in line, text


def test_info_rates_are_per_topic(session_bag):
    res = exo_bag("info", session_bag[0], "--json")
    assert res.returncode == 0, res.stderr
    rates = {t["name"]: t["rate_hz"] for t in json.loads(res.stdout)["topics"]}
    assert rates["/joint_states"] == pytest.approx(1000.0)  # 3000 samples 1 ms apart
    assert rates["/parameter_events"] == pytest.approx(1 / 2.999)  # one event in the bag
